"""Grid sweeps over REST: per grid point results, progress as runs end, cancel, bad grids,
and the Dask cluster that only the server's settings name (a real LocalCluster of 2 worker
processes on loopback, one for the module)."""

import time
from pathlib import Path

import distributed
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from covcon import sim
from covcon.server._settings import Settings
from covcon.server.api import create_app

from .conftest import settings, wait_for

GRID = {"gains.k1": [1, 3]}
BODY = {"preset": "ch3-s1", "count": 2, "t_final": 0.5, "jobs": 1, "grid": GRID}


@pytest.fixture(scope="module")
def expected():
    """BODY's sweep run here, in this process."""
    return sim.grid_sweep(sim.load_preset("ch3-s1"), GRID, [0, 1], jobs=1, t_final=0.5)


def _finished(client, sid, timeout=120):
    return wait_for(lambda: (s := client.get(f"/api/sweeps/{sid}").json())["status"]
                    not in ("queued", "running") and s, timeout=timeout)


def _check(out, expected):
    """``out`` (a finished sweep's GET) has ``expected``'s runs and point statistics."""
    assert out["status"] == "finished" and out["error"] is None
    assert (out["total"], out["done"], out["failed"], out["grid"]) == (4, 4, 0, GRID)
    rows = out["results"]
    assert [(r["point"], r["grid"], r["seed"]) for r in rows] == [
        (r.point, r.values, r.seed) for r in expected.runs]
    for row, rec in zip(rows, expected.runs, strict=True):
        assert {k: row[k] for k in rec.summary if k != "seed"} == {
            k: v for k, v in rec.summary.items() if k != "seed"}  # exact floats
    for point, stats in zip(out["points"], expected.stats(), strict=True):
        assert point["values"] == stats.values and (point["runs"], point["failed"]) == (2, 0)
        assert point["metrics"]["H_final"] == dict(zip(("mean", "std"),
                                                       stats.metrics["H_final"], strict=True))
        assert point["H_at_times"]["0"]["mean"] == stats.H_at_times["0"][0]
        assert point["mean"]["mean_H"] == stats.mean_H.tolist()
    assert out["mean"] is None  # two points: no single mean curve


def test_a_grid_sweep_over_rest_gives_per_point_results(client, expected):
    r = client.post("/api/sweeps", json=BODY)
    assert r.status_code == 201, r.text
    assert (r.json()["total"], r.json()["grid"]) == (4, GRID)
    out = _finished(client, r.json()["id"])
    _check(out, expected)
    listed = {s["id"]: s for s in client.get("/api/sweeps").json()}
    assert listed[out["id"]]["points"] == out["points"]
    # a sweep without a grid keeps its single mean curve
    one = _finished(client, client.post("/api/sweeps", json={**BODY, "grid": {}}).json()["id"])
    assert len(one["points"]) == 1 and len(one["mean"]["t"]) == 11
    assert one["points"][0]["mean"]["mean_H"] == one["mean"]["mean_H"]


