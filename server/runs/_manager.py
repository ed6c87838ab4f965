"""Every run the server knows: live ones (and the newest ended ones) in memory, all of them
in the store."""

from __future__ import annotations

import threading
from collections.abc import Callable

from covcon import sim

from .._vocab import LIVE_STATUSES
from ..store import Store
from ._engine import Engine
from ._errors import Conflict, NotFound
from ._live import LiveRun, new_id

__all__ = ["KEEP_ENDED", "RunManager"]

KEEP_ENDED = 16  #: ended runs kept in memory (newest first); older ones read from the store


class RunManager:
    """Every run the server knows: live ones (and the newest ended ones) in memory, all of
    them in the store."""

    def __init__(self, store: Store, threads: int | None = None) -> None:
        self.store = store
        self.threads = threads
        self.live: dict[str, LiveRun] = {}
        self._lock = threading.Lock()

    def create(self, scenario: sim.Scenario, *, seed: int | None, fleet: str | None,
               speed: float | str, preset: str | None = None,
               scenario_id: str | None = None, max_live: int | None = None,
               parent: dict | None = None,
               fork: Callable[[Engine], None] | None = None) -> LiveRun:
        """Build, store and start a run; :class:`Conflict` when its fleet is taken or
        ``max_live`` runs are live (checked and taken under one lock). A fork (POST
        /fork, ``server.replay``): ``parent`` its record's parent, parent_epoch and
        parent_step, ``fork`` what takes its new engine there (built outside the lock: its
        re-simulation may take a while; the checks are made again once it is built); it
        starts paused."""
        rid = new_id()
        fleet = fleet or rid
        record = {"id": rid, "name": scenario.name, "preset": preset,
                  "scenario_id": scenario_id,
                  "scenario": scenario.model_dump(mode="json", by_alias=True),
                  "seed": int(scenario.seed if seed is None else seed), "fleet": fleet,
                  "speed": speed, "status": "created" if fork is None else "paused",
                  **(parent or {})}
        built = None
        if fork is not None:
            with self._lock:
                self._check(fleet, max_live)
            built = LiveRun(record, scenario, self.store, self.threads, fork=fork)
        with self._lock:
            try:
                self._check(fleet, max_live)
            except Conflict:
                if built is not None and built.engine is not None:
                    built.engine.close()
                raise
            # built first: bad input stores nothing
            run = built if built is not None else LiveRun(record, scenario, self.store,
                                                          self.threads)
            try:
                self.store.add_run(record)
            except BaseException:  # (a full database: 507) the engine process ends too
                if run.engine is not None:
                    run.engine.close()
                raise
            self.live[rid] = run
            self._forget_ended()
        run.start_thread()
        return run

    def _check(self, fleet: str, max_live: int | None) -> None:
        """:class:`Conflict` when ``max_live`` runs are live or ``fleet`` is taken."""
        live = [r for r in self.live.values() if r.status in LIVE_STATUSES]
        if max_live is not None and len(live) >= max_live:
            raise Conflict(f"at most {max_live} live runs; stop one")
        if any(r.record["fleet"] == fleet for r in live):
            raise Conflict(f"fleet {fleet!r} is used by another live run")

    def _forget_ended(self) -> None:
        """Keep the newest ``KEEP_ENDED`` ended runs in memory; older ones read from the
        store (their state snapshot, metrics and events stay there)."""
        ended = [rid for rid, r in self.live.items() if r.status not in LIVE_STATUSES]
        for rid in ended[:-KEEP_ENDED] if len(ended) > KEEP_ENDED else ():
            del self.live[rid]

    def get(self, rid: str) -> LiveRun:
        run = self.live.get(rid)
        if run is None:
            raise NotFound(f"unknown or stored-only run {rid!r}")
        return run

    def record(self, rid: str) -> dict:
        row = self.store.run_summary(rid)
        if row is None:
            raise NotFound(f"unknown run {rid!r}")
        return self.overlay(row)

    def overlay(self, row: dict) -> dict:
        """A stored run row with a run in memory's status, time and steps now."""
        run = self.live.get(row["id"])
        if run is not None:
            out = run.state_out
            row["status"], row["t"], row["steps"] = run.status, out.t, out.step
        return row

    def close(self, status: str = "stopped") -> None:
        """End every run: live ones get ``status``, their workers are joined."""
        for run in list(self.live.values()):
            run.close(status=status)
