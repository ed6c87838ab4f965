"""Follow time after a peak drag, for both coverage laws: ``python -m bench.follow``.

A settled team's peak is dragged from (5, 5) to (7.5, 2.5) (3.5 m, as an operator drags it
in the console); the follow time is the simulated time from the drag until every agent is
within 2 % of the field's side (0.2 m) of its centroid for the rest of the horizon, or
"never" within it. Cases, each over ``--seeds`` seeds:

- ``demo``: the demo preset (normalised law), settled for 5 s;
- ``demo, law source``: the same settled team, the law switched to the source's at the
  drag (same gains);
- ``ch3-s1``: the source's scenario and law as they are (gains k1 = 50, k2 = 3, starts in
  [3, 7]^2), settled for its t_final, 25 s.

Also printed: max ||p_i - C_i|| and H 20 s after the drag, and max ||p_i - C_i|| at the end
of the horizon. Simulated time only: the load of the machine changes the wall time, not the
figures.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np

from bench._util import machine_header, run_main
from covcon import sim

NEW_PEAK = (7.5, 2.5)
TOL = 0.2  # m: 2 % of the 10 m field


def follow(sc: sim.Scenario, seed: int, settle: float, horizon: float,
           law: str | None) -> tuple[float, float, float, float]:
    """(follow time s or inf, max ||p - C|| and H 20 s after the drag, max ||p - C|| at
    the end)."""
    run = sim.make_runner(sc, seed, settle + horizon + 1.0)
    while run.t < settle - 1e-9:
        run.advance()
    d = run.params.density
    assert isinstance(d, sim.GaussianMixture)
    moved = sim.build_density(sim.DensitySpec(
        kind="gaussian", normalisation=d.normalisation,
        peaks=[{"mean": NEW_PEAK, "sigma": float(d.sigma_k[0]), "weight": 1.0}]))
    run.edit(replace(run.params, density=moved, law=law or run.params.law))
    t0, last_bad, at20 = run.t, run.t, (math.nan, math.nan)
    while run.t < t0 + horizon - 1e-9:
        f = run.advance()
        err = f.metrics["max_centroid_error"]
        if err >= TOL:
            last_bad = f.t
        if abs(f.t - t0 - 20.0) < 1e-6:
            at20 = (err, f.metrics["H"])
    end = run.frame().metrics["max_centroid_error"]
    return (math.inf if end >= TOL else last_bad + sc.dt - t0), *at20, end


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--horizon", type=float, default=200.0, help="s after the drag")
    args = ap.parse_args()
    print(machine_header(("numpy", "numba")))
    demo, ch3 = sim.load_preset("demo"), sim.load_preset("ch3-s1")
    cases = [("demo", demo, 5.0, None), ("demo, law source", demo, 5.0, "source"),
             ("ch3-s1", ch3, ch3.t_final, None)]
    print(f"\n{'case':<18} {'seed':>4} {'follow (s)':>11} {'max|p-C| @20s':>14} {'H @20s':>8} "
          f"{'max|p-C| end':>13}")
    for label, sc, settle, law in cases:
        for seed in range(args.seeds):
            t, err, h, end = follow(sc, seed, settle, args.horizon, law)
            shown = f"never <{args.horizon:g}" if not np.isfinite(t) else f"{t:.2f}"
            print(f"{label:<18} {seed:>4} {shown:>11} {err:>14.3f} {h:>8.4f} {end:>13.3f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    run_main(main)
