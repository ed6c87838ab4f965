"""A live run's engine in its own process (server/runs/_engine.py): a crash, a kill or a hang
fails that run only, keeps what it stored, holds its vehicles; each run has its own
process, which ends with the run; a fresh epoch reuses it."""

import os
import signal
import threading
import time

import pytest
from fastapi.testclient import TestClient

import covcon.server.runs._child as child_mod
import covcon.server.runs._engine as engine_mod
from covcon.server.api import create_app

from .conftest import settings, wait_for
from .test_zenoh import Collector, _start_fed_run, inproc  # noqa: F401 (a fixture)


def _run(c, small, **kw):
    r = c.post("/api/runs", json={"scenario": {**small, "t_final": 1000}, **kw})
    assert r.status_code == 201, r.text
    return c.app.state.covcon.runs.get(r.json()["id"])


def _events(c, rid):
    return c.get(f"/api/runs/{rid}/events").json()


def test_each_run_has_its_own_engine_process_which_ends_with_it(client, small):
    a, b = _run(client, small, start=True), _run(client, small, start=True)
    pa, pb = a.engine.process, b.engine.process
    assert pa.pid != pb.pid and pa.is_alive() and pb.is_alive()
    assert pa.pid != os.getpid()
    wait_for(lambda: a.state.k > 5 and b.state.k > 5, timeout=30)
    assert client.post(f"/api/runs/{a.id}/stop").status_code == 200
    wait_for(lambda: not pa.is_alive(), timeout=30)
    assert pb.is_alive() and b.status == "running"
    assert client.post(f"/api/runs/{a.id}/reset").status_code == 200  # a new engine
    assert a.engine is not None and a.engine.process.is_alive()
    assert client.post(f"/api/runs/{a.id}/step", json={"steps": 3}).json()["steps"] == 3


def test_a_killed_engine_fails_its_run_only_keeps_its_steps_and_holds_its_vehicles(
        inproc, small):  # noqa: F811
    """SIGKILL (a segfault, the OOM killer): the run is ``failed`` with an event naming
    the signal, its vehicle gets hold within the hold timeout, the steps stored stay, and
    another run goes on."""
    client, s = inproc
    cmds = Collector(s, "covcon/kill/agents/a2/cmd")
    stop = threading.Event()
    run = _start_fed_run(client, s, "kill", stop)
    other = _run(client, small, start=True)
    try:
        wait_for(lambda: sum(c["mode"] == "track" for _, c in cmds.items) >= 5, timeout=30)
        killed = time.time()
        os.kill(run.engine.pid, signal.SIGKILL)
        wait_for(lambda: run.status == "failed", timeout=30)
        ev = _events(client, run.id)[-1]
        assert (ev["source"], ev["kind"]) == ("engine", "died")
        assert "SIGKILL" in ev["body"]["cause"], ev
        # what it stored stays, every step of it
        rec = client.get(f"/api/runs/{run.id}").json()
        assert rec["status"] == "failed" and rec["steps"] > 0
        metrics = client.get(f"/api/runs/{run.id}/metrics").json()
        assert [m["step"] for m in metrics] == list(range(rec["steps"] + 1))
        # its vehicle holds (the burst, within the hold timeout), then its stream ends
        def holds():
            return [c for t, c in cmds.items if t > killed and c["mode"] == "hold"]
        wait_for(lambda: len(holds()) >= 3, timeout=30)
        first = min(t for t, c in cmds.items if t > killed and c["mode"] == "hold")
        assert first - killed < 5.0  # (a generous bound; bench/zenoh.py measures it)
        assert all(c["mode"] == "hold" for t, c in cmds.items if t > first)
        # the other run was never touched
        k = other.state.k
        wait_for(lambda: other.state.k > k + 5, timeout=30)
        assert other.status == "running" and other.engine.process.is_alive()
    finally:
        stop.set()


@pytest.mark.parametrize("fault", ["hang", "crash"])
def test_a_hung_or_crashed_step_fails_the_run(tmp_path, small, monkeypatch, fault):
    """A step that never ends is killed by the watchdog; a process that crashes is seen
    at once. Both: ``failed``, an event saying why, the process gone, the server on."""
    monkeypatch.setattr(engine_mod, "WATCHDOG_S", 1.5)
    with TestClient(create_app(settings(tmp_path))) as c:
        run = _run(c, small, speed="max")
        assert run.engine.watchdog == 1.5
        assert c.post(f"/api/runs/{run.id}/step", json={"steps": 5}).status_code == 200
        process = run.engine.process
        run.submit(lambda: run.engine.inject_fault(fault))
        t0 = time.monotonic()
        if fault == "hang":  # (a crash is seen by the idle worker, unstarted)
            assert c.post(f"/api/runs/{run.id}/start").status_code == 200
        wait_for(lambda: run.status == "failed", timeout=30)
        took = time.monotonic() - t0
        ev = _events(c, run.id)[-1]
        assert (ev["source"], ev["kind"]) == ("engine", "died")
        if fault == "hang":
            assert "watchdog" in ev["body"]["cause"] and took >= 1.5
        else:
            assert "SIGKILL" in ev["body"]["cause"]
        wait_for(lambda: not process.is_alive(), timeout=10)
        assert c.get(f"/api/runs/{run.id}").json()["status"] == "failed"
        assert c.get(f"/api/runs/{run.id}/state").json()["status"] == "failed"
        assert c.get("/api/health").status_code == 200
        # a failed run is ended: no edits, but a reset runs it again
        assert c.post(f"/api/runs/{run.id}/start").status_code == 409
        assert c.post(f"/api/runs/{run.id}/reset").status_code == 200
        assert c.post(f"/api/runs/{run.id}/step", json={"steps": 2}).json()["steps"] == 2


