"""Fork (``POST /runs/{id}/fork``): a new paused run whose engine re-simulates its parent's
epoch to a stored step (in the new run's own engine process) with every edit in force
there, so that a fork with no change reproduces the parent's later steps bit for bit."""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING

from ..runs._engine import Engine, EngineView
from ..store import Store
from ._data import UnknownStep, edits_of, pose_feed, run_info, stored_steps
from ._resim import Edit, PoseFeed

if TYPE_CHECKING:
    from ..runs import LiveRun, RunManager

__all__ = ["FORK_CHUNK_S", "fork_plan", "fork_run"]

FORK_CHUNK_S = 2.0  #: s of re-simulation per engine request (under the engine's watchdog)


def fork_plan(store: Store, run_id: str, step: int, epoch: int | None = None
              ) -> tuple[int, list[Edit], PoseFeed | None]:
    """``(epoch, edits, poses)`` that re-simulate run ``run_id`` to ``step``: the edits
    applied up to that step (at it included), the stored poses of its external agents.
    UnknownRun / UnknownStep (LookupErrors) for what the store does not hold."""
    info = run_info(store, run_id)
    e = info.epoch if epoch is None else int(epoch)
    _, last, _ = stored_steps(store, run_id, e)
    if not 0 <= step <= last:
        raise UnknownStep(f"run {run_id!r} epoch {e} has steps 0 to {last}; no step {step}")
    edits = edits_of(store, info, e, upto=step)
    return e, edits, pose_feed(store, info, e, edits)


def _reach(engine: Engine, edits: list[Edit], poses: PoseFeed | None, step: int) -> None:
    """Take a fork's new engine to ``step`` (a request per ``FORK_CHUNK_S``); an engine
    that fails on the way is ended, and the error raised."""
    try:
        while True:
            out = engine.call("replay", edits, poses, step, FORK_CHUNK_S)
            if isinstance(out, EngineView):
                return
    except BaseException:
        engine.close()
        raise


def fork_run(runs: RunManager, run_id: str, step: int, epoch: int | None = None,
             max_live: int | None = None) -> LiveRun:
    """Fork run ``run_id`` (live or ended, or known only from the store) at stored step
    ``step`` of ``epoch`` (None: its newest): a new paused run with the parent's scenario,
    seed and speed, linked to it (``parent``, ``parent_epoch``, ``parent_step``).
    Blocking (the re-simulation's time): call it off the event loop."""
    store = runs.store
    info = run_info(store, run_id)
    e, edits, poses = fork_plan(store, run_id, step, epoch)
    row = store.run(run_id)
    assert row is not None
    return runs.create(info.scenario, seed=info.seed, fleet=None,
                       speed=row["speed"] if row["speed"] == "max" else float(row["speed"]),
                       preset=row.get("preset"), scenario_id=row.get("scenario_id"),
                       max_live=max_live,
                       parent={"parent": run_id, "parent_epoch": e, "parent_step": step},
                       fork=partial(_reach, edits=edits, poses=poses, step=step))
