"""Exact cell boundaries benchmark: ``python -m bench.boundaries``.

Times ``Cells.boundaries`` per kind for 100 agents in a 20 m field (the partition at the
default 512 pixels) on the 3D view's lattice (192 points along the longer side) and on the
full raster, against the ``sim.partition`` call timed in the same run on the same input;
wall and CPU time (the process's, so other jobs on the machine count less), medians, and
the outlines' size before and after the view's simplification (a quarter lattice step).
"""

from __future__ import annotations

import os
import statistics
import time
from functools import partial

import numpy as np

from bench._util import machine_header, report, run_main
from covcon import sim

FIELD = sim.Field.rectangle(0.0, 0.0, 20.0, 20.0)
MIX = sim.GaussianMixture([(5, 5), (15, 12)], sigma=2.0)
VIEW_LATTICE = 192  # server.view._scene.BOUNDARY_LATTICE


def _times(fn, reps: int = 7) -> tuple[float, float]:
    """Median wall and CPU ms of ``fn()`` after a warm-up call."""
    fn()
    wall, cpu = [], []
    for _ in range(reps):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - w) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def main() -> int:
    print(machine_header(("numpy", "numba", "shapely")))
    print(f"load average: {os.getloadavg()[0]:.2f} (1 min)\n")
    rng = np.random.default_rng(0)
    n = 100
    p = rng.uniform(0.5, 19.5, (n, 2))
    w = rng.uniform(0.6, 1.6, n)
    r = rng.uniform(0.05, 0.3, n)
    checks = []
    print(f"{'kind':8} {'lattice':>8} {'partition ms':>14} {'boundaries ms':>15} "
          f"{'ratio':>6} {'vertices':>9} {'drawn':>6}")
    for kind, kw in (("voronoi", {}), ("mw", {"weights": w}), ("gv", {"radii": r}),
                     ("gmw", {"weights": w, "radii": r})):
        cells = sim.partition(p, FIELD, MIX, kind=kind, resolution=512, **kw)
        part = _times(partial(sim.partition, p, FIELD, MIX, kind=kind, resolution=512, **kw))
        for lattice in (VIEW_LATTICE, None):
            b = cells.boundaries(lattice)
            bt = _times(partial(cells.boundaries, lattice))
            drawn = b.simplified(0.25 * 20.0 / (lattice or 512))
            print(f"{kind:8} {lattice or 512:>8} {part[0]:6.1f} / {part[1]:5.1f} "
                  f"{bt[0]:7.1f} / {bt[1]:5.1f} {bt[1] / part[1]:6.1f} "
                  f"{sum(map(len, b.rings)):>9} {sum(map(len, drawn.rings)):>6}")
            if lattice == VIEW_LATTICE and kind != "voronoi":
                checks.append((f"{kind}: 100 agents traced for the view in <= 50 ms CPU",
                               bt[1] <= 50))
    print("(times: wall / CPU, median of 7; CPU is this process's, all threads)")
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    run_main(main)
