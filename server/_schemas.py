"""The wire schema: pydantic models behind REST, OpenAPI, the WebSocket stream (and Zenoh).

Requests forbid unknown fields and reject NaN / infinity; every numeric field states its
unit. Responses mirror the engine's state.

Vocabularies are the engine's (``sim.PartitionKind``, ``sim.Mode``, ...) and the server's
(:mod:`server._vocab`: run statuses), never spelled out here. Where a request or response
carries one of the engine's scenario specs it is built from that spec: ``PeakIn`` is
``sim.PeakSpec``; ``PeakOut`` / ``GainsOut`` are the public (response) form of the peak and
gains specs, ``GainsPatch`` their update form (every field optional).
"""

from __future__ import annotations

import math
from types import GenericAlias
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from covcon import sim
from covcon.sim import Scenario

from ._vocab import RunStatus

# the engine has the same aliases in its scenario schema but does not export them
Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")]

MAX_STEPS_PER_REQUEST = 100_000


def _spec(model: type[BaseModel], name: str) -> type[BaseModel]:
    """The spec class of ``model``'s field ``name``."""
    tp = model.model_fields[name].annotation
    assert isinstance(tp, type) and issubclass(tp, BaseModel), tp
    return tp


#: the engine's gains spec (``sim`` does not export it by name: the type of
#: ``Scenario.gains``)
GainsSpec = _spec(Scenario, "gains")


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Out(BaseModel):
    model_config = ConfigDict(extra="ignore")


def _plain(tp: Any) -> Any:
    """``tp`` without its constraints (``Annotated`` metadata), inside tuples too."""
    if get_origin(tp) is Annotated:
        return _plain(get_args(tp)[0])
    if get_origin(tp) is tuple:
        return GenericAlias(tuple, tuple(_plain(a) for a in get_args(tp)))
    return tp


def _public(spec: type[BaseModel], name: str, doc: str) -> type[_Out]:
    """The response form of ``spec``: its fields, every one required and unconstrained
    (a response mirrors the engine's state)."""
    fields: dict[str, Any] = {k: (_plain(f.annotation), Field(description=f.description))
                              for k, f in spec.model_fields.items()}
    return create_model(name, __base__=_Out, __doc__=doc, __module__=__name__, **fields)


def _patch(spec: type[BaseModel], name: str, doc: str) -> type[_In]:
    """The update form of ``spec``: its fields with their constraints, every one optional
    (None or absent: unchanged)."""
    fields: dict[str, Any] = {}
    for k, f in spec.model_fields.items():
        tp: Any = Annotated[(f.annotation, *f.metadata)] if f.metadata else f.annotation
        fields[k] = (tp | None, Field(None, description=f.description))
    return create_model(name, __base__=_In, __doc__=doc, __module__=__name__, **fields)


# --- built from the engine's specs --------------------------------------------------------

class PeakIn(sim.PeakSpec):
    """One Gaussian priority peak (the engine's peak spec)."""


if TYPE_CHECKING:  # built when imported; a type checker sees plain models
    PeakOut = _Out
    GainsOut = _Out
    GainsPatch = _In
else:
    PeakOut = _public(sim.PeakSpec, "PeakOut", "One Gaussian priority peak.")
    GainsOut = _public(GainsSpec, "GainsOut", "An agent's controller gains.")
    GainsPatch = _patch(GainsSpec, "GainsPatch", "Gains to change (only those given).")


# --- requests ----------------------------------------------------------------------------

