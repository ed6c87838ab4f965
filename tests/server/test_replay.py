"""Replay (issue 30): a stored run epoch re-simulated from its scenario, seed and edits.
Replayed positions equal the stored trajectory exactly, a frame's cells equal what GET
/cells gave live at that step, GET /frame's errors, and an old (schema 1) file opens."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.replay import Replay, UnknownRun, UnknownStep
from covcon.server.store import SCHEMA_VERSION, Store

from .conftest import settings


def _step(c, rid: str, n: int) -> None:
    c.post(f"/api/runs/{rid}/step", json={"steps": n}).raise_for_status()


def _edited_run(c, scenario: dict) -> tuple[str, dict[int, dict]]:
    """A run of ``scenario`` stepped with health, link, density, partition and hold edits
    between the steps; returns its id and GET /cells as it was live at some steps."""
    rid = c.post("/api/runs", json={"scenario": scenario, "speed": "max"}).json()["id"]
    cells: dict[int, dict] = {}
    _step(c, rid, 6)
    c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.3}).raise_for_status()
    _step(c, rid, 5)
    cells[11] = c.get(f"/api/runs/{rid}/cells").json()  # (a frame shows a step's edits:
    _step(c, rid, 1)                                     # none at the steps compared)
    c.put(f"/api/runs/{rid}/links/a0/a2", json={"delay": 0.2}).raise_for_status()
    _step(c, rid, 5)
    c.put(f"/api/runs/{rid}/density", json={"peaks": [{"mean": [5, 5], "sigma": 2.0}]}
          ).raise_for_status()
    _step(c, rid, 4)
    cells[21] = c.get(f"/api/runs/{rid}/cells").json()
    cells[21]["density"] = c.get(f"/api/runs/{rid}/density").json()
    _step(c, rid, 1)
    c.put(f"/api/runs/{rid}/partition", json={"kind": "gv"}).raise_for_status()
    _step(c, rid, 4)
    cells[26] = c.get(f"/api/runs/{rid}/cells").json()
    _step(c, rid, 1)
    c.post(f"/api/runs/{rid}/agents/a3/hold").raise_for_status()
    _step(c, rid, 3)
    return rid, cells


def _stored_xy(store: Store, rid: str, epoch: int = 0) -> dict[int, np.ndarray]:
    out: dict[int, list] = {}
    for r in store.trajectory(rid, epoch):
        out.setdefault(r["step"], []).append((r["x"], r["y"], r["vx"], r["vy"]))
    return {k: np.array(v, dtype=np.float32) for k, v in out.items()}


def test_replayed_frames_equal_the_stored_trajectory_and_the_live_cells(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid, live_cells = _edited_run(c, small)
        events = c.get(f"/api/runs/{rid}/events").json()
        assert [(e["kind"], e["step"]) for e in events if e["kind"] not in ("step",)] == [
            ("agent", 6), ("link", 12), ("density", 17), ("partition", 22), ("hold", 27)]
        assert {e["epoch"] for e in events} == {0}
        store = Store(tmp_path / "covcon.sqlite")
        try:
            stored = _stored_xy(store, rid)
            rp = Replay(store, rid)
            assert rp.last == 30 and len(stored) == 31
            seen = 0
            for f in rp.frames():
                got = np.array([[*a.p, *a.v] for a in f.state.agents], dtype=np.float32)
                assert np.array_equal(got, stored[f.step]), f.step
                assert len(f.cells) == 4 and f.kept_every == 1
                seen += 1
            assert seen == 31
            # random access (from checkpoints) gives the same, and the stored metrics
            metrics = {m["step"]: m for m in store.metrics(rid, 0)}
            for k in (25, 3, 19, 0, 30, 9):  # (steps without an edit: H as stored)
                f = rp.frame(k)
                got = np.array([[*a.p, *a.v] for a in f.state.agents], dtype=np.float32)
                assert np.array_equal(got, stored[k]), k
                assert f.state.H == metrics[k]["H"]
            assert rp.frame(27).state.agents[3].mode == "hold"
            assert rp.frame(26).state.agents[3].mode == "track"
            assert rp.frame(22).state.partition.kind == "gv"
            assert [e.kind for e in rp.frame(17).events][:1] == ["density"]
        finally:
            store.close()
        # GET /frame: the state's fields and the cells GET /cells gave live at that step
        for k, want in live_cells.items():
            got = c.get(f"/api/runs/{rid}/frame", params={"step": k}).json()
            assert got["step"] == k and got["epoch"] == 0
            assert got["cells"]["boundaries"] == want["boundaries"], k
            assert got["cells"]["agents"] == want["agents"]
        got = c.get(f"/api/runs/{rid}/frame", params={"step": 21, "density": "true"}).json()
        want = live_cells[21]["density"]  # (the edited peak's, as GET /density gave it)
        assert {k: got["density"][k] for k in ("extent", "shape", "values", "max")} == {
            k: want[k] for k in ("extent", "shape", "values", "max")}
        assert "maps" not in got
        assert c.get(f"/api/runs/{rid}/state").json()["step"] == 30  # the run is untouched


def test_frame_errors_are_404_and_422_never_500(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        _step(c, rid, 3)
        url = f"/api/runs/{rid}/frame"
        assert c.get(url, params={"step": 3}).status_code == 200
        assert c.get("/api/runs/nosuchrun/frame", params={"step": 0}).status_code == 404
        assert c.get(url, params={"step": 4}).status_code == 404
        assert c.get(url, params={"step": 0, "epoch": 1}).status_code == 404
        for bad in ({}, {"step": -1}, {"step": "x"}, {"step": 0, "epoch": -2},
                    {"step": 2**63}):
            r = c.get(url, params=bad)
            assert r.status_code == 422, bad
            assert r.json()["detail"][0]["loc"][-1] in ("step", "epoch")
        fork = f"/api/runs/{rid}/fork"
        assert c.post("/api/runs/nosuchrun/fork", json={"step": 0}).status_code == 404
        assert c.post(fork, json={"step": 9}).status_code == 404
        assert c.post(fork, json={"step": -1}).status_code == 422
        assert c.post(fork, json={"steps": 1}).status_code == 422


def test_a_stored_only_run_replays_after_a_restart_and_after_a_reset(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        _step(c, rid, 4)
        c.put(f"/api/runs/{rid}/controller", json={"law": "normalised"}).raise_for_status()
        _step(c, rid, 4)
        c.post(f"/api/runs/{rid}/reset").raise_for_status()
        _step(c, rid, 2)
    with TestClient(create_app(settings(tmp_path))) as c:  # a new server: stored only
        r = c.get(f"/api/runs/{rid}/frame", params={"step": 8, "epoch": 0})
        assert r.status_code == 200 and r.json()["controller"]["law"] == "normalised"
        assert r.json()["status"] == "stopped"  # (the run as it is now: stopped at exit)
        assert c.get(f"/api/runs/{rid}/frame", params={"step": 2}).json()["epoch"] == 1
        assert c.get(f"/api/runs/{rid}/frame", params={"step": 3}).status_code == 404
    store = Store(tmp_path / "covcon.sqlite")
    try:
        stored = _stored_xy(store, rid, 0)
        f = Replay(store, rid, epoch=0).frame(8)
        assert np.array_equal(np.array([[*a.p, *a.v] for a in f.state.agents],
                                       dtype=np.float32), stored[8])
        with pytest.raises(UnknownRun):
            Replay(store, rid, epoch=5)
        with pytest.raises(UnknownStep):
            Replay(store, rid).frame(3)
    finally:
        store.close()


def test_a_schema_1_file_opens_and_its_runs_replay(tmp_path, small):
    """An old file (no event epoch / step, no parent columns, no commands) migrates to the
    newest schema; replay infers each edit's epoch from the resets and its step from t."""
    db = tmp_path / "covcon.sqlite"
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        _step(c, rid, 5)
        c.patch(f"/api/runs/{rid}/agents/a2", json={"health": 0.5}).raise_for_status()
        _step(c, rid, 5)
    store = Store(db)
    want = _stored_xy(store, rid)
    store.close()
    # make it a schema 1 file: the columns schema 2 added gone, and schema 3's table
    con = sqlite3.connect(db)
    con.execute("DROP TABLE commands")
    for table, col in (("events", "epoch"), ("events", "step"), ("runs", "parent"),
                       ("runs", "parent_epoch"), ("runs", "parent_step")):
        con.execute(f"ALTER TABLE {table} DROP COLUMN {col}")
    con.execute("UPDATE schema_version SET version = 1")
    con.commit()
    con.close()
    store = Store(db)
    try:
        assert store.schema_version() == SCHEMA_VERSION == 3
        assert store.commands(rid, 0) == []
        assert store.run_summary(rid)["parent"] is None
        assert {e["step"] for e in store.events(rid)} == {None}
        f = Replay(store, rid).frame(10)
        assert f.state.agents[2].health == 0.5
        assert np.array_equal(np.array([[*a.p, *a.v] for a in f.state.agents],
                                       dtype=np.float32), want[10])
    finally:
        store.close()


