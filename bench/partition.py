"""Partition engine benchmark: ``python -m bench.partition [--quick]``.

Times ``sim.partition`` per kind, agent count and resolution, and prints ratios against
references timed in the same run on the same input:
- ``brute``: numpy over all agents with a running minimum (no N x G temporary), the same
  rule and the same exact pixel moments, moments accumulated with bincount;
- ``kdtree``: scipy cKDTree nearest-site query of every pixel centre + bincount
  (plain Voronoi only).
Then each faulty agent's own cell (its own information vector: the others stale, as discs):
``sim.view_cells`` over all those views in one pass against the reference measured in the
same run, one ``sim.partition(..., focus=i)`` per view, and against the team's full
partition. Also: first-call compile time of the kernels (cold, in a subprocess with an empty
numba cache) and the accuracy of the exact and raster paths. The load average is printed
before and after: compare ratios measured in the same run.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile

import numba
import numpy as np
from scipy.spatial import cKDTree

from bench._util import machine_header, report, run_main, time_ms
from covcon import sim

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
    from covcon.sim import polygon_moments_quadrature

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


def faulty_views(quick: bool) -> list[tuple[int, str, float, float, float]]:
    """Each faulty agent's own cell: one pass over all views against one focused partition
    per view. A faulty agent hears everyone with a delay: it holds the others at stale
    positions (moved by up to ``stale``) as discs of that radius, itself exact."""
    rng = np.random.default_rng(3)
    hdr = f"{'n':>6} {'kind':>8} {'faulty':>6} {'views':>6} {'one pass ms':>11} " \
          f"{'per view ms':>11} {'x faster':>8} {'team ms':>8} {'x team':>7}"
    print(hdr)
    print("-" * len(hdr))
    rows = []
    for n in (100,) if quick else (100, 1000):
        p = rng.random((n, 2))
        stale = 0.5 / math.sqrt(n)  # half the mean spacing: the cells shrink, most survive
        old = np.clip(p + rng.uniform(-stale, stale, (n, 2)) / math.sqrt(2), 0.0, 1.0)
        w = rng.uniform(0.5, 1.5, n)
        for kind in ("gv", "gmw"):
            kw = {"weights": w} if kind == "gmw" else {}
            team = time_ms(lambda p=p, kind=kind, kw=kw: sim.partition(
                p, FIELD, MIX, kind=kind, radii=np.zeros(len(p)), **kw), min_time=0.2)
            for share in (0.1, 0.3):
                lone = np.flatnonzero(rng.random(n) < share)
                views = np.repeat(old[None], len(lone), axis=0)
                views[np.arange(len(lone)), lone] = p[lone]
                radii = np.full((len(lone), n), stale)
                radii[np.arange(len(lone)), lone] = 0.0
                one = time_ms(lambda views=views, radii=radii, lone=lone, kind=kind, kw=kw:
                              sim.view_cells(views, FIELD, MIX, lone, kind=kind, radii=radii,
                                             **kw), min_time=0.2)

                def each(views=views, radii=radii, lone=lone, kind=kind, kw=kw):
                    for v, i in enumerate(lone):
                        sim.partition(views[v], FIELD, MIX, kind=kind, radii=radii[v],
                                      focus=int(i), **kw)

                per = time_ms(each, min_time=0.0, min_reps=1 if n >= 1000 else 3)
                print(f"{n:>6} {kind:>8} {share:>6.0%} {len(lone):>6} {one:11.2f} {per:11.1f} "
                      f"{per / one:8.1f} {team:8.2f} {one / team:7.2f}", flush=True)
                rows.append((n, kind, share, one, per))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.partition")
    ap.add_argument("--quick", action="store_true", help="n <= 1000, fewer references")
    ap.add_argument("--threads", type=int, default=None,
                    help="numba threads (default all; 1 is steadier on a busy machine)")
    args = ap.parse_args(argv)
    if args.threads:
        numba.set_num_threads(args.threads)
    print(machine_header(("numpy", "scipy", "numba", "shapely")))
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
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
                ms = time_ms(lambda p=p, kind=kind, kw=kw, res=res:
                             sim.partition(p, FIELD, MIX, kind=kind, resolution=res, **kw))
                rres = res or 512
                b_ms = k_ms = math.nan
                if n <= (100 if args.quick else 1000) and not (n == 1000 and rres == 1024):
                    b_ms = time_ms(lambda p=p, kind=kind, kw=kw, rres=rres:
                                   brute(p, kind, rres, **kw), min_time=0.0, min_reps=1)
                if kind == "voronoi" and n < 10000:
                    k_ms = time_ms(lambda p=p, rres=rres: kdtree(p, rres), min_time=0.1)
                label = "exact" if res is None else str(res)
                rows.append((n, kind, label, ms, b_ms, k_ms))
                print(f"{n:>6} {kind:>8} {label:>6} {ms:9.2f} {b_ms:9.1f} {b_ms / ms:8.1f} "
                      f"{k_ms:9.1f} {k_ms / ms:8.1f}")
    uni = rng.random((10000, 2))
    ms = time_ms(lambda: sim.partition(uni, FIELD, sim.Uniform()))
    print(f"{10000:>6} {'voronoi':>8} {'exact':>6} {ms:9.2f}   (uniform density)")
    print()
    faulty = faulty_views(args.quick)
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
        checks.append(("n=10000 exact voronoi <= 100 ms",
                       get(10000, "voronoi", "exact")[3] <= 100))
        for kind in ("voronoi", "mw", "gv", "gmw"):
            ratio = get(10000, kind, "512")[3] / get(1000, kind, "512")[3]
            checks.append((f"n=10000 {kind} 512^2 <= 12x n=1000 ({ratio:.1f}x)", ratio <= 12))
    for n, kind, share, one, each in faulty:
        checks.append((f"n={n} {kind} {share:.0%} faulty: one pass faster than per view "
                       f"({each / one:.1f}x)", one < each))
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    report(checks)
    return 0


if __name__ == "__main__":
    run_main(main)
