"""CovCon's coverage engine: fields, priority densities, partitions, vehicles and runs.

The public API is what this package exports; everything in ``sim._*`` is private.

- **Engine**: :class:`Field`, densities (:class:`Uniform`, :class:`GaussianMixture`,
  :class:`GridDensity`), :func:`partition` into :class:`Cells` (their exact outlines:
  :class:`Boundaries`), H without the cells (:func:`coverage_cost`), each view's own cell
  in one pass (:func:`view_cells`), vehicle models (:func:`make_model`), the pure step
  (:class:`Params`, :class:`SimState`, :func:`initial_state`, :func:`observe`,
  :func:`step` with a run's :class:`StepCache`, :func:`add_agent`, :func:`remove_agent`),
  control laws, :data:`METRICS`, :func:`field_coverage`, polygon moments
  (:func:`gaussian_polygon_moments`, :func:`polygon_moments_quadrature`).
- **Vocabularies**: each a ``Literal`` with the tuple of its values (:data:`ModelName` /
  :data:`MODEL_NAMES`, :data:`PartitionKind` / :data:`PARTITION_KINDS`, ...); the partition
  kinds with their traits (:data:`PARTITIONS`, :class:`PartitionTraits`,
  :func:`partition_traits`, :func:`partition_kinds`).
- **Scenarios**: :class:`Scenario` and its specs, :func:`parse_scenario`,
  :func:`parse_scenario_text`, :func:`load_scenario`, presets; building the engine from
  them (:func:`build`, :func:`build_field`, :func:`build_density`, :func:`apply_event`).
- **Runner**: one run step by step (:func:`make_runner`, :class:`Runner`,
  :class:`CoverageRunner`, :class:`MissionRunner`, :class:`Frame`, :class:`SearchView`);
  headless runs :func:`simulate` -> :class:`Result`.
- **Missions** (chapter 6): :mod:`sim.mission` (mission step, maps pushed to the service
  vehicles) and :mod:`sim.search` (probability maps, look-ahead DP, priority).
- **Sweeps**: :func:`sweep` (seeds) -> :class:`SweepResult`, :func:`grid_sweep` (a grid of
  scenario values x seeds, resumable: :func:`expand_grid` -> :class:`GridPoint`,
  :class:`RunRecord`, :func:`point_stats` -> :class:`PointStats`) -> :class:`GridSweepResult`
  (:class:`SweepCancelled`), on a process pool or a Dask cluster (:data:`CLUSTER_EXTRA`);
  a pool's worker set-up and end (:func:`init_worker`, :func:`end_pool`);
  :mod:`sim.table2` for Table 2 of chapter 6.
- **Report**: :mod:`sim.report` (files and figures; imports matplotlib, so it is not
  imported here).
"""

from ._boundaries import Boundaries
from ._build import apply_event, build, build_density, build_field
from ._cells import Cells
from ._control import (
    acceleration_law,
    coverage_command,
    hold_command,
    normalised_acceleration_law,
    velocity_law,
)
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
    StepCache,
    add_agent,
    initial_state,
    mw_weights,
    observe,
    remove_agent,
    step,
)
from ._field import Field
from ._gauss import gaussian_polygon_moments, polygon_moments_quadrature
from ._grid import RasterGrid, field_coverage
from ._partition import DEFAULT_RESOLUTION, ViewCells, coverage_cost, partition, view_cells
from ._runner import CoverageRunner, Frame, MissionRunner, Runner, SearchView, make_runner
from ._scenario import (
    DensitySpec,
    EventSpec,
    PeakSpec,
    Scenario,
    ScenarioError,
    list_presets,
    load_preset,
    load_scenario,
    parse_scenario,
    parse_scenario_text,
)
from ._simulate import Result, simulate
from ._sweep import (
    CLUSTER_EXTRA,
    GridPoint,
    GridSweepResult,
    PointStats,
    RunRecord,
    SweepCancelled,
    SweepResult,
    end_pool,
    expand_grid,
    grid_sweep,
    init_worker,
    point_stats,
    sweep,
)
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
from ._vocab import (
    AGENT_SOURCES,
    CELL_METHODS,
    COMMAND_KINDS,
    CONTROLLER_KINDS,
    CORNERS,
    COST_CHOICES,
    COST_KINDS,
    DENSITY_KINDS,
    LAW_KINDS,
    LIMITED_KINDS,
    MODEL_NAMES,
    MODES,
    NORMALISATIONS,
    PARTITION_KINDS,
    PARTITIONS,
    PLACEMENT_KINDS,
    SCENARIO_FORMATS,
    AgentSource,
    CellMethod,
    CommandKind,
    ControllerKind,
    Corner,
    CostChoice,
    CostKind,
    DensityKind,
    LawKind,
    LimitedKind,
    Mode,
    ModelName,
    Normalisation,
    PartitionKind,
    PartitionTraits,
    PlacementKind,
    ScenarioFormat,
    partition_kinds,
    partition_traits,
)

