"""Live runs: one engine loop per run in its own worker thread.

Commands (REST edits, start/pause/step/...) are queued and applied by the worker *between*
steps, each building complete new parameters before they replace the old ones, so a run is
never left half-edited. The worker serves every queued command before each batch of steps,
whatever the pace and however far behind the run is (a batch is at most ``CHUNK_S`` of
engine work, or one step when a step is slower): an operator's pause, hold or stop waits for
at most one step. A command the worker has not taken within ``COMMAND_TIMEOUT`` is
cancelled, never executed late (:class:`Busy`, HTTP 503). Each step is stored (metrics
every step, trajectory decimated) before it is published; readers get the latest snapshot
and never wait for the engine. A run that ends (finished, stopped) releases its worker
thread and its engine's working state; a reset builds them anew.
"""

from __future__ import annotations

import asyncio
import math
import queue
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from concurrent.futures import CancelledError, Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from covcon import sim

from .. import _schemas as S
from .._vocab import LIVE_STATUSES
from ..store import Store, trajectory_stride
from ._snapshot import finite, search_out, state_out

__all__ = ["COMMAND_TIMEOUT", "Busy", "Conflict", "FieldError", "LinkStats", "LiveRun",
           "NotFound", "RunManager"]

COMMAND_TIMEOUT = 5.0  #: s a command may wait for the worker before it is cancelled
CHUNK_S = 0.02  #: s of engine work between two looks at the command queue
PACE_WINDOW_S = 2.0  #: s of running over which the achieved speed is measured
IDLE_REFRESH_S = 0.5  #: s between two looks at the vehicles of a run that is not stepping
KEEP_ENDED = 16  #: ended runs kept in memory (newest first); older ones read from the store


class NotFound(LookupError):
    """An unknown id (HTTP 404)."""


class Conflict(RuntimeError):
    """An operation the run's status does not allow (HTTP 409)."""


class Busy(RuntimeError):
    """The run's worker did not take the command in time; it was cancelled (HTTP 503)."""


class FieldError(ValueError):
    """A value that passed the schema but not the run's own rules (HTTP 422)."""

    def __init__(self, loc: list[str | int], msg: str) -> None:
        super().__init__(msg)
        self.loc = loc
        self.msg = msg


@dataclass
class _Stepping:
    """What is left of a POST /step request; ``done`` gets the steps taken."""

    left: int
    taken: int = 0
    done: Future = field(default_factory=Future)


#: one engine step, as :meth:`LiveRun._advance` returns it: step k, the observation, whether
#: the run is done, the trajectory rows and the metrics
_Step = tuple[int, sim.Observation, bool, np.ndarray, dict[str, float]]


@dataclass
class LinkStats:
    """What one agent's link to its vehicle has carried (counted by the Zenoh bridge)."""

    pose_topic: str | None = None  #: ROS topic or CovCon key poses come on
    cmd_topics: tuple[str, ...] = ()  #: ... and commands go on
    accepted: int = 0
    rejected: int = 0
    sent: int = 0
    last_recv: float | None = None  #: unix s of the newest accepted pose
    last_t: float | None = None  #: its sender time, s


def new_id() -> str:
    return uuid.uuid4().hex[:12]


