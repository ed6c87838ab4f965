"""The live loop (server/runs/): commands first whatever the pace, 503 instead of late
commands, chunked stepping, pace reporting, runs that release their worker when they end."""

import threading
import time

import httpx
import pytest
from fastapi.testclient import TestClient

from covcon import sim
from covcon.server.api import create_app

from .conftest import answered, free_port, settings, start_server, stop_server, wait_for

STEP_S = 0.15  # wall s per engine step in the slow-engine tests (at least)


class Steps:
    """Per command run on the worker, the steps the run had taken (its state's step, as its
    worker has it) when the command was queued and when it ran: how many steps a command
    waited for, whatever the machine's speed. ``run`` is the run watched."""

    def __init__(self) -> None:
        self.run = None
        self.waited: list[int] = []


@pytest.fixture
def steps(monkeypatch) -> Steps:
    """Counts the steps each worker command waited for (set ``.run``)."""
    from covcon.server.runs._queue import CommandQueue

    count, enqueue = Steps(), CommandQueue._enqueue

    def counted_enqueue(self, fn, quick=False):
        at = count.run.state.k if count.run is not None else 0

        def run():
            if count.run is not None:
                count.waited.append(int(count.run.state.k) - at)
            return fn()
        return enqueue(self, run, quick)

    monkeypatch.setattr(CommandQueue, "_enqueue", counted_enqueue)
    return count


def watch(c, rid: str, count: Steps, slow: float = 0.0):
    """Watch run ``rid``; ``slow``: every engine step takes that much longer (a big team on
    a slow machine), by the engine's test fault."""
    run = count.run = c.app.state.covcon.runs.get(rid)
    if slow:
        run.submit(lambda: run.engine.inject_fault("slow", slow))
    return run


def test_pause_is_answered_within_a_step_when_the_run_cannot_keep_up(tmp_path, steps, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        body = {"scenario": {**small, "t_final": 1000}, "speed": 1000}
        rid = c.post("/api/runs", json=body).json()["id"]
        watch(c, rid, steps, slow=STEP_S)
        assert c.post(f"/api/runs/{rid}/start").status_code == 200
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["steps"] >= 3)
        st = c.get(f"/api/runs/{rid}/state").json()
        # 1000x asked, at most 0.05 / 0.15 = 0.33x possible: the snapshot says so
        assert st["speed"] == 1000 and st["lag_s"] > 0.2
        assert 0 < st["achieved_speed"] < 5
        r = answered(lambda: c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.5}))
        assert r.status_code == 200
        assert steps.waited[-1] <= 1  # an edit waits for the step in flight at most
        t0 = time.monotonic()
        r = answered(lambda: c.post(f"/api/runs/{rid}/pause"))
        assert r.status_code == 200 and r.json()["status"] == "paused"
        assert steps.waited[-1] == 0  # answered while the engine computes, not after
        assert time.monotonic() - t0 < STEP_S  # (an upper bound: slowness only adds)
        time.sleep(2 * STEP_S)  # the step in flight is stored, and no other
        taken = c.get(f"/api/runs/{rid}").json()["steps"]
        time.sleep(3 * STEP_S)  # time for three more steps, if any were taken
        assert c.get(f"/api/runs/{rid}").json()["steps"] == taken
        st = c.get(f"/api/runs/{rid}/state").json()
        assert st["achieved_speed"] is None and st["lag_s"] == 0
        assert st["status"] == "paused" and st["step"] == taken
        # the state stored for a restart has the step that was in flight at the pause
        assert c.app.state.covcon.store.run(rid)["snapshot"]["step"] == taken


