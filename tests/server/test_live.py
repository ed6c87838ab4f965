"""A real `covcon serve` process on loopback: persistence across kill -9, WebSocket pacing."""

import json
import signal

import httpx
import pytest

from .conftest import free_port, start_server, wait_for

pytestmark = pytest.mark.slow  # real servers (not in scripts/test --quick)


def serve(tmp_path, port, *extra):
    return start_server(tmp_path / "live.sqlite", port, "--no-viser", "--no-zenoh", *extra)


@pytest.fixture
def port():
    return free_port()


def test_kill_9_and_restart_keeps_every_run(tmp_path, port, small):
    proc, base = serve(tmp_path, port, "--no-default-run")
    try:
        rid = httpx.post(base + "/api/runs", json={"scenario": small, "speed": 4.0,
                                                    "start": True}).json()["id"]
        httpx.patch(f"{base}/api/runs/{rid}/agents/a1", json={"health": 0.4})
        wait_for(lambda: httpx.get(f"{base}/api/runs/{rid}").json()["steps"] >= 20)
        reported = httpx.get(f"{base}/api/runs/{rid}/state").json()["step"]
        done = httpx.post(base + "/api/runs", json={"scenario": {**small, "t_final": 0.5},
                                                     "speed": "max", "start": True}).json()
        wait_for(lambda: httpx.get(f"{base}/api/runs/{done['id']}").json()["status"]
                 == "finished")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    proc, base = serve(tmp_path, port, "--no-default-run")
    try:
        runs = {r["id"]: r for r in httpx.get(base + "/api/runs").json()}
        assert runs[rid]["status"] == "interrupted"
        assert runs[done["id"]]["status"] == "finished"
        metrics = httpx.get(f"{base}/api/runs/{rid}/metrics").json()
        assert metrics[-1]["step"] >= reported  # every reported step was stored
        assert [m["step"] for m in metrics] == list(range(len(metrics)))
        events = httpx.get(f"{base}/api/runs/{rid}/events").json()
        assert [e["kind"] for e in events] == ["start", "agent"]
        state = httpx.get(f"{base}/api/runs/{done['id']}/state").json()
        assert state["step"] == 10 and state["status"] == "finished"
        r = httpx.post(f"{base}/api/runs/{rid}/start")
        assert r.status_code == 409  # stored runs can be read, not changed
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_serve_prints_the_console_url_and_stops_cleanly(tmp_path, port):
    proc, base = serve(tmp_path, port)
    runs = httpx.get(base + "/api/runs").json()
    assert runs and runs[0]["preset"] == "demo"  # the default scenario
    assert httpx.get(base + "/").status_code == 200
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert f"http://127.0.0.1:{port}/" in out
    assert proc.returncode == 0


def test_websocket_clients_do_not_slow_the_run(tmp_path, port, small):
    """Six clients that do not read (one of them never does) leave the run stepping; then
    each reader gets states in order, up to one at least as new as the run's step at that
    moment, and newer ones after it. The stream's frame rate and the run's rate beside 10
    clients are bench/server.py's targets."""
    import asyncio

    import websockets

    proc, base = serve(tmp_path, port, "--no-default-run")
    try:
        rid = httpx.post(base + "/api/runs", json={"scenario": small, "speed": 1.0}).json()["id"]

        def steps():
            return httpx.get(f"{base}/api/runs/{rid}").json()["steps"]

        async def read_until(conn, target, timeout=60.0):
            seen = []
            async with asyncio.timeout(timeout):
                while not seen or seen[-1] < target:
                    seen.append(json.loads(await conn.recv())["step"])
            return seen

        async def clients():
            url = f"ws://127.0.0.1:{port}/api/runs/{rid}/stream"
            conns = [await websockets.connect(url) for _ in range(5)]
            slow = await websockets.connect(url)  # never reads: must not stall anything
            httpx.post(f"{base}/api/runs/{rid}/start")
            async with asyncio.timeout(60):  # none of them reads meanwhile
                while await asyncio.to_thread(steps) < 40:
                    await asyncio.sleep(0.05)
            target = await asyncio.to_thread(steps)
            seen = await asyncio.gather(*(read_until(c, target) for c in conns))
            more = await asyncio.gather(*(read_until(c, target + 10) for c in conns))
            for c in [*conns, slow]:
                await c.close()
            return target, seen, more

        target, seen, more = asyncio.run(clients())
        for s, m in zip(seen, more, strict=True):
            got = s + m
            assert got == sorted(got), got  # in order (a start is a new state, same step)
            assert got[-1] >= target + 10  # fresh states, the run went on
        assert httpx.get(f"{base}/api/runs/{rid}/state").json()["status"] == "running"
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_the_state_after_a_step_request_has_no_steps_to_go(client, small):
    """The state published with a POST /step's last chunk says none are left (it said the
    chunk's count before)."""
    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    r = client.post(f"/api/runs/{rid}/step", json={"steps": 5})
    assert r.status_code == 200, r.text
    st = client.get(f"/api/runs/{rid}/state").json()
    assert st["step"] == 5 and st["stepping"] == 0
