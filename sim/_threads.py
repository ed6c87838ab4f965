"""Numba threads that fit the machine: how many one engine user of this process should use.

numba's default (``NUMBA_NUM_THREADS``: ``os.cpu_count()``) ignores the affinity mask, the
other engine users of the process and the other processes of the machine. A parallel
region ends when its slowest thread does, so a thread that has to share its core with a
busy process makes the whole call wait for that core's time slices.

Measured on a 2-core VM (numba 0.68, the default OpenMP threading layer; the mean time per
call of an mw partition, 100 agents, 512^2 raster, and of one ``demo`` engine step:
``bench.threads``, figures in ``docs/benchmarks.md``): on a quiet machine 2 threads take
0.50-0.62x the time of 1; beside one process spinning on a core the median call is still
fast, but every few calls one waits for the busy core's time slice and the mean is 1.8-2.1x
that of 1 thread (4.4-4.7x when another job kept the other core busy too). The other
remedies measured do not fit: OpenMP's passive wait (``OMP_WAIT_POLICY=passive``) brings
the busy case back to 1.04-1.17x but takes a fifth of the quiet speed-up, and numba's
``workqueue`` layer is slower than OpenMP in both cases. Threads that leave the busy cores
alone are as fast as 1 thread beside the hog (1.00-1.05x) and use both cores when quiet.
So the rule subtracts the cores other processes keep busy:

    threads = max(1, (usable_cores() - floor(busy + 1/2)) // share)

- :func:`usable_cores`: the cores of this process's affinity mask
  (``os.sched_getaffinity``; ``os.cpu_count()`` where there is none), at most
  ``NUMBA_NUM_THREADS``;
- ``busy``: the cores other processes kept busy lately (:func:`busy_cores`: the CPU
  time of the mask's cores in ``/proc/stat`` less this process's own, over a short
  window; 0 where ``/proc`` is missing);
- ``share``: how many engine users of this process run at once (live runs of a server,
  sweep tasks of a machine).

``COVCON_THREADS`` (a positive integer) wins over the rule: that many threads, whatever the
load, at most ``NUMBA_NUM_THREADS``. :class:`ThreadFit` applies the rule now and then while
a run goes on (a busy process may start or end during it). Threads change how fast the
engine is, never its numbers: the kernels sum over fixed chunks in a fixed order.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

__all__ = ["THREADS_ENV", "ThreadFit", "busy_cores", "env_threads", "fit_threads",
           "usable_cores"]

#: the environment variable that fixes the threads of every engine user
THREADS_ENV = "COVCON_THREADS"
_STAT = Path("/proc/stat")
_BUSY_FIELDS = (0, 1, 2, 5, 6)  # user nice system irq softirq (guest is in user; not steal)


def _numba_max() -> int:
    import numba

    # numba.config fills its settings into globals() at import, so mypy cannot see them
    return int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


def _mask() -> set[int] | None:
    getaff = getattr(os, "sched_getaffinity", None)
    if getaff is None:
        return None
    try:
        return set(getaff(0))
    except OSError:
        return None


def usable_cores() -> int:
    """The cores this process may run on: its affinity mask's size (``os.cpu_count()``
    where there is no mask), at least 1 and at most ``NUMBA_NUM_THREADS``."""
    mask = _mask()
    n = len(mask) if mask else (os.cpu_count() or 1)
    return max(1, min(n, _numba_max()))


def env_threads(env: Mapping[str, str] | None = None) -> int | None:
    """``COVCON_THREADS`` of ``env`` (default ``os.environ``) as a positive integer, or
    None where it is unset or empty; ``ValueError`` naming the variable for anything else."""
    raw = (os.environ if env is None else env).get(THREADS_ENV, "").strip()
    if not raw:
        return None
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"{THREADS_ENV}={raw!r}: expected a positive integer (numba "
                         f"threads per engine user)")
    return n


def fit_threads(share: int = 1, *, busy: float = 0.0,
                env: Mapping[str, str] | None = None) -> int:
    """The numba threads one of ``share`` concurrent engine users should use.

    ``COVCON_THREADS`` of ``env`` (default ``os.environ``) wins; else
    ``max(1, (usable_cores() - floor(busy + 1/2)) // share)``, ``busy`` being the cores
    other processes keep busy (:func:`busy_cores`; 0, the default: a quiet machine, as for a
    batch run). Always between 1 and ``NUMBA_NUM_THREADS``.
    """
    if share < 1:
        raise ValueError(f"share {share}: expected at least 1")
    fixed = env_threads(env)
    top = _numba_max()
    if fixed is not None:
        return min(fixed, top)
    free = usable_cores() - max(0, math.floor(busy + 0.5))  # half a core and more: busy
    return max(1, min(free // share, top))


class _CpuClock:
    """CPU time of the mask's cores (``/proc/stat``) and of this process, s, with the
    monotonic time: two readings give the cores other processes kept busy between them."""

    def __init__(self) -> None:
        self.tick = float(os.sysconf("SC_CLK_TCK")) if hasattr(os, "sysconf") else 100.0

    def read(self) -> tuple[float, float, float] | None:
        try:
            lines = _STAT.read_text().splitlines()
        except OSError:
            return None
        mask = _mask()
        total = 0
        for line in lines:
            name, _, rest = line.partition(" ")
            if not name.startswith("cpu") or name == "cpu":
                continue
            if not name[3:].isdigit():
                break
            if mask is not None and int(name[3:]) not in mask:
                continue
            fields = rest.split()
            total += sum(int(fields[i]) for i in _BUSY_FIELDS if i < len(fields))
        own = os.times()
        return time.monotonic(), total / self.tick, own.user + own.system

    @staticmethod
    def busy(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
        wall = b[0] - a[0]
        if wall <= 0:
            return 0.0
        return max(0.0, ((b[1] - a[1]) - (b[2] - a[2])) / wall)


def busy_cores(interval: float = 0.2) -> float:
    """The cores of this process's mask that other processes kept busy over the next
    ``interval`` s (sleeps that long; 0.0 where ``/proc/stat`` cannot be read)."""
    clock = _CpuClock()
    a = clock.read()
    if a is None:
        return 0.0
    time.sleep(interval)
    b = clock.read()
    return 0.0 if b is None else clock.busy(a, b)


class ThreadFit:
    """Fits the calling thread's numba threads (thread-local in numba) while a run goes on.

    ``threads``: a fixed count (at most ``NUMBA_NUM_THREADS``); None: ``COVCON_THREADS``
    where set, else :func:`fit_threads` for ``share`` (an int, or a callable asked each
    time: the live runs now) and the cores other processes kept busy since the previous
    fit. :meth:`apply` is cheap (one ``/proc/stat`` read at most every ``period`` s, a
    no-op in between): call it before each step or now and then.
    """

    def __init__(self, threads: int | None = None, *, share: int | Callable[[], int] = 1,
                 period: float = 1.0, first_window: float = 0.1,
                 env: Mapping[str, str] | None = None) -> None:
        if threads is not None and threads < 1:
            raise ValueError(f"threads {threads}: expected at least 1")
        fixed = env_threads(env) if threads is None else threads
        self.fixed = None if fixed is None else min(fixed, _numba_max())
        self.share = share
        self.period = period
        self.first_window = first_window
        self.threads = self.fixed or 0  #: the count last applied (0: none yet)
        self._clock = _CpuClock()
        self._last: tuple[float, float, float] | None = None  # the clock at the last fit
        self._at: float | None = None  # monotonic s of the last fit

    def _share(self) -> int:
        share = self.share() if callable(self.share) else self.share
        return max(1, int(share))

    def fit(self) -> int:
        """The count for now (reads the clock; applies nothing)."""
        if self.fixed is not None:
            return self.fixed
        now = self._clock.read()
        busy = 0.0
        if now is not None and self._last is not None:
            busy = self._clock.busy(self._last, now)
        self._last = now
        self._at = time.monotonic()
        return fit_threads(self._share(), busy=busy, env={})

    def apply(self, *, force: bool = False) -> int:
        """Set this thread's numba threads to :meth:`fit` if ``period`` s have passed since
        the previous fit (or ``force``); returns the count in force. The first call looks
        at the load for ``first_window`` s (it sleeps that long)."""
        import numba

        if self.fixed is not None:
            n = self.fixed
        elif not force and self._at is not None and time.monotonic() - self._at < self.period:
            return self.threads
        else:
            if self._at is None:
                self._last = self._clock.read()
                if self._last is not None:
                    time.sleep(self.first_window)
            n = self.fit()
        if n != numba.get_num_threads():
            numba.set_num_threads(n)
        self.threads = n
        return n
