"""Soak benchmark: ``python -m bench.soak [--minutes M]`` (default 60, issue 30 item 7).

Starts ``covcon serve`` (no 3D view, no Zenoh) on a throw-away database with the retention
policy on, runs a 100-agent run at speed 10 (dt 0.02 s: 500 steps a wall second) for M
minutes beside one console-like poller (the runs list, the new metrics and events, the
health) and one WebSocket client, and an operator's commands: a PATCH (an agent's health)
every 0.5 s and a pause / start every 10 s. Reports:

- the RSS of the server and of its engine processes (every descendant): at the end of the
  first window and at the end, growth in %;
- the database on disk (file + WAL, as ``GET /api/health`` says) against the policy's
  cap, sampled every 10 s, and the longest retention transaction;
- command latency p50 / p99 in the first and the last window (5 minutes; a fifth of the
  run when shorter), per command and over all of them (the target's figure).

Shorter runs (``--minutes 5``) scale the policy with them: the caps and the tail kept as
stored by M / 60 (a 60-minute soak keeps the defaults, 500 MB a run, 2000 MB the file, 300
s) and the pass interval by M / 60 (at least 5 s), so that the policy is exercised as in
an hour. Targets (issue 30): RSS
growth <= 10 %, the database within the cap, the commands' p99 in the last window within
1.5 times the first's (or within 10 ms of it). The first window begins with the engine's
first steps: RSS growth is counted from its end.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from bench._util import covcon_server, machine_header, report, run_main

SCENARIO = {
    "name": "soak-100",
    "field": {"rectangle": [0, 0, 20, 20]},
    "density": {"peaks": [{"mean": [5, 5], "sigma": 2.0}, {"mean": [15, 12], "sigma": 2.5}]},
    "agents": [{"model": "double"}] * 100,
    "placement": {"kind": "random", "min_separation": 0.3},
    "gains": {"k1": 3.0, "k2": 2.0},
    "dt": 0.02,
    "t_final": 100_000,
}


def rss_kb(pid: int) -> int:
    """Resident set of a process, kB (0: gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def descendants(pid: int) -> list[int]:
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for t in tasks:
            try:
                kids = Path(f"/proc/{p}/task/{t}/children").read_text().split()
            except OSError:
                continue
            for k in map(int, kids):
                if k not in out:
                    out.append(k)
                    todo.append(k)
    return out


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.array(values), q)) if values else float("nan")


async def soak(base: str, server_pid: int, minutes: float, window_s: float) -> dict:
    import websockets

    seconds = minutes * 60
    async with httpx.AsyncClient(base_url=base, timeout=60) as c:
        r = await c.post("/api/runs", json={"scenario": SCENARIO, "speed": 10.0,
                                            "start": True})
        r.raise_for_status()
        rid = r.json()["id"]
        state = (await c.get(f"/api/runs/{rid}/state")).json()
        agents = [a["id"] for a in state["agents"]]
        t0 = time.monotonic()
        end = t0 + seconds
        out: dict = {"commands": [], "samples": [], "frames": 0, "polls": 0, "5xx": 0,
                     "errors": 0}

        async def ws_client() -> None:
            url = f"ws{base.removeprefix('http')}/api/runs/{rid}/stream"
            async with websockets.connect(url, max_size=None) as ws:
                while time.monotonic() < end:
                    try:
                        await asyncio.wait_for(ws.recv(), 1.0)
                        out["frames"] += 1
                    except TimeoutError:
                        pass

        async def console() -> None:
            since_step: int | None = None
            since_seq: int | None = None
            k = 0
            while time.monotonic() < end:
                try:
                    if k % 2 == 0:
                        await c.get("/api/runs")
                        q = {} if since_seq is None else {"since_seq": since_seq}
                        ev = (await c.get(f"/api/runs/{rid}/events", params=q)).json()
                        if ev:
                            since_seq = ev[-1]["seq"]
                    q = {"limit": 2000} if since_step is None else {
                        "since_step": since_step, "limit": 2000}
                    rows = (await c.get(f"/api/runs/{rid}/metrics", params=q)).json()
                    if rows:
                        since_step = rows[-1]["step"]
                    if k % 5 == 0:
                        await c.get("/api/health")
                    out["polls"] += 1
                except httpx.HTTPError:
                    out["errors"] += 1
                k += 1
                await asyncio.sleep(1.0)

        async def operator() -> None:
            k = 0
            next_pause = t0 + 10
            while time.monotonic() < end:
                h = round(0.5 + 0.4 * (k % 2), 2)
                for name, call in [("patch", lambda h=h, k=k: c.patch(
                        f"/api/runs/{rid}/agents/{agents[k % len(agents)]}",
                        json={"health": h}))] + (
                        [("pause", lambda: c.post(f"/api/runs/{rid}/pause")),
                         ("start", lambda: c.post(f"/api/runs/{rid}/start"))]
                        if time.monotonic() >= next_pause else []):
                    ts = time.monotonic()
                    try:
                        r = await call()
                        out["5xx"] += r.status_code >= 500
                        if r.status_code >= 400:
                            out["errors"] += 1
                    except httpx.HTTPError:
                        out["errors"] += 1
                        continue
                    out["commands"].append((ts - t0, name, (time.monotonic() - ts) * 1e3))
                if time.monotonic() >= next_pause:
                    next_pause += 10
                k += 1
                await asyncio.sleep(0.5)

        async def sampler() -> None:
            while time.monotonic() < end:
                kids = descendants(server_pid)
                health = (await c.get("/api/health")).json()
                run = (await c.get(f"/api/runs/{rid}")).json()
                out["samples"].append({
                    "t": time.monotonic() - t0, "server_kb": rss_kb(server_pid),
                    "engines_kb": sum(rss_kb(p) for p in kids), "procs": len(kids),
                    "db": health["db"], "steps": run["steps"], "status": run["status"]})
                await asyncio.sleep(10.0)

        await asyncio.gather(ws_client(), console(), operator(), sampler())
        out["rid"] = rid
        st = (await c.get(f"/api/runs/{rid}/state")).json()
        out["final_state"] = (f"achieved speed {st.get('achieved_speed')}, lag "
                              f"{st.get('lag_s', 0):.1f} s")
    return out


