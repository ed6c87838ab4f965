"""Does any choice keep every pair of agents beyond R_col (Section 5.4, Fig. 5.6)?

The source says the distances between agents stay above R_col = 0.8 m in chapter 5's
scenarios. This runs ch5-s1 and ch5-s2 over the values the source leaves open, the start
spread, the gain alpha of (5.7) and dt, and prints the smallest distance between two agents
over each run beside R_col, with the body contacts and how far H fell:

    .venv/bin/python scripts/ch5_rcol_sweep.py [--jobs 2]

Start spread: ch5-s1's 2-1-2 pattern scaled about its centre by the factor (1: the preset's,
1.17 m apart), then moved to stay 0.5 m inside the field; ch5-s2's random starts with
placement.min_separation set to it (m).
"""

from __future__ import annotations

import argparse
import itertools
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from covcon import sim

SPREADS = {"ch5-s1": (1.0, 1.5, 2.0), "ch5-s2": (1.0, 1.5)}
ALPHAS = (2.0, 5.0, 10.0, 20.0)
DTS = (0.05, 0.02)
SEEDS = {"ch5-s1": (0,), "ch5-s2": (0, 1, 2)}


def scenario(name: str, spread: float, alpha: float, dt: float) -> sim.Scenario:
    sc = sim.load_preset(name)
    over: dict = {"gains.nav": alpha, "dt": dt}
    if name == "ch5-s1":
        p = np.array([a.p for a in sc.agents])
        c = p.mean(axis=0)
        q = c + spread * (p - c)
        x0, y0, x1, y1 = sc.field.rectangle
        q += np.maximum(0.0, np.array([x0, y0]) + 0.5 - q.min(axis=0))
        q += np.minimum(0.0, np.array([x1, y1]) - 0.5 - q.max(axis=0))
        for i, qi in enumerate(q):
            over[f"agents.{i}.p"] = [float(qi[0]), float(qi[1])]
    else:
        over["placement.min_separation"] = spread
    return sc.with_overrides(over)


def run(args: tuple[str, float, float, float, int]) -> tuple:
    import numba

    numba.set_num_threads(1)
    name, spread, alpha, dt, seed = args
    r = sim.simulate(scenario(name, spread, alpha, dt), seed=seed)
    m = r.metrics
    return (name, spread, alpha, dt, seed, float(m["min_pairwise_distance"].min()),
            int(m["collisions"].max()), int(m["obstacle_intrusions"].max()),
            float(m["H"][-1] / m["H"][0]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    jobs = ap.parse_args().jobs
    grid = [(name, s, a, dt, seed) for name in SPREADS
            for s, a, dt in itertools.product(SPREADS[name], ALPHAS, DTS)
            for seed in SEEDS[name]]
    t0 = time.time()
    print(f"{'preset':<8}{'spread':>7}{'alpha':>7}{'dt':>6}{'seed':>5}{'min dist':>10}"
          f"{'> R_col':>8}{'contacts':>9}{'H end/H0':>10}", flush=True)
    rows = []
    with ProcessPoolExecutor(jobs) as ex:
        for row in ex.map(run, grid):
            name, s, a, dt, seed, dmin, col, intr, hr = row
            r_col = sim.load_preset(name).controller.r_col
            print(f"{name:<8}{s:>7g}{a:>7g}{dt:>6g}{seed:>5}{dmin:>10.3f}"
                  f"{'yes' if dmin > r_col else 'no':>8}{col + intr:>9}{hr:>10.4f}", flush=True)
            rows.append(row)
    best = max(rows, key=lambda x: x[5])
    print(f"runs with every pair beyond R_col: {sum(x[5] > 0.8 for x in rows)} of {len(rows)}; "
          f"largest smallest distance {best[5]:.3f} m ({best[0]}, spread {best[1]:g}, "
          f"alpha {best[2]:g}, dt {best[3]:g}); {time.time() - t0:.0f} s with {jobs} jobs")


if __name__ == "__main__":
    main()
