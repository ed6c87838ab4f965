"""The engine's vocabularies, each declared once: a ``Literal`` type and the tuple of its
values (``typing.get_args``), for scenario specs, engine params and callers' choices; the
partition kinds also with their traits (:data:`PARTITIONS`), which every caller asks instead
of comparing names."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal, get_args

__all__ = [
    "AGENT_SOURCES",
    "CELL_METHODS",
    "COMMAND_KINDS",
    "CONTROLLER_KINDS",
    "CORNERS",
    "COST_CHOICES",
    "COST_KINDS",
    "DENSITY_KINDS",
    "LAW_KINDS",
    "LIMITED_KINDS",
    "MODEL_NAMES",
    "MODES",
    "NORMALISATIONS",
    "PARTITIONS",
    "PARTITION_KINDS",
    "PLACEMENT_KINDS",
    "SCENARIO_FORMATS",
    "ROS2_DIALECTS",
    "ROS2_DISTROS",
    "ROS2_POSE_TYPES",
    "ROS2_PROFILES",
    "ROS2_SETPOINTS",
    "AgentSource",
    "CellMethod",
    "CommandKind",
    "ControllerKind",
    "Corner",
    "CostChoice",
    "CostKind",
    "DensityKind",
    "LawKind",
    "LimitedKind",
    "Mode",
    "ModelName",
    "MapConvention",
    "Normalisation",
    "PartitionKind",
    "PartitionTraits",
    "PlacementKind",
    "Ros2Dialect",
    "Ros2Distro",
    "Ros2PoseType",
    "Ros2Profile",
    "Ros2Setpoint",
    "ScenarioFormat",
    "StampSource",
    "partition_kinds",
    "partition_traits",
]

#: vehicle models by name (``sim.make_model``): single / double integrator [2.16],
#: unicycle [2.21], quadrotor, Qball-X4 (section 2.6), feedback-linearised UGV
ModelName = Literal["single", "double", "unicycle", "quadrotor", "qball", "ugv_fbl"]
MODEL_NAMES: tuple[ModelName, ...] = get_args(ModelName)

#: what a model's planar command is
CommandKind = Literal["velocity", "acceleration", "unicycle"]
COMMAND_KINDS: tuple[CommandKind, ...] = get_args(CommandKind)

#: Voronoi [2.1], multiplicatively weighted [3.3], guaranteed [4.3], guaranteed MW [4.9]
PartitionKind = Literal["voronoi", "mw", "gv", "gmw"]
PARTITION_KINDS: tuple[PartitionKind, ...] = get_args(PartitionKind)


@dataclass(frozen=True)
class PartitionTraits:
    """What a partition kind is (docs/model.md 2): the one place that says it."""

    name: PartitionKind
    #: the rule's name for people
    label: str
    #: the source's definition
    equation: str
    #: distances divided by the agents' weights w_i: ||q - p_i|| / w_i (operating costs
    #: [3.3], health [4.9]); the kind takes ``weights``
    weighted: bool
    #: agents are uncertainty discs (p_i, r_i) and cells leave neutral points [4.3, 4.9];
    #: the kind takes ``radii``
    guaranteed: bool
    #: the same rule without discs, on which H is measured (Figs. 4.8, 4.10)
    certain: PartitionKind

    @property
    def polygonal(self) -> bool:
        """Cells are convex polygons with an exact construction (plain Voronoi)."""
        return not (self.weighted or self.guaranteed)

    @property
    def needs(self) -> tuple[str, ...]:
        """The arrays beyond the positions that the kind reads (``weights``, ``radii``)."""
        return ("weights",) * self.weighted + ("radii",) * self.guaranteed


#: every partition kind with its traits, in :data:`PARTITION_KINDS` order
PARTITIONS: Mapping[PartitionKind, PartitionTraits] = MappingProxyType({
    t.name: t for t in (
        PartitionTraits("voronoi", "Voronoi", "[2.1]", weighted=False, guaranteed=False,
                        certain="voronoi"),
        PartitionTraits("mw", "multiplicatively weighted Voronoi", "[3.3]", weighted=True,
                        guaranteed=False, certain="mw"),
        PartitionTraits("gv", "guaranteed Voronoi", "[4.3]", weighted=False, guaranteed=True,
                        certain="voronoi"),
        PartitionTraits("gmw", "guaranteed multiplicatively weighted Voronoi", "[4.9]",
                        weighted=True, guaranteed=True, certain="mw"),
    )})
assert tuple(PARTITIONS) == PARTITION_KINDS


def partition_traits(kind: str) -> PartitionTraits:
    """The traits of ``kind``; ValueError naming the choices for an unknown one."""
    try:
        return PARTITIONS[kind]  # type: ignore[index]
    except KeyError:
        raise ValueError(f"kind must be one of {', '.join(PARTITION_KINDS)}; "
                         f"got {kind!r}") from None


def partition_kinds(*, weighted: bool | None = None, guaranteed: bool | None = None,
                    certain: str | None = None) -> tuple[PartitionKind, ...]:
    """The kinds with the given traits (None: either), in :data:`PARTITION_KINDS` order."""
    return tuple(t.name for t in PARTITIONS.values()
                 if weighted in (None, t.weighted) and guaranteed in (None, t.guaranteed)
                 and certain in (None, t.certain))

#: r-limited cells (A5): V_i cut to B(p_i, r/2), or built from the agents in range only
LimitedKind = Literal["clip", "neighbours", "heard"]
LIMITED_KINDS: tuple[LimitedKind, ...] = get_args(LimitedKind)

#: the coverage law, or the navigation-function law of chapter 5
ControllerKind = Literal["coverage", "navigation"]
CONTROLLER_KINDS: tuple[ControllerKind, ...] = get_args(ControllerKind)

#: the coverage law's gain on (C_i - p_i): the source's, proportional to the cell mass M_i
#: [3.11, 4.5, 6.8], or "normalised", the centroid-proportional law of Cortes et al. (2004)
#: (docs/model.md A11)
LawKind = Literal["source", "normalised"]
LAW_KINDS: tuple[LawKind, ...] = get_args(LawKind)

#: H's f_i: 1/2 ||q - p||^2 [2.3] or alpha_i / h_i ||q - p||^2 [3.2, 4.8]
CostKind = Literal["half", "weighted"]
COST_KINDS: tuple[CostKind, ...] = get_args(CostKind)

#: a scenario's cost: "auto" is weighted for mw / gmw, else half
CostChoice = Literal["auto", CostKind]
COST_CHOICES: tuple[CostChoice, ...] = get_args(CostChoice)

#: a scenario's priority: uniform or a Gaussian mixture [3.14, 3.15]
DensityKind = Literal["uniform", "gaussian"]
DENSITY_KINDS: tuple[DensityKind, ...] = get_args(DensityKind)

#: Gaussian factor: "source" 1 / (sigma sqrt(2 pi)) as printed (docs/model.md A1), or the 2-D pdf's
Normalisation = Literal["source", "pdf"]
NORMALISATIONS: tuple[Normalisation, ...] = get_args(Normalisation)

#: who moves an agent: the engine, or a real vehicle reporting its pose
AgentSource = Literal["simulated", "external"]
AGENT_SOURCES: tuple[AgentSource, ...] = get_args(AgentSource)

#: ROS 2 links of external agents (the engine ignores them; the server's bridge speaks them,
#: docs/ros2.md). A profile is a kind of vehicle: the pose it publishes and the setpoint it takes
Ros2Profile = Literal["twist", "twist_stamped", "crazyswarm2", "px4", "pose_goal"]
ROS2_PROFILES: tuple[Ros2Profile, ...] = get_args(Ros2Profile)
#: how ROS 2 topics sit on Zenoh: zenoh-bridge-ros2dds's keys, or ROS 2's own rmw_zenoh
Ros2Dialect = Literal["rmw_zenoh", "ros2dds"]
ROS2_DIALECTS: tuple[Ros2Dialect, ...] = get_args(Ros2Dialect)
#: the robot's ROS 2 distribution (its type hashes and rmw_zenoh's attachment layout)
Ros2Distro = Literal["humble", "jazzy", "kilted", "rolling"]
ROS2_DISTROS: tuple[Ros2Distro, ...] = get_args(Ros2Distro)
#: the pose message a vehicle publishes, and the setpoint a profile sends
Ros2PoseType = Literal["PoseStamped", "Odometry", "VehicleLocalPosition"]
Ros2Setpoint = Literal["velocity", "position"]
#: per profile: the pose types it reads (first: the default) and the setpoints it sends
ROS2_POSE_TYPES: dict[Ros2Profile, tuple[Ros2PoseType, ...]] = {
    "twist": ("Odometry", "PoseStamped"),
    "twist_stamped": ("PoseStamped",),
    "crazyswarm2": ("PoseStamped",),
    "px4": ("VehicleLocalPosition",),
    "pose_goal": ("PoseStamped", "Odometry"),
}
ROS2_SETPOINTS: dict[Ros2Profile, tuple[Ros2Setpoint, ...]] = {
    "twist": ("velocity",),
    "twist_stamped": ("velocity",),
    "crazyswarm2": ("velocity", "position"),
    "px4": ("velocity", "position"),
    "pose_goal": ("position",),
}
#: the axes of a lab's map frame: x east, y north, z up; or x north, y east, z down
MapConvention = Literal["enu", "ned"]
#: a ROS pose's time: its header stamp (the robot's clock), or when the console received it
StampSource = Literal["header", "receipt"]

#: an agent tracks its centroid, or holds still outside the partition
Mode = Literal["track", "hold"]
MODES: tuple[Mode, ...] = get_args(Mode)

#: how agents without a start are placed, and the corner of a "corner" placement
PlacementKind = Literal["random", "border", "corner"]
PLACEMENT_KINDS: tuple[PlacementKind, ...] = get_args(PlacementKind)
Corner = Literal["sw", "se", "nw", "ne"]
CORNERS: tuple[Corner, ...] = get_args(Corner)

#: how a partition's cells were computed: exact polygons or a pixel raster
CellMethod = Literal["exact", "raster"]
CELL_METHODS: tuple[CellMethod, ...] = get_args(CellMethod)

#: scenario text formats (``sim.parse_scenario_text``)
ScenarioFormat = Literal["json", "yaml"]
SCENARIO_FORMATS: tuple[ScenarioFormat, ...] = get_args(ScenarioFormat)
