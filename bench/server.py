"""Server benchmark: ``python -m bench.server``.

Starts ``covcon serve`` on a free loopback port with a 100-agent run stepping at 50 Hz
(dt = 0.02 s, speed 1), then measures:
- ``GET /state`` latency (p50 / p99) against ``GET /health`` measured in the same run;
- 10 WebSocket clients: frames per second each, and the run's achieved step rate;
- an edit (density, then health) until the next streamed state shows it;
- store ingest of 100-agent steps (metrics + trajectory), against bare SQLite inserts
  of the same bytes in one transaction per step;
- operator commands under load: the same run at speed 1000 (over its budget: it cannot
  keep up), 8 clients polling ``GET /state`` in a tight loop (threads of one other process,
  as other consoles would be) and 2 CPU hogs beside the server; latency of
  PATCH (health), hold / resume and pause / start, against ``GET /health`` and a
  ``GET /state`` (the same ~30 kB a PATCH answers with) under the same load; 5xx answers
  and edits lost (the reply's state lacks the edit);
- a 1,000-agent run stepping at speed max (its engine is a process of its own): ``GET
  /state`` latency while it steps.
Targets (issue 29): every command p99 <= 50 ms and ``GET /state`` p99 <= 10 ms under the
load above; ``GET /state`` p99 <= 20 ms beside the stepping 1,000-agent run.
"""

from __future__ import annotations

import asyncio
import json
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from bench._util import covcon_server, free_port, machine_header, report, run_main

SCENARIO = {
    "name": "bench-100",
    "field": {"rectangle": [0, 0, 20, 20]},
    "density": {"peaks": [{"mean": [5, 5], "sigma": 2.0}, {"mean": [15, 12], "sigma": 2.5}]},
    "agents": [{"model": "double"}] * 100,
    "placement": {"kind": "random", "min_separation": 0.3},
    "gains": {"k1": 3.0, "k2": 2.0},
    "dt": 0.02,
    "t_final": 3600,
}

TEAM_1000 = {**SCENARIO, "name": "bench-1000", "field": {"rectangle": [0, 0, 60, 60]},
             "density": {"peaks": [{"mean": [15, 15], "sigma": 6.0},
                                   {"mean": [45, 36], "sigma": 7.5}]},
             "agents": [{"model": "double"}] * 1000}


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.array(values), q))


async def streams(base: str, rid: str, seconds: float = 5.0) -> list[int]:
    import websockets

    url = f"ws{base.removeprefix('http')}/api/runs/{rid}/stream"
    conns = [await websockets.connect(url, max_size=None) for _ in range(10)]
    counts = [0] * 10

    async def reader(k: int) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                await asyncio.wait_for(conns[k].recv(), 0.2)
                counts[k] += 1
            except TimeoutError:
                pass

    await asyncio.gather(*(reader(k) for k in range(10)))
    for c in conns:
        await c.close()
    return counts


async def edit_latency(base: str, rid: str, trials: int = 20
                       ) -> tuple[list[float], list[float]]:
    """Per edit (alternately density and health): ms from sending it to its reply, and ms
    from the reply to the first streamed state that shows it."""
    import websockets

    url = f"ws{base.removeprefix('http')}/api/runs/{rid}/stream"
    reply, shown_after = [], []
    async with websockets.connect(url, max_size=None) as ws, httpx.AsyncClient() as client:
        for k in range(trials):
            x = 4.0 + k * 0.25
            t0 = time.perf_counter()
            if k % 2:
                await client.put(f"{base}/api/runs/{rid}/density",
                                 json={"peaks": [{"mean": [x, 6.0], "sigma": 2.0}]})
            else:
                await client.patch(f"{base}/api/runs/{rid}/agents/3", json={"health": x / 10})
            t1 = time.perf_counter()
            reply.append((t1 - t0) * 1e3)
            while True:
                msg = json.loads(await ws.recv())
                if (msg["peaks"][0]["mean"][0] == x if k % 2
                        else msg["agents"][3]["health"] == x / 10):
                    shown_after.append(max(0.0, (time.perf_counter() - t1) * 1e3))
                    break
    return reply, shown_after


