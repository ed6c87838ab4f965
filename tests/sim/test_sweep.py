"""Grid sweeps in this process: grid points, failed runs recorded, resume, statistics."""

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from covcon import sim

TINY = {
    "name": "tiny",
    "field": {"rectangle": [0, 0, 4, 4]},
    "density": {"peaks": [{"mean": [1, 1], "sigma": 0.8}]},
    "agents": [{"model": "single"}, {"model": "single"}, {"model": "double"}],
    "gains": {"k1": 2.0, "k2": 2.0},
    "dt": 0.1,
    "t_final": 1.0,
    "report_times": [0, 0.5],
}
GRID = {"gains.k1": [1.0, 3.0], "partition.kind": ["voronoi", "gv"]}


@pytest.fixture(scope="module")
def tiny():
    return sim.parse_scenario(TINY)


@pytest.fixture(scope="module")
def serial(tiny):
    """The 2 x 2 grid x 2 seeds, run in this process."""
    return sim.grid_sweep(tiny, GRID, [0, 1], jobs=1)


def test_grid_points_are_the_cartesian_product_first_path_slowest(tiny):
    points = sim.expand_grid(tiny, GRID)
    assert [p.values for p in points] == [
        {"gains.k1": 1.0, "partition.kind": "voronoi"},
        {"gains.k1": 1.0, "partition.kind": "gv"},
        {"gains.k1": 3.0, "partition.kind": "voronoi"},
        {"gains.k1": 3.0, "partition.kind": "gv"}]
    assert [p.index for p in points] == [0, 1, 2, 3]
    assert points[3].scenario.gains.k1 == 3.0 and points[3].scenario.partition.kind == "gv"
    assert len({p.key for p in points}) == 4
    # the key names the scenario and t_final: the same point with another t_final differs
    assert sim.expand_grid(tiny, GRID, t_final=0.5)[0].key != points[0].key
    (only,) = sim.expand_grid(tiny, {})
    assert only.values == {} and only.scenario == tiny


@pytest.mark.parametrize(("grid", "message"), [
    ({"nosuch": [1, 2]}, "grid nosuch=1: nosuch: no such field"),
    ({"agents.7.health": [0.5]}, "grid agents.7.health=0.5: agents.7"),
    ({"gains.k1": [1.0], "agents.0.health": [0.5, 1.5]}, "grid agents.0.health=1.5: "),
    ({"gains.k1": []}, "grid gains.k1: no values"),
])
def test_a_bad_grid_is_refused_naming_its_path(tiny, grid, message):
    with pytest.raises(sim.ScenarioError, match="^" + message.replace(".", r"\.")):
        sim.grid_sweep(tiny, grid, [0], jobs=1)


def test_each_run_matches_a_plain_run_of_its_point(tiny, serial):
    assert len(serial.runs) == 8 and not serial.failed and serial.resumed == 0
    assert [(r.point, r.seed) for r in serial.runs] == [(p, s) for p in range(4) for s in (0, 1)]
    rec = serial.runs[5]  # point 2 (k1 = 3, voronoi), seed 1
    res = sim.simulate(tiny.with_overrides({"gains.k1": 3.0, "partition.kind": "voronoi"}),
                       seed=1)
    assert rec.values == {"gains.k1": 3.0, "partition.kind": "voronoi"}
    assert rec.summary == res.summary()
    np.testing.assert_array_equal(rec.H, res.metrics["H"])
    np.testing.assert_array_equal(rec.t, res.t)
    # a higher gain converges faster: the grid really varies the scenario
    assert serial.runs[5].summary["H_final"] != serial.runs[1].summary["H_final"]


def test_point_stats_are_mean_and_std_over_the_points_runs(serial):
    stats = serial.stats()
    assert [s.point for s in stats] == [0, 1, 2, 3]
    for s in stats:
        recs = [r for r in serial.runs if r.point == s.point]
        finals = [r.summary["H_final"] for r in recs]
        assert s.runs == 2 and s.failed == 0 and s.values == recs[0].values
        assert s.metrics["H_final"] == pytest.approx((np.mean(finals), np.std(finals)))
        h05 = [r.summary["H_at_times"]["0.5"] for r in recs]
        assert s.H_at_times["0.5"] == pytest.approx((np.mean(h05), np.std(h05)))
        np.testing.assert_allclose(s.mean_H, np.mean([r.H for r in recs], axis=0))
        np.testing.assert_allclose(s.std_H, np.std([r.H for r in recs], axis=0))
        assert "seed" not in s.metrics and "stopped" not in s.metrics


def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tiny):
    # a start outside the field passes the schema but not the engine's build
    res = sim.grid_sweep(tiny, {"agents.0.p": [[1.0, 1.0], [10.0, 10.0]]}, [0, 1], jobs=1)
    assert [r.ok for r in res.runs] == [True, True, False, False]
    bad = res.failed[0]
    assert bad.summary is None and bad.t.size == 0
    assert bad.error.startswith("ScenarioError: ") and "outside the field" in bad.error
    stats = res.stats()
    assert (stats[0].runs, stats[0].failed, stats[1].runs, stats[1].failed) == (2, 0, 0, 2)
    assert np.isnan(stats[1].metrics.get("H_final", (np.nan, np.nan))[0])
    with pytest.raises(ValueError, match="2 of 2 runs failed"):
        res.seed_result(1)


