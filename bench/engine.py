"""Engine step benchmark: ``python -m bench.engine [--quick] [--threads N]``.

One step = every agent's partition + control law + vehicle dynamics + metrics. Measures
ms per step (steps per second) for the ch3-s1 preset and for 100- and 1000-agent teams
under each partition kind and controller, against a reference measured in the same run:
the bare partition call the step needs (so the ratio is the step's overhead factor).
gv / gmw also with 10 % and 30 % faulty agents (each with a view of its own): the step
against the same step with one focused partition per such view (``per_view=True``, the
path the one-pass ``view_cells`` replaced; the same results to the bit), and against the
fault-free step, timed in turn with it (round after round, so a slow spell of the
machine slows both); "H ms" is what the metric H costs as a pass of its own
(``sim.coverage_cost``), the pass the team's guaranteed partition now saves such a step
while every true position lies in its disc (``team_cells``). Then 10,000 agents
fault-free, and the wall time of every preset run to its t_final. The load average is
printed before and after: other processes sharing the cores slow every figure, so
compare ratios measured in the same run.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable

import numba
import numpy as np

from bench._util import interleaved_ms, machine_header, report, run_main, time_ms
from covcon import sim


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


def stepper(params: sim.Params, state: sim.SimState,
            per_view: bool = False) -> Callable[[], None]:
    """One step per call, after enough steps for the delays' history to fill; the steps
    share one cache, as a run's do."""
    s = state
    cache = sim.StepCache()
    for _ in range(6):  # warm up and leave the start (a 0.2 s delay is 4 steps of history)
        s = sim.step(s, None, params, cache=cache)

    def run() -> None:
        nonlocal s
        s = sim.step(s, None, params, per_view=per_view, cache=cache)

    return run


def step_ms(params: sim.Params, state: sim.SimState, steps: int = 20,
            per_view: bool = False) -> float:
    """Median ms of a step (:func:`stepper`)."""
    return time_ms(stepper(params, state, per_view), min_time=0.0 if per_view else 0.5,
                   max_reps=steps * 10, min_reps=steps)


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


def metric_ms(params: sim.Params, state: sim.SimState) -> float:
    """The metric H of a step with delays as a pass of its own: the cost on the
    conventional (MW-)Voronoi of the true positions (Figs. 4.8, 4.10), on the raster of the
    gv / gmw cells, without building those cells (the engine takes it from the team's
    guaranteed pass instead when it can)."""
    p, coef = state.positions, params.cost_coefficient
    kind = "mw" if params.cost == "weighted" else "voronoi"
    w = 1.0 / np.sqrt(coef) if kind == "mw" else None
    res = params.resolution or sim.DEFAULT_RESOLUTION
    return time_ms(lambda: sim.coverage_cost(p, params.field, params.density, coef, kind=kind,
                                             weights=w, resolution=res), min_time=0.3)