class RunCreate(_In):
    """Create a run from exactly one of a preset, an inline scenario or a stored scenario."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"preset": "ch4-s1", "seed": 0, "speed": 1.0}]})
    preset: str | None = Field(None, max_length=64)
    scenario: Scenario | None = None
    scenario_id: str | None = Field(None, max_length=64)
    seed: int | None = Field(None, ge=0, le=2**63 - 1, description="default: the scenario's")
    fleet: Name | None = Field(None, description="Zenoh key prefix covcon/<fleet> (default: "
                               "the run id)")
    speed: Positive | Literal["max"] = Field(
        1.0, description="simulated seconds per wall second; 'max': as fast as possible")
    start: bool = Field(False, description="start running at once")

    @model_validator(mode="after")
    def _one_source(self) -> RunCreate:
        given = [k for k in ("preset", "scenario", "scenario_id") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of preset, scenario or scenario_id")
        if isinstance(self.speed, float) and self.speed > 1000:
            raise ValueError("speed must be <= 1000")
        return self


class ScenarioUpload(_In):
    """A scenario to validate and store: the object itself, or a file's text."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"name": "my-field", "content": "field: {rectangle: [0, 0, 10, 10]}\n"
                      "agents: [{model: single}, {model: single}]\n", "format": "yaml"}]})
    name: str | None = Field(None, max_length=128)
    scenario: Scenario | None = None
    content: str | None = Field(None, max_length=2_000_000, description="JSON or YAML text")
    format: sim.ScenarioFormat = "yaml"

    @model_validator(mode="after")
    def _one(self) -> ScenarioUpload:
        if (self.scenario is None) == (self.content is None):
            raise ValueError("give exactly one of scenario or content")
        return self


class AgentPatch(_In):
    """Operator edits of one agent (only the fields given change)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"health": 0.5}, {"faulty": True, "delay": 0.5}]})
    health: Unit | None = Field(None, description="h in [0, 1]; 0 leaves the partition")
    alpha: Positive | None = Field(None, description="operating-cost coefficient")
    delay: NonNeg | None = Field(None, le=60.0, description="link delay of a faulty agent, s")
    faulty: bool | None = None
    source: sim.AgentSource | None = None
    body_radius: NonNeg | None = Field(None, le=1000.0, description="m")
    gains: GainsPatch | None = None
    ros2: sim.Ros2LinkSpec | None = Field(None, description="link the agent to a ROS 2 "
                                          "vehicle (it becomes external; docs/ros2.md)")
    clear_ros2: bool = Field(False, description="drop the agent's ROS 2 link (it stays "
                             "external; its vehicle gets the hold burst)")

    @model_validator(mode="after")
    def _ros2(self) -> AgentPatch:
        if self.ros2 is not None and (self.clear_ros2 or self.source == "simulated"):
            raise ValueError("ros2 links the agent to a real vehicle: not with clear_ros2 "
                             "or source simulated")
        return self


class LinkPut(_In):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"delay": 0.4}]})
    delay: NonNeg | None = Field(..., le=60.0, description="s; null clears the override")


class DensityPut(_In):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"peaks": [{"mean": [2, 2], "sigma": 1.0, "weight": 1.0}]}]})
    peaks: list[PeakIn] = Field(min_length=1, max_length=64)


class PartitionPut(_In):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"kind": "gv"}, {"comm_range": 3.0}]})
    kind: sim.PartitionKind | None = None
    comm_range: Positive | None = Field(None, description="m; send clear_comm_range to drop")
    clear_comm_range: bool = False
    limited: sim.LimitedKind | None = None
    uncertainty: bool | None = None


class ControllerPut(_In):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"law": "normalised"}, {"law": "source"}]})
    law: sim.LawKind = Field(description="'source': the source's laws, proportional to the "
                             "cell mass [3.11, 4.5, 6.8]; 'normalised': centroid-proportional "
                             "(Cortes et al. 2004)")


class StepRequest(_In):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"steps": 10}]})
    steps: int = Field(1, ge=1, le=MAX_STEPS_PER_REQUEST)


class SpeedPut(_In):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"speed": 2}]})
    speed: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] | Literal["max"] = Field(
        description="simulated seconds per wall second; 'max': as fast as possible")


class FramePut(sim.FrameSpec):
    """Where the field sits in the lab's map frame (the ROS 2 links' transform)."""

    model_config = ConfigDict(extra="forbid", frozen=True, json_schema_extra={
        "examples": [{"x": 1.5, "y": -2.0, "yaw": 1.5708, "convention": "enu"}]})


class ViewFollow(_In):
    """Which live run the 3D view draws: one run's id, or null for the newest live run."""

    run_id: Annotated[str, Field(min_length=1, max_length=64)] | None = None


MAX_SWEEP_RUNS = 10_000  #: grid points x seeds of one sweep


