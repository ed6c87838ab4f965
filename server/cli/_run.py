"""``covcon presets`` (the built-in scenarios) and ``covcon run`` (one run, headless)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from covcon import sim

from ._common import Progress, add_scenario_args, scenario


def _presets(args: argparse.Namespace) -> int:
    del args
    for name in sim.list_presets():
        sc = sim.load_preset(name)
        models = sorted({a.model for a in sc.agents})
        print(f"{name:<22} {len(sc.agents):>4} agents ({', '.join(models)}), "
              f"{sc.partition.kind}, {sc.controller.kind}, t_final {sc.t_final:g} s  "
              f"{sc.description.splitlines()[0] if sc.description else ''}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from covcon.sim.report import plot_run, write_run

    sc = scenario(args)
    out = Path(args.out)
    # a batch run: every usable core (or COVCON_THREADS), fewer while other processes keep
    # some busy (re-fitted now and then, with the progress bar)
    fit = sim.ThreadFit()
    fit.apply()
    bar = Progress(f"run {sc.name}")

    def progress(done: float, total: float) -> None:
        fit.apply()
        bar(done, total)

    t0 = time.perf_counter()
    res = sim.simulate(sc, seed=args.seed, t_final=args.t_final, progress=progress)
    wall = time.perf_counter() - t0
    summary = write_run(res, out)
    if args.plot:
        plot_run(res, out)
    print(f"{sc.name} seed {res.seed}: {summary['steps']} steps to t = "
          f"{summary['t_final']:.3g} s in {wall:.2f} s; H {summary['H_initial']:.5g} -> "
          f"{summary['H_final']:.5g}, max |p - C| {summary['max_centroid_error_final']:.3g} m,"
          f" min distance {summary['min_pairwise_distance'] or float('nan'):.3g} m; "
          f"wrote {out}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    sub.add_parser("presets", help="list the built-in scenarios").set_defaults(func=_presets)
    run = sub.add_parser("run", help="run a preset or scenario file headless")
    add_scenario_args(run)
    run.add_argument("--seed", type=int, default=None)
    run.set_defaults(func=_run)
