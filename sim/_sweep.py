"""Sweeps: one scenario over a grid of parameter values times many seeds (Fig. 3.6).

A grid maps dotted scenario paths (those of ``Scenario.with_overrides``) to lists of
values; its points are their cartesian product (the first path varies slowest) and every
point runs once per seed. The runs go

- to this process (``jobs=1``), one after another;
- to a process pool of ``jobs`` spawned processes (the default: every core);
- to a Dask cluster (``cluster``): ``"local"`` starts a ``distributed.LocalCluster`` of
  ``jobs`` worker processes on loopback, ``"tcp://HOST:PORT"`` submits to a running
  scheduler whose workers have covcon installed (``pip install covcon[cluster]``). Dask
  runs again, elsewhere, the runs of a worker that dies (up to its ``allowed-failures``).

Runs come back as they finish (``on_run``). In :func:`grid_sweep` a run that raises is
recorded with its error and the sweep goes on; every record carries the key of its
scenario (the point's values applied) and t_final, so a sweep given an earlier sweep's
records (``done``) runs only the (point, seed) pairs they lack: an interrupted sweep
resumes. :func:`sweep` (seeds only) stops at the first error, raising it.

Cancelling (``cancel``, a :class:`threading.Event`) raises :class:`SweepCancelled` within
about 0.1 s: pool workers are terminated and joined, a local cluster is closed, and a
remote scheduler drops the sweep's tasks (one already running finishes on its worker,
unused). Any other way out (an error, Ctrl-C) ends them the same way.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import logging
import math
import multiprocessing as mp
import os
import queue
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ._scenario import Scenario, ScenarioError, parse_scenario
from ._simulate import simulate
from ._threads import ThreadFit, env_threads, fit_threads

__all__ = ["CLUSTER_EXTRA", "GridPoint", "GridSweepResult", "PointStats", "RunRecord",
           "SweepCancelled", "SweepResult", "end_pool", "expand_grid", "grid_sweep",
           "init_worker", "point_stats", "run_seed", "sweep"]

_POLL_S = 0.1  # how often a parallel sweep looks at ``cancel`` while runs go on
#: what to install for ``cluster`` (named in the error when dask is missing)
CLUSTER_EXTRA = "pip install covcon[cluster]"

Grid = Mapping[str, Sequence[Any]]
_Out = tuple[dict, list, list]  # one run's summary, t and H
#: called as each run ends: (task index, its output, or the exception it raised)
_Done = Callable[[int, "_Out | None", "BaseException | None"], None]


class SweepCancelled(Exception):
    """The sweep's ``cancel`` event was set; its workers have been ended."""


