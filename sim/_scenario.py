"""Scenario files: the schema (pydantic), loading JSON / YAML with clear errors, presets.

A scenario is pure data (every field has units in its description); :func:`sim.build`
turns it into the engine's parameters and initial state.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from ._vocab import (
    ROS2_POSE_TYPES,
    ROS2_SETPOINTS,
    AgentSource,
    ControllerKind,
    Corner,
    CostChoice,
    DensityKind,
    LawKind,
    LimitedKind,
    MapConvention,
    ModelName,
    Normalisation,
    PartitionKind,
    PlacementKind,
    Ros2Dialect,
    Ros2Distro,
    Ros2PoseType,
    Ros2Profile,
    Ros2Setpoint,
    ScenarioFormat,
    StampSource,
)

__all__ = [
    "AgentSpec",
    "ControllerSpec",
    "DensitySpec",
    "EventSpec",
    "FieldSpec",
    "FrameSpec",
    "GainsSpec",
    "LinkSpec",
    "PartitionSpec",
    "PeakSpec",
    "PlacementSpec",
    "Ros2LinkSpec",
    "Scenario",
    "ScenarioError",
    "SearchSpec",
    "SearchVehiclesSpec",
    "TargetsSpec",
    "list_presets",
    "load_preset",
    "load_scenario",
    "parse_scenario",
    "parse_scenario_text",
]

# Caps on what one scenario may hold: a scenario may come from an untrusted upload, so
# every list is bounded and parsing and building stay fast (docs/security.md, "Hostile input").
MAX_AGENTS = 5000
MAX_PEAKS = 64
MAX_VERTICES = 1000  # per polygon: the field's outline and each obstacle
MAX_OBSTACLES = 100
MAX_LINKS = 10_000
MAX_REPORT_TIMES = 1000
MAX_EVENTS = 1000
MAX_TEXT = 10_000  # characters of a description, source or choices
MAX_ID = 64  # characters of an agent id

MAX_COORD = 1e7  # m, any coordinate (10,000 km): areas and squared distances stay finite

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Coord = Annotated[float, Field(ge=-MAX_COORD, le=MAX_COORD, allow_inf_nan=False)]
Point = tuple[Coord, Coord]


class ScenarioError(ValueError):
    """A scenario that does not validate; the message names the field and the reason."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FieldSpec(_Spec):
    """The mission area: ``rectangle`` or ``polygon`` (convex), plus obstacles (m)."""

    rectangle: tuple[Coord, Coord, Coord, Coord] | None = Field(
        None, description="(x0, y0, x1, y1), m")
    polygon: list[Point] | None = Field(None, max_length=MAX_VERTICES,
                                        description="convex outer boundary, m")
    obstacles: list[Annotated[list[Point], Field(max_length=MAX_VERTICES)]] = Field(
        default_factory=list, max_length=MAX_OBSTACLES,
        description="obstacle polygons inside the field, m")

    @model_validator(mode="after")
    def _one_shape(self) -> FieldSpec:
        if (self.rectangle is None) == (self.polygon is None):
            raise ValueError("give exactly one of rectangle or polygon")
        return self


class PeakSpec(_Spec):
    """One Gaussian priority peak."""

    mean: Point = Field(description="centre, m")
    sigma: Positive = Field(description="spread, m")
    weight: NonNeg = Field(1.0, description="weight (dimensionless)")


class DensitySpec(_Spec):
    """Priority phi: uniform, or a Gaussian mixture [3.14, 3.15] (docs/model.md 1)."""

    kind: DensityKind = "gaussian"
    peaks: list[PeakSpec] = Field(default_factory=list, max_length=MAX_PEAKS)
    normalisation: Normalisation = Field(
        "source", description="'source': the 1-D factor 1/(sigma sqrt(2 pi)) (docs/model.md A1)")

    @model_validator(mode="after")
    def _peaks(self) -> DensitySpec:
        if self.kind == "gaussian" and not self.peaks:
            raise ValueError("a gaussian density needs at least one peak")
        if self.kind == "gaussian" and not any(p.weight > 0 for p in self.peaks):
            raise ValueError("at least one peak needs a weight > 0")
        return self