def summarize(out: dict, minutes: float, window_s: float, cap_mb: float) -> int:
    seconds = minutes * 60
    samples = out["samples"]
    first = [s for s in samples if s["t"] >= window_s] or samples
    base, last = first[0], samples[-1]
    rss0 = base["server_kb"] + base["engines_kb"]
    rss1 = last["server_kb"] + last["engines_kb"]
    growth = 100.0 * (rss1 - rss0) / rss0
    db_max = max(s["db"]["bytes"] for s in samples)
    wal_max = max(s["db"]["wal_bytes"] for s in samples)
    cap = last["db"]["cap_bytes"]
    print(f"run {out['rid']}: {last['steps']} steps in {minutes:g} min "
          f"({last['steps'] / seconds:.0f} steps/s; pace at the end {out['final_state']})")
    print(f"clients: {out['frames']} WebSocket frames ({out['frames'] / seconds:.1f}/s), "
          f"{out['polls']} console polls, {len(out['commands'])} commands, "
          f"{out['5xx']} 5xx, {out['errors']} errors")
    print(f"RSS server {base['server_kb'] / 1024:.0f} -> {last['server_kb'] / 1024:.0f} MiB, "
          f"engines ({last['procs']} processes) {base['engines_kb'] / 1024:.0f} -> "
          f"{last['engines_kb'] / 1024:.0f} MiB; together {growth:+.1f} % from "
          f"t = {base['t']:.0f} s to the end")
    print(f"database on disk: max {db_max / 1e6:.1f} MB, at the end "
          f"{last['db']['bytes'] / 1e6:.1f} MB (data {(last['db']['used_bytes'] or 0) / 1e6:.1f}"
          f" MB; the WAL at most {wal_max / 1e6:.1f} MB) against the cap {cap / 1e6:.1f} MB "
          f"(run cap "
          f"{last['db']['run_cap_bytes'] / 1e6:.1f} MB); {last['db']['passes']} retention "
          f"passes, {last['db']['transactions']} delete transactions, the longest held the "
          f"lock {last['db']['longest_hold_ms']:.1f} ms, {last['db']['slow_holds']} over 20 ms")
    print("db over time (s: MB on disk / data):",
          ", ".join(f"{s['t']:.0f}: {s['db']['bytes'] / 1e6:.0f}/"
                    f"{(s['db']['used_bytes'] or 0) / 1e6:.0f}" for s in samples[::3]))
    checks = [(f"RSS growth {growth:+.1f} % <= 10 %", growth <= 10.0),
              (f"database max {db_max / 1e6:.1f} MB within the cap {cap / 1e6:.1f} MB",
               db_max <= cap)]
    for name in ("patch", "pause", "start", "all"):
        a = [ms for t, n, ms in out["commands"] if name in (n, "all") and t < window_s]
        b = [ms for t, n, ms in out["commands"] if name in (n, "all")
             and t >= seconds - window_s]
        if not a or not b:
            continue
        p99a, p99b = pct(a, 99), pct(b, 99)
        print(f"{name:>5}: first {window_s / 60:g} min p50 {statistics.median(a):.1f} ms p99 "
              f"{p99a:.1f} ms (n={len(a)}); last {window_s / 60:g} min p50 "
              f"{statistics.median(b):.1f} ms p99 {p99b:.1f} ms (n={len(b)})")
        if name == "all":
            checks.append((f"command p99 last window {p99b:.1f} ms vs first {p99a:.1f} ms",
                           p99b <= max(1.5 * p99a, p99a + 10.0)))
    checks.append(("no 5xx", out["5xx"] == 0))
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.soak")
    ap.add_argument("--minutes", type=float, default=60.0)
    args = ap.parse_args()
    minutes = args.minutes
    scale = min(1.0, minutes / 60)
    run_cap, db_cap, tail = 500 * scale, 2000 * scale, 300 * scale
    interval = max(5.0, 60 * scale)
    window_s = min(300.0, minutes * 60 / 5)
    print(machine_header(("numpy", "numba", "fastapi", "uvicorn")))
    print(f"soak: {minutes:g} min, windows {window_s:.0f} s; policy: run cap {run_cap:g} MB, "
          f"file cap {db_cap:g} MB, tail {tail:g} s, a pass every {interval:g} s")
    with covcon_server("--no-viser", "--no-zenoh", "--run-cap", str(run_cap), "--db-cap",
                       str(db_cap), "--keep-tail", str(tail), "--prune-every",
                       str(interval)) as (proc, base):
        out = asyncio.run(soak(base, proc.pid, minutes, window_s))
    return summarize(out, minutes, window_s, db_cap)


if __name__ == "__main__":
    sys.exit(run_main(main) or 0)
