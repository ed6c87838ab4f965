"""Monte-Carlo sweeps: one scenario over many seeds in parallel processes (Fig. 3.6).

A sweep can be cancelled (``cancel``, a :class:`threading.Event`): it raises
:class:`SweepCancelled` and its worker processes are terminated and joined, never left to
finish their seeds. Any other way out (an error, Ctrl-C) ends them the same way.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from ._scenario import Scenario, parse_scenario
from ._simulate import simulate

__all__ = ["SweepCancelled", "SweepResult", "run_seed", "sweep"]

_POLL_S = 0.1  # how often a parallel sweep looks at ``cancel`` while seeds run


class SweepCancelled(Exception):
    """The sweep's ``cancel`` event was set; its workers have been ended."""


def _init_worker() -> None:
    import numba

    numba.set_num_threads(1)  # the processes already use every core
    # Ctrl-C reaches the whole process group: the parent ends the workers, which must not
    # each stop with a traceback (or, caught by the pool, go on to their next seed)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_seed(scenario_json: dict, seed: int, t_final: float | None,
             progress: Callable[[float, float], None] | None = None
             ) -> tuple[dict, list, list]:
    """One run of a sweep (top level so worker processes can import it)."""
    res = simulate(parse_scenario(scenario_json), seed=seed, t_final=t_final,
                   progress=progress)
    return res.summary(), res.t.tolist(), res.metrics["H"].tolist()


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Per-seed summaries (seed order) and H(t) on the common time base ``t (K,)``:
    ``H (S, K)`` (a run that stopped early keeps its last value)."""

    seeds: tuple[int, ...]
    summaries: tuple[dict, ...]
    t: np.ndarray
    H: np.ndarray

    @property
    def mean_H(self) -> np.ndarray:
        return self.H.mean(axis=0)

    @property
    def std_H(self) -> np.ndarray:
        return self.H.std(axis=0)


def _end_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's worker processes and join them (``shutdown(cancel_futures=True)``
    alone lets the running seeds finish)."""
    # Python 3.14 has pool.terminate_workers(); before it the process table is private
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5.0)
        if p.is_alive():  # SIGTERM ignored or stuck in a kernel: SIGKILL
            p.kill()
            p.join(timeout=5.0)
    pool.shutdown(wait=True, cancel_futures=True)


def sweep(scenario: Scenario, seeds: Sequence[int], jobs: int | None = None,
          t_final: float | None = None,
          progress: Callable[[int, int], None] | None = None,
          cancel: threading.Event | None = None) -> SweepResult:
    """Run ``scenario`` once per seed, ``jobs`` processes at a time (default: all cores).

    ``progress(done, total)`` after each seed. Setting ``cancel`` stops the sweep within
    about 0.1 s (with ``jobs=1``, in-process: within 50 steps of the current seed) by
    raising :class:`SweepCancelled`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("sweep: need at least one seed")
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds)))
    data = scenario.model_dump(mode="json", by_alias=True)
    results: dict[int, tuple[dict, list, list]] = {}

    def check(*_: object) -> None:
        if cancel is not None and cancel.is_set():
            raise SweepCancelled("sweep cancelled")

    if jobs == 1:
        for k, s in enumerate(seeds):
            check()
            results[s] = run_seed(data, s, t_final, progress=check if cancel else None)
            if progress:
                progress(k + 1, len(seeds))
    else:
        # spawn: numba's threads do not survive fork safely
        pool = ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"),
                                   initializer=_init_worker)
        try:
            futs: dict[Future, int] = {pool.submit(run_seed, data, s, t_final): s
                                       for s in seeds}
            pending = set(futs)
            while pending:
                check()
                done, pending = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                for fut in done:
                    results[futs[fut]] = fut.result()
                    if progress:
                        progress(len(results), len(seeds))
        except BaseException:  # cancelled, a seed failed, Ctrl-C: no worker goes on
            _end_pool(pool)
            raise
        pool.shutdown(wait=True)
    longest = max(results.values(), key=lambda r: len(r[1]))
    t = np.array(longest[1])
    H = np.empty((len(seeds), len(t)))
    for row, s in enumerate(seeds):
        h = np.array(results[s][2])
        H[row, : len(h)] = h
        H[row, len(h):] = h[-1]
    return SweepResult(seeds=tuple(seeds), summaries=tuple(results[s][0] for s in seeds),
                       t=t, H=H)
