"""Replay benchmark: ``python -m bench.replay [--steps N]``.

Starts ``covcon serve`` with a 100-agent run (``bench.server``'s team: double integrators,
dt 0.02 s; partition ``--kind``), steps it ``--steps`` steps with an edit half-way, stops
it, then times:

- ``frames()``: :meth:`Replay.frames` in this process, ms per frame over the whole epoch
  (one re-simulation pass, the exact cells traced per frame), against one engine step
  plus one ``Cells.boundaries`` of the same team timed in the same run (the least a frame
  can cost);
- ``GET /api/runs/{id}/frame``: random scrubbing (uniform steps) and sequential play
  (consecutive steps), p50 / p99 ms, against ``GET /state`` of the same run timed in the
  same run (the issue's target: frame p99 <= 100 ms);
- the ``demo`` preset's ``frames()``, poses alone and with the cells, against the live
  run's own ms per step (what an export of it costs at least).

(The MCAP export section is added by the export's own work.)
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from bench._util import covcon_server, machine_header, report, run_main
from bench.server import SCENARIO

FRAME_P99_MS = 100.0  #: the issue's target


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def _timed(c: httpx.Client, url: str, params: dict | None = None) -> float:
    t0 = time.perf_counter()
    r = c.get(url, params=params)
    ms = (time.perf_counter() - t0) * 1e3
    r.raise_for_status()
    return ms


def _make_run(base: str, steps: int, kind: str) -> str:
    scenario = {**SCENARIO, "partition": {"kind": kind}}
    with httpx.Client(base_url=base, timeout=120) as c:
        rid = c.post("/api/runs", json={"scenario": scenario, "speed": "max"}).json()["id"]
        half = steps // 2
        c.post(f"/api/runs/{rid}/step", json={"steps": half}).raise_for_status()
        c.patch(f"/api/runs/{rid}/agents/3", json={"health": 0.5}).raise_for_status()
        c.post(f"/api/runs/{rid}/step", json={"steps": steps - half}).raise_for_status()
        c.post(f"/api/runs/{rid}/stop").raise_for_status()
        return rid


def _frames_section(db: Path, rid: str, checks: list) -> None:
    from covcon import sim
    from covcon.server.replay import Replay
    from covcon.server.store import Store

    store = Store(db)
    try:
        rp = Replay(store, rid)
        t0 = time.perf_counter()
        n = sum(1 for _ in rp.frames())
        per = (time.perf_counter() - t0) * 1e3 / n
        # the reference: one step and one tracing of the same team, this process
        runner = sim.make_runner(rp.scenario, rp.info.seed)
        for _ in range(3):
            runner.advance()
        ref = []
        for _ in range(20):
            t = time.perf_counter()
            runner.advance()
            cells = runner.observe().cells
            assert cells is not None
            cells.boundaries(None if cells.grid is None else 160)
            ref.append((time.perf_counter() - t) * 1e3)
        r = statistics.median(ref)
        print(f"frames(): {n} frames, {per:.1f} ms per frame; one step + one tracing "
              f"{r:.1f} ms (ratio {per / r:.2f})")
        checks.append(("frames(): a frame costs <= 2x a step and a tracing", per <= 2 * r))
    finally:
        store.close()


def _route_section(base: str, rid: str, steps: int, checks: list) -> None:
    rng = np.random.default_rng(0)
    url = f"/api/runs/{rid}/frame"
    with httpx.Client(base_url=base, timeout=60) as c:
        t0 = time.perf_counter()
        c.get(url, params={"step": steps}).raise_for_status()  # the replay's first pass
        first = (time.perf_counter() - t0) * 1e3
        state = [_timed(c, f"/api/runs/{rid}/state") for _ in range(200)]
        scrub = [_timed(c, url, {"step": int(k)}) for k in rng.integers(0, steps + 1, 300)]
        start = int(rng.integers(0, steps - 250))
        seq = [_timed(c, url, {"step": k}) for k in range(start, start + 250)]
    s99 = pct(state, 99)
    print(f"first frame (the whole epoch re-simulated, checkpoints laid): {first:.0f} ms")
    print(f"GET /state   p50 {pct(state, 50):6.1f} ms  p99 {s99:6.1f} ms (reference)")
    for name, xs in (("scrubbing", scrub), ("sequential", seq)):
        p99 = pct(xs, 99)
        print(f"GET /frame {name:11} p50 {pct(xs, 50):6.1f} ms  p99 {p99:6.1f} ms  "
              f"max {max(xs):6.1f} ms (p99 ratio to GET /state {p99 / s99:.1f})")
        checks.append((f"GET /frame {name}: p99 <= {FRAME_P99_MS:g} ms at 100 agents",
                       p99 <= FRAME_P99_MS))


def _demo_section(base: str, db: Path, steps: int, checks: list) -> None:
    """The ``demo`` preset (the export's run): ``frames()`` reading poses alone and with
    the cells traced, against the live run's own ms per step (POST /step, stored)."""
    from covcon.server.replay import Replay
    from covcon.server.store import Store

    with httpx.Client(base_url=base, timeout=600) as c:
        rid = c.post("/api/runs", json={"preset": "demo", "speed": "max"}).json()["id"]
        c.post(f"/api/runs/{rid}/step", json={"steps": 100}).raise_for_status()  # (warm)
        t0 = time.perf_counter()
        c.post(f"/api/runs/{rid}/step", json={"steps": steps}).raise_for_status()
        live = (time.perf_counter() - t0) * 1e3 / steps
        c.post(f"/api/runs/{rid}/stop").raise_for_status()
    store = Store(db)
    try:
        out = {}
        for what in ("poses", "cells"):
            rp = Replay(store, rid)
            t0 = time.perf_counter()
            n = 0
            for f in rp.frames():
                _ = f.state.agents[0].p, (f.cells if what == "cells" else None)
                n += 1
            out[what] = (time.perf_counter() - t0) * 1e3 / n
    finally:
        store.close()
    print(f"demo ({steps} steps after 100): live {live:.2f} ms per step; frames() poses only "
          f"{out['poses']:.2f} ms per frame (ratio {out['poses'] / live:.2f}), with the cells "
          f"{out['cells']:.2f} ms")
    checks.append(("demo frames(), poses only: <= 2x the live run's ms per step",
                   out["poses"] <= 2 * live))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500, help="steps of the run (default 1500)")
    ap.add_argument("--kind", default="voronoi", help="partition kind (default voronoi: "
                    "exact cells; mw / gv / gmw: raster cells, traced per frame)")
    args = ap.parse_args()
    print(machine_header(("numpy", "numba", "shapely", "fastapi")))
    print(f"load average: {os.getloadavg()[0]:.2f} (1 min)\n")
    checks: list[tuple[str, bool]] = []
    db = Path(tempfile.mkdtemp(prefix="covcon-bench-replay-")) / "replay.sqlite"
    # (the later --db wins; no 3D view or Zenoh: they would draw and publish the runs)
    with covcon_server("--db", str(db), "--no-viser", "--no-zenoh") as (_, base):
        rid = _make_run(base, args.steps, args.kind)
        print(f"a 100-agent {args.kind} run of {args.steps} steps (an edit at "
              f"{args.steps // 2}), stopped\n")
        _route_section(base, rid, args.steps, checks)
        _frames_section(db, rid, checks)
        _demo_section(base, db, 2000, checks)
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    run_main(main)
