"""CovCon's coverage engine: fields, priority densities, partitions, vehicles and runs.

The public API is what this module re-exports; everything in ``sim._*`` is private.
"""

from ._cells import Cells, PartitionKind
from ._control import acceleration_law, velocity_law
from ._density import Density, GaussianMixture, GridDensity, PixelMoments, Uniform
from ._engine import (
    METRICS,
    AgentParams,
    Gains,
    Inputs,
    Observation,
    Params,
    Pose,
    SimState,
    add_agent,
    initial_state,
    observe,
    remove_agent,
    step,
)
from ._field import Field
from ._grid import RasterGrid
from ._partition import DEFAULT_RESOLUTION, partition
from ._scenario import (
    Scenario,
    ScenarioError,
    list_presets,
    load_preset,
    load_scenario,
    parse_scenario,
)
from ._simulate import Result, build, simulate
from ._vehicles import (
    FBLUGV,
    DoubleIntegrator,
    QballX4,
    Quadrotor,
    SingleIntegrator,
    Unicycle,
    VehicleModel,
    make_model,
    unicycle_law,
)

__all__ = [
    "DEFAULT_RESOLUTION",
    "FBLUGV",
    "METRICS",
    "AgentParams",
    "Cells",
    "Density",
    "DoubleIntegrator",
    "Field",
    "Gains",
    "GaussianMixture",
    "GridDensity",
    "Inputs",
    "Observation",
    "Params",
    "PartitionKind",
    "PixelMoments",
    "Pose",
    "QballX4",
    "Quadrotor",
    "RasterGrid",
    "Result",
    "Scenario",
    "ScenarioError",
    "SimState",
    "SingleIntegrator",
    "Unicycle",
    "Uniform",
    "VehicleModel",
    "acceleration_law",
    "add_agent",
    "build",
    "initial_state",
    "list_presets",
    "load_preset",
    "load_scenario",
    "make_model",
    "observe",
    "parse_scenario",
    "partition",
    "remove_agent",
    "simulate",
    "step",
    "unicycle_law",
    "velocity_law",
]
