"""Scene frames from the stored poses (``server/replay/_stored.py``, ``_pool.py``): where
the cells follow the poses they equal the re-simulated frames to float32 rounding (with
the operator's edits and the scheduled events applied where the engine applied them);
where they do not (a delay), the frames are re-simulated; worker processes give the same
frames, their density versions counted again by the parent."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.replay import Replay, _pool
from covcon.server.replay._stored import frames_at, pick_steps
from covcon.server.store import Store

from .conftest import settings


def _step(c, rid: str, n: int) -> None:
    c.post(f"/api/runs/{rid}/step", json={"steps": n}).raise_for_status()


def _record(c, scenario: dict, delay_at: int | None = None) -> str:
    """A run with a health edit, a density edit, a hold and (at step ``delay_at``) a link
    delay between its steps."""
    rid = c.post("/api/runs", json={"scenario": scenario, "speed": "max"}).json()["id"]
    _step(c, rid, 7)
    c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.4}).raise_for_status()
    _step(c, rid, 6)
    c.put(f"/api/runs/{rid}/density", json={"peaks": [{"mean": [6, 4], "sigma": 2.0}]}
          ).raise_for_status()
    _step(c, rid, 5 if delay_at is None else delay_at - 18)
    if delay_at is not None:
        c.put(f"/api/runs/{rid}/links/a0/a2", json={"delay": 0.2}).raise_for_status()
        _step(c, rid, 23 - delay_at)
    c.post(f"/api/runs/{rid}/agents/a3/hold").raise_for_status()
    _step(c, rid, 12)
    return rid


def _arrays(f) -> dict[str, np.ndarray]:
    ag = f.state.agents
    return {"p": np.array([a.p for a in ag]), "centroid": np.array([a.centroid for a in ag]),
            "mass": np.array([a.mass for a in ag]),
            "health": np.array([a.health for a in ag]),
            "hold": np.array([a.mode == "hold" for a in ag])}


def _area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _compare(a, b, exact: bool) -> None:
    assert a.step == b.step and a.t == pytest.approx(b.t, abs=1e-9)
    xa, xb = _arrays(a), _arrays(b)
    for key in xa:
        if exact:
            assert np.array_equal(xa[key], xb[key]), (a.step, key)
        else:  # (the stored poses are float32)
            assert np.allclose(xa[key], xb[key], rtol=1e-4, atol=1e-5), (a.step, key)
    assert a.state.metrics["H"] == pytest.approx(b.state.metrics["H"], rel=1e-4)
    assert [_area(r) for r in a.cells] == pytest.approx([_area(r) for r in b.cells],
                                                          rel=2e-3, abs=1e-3)
    assert [e.seq for e in a.events] == [e.seq for e in b.events]


def _both(store: Store, rid: str, every: int) -> tuple[list, dict]:
    """The scene frames and the re-simulated frames of the same steps."""
    stored = list(Replay(store, rid).scene_frames(every))
    resim = {f.step: f for f in Replay(store, rid).frames(every=every)}
    assert [f.step for f in stored] == list(range(0, 31, every))
    return stored, resim


def test_stored_frames_equal_the_resimulated_ones_with_edits_and_scheduled_events(
        tmp_path, small):
    # a scheduled health change (applied by the step that starts at t >= 0.6 s) between
    # the operator's edits
    scenario = {**small, "partition": {"kind": "mw"},
                "events": [{"t": 0.6, "health": [1.0, 1.0, 0.5, 1.0], "label": "a2 worn"}]}
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = _record(c, scenario)
    store = Store(tmp_path / "covcon.sqlite")
    try:
        stored, resim = _both(store, rid, 3)
        for f in stored:
            _compare(f, resim[f.step], exact=False)
        # the edits and the scheduled event show where the engine made them
        h = {f.step: _arrays(f)["health"] for f in stored}
        assert h[6][1] == 1.0 and h[9][1] == 0.4
        assert h[9][2] == 1.0 and h[15][2] == 0.5
        version = {f.step: f.state.density_version for f in stored}
        assert version[12] < version[15]
        assert _arrays(stored[-1])["hold"][3]
    finally:
        store.close()


def test_a_delay_edited_in_makes_the_frames_resimulated_from_there(tmp_path, small):
    """Before the delay the frames come from the stored poses; from the first frame under
    it on they are the re-simulation's, to the bit."""
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = _record(c, small, delay_at=20)
    store = Store(tmp_path / "covcon.sqlite")
    try:
        stored, resim = _both(store, rid, 2)
        for f in stored:
            _compare(f, resim[f.step], exact=f.step >= 20)
        assert any(not np.array_equal(_arrays(f)["p"], _arrays(resim[f.step])["p"])
                   or f.state.metrics["H"] != resim[f.step].state.metrics["H"]
                   for f in stored if f.step < 20)  # (before: the float32 poses')
    finally:
        store.close()


def test_worker_processes_give_the_same_frames(tmp_path, small, monkeypatch):
    monkeypatch.setattr(_pool, "MIN_FRAMES", 4)
    monkeypatch.setattr(_pool.sim, "usable_cores", lambda: 2)
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = _record(c, {**small, "partition": {"kind": "mw"}})
    store = Store(tmp_path / "covcon.sqlite")
    try:
        rp = Replay(store, rid)
        steps = pick_steps(rp.kept, 2)
        pieces = list(_pool.parallel_frames(rp, steps))
        here = list(frames_at(Replay(store, rid), steps))
        assert [p.step for p in pieces] == [f.step for f in here] == steps
        for p, f in zip(pieces, here, strict=True):
            _compare(p, f, exact=True)
            assert p.state.density_version == f.state.density_version
            assert np.array_equal(p.density[0], f.density[0], equal_nan=True)
    finally:
        store.close()


def test_pick_steps_takes_the_first_stored_step_at_each_interval():
    assert pick_steps(np.arange(0, 11), 3) == [0, 3, 6, 9]
    assert pick_steps(np.array([0, 4, 5, 8, 20, 21]), 3) == [0, 4, 8, 20]
    assert pick_steps(np.array([], dtype=np.int64), 5) == []
