"""Sweeps started over REST: a grid of scenario values x seeds (:func:`sim.grid_sweep`) on a
process pool per sweep, or on the Dask cluster of the server's settings (``sweep_cluster``:
"local" starts a LocalCluster per sweep, an address submits to a running scheduler).

At most ``max_sweeps`` sweeps run at once (their pools share the cores); later ones wait,
``queued``, and start in the order they came as running ones end. A sweep goes ``queued ->
running -> finished | failed | cancelled``; cancelling (:meth:`SweepManager.cancel`, or the
server shutting down: :meth:`SweepManager.close`) terminates its worker processes (a
remote scheduler drops its tasks). ``interrupted`` is left for sweeps of a server that died
without shutting down. A run that raises is recorded in its row and the sweep goes on; it
fails only when every run did.

As runs end (at most once a second) the store gets ``done``, the per-run ``results``
rows and, in its ``mean`` column, ``{"points": [per grid point statistics], "t", "mean_H",
"std_H"}`` (the last three for a sweep of one point; a store written before grids has only
them).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covcon import sim

from ..store import Store
from ._errors import Conflict, NotFound
from ._live import new_id

__all__ = ["SweepManager"]

OPEN = ("queued", "running")
_FLUSH_S = 1.0  # at most this often a running sweep writes its results so far
_CURVE_SAMPLES = 500  # per grid point's mean H(t) in the store / REST


def _ms(pair: tuple[float, float]) -> dict[str, float | None]:
    return {k: v if math.isfinite(v) else None for k, v in zip(("mean", "std"), pair,
                                                                 strict=True)}


def _curve(t: np.ndarray, mean: np.ndarray, std: np.ndarray, samples: int | None
           ) -> dict[str, list[float]]:
    """``t``, ``mean_H``, ``std_H``; decimated to about ``samples`` (keeping the last)."""
    idx = np.arange(len(t))
    if samples is not None and len(t) > samples:
        idx = np.unique(np.append(idx[:: math.ceil(len(t) / samples)], len(t) - 1))
    return {"t": t[idx].tolist(), "mean_H": mean[idx].tolist(), "std_H": std[idx].tolist()}


def _aggregate(points: tuple[sim.GridPoint, ...], runs: list[sim.RunRecord]) -> dict[str, Any]:
    """What the store's ``mean`` column holds for ``runs`` so far (see the module doc)."""
    stats = sim.point_stats(points, runs)
    out: dict[str, Any] = {"points": [
        {"point": s.point, "values": s.values, "runs": s.runs, "failed": s.failed,
         "metrics": {k: _ms(v) for k, v in s.metrics.items()},
         "H_at_times": {k: _ms(v) for k, v in s.H_at_times.items()},
         "mean": _curve(s.t, s.mean_H, s.std_H, _CURVE_SAMPLES) if s.runs else None}
        for s in stats]}
    if len(stats) == 1 and stats[0].runs:
        s = stats[0]
        out.update(_curve(s.t, s.mean_H, s.std_H, None))
    return out


@dataclass
class _Sweep:
    """A sweep this server may still run: its inputs, its cancel flag, its thread."""

    id: str
    scenario: sim.Scenario
    grid: dict[str, list[Any]]
    points: tuple[sim.GridPoint, ...]
    seeds: list[int]
    t_final: float | None
    jobs: int | None
    cluster: str | None
    status: str = "queued"
    cancel: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