def ingest(tmp: Path, steps: int = 3000) -> tuple[float, float]:
    from covcon.server.store import Store

    store = Store(tmp / "ingest.sqlite")
    ids = [str(i) for i in range(100)]
    store.add_run({"id": "r", "name": "x", "scenario": {}, "seed": 0, "fleet": "r",
                   "speed": 1, "status": "running"})
    metrics = {k: 0.123456789 for k in ("H", "mean_centroid_error", "max_centroid_error",
                                        "min_pairwise_distance", "collisions",
                                        "obstacle_intrusions", "neutral_mass",
                                        "kinetic_energy", "lyapunov")}
    arr = np.random.default_rng(0).random((100, 6))
    t0 = time.perf_counter()
    for k in range(steps):
        store.append_steps("r", 0, [(k, k * 0.02, metrics)], [(k, k * 0.02, ids, arr)],
                           t=k * 0.02, steps=k)
    ours = steps / (time.perf_counter() - t0)
    stored = len(store.metrics("r", 0))
    assert stored == steps, f"lost steps: {stored} of {steps}"
    db = sqlite3.connect(tmp / "bare.sqlite", isolation_level=None)
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=NORMAL")
    db.execute("CREATE TABLE m (k INTEGER, body TEXT)")
    db.execute("CREATE TABLE tr (k INTEGER, data BLOB)")
    body = json.dumps(metrics)
    blob = arr.astype(np.float32).tobytes()
    t0 = time.perf_counter()
    for k in range(steps):
        db.execute("BEGIN")
        db.execute("INSERT INTO m VALUES (?, ?)", (k, body))
        db.execute("INSERT INTO tr VALUES (?, ?)", (k, blob))
        db.execute("COMMIT")
    bare = steps / (time.perf_counter() - t0)
    return ours, bare


POLLERS = """
import sys, threading, httpx
url, n = sys.argv[1], int(sys.argv[2])
count = [0]
def poll():
    with httpx.Client(timeout=30) as c:
        while True:
            c.get(url)
            count[0] += 1
for _ in range(n):
    threading.Thread(target=poll, daemon=True).start()
sys.stdin.read()  # until the bench closes stdin
print(count[0], flush=True)
"""


BARE = """
import sys, uvicorn
body = b"x" * int(sys.argv[2])
async def app(scope, receive, send):
    if scope["type"] != "http":
        return
    await send({"type": "http.response.start", "status": 200, "headers": [
        (b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning")
"""