def test_pause_is_answered_while_an_edit_computes(tmp_path, small):
    """An edit whose engine work takes 2 s (a thousand agents on a slow machine) does not
    hold up pause: it is answered meanwhile, and the edit still lands."""
    with TestClient(create_app(settings(tmp_path))) as c:
        body = {"scenario": {**small, "t_final": 1000}, "speed": 1.0, "start": True}
        rid = c.post("/api/runs", json=body).json()["id"]
        run = c.app.state.covcon.runs.get(rid)
        run.submit(lambda: run.engine.inject_fault("slow", 2.0))  # steps and edits: +2 s
        box: dict = {}
        k0 = run.state.k
        th = threading.Thread(target=lambda: box.update(r=c.patch(
            f"/api/runs/{rid}/agents/a1", json={"health": 0.4})))
        th.start()
        # the step in flight ends (the queued edit ends the batch), then the edit computes
        wait_for(lambda: run.state.k > k0 and run.engine.pending, timeout=30)
        t0 = time.monotonic()
        r = c.post(f"/api/runs/{rid}/pause")
        assert r.status_code == 200 and r.json()["status"] == "paused"
        assert time.monotonic() - t0 < 1.5  # (the engine's work in flight takes 2 s)
        th.join(timeout=30)
        assert box["r"].status_code == 200, box["r"].text
        got = {a["id"]: a for a in box["r"].json()["agents"]}["a1"]
        assert got["health"] == 0.4 and box["r"].json()["status"] == "paused"


def test_a_command_the_worker_cannot_take_in_time_is_503_and_never_runs(tmp_path,
                                                                        monkeypatch, small):
    """The engine is inside a step that takes 3 s: an edit (it needs the engine) gets the
    timeout's 503, and is never run late."""
    import covcon.server.runs._queue as runs_mod

    assert runs_mod.COMMAND_TIMEOUT == 5.0  # the documented timeout; shortened below
    monkeypatch.setattr(runs_mod, "COMMAND_TIMEOUT", 1.0)
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": 1.0}).json()["id"]
        run = c.app.state.covcon.runs.get(rid)
        run.submit(lambda: run.engine.inject_fault("sleep", 3.0))  # its next step: 3 s
        box: dict = {}
        th = threading.Thread(target=lambda: box.update(
            r=c.post(f"/api/runs/{rid}/step", json={"steps": 2})))
        th.start()
        wait_for(lambda: run.engine.pending)  # the worker is inside the long step
        t0 = time.monotonic()
        r = answered(lambda: c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.2}))
        waited = time.monotonic() - t0
        assert r.status_code == 503 and "cancelled" in r.json()["detail"]
        assert "within 1 s" in r.json()["detail"] and r.headers["retry-after"] == "1"
        assert waited >= 1.0  # not before the timeout (a lower bound: slowness only adds)
        assert run.state.k == 0  # answered while the engine was still busy
        th.join(timeout=30)
        assert box["r"].status_code == 200 and box["r"].json()["steps"] == 2
        st = c.get(f"/api/runs/{rid}/state").json()
        assert next(a for a in st["agents"] if a["id"] == "a1")["health"] == 1.0  # not late
        kinds = [e["kind"] for e in c.get(f"/api/runs/{rid}/events").json()]
        assert kinds == ["step"]


def test_a_long_step_request_runs_in_chunks_and_a_pause_ends_it(tmp_path, steps, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        body = {"scenario": {**small, "t_final": 100_000}, "speed": 1.0}
        rid = c.post("/api/runs", json=body).json()["id"]
        watch(c, rid, steps, slow=0.03)  # a step longer than a chunk: one step a batch
        box: dict = {}
        th = threading.Thread(target=lambda: box.update(
            r=c.post(f"/api/runs/{rid}/step", json={"steps": 100_000})))
        th.start()
        wait_for(lambda: c.get(f"/api/runs/{rid}/state").json()["stepping"] > 0)
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["steps"] >= 20)
        assert c.post(f"/api/runs/{rid}/step", json={"steps": 1}).status_code == 409
        r = answered(lambda: c.post(f"/api/runs/{rid}/pause"))
        assert r.status_code == 200
        assert steps.waited[-1] <= 1  # the pause waited for one step, not for the chunk
        th.join(timeout=60)
        taken = box["r"].json()["steps"]
        assert box["r"].status_code == 200 and 20 <= taken < 100_000
        st = c.get(f"/api/runs/{rid}/state").json()
        assert st["stepping"] == 0 and st["status"] == "paused" and st["step"] == taken
        metrics = c.get(f"/api/runs/{rid}/metrics").json()
        assert [m["step"] for m in metrics] == list(range(taken + 1))  # each stored
        events = c.get(f"/api/runs/{rid}/events").json()
        assert [e["kind"] for e in events] == ["step", "pause"]
        assert events[1]["body"]["steps_left"] == 100_000 - taken


