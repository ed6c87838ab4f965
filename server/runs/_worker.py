"""A live run's worker thread (bound as :class:`LiveRun` methods, ``_live.py``): commands
first, then a batch of steps from the engine process, stored and published, whatever the
pace; a run that ends (finished, stopped, failed) ends its engine process."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from .._vocab import LIVE_STATUSES
from ..store import DiskFull
from ._engine import EngineDied, StepRecord

if TYPE_CHECKING:
    from ._live import LiveRun

__all__ = ["CHUNK_S", "IDLE_REFRESH_S", "POLL_S", "batch", "commit_batch", "end", "fail",
           "loop", "restart_worker", "run_loop", "serve", "store_unstored"]

CHUNK_S = 0.02  #: s of engine work between two looks at the command queue
IDLE_REFRESH_S = 0.5  #: s between two looks at the vehicles of a run that is not stepping
POLL_S = 0.005  #: s between two looks at the engine's process while it computes


def loop(run: LiveRun) -> None:
    try:
        while not run._closing and run.status in LIVE_STATUSES:
            try:
                run._run_loop()
            except DiskFull as exc:  # the run pauses; nothing stored is lost
                run._disk_full(exc)
            except Exception as exc:  # an engine failure ends this run, not the server
                run._fail(exc)
    finally:
        run._end()


def fail(run: LiveRun, exc: Exception) -> None:
    """The engine raised, died or hung past the watchdog: the run is ``failed``, with
    an event that says why (what was stored so far stays)."""
    run._end_stepping()
    if isinstance(exc, EngineDied):
        kind, body = "died", {"cause": exc.cause}
    else:
        kind, body = "error", {"error": f"{type(exc).__name__}: {exc}"}
    try:
        run._event("engine", kind, body)
        run._set_status("failed")
    except Exception:  # the store itself failed: fail in memory, the bridge holds
        run.status = "failed"
        run._publish(run.state_out.model_copy(update={"status": "failed"}))


def end(run: LiveRun) -> None:
    """The worker leaves: later commands run on their caller's thread, queued ones now;
    the engine process ends (the last observation stays for drawing)."""
    with run.commands.ending():
        run._serve()
        run._end_stepping()
        engine, run.engine = run.engine, None
        if engine is not None:
            engine.close()


def restart_worker(run: LiveRun) -> None:
    """After a reset of an ended run: a new worker for the new epoch."""
    if not run.commands.ended or run._closing:
        return
    run.thread = run._new_thread()
    run.commands.reopen()
    run.thread.start()


def run_loop(run: LiveRun) -> None:
    while not run._closing and run.status in LIVE_STATUSES:
        run._serve()  # commands first, whatever the pace
        if run._closing or run.status not in LIVE_STATUSES:
            return
        run._engine().check()  # (a paused run's engine may die too)
        if run.status == "running":
            if run.speed != "max" and time.monotonic() < run.pace.next_tick:
                run._serve(until=run.pace.next_tick)
                continue
            commit_batch(run, run._batch(paced=run.speed != "max"))
        elif run._stepping is not None:
            run._step_chunk()
        else:
            run._serve(until=time.monotonic() + IDLE_REFRESH_S)
            run._refresh_idle()


def batch(run: LiveRun, paced: bool, limit: int | None = None) -> list[StepRecord]:
    """Steps for at most ``CHUNK_S`` of engine work (at least one step; paced: only the
    steps due by now; at most ``limit``), ending early at t_final or when a command is
    queued. Commands are served while the engine computes; one that needs the engine
    takes the batch's reply first (:meth:`Engine.call`)."""
    period = run.params.dt / float(run.speed) if paced else 0.0
    if paced:  # the steps due by now
        due = 1 + int(max(0.0, time.monotonic() - run.pace.next_tick) / period)
        limit = due if limit is None else min(limit, due)
    store_unstored(run)  # (never behind a newer batch)
    hook = run.tick_hook
    if hook is not None:
        hook(run)  # the newest external poses, for these steps
    engine = run._engine()
    engine.interrupt.clear()
    if not run.commands.empty():
        engine.interrupt.set()
    engine.send("batch", run._inputs(), limit or 1 << 30, CHUNK_S)
    while not engine.ready(POLL_S):
        run._serve(quick_only=True)  # (the operator's pause or stop answered at once)
        if run._closing:
            break
    steps, _ = engine.take()
    run._adopt(engine.view)
    for st in steps:
        for label, t in st.events:
            try:
                run._event("schedule", "scheduled", {"label": label, "t": t}, t=st.t,
                            step=st.k - 1)
            except DiskFull:  # (the batch's commit pauses the run)
                run._pending_events.append(("schedule", "scheduled",
                                             {"label": label, "t": t}, st.t, run.epoch,
                                             st.k - 1))
    run.last_step_mono = time.monotonic()
    run.pace.next_tick += period * len(steps)
    if paced:
        run.pace.no_burst(time.monotonic())
    return steps


def serve(run: LiveRun, until: float | None = None, quick_only: bool = False) -> None:
    run.commands.serve(until, stop=lambda: run._closing, quick_only=quick_only)


def commit_batch(run: LiveRun, steps: list[StepRecord]) -> None:
    """Store and publish a batch of steps. An edit queued while the engine computed it (it
    ended the batch) goes first: the batch is stored while the engine computes the edit's
    observation (:func:`store_unstored`, from ``LiveRun._ask``), not before it is sent."""
    if (not steps or steps[-1].done or run.status != "running"
            or not run.commands.head_needs_engine()):
        run._commit(steps)
        return
    run._unstored = steps
    try:
        run.commands.serve(once=True)
    finally:
        store_unstored(run)  # (unless the command's engine request stored it)
    full, run._unstored_full = run._unstored_full, None
    if full is not None:
        raise full


def store_unstored(run: LiveRun, defer_full: bool = False) -> None:
    """Store the batch that waits for a command's engine request (``defer_full``: a full
    disk is raised once the command is done, by :func:`commit_batch`: the command's
    caller gets its own outcome, the run pauses)."""
    steps, run._unstored = run._unstored, None
    if steps:
        try:
            run._commit(steps)
        except DiskFull as exc:
            if not defer_full:
                raise
            run._unstored_full = exc
