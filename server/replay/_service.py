"""The server's frame service (``GET /runs/{id}/frame``): replays in a worker process of
their own, so the event loop never waits for engine work and a run's commands never wait
behind a replay (issue 29's rule). The worker keeps the newest few :class:`Replay` s (their
checkpoints make scrubbing cheap) and answers each request with the frame's JSON.

A ``:memory:`` store cannot be opened from another process: its replays run on one worker
thread of the server instead.
"""

from __future__ import annotations

import asyncio
import json
import pickle
import threading
from collections import OrderedDict
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import numpy as np

from .._grids import grid_json
from ..store import Store
from ._data import ReplayError, UnknownRun
from ._replay import CELL_PIXELS, Replay, ReplayFrame

__all__ = ["KEEP_REPLAYS", "FrameMeta", "ReplayService", "frame_json", "serve_frame_pickled"]

KEEP_REPLAYS = 4  #: replays (run, epoch) a worker keeps, newest used first
KEEP_FRAMES = 256  #: frames' JSON a worker keeps (scrubbing back over a stretch is free)

_store: Store | None = None
_replays: OrderedDict[tuple[str, int], tuple[tuple[Any, ...], Replay]] = OrderedDict()
_frames: OrderedDict[tuple[Any, ...], bytes] = OrderedDict()
_lock = threading.Lock()


def _init(db: str) -> None:
    global _store
    _store = Store(db)


def frame_json(f: ReplayFrame, density: bool = False, maps: bool = False,
               cell_pixels: int = CELL_PIXELS) -> dict[str, Any]:
    """A frame as ``GET /frame`` sends it: the state's fields, ``epoch``, ``kept_every``,
    ``events``, ``cells`` (``kind``, ``agents``, ``boundaries``: the rings as ``GET /cells``
    draws them) and, when asked, ``density`` and ``maps`` (as ``GET /density`` and ``GET
    /maps``, without their version)."""
    out = f.state.model_dump(mode="json")
    rings = None
    if f.boundaries is not None:
        xy = np.asarray(out["field"]["polygon"], dtype=float)
        span = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1])))
        b = f.boundaries.simplified(0.25 * span / cell_pixels)
        rings = [{"agent": f.cell_agents[o] if o >= 0 else None, "points": r.tolist()}
                 for r, o in zip(b.rings, b.owner.tolist(), strict=True)]
    out.update(epoch=f.epoch, kept_every=f.kept_every,
               events=[e.model_dump(mode="json") for e in f.events],
               cells={"kind": f.state.partition.kind, "agents": f.cell_agents,
                      "boundaries": rings})
    if density:
        out["density"] = None if f.density is None else grid_json(*f.density, 12)
    if maps:
        out["maps"] = None if f.maps is None else grid_json(*f.maps, 9)
    return out


def _stamp(store: Store, run_id: str, epoch: int) -> tuple[Any, ...]:
    """What changes when a live run stores more (steps, events)."""
    m = store._read_rows("SELECT MAX(step) AS k FROM metrics WHERE run_id = ? AND epoch = ?",
                         (run_id, epoch))
    e = store._read_rows("SELECT MAX(seq) AS s FROM events WHERE run_id = ?", (run_id,))
    return (m[0]["k"], e[0]["s"])


def _epoch_stamp(st: Store, run_id: str, epoch: int | None) -> tuple[int, tuple[Any, ...]]:
    """The epoch asked (None: the run's newest; UnknownRun) and what it has stored."""
    if epoch is None:
        epoch = st.run_epoch(run_id)
        if epoch is None:
            raise UnknownRun(f"unknown run {run_id!r}")
    return epoch, _stamp(st, run_id, epoch)


def _replay(st: Store, run_id: str, epoch: int, stamp: tuple[Any, ...]) -> Replay:
    """The kept replay of that epoch (refreshed if the run stored more since), else a new
    one; the newest ``KEEP_REPLAYS`` are kept (under ``_lock``)."""
    key = (run_id, epoch)
    held = _replays.pop(key, None)
    if held is None:
        rp = Replay(st, run_id, epoch)
    else:
        rp = held[1]
        if held[0] != stamp:
            rp.refresh()
    _replays[key] = (stamp, rp)
    while len(_replays) > KEEP_REPLAYS:
        _replays.popitem(last=False)
    return rp