class LiveRun:
    """A run with its engine loop. All engine state is touched by the worker thread only."""

    _next_tick: float  # monotonic s of the next paced step (set by _restart_pace)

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
        self._cmds: queue.Queue[tuple[Callable[[], Any], Future]] = queue.Queue()
        self._cmd_lock = threading.Lock()  # orders "queue a command" against "worker ended"
        self._inline_lock = threading.Lock()  # commands of an ended run, one at a time
        self._ended = False
        self._closing = False
        #: called on the worker once per step, after it and before the new state is
        #: observed: the Zenoh bridge puts the newest external poses into ``self.poses``
        self.tick_hook: Callable[[LiveRun], None] | None = None
        #: ``time.monotonic()`` of the newest step (or of the newest start): a running run
        #: whose worker makes no progress is seen by how old this gets
        self.last_step_mono = time.monotonic()
        #: per agent: what its link carried (the Zenoh bridge counts; snapshots show them)
        self.link_stats: dict[str, LinkStats] = {}
        #: the run's priority as drawn: ``(key, version, source)``, ``version`` counting its
        #: changes over the run's life (resets included); set on the worker by _snapshot
        self.priority: tuple[Any, int, Any] | None = None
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
        self._stepping: _Stepping | None = None
        self._observe()
        self._restart_pace()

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
        """Run ``fn`` on the worker between steps and return its result (or raise).

        :class:`Busy` when the worker has not taken it within ``timeout`` s (default: the
        module's ``COMMAND_TIMEOUT``, read at each call so a test can shorten it): it is then
        cancelled and never runs. An ended run (no worker) runs it on the caller's thread."""
        timeout = COMMAND_TIMEOUT if timeout is None else timeout
        fut = self._enqueue(fn)
        if fut is None:
            return self._inline(fn)
        try:
            return fut.result(timeout=timeout)
        except FutureTimeout:
            self._give_up(fut, timeout)
            return fut.result()  # taken at the last moment: it is running, never half-done
        except CancelledError:
            raise Busy(f"run {self.id} closed before the command ran") from None

    async def submit_async(self, fn: Callable[[], Any], timeout: float | None = None) -> Any:
        """:meth:`submit` for the event loop: waiting holds no thread."""
        timeout = COMMAND_TIMEOUT if timeout is None else timeout
        fut = self._enqueue(fn)
        if fut is None:
            return await asyncio.to_thread(self._inline, fn)
        waiting = asyncio.wrap_future(fut)
        try:
            return await asyncio.wait_for(asyncio.shield(waiting), timeout)
        except TimeoutError:
            self._give_up(fut, timeout)
            return await waiting
        except asyncio.CancelledError:
            fut.cancel()  # the request went away: never run it late
            raise

    def _enqueue(self, fn: Callable[[], Any]) -> Future | None:
        """Queue ``fn`` for the worker; None when the run has ended (no worker)."""
        with self._cmd_lock:
            if self._ended:
                return None
            fut: Future = Future()
            self._cmds.put((fn, fut))
            return fut

    def _inline(self, fn: Callable[[], Any]) -> Any:
        with self._inline_lock:
            return fn()

    def _give_up(self, fut: Future, timeout: float) -> None:
        if fut.cancel():
            raise Busy(f"run {self.id} did not take the command within {timeout:g} s; it "
                       f"was cancelled") from None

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
        with self._cmd_lock:
            self._ended = True
        with self._inline_lock:
            self._serve()
            self._end_stepping()
            self._final_layer = self.map_layer()
            self.runner = None  # params, state and the last observation stay for readers

    def _restart_worker(self) -> None:
        """After a reset of an ended run: a new worker for the new epoch."""
        if not self._ended or self._closing:
            return
        self.thread = self._new_thread()
        with self._cmd_lock:
            self._ended = False
        self.thread.start()

    def _run_loop(self) -> None:
        while not self._closing and self.status in LIVE_STATUSES:
            self._serve()  # commands first, whatever the pace
            if self._closing or self.status not in LIVE_STATUSES:
                return
            if self.status == "running":
                if self.speed != "max" and time.monotonic() < self._next_tick:
                    self._serve(until=self._next_tick)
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
            self._next_tick += period
            now = time.monotonic()
            if (batch[-1][2] or (limit is not None and len(batch) >= limit) or now >= end
                    or (paced and self._next_tick > now) or not self._cmds.empty()):
                break  # (a queued command ends the batch: it waits for one step at most)
        if paced and self._next_tick < now - 1.0:  # far behind: no burst to catch up
            self._next_tick = now  # (lag_s in the snapshot still says how far)
        return batch

    def _serve(self, until: float | None = None) -> None:
        """Run every queued command; with ``until`` (monotonic s), first wait for one until
        then (returning after it, so the loop acts on what it changed at once)."""
        while True:
            wait = 0.0 if until is None else until - time.monotonic()
            try:
                fn, fut = self._cmds.get(timeout=wait) if wait > 0 else self._cmds.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():  # False: its caller gave up (503)
                try:
                    fut.set_result(fn())
                except BaseException as exc:  # the caller gets the error; the run goes on
                    fut.set_exception(exc)
            if self._closing:
                return
            if until is not None and self._cmds.empty():
                return

    # --- pace ------------------------------------------------------------------------------
    def _restart_pace(self) -> None:
        """(Re)start the schedule: at start, resume, reset and speed change."""
        now = time.monotonic()
        self._next_tick = now
        self._pace_ref = (now, float(self.state.t))
        self._pace_hist: deque[tuple[float, float]] = deque()

    def _pace_fields(self) -> dict[str, Any]:
        """The snapshot's pace: asked and achieved speed, lag, steps left to take."""
        achieved, lag = self._pace()
        return {"speed": self.speed,
                "achieved_speed": None if achieved is None else finite(achieved),
                "lag_s": finite(lag) or 0.0,
                "stepping": 0 if self._stepping is None else self._stepping.left}

    def _pace(self) -> tuple[float | None, float]:
        """``(achieved speed over PACE_WINDOW_S, lag_s)`` while running; else (None, 0)."""
        if self.status != "running":
            return None, 0.0
        now, t = time.monotonic(), float(self.state.t)
        hist = self._pace_hist
        hist.append((now, t))
        while len(hist) > 2 and now - hist[1][0] >= PACE_WINDOW_S:
            hist.popleft()
        w0, t0 = hist[0]
        achieved = (t - t0) / (now - w0) if now - w0 > 1e-3 else None
        if self.speed == "max":
            return achieved, 0.0
        ref_wall, ref_t = self._pace_ref
        lag = (now - ref_wall) - (t - ref_t) / float(self.speed)
        return achieved, max(0.0, lag)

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
    def _track_priority(self) -> int:
        """The priority's version now (on the worker): a coverage run's ``params.density``
        (a new object: edited peaks, a scheduled density, a reset), a mission's newest maps
        (the search team's, version ``search.k``; a reset starts a new epoch)."""
        runner, seen = self.runner, self.priority
        key: Any
        source: Any
        if isinstance(runner, sim.MissionRunner):
            m = runner.mission
            key, source = (self.epoch, int(m.search.k)), (m, runner.mission_params)
        elif runner is None:
            return 0 if seen is None else seen[1]
        else:
            key = source = self.params.density
        if seen is None or not (seen[0] is key or seen[0] == key):
            self.priority = (key, 1 if seen is None else seen[1] + 1, source)
        assert self.priority is not None
        return self.priority[1]

    def priority_density(self) -> tuple[int, sim.Density]:
        """``(version, density)``: the run's priority now (any thread): the coverage
        density, or a mission's priority of its newest maps [6.7]."""
        got = self.priority
        if got is None:
            return 0, self.params.density
        key, version, source = got
        if not isinstance(source, tuple):
            return version, source
        m, mp = source
        dens = m.priority.get(key[1])
        if dens is None:  # priorities are built only for the maps a service vehicle holds
            from covcon.sim.search import map_priority

            dens = map_priority(m.search.maps, mp.sigma, mp.normalisation)
        return version, dens

    def _snapshot(self, obs: sim.Observation) -> S.StateOut:
        """The run's wire state now, observed as ``obs``."""
        runner = self.runner
        density_version = self._track_priority()
        return state_out(run_id=self.id, status=self.status, params=self.params,
                         density_version=density_version,
                         state=self.state, obs=obs, metrics=self.metrics,
                         last_seen=self.last_seen, peaks=not self.is_mission,
                         links=self._links_out(), frame=self.frame,
                         search=None if runner is None else search_out(runner.search_view()),
                         pace=self._pace_fields())

    def _links_out(self) -> dict[str, dict[str, Any]]:
        """Each agent's link as ``AgentLinkOut`` fields."""
        now = time.time()
        out: dict[str, dict[str, Any]] = {}
        for a in self.params.agents:
            st = self.link_stats.get(a.id)
            link = self.ros2.get(a.id) if a.external else None
            body: dict[str, Any] = {
                "kind": "ros2" if link is not None else "zenoh" if a.external else "simulated"}
            if link is not None:
                body.update(dialect=link.dialect, profile=link.profile,
                            namespace=link.namespace)
            if st is not None and a.external:
                body.update(pose_topic=st.pose_topic, cmd_topics=list(st.cmd_topics),
                            accepted=st.accepted, rejected=st.rejected, sent=st.sent,
                            age=None if st.last_t is None else max(0.0, now - st.last_t))
            out[a.id] = body
        return out

    def apply(self, params: sim.Params, source: str, kind: str, body: dict) -> str:
        """Swap in edited params (on the worker) only once the engine accepts them, then
        record the edit and publish the re-observed state."""
        assert self.runner is not None  # edits need a live run (_require_live)
        try:
            self.runner.edit(params, self._inputs())
        except ValueError as exc:
            raise FieldError(["body"], f"the engine rejects this edit: {exc}") from None
        self._observe()
        return self.refresh(source, kind, body)

    def refresh(self, source: str, kind: str, body: dict) -> str:
        """Record an edit and publish the state as now observed (its JSON text)."""
        self._event(source, kind, body)
        return self.refresh_snapshot()

    def refresh_snapshot(self) -> str:
        """Publish the state as now observed; returns its JSON text (an edit's reply)."""
        self._publish(self._snapshot(self.obs))
        return self.snapshot_text()[1]

    # --- operator commands (run on the worker via submit) -----------------------------------
    def cmd_start(self, source: str = "rest") -> None:
        if self.status not in ("created", "paused"):
            raise Conflict(f"cannot start a run that is {self.status}")
        self._end_stepping()
        self._restart_pace()
        self.last_step_mono = time.monotonic()
        self._set_status("running")
        self._event(source, "start", {})

    def cmd_pause(self, source: str = "rest") -> None:
        """Pause a running run, or end the steps a POST /step still has to take."""
        if self.status == "paused" and self._stepping is not None:
            self._event(source, "pause", {"steps_left": self._stepping.left})
            self._end_stepping()
            self.refresh_snapshot()
            return
        if self.status != "running":
            raise Conflict(f"cannot pause a run that is {self.status}")
        self._set_status("paused")
        self._event(source, "pause", {})

    def cmd_stop(self, source: str = "rest") -> None:
        if self.status not in LIVE_STATUSES:
            raise Conflict(f"cannot stop a run that is {self.status}")
        self._end_stepping()
        self._set_status("stopped")
        self._event(source, "stop", {})

    def cmd_step(self, steps: int, source: str = "rest") -> Future:
        """Take ``steps`` steps from a created or paused run, in chunks between which
        commands are served (a pause ends them). Returns a future of the steps taken."""
        if not (isinstance(steps, int) and steps >= 1):
            raise FieldError(["body", "steps"], "steps must be an integer >= 1")
        if self.status not in ("created", "paused"):
            raise Conflict(f"step needs a paused run; this one is {self.status}")
        if self._stepping is not None:
            raise Conflict(f"the run is still taking {self._stepping.left} steps of an "
                           f"earlier request; pause to end them")
        if self.status == "created":
            self._set_status("paused")
        self._event(source, "step", {"steps": steps})
        self._stepping = _Stepping(left=steps)
        return self._stepping.done

    def cmd_reset(self, source: str = "rest") -> None:
        if self.status == "running":
            raise Conflict("pause or stop the run before resetting it")
        self._end_stepping()
        self.epoch += 1
        self._build()
        self.store.update_run(self.id, epoch=self.epoch, t=0.0, steps=0)
        self._store_initial()
        self._set_status("paused")
        self.refresh(source, "reset", {"epoch": self.epoch})
        self._restart_worker()

    def cmd_speed(self, speed: float | str, source: str = "rest") -> None:
        """Change the run's pace: simulated seconds per wall second, or "max"."""
        if speed != "max" and (isinstance(speed, bool) or not isinstance(speed, int | float)
                                or not (math.isfinite(speed) and 0 < speed <= 1000)):
            raise FieldError(["body", "speed"], "speed must be in (0, 1000] or \"max\"")
        self.speed = speed if speed == "max" else float(speed)
        self.record["speed"] = self.speed
        self.store.update_run(self.id, speed=str(self.speed))
        self._restart_pace()
        self._publish(self.state_out.model_copy(update=self._pace_fields()))
        self._event(source, "speed", {"speed": self.speed})

    def _require_live(self) -> None:
        if self.status not in LIVE_STATUSES:
            raise Conflict(f"the run is {self.status}; edits need a live run")

    def cmd_agent(self, agent_id: str, patch: dict, source: str = "rest") -> str:
        self._require_live()
        if agent_id not in self.params.index:
            raise NotFound(f"unknown agent {agent_id!r}")
        a = self.params.agents[self.params.index[agent_id]]
        changes: dict[str, Any] = {}
        for key in ("health", "alpha", "delay", "faulty", "body_radius"):
            if patch.get(key) is not None:
                changes[key] = patch[key]
        if patch.get("source") is not None:
            changes["external"] = patch["source"] == "external"
        if patch.get("gains"):
            gains = {k: v for k, v in patch["gains"].items() if v is not None}
            try:
                changes["gains"] = replace(a.gains, **gains)
            except ValueError as exc:
                raise FieldError(["body", "gains"], str(exc)) from None
        try:
            params = self.params.with_agent(agent_id, **changes)
        except ValueError as exc:
            raise FieldError(["body"], str(exc)) from None
        ros2 = dict(self.ros2)
        if patch.get("ros2") is not None:
            link = ros2[agent_id] = sim.Ros2LinkSpec.model_validate(patch["ros2"])
            other = next((k for k, v in ros2.items() if k != agent_id
                          and v.vehicle == link.vehicle), None)
            if other is not None:
                raise FieldError(["body", "ros2", "namespace"], f"agent {other!r} already "
                                 f"links to this vehicle ({link.dialect} {link.namespace})")
            if not a.external:
                params = params.with_agent(agent_id, external=True)
        if patch.get("clear_ros2") or changes.get("external") is False:
            ros2.pop(agent_id, None)
        if changes.get("external") is False:
            self.poses.pop(agent_id, None)
        body = {"agent": agent_id, **{k: v for k, v in patch.items() if k != "clear_ros2"
                                      or v}}
        old, self.ros2 = self.ros2, ros2
        try:
            return self.apply(params, source, "agent", body)
        except Exception:
            self.ros2 = old
            raise

    def cmd_frame(self, frame: dict, source: str = "rest") -> str:
        """Move the field in the lab's map frame (the ROS 2 links' transform)."""
        self._require_live()
        self.frame = sim.FrameSpec.model_validate(frame)
        return self.refresh(source, "frame", frame)

    def cmd_mode(self, agent_id: str, mode: str, source: str = "rest") -> str:
        self._require_live()
        if agent_id not in self.params.index:
            raise NotFound(f"unknown agent {agent_id!r}")
        return self.apply(self.params.with_agent(agent_id, mode=mode), source, mode,
                          {"agent": agent_id})

    def cmd_link(self, src: str, dst: str, delay: float | None, source: str = "rest") -> str:
        self._require_live()
        for end in (src, dst):
            if end not in self.params.index:
                raise NotFound(f"unknown agent {end!r}")
        if src == dst:
            raise FieldError(["path"], "a link joins two different agents")
        return self.apply(self.params.with_link(src, dst, delay), source, "link",
                          {"source": src, "target": dst, "delay": delay})

    def cmd_density(self, peaks: list[dict], source: str = "rest") -> str:
        self._require_live()
        if self.is_mission:
            raise Conflict("a search mission's priority comes from its probability maps; "
                           "it has no peaks to edit")
        f = self.params.field
        for k, pk in enumerate(peaks):
            if not f.outer_shape.covers(_point(pk["mean"])):
                raise FieldError(["body", "peaks", k, "mean"], "peak lies outside the field")
        try:
            spec = sim.DensitySpec(kind="gaussian", peaks=peaks,
                                   normalisation=self._normalisation())
            density = sim.build_density(spec)
        except ValueError as exc:  # pydantic's ValidationError is a ValueError too
            raise FieldError(["body", "peaks"], str(exc).splitlines()[-1].strip()) from None
        return self.apply(replace(self.params, density=density), source, "density",
                          {"peaks": peaks})

    def _normalisation(self) -> str:
        d = self.params.density
        return d.normalisation if isinstance(d, sim.GaussianMixture) else "source"

    def cmd_partition(self, body: dict, source: str = "rest") -> str:
        self._require_live()
        changes: dict[str, Any] = {}
        for key in ("kind", "limited", "uncertainty", "comm_range"):
            if body.get(key) is not None:
                changes[key] = body[key]
        if body.get("clear_comm_range"):
            changes["comm_range"] = None
        try:
            params = replace(self.params, **changes)
        except ValueError as exc:
            raise FieldError(["body"], str(exc)) from None
        return self.apply(params, source, "partition", body)

    def cmd_controller(self, law: str, source: str = "rest") -> str:
        """Switch the coverage law ("source" or "normalised", :data:`sim.LAW_KINDS`)."""
        self._require_live()
        if law not in sim.LAW_KINDS:
            raise FieldError(["body", "law"], f"law must be one of {', '.join(sim.LAW_KINDS)}")
        return self.apply(replace(self.params, law=law), source, "controller", {"law": law})