def test_an_ended_run_releases_its_worker_and_a_reset_runs_it_again(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        body = {"scenario": {**small, "t_final": 0.5}, "speed": "max", "start": True}
        rid = c.post("/api/runs", json=body).json()["id"]
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "finished")
        run = c.app.state.covcon.runs.live[rid]
        process = run.engine.process if run.engine is not None else None
        wait_for(lambda: not run.thread.is_alive())
        assert run.engine is None  # the engine's process is gone
        assert process is None or not process.is_alive()
        assert c.get(f"/api/runs/{rid}/cells").status_code == 200  # still drawable
        assert c.patch(f"/api/runs/{rid}/agents/a0", json={"health": 0.5}).status_code == 409
        r = c.post(f"/api/runs/{rid}/reset")
        assert r.status_code == 200 and r.json()["status"] == "paused"
        assert r.json()["epoch"] == 1 and run.thread.is_alive()
        assert c.post(f"/api/runs/{rid}/start").status_code == 200
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "finished")
        assert len(c.get(f"/api/runs/{rid}/metrics").json()) == 11
        assert len(c.get(f"/api/runs/{rid}/metrics?epoch=0").json()) == 11


def test_old_ended_runs_leave_memory_and_read_from_the_store(tmp_path, monkeypatch, small):
    import covcon.server.runs._manager as runs_mod

    monkeypatch.setattr(runs_mod, "KEEP_ENDED", 2)
    with TestClient(create_app(settings(tmp_path))) as c:
        ids = []
        for _ in range(4):
            rid = c.post("/api/runs", json={"scenario": small}).json()["id"]
            assert c.post(f"/api/runs/{rid}/stop").status_code == 200
            ids.append(rid)
        c.post("/api/runs", json={"scenario": small})
        live = c.app.state.covcon.runs.live
        assert ids[0] not in live and ids[1] not in live and ids[3] in live
        st = c.get(f"/api/runs/{ids[0]}/state")
        assert st.status_code == 200 and st.json()["status"] == "stopped"
        assert c.get(f"/api/runs/{ids[0]}").json()["status"] == "stopped"
        assert c.post(f"/api/runs/{ids[0]}/reset").status_code == 409


