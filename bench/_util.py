"""Small timing helpers shared by the benchmarks."""

from __future__ import annotations

import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path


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


def interleaved_ms(fns: list[Callable[[], object]], min_time: float = 0.5,
                   min_reps: int = 10, max_reps: int = 400, block: int = 4) -> list[float]:
    """Median wall time in ms of each of ``fns``, timed in turn: round after round, each
    runs ``block`` times in a row and all but the first of those are timed (the first
    refills the caches the others emptied). A slow spell of the machine then slows all of
    them alike, so their ratios hold better than those of figures taken one by one."""
    times: list[list[float]] = [[] for _ in fns]
    start = time.perf_counter()
    while len(times[0]) < min_reps or (time.perf_counter() - start < min_time
                                       and len(times[0]) < max_reps):
        for fn, out in zip(fns, times, strict=True):
            fn()
            for _ in range(block - 1):
                t0 = time.perf_counter()
                fn()
                out.append((time.perf_counter() - t0) * 1e3)
    return [statistics.median(t) for t in times]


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


def cpu_s(pid: int) -> float:
    """CPU time (user + system) of process ``pid`` so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_share(pid: int, seconds: float) -> float:
    """Cores process ``pid`` used over the next ``seconds`` (CPU time / wall)."""
    c0, t0 = cpu_s(pid), time.monotonic()
    time.sleep(seconds)
    return (cpu_s(pid) - c0) / (time.monotonic() - t0)


def free_port() -> int:
    """A free TCP port on loopback."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def covcon_server(*flags: str, timeout: float = 60.0
                  ) -> Iterator[tuple[subprocess.Popen, str]]:
    """``covcon serve --no-default-run FLAGS`` on a free loopback port with a throw-away
    database; yields ``(process, base URL)`` once it answers, SIGTERMs it at exit."""
    import httpx

    tmp = Path(tempfile.mkdtemp(prefix="covcon-bench-"))
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, "-m", "covcon", "serve", "--port", str(port),
                             "--db", str(tmp / "bench.sqlite"), "--no-default-run", *flags],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + timeout
        while True:
            try:
                if httpx.get(base + "/api/health", timeout=0.5).status_code == 200:
                    break
            except httpx.HTTPError:
                if proc.poll() is not None or time.monotonic() > end:
                    raise RuntimeError("covcon serve did not start") from None
                time.sleep(0.1)
        yield proc, base
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        shutil.rmtree(tmp, ignore_errors=True)
