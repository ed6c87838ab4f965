"""Chapter 6 search benchmark: ``python -m bench.search [--quick | --table2]``.

On the ch6-sim maps (100 x 100 cells, 3 targets + the virtual target, 3 search UAVs,
horizon 5, 3 actions: 243 paths per vehicle) after 60 s of mission, measures against
references computed in the same run (and checks that each gives the same numbers):

- building the presence look-up table of [6.4] with no cache (target <= 10 s);
- a DP decision of all vehicles (:func:`sim.search.decide`, cooperation on) against a plain
  Python loop over every path of every vehicle (gain [6.3] without cooperation, the path's
  footprints from ``footprint_cells``); parity: that loop vs ``path_scores`` without
  cooperation;
- one Bayes update of every map by every vehicle's report (``apply_observations``) against
  the textbook per-map update on full-grid masks;
- the priority [6.7] from the maps (``map_priority``, separable exact cell integrals)
  against a 2-D FFT convolution with the same exact kernel (``scipy.signal.fftconvolve``);
- ``ch6-sim`` to 240 s headless, and the 25-seed ``ch6-sim`` sweep on every core
  (``--table2``: all six Table 2 variants, as ``covcon sweep ch6-sim --seeds 25`` runs them).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import replace

import numpy as np
from scipy.signal import fftconvolve

import covcon.sim.search as search
from bench._util import machine_header, report, run_main, time_ms
from covcon import sim
from covcon.sim.mission import build_mission, mission_step


def mission_at(t: float, seed: int = 0):
    """ch6-sim's mission params and state after ``t`` s."""
    mp, st, rng = build_mission(sim.load_preset("ch6-sim"), seed)
    while st.t < t - 1e-9:
        st = mission_step(st, mp, rng)
    return mp, st