def test_an_engine_that_cannot_build_the_scenario_stores_nothing(client, small):
    """The engine's own check fails (in its process): 422, and no run is stored."""
    before = client.get("/api/runs").json()
    bad = {**small, "agents": [{"id": "a0", "model": "double", "p": [50, 50]}]}
    r = client.post("/api/runs", json={"scenario": bad})
    assert r.status_code == 422, r.text
    assert client.get("/api/runs").json() == before


def test_a_paused_runs_engine_that_dies_fails_the_run_without_a_command(client, small):
    """A paused run computes nothing, yet its worker sees its engine go within a moment;
    a command that meets the dead engine first gets a 503 that says so, never a 500."""
    run = _run(client, small)
    assert client.post(f"/api/runs/{run.id}/step", json={"steps": 2}).status_code == 200
    os.kill(run.engine.pid, signal.SIGKILL)
    r = client.patch(f"/api/runs/{run.id}/agents/a1", json={"health": 0.5})
    assert r.status_code in (409, 503), r.text  # (409: the worker saw it first)
    wait_for(lambda: run.status == "failed", timeout=10)
    assert _events(client, run.id)[-1]["kind"] == "died"
    assert client.patch(f"/api/runs/{run.id}/agents/a1",
                        json={"health": 0.5}).status_code == 409


def test_a_hold_takes_effect_at_once_while_a_long_step_computes(inproc):  # noqa: F811
    """Mid-step, POST /hold answers before the step in flight ends, the vehicle's cmds
    hold from then on and the state shows the hold; the engine's edit (and its event)
    follows the step. A resume answers mid-step the same way."""
    client, s = inproc
    cmds = Collector(s, "covcon/slowhold/agents/a2/cmd")
    stop = threading.Event()
    run = _start_fed_run(client, s, "slowhold", stop)
    try:
        wait_for(lambda: sum(c["mode"] == "track" for _, c in cmds.items) >= 5, timeout=30)
        run.submit(lambda: run.engine.inject_fault("slow", 3.0))
        k = run.state.k
        wait_for(lambda: run.state.k > k, timeout=30)  # a slow step done: the next computes
        time.sleep(0.3)
        assert run.engine.pending
        t0 = time.time()
        r = client.post(f"/api/runs/{run.id}/agents/a2/hold")
        took = time.time() - t0
        assert r.status_code == 200, r.text
        assert took < 2.0, took  # (the step in flight takes 3 s)
        assert {a["id"]: a["mode"] for a in r.json()["agents"]}["a2"] == "hold"
        assert run.params.agents[run.params.index["a2"]].mode == "track"  # engine: not yet
        wait_for(lambda: any(t > t0 and c["mode"] == "hold" for t, c in cmds.items),
                 timeout=2.0)
        first = min(t for t, c in cmds.items if t > t0 and c["mode"] == "hold")
        assert all(c["mode"] == "hold" for t, c in cmds.items if t > first)
        # after the step, the engine holds it too, with the event recorded then
        # (the worker clears the server's mark just after the engine's edit lands)
        wait_for(lambda: run.params.agents[run.params.index["a2"]].mode == "hold"
                 and run.held == frozenset(), timeout=30)
        ev = [e for e in _events(client, run.id) if e["kind"] == "hold"]
        assert len(ev) == 1 and ev[0]["body"] == {"agent": "a2"} and ev[0]["wall"] > first
        # a resume mid-step answers at once too; the vehicle holds until the engine tracks
        k = run.state.k
        wait_for(lambda: run.state.k > k, timeout=30)
        time.sleep(0.3)
        assert run.engine.pending
        t0 = time.time()
        r = client.post(f"/api/runs/{run.id}/agents/a2/resume")
        assert time.time() - t0 < 2.0 and r.status_code == 200, r.text
        assert {a["id"]: a["mode"] for a in r.json()["agents"]}["a2"] == "track"
        assert run.params.agents[run.params.index["a2"]].mode == "hold"  # engine: not yet
        wait_for(lambda: run.params.agents[run.params.index["a2"]].mode == "track"
                 and run.modes == {}, timeout=30)
        ev = [e for e in _events(client, run.id) if e["kind"] == "track"]
        assert len(ev) == 1 and ev[0]["wall"] > t0
        assert not any(c["mode"] == "track" for t, c in cmds.items if first < t < t0)
        # hold then resume within one step: shown as the newest asked, applied in order
        k = run.state.k
        wait_for(lambda: run.state.k > k, timeout=30)
        assert client.post(f"/api/runs/{run.id}/agents/a2/hold").status_code == 200
        r = client.post(f"/api/runs/{run.id}/agents/a2/resume")
        assert {a["id"]: a["mode"] for a in r.json()["agents"]}["a2"] == "track"
        assert run.held == frozenset()  # (the vehicle is not held for the newest ask)
        wait_for(lambda: run.modes == {}, timeout=30)  # (each edit slow too: 2 x 3 s)
        assert run.params.agents[run.params.index["a2"]].mode == "track"
        run.submit(lambda: run.engine.inject_fault("slow", 0.0))
        kinds = [e["kind"] for e in _events(client, run.id) if e["kind"] in ("hold", "track")]
        assert kinds == ["hold", "track", "hold", "track"]
    finally:
        stop.set()