def serve_frame(run_id: str, epoch: int | None, step: int, density: bool, maps: bool,
                store: Store | None = None) -> tuple[int, bytes]:
    """``(status, JSON)`` of one frame (in the worker)."""
    st = store or _store
    assert st is not None
    try:
        with _lock:
            epoch, stamp = _epoch_stamp(st, run_id, epoch)
            done = ((run_id, epoch), stamp, step, density, maps)
            if done in _frames:
                _frames.move_to_end(done)
                return 200, _frames[done]
            rp = _replay(st, run_id, epoch, stamp)
            text = json.dumps(frame_json(rp.frame(step), density, maps),
                              separators=(",", ":")).encode()
            _frames[done] = text  # (a new stamp: the old frames age out unasked)
            while len(_frames) > KEEP_FRAMES:
                _frames.popitem(last=False)
        return 200, text
    except ReplayError as exc:
        return 404, json.dumps({"detail": str(exc)}).encode()
    except Exception as exc:  # noqa: BLE001 - a replay that fails is the client's 409
        return 409, json.dumps({"detail": f"the run cannot be replayed: "
                                          f"{type(exc).__name__}: {exc}"}).encode()


class ReplayService:
    """Frames for the routes, computed off the event loop (a worker process, started on
    the first request; a worker thread for a ``:memory:`` store)."""

    def __init__(self, db: str, store: Store) -> None:
        self.db = str(db) if str(db) == ":memory:" else str(Path(db).resolve())
        self.store = store
        self._pool: Executor | None = None
        self._lock = threading.Lock()

    def _executor(self) -> Executor:
        with self._lock:
            if self._pool is None:
                if self.db == ":memory:":
                    self._pool = ThreadPoolExecutor(1, thread_name_prefix="covcon-replay")
                else:
                    from ..runs._engine import _context

                    self._pool = ProcessPoolExecutor(1, mp_context=_context(), initializer=_init,
                                                     initargs=(self.db,))
            return self._pool

    async def frame(self, run_id: str, epoch: int | None, step: int, density: bool = False,
                    maps: bool = False) -> tuple[int, bytes]:
        pool = self._executor()
        store = self.store if isinstance(pool, ThreadPoolExecutor) else None
        try:
            return await asyncio.wrap_future(pool.submit(serve_frame, run_id, epoch, step,
                                                         density, maps, store))
        except BrokenProcessPool:  # the worker died (killed, out of memory): a new one next
            with self._lock:
                if self._pool is pool:
                    self._pool = None
            return 503, b'{"detail":"the replay worker died; ask again"}'

    # --- the 3D view's frames (issue 30: the view follows the console's replay) ----------
    async def frame_pickled(self, run_id: str, epoch: int | None, step: int | None
                            ) -> tuple[int, FrameMeta | None, bytes]:
        """The frame as :func:`serve_frame_pickled` answers it (the 3D view's path: the worker
        computes and pickles it, the view's thread unpickles and draws it); 503 when the
        worker died, as :meth:`frame`."""
        pool = self._executor()
        store = self.store if isinstance(pool, ThreadPoolExecutor) else None
        try:
            return await asyncio.wrap_future(pool.submit(serve_frame_pickled, run_id, epoch,
                                                         step, store))
        except BrokenProcessPool:
            with self._lock:
                if self._pool is pool:
                    self._pool = None
            return 503, None, b'{"detail":"the replay worker died; ask again"}'

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)


# --- the 3D view's frames (issue 30: the view follows the console's replay) ----------------
FrameMeta = tuple[int, int, float]  #: a frame's (epoch, step, t)


def serve_frame_pickled(run_id: str, epoch: int | None, step: int | None,
                        store: Store | None = None) -> tuple[int, FrameMeta | None, bytes]:
    """``(200, (epoch, step, t), pickled ReplayFrame)`` of one frame (``step`` None: the
    epoch's last stored step), or ``(status, None,
    JSON detail)`` as :func:`serve_frame` answers an error (in the worker; the same
    replays, so the view's frame after the console's of the same step costs a
    re-observation, no re-simulation)."""
    st = store or _store
    assert st is not None
    try:
        with _lock:
            epoch, stamp = _epoch_stamp(st, run_id, epoch)
            rp = _replay(st, run_id, epoch, stamp)
            frame = rp.frame(rp.last if step is None else step)
        meta = (frame.epoch, frame.step, frame.t)
        return 200, meta, pickle.dumps(frame, protocol=pickle.HIGHEST_PROTOCOL)
    except ReplayError as exc:
        return 404, None, json.dumps({"detail": str(exc)}).encode()
    except Exception as exc:  # noqa: BLE001 - as serve_frame
        return 409, None, json.dumps({"detail": f"the run cannot be replayed: "
                                          f"{type(exc).__name__}: {exc}"}).encode()