def naive_scores(state: search.SearchState, params: search.SearchParams) -> np.ndarray:
    """Gain [6.3] of every path without cooperation, one path at a time ``(V, A^T)``."""
    grid, maps = state.maps.grid, state.maps
    psum = maps.p.sum(axis=0).reshape(-1)  # every map weighted 1 (nothing localised here)
    turns = [math.radians(a) for a in params.turn_angles_deg]
    A, T = len(turns), params.horizon
    spc = params.samples(grid) / (params.step_length / min(grid.dx, grid.dy))
    out = np.zeros((len(state.positions), A ** T))
    for v in range(len(state.positions)):
        for path in range(A ** T):
            acts = [(path // A ** (T - 1 - k)) % A for k in range(T)]
            p, h, seen, g = state.positions[v].copy(), float(state.headings[v]), set(), 0.0
            for k, a in enumerate(acts):
                h += turns[a]
                q = p + params.step_length * np.array([math.cos(h), math.sin(h)])
                new = [c for c in search.footprint_cells(grid, p, q, spc).tolist()
                       if c not in seen]
                seen.update(new)
                g += (params.discount * params.survival) ** (k + 1) * psum[new].sum()
                p = q
            out[v, path] = g
    return out


def naive_bayes(p: np.ndarray, footprints, detected: np.ndarray, gamma: float,
                eps: float) -> np.ndarray:
    """Section 6.3.1 map by map, vehicle by vehicle, on full-grid masks."""
    p = p.copy()
    for v, fp in enumerate(footprints):
        mask = np.zeros(p.shape[1:], dtype=bool)
        mask.flat[fp] = True
        for m in range(p.shape[0]):
            d = bool(detected[v, m]) if m < detected.shape[1] else False
            n_in = p[m][mask].sum()
            a, b = (gamma, eps) if d else (1 - gamma, 1 - eps)
            den = a * n_in + b * (p[m].sum() - n_in)
            p[m] = np.where(mask, p[m] * a, p[m] * b) / den
    return p


def fft_priority(maps: search.ProbabilityMaps, sigma: float) -> np.ndarray:
    """[6.7] by one 2-D FFT convolution with the exact cell-integral kernel (source
    normalisation), built independently of the engine's kernels."""
    from scipy.special import ndtr

    grid = maps.grid

    def k1(h: float, n: int) -> np.ndarray:  # unit Gaussian's mass in the cell d cells away
        d = np.arange(-(n - 1), n)
        return ndtr((d + 0.5) * h / sigma) - ndtr((d - 0.5) * h / sigma)

    total = maps.p[:maps.n_targets].sum(axis=0)
    c = 1.0 / (sigma * math.sqrt(2.0 * math.pi))
    scale = c * 2.0 * math.pi * sigma ** 2 / (grid.dx * grid.dy)
    return scale * fftconvolve(total, np.outer(k1(grid.dy, grid.ny), k1(grid.dx, grid.nx)),
                               mode="same")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.search")
    ap.add_argument("--quick", action="store_true", help="skip the 240 s run and the sweep")
    ap.add_argument("--table2", action="store_true",
                    help="time all six Table 2 variants x 25 seeds (about 10 min)")
    args = ap.parse_args(argv)
    print(machine_header(("numpy", "scipy", "numba")))
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    mp, st = mission_at(60.0)
    s, prm, table = st.search, mp.search, mp.table
    print(f"maps {s.maps.grid.ny} x {s.maps.grid.nx} x {s.maps.n_maps}, {len(s.positions)} "
          f"search vehicles, horizon {prm.horizon}, {len(prm.turn_angles_deg)} actions")
    checks = []
    rows = []

    # the interference look-up table [6.4], built afresh as on a machine without the cache
    t0 = time.perf_counter()
    search.presence_table(s.maps.grid, prm, use_cache=False)
    lut = time.perf_counter() - t0
    print(f"presence look-up table built from scratch: {lut:.2f} s")
    checks.append(("look-up table built <= 10 s when missing", lut <= 10.0))

    # DP decision (cooperation on, as in the preset)
    dp = time_ms(lambda: search.decide(s, prm, table), min_time=0.5)
    inner = replace(s, positions=np.array([[500.0, 500.0], [300.0, 320.0], [700.0, 420.0]]),
                    headings=np.array([0.3, 2.0, -1.2]))
    solo = replace(prm, cooperation=False, terminal_weight=0.0)  # the loop has no cost-to-go
    t0 = time.perf_counter()
    ref = naive_scores(inner, solo)
    naive = (time.perf_counter() - t0) * 1e3
    err = float(np.abs(search.path_scores(inner, solo) - ref).max() / max(ref.max(), 1e-300))
    rows.append(("DP decision, 3 vehicles", dp, naive, f"gain rel. diff {err:.1e}"))
    checks.append(("DP decision <= 5 ms", dp <= 5.0))
    checks.append(("DP gains match the per-path loop (rel <= 1e-12)", err <= 1e-12))

    # Bayes update of all maps
    fps = tuple(search.footprint_cells(s.maps.grid, p, p + 10.0 * np.array([1.0, 0.5]))
                for p in s.positions)
    det = np.array([[True, False, False], [False, False, True], [False, False, False]])
    by = time_ms(lambda: search.apply_observations(s.maps, fps, det, prm.gamma, prm.eps),
                 min_time=0.3)
    nb = time_ms(lambda: naive_bayes(s.maps.p, fps, det, prm.gamma, prm.eps), min_time=0.3)
    got = search.apply_observations(s.maps, fps, det, prm.gamma, prm.eps).p
    err = float(np.abs(got - naive_bayes(s.maps.p, fps, det, prm.gamma, prm.eps)).max())
    rows.append(("Bayes update, all maps", by, nb, f"max abs diff {err:.1e}"))
    checks.append(("Bayes update <= 0.5 ms", by <= 0.5))

    # priority from the maps
    pr = time_ms(lambda: search.map_priority(s.maps, mp.sigma, mp.normalisation), min_time=0.3)
    fp_ms = time_ms(lambda: fft_priority(s.maps, mp.sigma), min_time=0.3)
    mine = search.map_priority(s.maps, mp.sigma, mp.normalisation).values
    other = fft_priority(s.maps, mp.sigma)
    err = float(np.abs(mine - other).max() / np.abs(other).max())
    rows.append(("priority [6.7] from maps", pr, fp_ms, f"rel. diff {err:.1e}"))
    checks.append(("priority <= 5 ms", pr <= 5.0))
    checks.append(("priority matches the FFT convolution (rel <= 1e-9)", err <= 1e-9))

    print()
    print(f"{'operation':<28}{'ms':>9}{'reference ms':>14}{'x faster':>10}  check")
    for name, ms, rf, note in rows:
        print(f"{name:<28}{ms:9.3f}{rf:14.3f}{rf / ms:10.1f}  {note}")
    print("references: DP = a Python loop over the 3 x 243 paths (no cooperation); Bayes = "
          "per-map full-grid masks; priority = 2-D FFT convolution")

    if not args.quick:
        print()
        t0 = time.perf_counter()
        res = sim.simulate("ch6-sim", seed=0)
        wall = time.perf_counter() - t0
        print(f"ch6-sim to {res.t[-1]:g} s headless: {wall:.2f} s ({res.steps} steps, "
              f"{1e3 * wall / res.steps:.1f} ms/step)")
        checks.append(("ch6-sim to 240 s <= 30 s", wall <= 30.0))
        from covcon.sim import sweep
        from covcon.sim.table2 import sweep_table2

        t0 = time.perf_counter()
        if args.table2:
            sweep_table2(range(25))
            what = "25-seed Table 2 sweep (6 variants, 150 runs)"
        else:
            sweep(sim.load_preset("ch6-sim"), range(25))
            what = "25-seed ch6-sim sweep"
        wall = time.perf_counter() - t0
        print(f"{what} on {os.cpu_count()} cores: {wall:.0f} s")
        checks.append((f"{what} <= 600 s", wall <= 600.0))
    report(checks)
    return 0


if __name__ == "__main__":
    run_main(main)
