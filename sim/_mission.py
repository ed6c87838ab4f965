"""Old home of the chapter 6 names that server/ still imports from here (use
:mod:`sim.mission` and :mod:`sim.table2`); goes once server/ uses the public modules."""

from ._build import build_mission
from ._coupling import MissionParams, MissionState, engine_params, mission_metrics, mission_step
from ._table2 import TABLE2_VARIANTS, sweep_table2

__all__ = [
    "TABLE2_VARIANTS",
    "MissionParams",
    "MissionState",
    "build_mission",
    "engine_params",
    "mission_metrics",
    "mission_step",
    "sweep_table2",
]
