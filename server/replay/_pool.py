"""An export's scene frames from the stored poses, computed by worker processes.

A frame from the stored poses costs one partition and one tracing of the cells (about 7 ms
for the demo's ten MW cells on a 512^2 raster): the 3,600 frames of a 30-minute run are
half a minute on one core. The frames do not depend on each other (``_stored.py``), so
the stored steps are cut into chunks that workers compute at once, the parent taking them
in order and drawing them. A worker sends what a scene needs (:class:`ScenePiece`), not
the observation (a raster's labels are a megabyte a frame).

The density's version is the parent's: a worker numbers the densities it meets from its
own first chunk, so each piece carries its grid where the worker's density changed (and
at the head of each chunk), and the parent counts a new version whenever that grid
differs from the previous one.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covcon import sim

from .. import _schemas as S
from ..store import Store
from ._replay import Grid, Replay
from ._stored import frames_at

__all__ = ["MIN_FRAMES", "ScenePiece", "parallel_frames"]

MIN_FRAMES = 400  #: fewer frames are computed in the caller's process (a worker's start
#: costs a second or two)
MAX_WORKERS = 4
CHUNKS_PER_WORKER = 4  #: each chunk replays the edits before it: a few chunks, not many


@dataclass(frozen=True, eq=False)
class ScenePiece:
    """What a scene frame is drawn from (the fields of ``ReplayFrame`` that the export's
    writer reads): step, t (s), epoch, the wire state, per agent its cell's outer ring
    ``(K, 2)`` m, the events since the previous frame, the trajectory's stride there and
    the density grid (the newest one: a piece shares its predecessor's)."""

    step: int
    t: float
    epoch: int
    state: S.StateOut
    cells: list[np.ndarray]
    events: list[S.EventOut]
    kept_every: int
    density: Grid | None = field(default=None, repr=False)
    maps: Grid | None = None


def parallel_frames(replay: Replay, steps: Sequence[int]) -> Iterator[ScenePiece] | None:
    """The frames of ``steps`` from worker processes; None where one process serves
    better (few frames, one core, a database in memory)."""
    db = str(replay.store.path)
    workers = min(sim.usable_cores(), MAX_WORKERS, len(steps) // (MIN_FRAMES // 2) or 1)
    if db == ":memory:" or len(steps) < MIN_FRAMES or workers < 2:
        return None
    return _pieces(replay, db, list(steps), workers)


def _pieces(replay: Replay, db: str, steps: list[int], workers: int) -> Iterator[ScenePiece]:
    from ..runs._engine import _context

    chunks = [c.tolist() for c in np.array_split(np.asarray(steps), workers * CHUNKS_PER_WORKER)
              if len(c)]
    prevs = [-1] + [c[-1] for c in chunks[:-1]]
    pool = ProcessPoolExecutor(workers, mp_context=_context(), initializer=sim.init_worker,
                               initargs=(1,))
    try:
        futures = [pool.submit(_chunk, db, replay.run_id, replay.epoch, c, p,
                               replay.cell_pixels, replay.density_pixels)
                   for c, p in zip(chunks, prevs, strict=True)]
        version, mark, grid = -1, b"", None
        for fut in futures:
            for step, t, state, cells, events, kept, own in fut.result():
                if own is not None:
                    m = hashlib.blake2b(own[0].tobytes() + repr(own[1]).encode()).digest()
                    if m != mark:
                        version, mark, grid = version + 1, m, own
                state = state.model_copy(update={"density_version": max(version, 0)})
                yield ScenePiece(step=step, t=t, epoch=replay.epoch, state=state,
                                 cells=cells, events=events, kept_every=kept, density=grid)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


_replays: dict[tuple[str, str, int], Replay] = {}


def _chunk(db: str, run_id: str, epoch: int, steps: list[int], prev: int, cell_pixels: int,
           density_pixels: int) -> list[tuple[Any, ...]]:
    """(In a worker) the pieces of ``steps``: ``(step, t, state, cells, events,
    kept_every, grid or None)``, the grid where this worker's density changed."""
    key = (db, run_id, epoch)
    replay = _replays.get(key)
    if replay is None:
        replay = _replays[key] = Replay(Store(db), run_id, epoch, cell_pixels=cell_pixels,
                                        density_pixels=density_pixels)
    out: list[tuple[Any, ...]] = []
    seen: int | None = None
    for f in frames_at(replay, steps, prev):
        v = f.state.density_version
        own = f.density if v != seen else None
        seen = v
        out.append((f.step, f.t, f.state, f.cells, f.events, f.kept_every, own))
    return out