def test_resume_runs_only_the_missing_pairs_and_gives_the_same_result(tiny, serial):
    # records read back from JSON (a journal) as an interrupted sweep left them
    kept = [sim.RunRecord.from_json(json.loads(json.dumps(r.to_json())))
            for r in serial.runs[:5]]
    ran = []
    res = sim.grid_sweep(tiny, GRID, [0, 1], jobs=1, done=kept, on_run=ran.append)
    assert res.resumed == 5 and [(r.point, r.seed) for r in ran] == [(2, 1), (3, 0), (3, 1)]
    for a, b in zip(res.runs, serial.runs, strict=True):
        assert (a.point, a.seed, a.summary) == (b.point, b.seed, b.summary)
        np.testing.assert_array_equal(a.H, b.H)
    # a third seed: only its runs; a changed scenario (t_final) matches nothing
    ran.clear()
    more = sim.grid_sweep(tiny, GRID, [0, 1, 2], jobs=1, done=res.runs, on_run=ran.append)
    assert more.resumed == 8 and sorted(r.seed for r in ran) == [2, 2, 2, 2]
    ran.clear()
    sim.grid_sweep(tiny, {"gains.k1": [1.0]}, [0], jobs=1, t_final=0.5, done=res.runs,
                   on_run=ran.append)
    assert len(ran) == 1
    # failed records are run again
    bad = sim.RunRecord(**{**vars(serial.runs[0]), "summary": None, "error": "boom"})
    ran.clear()
    sim.grid_sweep(tiny, {"gains.k1": [1.0], "partition.kind": ["voronoi"]}, [0], jobs=1,
                   done=[bad], on_run=ran.append)
    assert len(ran) == 1 and ran[0].ok


def test_seed_result_is_the_seeds_only_sweep(tiny):
    res = sim.grid_sweep(tiny, {}, [0, 1], jobs=1)
    plain = sim.sweep(tiny, [0, 1], jobs=1)
    one = res.seed_result()
    assert one.seeds == plain.seeds and one.summaries == plain.summaries
    np.testing.assert_array_equal(one.H, plain.H)


def test_cancel_stops_a_grid_sweep(tiny):
    cancel = threading.Event()
    ran = []

    def on_run(rec):
        ran.append(rec)
        cancel.set()

    with pytest.raises(sim.SweepCancelled):
        sim.grid_sweep(tiny, GRID, [0, 1], jobs=1, on_run=on_run, cancel=cancel)
    assert len(ran) == 1


def test_grid_sweep_files(serial, tmp_path):
    import csv

    from covcon.sim.report import plot_grid_sweep, write_grid_sweep

    write_grid_sweep(serial, tmp_path)
    rows = json.loads((tmp_path / "summaries.json").read_text())
    assert [(r["point"], r["seed"]) for r in rows] == [(p, s) for p in range(4) for s in (0, 1)]
    assert rows[2]["grid"] == {"gains.k1": 1.0, "partition.kind": "gv"}
    assert rows[2]["H_final"] == serial.runs[2].summary["H_final"] and rows[2]["error"] is None
    table = list(csv.DictReader((tmp_path / "summaries.csv").open()))
    assert table[2]["grid.partition.kind"] == "gv" and table[2]["seed"] == "0"
    assert float(table[2]["H_final"]) == rows[2]["H_final"]
    grid = list(csv.DictReader((tmp_path / "grid.csv").open()))
    stats = serial.stats()
    assert len(grid) == 4 and grid[3]["grid.gains.k1"] == "3.0" and grid[3]["runs"] == "2"
    assert float(grid[3]["H_final_mean"]) == pytest.approx(stats[3].metrics["H_final"][0])
    assert float(grid[3]["H_at_0.5_std"]) == pytest.approx(stats[3].H_at_times["0.5"][1])
    mean = list(csv.DictReader((tmp_path / "mean_H.csv").open()))
    assert len(mean) == 4 * 11 and mean[11]["point"] == "1" and mean[11]["t"] == "0"
    assert float(mean[-1]["mean_H"]) == pytest.approx(stats[3].mean_H[-1])
    files = plot_grid_sweep(serial, tmp_path)
    assert {f.name for f in files} == {"mean_H.png", "H_final_vs_gains.k1.png",
                                       "H_final_vs_partition.kind.png"}
    assert all(f.stat().st_size > 1000 for f in files)


def test_a_cluster_without_dask_names_the_extra(tiny, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if it were not installed
    with pytest.raises(ImportError, match=r"pip install covcon\[cluster\]"):
        sim.grid_sweep(tiny, {}, [0], cluster="local")
    with pytest.raises(ValueError, match="scheduler address"):
        sim.grid_sweep(tiny, {}, [0], cluster="somewhere")


POOL_PARENT = """
import multiprocessing as mp, os, time
from concurrent.futures import ProcessPoolExecutor
from covcon import sim
if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"),
                               initializer=sim.init_worker)
    print(pool.submit(os.getpid).result(), flush=True)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return not any(line.startswith("State:") and "Z" in line for line in f)
    except FileNotFoundError:
        return False


@pytest.mark.slow  # other processes (not in scripts/test --quick)
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_pool_workers_end_when_their_parent_is_killed(tmp_path):
    """A parent killed by SIGKILL (no clean-up runs) leaves no engine worker behind."""
    script = tmp_path / "parent.py"
    script.write_text(POOL_PARENT)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        worker = int(proc.stdout.readline())
        assert _alive(worker)
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 15
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(worker)
