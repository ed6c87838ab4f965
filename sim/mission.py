"""Chapter 6 missions, step by step: search vehicles update probability maps, the maps are
pushed to the service vehicles, and those cover with the maps' priority (law [6.8]).

:func:`build_mission` builds a mission from a scenario with a ``search`` section;
:func:`mission_step` is one pure step (search, push, cover); :func:`engine_params` and
:func:`mission_metrics` give what the engine steps with and :data:`MISSION_METRICS`;
:func:`comm_ranges` the service vehicles' communication ranges (cells and relay, docs/model.md A9);
:func:`exchange_maps` and, for the 'heard' reading, :func:`relay_positions` one push.
Whole runs: :class:`sim.MissionRunner` and :func:`sim.simulate`.
"""

from ._build import build_mission
from ._mission import (
    MISSION_METRICS,
    MissionParams,
    MissionState,
    comm_ranges,
    engine_params,
    exchange_maps,
    mission_metrics,
    mission_step,
    relay_positions,
)

__all__ = [
    "MISSION_METRICS",
    "MissionParams",
    "MissionState",
    "build_mission",
    "comm_ranges",
    "engine_params",
    "exchange_maps",
    "mission_metrics",
    "mission_step",
    "relay_positions",
]
