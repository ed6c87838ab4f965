"""The ``covcon`` command line.

Bad input gets one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np

import sim


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's default prints usage; keep one line
        self.exit(2, f"covcon: error: {message}\n")


def _demo(args: argparse.Namespace) -> int:
    """Partition a random team on the default field and print a table of its cells."""
    field = sim.Field.rectangle(0.0, 0.0, 10.0, 10.0)
    density = sim.GaussianMixture([(2.0, 2.0), (8.0, 8.0)], sigma=1.0)
    rng = np.random.default_rng(args.seed)
    p = rng.uniform(0.5, 9.5, size=(args.n, 2))
    kw: dict = {}
    if args.kind in ("mw", "gmw"):
        kw["weights"] = rng.uniform(0.6, 1.4, size=args.n)
    if args.kind in ("gv", "gmw"):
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


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="covcon", description="CovCon cooperative coverage mission console")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("partition-demo", help="partition a random team and print its cells")
    demo.add_argument("--n", type=_positive_int, default=10, help="number of agents")
    demo.add_argument("--kind", choices=["voronoi", "mw", "gv", "gmw"], default="voronoi")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--radius", type=float, default=0.2,
                      help="uncertainty radius for gv / gmw, m")
    demo.add_argument("--resolution", type=_positive_int, default=None,
                      help="raster pixels along the longer side (default: exact where possible)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, OSError) as exc:
        print(f"covcon: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
