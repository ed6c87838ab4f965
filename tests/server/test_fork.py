"""Fork (issue 30): POST /runs/{id}/fork makes a paused run whose engine re-simulates the
parent to that step (every edit in force there); with no change it reproduces the
parent's later steps bit for bit: a coverage preset with mid-run edits, and the chapter 6
mission ch6-sim."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.store import Store

from .conftest import settings


def _step(c, rid: str, n: int) -> None:
    c.post(f"/api/runs/{rid}/step", json={"steps": n}).raise_for_status()


def _after(store: Store, rid: str, k: int) -> tuple[dict, dict]:
    """Stored metrics and trajectory bytes of the steps after ``k`` (epoch 0)."""
    metrics = {m["step"]: m for m in store.metrics(rid, 0) if m["step"] > k}
    rows = store._read_rows("SELECT step, ids, data FROM trajectory WHERE run_id = ? AND "
                            "epoch = 0 AND step > ? ORDER BY step", (rid, k))
    return metrics, {r["step"]: (r["ids"], r["data"]) for r in rows}


def _same_after(store: Store, parent: str, child: str, k: int) -> int:
    pm, pt = _after(store, parent, k)
    cm, ct = _after(store, child, k)
    assert pm.keys() == cm.keys() and pt.keys() == ct.keys() and pm
    for s in pm:
        assert cm[s] == pm[s], s  # every metric, to the bit (JSON keeps a float's repr)
    for s in pt:
        assert ct[s] == pt[s], s  # the float32 rows, byte for byte
    return len(pm)


@pytest.mark.parametrize(("preset", "edits", "k", "first", "total"), [
    ("ch3-s1", True, 14, 10, 30),  # edits at 10 and 20: the fork holds the first only
    ("ch3-s1", True, 10, 10, 30),  # forked at the very step of an edit: it holds it
    ("ch6-sim", False, 6, 4, 12),  # a mission: positions, maps, search (dt 0.5 s)
])
def test_a_fork_with_no_change_reproduces_its_parent_bit_for_bit(tmp_path, preset, edits, k,
                                                                  first, total):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"preset": preset, "speed": "max"}).json()["id"]
        ids = [a["id"] for a in c.get(f"/api/runs/{rid}/state").json()["agents"]]
        _step(c, rid, first)
        if edits:
            c.patch(f"/api/runs/{rid}/agents/{ids[1]}", json={"health": 0.4}
                    ).raise_for_status()
        else:
            c.post(f"/api/runs/{rid}/agents/{ids[1]}/hold").raise_for_status()
        _step(c, rid, 20 - first if edits else 2)
        if edits:
            c.put(f"/api/runs/{rid}/controller", json={"law": "normalised"}
                  ).raise_for_status()
            c.put(f"/api/runs/{rid}/partition", json={"kind": "voronoi"}).raise_for_status()
        r = c.post(f"/api/runs/{rid}/fork", json={"step": k})
        assert r.status_code == 201, r.text
        fork = r.json()
        assert (fork["parent"], fork["parent_epoch"], fork["parent_step"]) == (rid, 0, k)
        assert fork["status"] == "paused" and fork["steps"] == k
        listed = {x["id"]: x for x in c.get("/api/runs").json()}
        assert listed[fork["id"]]["parent"] == rid and listed[rid]["parent"] is None
        assert c.get(f"/api/runs/{fork['id']}").json()["parent_step"] == k
        state = c.get(f"/api/runs/{fork['id']}/state").json()
        assert state["step"] == k and state["status"] == "paused"
        assert state["agents"][1]["health"] == (0.4 if edits else 1.0)
        if edits:
            assert state["controller"]["law"] == "source"  # (the edit at 20 came later)
        else:
            assert state["agents"][1]["mode"] == "hold" and state["search"] is not None
        # the parent ended (stopped) or live: its later steps are the fork's
        _step(c, rid, total - c.get(f"/api/runs/{rid}/state").json()["step"])
        c.post(f"/api/runs/{rid}/stop").raise_for_status()
        if edits:  # the parent's edits after the fork, made on the fork at the same step
            _step(c, fork["id"], 20 - k)
            c.put(f"/api/runs/{fork['id']}/controller", json={"law": "normalised"}
                  ).raise_for_status()
            c.put(f"/api/runs/{fork['id']}/partition", json={"kind": "voronoi"}
                  ).raise_for_status()
        _step(c, fork["id"], total - c.get(f"/api/runs/{fork['id']}/state").json()["step"])
        store = Store(tmp_path / "covcon.sqlite")
        try:
            assert _same_after(store, rid, fork["id"], k) == total - k
        finally:
            store.close()


def test_a_fork_of_a_stored_only_run_and_a_fork_of_a_fork(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        _step(c, rid, 5)
        c.put(f"/api/runs/{rid}/links/a0/a1", json={"delay": 0.1}).raise_for_status()
        _step(c, rid, 10)
        c.post(f"/api/runs/{rid}/stop").raise_for_status()
    with TestClient(create_app(settings(tmp_path))) as c:  # a new server: stored only
        f1 = c.post(f"/api/runs/{rid}/fork", json={"step": 8, "epoch": 0}).json()
        _step(c, f1["id"], 4)
        f2 = c.post(f"/api/runs/{f1['id']}/fork", json={"step": 10}).json()
        assert f2["parent"] == f1["id"] and f2["parent_step"] == 10
        _step(c, f2["id"], 5)
        _step(c, f1["id"], 3)
        frame = c.get(f"/api/runs/{f2['id']}/frame", params={"step": 12}).json()
        assert frame["links"] == [{"source": "a0", "target": "a1", "delay": 0.1}]
    store = Store(tmp_path / "covcon.sqlite")
    try:
        assert _same_after(store, rid, f1["id"], 8) == 7
        assert _same_after(store, f1["id"], f2["id"], 10) == 5
    finally:
        store.close()
