"""Monte-Carlo sweeps: one scenario over many seeds in parallel processes (Fig. 3.6)."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from ._scenario import Scenario, parse_scenario
from ._simulate import simulate

__all__ = ["SweepResult", "run_seed", "sweep"]


def _init_worker() -> None:
    import numba

    numba.set_num_threads(1)  # the processes already use every core


def run_seed(scenario_json: dict, seed: int, t_final: float | None) -> tuple[dict, list, list]:
    """One run of a sweep (top level so worker processes can import it)."""
    res = simulate(parse_scenario(scenario_json), seed=seed, t_final=t_final)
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


def sweep(scenario: Scenario, seeds: Sequence[int], jobs: int | None = None,
          t_final: float | None = None,
          progress: Callable[[int, int], None] | None = None) -> SweepResult:
    """Run ``scenario`` once per seed, ``jobs`` processes at a time (default: all cores)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("sweep: need at least one seed")
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds)))
    data = scenario.model_dump(mode="json", by_alias=True)
    results: dict[int, tuple[dict, list, list]] = {}
    if jobs == 1:
        for k, s in enumerate(seeds):
            results[s] = run_seed(data, s, t_final)
            if progress:
                progress(k + 1, len(seeds))
    else:
        # spawn: numba's threads do not survive fork safely
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"),
                                 initializer=_init_worker) as pool:
            futs = {pool.submit(run_seed, data, s, t_final): s for s in seeds}
            for k, fut in enumerate(as_completed(futs)):
                results[futs[fut]] = fut.result()
                if progress:
                    progress(k + 1, len(seeds))
    longest = max(results.values(), key=lambda r: len(r[1]))
    t = np.array(longest[1])
    H = np.empty((len(seeds), len(t)))
    for row, s in enumerate(seeds):
        h = np.array(results[s][2])
        H[row, : len(h)] = h
        H[row, len(h):] = h[-1]
    return SweepResult(seeds=tuple(seeds), summaries=tuple(results[s][0] for s in seeds),
                       t=t, H=H)
