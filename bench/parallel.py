"""Live runs in parallel: ``python -m bench.parallel [--quick]``.

Starts ``covcon serve`` (no 3D view, no Zenoh) and measures the engine steps per second of
one live run at speed "max" alone, then of two such runs at once (each run's engine is a
process of its own, ``server/runs/_engine.py``), for two teams: ``demo`` (10 agents, mw
on a 512^2 raster) and a 100-agent Voronoi team. Each figure is the steps a run took over a
window (from ``GET /api/runs/{id}``), after a warm-up. The ratio printed is each of the two
runs' rate over the lone run's rate, measured in the same process of the benchmark, so that
a busier machine moves both.

The reference, measured in the same run: the same engine stepping in plain processes
(``sim.make_runner(...).advance()`` in a loop, one numba thread, no server), one alone and
two at once: what two processes of this engine get from this machine at all (two busy
vCPUs may slow each other: shared caches, memory bandwidth, SMT siblings).

Twice: with one numba thread per engine (``COVCON_THREADS=1``: a run alone uses one core,
so two runs can use two; the target, issue 29: on 2 cores each of two runs keeps >= 0.8x
of one alone), and with the threads fitted to the machine (the default: a run alone
threads its kernels over both cores, two runs take one each; their sum against the lone
run says whether the machine stays used).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import httpx

from bench._util import covcon_server, machine_header, report, run_main
from bench.server import SCENARIO

TEAM_100 = {**SCENARIO, "t_final": 100_000}  # bench.server's 100-agent team, longer


PLAIN = r"""
import json, sys, time
import numba
numba.set_num_threads(1)
from covcon import sim
team, warm, window = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
sc = (sim.load_preset("demo") if team == "demo"
      else sim.Scenario.model_validate(json.loads(sys.argv[4])))
r = sim.make_runner(sc, 0)
end = time.monotonic() + warm
while time.monotonic() < end:
    r.advance()
k0, t0 = r.state.k, time.monotonic()
while time.monotonic() < t0 + window:
    r.advance()
print((r.state.k - k0) / (time.monotonic() - t0))
"""


def _plain(team: str, n: int, warm: float, window: float) -> list[float]:
    """Steps per second of ``n`` plain engine processes at once (no server)."""
    procs = [subprocess.Popen([sys.executable, "-c", PLAIN, team, str(warm), str(window),
                               json.dumps(TEAM_100)], stdout=subprocess.PIPE, text=True)
             for _ in range(n)]
    return [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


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
    plain = {}
    for team in ("demo", "100 agents"):
        alone = _plain(team, 1, warm, window)[0]
        both = _plain(team, 2, warm, window)
        plain[team] = min(both) / alone
        print(f"{team:>10}: plain processes, alone {alone:7.1f} steps/s; two at once "
              f"{both[0]:7.1f} and {both[1]:7.1f} = {min(both) / alone:.2f}x (the machine)")
    for label, threads in (("1 thread per engine", "1"), ("threads fitted", None)):
        saved = os.environ.pop("COVCON_THREADS", None)
        if threads is not None:
            os.environ["COVCON_THREADS"] = threads
        try:
            with covcon_server("--no-viser", "--no-zenoh") as (_, base):
                print(f"\n{label}:")
                for team in ("demo", "100 agents"):
                    alone = _rates(base, [_create(base, team)], warm, window)[0]
                    both = _rates(base, [_create(base, team), _create(base, team)], warm,
                                  window)
                    ratios = [b / alone for b in both]
                    print(f"{team:>10}: alone {alone:7.1f} steps/s; two at once "
                          f"{both[0]:7.1f} and {both[1]:7.1f} steps/s = {ratios[0]:.2f}x "
                          f"and {ratios[1]:.2f}x of alone (sum {sum(ratios):.2f}x)")
                    if threads == "1":
                        checks.append((f"{team}, {label}: each of two runs >= 0.8x of one "
                                       f"alone ({min(ratios):.2f}x)", min(ratios) >= 0.8))
                        checks.append((f"{team}, {label}: two runs >= 0.8x of what two plain "
                                       f"processes get ({min(ratios) / plain[team]:.2f}x)",
                                       min(ratios) >= 0.8 * plain[team]))
                    else:
                        checks.append((f"{team}, {label}: two runs together >= 0.8x of one "
                                       f"alone ({sum(ratios):.2f}x)", sum(ratios) >= 0.8))
        finally:
            os.environ.pop("COVCON_THREADS", None)
            if saved is not None:
                os.environ["COVCON_THREADS"] = saved
    print(f"load after: {os.getloadavg()[0]:.2f}")
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    run_main(main)
