"""The server's own vocabularies, each declared once: a ``Literal`` and the tuple of its
values, like the engine's (``sim.MODEL_NAMES``, ``sim.PARTITION_KINDS``, ...), which the
server uses as they are.

Light on purpose (no pydantic, no zenoh): the store and the CLI's parser import it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, get_args

if TYPE_CHECKING:
    from covcon.sim import ModelName

__all__ = ["AGENT_MODELS", "ENDED_STATUSES", "LAW_LABELS", "LIVE_STATUSES", "MAX_SPEED",
           "RUN_STATUSES", "SPEED_CHOICES", "EndedStatus", "LiveStatus", "RunStatus"]

#: a run that still has its engine: it can be started, paused, stepped and edited
LiveStatus = Literal["created", "running", "paused"]
LIVE_STATUSES: tuple[LiveStatus, ...] = get_args(LiveStatus)
#: a run that ended: finished (t_final / stop threshold), stopped by the operator, or
#: interrupted (the server died while it was live), or failed (its engine raised, crashed,
#: ran out of memory or hung past the watchdog)
EndedStatus = Literal["finished", "stopped", "interrupted", "failed"]
ENDED_STATUSES: tuple[EndedStatus, ...] = get_args(EndedStatus)
#: a run's status (REST, WebSocket, Zenoh, the store's ``runs.status`` column)
RunStatus = Literal[LiveStatus, EndedStatus]
RUN_STATUSES: tuple[RunStatus, ...] = get_args(RunStatus)

#: the vehicle models ``covcon agent`` / ``covcon swarm`` offer (``--model``): a subset of
#: ``sim.MODEL_NAMES``, in its order (the Qball-X4 and the feedback-linearised UGV are not
#: offered)
AGENT_MODELS: tuple[ModelName, ...] = ("single", "double", "unicycle", "quadrotor")

#: the fastest pace a run can be asked for, simulated s per wall s (or "max": no pacing)
MAX_SPEED = 1000.0
#: the paces the console offers (any other in (0, MAX_SPEED] is accepted too)
SPEED_CHOICES: tuple[float | Literal["max"], ...] = (0.5, 1.0, 2.0, 5.0, 10.0, 100.0, 1000.0,
                                                      "max")

#: the coverage laws for people (``sim.LAW_KINDS``, docs/model.md A11)
LAW_LABELS: dict[str, str] = {
    "source": "the source's laws, proportional to the cell mass [3.11, 4.5, 6.8]",
    "normalised": "centroid-proportional (Cortes et al. 2004): the team follows moved peaks",
}
