"""An export's scene frames from the stored poses, computed by worker processes.

A frame from the stored poses costs one partition and one tracing of the cells (about 13 ms
of one core with its scene built and encoded, for the demo's ten MW cells on a 512^2
raster; a frame whose team stands where it stood the frame before reuses both,
``sim.StepCache``). The frames do not depend on each other (``_stored.py``), so each of
``W`` workers takes every ``W``-th of the frames and sends each through its own pipe as it
is made; the parent takes them in turn, so it starts at once. A worker's frames queue in
its process (up to ``AHEAD`` of them) for a thread that sends them, so a worker ahead of
the others goes on computing instead of waiting for the parent. A worker sends what a
scene needs (:class:`ScenePiece`), not the observation (a raster's labels are a megabyte a
frame), and for an export the scene itself, encoded (``foxglove.SceneUpdate`` protobuf:
building and encoding it was a third of a frame's time, in the one parent).

The density's version is the parent's: each piece carries its grid where its worker's
density changed since that worker's previous piece (and in its first), and the parent
counts a new version whenever the grid in force differs from the previous piece's.
"""

from __future__ import annotations

import hashlib
import queue
import threading
from collections.abc import Iterator, Sequence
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
AHEAD = 32  #: frames a worker may have made that the parent has not taken yet


@dataclass(frozen=True, eq=False)
class ScenePiece:
    """What a scene frame is drawn from (the fields of ``ReplayFrame`` that the export's
    writer reads): step, t (s), epoch, the wire state, per agent its cell's outer ring
    ``(K, 2)`` m, the events since the previous frame, the trajectory's stride there, the
    density grid (the newest one: a piece shares its predecessor's) and, for an export,
    the scene's ``foxglove.SceneUpdate`` encoded (``export.scene_update``)."""

    step: int
    t: float
    epoch: int
    state: S.StateOut
    cells: list[np.ndarray]
    events: list[S.EventOut]
    kept_every: int
    density: Grid | None = field(default=None, repr=False)
    maps: Grid | None = None
    scene: bytes | None = field(default=None, repr=False)


def parallel_frames(replay: Replay, steps: Sequence[int], stamp0_ns: int | None = None
                    ) -> Iterator[ScenePiece] | None:
    """The frames of ``steps`` from worker processes (``stamp0_ns``: with their scenes
    encoded, stamped ``stamp0_ns`` + run time); None where one process serves better (few
    frames, one core, a database in memory)."""
    db = str(replay.store.path)
    workers = min(sim.usable_cores(), MAX_WORKERS, len(steps) // (MIN_FRAMES // 2) or 1)
    if db == ":memory:" or len(steps) < MIN_FRAMES or workers < 2:
        return None
    return _pieces(replay, db, list(steps), workers, stamp0_ns)


def _pieces(replay: Replay, db: str, steps: list[int], workers: int,
            stamp0_ns: int | None) -> Iterator[ScenePiece]:
    from ..runs._engine import _context

    ctx = _context()
    procs, conns = [], []
    for w in range(workers):
        recv, send = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_worker, name="covcon-scene", daemon=True,
                        args=(send, db, replay.run_id, replay.epoch, steps, w, workers,
                              replay.cell_pixels, replay.density_pixels, stamp0_ns))
        p.start()
        send.close()
        procs.append(p)
        conns.append(recv)
    try:
        version, mark = -1, b""
        held: list[Grid | None] = [None] * workers
        for i in range(len(steps)):
            w = i % workers
            try:
                msg = conns[w].recv()
            except EOFError:
                raise RuntimeError(f"scene worker {w} ended early (exit code "
                                   f"{procs[w].exitcode})") from None
            if isinstance(msg, BaseException):
                raise msg
            step, t, state, cells, events, kept, own, scene = msg
            if own is not None:
                held[w] = own
            grid = held[w]
            if grid is not None:
                m = hashlib.blake2b(grid[0].tobytes() + repr(grid[1]).encode()).digest()
                if m != mark:
                    version, mark = version + 1, m
            state = state.model_copy(update={"density_version": max(version, 0)})
            yield ScenePiece(step=step, t=t, epoch=replay.epoch, state=state, cells=cells,
                             events=events, kept_every=kept, density=grid, scene=scene)
    finally:
        for c in conns:
            c.close()
        for p in procs:
            p.join(timeout=2.0)
            if p.is_alive():
                p.kill()
                p.join()


def _worker(conn: Any, db: str, run_id: str, epoch: int, steps: list[int], w: int,
            workers: int, cell_pixels: int, density_pixels: int,
            stamp0_ns: int | None) -> None:
    """(A worker process) the pieces of ``steps[w::workers]``, each queued for the sending
    thread as it is made: ``(step, t, state, cells, events, kept_every, grid or None, scene
    or None)``, the grid where this worker's density changed, the scene encoded when
    ``stamp0_ns`` is given; an exception is sent as it is."""
    sim.init_worker(1)
    out: queue.Queue[Any] = queue.Queue(AHEAD)
    gone = threading.Event()  # the parent stopped reading
    sender = threading.Thread(target=_send, args=(conn, out, gone), daemon=True)
    sender.start()

    def put(msg: Any) -> bool:
        while not gone.is_set():
            try:
                out.put(msg, timeout=0.5)
                return True
            except queue.Full:
                pass
        return False

    try:
        if stamp0_ns is not None:
            from ..export._scene import scene_update
        replay = Replay(Store(db), run_id, epoch, cell_pixels=cell_pixels,
                        density_pixels=density_pixels)
        mine = steps[w::workers]
        before = {k: (steps[i - 1] if i else -1) for i, k in enumerate(steps)}
        seen: int | None = None
        for f in frames_at(replay, mine, events_after=before):
            v = f.state.density_version
            own = f.density if v != seen else None
            seen = v
            scene = None if stamp0_ns is None else scene_update(
                f, stamp0_ns + round(f.t * 1e9))[0].encode()
            if not put((f.step, f.t, f.state, f.cells, f.events, f.kept_every, own, scene)):
                return
    except BaseException as exc:  # (the parent raises it)
        put(exc)
    finally:
        put(None)
        sender.join()
        conn.close()


def _send(conn: Any, out: queue.Queue[Any], gone: threading.Event) -> None:
    """(A worker's thread) send what the worker queued, in order, until None."""
    while (msg := out.get()) is not None:
        try:
            conn.send(msg)
        except (BrokenPipeError, EOFError, OSError):  # the parent stopped reading: done
            gone.set()
            return