class SweepCreate(_In):
    """A sweep: every point of ``grid`` (the cartesian product of its values) once per
    seed, on the server's process pool or the Dask cluster of its settings
    (``--sweep-cluster``; a request never names one)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"preset": "ch3-s1", "count": 4, "overrides": {"t_final": 5}},
                     {"preset": "ch3-s1", "count": 2, "t_final": 5,
                      "grid": {"gains.k1": [1, 2, 4], "partition.kind": ["voronoi", "gv"]}}]})
    preset: str = Field(max_length=64)
    seeds: list[Annotated[int, Field(ge=0, le=2**31)]] | None = Field(None, min_length=1,
                                                                      max_length=1000)
    count: int | None = Field(None, ge=1, le=1000)
    overrides: dict[Annotated[str, Field(min_length=1, max_length=200)], Any] = Field(
        default_factory=dict, max_length=100, description="dotted scenario paths -> values")
    grid: dict[Annotated[str, Field(min_length=1, max_length=200)],
               Annotated[list[Any], Field(min_length=1, max_length=100)]] = Field(
        default_factory=dict, max_length=8,
        description="dotted scenario paths (as in overrides, applied after them) -> the "
                    "values to sweep; every combination runs once per seed")
    t_final: Positive | None = Field(None, le=1e6, description="s")
    jobs: int | None = Field(None, ge=1, le=64, description="worker processes of the pool "
                             "or of a local Dask cluster")

    @model_validator(mode="after")
    def _seeds(self) -> SweepCreate:
        if (self.seeds is None) == (self.count is None):
            raise ValueError("give exactly one of seeds or count")
        if self.seeds is not None and len(set(self.seeds)) != len(self.seeds):
            raise ValueError("seeds repeat")
        seeds = len(self.seeds) if self.seeds is not None else self.count or 0
        points = math.prod(len(values) for values in self.grid.values())
        if points * seeds > MAX_SWEEP_RUNS:
            raise ValueError(f"{points} grid points x {seeds} seeds: at most "
                             f"{MAX_SWEEP_RUNS} runs")
        return self


# --- responses ---------------------------------------------------------------------------

class RunOut(_Out):
    id: str
    name: str
    preset: str | None = None
    scenario_id: str | None = None
    seed: int
    fleet: str
    speed: str
    status: RunStatus
    epoch: int = 0
    t: float = Field(description="s")
    steps: int
    created: float = Field(description="unix time, s")
    updated: float
    parent: str | None = Field(None, description="a forked run's parent run (POST /fork)")
    parent_epoch: int | None = Field(None, description="the parent's epoch it was forked from")
    parent_step: int | None = Field(None, description="the parent's step it was forked at")


class AgentOut(_Out):
    id: str
    model: str
    p: tuple[float, float] = Field(description="m")
    z: float = Field(description="m")
    yaw: float = Field(description="rad")
    v: tuple[float, float] = Field(description="m/s")
    centroid: tuple[float, float] = Field(description="m")
    mass: float
    alpha: float
    health: float
    delay: float = Field(description="s")
    faulty: bool
    source: sim.AgentSource
    mode: sim.Mode
    last_seen: float | None = Field(None, description="unix time of the last external pose")
    body_radius: float
    uncertainty: float = Field(description="median over the agents i of the radius r_j^i "
                               "they hold for this agent j, m")
    command: tuple[float, float]
    gains: GainsOut
    link: AgentLinkOut | None = None


class AgentLinkOut(_Out):
    """How the console hears and commands one agent, and what the link has carried."""

    kind: Literal["simulated", "zenoh", "ros2"] = Field(
        description="simulated; zenoh: CovCon's JSON keys; ros2: ROS 2 topics on Zenoh")
    dialect: sim.Ros2Dialect | None = None
    profile: sim.Ros2Profile | None = None
    namespace: str | None = None
    pose_topic: str | None = Field(None, description="ROS topic (zenoh: the pose key)")
    cmd_topics: list[str] = Field(default_factory=list, description="ROS topics (zenoh: "
                                  "the cmd key)")
    age: float | None = Field(None, description="age of the newest accepted pose, s")
    accepted: int = Field(0, description="poses accepted")
    rejected: int = Field(0, description="samples rejected (GET /api/config: why)")
    sent: int = Field(0, description="commands / setpoints sent")


class LinkOut(_Out):
    source: str
    target: str
    delay: float = Field(description="s")


class PartitionOut(_Out):
    kind: sim.PartitionKind
    comm_range: float | None
    limited: str
    uncertainty: bool


class ControllerOut(_Out):
    kind: sim.ControllerKind
    law: sim.LawKind


class SearchVehicleOut(_Out):
    id: str
    p: list[float] = Field(description="[x, y], m")
    yaw: float = Field(description="heading, rad")
    plan: list[list[float]] = Field(
        description="look-ahead path [6.2]: the position, then the end of each step, m "
                    "(empty before the search starts)")


class SearchOut(_Out):
    """A chapter 6 mission's search side (null for plain coverage runs)."""

    vehicles: list[SearchVehicleOut]
    detected: list[bool] = Field(description="per target, latched")
    targets: list[list[float]] = Field(description="true target positions, m")
    regions: list[list[float]] = Field(description="a-priori regions [x0, y0, x1, y1], m")
    version: int = Field(description="search steps taken (the newest maps' version)")
    versions: list[int] = Field(description="map version each service vehicle holds")
    started: bool


