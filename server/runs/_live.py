"""Live runs: one engine loop per run in its own worker thread.

The worker serves every queued command (``_queue.py``; the commands are ``_commands.py``)
before each batch of steps, whatever the pace (``_pace.py``) and however far behind the run
is (a batch is at most ``CHUNK_S`` of engine work, or one step when a step is slower): an
operator's pause, hold or stop waits for at most one step. Each step is stored (metrics every
step, trajectory decimated) before it is published; readers get the latest snapshot and
never wait for the engine. A run that ends (finished, stopped) releases its worker thread
and its engine's working state; a reset builds them anew.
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
from ..store import Store, trajectory_stride
from . import _commands as C
from ._commands import Stepping
from ._links import LinkStats, links_out
from ._pace import Pace
from ._priority import Priority
from ._queue import CommandQueue
from ._snapshot import search_out, state_out

__all__ = ["CHUNK_S", "IDLE_REFRESH_S", "LinkStats", "LiveRun", "new_id"]

CHUNK_S = 0.02  #: s of engine work between two looks at the command queue
IDLE_REFRESH_S = 0.5  #: s between two looks at the vehicles of a run that is not stepping


#: one engine step, as :meth:`LiveRun._advance` returns it: step k, the observation, whether
#: the run is done, the trajectory rows and the metrics
_Step = tuple[int, sim.Observation, bool, np.ndarray, dict[str, float]]


def new_id() -> str:
    return uuid.uuid4().hex[:12]


class LiveRun:
    """A run with its engine loop. All engine state is touched by the worker thread only."""

    def __init__(self, record: dict, scenario: sim.Scenario, store: Store,
                 threads: int = 1) -> None:
        self.threads = threads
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
        #: called on the worker once per step, after it and before the new state is
        #: observed: the Zenoh bridge puts the newest external poses into ``self.poses``
        self.tick_hook: Callable[[LiveRun], None] | None = None
        #: ``time.monotonic()`` of the newest step (or of the newest start): a running run
        #: whose worker makes no progress is seen by how old this gets
        self.last_step_mono = time.monotonic()
        #: per agent: what its link carried (the Zenoh bridge counts; snapshots show them)
        self.link_stats: dict[str, LinkStats] = {}
        #: the run's priority as drawn, its version counting its changes over the run's
        #: life (resets included); tracked on the worker by _snapshot
        self.priority = Priority()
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
        """A new engine for a new epoch: the scenario's runner (for a chapter 6 mission the
        operator edits the service vehicles' params; the runner steps them with the maps'
        priorities)."""
        self.runner: sim.Runner | None = sim.make_runner(self.scenario, self.record["seed"])
        self._final_layer: tuple[np.ndarray, tuple[float, float, float, float]] | None = None
        self.stride = trajectory_stride(self.runner.params.dt)
        self.poses: dict[str, sim.Pose] = {}
        self.last_seen: dict[str, float] = {}
        #: the agents' ROS 2 links and the field's map frame (the Zenoh bridge reads them;
        #: replaced whole by an edit, never changed in place)
        self.ros2: dict[str, sim.Ros2LinkSpec] = {
            aid: a.ros2 for aid, a in zip(self.scenario.agent_ids(), self.scenario.agents,
                                          strict=True) if a.ros2 is not None}
        self.frame: sim.FrameSpec = self.scenario.frame
        self._stepping: Stepping | None = None
        self._observe()
        self.pace = Pace(float(self.state.t))

    def link_of(self, agent_id: str) -> LinkStats:
        """The counters of an agent's link (made on first use; any thread)."""
        stats = self.link_stats.get(agent_id)
        if stats is None:
            stats = self.link_stats.setdefault(agent_id, LinkStats())
        return stats

    def _observe(self) -> sim.Observation:
        """The current state observed under the current params and poses (cached by the
        runner); the run's params, state, observation and metrics follow it."""
        runner = self.runner
        assert runner is not None  # only a live (not ended) run observes
        self.obs = runner.observe(self._inputs())
        self.params, self.state = runner.params, runner.state
        #: the params ``obs`` was observed under (readers on other threads pair the two)
        self.obs_params = self.params
        self.metrics = dict(runner.metrics)
        return self.obs

    def map_layer(self) -> tuple[np.ndarray, tuple[float, float, float, float]] | None:
        """A mission's newest probability maps summed over the real targets ``(ny, nx)``,
        with their extent ``(x0, y0, x1, y1)`` m; None for other runs. Any thread."""
        runner = self.runner
        return self._final_layer if runner is None else runner.map_layer()

    def _inputs(self) -> sim.Inputs | None:
        return sim.Inputs(poses=dict(self.poses)) if self.poses else None

    # --- called from other threads -----------------------------------------------------
    def start_thread(self) -> None:
        self._store_initial()
        self.thread.start()

    def _store_initial(self) -> None:
        """Step 0 of an epoch: stored before anyone can read it."""
        obs = self.obs
        self.store.append_steps(
            self.id, self.epoch, [(0, obs.t, self.metrics)],
            [(0, obs.t, self.state.ids, self._traj_rows(obs))], t=obs.t, steps=0,
            snapshot=self.snapshot)

    def submit(self, fn: Callable[[], Any], timeout: float | None = None) -> Any:
        """Run ``fn`` on the worker between steps (:meth:`CommandQueue.submit`)."""
        return self.commands.submit(fn, timeout)

    async def submit_async(self, fn: Callable[[], Any], timeout: float | None = None) -> Any:
        """:meth:`submit` for the event loop: waiting holds no thread."""
        return await self.commands.submit_async(fn, timeout)

    def close(self, status: str | None = None) -> None:
        def _close() -> None:
            self._closing = True
            if status is not None and self.status in LIVE_STATUSES:
                self._end_stepping()
                self._set_status(status)
        try:
            self.submit(_close, timeout=10.0)
        except Exception:  # the worker is gone or stuck: leave it to die with the process
            self._closing = True
        if self.thread.is_alive():
            self.thread.join(timeout=10.0)

    # --- worker --------------------------------------------------------------------------
    def _loop(self) -> None:
        import numba

        # Thread-local in numba: this run's kernels use this many cores.
        # numba.config fills its settings into globals() at import, so mypy cannot see them
        numba.set_num_threads(min(self.threads,
                                  numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
        try:
            while not self._closing and self.status in LIVE_STATUSES:
                try:
                    self._run_loop()
                except Exception as exc:  # an engine failure stops this run, not the server
                    self._fail(exc)
        finally:
            self._end()

    def _fail(self, exc: Exception) -> None:
        self._end_stepping()
        try:
            self._event("engine", "error", {"error": f"{type(exc).__name__}: {exc}"})
            self._set_status("stopped")
        except Exception:  # the store itself failed: stop in memory, the bridge holds
            self.status = "stopped"
            self._publish(self.state_out.model_copy(update={"status": "stopped"}))

    def _end(self) -> None:
        """The worker leaves: later commands run on their caller's thread, queued ones now;
        what only stepping needs is released (the last observation stays for drawing)."""
        with self.commands.ending():
            self._serve()
            self._end_stepping()
            self._final_layer = self.map_layer()
            self.runner = None  # params, state and the last observation stay for readers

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

    def _batch(self, paced: bool, limit: int | None = None) -> list[_Step]:
        """Steps for at most ``CHUNK_S`` of engine work (at least one step; paced: only the
        steps due by now; at most ``limit``), ending early at t_final or when a command is
        queued."""
        end = time.monotonic() + CHUNK_S
        period = self.params.dt / float(self.speed) if paced else 0.0
        batch: list[_Step] = []
        while True:
            batch.append(self._advance())
            self.pace.next_tick += period
            now = time.monotonic()
            if (batch[-1][2] or (limit is not None and len(batch) >= limit) or now >= end
                    or (paced and self.pace.next_tick > now) or not self.commands.empty()):
                break  # (a queued command ends the batch: it waits for one step at most)
        if paced:
            self.pace.no_burst(now)
        return batch

    def _serve(self, until: float | None = None) -> None:
        self.commands.serve(until, stop=lambda: self._closing)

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
        last = st.left <= 0 or batch[-1][2] or self.status not in LIVE_STATUSES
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

    def _advance(self) -> _Step:
        """One engine step (scheduled events first); returns what to store and publish."""
        runner = self.runner
        assert runner is not None
        frame = runner.advance(self._inputs())
        for ev in frame.events:
            self._event("schedule", "scheduled", {"label": ev.label, "t": ev.t}, t=frame.t)
        self.last_step_mono = time.monotonic()
        hook = self.tick_hook
        if hook is not None:
            hook(self)  # the newest external poses, observed with the new state
        obs = self._observe()
        return self.state.k, obs, runner.done, self._traj_rows(obs), self.metrics

    def _refresh_idle(self) -> None:
        """A run that is not stepping (created, paused) still shows its real vehicles: with
        an external agent and the bridge on, their newest poses are observed and published
        (with their links' counters) every ``IDLE_REFRESH_S``; nothing is stored, no step is
        taken."""
        hook = self.tick_hook
        if (hook is None or self.runner is None or self._closing or self.status == "running"
                or self.status not in LIVE_STATUSES
                or not any(a.external for a in self.params.agents)):
            return
        hook(self)
        self._observe()
        self.refresh_snapshot()

    def _commit(self, batch: list[_Step]) -> None:
        """Store a batch of steps in one transaction, then publish the newest."""
        if not batch:
            return
        metrics, traj = [], []
        for k, obs, _, rows, mets in batch:
            metrics.append((k, obs.t, mets))  # the store writes NaN / inf as null
            if k % self.stride == 0:
                traj.append((k, obs.t, self.state.ids, rows))
        k, obs, done, rows, _ = batch[-1]
        if k % self.stride != 0:  # the newest state is always stored: it gets published
            traj.append((k, obs.t, self.state.ids, rows))
        out = self._snapshot(obs)  # stored before it is published: readers never get ahead
        self.store.append_steps(self.id, self.epoch, metrics, traj, t=out.t, steps=out.step,
                                snapshot=out.model_dump(mode="json") if done else None)
        self._publish(out)
        if done:
            self._set_status("finished")

    def _traj_rows(self, obs: sim.Observation) -> np.ndarray:
        s = self.state
        return np.column_stack([obs.positions, s.altitudes, s.headings, s.velocities])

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

    def _event(self, source: str, kind: str, body: dict, t: float | None = None) -> None:
        self.store.add_event(self.id, self.state.t if t is None else t, source, kind, body)

    # --- snapshot ------------------------------------------------------------------------
    def priority_density(self) -> tuple[int, sim.Density]:
        """``(version, density)``: the run's priority now (any thread): the coverage
        density, or a mission's priority of its newest maps [6.7]."""
        return self.priority.density(self.params.density)

    def _snapshot(self, obs: sim.Observation) -> S.StateOut:
        """The run's wire state now, observed as ``obs``."""
        runner = self.runner
        density_version = self.priority.track(self.runner, self.epoch, self.params.density)
        return state_out(run_id=self.id, status=self.status, params=self.params,
                         density_version=density_version,
                         state=self.state, obs=obs, metrics=self.metrics,
                         last_seen=self.last_seen, peaks=not self.is_mission,
                         links=links_out(self.params, self.ros2, self.link_stats), frame=self.frame,
                         search=None if runner is None else search_out(runner.search_view()),
                         pace=self._pace_fields())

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