def test_the_live_run_cap_holds_under_concurrent_creates(tmp_path, small):
    with TestClient(create_app(settings(tmp_path, max_live_runs=3))) as c:
        codes: list[int] = []
        lock = threading.Lock()

        def create():
            r = c.post("/api/runs", json={"scenario": small})
            with lock:
                codes.append(r.status_code)

        threads = [threading.Thread(target=create) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(codes) == [201] * 3 + [409] * 5


@pytest.mark.slow  # a real `covcon serve` (not in scripts/test --quick)
def test_a_real_server_over_budget_answers_pause_and_stop(tmp_path):
    """The issue's case: ch3-s1 with t_final 100000 at speed 1000 on `covcon serve`. Every
    command is taken (200, not the timeout's 503) and takes effect; how fast, under load,
    is bench/server.py's target ("command p99 <= 150 ms under load")."""
    proc, base = start_server(tmp_path / "c.sqlite", free_port(), "--no-viser", "--no-zenoh",
                              "--no-default-run")
    try:
        sc = sim.load_preset("ch3-s1").model_dump(mode="json", by_alias=True)
        body = {"scenario": {**sc, "t_final": 100_000}, "speed": 1000, "start": True}
        rid = httpx.post(base + "/api/runs", json=body, timeout=60).json()["id"]
        wait_for(lambda: httpx.get(f"{base}/api/runs/{rid}").json()["steps"] >= 50, 60)
        for k in range(5):
            r = httpx.patch(f"{base}/api/runs/{rid}/agents/{k + 1}", json={"health": 0.6},
                            timeout=60)
            assert r.status_code == 200, r.text
            assert next(a for a in r.json()["agents"] if a["id"] == str(k + 1))["health"] == 0.6
        r = httpx.post(f"{base}/api/runs/{rid}/pause", timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "paused"
        st = httpx.get(f"{base}/api/runs/{rid}/state").json()
        assert st["status"] == "paused" and st["stepping"] == 0
        r = httpx.post(f"{base}/api/runs/{rid}/start", timeout=60)
        assert r.status_code == 200
        r = httpx.post(f"{base}/api/runs/{rid}/stop", timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "stopped"
        kinds = [e["kind"] for e in httpx.get(f"{base}/api/runs/{rid}/events").json()]
        assert kinds == ["start"] + ["agent"] * 5 + ["pause", "start", "stop"]
    finally:
        stop_server(proc)


def test_speed_is_set_over_rest_and_recorded(client, small):
    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    r = client.put(f"/api/runs/{rid}/speed", json={"speed": 4})
    assert r.status_code == 200 and r.json()["speed"] == "4.0"
    assert client.get(f"/api/runs/{rid}/state").json()["speed"] == 4.0
    assert client.put(f"/api/runs/{rid}/speed", json={"speed": "max"}).status_code == 200
    for bad in (0, -1, 1001, "fast", None):
        r = client.put(f"/api/runs/{rid}/speed", json={"speed": bad})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "speed"]
    events = client.get(f"/api/runs/{rid}/events").json()
    assert [(e["kind"], e["body"]["speed"]) for e in events] == [("speed", 4.0),
                                                               ("speed", "max")]


def test_rest_the_stream_and_the_store_carry_one_typed_state(client, small):
    from covcon.server import _schemas as S

    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    client.post(f"/api/runs/{rid}/step", json={"steps": 3})
    rest = client.get(f"/api/runs/{rid}/state").json()
    with client.websocket_connect(f"/api/runs/{rid}/stream") as ws:
        assert ws.receive_json() == rest
    run = client.app.state.covcon.runs.live[rid]
    assert isinstance(run.state_out, S.StateOut)
    assert S.StateOut.model_validate(rest) == run.state_out
    assert run.snapshot == rest and run.snapshot_text()[1] == run.state_out.model_dump_json()
    client.post(f"/api/runs/{rid}/stop")
    stored = client.app.state.covcon.store.run(rid)["snapshot"]
    assert S.StateOut.model_validate(stored).status == "stopped"


def test_live_state_fast_path_answers_what_the_route_answers(client, small):
    """A live run's GET /state is served before routing (server.api._fast) with the same
    bytes the documented route sends; a stored run and an unknown id reach the route."""
    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    client.post(f"/api/runs/{rid}/step", json={"steps": 2})
    run = client.app.state.covcon.runs.live[rid]
    fast = client.get(f"/api/runs/{rid}/state")
    assert fast.status_code == 200 and fast.headers["content-type"] == "application/json"
    assert fast.content == run.snapshot_bytes() == run.snapshot_text()[1].encode()
    assert int(fast.headers["content-length"]) == len(fast.content)
    client.post(f"/api/runs/{rid}/stop")
    client.app.state.covcon.runs.live.pop(rid)  # as if evicted: only the store has it
    stored = client.get(f"/api/runs/{rid}/state")
    assert stored.status_code == 200 and stored.json()["status"] == "stopped"
    assert client.get("/api/runs/nope/state").status_code == 404
    assert client.get(f"/api/runs/{rid}/x/state").status_code == 404