class StateOut(_Out):
    run_id: str
    status: RunStatus
    t: float = Field(description="s")
    step: int
    H: float | None
    neutral_mass: float | None
    metrics: dict[str, float | None]
    agents: list[AgentOut]
    peaks: list[PeakOut]
    links: list[LinkOut]
    partition: PartitionOut
    controller: ControllerOut
    field: dict[str, Any]
    search: SearchOut | None = None
    frame: sim.FrameSpec | None = Field(None, description="the field in the lab's map frame")
    speed: float | Literal["max"] = Field(description="asked pace: simulated s per wall s")
    achieved_speed: float | None = Field(
        None, description="pace achieved over the last ~2 s of running (null: not running)")
    lag_s: float = Field(0.0, description="wall s the run is behind its asked pace since it "
                         "was last started or its speed changed (0 at speed max)")
    stepping: int = Field(0, description="steps still to take of a POST /step request")
    revision: int = Field(0, description="counts the states this server has published for "
                          "the run (a step, an edit, a command, a pace change): the same "
                          "revision is the same state, so a client fetches the cells again "
                          "only when it changes; it starts again from 0 on each server")
    density_version: int = Field(0, description="counts the changes of the run's priority "
                                 "(edited peaks, a scheduled density, a reset, a mission's "
                                 "newest maps): GET /density's version, fetched again only "
                                 "when it changes")


class EventOut(_Out):
    seq: int
    wall: float = Field(description="unix time, s")
    t: float = Field(description="run time, s")
    source: str
    kind: str
    body: dict[str, Any]
    epoch: int | None = Field(None, description="the run's epoch when it happened (null: "
                              "recorded by a server older than schema 2)")
    step: int | None = Field(None, description="the engine's step when it happened")


class ForkRequest(_In):
    """Where to fork a run: a stored step of one of its epochs."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"step": 200}]})
    step: int = Field(ge=0, le=2**62, description="the parent's stored step to fork at")
    epoch: int | None = Field(None, ge=0, le=2**62,
                              description="the parent's epoch (default: its newest)")


class FrameOut(StateOut):
    """A replayed frame (``GET /runs/{id}/frame``): the state of ``GET /state`` as the run
    showed it at that step, with what the console draws beside it."""

    epoch: int
    kept_every: int = Field(description="the stride (steps) at which the store kept the "
                            "trajectory around this step")
    events: list[EventOut] = Field(description="the events recorded at this step")
    cells: dict[str, Any] = Field(description="kind, agents (the ids of the cells' owners) "
                                  "and boundaries: the rings as GET /cells gives them "
                                  "(null: no cells)")
    density: dict[str, Any] | None = Field(None, description="with ?density=true: the "
                                           "priority grid as GET /density (no version)")
    maps: dict[str, Any] | None = Field(None, description="with ?maps=true: a mission's "
                                        "probability maps as GET /maps (no version)")


class ScenarioOut(_Out):
    id: str
    name: str
    created: float
    scenario: dict[str, Any] | None = None


class PresetOut(_Out):
    id: str
    name: str
    description: str
    agents: int
    kind: str
    t_final: float


class MeanStd(_Out):
    mean: float | None = Field(description="null where no run gave a value")
    std: float | None


class SweepPointOut(_Out):
    """One grid point's results over its runs ended so far."""

    point: int = Field(description="index in the grid's cartesian order (first path "
                       "slowest)")
    values: dict[str, Any] = Field(description="grid path -> this point's value")
    runs: int = Field(description="successful runs")
    failed: int
    metrics: dict[str, MeanStd] = Field(description="each numeric summary field (H_final, "
                                        "min_pairwise_distance, ...) over the runs")
    H_at_times: dict[str, MeanStd] = Field(description="report time (s) -> H")
    mean: dict[str, list[float]] | None = Field(
        None, description="t (s), mean_H, std_H (at most 500 samples)")