def _point(p: Any) -> Any:
    from shapely.geometry import Point

    return Point(float(p[0]), float(p[1]))


class RunManager:
    """Every run the server knows: live ones (and the newest ended ones) in memory, all of
    them in the store."""

    def __init__(self, store: Store, threads: int = 1) -> None:
        self.store = store
        self.threads = threads
        self.live: dict[str, LiveRun] = {}
        self._lock = threading.Lock()

    def create(self, scenario: sim.Scenario, *, seed: int | None, fleet: str | None,
               speed: float | str, preset: str | None = None,
               scenario_id: str | None = None, max_live: int | None = None) -> LiveRun:
        """Build, store and start a run; :class:`Conflict` when its fleet is taken or
        ``max_live`` runs are live (checked and taken under one lock)."""
        rid = new_id()
        fleet = fleet or rid
        with self._lock:
            live = [r for r in self.live.values() if r.status in LIVE_STATUSES]
            if max_live is not None and len(live) >= max_live:
                raise Conflict(f"at most {max_live} live runs; stop one")
            if any(r.record["fleet"] == fleet for r in live):
                raise Conflict(f"fleet {fleet!r} is used by another live run")
            record = {"id": rid, "name": scenario.name, "preset": preset,
                      "scenario_id": scenario_id,
                      "scenario": scenario.model_dump(mode="json", by_alias=True),
                      "seed": int(scenario.seed if seed is None else seed), "fleet": fleet,
                      "speed": speed, "status": "created"}
            # built first: bad input stores nothing
            run = LiveRun(record, scenario, self.store, self.threads)
            self.store.add_run(record)
            self.live[rid] = run
            self._forget_ended()
        run.start_thread()
        return run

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