class GainsSpec(_Spec):
    """Controller gains; each law uses the ones it names."""

    k1: Positive = Field(1.0, description="position gain k1 [2.16, 3.11, 4.5, 4.11, 6.8]")
    k2: NonNeg = Field(1.0, description="damping gain k2, 1/s [2.16, 3.11, 4.5, 6.8]")
    kv: Positive = Field(3.0, description="unicycle speed gain k_v, 1/s [2.21]")
    kw: Positive = Field(6.0, description="unicycle turn gain k_w, 1/s [2.21]")
    nav: Positive = Field(1.0, description="navigation-function gain alpha [5.7]")


#: a ROS 2 name: a namespace (``/cf1``, ``/``) or a relative topic (``cmd_vel``, ``ap/pose``)
RosNamespace = Annotated[str, Field(max_length=200,
                                    pattern=r"^/$|^(/[A-Za-z_][A-Za-z0-9_]*)+$")]
RosTopic = Annotated[str, Field(max_length=200,
                                pattern=r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")]
FrameId = Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_./-]+$")]


class Ros2LinkSpec(_Spec):
    """A real vehicle spoken to over ROS 2 topics on Zenoh (docs/ros2.md). The engine
    ignores it; an agent with a link is external. Topics are relative to ``namespace``."""

    namespace: RosNamespace = Field(description="the vehicle's ROS namespace, e.g. /cf1")
    profile: Ros2Profile = Field(description="kind of vehicle: its pose in, setpoint out")
    dialect: Ros2Dialect = Field("rmw_zenoh", description="rmw_zenoh (ROS 2's Zenoh "
                                 "middleware) or ros2dds (zenoh-bridge-ros2dds)")
    domain_id: int = Field(0, ge=0, le=232, description="ROS_DOMAIN_ID (rmw_zenoh keys)")
    distro: Ros2Distro = Field("kilted", description="the robot's ROS 2 distribution")
    bridge_namespace: RosNamespace | None = Field(
        None, description="ros2dds: the bridge's own namespace option (key prefix)")
    pose_type: Ros2PoseType | None = Field(None, description="default: the profile's first")
    setpoint: Ros2Setpoint | None = Field(None, description="default: the profile's first")
    pose_topic: RosTopic | None = Field(None, description="default: the profile's")
    cmd_topic: RosTopic | None = Field(None, description="default: the profile's")
    frame_id: FrameId | None = Field(None, description="frame_id a pose must carry "
                                     "(default: the scenario frame's)")
    stamp: StampSource = Field("header", description="a pose's time: its header stamp (the "
                               "robot's clock, synchronised; without one the rmw_zenoh "
                               "publisher's clock, else arrival) or its arrival (receipt)")

    @model_validator(mode="after")
    def _fits_profile(self) -> Ros2LinkSpec:
        poses, setpoints = ROS2_POSE_TYPES[self.profile], ROS2_SETPOINTS[self.profile]
        if self.pose_type is not None and self.pose_type not in poses:
            raise ValueError(f"profile {self.profile} reads {' or '.join(poses)}, "
                             f"not {self.pose_type}")
        if self.setpoint is not None and self.setpoint not in setpoints:
            raise ValueError(f"profile {self.profile} sends {' or '.join(setpoints)} "
                             f"setpoints, not {self.setpoint}")
        if self.bridge_namespace is not None and self.dialect != "ros2dds":
            raise ValueError("bridge_namespace is zenoh-bridge-ros2dds's option: dialect "
                             "ros2dds")
        return self

    @property
    def vehicle(self) -> tuple[str, int | None, str, str]:
        """Which vehicle this is on the wire: two links with the same one would fight."""
        return (self.dialect, self.domain_id if self.dialect == "rmw_zenoh" else None,
                self.bridge_namespace or "/", self.namespace)

    @property
    def pose_kind(self) -> Ros2PoseType:
        return self.pose_type or ROS2_POSE_TYPES[self.profile][0]

    @property
    def setpoint_kind(self) -> Ros2Setpoint:
        return self.setpoint or ROS2_SETPOINTS[self.profile][0]


class FrameSpec(_Spec):
    """Where the field sits in the lab's map frame (docs/ros2.md, "Frames"): a ROS pose
    is taken from the map to the field, a setpoint from the field to the map."""

    x: Finite = Field(0.0, description="the field origin in the map frame, m")
    y: Finite = Field(0.0, description="m")
    z: Finite = Field(0.0, description="the field's ground in the map frame (altitude 0), m")
    yaw: Finite = Field(0.0, description="heading of the field's x axis in the map frame, "
                        "rad, in the map's convention (enu: from x toward y; ned: from north "
                        "toward east)")
    convention: MapConvention = Field("enu", description="the map's axes: enu or ned")
    frame_id: FrameId = Field("map", description="frame_id of the poses and setpoints")


class AgentSpec(_Spec):
    """One vehicle. Unset fields take the scenario's defaults."""

    id: str | None = Field(None, min_length=1, max_length=MAX_ID, pattern=r"^[A-Za-z0-9_.-]+$",
                           description="unique name (default: its index)")
    model: ModelName = "double"
    p: Point | None = Field(None, description="initial planar position, m (default: placement)")
    z: NonNeg | None = Field(None, description="altitude set-point for UAVs, m (default: "
                             "distinct levels 1, 1.5, 2, ... m, section 2.6)")
    z0: NonNeg | None = Field(None, description="initial altitude, m (default: z, hovering)")
    yaw: Finite = Field(0.0, description="initial heading, rad")
    alpha: Positive = Field(1.0, description="operating-cost coefficient alpha_i [3.2]")
    health: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        1.0, description="health factor h_i in [0, 1] [4.8]; 0 leaves the partition")
    body_radius: NonNeg = Field(0.0, description="collision radius, m")
    v_max: Positive | None = Field(None, description="speed limit, m/s")
    gains: GainsSpec | None = None
    faulty: bool = Field(False, description="all links of this agent delayed both ways")
    delay: NonNeg = Field(0.0, description="link delay of a faulty agent, s")
    source: AgentSource = Field("simulated", description="external: a real vehicle "
                                "reports its pose (default external with a ros2 link)")
    ros2: Ros2LinkSpec | None = Field(None, description="the vehicle's ROS 2 link")
    dynamics: bool = Field(False, description="unicycle: include the dynamics [2.15]")

    @model_validator(mode="before")
    @classmethod
    def _ros2_is_external(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("ros2") is not None:
            if data.get("source", "external") != "external":
                raise ValueError("an agent with a ros2 link is a real vehicle: source "
                                 "external")
            data = {**data, "source": "external"}
        return data


class PlacementSpec(_Spec):
    """Where agents without ``p`` start: drawn from the seed."""

    kind: PlacementKind = "random"
    region: tuple[Finite, Finite, Finite, Finite] | None = Field(
        None, description="(x0, y0, x1, y1) to draw from, m (default: the field's box)")
    corner: Corner = "nw"
    spread: Positive = Field(1.0, description="corner: side of the start square, m")
    margin: NonNeg = Field(0.2, description="border / random: distance kept from the edge, m")
    min_separation: NonNeg = Field(0.0, description="minimum distance between starts, m")


class LinkSpec(_Spec):
    """A delayed directed link: ``to`` hears ``from`` with ``delay`` seconds of age."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    source: int | Annotated[str, Field(max_length=MAX_ID)] = Field(
        alias="from", description="sending agent (index or id)")
    target: int | Annotated[str, Field(max_length=MAX_ID)] = Field(
        alias="to", description="receiving agent (index or id)")
    delay: NonNeg = Field(description="s; rounded to whole steps (A4.2)")


class PartitionSpec(_Spec):
    """How each agent builds its cell."""

    kind: PartitionKind = "voronoi"
    comm_range: Positive | None = Field(None, description="communication range r, m (A5)")
    limited: LimitedKind = Field(
        "clip", description="'clip': V_i cap B(p_i, r/2); 'neighbours': cell from the agents "
        "in range only, unclipped; 'heard': cell from where each agent was last heard, news "
        "shared over chains of agents in range (A5)")
    resolution: Annotated[int, Field(ge=16, le=4096)] | None = Field(
        None, description="raster pixels along the longer side (default: engine's)")
    uncertainty: bool = Field(
        True, description="false: conventional cells from the same stale positions (the "
        "baseline of Figs. 4.5-4.7)")


class ControllerSpec(_Spec):
    """The coverage law, or the navigation-function law of chapter 5."""

    kind: ControllerKind = "coverage"
    law: LawKind = Field(
        "source", description="coverage law of acceleration-commanded agents: 'source', "
        "proportional to the cell mass M_i [3.11, 4.5, 6.8]; 'normalised', k1 g (C_i - p_i) "
        "- k2 p' (Cortes et al. 2004, docs/model.md A11). Single integrators and unicycles: "
        "the same")
    r_col: Positive = Field(0.8, description="collision-set radius R_col, m [5.1]")
    k: Positive = Field(1.0, description="navigation-function exponent k [5.3]")


class EventSpec(_Spec):
    """A scheduled operator edit, applied at the first step with t >= ``t``."""

    t: NonNeg = Field(description="s")
    density: DensitySpec | None = None
    alpha: list[Positive] | None = Field(None, max_length=MAX_AGENTS,
                                         description="new alpha per agent")
    health: list[Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]] | None = Field(
        None, max_length=MAX_AGENTS, description="new health per agent")
    partition: PartitionSpec | None = None
    label: str = Field("", max_length=200)


class TargetsSpec(_Spec):
    """The targets of chapter 6: explicit positions and uncertainty regions, or drawn.

    Without ``positions`` / ``regions`` each of the ``count`` targets gets a square
    uncertainty region of side ``region_size`` placed uniformly inside the field's box and
    lies uniformly inside it, drawn from the run's seed (Fig. 6.5)."""

    count: Annotated[int, Field(ge=0, le=16)] = Field(3, description="real targets")
    region_size: Positive = Field(200.0, description="side of a drawn square region, m")
    positions: list[Point] | None = Field(None, max_length=16,
                                          description="true target positions, m")
    regions: list[tuple[Finite, Finite, Finite, Finite]] | None = Field(
        None, max_length=16, description="a-priori uncertainty rectangles (x0, y0, x1, y1), m")
    virtual: bool = Field(True, description="add the virtual target (uniform over the "
                          "terrain; pushes search into unexplored areas)")

    @model_validator(mode="after")
    def _explicit(self) -> TargetsSpec:
        if (self.positions is None) != (self.regions is None):
            raise ValueError("give both positions and regions, or neither")
        if self.positions is not None and self.regions is not None:  # both or neither (above)
            if len(self.positions) != len(self.regions) or len(self.positions) != self.count:
                raise ValueError("positions and regions need `count` entries each")
            for k, (pt, r) in enumerate(zip(self.positions, self.regions, strict=True)):
                if not (r[0] <= pt[0] <= r[2] and r[1] <= pt[1] <= r[3]):
                    raise ValueError(f"target {k} lies outside its region")
        if self.count == 0 and not self.virtual:
            raise ValueError("need at least one target or the virtual target")
        return self


class SearchVehiclesSpec(_Spec):
    """The search vehicles: constant speed, one turn per decision step (6.3)."""

    count: Annotated[int, Field(ge=1, le=64)] = Field(3, description="search vehicles")
    positions: list[Point] | None = Field(
        None, max_length=64, description="start positions, m (default: a line from the "
        "south-west corner, `spacing` apart, `margin` in)")
    margin: NonNeg = Field(50.0, description="default starts: distance from the corner, m")
    spacing: NonNeg = Field(30.0, description="default starts: distance between them, m")
    heading: Finite = Field(0.7853981633974483, description="start heading, rad (from +x, "
                            "counter-clockwise)")
    speed: Positive = Field(description="constant speed, m/s")
    decision_period: Positive | None = Field(
        None, description="s between decisions: a whole number of dt, or dt divided by a "
        "whole number (default dt)")
    step_length: Positive | None = Field(
        None, description="m flown per decision (alternative to decision_period)")

    @model_validator(mode="after")
    def _starts(self) -> SearchVehiclesSpec:
        if self.positions is not None and len(self.positions) != self.count:
            raise ValueError(f"positions: need {self.count} starts")
        if self.decision_period is not None and self.step_length is not None:
            raise ValueError("give decision_period or step_length, not both")
        return self


class SearchSpec(_Spec):
    """Chapter 6: search vehicles update probability maps that set the service vehicles'
    priority [6.6]-[6.7]; the scenario's agents are the service vehicles (law [6.8]).

    With a search section the scenario's ``density`` is not used: the service vehicles
    cover with the priority of their maps, and H is measured with the exact priority (a
    Gaussian of spread ``sigma`` at each true target). Run by :class:`sim.MissionRunner`."""

    nx: Annotated[int, Field(ge=2, le=1024)] = Field(100, description="grid columns")
    ny: Annotated[int, Field(ge=2, le=1024)] = Field(100, description="grid rows")
    targets: TargetsSpec = Field(default_factory=TargetsSpec)
    vehicles: SearchVehiclesSpec
    horizon: Annotated[int, Field(ge=1, le=8)] = Field(5, description="DP look-ahead T, "
                                                      "decision steps [6.2]")
    discount: Annotated[float, Field(ge=0, le=1)] = Field(0.9, description="lambda [6.3]")
    survival: Annotated[float, Field(ge=0, le=1)] = Field(
        1.0, description="per-step operational probability, delta_k = survival^k [6.3]")
    gamma: Annotated[float, Field(gt=0, lt=1)] = Field(0.9, description="P(D | E), true "
                                                       "positive rate")
    eps: Annotated[float, Field(gt=0, lt=1)] = Field(0.1, description="P(D | not E), false "
                                                     "positive rate")
    turn_angles_deg: list[Finite] = Field(default_factory=lambda: [0.0, 15.0, -15.0],
                                          min_length=1, max_length=9,
                                          description="actions: heading changes, degrees")
    cooperation: bool = Field(True, description="interference discount rho [6.4]")
    terminal_weight: NonNeg = Field(
        0.0, description="cost-to-go weight (not in the source; see sim._search)")
    start_delay: NonNeg = Field(0.0, description="s; search starts after it")
    push_period: Positive = Field(1.0, description="T_push: s between map pushes to the "
                                  "service vehicles")
    receive_radius: Positive = Field(150.0, description="R_r: a service vehicle hears the "
                                     "search vehicles within it, m (A6.3)")
    sigma: Positive = Field(description="kernel spread of the priority [6.9], m")
    normalisation: Normalisation = Field(
        "source", description="kernel factor: 'source' 1/(sigma sqrt(2 pi)) (docs/model.md A1)")
    comm_range: Positive | Annotated[list[Positive], Field(max_length=MAX_AGENTS)] | None = (
        Field(None, description="service vehicles' communication range for relaying maps, m: "
              "one for all or one per agent (a link needs both ends in range); None: no "
              "limit (A8)"))
    enabled: bool = Field(True, description="false: no search; the service vehicles keep "
                          "the a-priori maps")


class Scenario(_Spec):
    """A complete mission: field, priority, team, links, partition, law and timing."""

    name: str = Field("scenario", max_length=128)
    description: str = Field("", max_length=MAX_TEXT)
    source: str = Field("", max_length=MAX_TEXT,
                        description="where in the dissertation it comes from")
    choices: str = Field("", max_length=MAX_TEXT,
                         description="choices made where the source only shows figures")
    field: FieldSpec
    density: DensitySpec = Field(default_factory=lambda: DensitySpec(kind="uniform"))
    agents: list[AgentSpec] = Field(min_length=1, max_length=MAX_AGENTS)
    placement: PlacementSpec = Field(default_factory=PlacementSpec)
    gains: GainsSpec = Field(default_factory=GainsSpec, description="defaults for agents")
    v_max: Positive = Field(2.0, description="default speed limit, m/s (A4.3)")
    links: list[LinkSpec] = Field(default_factory=list, max_length=MAX_LINKS)
    partition: PartitionSpec = Field(default_factory=PartitionSpec)
    controller: ControllerSpec = Field(default_factory=ControllerSpec)
    cost: CostChoice = Field(
        "auto", description="H's f_i: 'half' = 1/2 ||q-p||^2 [2.3], 'weighted' = "
        "alpha_i/h_i ||q-p||^2 [3.2, 4.8]; 'auto': weighted for mw / gmw, else half")
    dt: Positive = Field(0.05, le=10.0, description="step, s")
    t_final: Positive = Field(30.0, description="s")
    stop_threshold: NonNeg | None = Field(
        None, description="stop when |H(t_k) - H(t_k-1)| falls below this (Algorithm 1)")
    seed: int = Field(0, ge=0, le=2**63 - 1)
    report_times: list[NonNeg] = Field(default_factory=list, max_length=MAX_REPORT_TIMES,
                                       description="s")
    events: list[EventSpec] = Field(default_factory=list, max_length=MAX_EVENTS)
    monte_carlo: int | None = Field(None, ge=1, le=10_000,
                                    description="seeds a sweep of this preset runs by default")
    search: SearchSpec | None = Field(None, description="chapter 6 search mission (the "
                                      "agents are its service vehicles)")
    frame: FrameSpec = Field(default_factory=FrameSpec, description="the field in the lab's "
                             "map frame, for the agents' ROS 2 links")

    @field_validator("agents")
    @classmethod
    def _unique_ids(cls, agents: list[AgentSpec]) -> list[AgentSpec]:
        seen: set[str] = set()
        for i, a in enumerate(agents):
            name = a.id if a.id is not None else str(i)
            if name in seen:
                raise ValueError(f"agent id {name!r} appears twice")
            seen.add(name)
        return agents

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        n = len(self.agents)
        ids = self.agent_ids()
        vehicles: dict[tuple[Any, ...], str] = {}
        for aid, a in zip(ids, self.agents, strict=True):
            if a.ros2 is None:
                continue
            r = a.ros2
            where = r.vehicle
            if where in vehicles:  # one vehicle, two agents: commands would fight
                raise ValueError(f"agents {vehicles[where]!r} and {aid!r} link to the same "
                                 f"ROS 2 vehicle ({r.dialect} {r.namespace})")
            vehicles[where] = aid
        for k, link in enumerate(self.links):
            for end in (link.source, link.target):
                if isinstance(end, int) and not 0 <= end < n:
                    raise ValueError(f"links[{k}]: agent index {end} out of range 0..{n - 1}")
                if isinstance(end, str) and end not in ids:
                    raise ValueError(f"links[{k}]: unknown agent id {end!r}")
        for k, ev in enumerate(self.events):
            for name in ("alpha", "health"):
                vals = getattr(ev, name)
                if vals is not None and len(vals) != n:
                    raise ValueError(f"events[{k}].{name}: need {n} values, got {len(vals)}")
        sr = self.search
        if sr is not None and isinstance(sr.comm_range, list) and len(sr.comm_range) != n:
            raise ValueError(f"search.comm_range: need {n} ranges, got {len(sr.comm_range)}")
        if self.t_final / self.dt > 10_000_000:
            raise ValueError("t_final / dt: more than 10 million steps")
        return self

    def agent_ids(self) -> list[str]:
        return [a.id if a.id is not None else str(i) for i, a in enumerate(self.agents)]

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A copy with dotted-path overrides applied (``{"partition.kind": "gv"}``)."""
        data = self.model_dump(mode="json", by_alias=True)
        for path, value in overrides.items():
            _set_path(data, path, value)
        return parse_scenario(data)


def _set_path(data: dict, path: str, value: Any) -> None:
    """Set ``data`` at the dotted ``path``; ScenarioError naming the part that is wrong."""
    parts = path.split(".")
    node: Any = data
    for i, part in enumerate(parts):
        where = ".".join(parts[:i + 1])
        key: str | int
        if isinstance(node, list):
            # plain indices only: no "-1" (Python's from-the-end) and no 5,000-digit numbers
            if not (part.isascii() and part.isdigit() and len(part) < 10
                    and int(part) < len(node)):
                raise ScenarioError(f"{where}: no such list index (0..{len(node) - 1})")
            key = int(part)
        elif isinstance(node, dict) and part in node:
            key = part
        else:
            raise ScenarioError(f"{where}: no such field")
        if i == len(parts) - 1:
            node[key] = value
            return
        node = node[key]
        if node is None:
            raise ScenarioError(f"{where}: is unset, set the whole object")


def _format(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:5]:
        loc = ".".join(str(x) for x in err["loc"]) or "scenario"
        parts.append(f"{loc}: {err['msg']}")
    more = len(exc.errors()) - 5
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def parse_scenario(data: Any) -> Scenario:
    """Validate a mapping into a Scenario; raise ScenarioError naming the bad field."""
    if isinstance(data, Scenario):
        return data
    if not isinstance(data, dict):
        raise ScenarioError("scenario: expected a mapping at the top level")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format(exc)) from None


def parse_scenario_text(text: str, name: str) -> Scenario:
    """Validate JSON or YAML text into a Scenario; ScenarioError naming the bad field.

    ``name``: the format (``"json"`` or ``"yaml"``, :data:`sim.SCENARIO_FORMATS`) or a file
    name whose suffix gives it (``.yaml`` / ``.yml``: YAML, anything else JSON); messages
    about text that does not parse name it.
    """
    return parse_scenario(_parse_text(text, name))


def _text_format(name: str) -> ScenarioFormat:
    return "yaml" if name == "yaml" or name.endswith((".yaml", ".yml")) else "json"


def _parse_text(text: str, name: str) -> Any:
    """The mapping in JSON / YAML ``text`` (see :func:`parse_scenario_text` for ``name``)."""
    try:
        if _text_format(name) == "yaml":
            return _load_yaml(text, name)
        try:
            return json.loads(text, parse_constant=_reject_constant)
        except json.JSONDecodeError as exc:
            raise ScenarioError(f"{name}: not valid JSON ({exc})") from None
    except RecursionError:
        raise ScenarioError(f"{name}: nested too deeply") from None


def _load_yaml(text: str, name: str) -> Any:
    """Safe YAML without aliases: an alias repeats an anchored node, so aliases of aliases
    grow a few kilobytes of text into a document of millions of values (libyaml's loader
    where installed: a few times faster)."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _no_aliases(node, name)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{name}: not valid YAML ({exc})".replace("\n", " ")) from None
    finally:
        loader.dispose()


