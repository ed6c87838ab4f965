"""Threads that fit the machine: ``python -m bench.threads [--quick]``.

Times two workloads, an mw partition (100 agents, 512^2 raster, three peaks) and one engine
step of the ``demo`` preset (``sim.make_runner(...).advance()``), with numba threads set

- to 1 (the reference of each condition),
- to every usable core (``sim.usable_cores()``),
- by ``sim.ThreadFit`` (what ``covcon run``, a sweep run in-process and, once wired, a live
  run use: ``COVCON_THREADS``, else ``sim.fit_threads`` with the cores other processes
  kept busy, re-fitted every 0.5 s; its ``apply()`` is timed with each call),

on a quiet machine and with one CPU hog beside this process (a subprocess spinning
``while True: pass``, killed after). The settings take turns, round after round (a slow
spell of the machine slows them alike); each block's first call is not timed. The figure is
the mean time per call (what a run's throughput sees: a thread that waits for a busy
core's time slice makes a call slow now and then, which a median hides), the median beside
it, and the ratio of each mean to the 1-thread mean measured in the same condition. The
load average and the cores other processes kept busy (``sim.busy_cores``) are printed
before and after each condition: another job on the machine makes "quiet" a busy machine,
and the checks of a quiet machine are then left out.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from bench._util import machine_header, report, run_main
from covcon import sim

FIELD = sim.Field.rectangle(0.0, 0.0, 1.0, 1.0)
MIX = sim.GaussianMixture([(0.25, 0.3), (0.8, 0.7), (0.4, 0.85)], sigma=0.15)
PRESET = "demo"


def partition_call() -> Callable[[], object]:
    rng = np.random.default_rng(0)
    p, w = rng.random((100, 2)), rng.uniform(0.5, 1.5, 100)
    return lambda: sim.partition(p, FIELD, MIX, kind="mw", weights=w, resolution=512)


def step_call() -> Callable[[], object]:
    sc = sim.load_preset(PRESET)
    box = [sim.make_runner(sc)]

    def step() -> object:
        if box[0].done:  # a fresh run at t_final (the demo runs 36,000 steps)
            box[0] = sim.make_runner(sc)
        return box[0].advance()

    return step


@dataclass
class Setting:
    """A thread count, or ``fit`` (a ThreadFit applied before each call)."""

    label: str
    threads: int | None  # None: fit
    fit: sim.ThreadFit | None = None
    chosen: list[int] = field(default_factory=list)

    def enter(self) -> None:
        if self.threads is not None:
            numba.set_num_threads(self.threads)
        else:
            self.fit = self.fit or sim.ThreadFit(period=0.5)
            numba.set_num_threads(self.fit.apply(force=True))

    def before_call(self) -> None:
        if self.fit is not None and self.threads is None:
            n = self.fit.apply()
            if numba.get_num_threads() != n:
                numba.set_num_threads(n)
            self.chosen.append(n)


def measure(work: dict[str, Callable[[], object]], settings: list[Setting], seconds: float,
            block_s: float) -> dict[tuple[str, str], list[float]]:
    """ms per call of each workload under each setting, in turns for ``seconds``."""
    times: dict[tuple[str, str], list[float]] = {(s.label, w): [] for s in settings
                                                 for w in work}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for s in settings:
            for name, fn in work.items():
                s.enter()
                s.before_call()
                fn()  # refills the caches, launches the threads
                out = times[s.label, name]
                stop = time.monotonic() + block_s
                while time.monotonic() < stop:
                    s.before_call()
                    t0 = time.perf_counter()
                    fn()
                    out.append((time.perf_counter() - t0) * 1e3)
    return times


def hog() -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    time.sleep(0.5)  # started and spinning
    return proc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.threads")
    ap.add_argument("--quick", action="store_true", help="shorter rounds (about 1 minute)")
    args = ap.parse_args(argv)
    seconds = 20.0 if args.quick else 75.0
    block_s = 0.2 if args.quick else 0.3
    before = numba.get_num_threads()
    print(machine_header(("numpy", "numba")))
    usable = sim.usable_cores()
    work = {"partition": partition_call(), "step": step_call()}
    for fn in work.values():  # compiled (or loaded from the cache) before any timing
        fn()
    print(f"threading layer {numba.threading_layer() if _launched() else '?'}; usable cores "
          f"{usable} (affinity {len(os.sched_getaffinity(0))}), NUMBA_NUM_THREADS "
          f"{numba.config.NUMBA_NUM_THREADS}, {sim.THREADS_ENV}="
          f"{os.environ.get(sim.THREADS_ENV, '(unset)')}")
    workers = os.cpu_count() or 1
    print(f"sweeps: {workers} pool workers get {sim.fit_threads(share=workers)} thread(s) "
          f"each; jobs=1 (in-process) and covcon run: ThreadFit, "
          f"{sim.fit_threads()} on a quiet machine")
    counts = sorted({1, usable})
    checks: list[tuple[str, bool]] = []
    hdr = f"{'condition':<9} {'workload':<10} {'setting':<9} {'threads':>7} {'mean ms':>8} " \
          f"{'median':>7} {'calls':>6} {'x 1 thread':>10}"
    for cond in ("quiet", "1 hog"):
        proc = hog() if cond != "quiet" else None
        try:
            busy = sim.busy_cores(0.5)
            print()
            print(f"{cond}: load average {os.getloadavg()[0]:.2f}, other processes keep "
                  f"{busy:.2f} cores busy")
            settings = [Setting(f"{n} thr", n) for n in counts] + [Setting("fit", None)]
            times = measure(work, settings, seconds, block_s)
            after = sim.busy_cores(0.5)
            print(f"{cond}: after it other processes keep {after:.2f} cores busy")
        finally:
            if proc is not None:
                proc.kill()
                proc.wait()
        print(hdr)
        print("-" * len(hdr))
        fit = settings[-1]
        for name in work:
            ref = statistics.fmean(times["1 thr", name])
            for s in settings:
                t = times[s.label, name]
                mean = statistics.fmean(t)
                n = (f"{min(s.chosen)}-{max(s.chosen)}" if min(s.chosen) != max(s.chosen)
                     else str(s.chosen[0])) if s.threads is None else str(s.threads)
                print(f"{cond:<9} {name:<10} {s.label:<9} {n:>7} {mean:8.2f} "
                      f"{statistics.median(t):7.2f} {len(t):>6} {mean / ref:10.2f}")
            ratio = statistics.fmean(times["fit", name]) / ref
            checks.append((f"{cond}: {name} with fit threads no slower than 1 thread "
                           f"({ratio:.2f}x, noise 10 %)", ratio <= 1.10))
            quiet = cond == "quiet" and max(busy, after) < 0.5
            if cond == "quiet" and not quiet and name == "partition":
                print("quiet: not so (another job on the machine): the checks of a quiet "
                      "machine are left out")
            if quiet and name == "partition" and usable > 1:
                checks.append((f"quiet: partition with fit threads faster than 1 thread "
                               f"({ratio:.2f}x)", ratio < 0.9))
        spread = {n: fit.chosen.count(n) / len(fit.chosen) for n in sorted(set(fit.chosen))}
        print(f"{cond}: fit chose " + ", ".join(f"{n} thread(s) for {share:.0%}"
                                                for n, share in spread.items())
              + " of the calls")
        if cond == "quiet" and max(busy, after) < 0.5:
            most = statistics.mode(fit.chosen)
            checks.append((f"quiet: fit uses every usable core ({most} of {usable})",
                           most == usable))
    numba.set_num_threads(before)
    print()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    report(checks)
    return 0


def _launched() -> bool:
    try:
        numba.threading_layer()
    except ValueError:  # no parallel region has run yet
        return False
    return True


if __name__ == "__main__":
    run_main(main)