def test_a_live_runs_new_steps_and_edits_replay_and_so_does_a_silent_external_agent(
        tmp_path, small):
    """Frames of a live run follow what it stores (a replay refreshed after more steps and
    edits); an agent made external whose vehicle never spoke keeps its state, as live."""
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        _step(c, rid, 5)
        assert c.get(f"/api/runs/{rid}/frame", params={"step": 5}).status_code == 200
        c.patch(f"/api/runs/{rid}/agents/a0", json={"source": "external"}).raise_for_status()
        _step(c, rid, 4)
        c.patch(f"/api/runs/{rid}/agents/a2", json={"faulty": True, "delay": 0.1}
                ).raise_for_status()
        _step(c, rid, 4)
        got = c.get(f"/api/runs/{rid}/frame", params={"step": 13}).json()  # refreshed
        store = Store(tmp_path / "covcon.sqlite")
        try:
            stored = _stored_xy(store, rid)
            assert np.array_equal(np.array([[*a["p"], *a["v"]] for a in got["agents"]],
                                           dtype=np.float32), stored[13])
            assert got["agents"][0]["source"] == "external" and got["agents"][2]["faulty"]
            rp = Replay(store, rid)
            for f in rp.frames(every=2, start=1):
                assert np.array_equal(np.array([[*a.p, *a.v] for a in f.state.agents],
                                               dtype=np.float32), stored[f.step]), f.step
        finally:
            store.close()