def _no_aliases(root: Any, name: str) -> None:
    """ScenarioError if a node of the composed YAML graph is reached twice (an alias: the
    composer hands out the anchored node itself), before anything is expanded."""
    seen: set[int] = set()
    todo = [root]
    while todo:
        node = todo.pop()
        if id(node) in seen:
            raise ScenarioError(f"{name}: YAML anchors and aliases (&name, *name) are not "
                                f"allowed; write the repeated part out")
        seen.add(id(node))
        if isinstance(node.value, list):  # sequence: nodes; mapping: (key, value) pairs
            for item in node.value:
                todo.extend(item if isinstance(item, tuple) else (item,))


def _reject_constant(name: str) -> float:
    raise ScenarioError(f"{name} is not allowed in a scenario")


def load_scenario(source: str | Path | dict) -> Scenario:
    """A Scenario from a mapping, a JSON / YAML file path, or a preset name."""
    if isinstance(source, dict):
        return parse_scenario(source)
    path = Path(source)
    if not path.exists():
        if str(source) in list_presets():
            return load_preset(str(source))
        raise ScenarioError(f"{source}: no such file or preset (see `covcon presets`)")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{source}: cannot read ({exc})") from None
    return parse_scenario_text(text, path.name)


def _preset_dir() -> Any:
    return resources.files("covcon.sim") / "presets"


def list_presets() -> list[str]:
    """Names of the built-in presets (one YAML file each in ``sim/presets``)."""
    names = [p.name[:-5] for p in _preset_dir().iterdir() if p.name.endswith(".yaml")]
    return sorted(names, key=_natural)


def _natural(name: str) -> tuple:
    import re

    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name))


def load_preset(name: str) -> Scenario:
    """The built-in preset ``name``; ScenarioError if there is none."""
    if name not in list_presets():
        raise ScenarioError(f"unknown preset {name!r}; known: {', '.join(list_presets())}")
    text = (_preset_dir() / f"{name}.yaml").read_text()
    data = _parse_text(text, f"{name}.yaml")
    base = data.pop("extends", None) if isinstance(data, dict) else None
    overrides = data.pop("overrides", None) if isinstance(data, dict) else None
    if base is not None:
        merged = load_preset(base).model_dump(mode="json", by_alias=True)
        merged.update(data)
        data = merged
    sc = parse_scenario(data)
    # ``overrides``: dotted-path edits of the merged scenario (a variant's few changes
    # inside a nested section, e.g. {"search.comm_range": 100})
    return sc.with_overrides(overrides) if overrides else sc

