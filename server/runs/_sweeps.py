"""Sweeps started over REST: a process pool per sweep, progress kept in the store.

At most ``max_sweeps`` sweeps run at once (their pools share the cores); later ones wait,
``queued``, and start in the order they came as running ones end. A sweep goes ``queued ->
running -> finished | failed | cancelled``; cancelling (:meth:`SweepManager.cancel`, or the
server shutting down: :meth:`SweepManager.close`) terminates its worker processes.
``interrupted`` is left for sweeps of a server that died without shutting down.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import sim

from ..store import Store
from ._live import Conflict, NotFound, new_id

__all__ = ["SweepManager"]

OPEN = ("queued", "running")


@dataclass
class _Sweep:
    """A sweep this server may still run: its inputs, its cancel flag, its thread."""

    id: str
    scenario: sim.Scenario
    seeds: list[int]
    t_final: float | None
    jobs: int | None
    status: str = "queued"
    cancel: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


class SweepManager:
    """The server's sweeps: a FIFO queue in front of at most ``max_sweeps`` running ones,
    each on its own thread driving :func:`sim.sweep`."""

    def __init__(self, store: Store, max_sweeps: int = 1) -> None:
        self.store = store
        self.max_sweeps = max(1, max_sweeps)
        self._lock = threading.Lock()  # orders start / end / cancel of sweeps
        self._queue: deque[_Sweep] = deque()
        self._open: dict[str, _Sweep] = {}  # queued and running
        self._closed = False

    def start(self, preset: str, scenario: sim.Scenario, seeds: list[int],
              t_final: float | None, jobs: int | None, request: dict) -> str:
        """Store the sweep and run it now, or queue it while ``max_sweeps`` run."""
        job = _Sweep(new_id(), scenario, list(seeds), t_final, jobs)
        with self._lock:
            if self._closed:
                raise Conflict("the server is shutting down")
            self.store.add_sweep(job.id, preset, request, total=len(seeds), status="queued")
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
        def progress(done: int, total: int) -> None:
            self.store.update_sweep(job.id, done=done)

        final: dict = {}
        try:
            res = sim.sweep(job.scenario, job.seeds, jobs=job.jobs, t_final=job.t_final,
                            progress=progress, cancel=job.cancel)
            final = {"status": "finished", "done": len(job.seeds),
                     "results": list(res.summaries),
                     "mean": {"t": res.t.tolist(), "mean_H": res.mean_H.tolist(),
                              "std_H": res.std_H.tolist()}}
        except sim.SweepCancelled:
            pass  # cancel() has stored the status
        except Exception as exc:  # a failed sweep reports why; the server goes on
            final = {"status": "failed", "error": str(exc)}
        finally:
            with self._lock:
                self._open.pop(job.id, None)
                # a cancel that came as the sweep ended wins: the operator was told so
                if final and not job.cancel.is_set():
                    self.store.update_sweep(job.id, **final)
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
        return {"id": row["id"], "preset": row["preset"], "status": row["status"],
                "total": row["total"], "done": row["done"], "progress": row["done"] / total,
                "results": row["results"] or [], "mean": row["mean"], "error": row["error"]}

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
