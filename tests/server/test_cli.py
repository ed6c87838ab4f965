"""The covcon command line: outputs, and one-line errors with exit code 2."""

import csv
import json
import subprocess
import sys

import pytest

from covcon.server.cli import main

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


@pytest.mark.slow  # worker processes (not in scripts/test --quick)
def test_sweep_in_parallel_processes_matches_serial(scenario_file, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    main(["sweep", str(scenario_file), "--seeds", "2", "--jobs", "1", "--out", str(a),
          "--t-final", "0.5"])
    main(["sweep", str(scenario_file), "--seeds", "2", "--jobs", "2", "--out", str(b),
          "--t-final", "0.5"])
    assert (a / "mean_H.csv").read_text() == (b / "mean_H.csv").read_text()


@pytest.mark.slow  # another process (not in scripts/test --quick)
@pytest.mark.parametrize(("argv", "message"), [
    (["run", "no-such-preset", "--out", "x"], "no such file or preset"),
    (["run", "{scenario}", "--out", "x", "--set", "partition.kind=bogus"], "partition.kind"),
    (["run", "{scenario}", "--out", "x", "--set", "nosuch=1"], "nosuch: no such field"),
    (["run", "{scenario}", "--out", "x", "--set", "agents.0.health=1.5"], "health"),
    (["run", "{scenario}", "--out", "x", "--t-final", "-1"], "--t-final"),
    (["run", "{scenario}"], "--out"),
    (["partition-demo", "--n", "0"], "--n"),
    (["bogus"], "invalid choice"),
    (["sweep", "{scenario}", "--out", "x", "--grid", "nosuch=1,2"], "nosuch: no such field"),
    (["sweep", "{scenario}", "--out", "x", "--grid", "agents.0.health=0.5,7"], "health"),
    (["sweep", "{scenario}", "--out", "x", "--grid", "gains.k1"], "expected PATH=V1,V2"),
    (["sweep", "{scenario}", "--out", "x", "--grid", "dt=0.1", "--grid", "dt=0.2"],
     "--grid dt: given twice"),
    (["sweep", "{scenario}", "--out", "x", "--cluster", "bogus"], "--cluster"),
    (["serve", "--sweep-cluster", "bogus"], "--sweep-cluster"),
    (["sweep", "ch3-s1", "--out", "x", "--seeds", "0"], "--seeds: expected an integer >= 1"),
    (["serve", "--hold-timeout", "nan"], "--hold-timeout"),
    (["partition-demo", "--kind", "bogus"], "--kind: invalid choice"),
    (["agent", "--fleet", "f", "--id", "a", "--model", "qball"], "--model: invalid choice"),
    (["swarm", "--fleet", "f", "--count", "0"], "--count"),
])
def test_bad_input_gets_one_line_and_exit_code_2(argv, message, scenario_file, tmp_path):
    argv = [a.replace("{scenario}", str(scenario_file)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "covcon", *argv], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.startswith("covcon: error: ") and "Traceback" not in proc.stderr
    assert message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


#: flags that users script against, by subcommand
HELP_FLAGS = {
    "partition-demo": ["--n", "--kind", "--seed", "--radius", "--resolution"],
    "serve": ["--host", "--port", "--db", "--preset", "--no-default-run", "--no-viser",
              "--no-zenoh", "--zenoh-listen", "--zenoh-config", "--max-sweeps",
              "--sweep-cluster", "--foxglove"],
    "agent": ["--fleet", "--id", "--model", "--p", "--connect", "--distributed", "--rate",
              "--duration"],
    "swarm": ["--fleet", "--count", "--model", "--connect", "--zenoh-config", "--distributed"],
    "presets": [],
    "run": ["PRESET_OR_FILE", "--out", "--seed", "--set", "--t-final", "--plot"],
    "sweep": ["PRESET_OR_FILE", "--out", "--seeds", "--grid", "--jobs", "--cluster", "--plot"],
    "export": ["RUN_ID", "--mcap", "--epoch", "--scene-hz", "--no-scene", "--db"],
}


@pytest.mark.parametrize("command", [None, *HELP_FLAGS])
def test_help_exits_0_and_lists_the_flags(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"] if command else ["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: covcon {command or ''}".rstrip())
    expected = HELP_FLAGS[command] if command else list(HELP_FLAGS)  # covcon: the subcommands
    for word in expected:
        assert word in out, word


@pytest.mark.slow  # another process (not in scripts/test --quick)
def test_python_m_covcon_server_cli_is_the_covcon_command():
    proc = subprocess.run([sys.executable, "-m", "covcon.server.cli", "presets", "--help"],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.startswith("usage: covcon presets")


@pytest.mark.slow  # another process (not in scripts/test --quick)
def test_bad_scenario_file_names_the_field(tmp_path):
    bad = dict(SCENARIO, agents=[{"model": "single", "alpha": -1}])
    path = tmp_path / "bad.yaml"
    import yaml

    path.write_text(yaml.safe_dump(bad))
    proc = subprocess.run([sys.executable, "-m", "covcon", "run", str(path), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and "agents.0.alpha" in proc.stderr
    path.write_text("field: [unclosed")
    proc = subprocess.run([sys.executable, "-m", "covcon", "run", str(path), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and "not valid YAML" in proc.stderr


@pytest.mark.slow  # the chapter 6 sweep: tens of seconds (not in scripts/test --quick)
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


GRID_ARGS = ["--grid", "gains.k1=1,3", "--grid", "partition.kind=voronoi,gv", "--seeds", "2",
             "--t-final", "1"]


def test_grid_values_are_json_lists_keep_their_commas_bare_words_are_strings():
    from covcon.server.cli._sweep import parse_grid

    assert parse_grid(["agents.0.p=[1, 2],[3.5, 4]", "partition.kind=gv,gmw",
                       "agents.1.health=0.5, 1", "x=true,null"]) == {
        "agents.0.p": [[1, 2], [3.5, 4]], "partition.kind": ["gv", "gmw"],
        "agents.1.health": [0.5, 1], "x": [True, None]}


def test_grid_sweep_writes_its_tables_and_resumes_where_it_stopped(scenario_file, tmp_path,
                                                                   capsys):
    out = tmp_path / "grid"
    argv = ["sweep", str(scenario_file), *GRID_ARGS, "--jobs", "1", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "4 grid points x 2 seeds = 8 runs in" in printed
    assert 'gains.k1=3, partition.kind="gv": H_final' in printed
    rows = json.loads((out / "summaries.json").read_text())
    assert [(r["point"], r["seed"]) for r in rows] == [(p, s) for p in range(4) for s in (0, 1)]
    assert rows[7]["grid"] == {"gains.k1": 3, "partition.kind": "gv"}
    grid = list(csv.DictReader((out / "grid.csv").open()))
    assert [g["grid.partition.kind"] for g in grid] == ["voronoi", "gv"] * 2
    finals = [r["H_final"] for r in rows[6:]]
    assert float(grid[3]["H_final_mean"]) == pytest.approx(sum(finals) / 2, rel=1e-9)
    assert len(list(csv.DictReader((out / "mean_H.csv").open()))) == 4 * 11
    sweep = json.loads((out / "sweep.json").read_text())
    assert (sweep["points"], sweep["runs"], sweep["resumed"], sweep["failed"]) == (4, 8, 0, 0)
    first = (out / "summaries.json").read_text()

    # interrupted after 5 runs, the 6th line cut short by the kill
    journal = out / "runs.jsonl"
    lines = journal.read_text().splitlines()
    journal.write_text("\n".join(lines[:5]) + "\n" + lines[5][:40])
    assert main(argv) == 0
    assert "8 runs, 5 already in" in capsys.readouterr().out
    assert (out / "summaries.json").read_text() == first  # the same runs, to the bit
    assert len(journal.read_text().splitlines()) == 5 + 1 + 3
    # all there: nothing runs; a third seed runs only its 4
    assert main(argv) == 0
    assert "8 runs, 8 already in" in capsys.readouterr().out
    assert main([*argv, "--seeds", "3"]) == 0
    assert "12 runs, 8 already in" in capsys.readouterr().out
    assert len(journal.read_text().splitlines()) == 5 + 1 + 3 + 4


@pytest.mark.slow  # worker processes (not in scripts/test --quick)
def test_sweep_on_a_local_dask_cluster_gives_the_pools_files(scenario_file, tmp_path):
    """``--cluster local``: a LocalCluster of 2 worker processes on loopback."""
    a, b = tmp_path / "pool", tmp_path / "dask"
    assert main(["sweep", str(scenario_file), *GRID_ARGS, "--jobs", "1", "--out", str(a)]) == 0
    assert main(["sweep", str(scenario_file), *GRID_ARGS, "--jobs", "2", "--cluster", "local",
                 "--out", str(b), "--plot"]) == 0
    for name in ("summaries.json", "summaries.csv", "grid.csv", "mean_H.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    assert json.loads((b / "sweep.json").read_text())["cluster"] == "local"
    for png in ("mean_H.png", "H_final_vs_gains.k1.png", "H_final_vs_partition.kind.png"):
        assert (b / png).stat().st_size > 1000


def test_a_failed_run_is_recorded_and_the_sweep_exits_1(scenario_file, tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["sweep", str(scenario_file), "--grid", "agents.0.p=[1,1],[10,10]",
                 "--seeds", "2", "--jobs", "1", "--t-final", "0.5", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "2 of 4 runs failed" in err and "outside the field" in err
    rows = list(csv.DictReader((out / "summaries.csv").open()))
    assert [bool(r["error"]) for r in rows] == [False, False, True, True]
    assert rows[0]["H_final"] and not rows[2]["H_final"]


def test_a_cluster_without_dask_is_one_line_naming_the_extra(scenario_file, tmp_path,
                                                             monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if it were not installed
    assert main(["sweep", str(scenario_file), "--seeds", "1", "--cluster", "local",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install covcon[cluster]" in err


def test_the_sweep_progress_line_has_done_total_failed_and_an_eta():
    from covcon.server.cli._common import SweepProgress, duration

    bar = SweepProgress("sweep tiny")
    assert bar.line(0, 8).endswith("0/8 runs, ETA ?")
    bar.t0 -= 10.0  # 10 s for 4 runs: 4 more take about 10 s
    bar.failed = 1
    line = bar.line(4, 8)
    assert "[############             ] 4/8 runs, 1 failed, ETA 10s" in line
    assert (duration(59.6), duration(125), duration(3 * 3600 + 61)) == ("1m00s", "2m05s",
                                                                         "3h01m")
