"""Frames drawn from the stored poses, without re-simulating the steps between them.

A frame's cells, centroids and masses are a function of the agents' poses and the params
in force whenever no agent's view of another is stale: no link delay (the history), no
"heard" communication reading (what each agent last heard) and, for a guaranteed
partition, no external agent (whose pose age widens its disc). Then a frame at a stored
step is the runner standing at the stored poses (``sim.with_poses``, ``Runner.stand``)
with the scheduled events and the operator's edits applied in the order the live engine
applied them, observed once: one partition per frame instead of one per step, which is
what an export's scene at a few frames a second needs (the 30-minute demo: 3,600 frames
instead of 36,000 steps, docs/benchmarks.md).

The stored poses are float32 (``TRAJ_FIELDS``), so these cells are those of poses within
about 1e-6 of the engine's; the re-simulated ones (:meth:`Replay.frames`) are the engine's
to the bit. Where the params in force stop qualifying (a delay edited in, a mission), the
frames go on from the re-simulation.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from covcon import sim

from ..runs._edits import apply_edit

if TYPE_CHECKING:
    from ._replay import Replay, ReplayFrame

__all__ = ["frames_at", "pick_steps", "posed_ok", "qualifies", "scene_frames"]

PAGE_STEPS = 2048  #: stored steps read at a time


def posed_ok(params: sim.Params) -> bool:
    """The cells under ``params`` depend on the agents' current poses alone."""
    if params.delay_steps is not None or params.limited == "heard":
        return False
    return not (sim.partition_traits(params.kind).guaranteed
                and any(a.external for a in params.agents))


def pick_steps(kept: np.ndarray, every: int) -> list[int]:
    """The stored steps a scene draws: the first, then the first one at or after each
    ``every`` steps more (the store may have kept a stretch sparser than that)."""
    out: list[int] = []
    nxt = -1
    for k in np.asarray(kept).tolist():
        if k >= nxt:
            out.append(int(k))
            nxt = k + every
    return out


def qualifies(replay: Replay) -> bool:
    """The epoch starts as a coverage run whose cells follow the poses (edits may still
    change that: :func:`frames_at` then re-simulates)."""
    if replay.scenario.search is not None:
        return False
    return posed_ok(sim.make_runner(replay.scenario, replay.info.seed).params)


def scene_frames(replay: Replay, every: int, stamp0_ns: int | None = None
                 ) -> Iterator[Any]:
    """The frames of :func:`pick_steps`, each with the events since the previous one: from
    the stored poses (in worker processes when there are many, with their scene encoded
    for an export stamped from ``stamp0_ns``), else re-simulated."""
    if every < 1:
        raise ValueError("every must be >= 1")
    if not qualifies(replay):
        return replay.frames(every=every)
    steps = pick_steps(replay.kept, every)
    from ._pool import parallel_frames

    return parallel_frames(replay, steps, stamp0_ns) or frames_at(replay, steps)


def frames_at(replay: Replay, steps: Sequence[int], prev: int = -1,
              events_after: Mapping[int, int] | None = None) -> Iterator[ReplayFrame]:
    """The frames of stored ``steps`` (ascending), each with the events since the one
    before (the first: after step ``prev``); ``events_after``: per step, the step whose
    events a frame's follow instead (a worker's share of a scene's frames)."""
    ei, todo = 0, list(steps)
    if not todo:
        return
    r = sim.make_runner(replay.scenario, replay.info.seed)
    if not isinstance(r, sim.CoverageRunner):  # (a mission: its maps need the steps)
        yield from _resimulated(replay, todo, prev, events_after)
        return
    r.observe(None)  # (as the engine's first view)
    edits = sorted(replay.edits, key=lambda e: (e.step, e.seq))
    since = todo[0] - 1
    store, rid, epoch = replay.store, replay.run_id, replay.epoch
    i = 0
    while i < len(todo):
        page = store.trajectory_steps(rid, epoch, since_step=since, limit=PAGE_STEPS)
        if not page:
            return
        since = page[-1][0]
        for k, t, ids, rows in page:
            if i >= len(todo) or k != todo[i]:
                continue
            i += 1
            while ei < len(edits) and edits[ei].step <= k:  # each at its own instant
                e = edits[ei]
                ei += 1
                if e.step > r.state.k:
                    et = t if e.t is None else min(float(e.t), t)
                    r.stand(sim.with_poses(r.state, r.state.positions, t=et, k=e.step))
                try:
                    params = apply_edit(r.params, e.kind, dict(e.body))
                except (ValueError, KeyError):  # (skipped, as the re-simulation skips it)
                    continue
                if params is not None:
                    r.adopt(params)  # (accepted live: no observation needed)
            if not posed_ok(r.params):  # a delay edited in: re-simulated from here
                yield from _resimulated(replay, todo[i - 1:], prev, events_after)
                return
            r.stand(_posed(r.state, ids, rows, t, k))
            replay.fit.apply()  # (numba's threads fitted to the load, as the engine's)
            after = prev if events_after is None else events_after[k]
            yield replay.frame_of(r, r.observe(None), replay.events_in(after, k))
            prev = k


def _resimulated(replay: Replay, steps: Sequence[int], prev: int,
                 events_after: Mapping[int, int] | None) -> Iterator[ReplayFrame]:
    for k in steps:
        replay._goto(k)
        after = prev if events_after is None else events_after[k]
        yield replay._frame(replay.events_in(after, k))
        prev = k


def _posed(state: sim.SimState, ids: list[str], rows: np.ndarray, t: float, k: int
           ) -> sim.SimState:
    """``state`` at the stored poses ``rows`` ``(N, 6)`` (TRAJ_FIELDS) of agents ``ids``."""
    if list(ids) != list(state.ids):
        at = {aid: j for j, aid in enumerate(ids)}
        rows = rows[[at[aid] for aid in state.ids]]
    x = np.asarray(rows, dtype=np.float64)
    return sim.with_poses(state, x[:, 0:2], z=x[:, 2], yaw=x[:, 3], v=x[:, 4:6], t=t, k=k)