class SweepOut(_Out):
    id: str
    preset: str
    status: Literal["queued", "running", "finished", "failed", "cancelled", "interrupted"] = (
        Field(description="queued: waiting for a running sweep to end (max_sweeps); "
              "cancelled: by POST /cancel or the server shutting down (error says which); "
              "interrupted: the server died while it was open"))
    total: int = Field(description="runs: grid points x seeds")
    done: int
    failed: int = Field(0, description="runs that raised (their error is in results)")
    progress: float
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    results: list[dict[str, Any]] = Field(
        default_factory=list, description="one row per run ended (so far): point, grid "
        "(its values), seed, the run's summary fields, error")
    points: list[SweepPointOut] = Field(default_factory=list,
                                        description="per grid point results (so far)")
    mean: dict[str, list[float]] | None = Field(
        None, description="t (s), mean_H, std_H over every run, for a sweep of one point")
    error: str | None = None


class DatabaseOut(_Out):
    """The database on disk and the retention policy's caps (docs/storage.md)."""

    bytes: int = Field(description="bytes on disk: the file and its write-ahead log")
    file_bytes: int
    wal_bytes: int
    used_bytes: int | None = Field(description="bytes the data fills (the rest are free "
                                   "pages later writes reuse), as of the last retention "
                                   "pass; null before one")
    cap_bytes: int | None = Field(description="the policy's cap on the data of the whole "
                                  "file (null: none)")
    run_cap_bytes: int | None = Field(description="the policy's cap on one run's steps "
                                      "(null: none)")
    retention: bool = Field(description="whether the server applies the policy")
    passes: int = Field(description="retention passes since the server started")
    longest_hold_ms: float = Field(description="the longest a retention transaction held "
                                   "the writer's lock, ms")
    transactions: int = Field(description="retention delete transactions since the server "
                              "started")
    slow_holds: int = Field(description="those of them that held the lock over 20 ms")


class HealthOut(_Out):
    status: Literal["ok"]
    version: str
    db: DatabaseOut | None = Field(None, description="null for an in-memory database")


class PartitionKindOut(_Out):
    name: sim.PartitionKind
    label: str
    equation: str = Field(description="the source's definition, e.g. [2.1]")
    weighted: bool = Field(description="cells from the agents' weights (operating costs, "
                                       "health): the kind takes weights")
    guaranteed: bool = Field(description="cells from uncertainty discs, with neutral regions: "
                                         "the kind takes radii")
    certain: sim.PartitionKind = Field(description="the same rule without discs (H is "
                                                   "measured on it)")


class ModelOut(_Out):
    name: sim.ModelName
    command: sim.CommandKind = Field(description="what the model's planar command is")
    airborne: bool = Field(description="a UAV: it flies at an altitude")
    agent: bool = Field(description="offered by covcon agent / covcon swarm (--model)")


class ChoiceOut(_Out):
    name: str
    label: str


class Ros2ProfileOut(_Out):
    """A kind of ROS 2 vehicle (docs/ros2.md)."""

    name: sim.Ros2Profile
    pose_types: list[sim.Ros2PoseType] = Field(description="the pose messages it reads "
                                                "(first: the default)")
    setpoints: list[sim.Ros2Setpoint] = Field(description="the setpoints it sends")
    rate_hz: float = Field(description="setpoints (hold included) per second")
    airborne: bool
    convention: sim.MapConvention = Field(description="its messages' axes")