def test_numba_threads_change_no_number_a_replay_reproduces():
    """Replay holds only if the thread count (fitted to the load, live) changes nothing:
    the raster kernels sum over fixed chunks in a fixed order (sim/_threads.py)."""
    import numba

    from covcon import sim
    from covcon.server.replay import Resim

    most = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    if most < 2:
        pytest.skip("one numba thread only")
    sc = sim.Scenario.model_validate({
        "name": "threads", "field": {"rectangle": [0, 0, 20, 20]},
        "density": {"peaks": [{"mean": [5, 5], "sigma": 2.0}, {"mean": [15, 12], "sigma": 2.5}]},
        "agents": [{"model": "double"}] * 40, "placement": {"kind": "random"},
        "partition": {"kind": "gmw"}, "dt": 0.02, "t_final": 1})
    before = numba.get_num_threads()
    out = []
    try:
        for threads in (1, min(most, 4)):
            numba.set_num_threads(threads)
            rs = Resim(sc, 3, [])
            rs.run_to(15)
            obs = rs.observe()
            assert obs.cells is not None and obs.cells.labels is not None
            out.append((obs.positions.copy(), obs.cells.labels.copy(), dict(rs.runner.metrics)))
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
    assert out[0][2] == out[1][2]


def test_a_mission_frame_has_the_live_maps_search_and_positions(tmp_path):
    """ch6-sim: a frame's probability maps and search side are those GET /maps and GET
    /state gave live at that step."""
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"preset": "ch6-sim", "speed": "max"}).json()["id"]
        _step(c, rid, 5)
        live_maps = c.get(f"/api/runs/{rid}/maps").json()
        live = c.get(f"/api/runs/{rid}/state").json()
        _step(c, rid, 2)
        got = c.get(f"/api/runs/{rid}/frame", params={"step": 5, "maps": "true"}).json()
        assert got["maps"]["values"] == live_maps["values"]
        assert got["maps"]["extent"] == live_maps["extent"]
        assert got["search"] == live["search"]
        assert [a["p"] for a in got["agents"]] == [a["p"] for a in live["agents"]]
        assert got["H"] == live["H"] and got["metrics"] == live["metrics"]


def test_a_paced_run_edited_while_it_runs_replays_exactly(tmp_path, small):
    """Pace and batches change nothing: a run at speed 4, edited while its engine steps
    (the edit lands between two steps of a batch in flight), replays to its stored
    trajectory."""
    from .conftest import wait_for

    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": {**small, "t_final": 1.5}, "speed": 4,
                                         "start": True}).json()["id"]
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["steps"] >= 5)
        c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.5}).raise_for_status()
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["steps"] >= 15)
        c.put(f"/api/runs/{rid}/partition", json={"kind": "mw"}).raise_for_status()
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "finished")
        steps = {e["kind"]: e["step"] for e in c.get(f"/api/runs/{rid}/events").json()}
        assert 5 <= steps["agent"] < steps["partition"] < 30
    store = Store(tmp_path / "covcon.sqlite")
    try:
        stored = _stored_xy(store, rid)
        n = 0
        for f in Replay(store, rid).frames():
            assert np.array_equal(np.array([[*a.p, *a.v] for a in f.state.agents],
                                           dtype=np.float32), stored[f.step]), f.step
            n += 1
        assert n == 31
    finally:
        store.close()


def test_a_frame_shows_the_map_frame_and_ros2_links_in_force_then(tmp_path, small):
    """PUT /frame and an agent's ROS 2 link are edits of the lab, not of the engine: a
    replayed frame shows those in force at its step (before: the scenario's)."""
    link = {"namespace": "/tb1", "profile": "twist_stamped", "dialect": "ros2dds"}
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        _step(c, rid, 4)
        c.put(f"/api/runs/{rid}/frame", json={"x": 12.0, "yaw": 0.5, "frame_id": "lab"}
              ).raise_for_status()
        _step(c, rid, 3)
        c.patch(f"/api/runs/{rid}/agents/a1", json={"ros2": link}).raise_for_status()
        _step(c, rid, 3)
        frames = {k: c.get(f"/api/runs/{rid}/frame", params={"step": k}).json()
                  for k in (3, 4, 6, 7, 10)}
    for k, f in frames.items():
        assert (f["frame"]["frame_id"], f["frame"]["x"]) == (("map", 0.0) if k < 4 else
                                                             ("lab", 12.0)), k
        a1 = next(a for a in f["agents"] if a["id"] == "a1")
        assert a1["link"]["kind"] == ("ros2" if k >= 7 else "simulated"), k
        assert a1["source"] == ("external" if k >= 7 else "simulated"), k
    assert frames[10]["agents"][1]["link"]["namespace"] == "/tb1"