class SweepManager:
    """The server's sweeps: a FIFO queue in front of at most ``max_sweeps`` running ones,
    each on its own thread driving :func:`sim.grid_sweep`."""

    def __init__(self, store: Store, max_sweeps: int = 1) -> None:
        self.store = store
        self.max_sweeps = max(1, max_sweeps)
        self._lock = threading.Lock()  # orders start / end / cancel of sweeps
        self._queue: deque[_Sweep] = deque()
        self._open: dict[str, _Sweep] = {}  # queued and running
        self._closed = False

    def start(self, preset: str, scenario: sim.Scenario, seeds: list[int],
              t_final: float | None, jobs: int | None, request: dict,
              grid: dict[str, list[Any]] | None = None, cluster: str | None = None) -> str:
        """Store the sweep and run it now, or queue it while ``max_sweeps`` run. ``grid``
        must apply to ``scenario`` (:func:`sim.expand_grid`); ``cluster`` as in
        :func:`sim.grid_sweep` (the server's setting, never a request's)."""
        grid = dict(grid or {})
        job = _Sweep(new_id(), scenario, grid, sim.expand_grid(scenario, grid, t_final),
                     list(seeds), t_final, jobs, cluster)
        total = len(job.points) * len(job.seeds)
        with self._lock:
            if self._closed:
                raise Conflict("the server is shutting down")
            self.store.add_sweep(job.id, preset, request, total=total, status="queued")
            self._open[job.id] = job
            self._queue.append(job)
            self._pump()
        return job.id

    def _pump(self) -> None:
        """Start queued sweeps while fewer than ``max_sweeps`` run (under ``_lock``)."""
        running = sum(j.status == "running" for j in self._open.values())
        while self._queue and running < self.max_sweeps and not self._closed:
            job = self._queue.popleft()
            job.status = "running"
            self.store.update_sweep(job.id, status="running")
            job.thread = threading.Thread(target=self._work, args=(job,),
                                          name=f"sweep-{job.id}", daemon=True)
            job.thread.start()
            running += 1

    def _work(self, job: _Sweep) -> None:
        runs: list[sim.RunRecord] = []
        flushed = [time.monotonic()]
        order = {s: k for k, s in enumerate(job.seeds)}

        def write(**extra: Any) -> None:
            runs.sort(key=lambda r: (r.point, order[r.seed]))
            self.store.update_sweep(job.id, done=len(runs), results=[r.row() for r in runs],
                                    mean=_aggregate(job.points, runs), **extra)

        def on_run(rec: sim.RunRecord) -> None:
            runs.append(rec)
            if time.monotonic() - flushed[0] >= _FLUSH_S:
                write()
                flushed[0] = time.monotonic()

        final: dict = {"status": "failed", "error": "the sweep ended unexpectedly"}
        try:
            sim.grid_sweep(job.scenario, job.grid, job.seeds, jobs=job.jobs,
                           cluster=job.cluster, t_final=job.t_final, on_run=on_run,
                           cancel=job.cancel)
            failed = [r for r in runs if not r.ok]
            final = {"status": "failed" if len(failed) == len(runs) else "finished",
                     "error": f"{len(failed)} of {len(runs)} runs failed; first: "
                              f"{failed[0].error}" if failed else None}
        except sim.SweepCancelled:
            pass  # cancel() has stored the status
        except Exception as exc:  # a failed sweep reports why; the server goes on
            final = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        finally:
            with self._lock:
                self._open.pop(job.id, None)
                # a cancel that came as the sweep ended wins: the operator was told so
                if not job.cancel.is_set():
                    write(**final)
                elif runs:
                    write()  # the runs that had ended, under the cancelled status
                self._pump()

    def cancel(self, sid: str, reason: str | None = None, wait: float = 30.0) -> dict | None:
        """Cancel a queued or running sweep: status ``cancelled``; a running one's worker
        processes are terminated and joined before this returns (up to ``wait`` s). None
        for an unknown sweep; :class:`Conflict` for one that has ended."""
        with self._lock:
            job = self._open.get(sid)
            if job is None:
                row = self.store.sweep(sid)
                if row is None:
                    return None
                raise Conflict(f"sweep {sid!r} is {row['status']}; only queued or running "
                               f"sweeps can be cancelled")
            job.cancel.set()
            self.store.update_sweep(sid, status="cancelled", error=reason)
            if job.status == "queued":
                self._queue.remove(job)
                self._open.pop(sid)
            thread = job.thread
        if thread is not None:
            thread.join(wait)
        return self.get(sid)

    def get(self, sid: str) -> dict | None:
        row = self.store.sweep(sid)
        if row is None:
            return None
        total = max(row["total"], 1)
        results = row["results"] or []
        agg = dict(row["mean"] or {})
        points = agg.pop("points", [])
        return {"id": row["id"], "preset": row["preset"], "status": row["status"],
                "total": row["total"], "done": row["done"], "progress": row["done"] / total,
                "failed": sum(r.get("error") is not None for r in results),
                "grid": (row["request"] or {}).get("grid") or {}, "results": results,
                "points": points, "mean": agg or None, "error": row["error"]}

    def record(self, sid: str) -> dict:
        """:meth:`get` for a sweep that must exist (one just started, or listed by the
        store); :class:`NotFound` otherwise."""
        out = self.get(sid)
        if out is None:
            raise NotFound(f"unknown sweep {sid!r}")
        return out

    def close(self, wait: float = 30.0) -> None:
        """Shutting down: cancel every queued and running sweep (``cancelled``, error "the
        server shut down") and join them, their worker processes ended."""
        with self._lock:
            self._closed = True
            jobs = list(self._open.values())
        for job in jobs:
            try:
                self.cancel(job.id, reason="the server shut down", wait=wait)
            except Conflict:  # it ended meanwhile
                continue
