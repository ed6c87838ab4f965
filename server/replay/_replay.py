"""Replay of a stored run epoch: :class:`Replay` re-simulates it (``_resim.py``) from its
stored scenario, seed and edits, and gives :class:`ReplayFrame` s: the state model of
``GET /state``, the exact cells, the priority density and a mission's maps at a step.

Random access (:meth:`Replay.frame`) goes from the nearest checkpoint at or before the step
(checkpoints every few steps, kept within a memory budget: the spacing doubles when they
would not fit); :meth:`Replay.frames` walks the epoch once. A replay never touches the run
itself: it reads the store, and for a live run :meth:`Replay.refresh` takes in the steps
and edits stored since.
"""

from __future__ import annotations

import bisect
import pickle
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property, partial
from typing import Any

import numpy as np

from covcon import sim

from .. import _schemas as S
from .._grids import Grid, sample_density
from ..runs._links import links_out
from ..runs._snapshot import search_out, state_out
from ..store import Store
from ._data import (
    RunInfo,
    UnknownStep,
    edits_of,
    events_of,
    pose_feed,
    run_info,
    stored_steps,
)
from ._resim import Checkpoint, Edit, Resim

__all__ = ["CELL_PIXELS", "Grid", "Replay", "ReplayFrame", "sample_density", "trace_cells"]

CELL_PIXELS = 160  #: the cells' tracing resolution: ``GET /cells``' default ``max_pixels``
DENSITY_PIXELS = 128  #: the density grid's longer side: ``GET /density``' default
CHECKPOINT_EVERY = 8  #: steps between two checkpoints, until the steps are timed
CHECKPOINT_STEPS_S = 0.02  #: s of steps from a checkpoint to a frame, at most (spacing)
CHECKPOINT_BYTES = 96 * 2**20  #: the checkpoints' memory budget per replay



