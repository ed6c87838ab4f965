"""Engine step benchmark: ``python -m bench.engine [--quick]``.

One step = every agent's partition + control law + vehicle dynamics + metrics. Measures
ms per step (steps per second) for the ch3-s1 preset and for 100- and 1000-agent teams
under each partition kind and controller, against a reference measured in the same run:
the bare partition call the step needs (so the ratio is the step's overhead factor).
Also wall time of every preset run to its t_final.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import sim
from bench._util import machine_header, report, run_main, time_ms


def team(n: int, kind: str, controller: str, faulty_share: float = 0.0,
         seed: int = 0) -> tuple[sim.Params, sim.SimState]:
    """n agents in a 10 m square with three peaks; gv / gmw runs get faulty links."""
    rng = np.random.default_rng(seed)
    field = sim.Field.rectangle(0, 0, 10, 10)
    density = sim.GaussianMixture([(2, 2), (8, 7), (4, 8)], sigma=1.2)
    model = sim.make_model("single" if controller == "navigation" else "double", v_max=2.0)
    faulty = rng.random(n) < faulty_share
    agents = tuple(
        sim.AgentParams(id=str(i), model=model, alpha=float(rng.uniform(0.5, 2.0)),
                        health=float(rng.uniform(0.3, 1.0)) if kind == "gmw" else 1.0,
                        faulty=bool(faulty[i]), delay=0.2 if faulty[i] else 0.0,
                        gains=sim.Gains(k1=5.0, k2=2.0))
        for i in range(n))
    params = sim.Params(field=field, density=density, agents=agents, dt=0.05, kind=kind,
                        controller=controller, r_col=min(0.8, 5.0 / math.sqrt(n)),
                        cost="weighted" if kind in ("mw", "gmw") else "half")
    state = sim.initial_state(params, rng.uniform(0.2, 9.8, (n, 2)))
    return params, state


def step_ms(params: sim.Params, state: sim.SimState, steps: int = 20) -> float:
    s = state
    for _ in range(3):  # warm up and leave the start
        s = sim.step(s, None, params)

    def run():
        nonlocal s
        s = sim.step(s, None, params)

    return time_ms(run, min_time=0.5, max_reps=steps * 10, min_reps=steps)


def partition_ms(params: sim.Params, state: sim.SimState) -> float:
    p = state.positions
    kw = {}
    if params.kind in ("mw", "gmw"):
        ar = params.arrays
        kw["weights"] = np.sqrt(ar["health"] / ar["alpha"])
    if params.kind in ("gv", "gmw"):
        kw["radii"] = np.zeros(len(p))
    return time_ms(lambda: sim.partition(p, params.field, params.density, kind=params.kind,
                                         **kw), min_time=0.3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.engine")
    ap.add_argument("--quick", action="store_true", help="skip 1000 agents and presets")
    args = ap.parse_args(argv)
    print(machine_header(("numpy", "scipy", "numba", "shapely")))
    print()
    sc = sim.load_preset("ch3-s1") if "ch3-s1" in sim.list_presets() else None
    if sc is not None:
        params, state, _ = sim.build(sc)
        ms = step_ms(params, state)
        print(f"ch3-s1: {ms:.2f} ms/step ({1e3 / ms:.0f} steps/s)")
    hdr = f"{'n':>5} {'kind':>8} {'law':>10} {'faulty':>6} {'ms/step':>9} {'steps/s':>8} " \
          f"{'partition ms':>12} {'x partition':>11}"
    print(hdr)
    print("-" * len(hdr))
    checks = []
    for n in (100,) if args.quick else (100, 1000):
        for controller in ("coverage", "navigation"):
            for kind in ("voronoi", "mw", "gv", "gmw"):
                # gv / gmw also with 10 % faulty agents: each needs its own (focused) cell
                for share in (0.0, 0.1) if kind in ("gv", "gmw") else (0.0,):
                    params, state = team(n, kind, controller, faulty_share=share)
                    ms = step_ms(params, state, steps=10 if n >= 1000 else 20)
                    pms = partition_ms(params, state)
                    print(f"{n:>5} {kind:>8} {controller:>10} {share:>6.0%} {ms:9.2f} "
                          f"{1e3 / ms:8.0f} {pms:12.2f} {ms / pms:11.1f}")
                    limit = 5.0 if n == 100 else 60.0
                    checks.append((f"n={n} {kind} {controller} faulty {share:.0%} step <= "
                                   f"{limit:g} ms", ms <= limit))
    if not args.quick:
        print()
        print(f"{'preset':<22} {'steps':>6} {'wall s':>7}  (target <= 10 s)")
        for name in sim.list_presets():
            t0 = time.perf_counter()
            res = sim.simulate(name)
            wall = time.perf_counter() - t0
            print(f"{name:<22} {res.steps:>6} {wall:7.2f}")
            checks.append((f"preset {name} <= 10 s", wall <= 10.0))
    report(checks)
    return 0


if __name__ == "__main__":
    run_main(main)
