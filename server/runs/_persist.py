"""What a live run stores, from its worker thread (one transaction per batch of steps):
step 0 of an epoch, each batch's metrics and trajectory, its events and status, the state
a restart shows. A full disk pauses the run instead of losing it: what could not be stored
waits in memory, in order, and is stored first when the run goes on (``flush_pending``).
Bound as :class:`LiveRun` methods (``_live.py``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._vocab import LIVE_STATUSES
from ..store import DiskFull, Json
from ._engine import StepRecord, traj_rows

if TYPE_CHECKING:
    from ._live import LiveRun

__all__ = ["commit", "disk_full", "event", "flush_events", "flush_pending", "set_status",
           "store_initial"]


def store_initial(run: LiveRun) -> None:
    """Step 0 of an epoch (a fork's step): stored before anyone can read it (a full
    database: kept for :meth:`flush_pending`, and DiskFull raised)."""
    obs, k = run.obs, int(run.state.k)
    batch = (run.epoch, [(k, obs.t, run.metrics)],
             [(k, obs.t, run.state.ids, traj_rows(run.state, obs))], float(obs.t), k,
             run.snapshot)
    try:
        if run._pending_steps:
            raise DiskFull("earlier steps are still waiting to be stored")
        run.store.append_steps(run.id, batch[0], batch[1], batch[2], t=batch[3],
                                steps=k, snapshot=batch[5])
    except DiskFull:
        run._pending_steps.append(batch)
        raise


def disk_full(run: LiveRun, exc: DiskFull) -> None:
    """A write found the database full: the run is ``paused`` (not failed), with an
    event naming the cause; what could not be stored waits in memory for
    :meth:`flush_pending` (a start, step, stop or reset stores it first)."""
    run._end_stepping()
    unstored = sum(len(p[1]) for p in run._pending_steps)
    run._pending_events.append(("store", "disk_full", {
        "cause": exc.cause, "unstored_steps": unstored,
        "detail": "paused: free disk space (or covcon db prune) and start the run again"},
        float(run.state.t), run.epoch, int(run.state.k)))
    run.status = "paused"
    run._publish(run.state_out.model_copy(
        update={"status": "paused", **run._pace_fields()}))
    try:  # (a small write may still fit: it says so at once)
        run._flush_events()
        run.store.update_run(run.id, status="paused")
    except DiskFull:
        pass


def flush_events(run: LiveRun) -> None:
    while run._pending_events:
        source, kind, body, t, epoch, step = run._pending_events[0]
        run.store.add_event(run.id, t, source, kind, body, epoch=epoch, step=step)
        run._pending_events.pop(0)


def flush_pending(run: LiveRun) -> None:
    """Store what a full disk held back (in order); :class:`DiskFull` (HTTP 507) when it
    still does not fit: the run stays paused."""
    while run._pending_steps:
        epoch, metrics, traj, t, steps, snapshot = run._pending_steps[0]
        run.store.append_steps(run.id, epoch, metrics, traj, t=t, steps=steps,
                                snapshot=snapshot)
        run._pending_steps.pop(0)
    run._flush_events()


def commit(run: LiveRun, batch: list[StepRecord]) -> None:
    """Store a batch of steps in one transaction, then publish the newest."""
    if not batch:
        return
    ids = run.state.ids
    metrics = [(st.k, st.t, st.metrics) for st in batch]  # NaN / inf stored as null
    traj = [(st.k, st.t, ids, st.rows) for st in batch if st.k % run.stride == 0]
    last = batch[-1]
    if last.k % run.stride != 0:  # the newest state is always stored: it gets published
        traj.append((last.k, last.t, ids, last.rows))
    out = run._snapshot(run.obs)  # stored before it is published: never ahead
    # the run's stored state (what a restart shows) follows the steps whenever the run
    # is not running on: it ended, it takes POST /step's steps, or a pause or stop came
    # while this batch's step was in flight (the state stored with the pause lacks it)
    keep = last.done or run.status != "running"
    snapshot = Json(out.model_dump_json()) if keep else None
    try:
        if run._pending_steps:  # (what a full disk held back goes first)
            raise DiskFull("earlier steps are still waiting to be stored")
        run.store.append_steps(run.id, run.epoch, metrics, traj, t=out.t,
                                steps=out.step, snapshot=snapshot)
    except DiskFull:  # kept in memory, in order, for flush_pending; the run pauses
        run._pending_steps.append((run.epoch, metrics, traj, out.t, out.step, snapshot))
        raise
    run._publish(out)
    if last.done and run.status in LIVE_STATUSES:
        run._set_status("finished")


def set_status(run: LiveRun, status: str) -> None:
    """The run's new status, stored before anyone sees it (a status the server showed
    survives a kill of the server)."""
    out = run.state_out.model_copy(update={"status": status, **run._pace_fields(status)})
    run.store.update_run(run.id, status=status, snapshot=Json(out.model_dump_json()))
    run.status = status
    run._publish(out)


def event(run: LiveRun, source: str, kind: str, body: dict, t: float | None = None,
           step: int | None = None) -> None:
    """Record an event at the engine's step now (``t``, ``step``: another instant's),
    with the epoch: a replay re-applies an edit at that step."""
    run.store.add_event(run.id, run.state.t if t is None else t, source, kind, body,
                         epoch=run.epoch, step=int(run.state.k) if step is None else step)
