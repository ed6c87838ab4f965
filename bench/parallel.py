"""Live runs in parallel: ``python -m bench.parallel [--quick]``.

Starts ``covcon serve`` (no 3D view, no Zenoh) and measures the engine steps per second of
one live run at speed "max" alone, then of two such runs at once (each run's engine is a
process of its own, ``server/runs/_engine.py``), for two teams: ``demo`` (10 agents, mw
on a 512^2 raster) and a 100-agent Voronoi team. Each figure is the steps a run took over a
window (from ``GET /api/runs/{id}``), after a warm-up. The ratio printed is each of the two
runs' rate over the lone run's rate, measured in the same process of the benchmark, so that
a busier machine moves both. Target (issue 29): on 2 cores each of two runs keeps >= 0.8x.
"""

from __future__ import annotations

import argparse
import os
import time

import httpx

from bench._util import covcon_server, machine_header, report, run_main

TEAM_100 = {
    "name": "bench-100",
    "field": {"rectangle": [0, 0, 20, 20]},
    "density": {"peaks": [{"mean": [5, 5], "sigma": 2.0}, {"mean": [15, 12], "sigma": 2.5}]},
    "agents": [{"model": "double"}] * 100,
    "placement": {"kind": "random", "min_separation": 0.3},
    "gains": {"k1": 3.0, "k2": 2.0},
    "dt": 0.02,
    "t_final": 100_000,
}


def _create(base: str, team: str) -> str:
    body = ({"preset": "demo"} if team == "demo" else {"scenario": TEAM_100})
    r = httpx.post(base + "/api/runs", json={**body, "speed": "max"}, timeout=120)
    r.raise_for_status()
    return r.json()["id"]


def _steps(base: str, rid: str) -> int:
    return int(httpx.get(f"{base}/api/runs/{rid}", timeout=30).json()["steps"])


def _rates(base: str, rids: list[str], warm: float, window: float) -> list[float]:
    """Steps per second of each run over ``window`` s, all started together."""
    for rid in rids:
        httpx.post(f"{base}/api/runs/{rid}/start", timeout=30).raise_for_status()
    time.sleep(warm)
    t0, s0 = time.monotonic(), [_steps(base, r) for r in rids]
    time.sleep(window)
    t1, s1 = time.monotonic(), [_steps(base, r) for r in rids]
    for rid in rids:
        httpx.post(f"{base}/api/runs/{rid}/stop", timeout=30)
    return [(b - a) / (t1 - t0) for a, b in zip(s0, s1, strict=True)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter windows (noisier)")
    args = ap.parse_args()
    warm, window = (2.0, 4.0) if args.quick else (3.0, 10.0)
    print(machine_header(("numba", "numpy")))
    print(f"affinity: {len(os.sched_getaffinity(0))} cores; load before: "
          f"{os.getloadavg()[0]:.2f}")
    checks = []
    with covcon_server("--no-viser", "--no-zenoh") as (_, base):
        for team in ("demo", "100 agents"):
            alone = _rates(base, [_create(base, team)], warm, window)[0]
            both = _rates(base, [_create(base, team), _create(base, team)], warm, window)
            ratios = [b / alone for b in both]
            print(f"{team:>10}: alone {alone:7.1f} steps/s; two at once "
                  f"{both[0]:7.1f} and {both[1]:7.1f} steps/s = "
                  f"{ratios[0]:.2f}x and {ratios[1]:.2f}x of alone")
            checks.append((f"{team}: each of two runs >= 0.8x of one alone "
                           f"({min(ratios):.2f}x)", min(ratios) >= 0.8))
    print(f"load after: {os.getloadavg()[0]:.2f}")
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    run_main(main)
