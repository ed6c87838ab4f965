"""Sweeps started over REST: a process pool per sweep, progress kept in the store."""

from __future__ import annotations

import threading

import sim
from sim._sweep import sweep

from ._runs import new_id
from ._store import Store

__all__ = ["SweepManager"]


class SweepManager:
    def __init__(self, store: Store) -> None:
        self.store = store
        self.threads: dict[str, threading.Thread] = {}

    def start(self, preset: str, scenario: sim.Scenario, seeds: list[int],
              t_final: float | None, jobs: int | None, request: dict) -> str:
        sid = new_id()
        self.store.add_sweep(sid, preset, request, total=len(seeds))

        def work() -> None:
            def progress(done: int, total: int) -> None:
                self.store.update_sweep(sid, done=done)

            try:
                res = sweep(scenario, seeds, jobs=jobs, t_final=t_final, progress=progress)
            except Exception as exc:  # a failed sweep reports why; the server goes on
                self.store.update_sweep(sid, status="failed", error=str(exc))
                return
            self.store.update_sweep(
                sid, status="finished", done=len(seeds), results=list(res.summaries),
                mean={"t": res.t.tolist(), "mean_H": res.mean_H.tolist(),
                      "std_H": res.std_H.tolist()})

        th = threading.Thread(target=work, name=f"sweep-{sid}", daemon=True)
        self.threads[sid] = th
        th.start()
        return sid

    def get(self, sid: str) -> dict | None:
        row = self.store.sweep(sid)
        if row is None:
            return None
        total = max(row["total"], 1)
        return {"id": row["id"], "preset": row["preset"], "status": row["status"],
                "total": row["total"], "done": row["done"], "progress": row["done"] / total,
                "results": row["results"] or [], "mean": row["mean"], "error": row["error"]}

    def close(self) -> None:
        for th in self.threads.values():
            th.join(timeout=0.1)