def bare_floor(size: int, trials: int = 150) -> list[float]:
    """The same load on a bare ASGI app under the same uvicorn (uvloop, httptools): 2 CPU
    hogs and a third standing in for the run's engine process (which steps flat out at
    speed 1000), 8 pollers of its one route, which answers ``size`` bytes; ms per GET, in
    rounds of seven and a 50 ms pause as the commands above. What any Python server gets
    on this machine under this load."""
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    server = subprocess.Popen([sys.executable, "-c", BARE, str(port), str(size)])
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    pollers = None
    out: list[float] = []
    try:
        end = time.monotonic() + 30
        while True:
            try:
                httpx.get(url, timeout=0.5)
                break
            except httpx.HTTPError:
                if time.monotonic() > end:
                    raise RuntimeError("the bare server did not start") from None
                time.sleep(0.1)
        pollers = subprocess.Popen([sys.executable, "-c", POLLERS, url, "8"],
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        time.sleep(1.0)
        with httpx.Client(timeout=30) as c:
            for _ in range(trials):
                for _ in range(7):
                    t0 = time.perf_counter()
                    c.get(url)
                    out.append((time.perf_counter() - t0) * 1e3)
                time.sleep(0.05)
    finally:
        if pollers is not None:
            pollers.communicate("", timeout=60)
        for p in [*hogs, server]:
            p.kill()
            p.wait()
    return out


def command_latency(base: str, rid: str, trials: int = 150) -> dict:
    """Over-budget run, 8 pollers, 2 CPU hogs: ms per PATCH / pause / start and a
    GET /health reference, with 5xx and lost edits counted. The pollers are another client
    process (other operators' consoles), so they never share the measuring client's GIL."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    pollers = subprocess.Popen([sys.executable, "-c", POLLERS, f"{base}/api/runs/{rid}/state",
                                "8"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    out: dict = {"patch": [], "pause": [], "start": [], "hold": [], "resume": [], "health": [],
                 "state": [], "5xx": 0, "lost": 0}
    try:
        httpx.put(f"{base}/api/runs/{rid}/speed", json={"speed": 1000}, timeout=30)
        time.sleep(1.0)
        with httpx.Client(timeout=30) as c:
            for k in range(trials):
                health = round(0.3 + 0.6 * k / trials, 4)
                for name, fn in (
                        ("patch", lambda h=health, i=k % 100: c.patch(
                            f"{base}/api/runs/{rid}/agents/{i}", json={"health": h})),
                        ("pause", lambda: c.post(f"{base}/api/runs/{rid}/pause")),
                        ("start", lambda: c.post(f"{base}/api/runs/{rid}/start")),
                        ("hold", lambda i=k % 100: c.post(
                            f"{base}/api/runs/{rid}/agents/{i}/hold")),
                        ("resume", lambda i=k % 100: c.post(
                            f"{base}/api/runs/{rid}/agents/{i}/resume")),
                        ("health", lambda: c.get(f"{base}/api/health")),
                        # the same ~30 kB state a PATCH answers with, only read
                        ("state", lambda: c.get(f"{base}/api/runs/{rid}/state"))):
                    t0 = time.perf_counter()
                    r = fn()
                    out[name].append((time.perf_counter() - t0) * 1e3)
                    out["5xx"] += r.status_code >= 500
                    if name == "patch" and r.status_code == 200:
                        got = r.json()["agents"][k % 100]["health"]
                        out["lost"] += got != health
                    elif name in ("pause", "start", "hold", "resume") and r.status_code != 200:
                        out["lost"] += 1
                time.sleep(0.05)
        out["pace"] = httpx.get(f"{base}/api/runs/{rid}/state").json()
    finally:
        polls, _ = pollers.communicate("", timeout=60)
        for h in hogs:
            h.kill()
            h.wait()
    out["polls"] = int(polls or 0)
    return out


def main() -> int:
    print(machine_header(("numpy", "fastapi", "uvicorn", "starlette")))
    tmp = Path(tempfile.mkdtemp(prefix="covcon-bench-"))
    checks = []
    with covcon_server("--no-viser", "--no-zenoh") as (_, base):
        rid = httpx.post(base + "/api/runs", json={"scenario": SCENARIO, "start": True},
                         timeout=30).json()["id"]
        time.sleep(1.0)
        with httpx.Client() as c:
            lat_state, lat_health = [], []
            steps0, t0 = c.get(f"{base}/api/runs/{rid}").json()["steps"], time.monotonic()
            for _ in range(400):
                a = time.perf_counter()
                c.get(f"{base}/api/runs/{rid}/state")
                lat_state.append((time.perf_counter() - a) * 1e3)
                a = time.perf_counter()
                c.get(f"{base}/api/health")
                lat_health.append((time.perf_counter() - a) * 1e3)
            rate_polled = (c.get(f"{base}/api/runs/{rid}").json()["steps"] - steps0) / (
                time.monotonic() - t0)
        print(f"\nGET state: p50 {pct(lat_state, 50):.2f} ms, p99 {pct(lat_state, 99):.2f} ms;"
              f" GET health p99 {pct(lat_health, 99):.2f} ms (ratio "
              f"{pct(lat_state, 99) / pct(lat_health, 99):.1f}); run rate while polled "
              f"{rate_polled:.1f} steps/s (target 50)")
        checks.append(("GET state p99 <= 20 ms", pct(lat_state, 99) <= 20))

        s0 = httpx.get(f"{base}/api/runs/{rid}").json()["steps"]
        w0 = time.monotonic()
        counts = asyncio.run(streams(base, rid))
        rate = (httpx.get(f"{base}/api/runs/{rid}").json()["steps"] - s0) / (
            time.monotonic() - w0)
        fps = [c / 5.0 for c in counts]
        print(f"10 WebSocket clients: {min(fps):.1f}..{max(fps):.1f} frames/s each; run at "
              f"{rate:.1f} steps/s (target 50)")
        checks.append(("10 WS clients keep the run at >= 95% of 50 Hz", rate >= 47.5))

        reply, after = asyncio.run(edit_latency(base, rid))
        print(f"edits (density / health): reply in median {statistics.median(reply):.1f} ms "
              f"(max {max(reply):.1f}); then shown by the stream within median "
              f"{statistics.median(after):.1f} ms, max {max(after):.1f} ms (a frame: 20 ms)")
        checks.append(("edit visible in the next streamed state (<= 1 frame after reply)",
                       max(after) <= 20))

        load = command_latency(base, rid)
        kinds = ("patch", "pause", "start", "hold", "resume", "health", "state")
        p99 = {k: pct(load[k], 99) for k in kinds}
        p50 = {k: pct(load[k], 50) for k in kinds}
        pace = load["pace"]
        print(f"commands at speed 1000 (achieved {pace['achieved_speed'] or 0:.1f}, lag "
              f"{pace['lag_s']:.1f} s) with 8 pollers ({load['polls']} GET state) and 2 CPU "
              f"hogs: " + "; ".join(f"{k} p50 {p50[k]:.1f} / p99 {p99[k]:.1f} ms"
                                    for k in p50)
              + f"; 5xx {load['5xx']}, lost {load['lost']}; p99 pause / GET health ratio "
              f"{p99['pause'] / p99['health']:.1f}")
        for k in ("patch", "pause", "start", "hold", "resume"):
            checks.append((f"{k} p99 <= 50 ms under load ({p99[k]:.0f} ms)", p99[k] <= 50))
        checks.append((f"GET state p99 <= 10 ms under load ({p99['state']:.1f} ms)",
                       p99["state"] <= 10))
        size = len(httpx.get(f"{base}/api/runs/{rid}/state").content)
        floor = bare_floor(size)
        print(f"the same load on a bare ASGI app answering {size / 1e3:.0f} kB (a hog for the "
              f"engine): GET p50 {pct(floor, 50):.1f} / p99 {pct(floor, 99):.1f} ms; GET state "
              f"p99 / bare p99 {p99['state'] / pct(floor, 99):.2f}")
        checks.append(("no 5xx, no command lost under load", load["5xx"] == 0
                       and load["lost"] == 0))

        big = httpx.post(base + "/api/runs", json={"scenario": TEAM_1000, "start": True,
                                                    "speed": "max"}, timeout=120).json()["id"]
        time.sleep(2.0)
        with httpx.Client() as c:
            k0, t0 = c.get(f"{base}/api/runs/{big}").json()["steps"], time.monotonic()
            lat = []
            for _ in range(300):
                a = time.perf_counter()
                c.get(f"{base}/api/runs/{big}/state")
                lat.append((time.perf_counter() - a) * 1e3)
            rate = (c.get(f"{base}/api/runs/{big}").json()["steps"] - k0) / (
                time.monotonic() - t0)
            c.post(f"{base}/api/runs/{big}/stop")
        print(f"1,000 agents stepping ({rate:.1f} steps/s): GET state p50 "
              f"{pct(lat, 50):.1f} ms, p99 {pct(lat, 99):.1f} ms")
        checks.append((f"GET state p99 <= 20 ms beside a stepping 1,000-agent run "
                       f"({pct(lat, 99):.1f} ms)", pct(lat, 99) <= 20))

    ours, bare = ingest(tmp)
    print(f"store ingest: {ours:.0f} steps/s of 100-agent metrics + trajectory, no loss; "
          f"bare SQLite {bare:.0f} steps/s (ratio {ours / bare:.2f})")
    checks.append(("store ingest >= 1000 steps/s", ours >= 1000))
    report(checks)
    return 0


if __name__ == "__main__":
    run_main(main)
