"""The re-simulation of one run epoch: the scenario's runner driven as the live engine
(``server/runs/_engine.py``) drove it, with the stored edits re-applied where they were
applied live and the stored poses of external agents as the step inputs.

The live engine, per run: ``make_runner(scenario, seed)``, one observation (its first view);
then, per step, the edits of that step (each ``runner.edit(params, inputs)``, observed
under the new params), ``runner.advance(inputs)`` and ``runner.observe(inputs)``. The
engine is deterministic (its random generator is the run's, seeded; numba's threads sum
over fixed chunks in a fixed order, ``sim/_threads.py``; the pace only decides when a step
is taken, never what it computes; the step cache gives the same bits as none), so the same
calls give the same state to the bit. :class:`Resim` makes them; :class:`Checkpoint` keeps
a state to go on from (its step cache dropped: a fresh one gives the same bits).
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from covcon import sim

from ..runs._edits import apply_edit

__all__ = ["Checkpoint", "Edit", "PoseFeed", "Resim"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Edit:
    """An edit of the params as the run recorded it: applied when the engine stood at
    ``step`` (run time ``t`` s; None where unknown), in ``seq`` order, the event ``kind``
    with its stored ``body``."""

    step: int
    seq: int
    kind: str
    body: Mapping[str, Any]
    t: float | None = None


class PoseFeed:
    """The stored poses of external agents (real vehicles), as step inputs: the step to
    ``k`` gets each external agent's pose of the newest stored step <= ``k`` (the store
    keeps them every ``kept_every`` steps, as float32), once its vehicle has moved: until
    a live run heard its vehicle, an external agent had no pose and kept its state, and so
    it does here."""

    def __init__(self, steps: np.ndarray, ids: Sequence[Sequence[str]],
                 rows: Sequence[np.ndarray]) -> None:
        self.steps = np.asarray(steps, dtype=np.int64)  # ascending
        self.ids = [list(i) for i in ids]
        self.rows = list(rows)
        # per stored step, per agent: its row has differed from its first one by then
        self._moved: list[dict[str, bool]] = []
        first: dict[str, np.ndarray] = {}
        moved: dict[str, bool] = {}
        for i_ids, arr in zip(self.ids, self.rows, strict=True):
            for j, aid in enumerate(i_ids):
                row = arr[j]
                if aid not in first:
                    first[aid] = row
                    moved[aid] = False
                elif not moved[aid] and not np.array_equal(row, first[aid]):
                    moved[aid] = True
            self._moved.append(dict(moved))

    def inputs(self, k: int, params: sim.Params) -> sim.Inputs | None:
        ext = [a.id for a in params.agents if a.external]
        if not ext or not len(self.steps):
            return None
        i = int(np.searchsorted(self.steps, k, side="right")) - 1
        if i < 0:
            return None
        ids, rows, moved = self.ids[i], self.rows[i], self._moved[i]
        index = {a: j for j, a in enumerate(ids)}
        poses: dict[str, sim.Pose] = {}
        for aid in ext:
            j = index.get(aid)
            if j is None or not moved.get(aid, False):
                continue
            x, y, z, yaw, vx, vy = (float(v) for v in rows[j][:6])
            poses[aid] = sim.Pose(p=(x, y), yaw=yaw, v=(vx, vy), z=z)
        return sim.Inputs(poses=poses) if poses else None


@dataclass(frozen=True)
class Checkpoint:
    """A runner's state at ``step`` (after that step's edits), to go on from."""

    step: int
    next_edit: int
    runner: sim.Runner


class Resim:
    """One epoch's runner, stepped as the live engine stepped it.

    ``edits``: the epoch's edits (any order: sorted by step, then seq); ``poses``: the
    external agents' stored poses (None: no external agent); ``fit``: numba's threads
    fitted to the machine's load before each step, as the live engine fits them (they
    change the speed, never a number). After construction the runner stands at step 0
    with step 0's edits applied.
    """

    def __init__(self, scenario: sim.Scenario, seed: int, edits: Sequence[Edit],
                 poses: PoseFeed | None = None, fit: sim.ThreadFit | None = None) -> None:
        self.edits = sorted(edits, key=lambda e: (e.step, e.seq))
        self.poses = poses
        self.fit = fit
        self.runner = sim.make_runner(scenario, seed)
        self.runner.observe(None)  # the engine's first view (an observation, no inputs)
        self.next_edit = 0
        self._settle()

    @property
    def step(self) -> int:
        return int(self.runner.step)

    @property
    def done(self) -> bool:
        return self.runner.done

    def inputs(self, k: int | None = None) -> sim.Inputs | None:
        """The inputs of the step to ``k`` (default: the step now)."""
        if self.poses is None:
            return None
        return self.poses.inputs(self.step if k is None else k, self.runner.params)

    def _settle(self) -> None:
        """Apply the edits recorded at the step now (an edit left from an earlier step, as
        a file whose steps were inferred may hold, is applied now too)."""
        r = self.runner
        while self.next_edit < len(self.edits) and self.edits[self.next_edit].step <= self.step:
            e = self.edits[self.next_edit]
            self.next_edit += 1
            try:
                params = apply_edit(r.params, e.kind, dict(e.body))
                if params is not None:
                    r.edit(params, self.inputs())
            except (ValueError, KeyError) as exc:  # (FieldError is a ValueError)
                log.warning("replay: edit %s %s at step %d not re-applied: %s", e.kind,
                            dict(e.body), e.step, exc)

    def advance(self) -> None:
        """One step as the live engine takes it: advance, observe, then the edits of the
        new step."""
        r = self.runner
        if self.fit is not None:
            self.fit.apply()  # (a clock compare; the load read once a second)
        inputs = self.inputs(self.step + 1)
        r.advance(inputs)
        r.observe(inputs)
        self._settle()

    def run_to(self, k: int) -> None:
        """Step until the runner stands at ``k`` (or is done)."""
        while self.step < k and not self.runner.done:
            self.advance()

    def observe(self) -> sim.Observation:
        return self.runner.observe(self.inputs())

    # --- checkpoints ---------------------------------------------------------------------
    def checkpoint(self) -> Checkpoint:
        """The state now, kept apart from the runner that goes on."""
        return Checkpoint(self.step, self.next_edit, _snapshot(self.runner))

    @classmethod
    def resume(cls, cp: Checkpoint, edits: Sequence[Edit], poses: PoseFeed | None = None,
               fit: sim.ThreadFit | None = None) -> Resim:
        """The re-simulation going on from a checkpoint of one with these edits and poses
        (the checkpoint stays usable)."""
        self = cls.__new__(cls)
        self.edits = sorted(edits, key=lambda e: (e.step, e.seq))
        self.poses = poses
        self.fit = fit
        self.runner = _snapshot(cp.runner)
        self.next_edit = cp.next_edit
        return self


def _snapshot(r: sim.Runner) -> sim.Runner:
    """A copy of a runner that shares what no step changes (the scenario, the params, the
    states, which every step replaces) and owns what steps change in place: the random
    generator and the step cache (a new one: the same results to the bit). The state's
    ``last`` observation (which no step reads: a step only records it) and the runner's
    cached one are left out, so a checkpoint holds no cells (a raster's labels are a
    megabyte); the next observation is computed again, to the same bits."""
    out = copy.copy(r)
    out.rng = copy.deepcopy(r.rng)
    out._cache = sim.StepCache()
    out._seen = None
    if isinstance(out, sim.MissionRunner):
        m = out._mission
        out._mission = replace(m, coverage=replace(m.coverage, last=None))
    elif isinstance(out, sim.CoverageRunner):
        out._state = replace(out._state, last=None)
    return out
