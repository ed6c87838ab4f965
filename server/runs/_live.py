"""Live runs: one worker thread per run in the server (``_worker.py``), its engine in a
process of its own (``_engine.py``). The worker serves every queued command (``_queue.py``;
the commands are ``_commands.py``) before each batch of steps, whatever the pace
(``_pace.py``) and however far behind the run is (a batch is at most ``CHUNK_S`` of engine
work, or one step when a step is slower), and while the engine computes: a pause, stop,
hold or resume is answered at once (the step in flight is then stored and applied), an
edit waits for at most one step (the batch it ended is stored while the engine computes
the edit). Each step is stored (metrics every step, trajectory decimated) before it is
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
from ..store import DiskFull, Json, Store, trajectory_stride
from . import _commands as C
from . import _persist as P
from . import _snapshot as N
from . import _worker as W
from ._commands import Stepping
from ._engine import Engine, EngineView, StepRecord
from ._links import LinkStats
from ._pace import Pace
from ._priority import Priority
from ._queue import CommandQueue
from ._worker import CHUNK_S, IDLE_REFRESH_S, POLL_S

__all__ = ["CHUNK_S", "IDLE_REFRESH_S", "LinkStats", "LiveRun", "new_id"]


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
        #: modes asked whose engine edit waits for the step in flight, and the holds among
        self.modes: dict[str, str] = {}  # them (any thread reads: the bridge holds those)
        self.sent_cmds: dict[str, dict[str, Any]] = {}  # per agent the bridge's newest ZCmd
        self.held: frozenset[str] = frozenset()
        self._mode_n: dict[str, tuple[str, int]] = {}  # (newest asked, edits not applied)
        self.engine: Engine | None = None  # the engine process (none once the run ended)
        #: what a full disk kept from the store: batches of steps ``(epoch, metrics,
        #: trajectory, t, steps, snapshot)`` and events ``(source, kind, body, t, epoch,
        #: step)``, stored first when the run is resumed (:meth:`flush_pending`)
        self._pending_steps: list[tuple[int, list, list, float, int, dict | Json | None]] = []
        self._pending_events: list[tuple[str, str, dict, float, int, int]] = []
        #: a batch stored while the engine computes the edit that ended it (``_worker``)
        self._unstored: list[StepRecord] | None = None
        self._unstored_full: DiskFull | None = None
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
        W.store_unstored(self)  # (in the epoch it belongs to)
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
        """A command is queued: the engine ends its batch after the step in flight (and a
        quick one is served at once: the worker's wait ends)."""
        engine = self.engine
        if engine is not None:
            engine.interrupt.set()
            engine.wake()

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
        W.store_unstored(self, defer_full=True)  # (the batch before: stored meanwhile)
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

    # --- the worker (``_worker.py``) ------------------------------------------------------
    _loop = W.loop
    _fail = W.fail
    _end = W.end
    _restart_worker = W.restart_worker
    _run_loop = W.run_loop
    _batch = W.batch
    _serve = W.serve

    def _restart_pace(self) -> None:
        self.pace.restart(float(self.state.t))

    def _pace_fields(self, status: str | None = None) -> dict[str, Any]:
        """The snapshot's pace (``status``: another than now's): speed asked, achieved, lag."""
        running = (status or self.status) == "running"
        return self.pace.fields(running, self.speed, float(self.state.t),
                                0 if self._stepping is None else self._stepping.left)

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

    # --- snapshot ------------------------------------------------------------------------
    def priority_density(self) -> tuple[int, sim.Density]:
        """``(version, density)``: the run's priority now (any thread): the coverage
        density, or a mission's priority of its newest maps [6.7]."""
        return self.priority.density(self.params.density)

    # --- what it publishes (``_snapshot.py``) -------------------------------------------
    snapshot_text = N.snapshot_text
    snapshot_bytes = N.snapshot_bytes
    _encoded = N.encoded
    snapshot = property(N.snapshot_dict)
    _publish = N.publish
    _snapshot = N.snapshot_of
    _mode_mark = N.mode_mark

    # --- the store (``_persist.py``; on the worker) -----------------------------------
    _store_initial = P.store_initial
    _commit = P.commit
    _set_status = P.set_status
    _event = P.event
    _disk_full = P.disk_full
    _flush_events = P.flush_events
    flush_pending = P.flush_pending

    # --- commands (``_commands.py``; run on the worker via submit) ------------------------
    apply = C.apply
    refresh = C.refresh
    refresh_snapshot = C.refresh_snapshot
    cmd_start = C.cmd_start
    cmd_pause = C.cmd_pause
    cmd_stop = C.cmd_stop
    cmd_step = C.cmd_step
    _step_chunk = C.step_chunk
    _end_stepping = C.end_stepping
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