@dataclass(frozen=True, eq=False)
class ReplayFrame:
    """One replayed instant of a run epoch.

    step, t (s); epoch; state: the wire state (``GET /state``'s model) as the run showed it
    then (its status: the run's now; pace fields: its speed, no lag); cells: per agent of
    ``state.agents``, the outer ring ``(K, 2)`` float64 m of its cell's exact boundary
    (``Cells.boundaries``, the largest ring the agent owns; ``(0, 2)`` for an agent
    without a cell); boundaries: every ring (cells and neutral regions) as ``GET /cells``
    traces them, with ``cell_agents`` the ids of its owner indices (None: no cells);
    density: the priority sampled over the field's bounding box ``(ny, nx)`` (NaN outside
    the free area) with its extent ``(x0, y0, x1, y1)`` m, as ``GET /density``; maps: a
    mission's probability maps summed over the real targets with their extent, as ``GET
    /maps`` (None for coverage); events: the events since the previous frame yielded (for
    :meth:`Replay.frame`: those recorded at this step); kept_every: the stride at which
    the store kept the trajectory around this step. The cells (``cells``, ``boundaries``,
    ``cell_agents``) are traced, and the density sampled, on first use: a reader of poses
    alone does not pay for them.
    """

    step: int
    t: float
    epoch: int
    state: S.StateOut
    maps: Grid | None
    events: list[S.EventOut]
    kept_every: int
    observation: sim.Observation = field(repr=False)
    params: sim.Params = field(repr=False)
    cell_pixels: int = field(default=CELL_PIXELS, repr=False)
    sample: Callable[[], Grid] | None = field(default=None, repr=False)

    @cached_property
    def density(self) -> Grid | None:
        return None if self.sample is None else self.sample()

    @cached_property
    def _traced(self) -> tuple[sim.Boundaries | None, list[str], list[np.ndarray]]:
        return trace_cells(self.observation, self.params, self.cell_pixels)

    @property
    def cells(self) -> list[np.ndarray]:
        return self._traced[2]

    @property
    def boundaries(self) -> sim.Boundaries | None:
        return self._traced[0]

    @property
    def cell_agents(self) -> list[str]:
        return self._traced[1]

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (for the 3D view, out of the replay's process) with its cells traced and
        its density sampled: the sampler holds the replay and its store, which stay."""
        _ = self.density, self._traced
        return {**self.__dict__, "sample": None}


def _lab_changes(scenario: sim.Scenario, ros2: dict[str, sim.Ros2LinkSpec],
                 events: list[dict[str, Any]]
                 ) -> list[tuple[int, dict[str, sim.Ros2LinkSpec], sim.FrameSpec]]:
    """``(step, ROS 2 links, map frame)`` in force from each step on: the scenario's, then
    after each ``frame`` edit and each agent edit that linked or unlinked a vehicle (as
    ``cmd_frame`` and ``cmd_agent`` change them live)."""
    links, frame = dict(ros2), scenario.frame
    out = [(-1, dict(links), frame)]
    for ev in events:
        body = ev["body"]
        try:
            if ev["kind"] == "frame":
                frame = sim.FrameSpec.model_validate(body)
            elif ev["kind"] == "agent" and isinstance(body.get("agent"), str):
                aid = body["agent"]
                if body.get("ros2") is not None:
                    links[aid] = sim.Ros2LinkSpec.model_validate(body["ros2"])
                if body.get("clear_ros2") or body.get("source") not in (None, "external"):
                    links.pop(aid, None)
            else:
                continue
        except ValueError:  # (a body this server cannot read: the lab as it was)
            continue
        out.append((int(ev["step"]), dict(links), frame))
    return out


#: the newest tracing: ``(cells, params, cell_pixels, its result)``; frames of a team at
#: rest share one ``Cells`` (``sim.StepCache``), so they share its tracing too
_last_trace: tuple[Any, Any, int, tuple[Any, list[str], list[np.ndarray]]] | None = None


def trace_cells(obs: sim.Observation, params: sim.Params, cell_pixels: int = CELL_PIXELS
                ) -> tuple[sim.Boundaries | None, list[str], list[np.ndarray]]:
    """``(boundaries, owners' ids, per agent its outer ring)`` of an observation's cells,
    traced as ``GET /cells`` traces them (raster cells on ``max(128, cell_pixels)``
    lattice points along the longer side)."""
    global _last_trace
    last = _last_trace  # (one read: another thread may replace it)
    if (last is not None and obs.cells is not None and last[0] is obs.cells
            and last[1] is params and last[2] == cell_pixels):
        b, ids, cells = last[3]
        return b, list(ids), list(cells)
    out = _trace(obs, params, cell_pixels)
    if obs.cells is not None:
        for ring in out[2]:
            ring.flags.writeable = False  # (shared with the frames of the same cells)
        _last_trace = (obs.cells, params, cell_pixels, out)
    return out[0], list(out[1]), list(out[2])


def _trace(obs: sim.Observation, params: sim.Params, cell_pixels: int
           ) -> tuple[sim.Boundaries | None, list[str], list[np.ndarray]]:
    c = obs.cells
    ids = [a.id for a in params.agents]
    empty = [np.zeros((0, 2)) for _ in ids]
    if c is None:
        return None, [], empty
    active = [a.id for a in params.agents if a.active]
    if c.n != len(active) or c.field is None:
        return None, active, empty
    b = c.boundaries(None if c.grid is None else max(128, cell_pixels))
    best: dict[int, tuple[float, np.ndarray]] = {}
    for ring, o in zip(b.rings, b.owner.tolist(), strict=True):
        if o < 0:
            continue
        x, y = ring[:, 0], ring[:, 1]
        area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        if o not in best or area > best[o][0]:
            best[o] = (area, ring)
    where = {aid: j for j, aid in enumerate(active)}
    cells = [np.asarray(best[where[aid]][1], dtype=np.float64)
             if aid in where and where[aid] in best else np.zeros((0, 2)) for aid in ids]
    return b, active, cells


class Replay:
    """The re-simulation of epoch ``epoch`` (None: the newest) of run ``run_id`` of
    ``store``. :class:`UnknownRun` (a ``LookupError``) for an unknown run or epoch.
    Not thread-safe: one user at a time."""

    def __init__(self, store: Store, run_id: str, epoch: int | None = None, *,
                 cell_pixels: int = CELL_PIXELS, density_pixels: int = DENSITY_PIXELS,
                 checkpoint_every: int = CHECKPOINT_EVERY,
                 checkpoint_bytes: int = CHECKPOINT_BYTES) -> None:
        self.store = store
        self.run_id = run_id
        self.info: RunInfo = run_info(store, run_id)
        self.epoch = self.info.epoch if epoch is None else int(epoch)
        self.cell_pixels = cell_pixels
        self.density_pixels = density_pixels
        self.every = max(1, int(checkpoint_every))
        self.budget = checkpoint_bytes
        self._ros2 = {aid: a.ros2 for aid, a in zip(self.info.scenario.agent_ids(),
                                                    self.info.scenario.agents, strict=True)
                      if a.ros2 is not None}
        self._resim: Resim | None = None
        self._checkpoints: dict[int, Checkpoint] = {}
        self._max_checkpoints: int | None = None
        self._step_s: list[float] | None = []  # the first steps' times (None: spaced)
        #: numba's threads fitted to the load (two threads beside a busy core are many
        #: times slower than one, docs/benchmarks.md): as the live engine's
        self.fit = sim.ThreadFit(None, first_window=0.02)
        self._density: tuple[Any, Grid] | None = None
        self._versions: dict[int, tuple[Any, int]] = {}
        self._load()

    # --- what the store holds -------------------------------------------------------------
    def _load(self) -> None:
        self.first, self.last, self.kept = stored_steps(self.store, self.run_id, self.epoch)
        self.edits: list[Edit] = edits_of(self.store, self.info, self.epoch)
        self.feed = pose_feed(self.store, self.info, self.epoch, self.edits)
        self._events = sorted(events_of(self.store, self.run_id, self.epoch),
                              key=lambda e: (e["step"], e["seq"]))
        self._lab = _lab_changes(self.scenario, self._ros2, self._events)
        self._event_steps = [int(e["step"]) for e in self._events]

    def refresh(self) -> None:
        """Take in what a live run stored since (steps, edits, poses): checkpoints at or
        after a new edit's step are dropped."""
        old = {(e.step, e.seq) for e in self.edits}
        old_kept = int(self.kept[-1]) if len(self.kept) else 0
        self.info = run_info(self.store, self.run_id)
        self._load()
        cuts = [e.step for e in self.edits if (e.step, e.seq) not in old]
        if self.feed is not None and len(self.kept) and int(self.kept[-1]) > old_kept:
            cuts.append(old_kept + 1)  # (the poses of the new stored steps feed on)
        if cuts:
            cut = min(cuts)
            self._checkpoints = {k: c for k, c in self._checkpoints.items() if k < cut}
            self._resim = None

    @property
    def scenario(self) -> sim.Scenario:
        return self.info.scenario

    def kept_every(self, step: int) -> int:
        """The stride at which the trajectory was kept around ``step``."""
        kept = self.kept
        if len(kept) < 2:
            return 1
        i = int(np.searchsorted(kept, step, side="right"))
        i = min(max(i, 1), len(kept) - 1)
        return int(kept[i] - kept[i - 1])

    # --- frames ----------------------------------------------------------------------------
    def frame(self, step: int) -> ReplayFrame:
        """The frame of stored step ``step`` (UnknownStep beyond the stored steps)."""
        self._check(step)
        self._goto(step)
        return self._frame(self.events_in(step - 1, step))

    def frames(self, every: int = 1, start: int = 0, stop: int | None = None
               ) -> Iterator[ReplayFrame]:
        """Frames of steps ``start, start + every, ...`` up to ``stop`` (inclusive; None:
        the last stored step), in one pass; each frame's events are those since the
        previous one (the first frame's: every event up to its step)."""
        if every < 1:
            raise ValueError("every must be >= 1")
        stop = self.last if stop is None else min(int(stop), self.last)
        prev = -1
        for k in range(max(0, start), stop + 1, every):
            self._goto(k)
            yield self._frame(self.events_in(prev, k))
            prev = k

    def scene_frames(self, every: int = 1, stamp0_ns: int | None = None
                     ) -> Iterator[ReplayFrame]:
        """Frames to draw the epoch from, about every ``every`` steps, in one pass: from
        the stored poses while the cells depend on the poses alone (``_stored.py``: no
        re-simulation), else re-simulated as :meth:`frames`. ``stamp0_ns``: an export's
        ns at run time 0; frames made by worker processes then come with their scene
        encoded (``ScenePiece.scene``)."""
        from ._stored import scene_frames

        return scene_frames(self, every, stamp0_ns)

    def events_in(self, after: int, upto: int) -> list[dict[str, Any]]:
        """The epoch's events recorded at steps ``after < step <= upto``."""
        s = self._event_steps
        return self._events[bisect.bisect_right(s, after):bisect.bisect_right(s, upto)]

    def _check(self, step: int) -> None:
        if not (0 <= step <= self.last):
            raise UnknownStep(f"run {self.run_id!r} epoch {self.epoch} has steps 0 to "
                              f"{self.last}; no step {step}")

    # --- the re-simulation ------------------------------------------------------------------
    def _new_resim(self) -> Resim:
        return Resim(self.scenario, self.info.seed, self.edits, self.feed, self.fit)

    def _goto(self, k: int) -> None:
        """The re-simulation at step ``k``: on from where it stands when that is at most
        a checkpoint spacing behind, else from the nearest checkpoint at or before k."""
        rs = self._resim
        base = max((s for s in self._checkpoints if s <= k), default=None)
        if rs is None or rs.step > k or (base is not None and base > rs.step):
            if base is None:
                rs = self._resim = self._new_resim()
                self._keep(rs)
            else:
                rs = self._resim = Resim.resume(self._checkpoints[base], self.edits,
                                                self.feed, self.fit)
        while rs.step < k and not rs.done:
            t0 = time.perf_counter()
            rs.advance()
            if self._step_s is not None:
                self._space(time.perf_counter() - t0)
            self._keep(rs)

    def _space(self, step_s: float) -> None:
        """Once 8 steps are timed: checkpoints every ``CHECKPOINT_STEPS_S`` of steps (at
        least every step, at most every 16; thinned later to fit the memory budget)."""
        times = self._step_s
        assert times is not None
        times.append(step_s)
        if len(times) >= 8:
            typical = sorted(times)[len(times) // 2]
            self.every = max(1, min(16, int(CHECKPOINT_STEPS_S / max(typical, 1e-6))))
            self._step_s = None

    def _keep(self, rs: Resim) -> None:
        k = rs.step
        if k % self.every or k in self._checkpoints:
            return
        cp = rs.checkpoint()
        if self._max_checkpoints is None:  # (a checkpoint's own arrays, about)
            held = cp.runner
            size = len(pickle.dumps(held.state, protocol=5)) + 4096
            if isinstance(held, sim.MissionRunner):
                size += len(pickle.dumps(held.mission, protocol=5))
            self._max_checkpoints = max(16, self.budget // size)
        self._checkpoints[k] = cp
        if len(self._checkpoints) > self._max_checkpoints:  # thin: every other one
            self.every *= 2
            self._checkpoints = {s: c for s, c in self._checkpoints.items()
                                 if s % self.every == 0}

    # --- one frame ------------------------------------------------------------------------------
    def _frame(self, events: list[dict[str, Any]]) -> ReplayFrame:
        rs = self._resim
        assert rs is not None
        self.fit.apply()
        return self.frame_of(rs.runner, rs.observe(), events)

    def frame_of(self, r: sim.Runner, obs: sim.Observation, events: list[dict[str, Any]]
                 ) -> ReplayFrame:
        """The frame of runner ``r`` standing as observed in ``obs``."""
        params = r.params
        speed: Any = self.info.speed
        try:
            speed = float(speed)
        except ValueError:
            speed = "max"
        key, dens = self._priority(r)
        k = int(r.state.k)
        ros2, map_frame = self._lab[bisect.bisect_right([s for s, _, _ in self._lab], k) - 1][1:]
        state = state_out(
            run_id=self.run_id, status=self.info.status, params=params, state=r.state,
            obs=obs, metrics=r.metrics, last_seen={}, peaks=not r.is_mission,
            search=search_out(r.search_view()),
            pace={"speed": speed, "achieved_speed": None, "lag_s": 0.0, "stepping": 0},
            links=links_out(params, ros2, {}), frame=map_frame,
            density_version=self._version(key))
        return ReplayFrame(step=int(r.state.k), t=float(obs.t), epoch=self.epoch, state=state,
                           sample=partial(self._sampled, key, dens, params.field),
                           maps=r.map_layer(),
                           events=[S.EventOut.model_validate(e) for e in events],
                           kept_every=self.kept_every(int(r.state.k)), observation=obs,
                           params=params, cell_pixels=self.cell_pixels)

    def _priority(self, r: sim.Runner) -> tuple[Any, sim.Density]:
        """(key, density): a coverage run's density, a mission's priority of its maps."""
        if isinstance(r, sim.MissionRunner):
            m, mp = r.mission, r.mission_params
            k = int(m.search.k)
            held = m.priority.get(k)
            if held is None:
                from covcon.sim.search import map_priority

                held = map_priority(m.search.maps, mp.sigma, mp.normalisation)
            return ("maps", k), held
        return r.params.density, r.params.density

    def _version(self, key: Any) -> int:
        if isinstance(key, tuple):
            return int(key[1])
        slot = self._versions.get(id(key))
        if slot is None or slot[0] is not key:
            slot = self._versions[id(key)] = (key, len(self._versions))
        return slot[1]

    def _sampled(self, key: Any, dens: sim.Density, f: sim.Field) -> Grid:
        """The density grid of priority ``key`` (the newest one kept)."""
        cached = self._density
        same = cached is not None and (cached[0] == key if isinstance(key, tuple)
                                       else cached[0] is key)
        if not same or cached is None:
            cached = self._density = (key, sample_density(dens, f, self.density_pixels))
        return cached[1]
