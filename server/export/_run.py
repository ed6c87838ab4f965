"""What an export needs to know of one stored run epoch: the fleet, the run's time step,
the wall clock the epoch started at, its events and the map frame in force over time.

Events carry no epoch column: an epoch's events are those from the ``reset`` event that
began it (``body.epoch``) up to the next reset (epoch 0: from the first event).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Any

from covcon import sim

from ..store import Store

__all__ = ["ExportError", "RunEpoch", "run_epoch"]


class ExportError(ValueError):
    """The run or epoch asked for does not exist (the CLI's one-line error, REST's 404)."""


@dataclass(frozen=True)
class RunEpoch:
    """One stored epoch of a run, as the export reads it."""

    run_id: str
    epoch: int
    fleet: str
    dt: float
    scenario: dict[str, Any]
    #: ns since the Unix epoch of run time 0: stamps are ``wall0_ns + t * 1e9``, so the files
    #: of one session (several runs, a ROS bag of the same flight) line up
    wall0_ns: int
    events: list[dict[str, Any]]
    #: the map frame in force from each run time on (the scenario's, then each ``frame`` edit)
    frames: list[tuple[float, sim.FrameSpec]] = field(default_factory=list)

    def stamp(self, t: float) -> int:
        """ns since the Unix epoch of run time ``t`` s."""
        return self.wall0_ns + round(t * 1e9)

    def frame_at(self, t: float) -> sim.FrameSpec:
        """The map frame in force at run time ``t``."""
        i = bisect.bisect_right([ft for ft, _ in self.frames], t) - 1
        return self.frames[max(i, 0)][1]


def _epoch_events(events: list[dict[str, Any]], epoch: int) -> list[dict[str, Any]]:
    start, end = (0 if epoch == 0 else None), None
    for i, ev in enumerate(events):
        if ev["kind"] == "reset":
            e = ev["body"].get("epoch")
            if e == epoch:
                start = i
            elif isinstance(e, int) and e == epoch + 1:
                end = i
                break
    return [] if start is None else events[start:end]


def run_epoch(store: Store, run_id: str, epoch: int | None = None) -> RunEpoch:
    """The export's view of ``run_id``'s ``epoch`` (default: the run's current one);
    :class:`ExportError` naming what exists for an unknown run or epoch."""
    row = store.run(run_id)
    if row is None:
        known = ", ".join(r["id"] for r in store.runs()[-5:]) or "none"
        raise ExportError(f"unknown run {run_id!r} (newest runs: {known})")
    current = int(row["epoch"])
    if epoch is None:
        epoch = current
    if not 0 <= epoch <= current:
        raise ExportError(f"run {run_id!r} has no epoch {epoch}: its epochs are 0.."
                          f"{current}")
    scenario = row["scenario"]
    sc = sim.parse_scenario(scenario)
    events = _epoch_events(store.events(run_id), epoch)
    began = next((ev for ev in events if ev["kind"] in ("start", "step")), None)
    if began is None and events:
        began = events[0]
    wall0 = (began["wall"] - began["t"]) if began is not None else float(row["created"])
    frames: list[tuple[float, sim.FrameSpec]] = [(float("-inf"), sc.frame)]
    for ev in events:
        if ev["kind"] == "frame":
            try:
                frames.append((float(ev["t"]), sim.FrameSpec.model_validate(ev["body"])))
            except ValueError:
                continue
    return RunEpoch(run_id=run_id, epoch=epoch, fleet=str(row["fleet"]), dt=float(sc.dt),
                    scenario=scenario, wall0_ns=round(wall0 * 1e9), events=events,
                    frames=frames)