__all__ = [
    "AGENT_SOURCES",
    "CELL_METHODS",
    "CLUSTER_EXTRA",
    "COMMAND_KINDS",
    "CONTROLLER_KINDS",
    "CORNERS",
    "COST_CHOICES",
    "COST_KINDS",
    "DEFAULT_RESOLUTION",
    "DENSITY_KINDS",
    "FBLUGV",
    "LAW_KINDS",
    "LIMITED_KINDS",
    "METRICS",
    "MODEL_NAMES",
    "MODES",
    "NORMALISATIONS",
    "PARTITIONS",
    "PARTITION_KINDS",
    "PLACEMENT_KINDS",
    "SCENARIO_FORMATS",
    "AgentParams",
    "AgentSource",
    "Boundaries",
    "CellMethod",
    "Cells",
    "CommandKind",
    "ControllerKind",
    "Corner",
    "CostChoice",
    "CostKind",
    "CoverageRunner",
    "Density",
    "DensityKind",
    "DensitySpec",
    "DoubleIntegrator",
    "EventSpec",
    "Field",
    "Frame",
    "Gains",
    "GaussianMixture",
    "GridDensity",
    "GridPoint",
    "GridSweepResult",
    "Inputs",
    "LawKind",
    "LimitedKind",
    "MissionRunner",
    "Mode",
    "ModelName",
    "Normalisation",
    "Observation",
    "Params",
    "PartitionKind",
    "PartitionTraits",
    "PeakSpec",
    "PixelMoments",
    "PlacementKind",
    "PointStats",
    "Pose",
    "QballX4",
    "Quadrotor",
    "RasterGrid",
    "Result",
    "RunRecord",
    "Runner",
    "Scenario",
    "ScenarioError",
    "ScenarioFormat",
    "SearchView",
    "SimState",
    "SingleIntegrator",
    "StepCache",
    "SweepCancelled",
    "SweepResult",
    "Unicycle",
    "Uniform",
    "VehicleModel",
    "ViewCells",
    "acceleration_law",
    "add_agent",
    "apply_event",
    "build",
    "build_density",
    "build_field",
    "coverage_command",
    "coverage_cost",
    "end_pool",
    "expand_grid",
    "field_coverage",
    "gaussian_polygon_moments",
    "grid_sweep",
    "hold_command",
    "init_worker",
    "initial_state",
    "list_presets",
    "load_preset",
    "load_scenario",
    "make_model",
    "mw_weights",
    "make_runner",
    "normalised_acceleration_law",
    "observe",
    "parse_scenario",
    "parse_scenario_text",
    "partition",
    "partition_kinds",
    "partition_traits",
    "point_stats",
    "polygon_moments_quadrature",
    "remove_agent",
    "simulate",
    "step",
    "sweep",
    "unicycle_law",
    "velocity_law",
    "view_cells",
]