@pytest.mark.parametrize(("change", "loc", "words"), [
    ({"grid": {"nosuch": [1, 2]}}, ["body", "grid"], "nosuch: no such field"),
    ({"grid": {"agents.0.health": [0.5, 3]}}, ["body", "grid"], "agents.0.health=3"),
    ({"grid": {"gains.k1": []}}, ["body", "grid", "gains.k1"], "at least 1"),
    ({"grid": {"gains.k1": list(range(1, 101))}, "count": 101}, ["body"], "at most 10000"),
    ({"seeds": [1, 1], "count": None}, ["body"], "seeds repeat"),
    ({"cluster": "tcp://10.0.0.1:8786"}, ["body", "cluster"], "Extra inputs"),
])
def test_a_bad_grid_or_a_cluster_in_the_request_is_422_naming_the_field(client, change, loc,
                                                                         words):
    body = {k: v for k, v in {**BODY, **change}.items() if v is not None}
    r = client.post("/api/sweeps", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"] == loc and words in d["msg"] for d in detail), detail
    assert client.get("/api/sweeps").json() == []


def test_progress_and_points_stream_in_as_runs_end_and_cancel_keeps_them(client):
    # runs long enough (400 steps each, ~18 x 0.5 s on two workers) that the sweep is
    # still running when two have ended: 40-step runs all ended within one poll
    body = {**BODY, "count": 6, "t_final": 20, "grid": {"gains.k1": [1, 2, 3]}}
    sid = client.post("/api/sweeps", json=body).json()["id"]
    mid = wait_for(lambda: (s := client.get(f"/api/sweeps/{sid}").json())["done"] >= 2
                   and s, timeout=120)
    assert mid["status"] == "running" and mid["done"] < mid["total"] == 18
    assert len(mid["results"]) == mid["done"] == sum(p["runs"] for p in mid["points"])
    assert mid["points"][0]["metrics"]["H_final"]["mean"] is not None
    r = client.post(f"/api/sweeps/{sid}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert len(r.json()["results"]) >= mid["done"]  # the runs that had ended stay


def test_sweep_cluster_setting(monkeypatch, tmp_path):
    for bad in ("bogus", "tcp://", "local; rm -rf /"):
        with pytest.raises(ValidationError, match="sweep_cluster"):
            settings(tmp_path, sweep_cluster=bad)
    assert settings(tmp_path, sweep_cluster="tcp://10.1.2.3:8786").sweep_cluster
    monkeypatch.setenv("COVCON_SWEEP_CLUSTER", "local")
    assert Settings().sweep_cluster == "local"
    monkeypatch.setattr("importlib.util.find_spec", lambda name: None)
    with pytest.raises(ValidationError, match=r"pip install covcon\[cluster\]"):
        Settings()


@pytest.mark.slow  # Dask worker processes (not in scripts/test --quick)
def test_a_grid_sweep_on_the_servers_dask_cluster(cluster, tmp_path, expected):
    address, dask = cluster
    with TestClient(create_app(settings(tmp_path, sweep_cluster=address))) as client:
        with distributed.get_task_stream(client=dask) as stream:  # (read at its exit)
            out = _finished(client, client.post("/api/sweeps", json=BODY).json()["id"])
        _check(out, expected)  # the same bits as in this process
        assert len({t["key"] for t in stream.data
                    if str(t["key"]).startswith("covcon-run-")}) == 4

        long = {**BODY, "count": 4, "t_final": 5}
        sid = client.post("/api/sweeps", json=long).json()["id"]
        wait_for(lambda: any(dask.processing().values()), timeout=60)
        r = client.post(f"/api/sweeps/{sid}/cancel")
        assert r.json()["status"] == "cancelled"
        # the scheduler drops the sweep's tasks (a running one ends on its worker, unused)
        end = time.monotonic() + 30
        while time.monotonic() < end and dask.run_on_scheduler(
                lambda dask_scheduler: [k for k in dask_scheduler.tasks
                                        if str(k).startswith("covcon-run-")]):
            time.sleep(0.1)
        assert not dask.run_on_scheduler(
            lambda dask_scheduler: [k for k in dask_scheduler.tasks
                                    if str(k).startswith("covcon-run-")])


@pytest.mark.slow  # Dask worker processes (not in scripts/test --quick)
def test_ctrl_c_on_a_local_cluster_sweep_leaves_no_process(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    from .conftest import ROOT
    from .test_shutdown import alive, descendants, foreground, workers

    proc = subprocess.Popen(
        [sys.executable, "-m", "covcon", "sweep", "ch3-s1", "--seeds", "4", "--jobs", "2",
         "--t-final", "100000", "--cluster", "local", "--out", str(tmp_path / "out")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=foreground)

    def sigint_ignored(pid: int) -> bool:
        status = Path(f"/proc/{pid}/status").read_text()
        return bool(int(status.split("SigIgn:")[1].split()[0], 16) & 1 << signal.SIGINT - 1)

    try:
        # the cluster is up once covcon handles Ctrl-C again (ignored while it starts)
        wait_for(lambda: len(workers(proc.pid)) >= 2 and not sigint_ignored(proc.pid),
                 timeout=90)
        time.sleep(1.0)  # into the runs
        below = descendants(proc.pid)
        assert all(sigint_ignored(pid) for pid in workers(proc.pid))  # inherited
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and err.strip() == "covcon: interrupted"
    wait_for(lambda: not alive(below), timeout=20)
