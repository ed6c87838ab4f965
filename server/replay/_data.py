"""What a replay reads from the store: the run (scenario, seed, parent), its epochs' edits
(a fork's parent's too, up to the fork), the stored steps and the stored poses of external
agents. Read through the store's read-only connections (``Store._read_rows``), never its
writer's lock."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from covcon import sim

from ..runs._edits import EDIT_KINDS
from ..store import Store
from ..store._store import TRAJ_FIELDS
from ._resim import Edit, PoseFeed

__all__ = ["ReplayError", "RunInfo", "UnknownRun", "UnknownStep", "edits_of", "events_of",
           "pose_feed", "run_info", "stored_steps"]


class ReplayError(LookupError):
    """A replay cannot be made (the route's 404)."""


class UnknownRun(ReplayError):
    """No such run (or no such epoch of it)."""


class UnknownStep(ReplayError):
    """The epoch has no such stored step."""


@dataclass(frozen=True)
class RunInfo:
    """A stored run as a replay needs it."""

    id: str
    scenario: sim.Scenario
    seed: int
    epoch: int  #: the run's current (newest) epoch
    status: str
    speed: str
    parent: str | None
    parent_epoch: int | None
    parent_step: int | None


def run_info(store: Store, run_id: str) -> RunInfo:
    rows = store._read_rows("SELECT scenario, seed, epoch, status, speed, parent, "
                            "parent_epoch, parent_step FROM runs WHERE id = ?", (run_id,))
    if not rows:
        raise UnknownRun(f"unknown run {run_id!r}")
    r = rows[0]
    return RunInfo(id=run_id, scenario=sim.Scenario.model_validate(json.loads(r["scenario"])),
                   seed=int(r["seed"]), epoch=int(r["epoch"]), status=r["status"],
                   speed=r["speed"], parent=r["parent"], parent_epoch=r["parent_epoch"],
                   parent_step=r["parent_step"])


def _events(store: Store, run_id: str) -> list[dict[str, Any]]:
    """Every event of the run with its epoch and step (inferred for rows of a file older
    than schema 2: the epoch from the resets before it, the step from t and dt)."""
    rows = store._read_rows("SELECT seq, wall, t, source, kind, body, epoch, step FROM events "
                            "WHERE run_id = ? ORDER BY seq", (run_id,))
    epoch = 0
    dt: float | None = None
    for r in rows:
        r["body"] = json.loads(r["body"])
        if r["kind"] == "reset" and r["epoch"] is None:
            epoch = int(r["body"].get("epoch", epoch + 1))
        if r["epoch"] is None:
            r["epoch"] = epoch
        else:
            epoch = int(r["epoch"])
        if r["step"] is None:
            if dt is None:
                dt = run_info(store, run_id).scenario.dt
            r["step"] = int(round(float(r["t"]) / dt))
    return rows


def events_of(store: Store, run_id: str, epoch: int) -> list[dict[str, Any]]:
    """The epoch's events (``EventOut`` fields), in order."""
    return [r for r in _events(store, run_id) if r["epoch"] == epoch]


def edits_of(store: Store, info: RunInfo, epoch: int, upto: int | None = None) -> list[Edit]:
    """The edits of the params in force in ``epoch`` of the run, with step <= ``upto``
    (None: all): a fork's first epoch starts with its parent's edits up to the fork."""
    out: list[Edit] = []
    if info.parent is not None and epoch == 0 and info.parent_step is not None:
        parent = run_info(store, info.parent)
        pe = parent.epoch if info.parent_epoch is None else info.parent_epoch
        out += edits_of(store, parent, pe, info.parent_step if upto is None
                        else min(upto, info.parent_step))
        base = len(out)
    else:
        base = 0
    for r in _events(store, info.id):
        if (r["epoch"] == epoch and r["kind"] in EDIT_KINDS
                and (upto is None or r["step"] <= upto)):
            out.append(Edit(step=int(r["step"]), seq=base + int(r["seq"]), kind=r["kind"],
                            body=r["body"], t=float(r["t"])))
    return out


def stored_steps(store: Store, run_id: str, epoch: int) -> tuple[int, int, np.ndarray]:
    """``(first, last, kept)``: the epoch's first and last stored step (metrics, every
    step) and the steps whose trajectory was kept; UnknownRun when the epoch has none."""
    rows = store._read_rows("SELECT MIN(step) AS lo, MAX(step) AS hi FROM metrics WHERE "
                            "run_id = ? AND epoch = ?", (run_id, epoch))
    if not rows or rows[0]["hi"] is None:
        raise UnknownRun(f"run {run_id!r} has no stored epoch {epoch}")
    kept = store._read_rows("SELECT step FROM trajectory WHERE run_id = ? AND epoch = ? "
                            "ORDER BY step", (run_id, epoch))
    return (int(rows[0]["lo"]), int(rows[0]["hi"]),
            np.array([r["step"] for r in kept], dtype=np.int64))


def _feed_rows(store: Store, run_id: str, epoch: int, lo: int, hi: int | None
               ) -> tuple[list[int], list[list[str]], list[np.ndarray]]:
    rows = store._read_rows("SELECT step, ids, data FROM trajectory WHERE run_id = ? AND "
                            "epoch = ? AND step >= ? AND step <= ? ORDER BY step",
                            (run_id, epoch, lo, 2**62 if hi is None else hi))
    steps, ids, arrs = [], [], []
    for r in rows:
        i = json.loads(r["ids"])
        steps.append(int(r["step"]))
        ids.append(i)
        arrs.append(np.frombuffer(r["data"], dtype=np.float32).reshape(len(i),
                                                                       len(TRAJ_FIELDS)))
    return steps, ids, arrs


def _may_be_external(info: RunInfo, edits: list[Edit]) -> bool:
    if any(a.source == "external" or getattr(a, "ros2", None) is not None
           for a in info.scenario.agents):
        return True
    return any(e.kind == "agent" and (e.body.get("source") == "external"
                                      or e.body.get("ros2") is not None) for e in edits)


def pose_feed(store: Store, info: RunInfo, epoch: int, edits: list[Edit]) -> PoseFeed | None:
    """The stored poses that feed the external agents' steps (a fork's parent's up to the
    fork); None when no agent of the epoch is ever external."""
    if not _may_be_external(info, edits):
        return None
    steps: list[int] = []
    ids: list[list[str]] = []
    arrs: list[np.ndarray] = []
    lo = 0
    if info.parent is not None and epoch == 0 and info.parent_step is not None:
        parent = run_info(store, info.parent)
        pe = parent.epoch if info.parent_epoch is None else info.parent_epoch
        steps, ids, arrs = _feed_rows(store, parent.id, pe, 0, info.parent_step)
        lo = info.parent_step + 1
    s, i, a = _feed_rows(store, info.id, epoch, lo, None)
    return PoseFeed(np.array(steps + s, dtype=np.int64), ids + i, arrs + a)