def test_the_watchdog_does_not_count_compiling(tmp_path, small, monkeypatch):
    """A step that compiles kernels (a cold cache) is not a hung step: while the engine
    says it compiles, the watchdog waits; once it stops, the watchdog counts again."""
    monkeypatch.setattr(engine_mod, "WATCHDOG_S", 1.0)
    with TestClient(create_app(settings(tmp_path))) as c:
        run = _run(c, small, speed="max")
        run.submit(lambda: run.engine.inject_fault("hang"))
        run.engine.compiling.value += 1  # (as the engine's numba listener does)
        assert c.post(f"/api/runs/{run.id}/start").status_code == 200
        time.sleep(2.5)
        assert run.status == "running" and run.engine.process.is_alive()
        run.engine.compiling.value -= 1
        wait_for(lambda: run.status == "failed", timeout=30)
        assert "watchdog" in _events(c, run.id)[-1]["body"]["cause"]


def test_the_engines_numba_listener_counts_compilations():
    import multiprocessing as mp

    import numba
    from numba.core import event

    depth, seen = mp.get_context("spawn").Value("i", 0, lock=False), []
    listener = child_mod._Compiling(depth)
    on_start = listener.on_start
    listener.on_start = lambda e: (on_start(e), seen.append(depth.value))
    event.register("numba:compile", listener)
    try:
        numba.njit(lambda x: x + 1)(1)  # a fresh function: compiled now
    finally:
        event.unregister("numba:compile", listener)
    assert seen and max(seen) >= 1 and depth.value == 0


@pytest.mark.parametrize("full", [False, True])
def test_an_edit_that_ends_a_batch_goes_to_the_engine_before_the_batch_is_stored(
        client, small, monkeypatch, full):
    """A PATCH queued mid-step: the engine gets the edit first and the batch the step ended
    is stored while it computes; stored before the reply, the edit's event at its last step,
    published in order. A full disk there pauses the run (the edit answered, no step lost)."""
    from covcon.server.store import DiskFull

    run = _run(client, small, start=True, speed="max")
    wait_for(lambda: run.state.k > 3, timeout=30)
    run.submit(lambda: run.engine.inject_fault("slow", 0.3))
    seen, real_send, real_append = {}, engine_mod.Engine.send, run.store.append_steps

    def send(engine, *msg):
        if msg[0] == "edit" and not seen:
            stored = client.app.state.covcon.store.metrics(run.id, 0)
            seen.update(k=int(run.state.k), stored=stored[-1]["step"], version=run.version)
        real_send(engine, *msg)

    def append(*a, **kw):
        if full and seen:
            raise DiskFull("a test's")
        return real_append(*a, **kw)

    monkeypatch.setattr(engine_mod.Engine, "send", send)
    monkeypatch.setattr(run.store, "append_steps", append)
    wait_for(lambda: run.engine.pending and time.monotonic() - run.engine._sent < 0.1,
             timeout=30, interval=0.002)
    r = client.patch(f"/api/runs/{run.id}/agents/a1", json={"health": 0.5})
    assert r.status_code == 200, r.text
    body = r.json()
    assert {a["id"]: a["health"] for a in body["agents"]}["a1"] == 0.5
    assert seen and seen["stored"] < seen["k"] == body["step"]  # sent before it was stored
    # the batch's state, then the edit's (a batch a full disk kept is not published)
    assert body["revision"] == seen["version"] + (1 if full else 2)
    ev = [e for e in _events(client, run.id) if e["kind"] == "agent"]
    assert [e["step"] for e in ev] == [body["step"]]
    if full:
        wait_for(lambda: run.status == "paused", timeout=30)
        assert _events(client, run.id)[-1]["kind"] == "disk_full"
        monkeypatch.setattr(run.store, "append_steps", real_append)
        assert client.post(f"/api/runs/{run.id}/start").status_code == 200
        wait_for(lambda: run.state.k > body["step"] + 1, timeout=30)
    run.submit(lambda: run.engine.inject_fault("slow", 0.0))
    client.post(f"/api/runs/{run.id}/pause")
    steps = [m["step"] for m in client.get(f"/api/runs/{run.id}/metrics").json()]
    assert steps == list(range(len(steps))) and steps[-1] >= body["step"]
