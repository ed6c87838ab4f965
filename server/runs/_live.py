"""Live runs: one worker thread per run in the server, its engine in a process of its own
(``_engine.py``).

The worker serves every queued command (``_queue.py``; the commands are ``_commands.py``)
before each batch of steps, whatever the pace (``_pace.py``) and however far behind the run
is (a batch is at most ``CHUNK_S`` of engine work, or one step when a step is slower), and
while the engine computes: an operator's pause or stop is answered at once (the step in
flight is then stored, and the run stays paused or ends), an edit waits for at most one
step. Each step is stored (metrics every step, trajectory decimated) before it is
published; readers get the latest snapshot and never wait for the engine. A run that ends
(finished, stopped, failed) ends its engine process; a reset starts a new one.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np

from covcon import sim

from .. import _schemas as S
from .._vocab import LIVE_STATUSES
from ..store import DiskFull, Store, trajectory_stride
from . import _commands as C
from ._commands import Stepping
from ._engine import Engine, EngineDied, EngineView, StepRecord, traj_rows
from ._links import LinkStats, links_out
from ._pace import Pace
from ._priority import Priority
from ._queue import CommandQueue
from ._snapshot import search_out, state_out

__all__ = ["CHUNK_S", "IDLE_REFRESH_S", "LinkStats", "LiveRun", "new_id"]

CHUNK_S = 0.02  #: s of engine work between two looks at the command queue
IDLE_REFRESH_S = 0.5  #: s between two looks at the vehicles of a run that is not stepping


POLL_S = 0.005  #: s between two looks at the command queue while the engine computes


def new_id() -> str:
    return uuid.uuid4().hex[:12]


class LiveRun:
    """A run with its engine loop. All engine state is touched by the worker thread only."""

    def __init__(self, record: dict, scenario: sim.Scenario, store: Store,
                 threads: int | None = None,
                 fork: Callable[[Engine], None] | None = None) -> None:
        self.threads = threads
        #: a fork's way to its parent's step: given the new engine, re-simulates to it
        self._fork = fork
        self.id: str = record["id"]
        self.record = record
        self.scenario = scenario
        self.store = store
        self.speed: float | str = record["speed"]
        self.status: str = record.get("status", "created")
        self.epoch: int = record.get("epoch", 0)
        self.is_mission = scenario.search is not None
        self.commands = CommandQueue(self.id)
        self._closing = False
        #: called on the worker before each batch of steps (and each idle refresh): the
        #: Zenoh bridge puts the newest external poses into ``self.poses``
        self.tick_hook: Callable[[LiveRun], None] | None = None
        #: ``time.monotonic()`` of the newest step (or of the newest start): a running run
        #: whose worker makes no progress is seen by how old this gets
        self.last_step_mono = time.monotonic()
        #: per agent: what its link carried (the Zenoh bridge counts; snapshots show them)
        self.link_stats: dict[str, LinkStats] = {}
        #: the run's priority as drawn, its version counting its changes over the run's
        #: life (resets included); tracked on the worker by _snapshot
        self.priority = Priority()
        #: agents the server holds while their engine edit waits for the step in flight
        #: (any thread reads it: the bridge sends them hold; cmd_mode)
        self.held: frozenset[str] = frozenset()
        self._held_n: dict[str, int] = {}  # holds asked per agent, not yet in the engine
        self.engine: Engine | None = None  # the engine process (none once the run ended)
        #: what a full disk kept from the store: batches of steps ``(epoch, metrics,
        #: trajectory, t, steps, snapshot)`` and events ``(source, kind, body, t, epoch,
        #: step)``, stored first when the run is resumed (:meth:`flush_pending`)
        self._pending_steps: list[tuple[int, list, list, float, int, dict | None]] = []
        self._pending_events: list[tuple[str, str, dict, float, int, int]] = []
        self.commands.on_queue = self._interrupt
        self._build()
        #: the newest published state (the one wire model); ``version`` counts them
        self.state_out: S.StateOut = self._snapshot(self.obs)
        self.version = 0
        self._text: tuple[int, str, bytes] | None = None
        self._dict: tuple[int, dict] | None = None
        self.thread = self._new_thread()

    def _new_thread(self) -> threading.Thread:
        return threading.Thread(target=self._loop, name=f"run-{self.id}", daemon=True)

    def _build(self) -> None:
        """A new engine for a new epoch: the scenario's runner in the run's engine process,
        started for the first epoch or after the run ended (for a chapter 6 mission the
        operator edits the service vehicles' params; the runner steps them with the maps'
        priorities)."""
        seed = self.record["seed"]
        if self.engine is None:
            self.engine = Engine(self.scenario, seed, self.threads)
            fork, self._fork = self._fork, None
            if fork is not None:
                fork(self.engine)
        else:
            self.engine.call("build", self.scenario.model_dump(mode="json", by_alias=True),
                             seed)
        self._layer: tuple[np.ndarray, tuple[float, float, float, float]] | None = None
        self._priority_now: tuple[Any, sim.Density] | None = None
        self.poses: dict[str, sim.Pose] = {}
        self.last_seen: dict[str, float] = {}
        #: the agents' ROS 2 links and the field's map frame (the Zenoh bridge reads them;
        #: replaced whole by an edit, never changed in place)
        self.ros2: dict[str, sim.Ros2LinkSpec] = {
            aid: a.ros2 for aid, a in zip(self.scenario.agent_ids(), self.scenario.agents,
                                          strict=True) if a.ros2 is not None}
        self.frame: sim.FrameSpec = self.scenario.frame
        self._stepping: Stepping | None = None
        self._adopt(self.engine.view)
        self.stride = trajectory_stride(self.params.dt)
        self.pace = Pace(float(self.state.t))

    def _interrupt(self) -> None:
        """A command is queued: the engine ends its batch after the step in flight."""
        engine = self.engine
        if engine is not None:
            engine.interrupt.set()

    def link_of(self, agent_id: str) -> LinkStats:
        """The counters of an agent's link (made on first use; any thread)."""
        stats = self.link_stats.get(agent_id)
        if stats is None:
            stats = self.link_stats.setdefault(agent_id, LinkStats())
        return stats

    def _adopt(self, view: EngineView) -> sim.Observation:
        """The engine's newest view becomes the run's params, state, observation, metrics
        (and a mission's search view, map layer and priority)."""
        self.obs = view.obs
        if view.params is not None:
            self.params = view.params
        self.state = view.state
        #: the params ``obs`` was observed under (readers on other threads pair the two)
        self.obs_params = self.params
        self.metrics = view.metrics
        self._search = view.search
        if view.map_layer is not None:
            self._layer = view.map_layer
        if view.priority is not None:  # (a new epoch is a new version too)
            self._priority_now = ((self.epoch, view.priority[0]), view.priority[1])
        return self.obs

    def _engine(self) -> Engine:
        assert self.engine is not None  # only a live (not ended) run has one
        return self.engine

    def _observe(self) -> sim.Observation:
        """The current state observed under the current params and poses (cached by the
        runner)."""
        return self._adopt(self._ask("observe", self._inputs()))

    def _edit(self, params: sim.Params) -> None:
        """Swap in edited params once the engine accepts them (ValueError otherwise)."""
        self._adopt(self._ask("edit", params, self._inputs()))

    def _ask(self, *msg: Any) -> EngineView:
        """A request to the engine, the quick commands served while it computes (an edit
        of a thousand agents takes a while); returns the engine's newest view."""
        engine = self._engine()
        if engine.pending:  # (a batch in flight: its reply first, kept for take)
            engine.call(*msg)
            return engine.view
        engine.send(*msg)
        while not engine.ready(POLL_S):
            self._serve(quick_only=True)
        engine.take()
        return engine.view

    def map_layer(self) -> tuple[np.ndarray, tuple[float, float, float, float]] | None:
        """A mission's newest probability maps summed over the real targets ``(ny, nx)``,
        with their extent ``(x0, y0, x1, y1)`` m; None for other runs. Any thread."""
        return self._layer

    def _inputs(self) -> sim.Inputs | None:
        return sim.Inputs(poses=dict(self.poses)) if self.poses else None

    # --- called from other threads -----------------------------------------------------
    def start_thread(self) -> None:
        try:
            self._store_initial()
        except DiskFull:  # (step 0 waits in memory: a start stores it first, or is 507)
            pass
        self.thread.start()

    def _store_initial(self) -> None:
        """Step 0 of an epoch (a fork's step): stored before anyone can read it (a full
        database: kept for :meth:`flush_pending`, and DiskFull raised)."""
        obs, k = self.obs, int(self.state.k)
        batch = (self.epoch, [(k, obs.t, self.metrics)],
                 [(k, obs.t, self.state.ids, traj_rows(self.state, obs))], float(obs.t), k,
                 self.snapshot)
        try:
            if self._pending_steps:
                raise DiskFull("earlier steps are still waiting to be stored")
            self.store.append_steps(self.id, batch[0], batch[1], batch[2], t=batch[3],
                                    steps=k, snapshot=batch[5])
        except DiskFull:
            self._pending_steps.append(batch)
            raise

    def submit(self, fn: Callable[[], Any], timeout: float | None = None,
               quick: bool = False) -> Any:
        """Run ``fn`` on the worker between steps (``quick``, a command that does not need
        the engine: also while it computes; :meth:`CommandQueue.submit`)."""
        return self.commands.submit(fn, timeout, quick)

    async def submit_async(self, fn: Callable[[], Any], timeout: float | None = None,
                           quick: bool = False) -> Any:
        """:meth:`submit` for the event loop: waiting holds no thread."""
        return await self.commands.submit_async(fn, timeout, quick)

    def close(self, status: str | None = None) -> None:
        def _close() -> None:
            self._closing = True
            if status is not None and self.status in LIVE_STATUSES:
                self._end_stepping()
                self._set_status(status)
        try:
            self.submit(_close, timeout=10.0, quick=True)
        except Exception:  # the worker is gone or stuck: leave it to die with the process
            self._closing = True
        if self.thread.is_alive():
            self.thread.join(timeout=10.0)

    # --- worker --------------------------------------------------------------------------
    def _loop(self) -> None:
        try:
            while not self._closing and self.status in LIVE_STATUSES:
                try:
                    self._run_loop()
                except DiskFull as exc:  # the run pauses; nothing stored is lost
                    self._disk_full(exc)
                except Exception as exc:  # an engine failure ends this run, not the server
                    self._fail(exc)
        finally:
            self._end()

    def _fail(self, exc: Exception) -> None:
        """The engine raised, died or hung past the watchdog: the run is ``failed``, with
        an event that says why (what was stored so far stays)."""
        self._end_stepping()
        if isinstance(exc, EngineDied):
            kind, body = "died", {"cause": exc.cause}
        else:
            kind, body = "error", {"error": f"{type(exc).__name__}: {exc}"}
        try:
            self._event("engine", kind, body)
            self._set_status("failed")
        except Exception:  # the store itself failed: fail in memory, the bridge holds
            self.status = "failed"
            self._publish(self.state_out.model_copy(update={"status": "failed"}))

    def _disk_full(self, exc: DiskFull) -> None:
        """A write found the database full: the run is ``paused`` (not failed), with an
        event naming the cause; what could not be stored waits in memory for
        :meth:`flush_pending` (a start, step, stop or reset stores it first)."""
        self._end_stepping()
        unstored = sum(len(p[1]) for p in self._pending_steps)
        self._pending_events.append(("store", "disk_full", {
            "cause": exc.cause, "unstored_steps": unstored,
            "detail": "paused: free disk space (or covcon db prune) and start the run again"},
            float(self.state.t), self.epoch, int(self.state.k)))
        self.status = "paused"
        self._publish(self.state_out.model_copy(
            update={"status": "paused", **self._pace_fields()}))
        try:  # (a small write may still fit: it says so at once)
            self._flush_events()
            self.store.update_run(self.id, status="paused")
        except DiskFull:
            pass

    def _flush_events(self) -> None:
        while self._pending_events:
            source, kind, body, t, epoch, step = self._pending_events[0]
            self.store.add_event(self.id, t, source, kind, body, epoch=epoch, step=step)
            self._pending_events.pop(0)

    def flush_pending(self) -> None:
        """Store what a full disk held back (in order); :class:`DiskFull` (HTTP 507) when it
        still does not fit: the run stays paused."""
        while self._pending_steps:
            epoch, metrics, traj, t, steps, snapshot = self._pending_steps[0]
            self.store.append_steps(self.id, epoch, metrics, traj, t=t, steps=steps,
                                    snapshot=snapshot)
            self._pending_steps.pop(0)
        self._flush_events()

    def _end(self) -> None:
        """The worker leaves: later commands run on their caller's thread, queued ones now;
        the engine process ends (the last observation stays for drawing)."""
        with self.commands.ending():
            self._serve()
            self._end_stepping()
            engine, self.engine = self.engine, None
            if engine is not None:
                engine.close()

    def _restart_worker(self) -> None:
        """After a reset of an ended run: a new worker for the new epoch."""
        if not self.commands.ended or self._closing:
            return
        self.thread = self._new_thread()
        self.commands.reopen()
        self.thread.start()

    def _run_loop(self) -> None:
        while not self._closing and self.status in LIVE_STATUSES:
            self._serve()  # commands first, whatever the pace
            if self._closing or self.status not in LIVE_STATUSES:
                return
            self._engine().check()  # (a paused run's engine may die too)
            if self.status == "running":
                if self.speed != "max" and time.monotonic() < self.pace.next_tick:
                    self._serve(until=self.pace.next_tick)
                    continue
                self._commit(self._batch(paced=self.speed != "max"))
            elif self._stepping is not None:
                self._step_chunk()
            else:
                self._serve(until=time.monotonic() + IDLE_REFRESH_S)
                self._refresh_idle()

    def _batch(self, paced: bool, limit: int | None = None) -> list[StepRecord]:
        """Steps for at most ``CHUNK_S`` of engine work (at least one step; paced: only the
        steps due by now; at most ``limit``), ending early at t_final or when a command is
        queued. Commands are served while the engine computes; one that needs the engine
        takes the batch's reply first (:meth:`Engine.call`)."""
        period = self.params.dt / float(self.speed) if paced else 0.0
        if paced:  # the steps due by now
            due = 1 + int(max(0.0, time.monotonic() - self.pace.next_tick) / period)
            limit = due if limit is None else min(limit, due)
        hook = self.tick_hook
        if hook is not None:
            hook(self)  # the newest external poses, for these steps
        engine = self._engine()
        engine.interrupt.clear()
        if not self.commands.empty():
            engine.interrupt.set()
        engine.send("batch", self._inputs(), limit or 1 << 30, CHUNK_S)
        while not engine.ready(POLL_S):
            self._serve(quick_only=True)  # (the operator's pause or stop answered at once)
            if self._closing:
                break
        steps, _ = engine.take()
        self._adopt(engine.view)
        for st in steps:
            for label, t in st.events:
                try:
                    self._event("schedule", "scheduled", {"label": label, "t": t}, t=st.t,
                                step=st.k - 1)
                except DiskFull:  # (the batch's commit pauses the run)
                    self._pending_events.append(("schedule", "scheduled",
                                                 {"label": label, "t": t}, st.t, self.epoch,
                                                 st.k - 1))
        self.last_step_mono = time.monotonic()
        self.pace.next_tick += period * len(steps)
        if paced:
            self.pace.no_burst(time.monotonic())
        return steps

    def _serve(self, until: float | None = None, quick_only: bool = False) -> None:
        self.commands.serve(until, stop=lambda: self._closing, quick_only=quick_only)

    def _restart_pace(self) -> None:
        self.pace.restart(float(self.state.t))

    def _pace_fields(self) -> dict[str, Any]:
        """The snapshot's pace: asked and achieved speed, lag, steps left to take."""
        return self.pace.fields(self.status == "running", self.speed, float(self.state.t),
                                0 if self._stepping is None else self._stepping.left)

    # --- stepping on request -------------------------------------------------------------------
    def _step_chunk(self) -> None:
        st = self._stepping
        assert st is not None
        batch = self._batch(paced=False, limit=st.left)
        st.left -= len(batch)
        st.taken += len(batch)
        last = st.left <= 0 or batch[-1].done or self.status not in LIVE_STATUSES
        if last:
            self._stepping = None  # the state published with the last chunk: none to go
        try:
            self._commit(batch)  # (stored before the request hears it is done)
        finally:
            if last and not st.done.done():
                st.done.set_result(st.taken)

    def _end_stepping(self) -> None:
        st, self._stepping = self._stepping, None
        if st is not None and not st.done.done():
            st.done.set_result(st.taken)

    def _refresh_idle(self) -> None:
        """A run that is not stepping (created, paused) still shows its real vehicles: with
        an external agent and the bridge on, their newest poses are observed and published
        (with their links' counters) every ``IDLE_REFRESH_S``; nothing is stored, no step is
        taken."""
        hook = self.tick_hook
        if (hook is None or self.engine is None or self._closing or self.status == "running"
                or self.status not in LIVE_STATUSES
                or not any(a.external for a in self.params.agents)):
            return
        hook(self)
        self._observe()
        self.refresh_snapshot()

    def _commit(self, batch: list[StepRecord]) -> None:
        """Store a batch of steps in one transaction, then publish the newest."""
        if not batch:
            return
        ids = self.state.ids
        metrics = [(st.k, st.t, st.metrics) for st in batch]  # NaN / inf stored as null
        traj = [(st.k, st.t, ids, st.rows) for st in batch if st.k % self.stride == 0]
        last = batch[-1]
        if last.k % self.stride != 0:  # the newest state is always stored: it gets published
            traj.append((last.k, last.t, ids, last.rows))
        out = self._snapshot(self.obs)  # stored before it is published: never ahead
        # the run's stored state (what a restart shows) follows the steps whenever the run
        # is not running on: it ended, it takes POST /step's steps, or a pause or stop came
        # while this batch's step was in flight (the state stored with the pause lacks it)
        keep = last.done or self.status != "running"
        snapshot = out.model_dump(mode="json") if keep else None
        try:
            if self._pending_steps:  # (what a full disk held back goes first)
                raise DiskFull("earlier steps are still waiting to be stored")
            self.store.append_steps(self.id, self.epoch, metrics, traj, t=out.t,
                                    steps=out.step, snapshot=snapshot)
        except DiskFull:  # kept in memory, in order, for flush_pending; the run pauses
            self._pending_steps.append((self.epoch, metrics, traj, out.t, out.step, snapshot))
            raise
        self._publish(out)
        if last.done and self.status in LIVE_STATUSES:
            self._set_status("finished")

    def snapshot_text(self) -> tuple[int, str]:
        """``(version, JSON text)`` of the newest state, encoded once per version."""
        version, text, _ = self._encoded()
        return version, text

    def snapshot_bytes(self) -> bytes:
        """The newest state's JSON as UTF-8 (what ``GET /state`` sends)."""
        return self._encoded()[2]

    def _encoded(self) -> tuple[int, str, bytes]:
        cached, version, out = self._text, self.version, self.state_out
        if cached is None or cached[0] != version:
            text = out.model_dump_json()
            cached = self._text = (version, text, text.encode())
        return cached

    @property
    def snapshot(self) -> dict:
        """The newest state as JSON-ready data (built once per version)."""
        cached, version, out = self._dict, self.version, self.state_out
        if cached is None or cached[0] != version:
            cached = self._dict = (version, out.model_dump(mode="json"))
        return cached[1]

    def _publish(self, out: S.StateOut) -> None:
        # the state first, then its version: a reader never caches an old state as new
        self.state_out = out.model_copy(update={"revision": self.version + 1})
        self.version += 1

    def _set_status(self, status: str) -> None:
        self.status = status
        self._publish(self.state_out.model_copy(
            update={"status": status, **self._pace_fields()}))
        self.store.update_run(self.id, status=status, snapshot=self.snapshot)

    def _event(self, source: str, kind: str, body: dict, t: float | None = None,
               step: int | None = None) -> None:
        """Record an event at the engine's step now (``t``, ``step``: another instant's),
        with the epoch: a replay re-applies an edit at that step."""
        self.store.add_event(self.id, self.state.t if t is None else t, source, kind, body,
                             epoch=self.epoch, step=int(self.state.k) if step is None else step)

    # --- snapshot ------------------------------------------------------------------------
    def priority_density(self) -> tuple[int, sim.Density]:
        """``(version, density)``: the run's priority now (any thread): the coverage
        density, or a mission's priority of its newest maps [6.7]."""
        return self.priority.density(self.params.density)

    def _snapshot(self, obs: sim.Observation) -> S.StateOut:
        """The run's wire state now, observed as ``obs``."""
        ended = self.engine is None
        key, dens = self._priority_now or (None, None)
        density_version = self.priority.track(key, None if ended else dens)
        return state_out(run_id=self.id, status=self.status, params=self.params,
                         density_version=density_version,
                         state=self.state, obs=obs, metrics=self.metrics,
                         last_seen=self.last_seen, peaks=not self.is_mission,
                         links=links_out(self.params, self.ros2, self.link_stats), frame=self.frame,
                         search=None if ended else search_out(self._search),
                         pace=self._pace_fields(), held=self.held)

    def _hold_mark(self, agent_id: str, change: int) -> None:
        """Count a hold asked (+1) or applied by the engine (-1) (on the worker)."""
        n = self._held_n.get(agent_id, 0) + change
        if n > 0:
            self._held_n[agent_id] = n
        else:
            self._held_n.pop(agent_id, None)
        self.held = frozenset(self._held_n)

    # --- commands (``_commands.py``; run on the worker via submit) ------------------------
    apply = C.apply
    refresh = C.refresh
    refresh_snapshot = C.refresh_snapshot
    cmd_start = C.cmd_start
    cmd_pause = C.cmd_pause
    cmd_stop = C.cmd_stop
    cmd_step = C.cmd_step
    cmd_reset = C.cmd_reset
    cmd_speed = C.cmd_speed
    _require_live = C._require_live
    cmd_agent = C.cmd_agent
    cmd_frame = C.cmd_frame
    cmd_mode = C.cmd_mode
    cmd_link = C.cmd_link
    cmd_density = C.cmd_density
    _normalisation = C._normalisation
    cmd_partition = C.cmd_partition
    cmd_controller = C.cmd_controller
