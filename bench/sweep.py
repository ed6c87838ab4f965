"""Sweep benchmark: ``python -m bench.sweep [--runs 100] [--workers 2] [--t-final 1]``.

A grid sweep of short ch3-s1 runs (``gains.k1`` over 4 values x seeds, ``--runs`` in all)
on a Dask ``LocalCluster`` of ``--workers`` worker processes (``cluster="local"``: started,
used and closed by the sweep) against the process pool of as many processes, timed in the
same run, each from the call to its return (start-up of the pool or cluster included), in
the order pool, cluster, pool, cluster (``--repeat 2``, the default; the best of each is
compared, against other jobs on the machine). Prints runs/s of both, the time to the first
result, the ratio of wall times (target: cluster <= 1.25 x pool) and checks that the two
give the same runs bit for bit. The load average is printed before and after: the figures
mean little on a machine that other jobs keep busy.
"""

from __future__ import annotations

import argparse
import os
import time

from bench._util import machine_header, report, run_main
from covcon import sim

K1 = [1.0, 2.0, 3.0, 4.0]


def timed(sc: sim.Scenario, seeds: int, workers: int, t_final: float, cluster: str | None
          ) -> tuple[float, float, sim.GridSweepResult]:
    """``(wall s, s to the first result, result)`` of one sweep."""
    first: list[float] = []
    t0 = time.perf_counter()
    res = sim.grid_sweep(sc, {"gains.k1": K1}, range(seeds), jobs=workers, cluster=cluster,
                         t_final=t_final,
                         on_run=lambda r: first or first.append(time.perf_counter()))
    wall = time.perf_counter() - t0
    if res.failed:
        raise RuntimeError(f"{len(res.failed)} runs failed: {res.failed[0].error}")
    return wall, first[0] - t0, res


def same(a: sim.GridSweepResult, b: sim.GridSweepResult) -> bool:
    return all(x.summary == y.summary and x.H.tobytes() == y.H.tobytes()
               for x, y in zip(a.runs, b.runs, strict=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sweep")
    ap.add_argument("--runs", type=int, default=100, help="runs per sweep (a multiple of 4)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--t-final", type=float, default=1.0, help="s of each ch3-s1 run")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    seeds = max(1, args.runs // len(K1))
    runs = seeds * len(K1)
    print(machine_header(("numpy", "numba", "dask", "distributed")))
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{runs} runs of ch3-s1 to t = {args.t_final:g} s ({len(K1)} gains.k1 x {seeds} "
          f"seeds), {args.workers} workers\n")
    sc = sim.load_preset("ch3-s1")
    best: dict[str, tuple[float, float, sim.GridSweepResult]] = {}
    print(f"{'where':<26} {'wall s':>8} {'runs/s':>8} {'first s':>8}")
    for _ in range(args.repeat):
        for label, cluster in (("process pool", None), ("Dask LocalCluster", "local")):
            wall, first, res = timed(sc, seeds, args.workers, args.t_final, cluster)
            print(f"{label:<26} {wall:8.2f} {runs / wall:8.2f} {first:8.2f}", flush=True)
            if label not in best or wall < best[label][0]:
                best[label] = (wall, first, res)
    pool, dask = best["process pool"], best["Dask LocalCluster"]
    ratio = dask[0] / pool[0]
    print(f"\nbest: process pool {runs / pool[0]:.2f} runs/s, Dask LocalCluster "
          f"{runs / dask[0]:.2f} runs/s; cluster wall / pool wall = {ratio:.2f}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    report([("cluster wall <= 1.25 x process pool wall", ratio <= 1.25),
            ("cluster runs == process pool runs, bit for bit", same(pool[2], dask[2]))])
    return 0


if __name__ == "__main__":
    run_main(main)
