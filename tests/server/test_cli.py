"""The covcon command line: outputs, and one-line errors with exit code 2."""

import csv
import json
import subprocess
import sys

import pytest

from server.cli import main

SCENARIO = {
    "name": "tiny",
    "field": {"rectangle": [0, 0, 4, 4]},
    "density": {"peaks": [{"mean": [1, 1], "sigma": 0.8}]},
    "agents": [{"model": "single"}, {"model": "single"}, {"model": "double"}],
    "gains": {"k1": 2.0, "k2": 2.0},
    "dt": 0.1,
    "t_final": 3.0,
    "report_times": [0, 1, 2],
}


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(SCENARIO))
    return path


def test_partition_demo_prints_a_table(capsys):
    assert main(["partition-demo", "--n", "4", "--kind", "gmw"]) == 0
    out = capsys.readouterr().out
    assert "gmw partition of 4 agents" in out and "H =" in out
    assert len([ln for ln in out.splitlines() if ln.strip()[:1].isdigit()]) == 4


def test_run_writes_summary_metrics_and_trajectory(scenario_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(scenario_file), "--out", str(out), "--seed", "3",
                 "--set", "agents.0.health=0.5", "--plot"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("preset", "seed", "steps", "t_final", "H_initial", "H_final",
                "mean_centroid_error_final", "max_centroid_error_final",
                "min_pairwise_distance", "collisions", "obstacle_intrusions", "H_at_times"):
        assert key in summary
    assert summary["seed"] == 3 and summary["steps"] == 30
    assert summary["H_final"] < summary["H_initial"]
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows) == 31 and float(rows[0]["t"]) == 0.0
    assert float(rows[-1]["H"]) == pytest.approx(summary["H_final"], rel=1e-8)
    traj = list(csv.DictReader((out / "trajectory.csv").open()))
    assert len(traj) == 31 * 3 and set(traj[0]) >= {"t", "agent", "x", "y", "z", "yaw", "vx"}
    for png in ("trajectories.png", "cost.png", "distances.png"):
        assert (out / png).stat().st_size > 1000
    assert "tiny seed 3" in capsys.readouterr().out


def test_sweep_writes_per_seed_summaries_and_mean_h(scenario_file, tmp_path):
    out = tmp_path / "sw"
    assert main(["sweep", str(scenario_file), "--seeds", "3", "--jobs", "1", "--out", str(out),
                 "--t-final", "1"]) == 0
    summaries = json.loads((out / "summaries.json").read_text())
    assert [s["seed"] for s in summaries] == [0, 1, 2]
    rows = list(csv.DictReader((out / "mean_H.csv").open()))
    assert len(rows) == 11
    mean0 = sum(s["H_initial"] for s in summaries) / 3
    assert float(rows[0]["mean_H"]) == pytest.approx(mean0, rel=1e-8)


def test_sweep_in_parallel_processes_matches_serial(scenario_file, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    main(["sweep", str(scenario_file), "--seeds", "2", "--jobs", "1", "--out", str(a),
          "--t-final", "0.5"])
    main(["sweep", str(scenario_file), "--seeds", "2", "--jobs", "2", "--out", str(b),
          "--t-final", "0.5"])
    assert (a / "mean_H.csv").read_text() == (b / "mean_H.csv").read_text()


@pytest.mark.parametrize(("argv", "message"), [
    (["run", "no-such-preset", "--out", "x"], "no such file or preset"),
    (["run", "{scenario}", "--out", "x", "--set", "partition.kind=bogus"], "partition.kind"),
    (["run", "{scenario}", "--out", "x", "--set", "nosuch=1"], "nosuch: no such field"),
    (["run", "{scenario}", "--out", "x", "--set", "agents.0.health=1.5"], "health"),
    (["run", "{scenario}", "--out", "x", "--t-final", "-1"], "--t-final"),
    (["run", "{scenario}"], "--out"),
    (["partition-demo", "--n", "0"], "--n"),
    (["bogus"], "invalid choice"),
])
def test_bad_input_gets_one_line_and_exit_code_2(argv, message, scenario_file, tmp_path):
    argv = [a.replace("{scenario}", str(scenario_file)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "server.cli", *argv], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_bad_scenario_file_names_the_field(tmp_path):
    bad = dict(SCENARIO, agents=[{"model": "single", "alpha": -1}])
    path = tmp_path / "bad.yaml"
    import yaml

    path.write_text(yaml.safe_dump(bad))
    proc = subprocess.run([sys.executable, "-m", "server.cli", "run", str(path), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and "agents.0.alpha" in proc.stderr
    path.write_text("field: [unclosed")
    proc = subprocess.run([sys.executable, "-m", "server.cli", "run", str(path), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and "not valid YAML" in proc.stderr


def test_sweep_ch6_sim_writes_the_table2_comparison(tmp_path):
    """`covcon sweep ch6-sim` also runs every Table 2 variant and the no-search baseline on
    the same seeds (short runs here: the table keeps the report times up to t_final)."""
    out = tmp_path / "t2"
    assert main(["sweep", "ch6-sim", "--seeds", "2", "--jobs", "1", "--t-final", "40",
                 "--out", str(out), "--plot"]) == 0
    assert (out / "table2_mean_H.png").stat().st_size > 0
    text = (out / "table2.txt").read_text()
    for label in ("no limit", "200 m", "100 m", "75 m", "heterogeneous", "nosearch"):
        assert label in text
    assert "relative gain of search" in text and "t=240 s" not in text
    data = json.loads((out / "table2.json").read_text())
    assert data["75 m"]["preset"] == "ch6-sim-range75" and data["75 m"]["seeds"] == [0, 1]
    # the "no limit" row is the ch6-sim sweep itself, not a second run
    summaries = json.loads((out / "summaries.json").read_text())
    assert data["no limit"]["H_at_times"] == [s["H_at_times"] for s in summaries]
    with (out / "table2_mean_H.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][1] == "mean_H[no limit]" and len(rows[0]) == 1 + 2 * 6
    assert float(rows[-1][0]) == pytest.approx(40.0)


@pytest.mark.parametrize("cmd", [["agent", "--id", "a1", "--model", "single"],
                                 ["swarm", "--count", "2", "--distributed"]])
def test_vehicles_without_a_console_get_one_line_not_a_traceback(cmd, capsys):
    from .conftest import free_port

    code = main([*cmd, "--fleet", "f", "--connect", f"tcp/127.0.0.1:{free_port()}"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("covcon: error: zenoh:") and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