class VocabularyOut(_Out):
    """Every choice the console offers, from the registries that define them."""

    partition_kinds: list[PartitionKindOut]
    laws: list[ChoiceOut]
    controllers: list[sim.ControllerKind]
    limited: list[sim.LimitedKind]
    models: list[ModelOut]
    speeds: list[float | Literal["max"]] = Field(description="paces offered, simulated s "
                                                             "per wall s; any in (0, max_speed] "
                                                             "is accepted")
    max_speed: float
    statuses: list[RunStatus]
    ros2_profiles: list[Ros2ProfileOut] = Field(default_factory=list)
    ros2_dialects: list[sim.Ros2Dialect] = Field(default_factory=list)
    ros2_distros: list[sim.Ros2Distro] = Field(default_factory=list)


class ViewOut(_Out):
    enabled: bool = Field(description="false when the server runs without the 3D view")
    viser_url: str | None
    following: str | None = Field(description="the run asked for (null: the newest live)")
    run_id: str | None = Field(description="the run drawn now")
    read_only: bool = Field(description="the view offers no edits (a token is set, or the "
                            "server listens beyond loopback)")


class ConfigOut(_Out):
    version: str
    versions: dict[str, str]
    api_url: str
    console_url: str
    viser_url: str | None
    zenoh: dict[str, Any]
    db: str | None = Field(description="the database file; null for a client without the "
                           "token (when one is set)")
    auth: bool


# --- Zenoh payloads (key space in docs/zenoh.md) ----------------------------------------

Vec3 = tuple[Finite, Finite, Finite]


class ZPose(_In):
    """``covcon/<fleet>/agents/<id>/pose``, vehicle -> console (JSON)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"seq": 12, "t": 1767225600.25, "p": [2.0, 3.5, 0.0], "yaw": 0.3,
                      "v": [0.1, 0.0, 0.0]}]})
    seq: int = Field(ge=0, le=2**63 - 1, description="per-sender counter; older ones are "
                     "dropped")
    t: Finite = Field(description="sender clock when the pose was measured, unix time, s")
    p: Vec3 = Field(description="position x, y, z, m")
    yaw: Finite = Field(0.0, description="heading, rad")
    v: Vec3 | None = Field(None, description="velocity, m/s")
    session: str | None = Field(None, max_length=64, description="the sender's Zenoh "
                                "session id (zid): a new one is a restarted vehicle, whose "
                                "seq may start again from 0")


class ZCmd(_Out):
    """``covcon/<fleet>/agents/<id>/cmd``, console -> vehicle, >= 10 Hz, reliable.
    A vehicle obeys ``track`` only while ``(epoch, step, run_t)`` keeps advancing (a frozen
    engine behind fresh ``t`` stamps must not keep it moving) and ``hold`` always; it drops a
    ``seq`` <= the last one it applied unless it has applied none for its watchdog (1 s): a
    restarted console counts from 0 again. The console sends ``hold`` while the run is not
    running or its worker is stalled (its thread died, or no step for the hold timeout), and
    a burst of ``hold`` (at least 5, over 0.25 s) before an agent's commands end (run
    stopped, finished or reset, agent no longer external, console shut down).
    """

    seq: int = Field(ge=0, description="per-agent counter of this run on this console")
    t: Finite = Field(description="console clock, unix time, s")
    step: int = Field(ge=0, description="the run's step number when sent")
    run_t: Finite = Field(description="the run's engine time when sent, s")
    epoch: int = Field(ge=0, description="the run's reset epoch (+1 at each reset)")
    mode: sim.Mode = Field(description="hold: stop where you are")
    target: Vec3 = Field(description="the agent's centroid (z: its altitude), m")
    u: list[Finite] = Field(description="the coverage law's command for the vehicle model: "
                            "velocity (m/s), acceleration (m/s^2) or unicycle [v, w]")
    u_kind: sim.CommandKind
    v_max: Finite = Field(description="speed bound, m/s")


class ZAgentState(_Out):
    """``covcon/<fleet>/agents/<id>/state``, console -> all: the engine's view of one agent."""

    id: str
    seq: int
    t: float = Field(description="run time, s")
    wall: float = Field(description="console clock, unix time, s")
    p: tuple[float, float, float] = Field(description="m")
    yaw: float
    centroid: tuple[float, float]
    mass: float
    weight: float = Field(description="MW weight w = sqrt(h / alpha)")
    radius: float = Field(description="median uncertainty radius the others hold, m")
    mode: sim.Mode
    source: sim.AgentSource
    age: float | None = Field(None, description="age of the newest external pose, s")
    skew: bool = Field(False, description="the sender's clock is ahead of the console's")
    alive: bool | None = Field(None, description="liveliness token present (external only)")
    cell: list[tuple[float, float]] | None = Field(None, description="cell outline when "
                                                   "the partition is exact")


