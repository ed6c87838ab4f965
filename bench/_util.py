"""Small timing helpers shared by the benchmarks."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from importlib import metadata


def time_ms(fn: Callable[[], object], min_time: float = 0.3, max_reps: int = 200,
            min_reps: int = 3) -> float:
    """Median wall time of ``fn()`` in ms, after one warm-up call."""
    fn()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < min_reps or (time.perf_counter() - start < min_time
                                    and len(times) < max_reps):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def machine_header(packages: tuple[str, ...]) -> str:
    """One block naming the machine, cores and package versions."""
    import numba

    lines = [f"machine: {platform.machine()} {platform.processor() or ''}".rstrip(),
             f"cores: {os.cpu_count()} (numba threads {numba.get_num_threads()})",
             f"python {platform.python_version()}"]
    vers = []
    for p in packages:
        try:
            vers.append(f"{p} {metadata.version(p)}")
        except metadata.PackageNotFoundError:
            vers.append(f"{p} (absent)")
    lines.append(", ".join(vers))
    return "\n".join(lines)


def report(checks: list[tuple[str, bool]]) -> None:
    """Print each target as PASS / FAIL."""
    print()
    for name, ok in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {name}")


def run_main(main: Callable[[], int]) -> None:
    """Run a benchmark's main, print its wall time and exit with its code."""
    import sys

    t0 = time.perf_counter()
    code = main()
    print(f"(bench took {time.perf_counter() - t0:.0f} s)")
    sys.exit(code)