def load() -> str:
    """The 1-minute load average and the core count, for the record."""
    return f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.engine")
    ap.add_argument("--quick", action="store_true",
                    help="100 agents only, no 10,000-agent rows and no presets")
    ap.add_argument("--threads", type=int, default=None,
                    help="numba threads (default all; 1 is steadier on a busy machine)")
    args = ap.parse_args(argv)
    if args.threads:
        numba.set_num_threads(args.threads)
    print(machine_header(("numpy", "scipy", "numba", "shapely")))
    print(load())
    print()
    sc = sim.load_preset("ch3-s1") if "ch3-s1" in sim.list_presets() else None
    if sc is not None:
        params, state, _ = sim.build(sc)
        ms = step_ms(params, state)
        print(f"ch3-s1: {ms:.2f} ms/step ({1e3 / ms:.0f} steps/s)")
    hdr = f"{'n':>5} {'kind':>8} {'law':>10} {'faulty':>6} {'ms/step':>9} {'steps/s':>8} " \
          f"{'partition ms':>12} {'x partition':>11} {'per-view ms':>11} {'x faster':>8} " \
          f"{'x fault-free':>12} {'H ms':>6}"
    print(hdr)
    print("-" * len(hdr))
    checks = []
    for n in (100,) if args.quick else (100, 1000):
        for controller in ("coverage", "navigation"):
            for kind in ("voronoi", "mw", "gv", "gmw"):
                # gv / gmw also with faulty agents (each needs its own, focused cell), their
                # steps timed in turn with the fault-free one so that the ratios hold
                shares = (0.0, 0.1, 0.3) if kind in ("gv", "gmw") else (0.0,)
                teams = [team(n, kind, controller, faulty_share=share) for share in shares]
                reps = 10 if n >= 1000 else 20
                times = interleaved_ms([stepper(*t) for t in teams],
                                       min_time=0.5 * len(teams), min_reps=reps,
                                       max_reps=reps * 10)
                by_share = dict(zip(shares, times, strict=True))
                clean = by_share[0.0]
                for share, (params, state) in zip(shares, teams, strict=True):
                    ms = by_share[share]
                    pms = partition_ms(params, state)
                    ref = h_ms = math.nan
                    if share:  # the reference: one focused partition per lone view
                        ref = step_ms(params, state, steps=2 if n >= 1000 else 5,
                                      per_view=True)
                        h_ms = metric_ms(params, state)
                    print(f"{n:>5} {kind:>8} {controller:>10} {share:>6.0%} {ms:9.2f} "
                          f"{1e3 / ms:8.0f} {pms:12.2f} {ms / pms:11.1f} {ref:11.2f} "
                          f"{ref / ms:8.1f} {ms / clean:12.2f} {h_ms:6.2f}", flush=True)
                    if not share:
                        limit = 5.0 if n == 100 else 60.0
                        checks.append((f"n={n} {kind} {controller} fault-free step <= "
                                       f"{limit:g} ms", ms <= limit))
                if kind in ("gv", "gmw"):
                    limit = 2.0 if n == 100 else 3.0
                    checks.append((f"n={n} {kind} {controller} 10 % faulty <= {limit:g}x the "
                                   f"fault-free step", by_share[0.1] <= limit * clean))
                    checks.append((f"n={n} {kind} {controller} 30 % faulty <= 1.5x the 10 % "
                                   f"step", by_share[0.3] <= 1.5 * by_share[0.1]))
    if not args.quick:
        print()
        print(f"{'n':>6} {'kind':>8} {'law':>10} {'ms/step':>9} {'partition ms':>12} "
              f"{'x partition':>11}   (fault-free)")
        for kind in ("voronoi", "mw", "gv", "gmw"):
            params, state = team(10_000, kind, "coverage")
            ms = step_ms(params, state, steps=3)
            pms = partition_ms(params, state)
            print(f"{10_000:>6} {kind:>8} {'coverage':>10} {ms:9.1f} {pms:12.1f} "
                  f"{ms / pms:11.1f}", flush=True)
        print()
        print(f"{'preset':<22} {'steps':>6} {'wall s':>7} {'x real time':>11}  (target <= 10 s; "
              f"a live preset longer than 10 min: >= 10x real time, so speed 10 keeps up)")
        for name in sim.list_presets():
            t0 = time.perf_counter()
            res = sim.simulate(name)
            wall = time.perf_counter() - t0
            fast = float(res.t[-1]) / wall
            print(f"{name:<22} {res.steps:>6} {wall:7.2f} {fast:11.0f}")
            if float(res.t[-1]) > 600.0:  # e.g. demo: half an hour to play with at speed 1
                checks.append((f"preset {name} >= 10x real time", fast >= 10.0))
            else:
                checks.append((f"preset {name} <= 10 s", wall <= 10.0))
    print()
    print(load())
    report(checks)
    return 0


if __name__ == "__main__":
    run_main(main)
