"""``covcon partition-demo``: partition a random team and print a table of its cells."""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from covcon import sim

from ._common import positive_int


def _demo(args: argparse.Namespace) -> int:
    """Partition a random team on the default field and print a table of its cells."""
    field = sim.Field.rectangle(0.0, 0.0, 10.0, 10.0)
    density = sim.GaussianMixture(((2.0, 2.0), (8.0, 8.0)), sigma=1.0)
    rng = np.random.default_rng(args.seed)
    p = rng.uniform(0.5, 9.5, size=(args.n, 2))
    kw: dict[str, Any] = {}
    traits = sim.partition_traits(args.kind)
    if traits.weighted:
        kw["weights"] = rng.uniform(0.6, 1.4, size=args.n)
    if traits.guaranteed:
        kw["radii"] = np.full(args.n, args.radius)
    t0 = time.perf_counter()
    cells = sim.partition(p, field, density, kind=args.kind, resolution=args.resolution, **kw)
    ms = (time.perf_counter() - t0) * 1e3
    print(f"{args.kind} partition of {args.n} agents on a 10 m square, two peaks "
          f"(2, 2) and (8, 8), sigma 1 m; method {cells.method}, {ms:.1f} ms")
    print(f"{'agent':>5} {'x':>7} {'y':>7} {'mass':>9} {'Cx':>7} {'Cy':>7} {'|p-C|':>7}")
    err = np.linalg.norm(cells.centroid - cells.positions, axis=1)
    for i in range(cells.n):
        x, y = cells.positions[i]
        cx, cy = cells.centroid[i]
        print(f"{i:>5} {x:7.3f} {y:7.3f} {cells.mass[i]:9.5f} {cx:7.3f} {cy:7.3f} {err[i]:7.3f}")
    print(f"H = {cells.cost():.6f}   neutral mass = {cells.neutral_mass:.6f}   "
          f"total mass = {cells.total_mass:.6f}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("partition-demo", help="partition a random team and print its cells")
    demo.add_argument("--n", type=positive_int, default=10, help="number of agents")
    demo.add_argument("--kind", choices=sim.PARTITION_KINDS, default="voronoi")
    demo.add_argument("--seed", type=int, default=0)
    # the kinds that read the radii, from the registry: "gv / gmw"
    demo.add_argument("--radius", type=float, default=0.2, help="uncertainty radius for "
                      f"{' / '.join(sim.partition_kinds(guaranteed=True))}, m")
    demo.add_argument("--resolution", type=positive_int, default=None,
                      help="raster pixels along the longer side (default: exact where possible)")
    demo.set_defaults(func=_demo)