class ZWorldAgent(_Out):
    """One agent in ``world``: the fields of the run's state (``AgentOut``) a display needs."""

    id: str
    p: tuple[float, float] = Field(description="m")
    z: float = Field(description="m")
    yaw: float = Field(description="rad")
    centroid: tuple[float, float] = Field(description="m")
    mass: float
    mode: sim.Mode
    source: sim.AgentSource
    uncertainty: float = Field(description="median uncertainty radius the others hold, m")


class ZWorld(_Out):
    """``covcon/<fleet>/world`` (about 2 Hz): a run-level snapshot for displays, from the
    same state as ``GET /api/runs/{id}/state``."""

    run_id: str
    fleet: str
    status: RunStatus
    t: float = Field(description="run time, s")
    step: int
    H: float | None
    agents: list[ZWorldAgent]
    field: dict[str, Any]
    peaks: list[PeakOut]
    search: SearchOut | None = None


class DensityOut(_Out):
    """The run's priority phi sampled for drawing (a heat map)."""

    run_id: str
    version: int = Field(description="the state's density_version this is of")
    kind: str = Field(description="the density's class: GaussianMixture, Uniform, "
                      "GridDensity (a mission's priority from its newest maps [6.7])")
    extent: list[float] = Field(min_length=4, max_length=4,
                                description="x0, y0, x1, y1, m: the field's bounding box")
    shape: list[int] = Field(min_length=2, max_length=2,
                             description="ny, nx (square pixels, the longer side `pixels`)")
    values: list[list[float | None]] = Field(
        description="phi at each pixel's centre, row 0 at y0; null outside the field or in "
                    "an obstacle")
    max: float = Field(description="the largest value (0 when every pixel is 0 or null)")


class MapsOut(_Out):
    """A chapter 6 mission's probability maps summed over the real targets (``ZMaps``'s
    fields, by REST)."""

    run_id: str
    version: int | None = Field(None, description="search steps taken (the maps' version)")
    extent: list[float] = Field(min_length=4, max_length=4, description="x0, y0, x1, y1, m")
    shape: list[int] = Field(min_length=2, max_length=2, description="ny, nx")
    values: list[list[float]] = Field(
        description="sum over the real targets of P(target in cell), row 0 at y0")


class ZMaps(_Out):
    """``covcon/<fleet>/maps`` (chapter 6 missions): the summed probability maps."""

    run_id: str
    version: int | None = Field(None, description="search steps taken (the maps' version)")
    extent: tuple[float, float, float, float] = Field(description="x0, y0, x1, y1, m")
    shape: tuple[int, int] = Field(description="ny, nx")
    values: list[list[float]] = Field(
        description="sum over the real targets of P(target in cell), row 0 at y0")


class ZScenario(_Out):
    """Reply of the queryable ``covcon/<fleet>/scenario``: what a distributed agent needs."""

    run_id: str
    fleet: str
    seed: int
    status: RunStatus
    scenario: dict[str, Any]
    ids: list[str]
    positions: list[tuple[float, float]] = Field(description="the engine's current ones")
    hold_timeout: float = Field(description="s")


ZENOH_MODELS: dict[str, type[BaseModel]] = {
    "covcon/<fleet>/agents/<id>/pose": ZPose, "covcon/<fleet>/agents/<id>/cmd": ZCmd,
    "covcon/<fleet>/agents/<id>/state": ZAgentState, "covcon/<fleet>/world": ZWorld,
    "covcon/<fleet>/maps": ZMaps, "covcon/<fleet>/scenario": ZScenario}