def init_worker(threads: int = 1) -> None:
    """Initializer of a process pool that runs the engine (sweeps, the server's scenario
    checker): ``threads`` numba threads each (a sweep gives :func:`sim.fit_threads` for
    its number of workers: 1 where they use every core), Ctrl-C left to the parent, and
    the worker ends when its parent does, even one killed by SIGKILL or the OOM killer (a
    pool worker holds both ends of its task pipe, so it would never see end of file and
    would live on)."""
    import numba

    # numba.config fills its settings into globals() at import, so mypy cannot see them
    numba.set_num_threads(max(1, min(threads,
                                     numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    # Ctrl-C reaches the whole process group: the parent ends the workers, which must not
    # each stop with a traceback (or, caught by the pool, go on to their next seed)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="covcon-parent-watch", daemon=True).start()


def run_seed(scenario_json: dict, seed: int, t_final: float | None,
             progress: Callable[[float, float], None] | None = None
             ) -> tuple[dict, list, list]:
    """One run of a sweep (top level so worker processes can import it)."""
    res = simulate(parse_scenario(scenario_json), seed=seed, t_final=t_final,
                   progress=progress)
    return res.summary(), res.t.tolist(), res.metrics["H"].tolist()


def _run_on_worker(scenario_json: dict, seed: int, t_final: float | None,
                   threads: int | None = None) -> _Out:
    """One run in a Dask worker's thread (numba's thread count is per calling thread):
    ``threads`` (a local cluster's fit), else the worker's ``COVCON_THREADS`` or 1 (a
    remote worker's machine and its other tasks are unknown here)."""
    import numba

    n = threads if threads is not None else (env_threads() or 1)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    return run_seed(scenario_json, seed, t_final)


# --- grids -------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class GridPoint:
    """One point of a grid: its index (cartesian order), its values (path -> value) and
    the scenario with them applied; ``key`` names that scenario's runs for ``t_final``
    (what a resumed sweep matches, with the seed)."""

    index: int
    values: dict[str, Any]
    scenario: Scenario
    key: str


def _key(data: dict, t_final: float | None) -> str:
    text = json.dumps({"scenario": data, "t_final": t_final}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def expand_grid(scenario: Scenario, grid: Grid, t_final: float | None = None
                ) -> tuple[GridPoint, ...]:
    """The points of ``grid`` over ``scenario`` (an empty grid: the scenario itself).

    Raises :class:`sim.ScenarioError` naming the path and value of the first that does
    not apply (no such field, or a value the scenario schema refuses).
    """
    axes = {str(path): list(axis) for path, axis in grid.items()}
    for path, axis in axes.items():
        if not axis:
            raise ScenarioError(f"grid {path}: no values")
        for value in axis:  # each value alone first: the error names its path
            try:
                scenario.with_overrides({path: value})
            except ScenarioError as exc:
                raise ScenarioError(f"grid {path}={json.dumps(value)}: {exc}") from None
    points = []
    for index, combo in enumerate(itertools.product(*axes.values())):
        values = dict(zip(axes, combo, strict=True))
        try:
            sc = scenario.with_overrides(values) if values else scenario
        except ScenarioError as exc:  # values valid alone but not together
            raise ScenarioError(f"grid point {json.dumps(values)}: {exc}") from None
        points.append(GridPoint(index, values, sc,
                                _key(sc.model_dump(mode="json", by_alias=True), t_final)))
    return tuple(points)


@dataclass(frozen=True, eq=False)
class RunRecord:
    """One run of a grid sweep: its grid point (index and values), seed and scenario key;
    its summary (``Result.summary()``) and H(t) on its time base ``t (K,)`` s, ``H (K,)``,
    or, for a run that raised, ``summary`` None, ``error`` ("Type: message") and empty
    ``t`` / ``H``."""

    point: int
    values: dict[str, Any]
    seed: int
    key: str
    summary: dict | None
    error: str | None
    t: np.ndarray
    H: np.ndarray

    @property
    def ok(self) -> bool:
        return self.error is None

    def row(self) -> dict:
        """The run as one table row: point, grid values, seed, the summary's fields and
        error (``summaries.json``, the server's per-run results)."""
        return {"point": self.point, "grid": self.values, "seed": self.seed,
                **{k: v for k, v in (self.summary or {}).items() if k != "seed"},
                "error": self.error}

    def to_json(self) -> dict:
        """A JSON-able dict (exact floats); :meth:`from_json` reads it back."""
        return {"point": self.point, "values": self.values, "seed": self.seed,
                "key": self.key, "summary": self.summary, "error": self.error,
                "t": self.t.tolist(), "H": self.H.tolist()}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> RunRecord:
        return cls(point=int(data["point"]), values=dict(data["values"]),
                   seed=int(data["seed"]), key=str(data["key"]), summary=data["summary"],
                   error=data["error"], t=np.asarray(data["t"], dtype=np.float64),
                   H=np.asarray(data["H"], dtype=np.float64))


def _stack(series: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Runs' ``(t, H)`` on the longest one's time base: ``t (K,)``, ``H (S, K)`` (a run
    that stopped early keeps its last value)."""
    if not series:
        return np.zeros(0), np.zeros((0, 0))
    t = np.asarray(max(series, key=lambda s: len(s[0]))[0], dtype=np.float64)
    H = np.empty((len(series), len(t)))
    for row, (_, h) in enumerate(series):
        H[row, : len(h)] = h
        H[row, len(h):] = h[-1]
    return t, H


def _mean_std(values: Iterable[float]) -> tuple[float, float]:
    """Mean and (population) std of the finite values; NaN for none."""
    x = np.array([v for v in values if math.isfinite(v)], dtype=np.float64)
    return (float(x.mean()), float(x.std())) if x.size else (math.nan, math.nan)


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


@dataclass(frozen=True, eq=False)
class PointStats:
    """One grid point's results over its successful runs: ``metrics`` (each numeric
    summary field, e.g. ``H_final``) and ``H_at_times`` (report time "t" in s -> H) map
    to ``(mean, std)`` (NaN where no run gave one); mean and std of H(t) on ``t (K,)``
    s: ``mean_H (K,)``, ``std_H (K,)``. ``runs``: successful runs, ``failed``: the rest."""

    point: int
    values: dict[str, Any]
    runs: int
    failed: int
    metrics: dict[str, tuple[float, float]]
    H_at_times: dict[str, tuple[float, float]]
    t: np.ndarray
    mean_H: np.ndarray
    std_H: np.ndarray


def point_stats(points: Sequence[GridPoint], runs: Iterable[RunRecord]) -> list[PointStats]:
    """Per grid point statistics of ``runs`` (any subset of a sweep's runs: a sweep
    still going gives its points so far)."""
    by_point: dict[int, list[RunRecord]] = {p.index: [] for p in points}
    for r in runs:
        by_point.setdefault(r.point, []).append(r)
    out = []
    for p in points:
        recs = by_point[p.index]
        ok = [r.summary for r in recs if r.summary is not None]
        names = list(dict.fromkeys(k for s in ok for k, v in s.items()
                                   if k != "seed" and (_number(v) or v is None)))
        metrics = {k: _mean_std(math.nan if s.get(k) is None else float(s[k]) for s in ok)
                   for k in names}
        times = list(dict.fromkeys(k for s in ok for k in s.get("H_at_times") or {}))
        at = {k: _mean_std(float(s.get("H_at_times", {}).get(k, math.nan)) for s in ok)
              for k in times}
        t, H = _stack([(r.t, r.H) for r in recs if r.ok])
        out.append(PointStats(point=p.index, values=p.values, runs=len(ok),
                              failed=len(recs) - len(ok), metrics=metrics, H_at_times=at,
                              t=t, mean_H=H.mean(axis=0) if len(ok) else t.copy(),
                              std_H=H.std(axis=0) if len(ok) else t.copy()))
    return out


@dataclass(frozen=True, eq=False)
class GridSweepResult:
    """A grid sweep: its axes (path -> values), points, seeds and every run's record in
    point order, then seed order (``runs[point.index * len(seeds) + k]``); ``resumed``:
    runs taken from ``done`` rather than run."""

    grid: dict[str, tuple[Any, ...]]
    points: tuple[GridPoint, ...]
    seeds: tuple[int, ...]
    runs: tuple[RunRecord, ...]
    resumed: int

    @property
    def failed(self) -> tuple[RunRecord, ...]:
        return tuple(r for r in self.runs if not r.ok)

    def stats(self) -> list[PointStats]:
        """:func:`point_stats` of every point."""
        return point_stats(self.points, self.runs)

    def seed_result(self, point: int = 0) -> SweepResult:
        """One point's runs as a seeds-only :class:`SweepResult` (``ValueError`` if one
        of them failed)."""
        recs = [r for r in self.runs if r.point == point]
        bad = [r for r in recs if r.summary is None]
        if bad or not recs:
            raise ValueError(f"grid point {point}: {len(bad)} of {len(recs)} runs failed")
        t, H = _stack([(r.t, r.H) for r in recs])
        return SweepResult(seeds=tuple(r.seed for r in recs),
                           summaries=tuple(r.summary for r in recs if r.summary is not None),
                           t=t, H=H)


# --- where runs go ------------------------------------------------------------------------

def end_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's worker processes and join them (``shutdown(cancel_futures=True)``
    alone lets the running tasks finish): the end of a sweep, or of the server's scenario
    checker past its budget."""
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


def _drain(futs: Mapping[Any, int], outcome: Callable[[Any], tuple[_Out | None,
                                                                  BaseException | None]],
           done: _Done, check: Callable[[], None]) -> None:
    """Hand each future's outcome to ``done`` as it finishes, looking at ``check`` every
    ``_POLL_S`` s (concurrent.futures and Dask futures alike)."""
    finished: queue.SimpleQueue = queue.SimpleQueue()
    for fut in futs:
        fut.add_done_callback(finished.put)
    for _ in range(len(futs)):
        while True:
            check()
            try:
                fut = finished.get(timeout=_POLL_S)
                break
            except queue.Empty:
                continue
        out, exc = outcome(fut)
        done(futs[fut], out, exc)


def _pool_outcome(fut: Any) -> tuple[_Out | None, BaseException | None]:
    exc = fut.exception()
    if isinstance(exc, BrokenProcessPool):  # a worker died: the pool has gone with it
        raise exc
    return (None, exc) if exc is not None else (fut.result(), None)


def _dask_outcome(fut: Any) -> tuple[_Out | None, BaseException | None]:
    if fut.status == "finished":
        return fut.result(), None
    try:  # "error": the run's exception, or KilledWorker once Dask gave up on it
        exc = fut.exception()
    except BaseException as err:  # "cancelled" (by the scheduler), "lost"
        exc = err
    return None, exc if exc is not None else RuntimeError(f"dask task {fut.status}")


def _connect(cluster: str, workers: int) -> tuple[Any, Any]:
    """A Dask client of ``cluster`` and the LocalCluster it started (None for an
    address)."""
    client = _client()
    if cluster != "local":
        return client(cluster, set_as_default=False), None
    from distributed import LocalCluster

    # Ctrl-C reaches the whole process group: SIGINT is ignored while the cluster starts
    # (a few seconds), so its worker processes inherit it ignored (the parent ends them, as
    # the pool's workers do) and the cluster is never left half started; a press then is
    # lost. Handlers can be set only in the main thread (not in a server's sweep thread).
    main = threading.current_thread() is threading.main_thread()
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        # no dashboard; the scheduler's HTTP routes (health, metrics) on a free loopback
        # port rather than 8787, which another cluster may hold. Dask logs nothing: a
        # run's failure comes back as its error, and closing a cluster whose workers are
        # mid-run (Ctrl-C, cancel) makes them log lost heartbeats
        local = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                             host="127.0.0.1", dashboard_address=None,
                             scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                             silence_logs=logging.CRITICAL)
    finally:
        if main:
            signal.signal(signal.SIGINT, handler if handler is not None
                          else signal.default_int_handler)
    try:
        return client(local, set_as_default=False), local
    except BaseException:
        local.close()
        raise


def _client() -> Any:
    """``distributed.Client``, or an ImportError naming the extra to install."""
    try:
        from distributed import Client
    except ImportError:
        raise ImportError(f"a Dask cluster needs dask[distributed]: {CLUSTER_EXTRA}"
                          ) from None
    return Client


def _check_cluster(cluster: str | None) -> None:
    """Refuse a ``cluster`` that is neither None, "local" nor a scheduler address."""
    if cluster is not None and cluster != "local" and "://" not in cluster:
        raise ValueError(f"cluster {cluster!r}: expected 'local' or a scheduler address "
                         f"such as tcp://HOST:8786")


def _execute(tasks: Sequence[tuple[dict, int]], t_final: float | None, jobs: int | None,
             cluster: str | None, done: _Done, cancel: threading.Event | None) -> None:
    """Run each ``(scenario JSON, seed)`` of ``tasks``; ``done(index, output, exception)``
    in this thread as each ends (it may raise to end the sweep)."""
    _check_cluster(cluster)

    def check(*_: object) -> None:
        if cancel is not None and cancel.is_set():
            raise SweepCancelled("sweep cancelled")

    workers = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    if cluster is not None:
        # a local cluster's workers share this machine; a remote one's are fitted there
        threads = fit_threads(share=workers) if cluster == "local" else None
        client, local = _connect(cluster, workers)
        token = uuid.uuid4().hex[:8]
        futs: dict[Any, int] = {}
        try:
            for i, (data, seed) in enumerate(tasks):
                futs[client.submit(_run_on_worker, data, seed, t_final, threads,
                                   pure=False, key=f"covcon-run-{token}-{i}")] = i
            _drain(futs, _dask_outcome, done, check)
        except BaseException:  # cancelled, Ctrl-C, done() raised: no task goes on
            with contextlib.suppress(Exception):  # a client that lost its scheduler
                client.cancel(list(futs), force=True)
            raise
        finally:
            client.close()
            if local is not None:
                local.close()
    elif workers == 1:
        import numba

        # this thread runs them all: every usable core, fewer while other processes keep
        # some busy (re-fitted every 50 steps, with the progress check)
        fit = ThreadFit()
        before = numba.get_num_threads()

        def step_check(*_: object) -> None:
            fit.apply()
            check()

        try:
            for i, (data, seed) in enumerate(tasks):
                check()
                fit.apply()
                try:
                    out = run_seed(data, seed, t_final, progress=step_check)
                except SweepCancelled:
                    raise
                except Exception as exc:
                    done(i, None, exc)
                    continue
                done(i, out, None)
        finally:
            numba.set_num_threads(before)
    else:
        # spawn: numba's threads do not survive fork safely; each worker its share of the
        # usable cores (1 where the workers use them all), or COVCON_THREADS
        pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                   initializer=init_worker,
                                   initargs=(fit_threads(share=workers),))
        try:
            _drain({pool.submit(run_seed, data, seed, t_final): i
                    for i, (data, seed) in enumerate(tasks)}, _pool_outcome, done, check)
        except BaseException:  # cancelled, a worker died, Ctrl-C: no worker goes on
            end_pool(pool)
            raise
        pool.shutdown(wait=True)


# --- the two sweeps ----------------------------------------------------------------------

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
          progress: Callable[[int, int], None] | None = None,
          cancel: threading.Event | None = None, cluster: str | None = None) -> SweepResult:
    """Run ``scenario`` once per seed, ``jobs`` processes at a time (default: all cores),
    or on the Dask ``cluster``; the first run that raises ends the sweep with its error.

    ``progress(done, total)`` after each seed. Setting ``cancel`` stops the sweep within
    about 0.1 s (with ``jobs=1``, in-process: within 50 steps of the current seed) by
    raising :class:`SweepCancelled`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("sweep: need at least one seed")
    data = scenario.model_dump(mode="json", by_alias=True)
    results: dict[int, _Out] = {}

    def done(i: int, out: _Out | None, exc: BaseException | None) -> None:
        if exc is not None:
            raise exc
        assert out is not None
        results[i] = out
        if progress:
            progress(len(results), len(seeds))

    _execute([(data, s) for s in seeds], t_final, jobs, cluster, done, cancel)
    ordered = [results[i] for i in range(len(seeds))]
    t, H = _stack([(np.asarray(o[1]), np.asarray(o[2])) for o in ordered])
    return SweepResult(seeds=tuple(seeds), summaries=tuple(o[0] for o in ordered), t=t, H=H)


def grid_sweep(scenario: Scenario, grid: Grid, seeds: Sequence[int], *,
               jobs: int | None = None, cluster: str | None = None,
               t_final: float | None = None, done: Iterable[RunRecord] = (),
               on_run: Callable[[RunRecord], None] | None = None,
               progress: Callable[[int, int], None] | None = None,
               cancel: threading.Event | None = None) -> GridSweepResult:
    """Run every point of ``grid`` (see :func:`expand_grid`) once per seed.

    ``jobs``: processes of the pool or of a local cluster (default: every core; 1 with
    no ``cluster``: in this process); ``cluster``: None, "local" or a scheduler address.
    ``done``: records of an earlier sweep; a (point, seed) pair with a successful record
    of the same key is not run again (failed ones are). ``on_run(record)`` and
    ``progress(done, total)`` (over the runs left to do) as each run ends, in the calling
    thread. A run that raises is recorded (``error``) and the sweep goes on; ``cancel``
    as in :func:`sweep`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("sweep: need at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError("sweep: seeds repeat")
    _check_cluster(cluster)
    points = expand_grid(scenario, grid, t_final)
    earlier = {(r.key, r.seed): r for r in done if r.ok}
    runs: dict[tuple[int, int], RunRecord] = {}
    todo: list[tuple[GridPoint, int]] = []
    for p in points:
        for s in seeds:
            old = earlier.get((p.key, s))
            if old is None:
                todo.append((p, s))
            else:
                runs[p.index, s] = replace(old, point=p.index, values=p.values)
    resumed = len(runs)

    def finished(i: int, out: _Out | None, exc: BaseException | None) -> None:
        p, s = todo[i]
        if out is None:
            rec = RunRecord(p.index, p.values, s, p.key, None, f"{type(exc).__name__}: {exc}",
                            np.zeros(0), np.zeros(0))
        else:
            rec = RunRecord(p.index, p.values, s, p.key, out[0], None,
                            np.asarray(out[1], dtype=np.float64),
                            np.asarray(out[2], dtype=np.float64))
        runs[p.index, s] = rec
        if on_run:
            on_run(rec)
        if progress:
            progress(len(runs) - resumed, len(todo))

    if todo:
        data = {p.index: p.scenario.model_dump(mode="json", by_alias=True)
                for p, _ in todo}
        _execute([(data[p.index], s) for p, s in todo], t_final, jobs, cluster, finished,
                 cancel)
    return GridSweepResult(grid={k: tuple(v) for k, v in grid.items()}, points=points,
                           seeds=tuple(seeds),
                           runs=tuple(runs[p.index, s] for p in points for s in seeds),
                           resumed=resumed)
