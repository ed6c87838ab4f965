"""Partition engine benchmark: ``python -m bench.partition [--quick]``.

Times ``sim.partition`` per kind, agent count and resolution, and prints ratios against
references timed in the same run on the same input:
- ``brute``: numpy over all agents with a running minimum (no N x G temporary), the same
  rule and the same exact pixel moments, moments accumulated with bincount;
- ``kdtree``: scipy cKDTree nearest-site query of every pixel centre + bincount
  (plain Voronoi only).
Also: first-call compile time of the kernels (cold, in a subprocess with an empty numba
cache) and the accuracy of the exact and raster paths.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
from scipy.spatial import cKDTree

import sim
from bench._util import machine_header, report, run_main, time_ms

FIELD = sim.Field.rectangle(0.0, 0.0, 1.0, 1.0)
MIX = sim.GaussianMixture([(0.25, 0.3), (0.8, 0.7), (0.4, 0.85)], sigma=0.15)


def _args(kind: str, n: int, rng: np.random.Generator) -> dict:
    kw: dict = {}
    if kind in ("mw", "gmw"):
        kw["weights"] = rng.uniform(0.5, 1.5, n)
    if kind in ("gv", "gmw"):
        kw["radii"] = np.full(n, 0.2 / math.sqrt(n))
    return kw


def brute(p: np.ndarray, kind: str, res: int, weights=None, radii=None) -> np.ndarray:
    """Reference raster partition: loop over agents, running minimum over pixels."""
    grid = sim.RasterGrid.for_field(FIELD, res)
    pm = MIX.pixel_moments(FIELD, grid)
    xc, yc = grid.centers()
    X, Y = np.meshgrid(xc, yc)
    n = len(p)
    w = np.ones(n) if weights is None else weights
    r = np.zeros(n) if radii is None else radii
    best = np.full(grid.shape, np.inf)
    own = np.zeros(grid.shape, np.int64)
    l1 = np.full(grid.shape, np.inf)
    l1i = np.full(grid.shape, -1)
    l2 = np.full(grid.shape, np.inf)
    for i in range(n):
        d = np.hypot(X - p[i, 0], Y - p[i, 1])
        u = (d + r[i]) / w[i]
        better = u < best
        best = np.where(better, u, best)
        own = np.where(better, i, own)
        if kind in ("gv", "gmw"):
            lo = (d - r[i]) / w[i]
            b1 = lo < l1
            l2 = np.where(b1, l1, np.minimum(l2, lo))
            l1 = np.where(b1, lo, l1)
            l1i = np.where(b1, i, l1i)
    if kind in ("gv", "gmw"):
        ok = best <= np.where(l1i == own, l2, l1)
        own = np.where(ok, own, n)
    return np.bincount(own.ravel(), pm.mass.ravel(), n + 1)[:n]


def kdtree(p: np.ndarray, res: int) -> np.ndarray:
    """Reference Voronoi raster: nearest site of every pixel centre with a k-d tree."""
    grid = sim.RasterGrid.for_field(FIELD, res)
    pm = MIX.pixel_moments(FIELD, grid)
    xc, yc = grid.centers()
    X, Y = np.meshgrid(xc, yc)
    _, own = cKDTree(p).query(np.column_stack([X.ravel(), Y.ravel()]))
    return np.bincount(own, pm.mass.ravel(), len(p))


def cold_compile_seconds() -> float:
    """First partition call of each kernel in a fresh process with an empty numba cache."""
    code = ("import time, numpy as np, sim; t = time.perf_counter(); "
            "f = sim.Field.rectangle(0, 0, 1, 1); p = np.random.default_rng(0).random((20, 2)); "
            "sim.partition(p, f, sim.Uniform(), kind='gmw', weights=np.ones(20), "
            "radii=np.full(20, .01)); sim.partition(p, f, sim.Uniform()); "
            "print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=env, check=True)
        cold = float(out.stdout.strip().splitlines()[-1])
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=env, check=True)
        warm = float(out.stdout.strip().splitlines()[-1])
    return cold, warm


def accuracy() -> list[str]:
    from sim import polygon_moments_quadrature

    rng = np.random.default_rng(7)
    n = 100
    p = rng.random((n, 2))
    ex = sim.partition(p, FIELD, MIX)
    verts = np.concatenate(ex.polygons)
    offsets = np.cumsum([0] + [len(c) for c in ex.polygons])
    m, first, _ = polygon_moments_quadrature(verts, offsets, MIX)
    ra = sim.partition(p, FIELD, MIX, resolution=sim.DEFAULT_RESOLUTION)
    r = np.full(n, 0.01)
    g = sim.partition(p, FIELD, MIX, kind="gv", radii=r)
    gf = sim.partition(p, FIELD, MIX, kind="gv", radii=r, resolution=4096)
    total = ex.total_mass
    return [
        f"exact vs quadrature (n=100, 3 peaks): max rel mass err "
        f"{np.max(np.abs(ex.mass - m) / m):.1e}, max centroid err / diameter "
        f"{np.max(np.linalg.norm(ex.centroid - first / m[:, None], axis=1)) / FIELD.diameter:.1e}"
        "   (target 1e-6)",
        f"raster {sim.DEFAULT_RESOLUTION}^2 vs exact (n=100): sum|dM|/M "
        f"{np.abs(ex.mass - ra.mass).sum() / total:.1e} (target 2e-3), max centroid err "
        f"{np.max(np.linalg.norm(ex.centroid - ra.centroid, axis=1)) / math.sqrt(1 / n):.2%}"
        " of sqrt(A/n) (target 1 %)",
        f"gv neutral mass at {sim.DEFAULT_RESOLUTION}^2 vs 4096^2: "
        f"{abs(g.neutral_mass - gf.neutral_mass) / total:.1e} of the total (target 2e-3)",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.partition")
    ap.add_argument("--quick", action="store_true", help="n <= 1000, fewer references")
    args = ap.parse_args(argv)
    print(machine_header(("numpy", "scipy", "numba", "shapely")))
    cold, warm = cold_compile_seconds()
    print(f"first call incl. kernel compile: {cold:.2f} s cold cache, {warm:.2f} s warm cache"
          " (process start excluded)")
    print()
    rng = np.random.default_rng(0)
    rows = []
    hdr = f"{'n':>6} {'kind':>8} {'res':>6} {'ms':>9} {'brute ms':>9} {'x brute':>8} " \
          f"{'kdtree ms':>9} {'x kdtree':>8}"
    print(hdr)
    print("-" * len(hdr))
    ns = (10, 100, 1000) if args.quick else (10, 100, 1000, 10000)
    for n in ns:
        p = rng.random((n, 2))
        for kind in ("voronoi", "mw", "gv", "gmw"):
            kw = _args(kind, n, rng)
            for res in ([None] if kind == "voronoi" else []) + [512, 1024]:
                if n == 10000 and (kind != "voronoi" or res is not None):
                    continue
                ms = time_ms(lambda p=p, kind=kind, kw=kw, res=res:
                             sim.partition(p, FIELD, MIX, kind=kind, resolution=res, **kw))
                rres = res or 512
                b_ms = k_ms = math.nan
                if n <= (100 if args.quick else 1000) and not (n == 1000 and rres == 1024):
                    b_ms = time_ms(lambda p=p, kind=kind, kw=kw, rres=rres:
                                   brute(p, kind, rres, **kw), min_time=0.0, min_reps=1)
                if kind == "voronoi":
                    k_ms = time_ms(lambda p=p, rres=rres: kdtree(p, rres), min_time=0.1)
                label = "exact" if res is None else str(res)
                rows.append((n, kind, label, ms, b_ms, k_ms))
                print(f"{n:>6} {kind:>8} {label:>6} {ms:9.2f} {b_ms:9.1f} {b_ms / ms:8.1f} "
                      f"{k_ms:9.1f} {k_ms / ms:8.1f}")
    uni = rng.random((10000, 2))
    ms = time_ms(lambda: sim.partition(uni, FIELD, sim.Uniform()))
    print(f"{10000:>6} {'voronoi':>8} {'exact':>6} {ms:9.2f}   (uniform density)")
    print()
    for line in accuracy():
        print(line)
    print()

    def get(n, kind, res):
        return next(r for r in rows if r[:3] == (n, kind, res))

    checks = [
        ("n=100 mw 512^2 <= 2 ms", get(100, "mw", "512")[3] <= 2),
        ("n=100 gv 512^2 <= 4 ms", get(100, "gv", "512")[3] <= 4),
        ("n=100 gmw 512^2 <= 4 ms", get(100, "gmw", "512")[3] <= 4),
        ("n=100 exact voronoi, 3 peaks <= 5 ms", get(100, "voronoi", "exact")[3] <= 5),
        ("n=1000 mw 1024^2 <= 40 ms", get(1000, "mw", "1024")[3] <= 40),
        ("n=1000 gmw 1024^2 <= 40 ms", get(1000, "gmw", "1024")[3] <= 40),
        ("n=1000 exact voronoi <= 30 ms", get(1000, "voronoi", "exact")[3] <= 30),
        ("mw 512^2 n=100 >= 50x brute", get(100, "mw", "512")[4] / get(100, "mw", "512")[3]
         >= 50),
        ("exact voronoi n=100 >= 5x kdtree raster",
         get(100, "voronoi", "exact")[5] / get(100, "voronoi", "exact")[3] >= 5),
    ]
    if not args.quick:
        checks.append(("n=10000 exact voronoi <= 300 ms",
                       get(10000, "voronoi", "exact")[3] <= 300))
    report(checks)
    return 0


if __name__ == "__main__":
    run_main(main)
