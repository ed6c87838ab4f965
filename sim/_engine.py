"""The coverage engine: a pure, deterministic step over frozen state and parameters.

``step(state, inputs, params, rng) -> state`` performs one synchronous round of the
source's distributed algorithm (Algorithms 1 and 2, section 4): every agent

1. receives the others' positions over its links, each with that link's delay
   (tau = d dt, A4.1-A4.2), and updates its information vector D^i = [p_i, (p_j^i, r_j^i)]
   with r_j^i = v_max,j * tau_j^i (its own position exact);
2. builds its own cell from D^i (Voronoi, MW, guaranteed or guaranteed-MW, optionally
   r-limited) and takes its mass and centroid;
3. applies its coverage law (or the navigation-function law of chapter 5);

then every vehicle model integrates its command over dt. Agents that see the same
information share one partition, so a fault-free team costs one partition per step (the
cells of step 2: :mod:`sim._views`; a run keeps what they reuse in a :class:`StepCache`).

Operators change a run *between* steps by replacing ``params`` (see the ``with_*``
helpers) or with :func:`add_agent` / :func:`remove_agent`; nothing here mutates.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import _vehicles as veh
from ._cells import Cells
from ._control import coverage_command, hold_command
from ._density import Density, GaussianMixture
from ._field import Field
from ._navigation import navigation_commands
from ._partition import (
    DEFAULT_RESOLUTION,
    PARALLEL_CELLS,
    PARALLEL_VIEWS,
    coverage_cost,
    partition,
)
from ._views import StepCache, Views, cells_for_views, link_reach, mw_weights
from ._vocab import (
    LAW_KINDS,
    LIMITED_KINDS,
    MODES,
    PARTITION_KINDS,
    ControllerKind,
    CostKind,
    LawKind,
    LimitedKind,
    Mode,
    PartitionKind,
    partition_traits,
)

__all__ = [
    "AgentParams",
    "Gains",
    "Inputs",
    "Observation",
    "Params",
    "Pose",
    "SimState",
    "StepCache",
    "add_agent",
    "initial_state",
    "mw_weights",
    "observe",
    "remove_agent",
    "step",
    "warm_up",
    "with_poses",
]


@dataclass(frozen=True)
class Gains:
    """Controller gains of one agent."""

    k1: float = 1.0  #: position gain k1 [2.16, 3.11, 4.5, 4.11, 6.8]
    k2: float = 1.0  #: damping gain k2, 1/s
    kv: float = 3.0  #: unicycle speed gain k_v, 1/s [2.21]
    kw: float = 6.0  #: unicycle turn gain k_w, 1/s [2.21]
    nav: float = 1.0  #: navigation-function gain alpha [5.7]

    def __post_init__(self) -> None:
        for name in ("k1", "kv", "kw", "nav"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"gains.{name} must be finite and > 0, got {v!r}")
        if not (math.isfinite(self.k2) and self.k2 >= 0):
            raise ValueError(f"gains.k2 must be finite and >= 0, got {self.k2!r}")


@dataclass(frozen=True)
class AgentParams:
    """What an operator can set for one agent (all SI units)."""

    id: str
    model: veh.VehicleModel
    alpha: float = 1.0  #: operating-cost coefficient alpha_i [3.2]
    health: float = 1.0  #: health factor h_i in [0, 1] [4.8]; 0: out of the partition, holds
    body_radius: float = 0.0  #: collision radius, m
    v_max: float = 2.0  #: speed bound used for uncertainty radii r = v_max * age (A4.3), m/s
    gains: Gains = field(default_factory=Gains)
    faulty: bool = False  #: every link of this agent is delayed by ``delay``, both ways
    delay: float = 0.0  #: s
    external: bool = False  #: pose supplied by the caller each step (a real vehicle)
    mode: Mode = "track"  #: "hold": stays put and leaves the partition
    #: this agent's communication range, m (None: ``Params.comm_range``); agents i and j
    #: hear each other within min(r_i, r_j) and i's r-limited cell is clipped to r_i / 2
    comm_range: float | None = None

    def __post_init__(self) -> None:
        if self.comm_range is not None and not (math.isfinite(self.comm_range)
                                                and self.comm_range > 0):
            raise ValueError(f"agent {self.id}: comm_range must be finite and > 0")
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise ValueError(f"agent {self.id}: alpha must be finite and > 0")
        if not (math.isfinite(self.health) and 0 <= self.health <= 1):
            raise ValueError(f"agent {self.id}: health must be in [0, 1]")
        for name in ("body_radius", "delay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"agent {self.id}: {name} must be finite and >= 0")
        if not (math.isfinite(self.v_max) and self.v_max > 0):
            raise ValueError(f"agent {self.id}: v_max must be finite and > 0")
        if self.mode not in MODES:
            raise ValueError(f"agent {self.id}: mode must be 'track' or 'hold'")

    @property
    def active(self) -> bool:
        """Takes part in the partition (tracking, health > 0)."""
        return self.mode == "track" and self.health > 0


@dataclass(frozen=True)
class Params:
    """Everything the step needs besides the state; replace it to apply operator edits.

    links: extra delayed directed links ``((source_id, target_id), delay_s)``: ``target``
    hears ``source`` with that age. Delays round to whole steps (A4.2).
    cost: "half" (f = 1/2 ||q - p||^2 [2.3]) or "weighted" (f = alpha_i / h_i ||q - p||^2
    [3.2, 4.8]).
    law: the coverage law of acceleration-commanded agents: "source", proportional to the
    cell mass [3.11, 4.5, 6.8], or "normalised" (Cortes et al. 2004, docs/model.md A11; see
    :mod:`sim._control`). Single integrators, unicycles and the navigation law are the
    same under both.
    densities: optional per-agent priorities ``(N,)`` (chapter 6: each service vehicle
    covers with the priority of the newest probability maps it has heard). Agent i builds
    its cell with ``densities[i]``; agents holding the same density *object* share one
    partition. ``density`` stays the reference priority the metric H is measured with.
    None: every agent uses ``density``.
    """

    field: Field
    density: Density
    agents: tuple[AgentParams, ...]
    dt: float
    kind: PartitionKind = "voronoi"
    comm_range: float | None = None
    limited: LimitedKind = "clip"
    uncertainty: bool = True
    resolution: int | None = None
    controller: ControllerKind = "coverage"
    r_col: float = 0.8
    nav_k: float = 1.0
    cost: CostKind = "half"
    law: LawKind = "source"
    links: tuple[tuple[tuple[str, str], float], ...] = ()
    densities: tuple[Density, ...] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError("dt must be finite and > 0")
        if self.law not in LAW_KINDS:
            raise ValueError(f"law must be one of {', '.join(LAW_KINDS)}, got {self.law!r}")
        if self.densities is not None and len(self.densities) != len(self.agents):
            raise ValueError(f"densities: need one per agent ({len(self.agents)}), got "
                             f"{len(self.densities)}")
        ids = [a.id for a in self.agents]
        if len(set(ids)) != len(ids):
            raise ValueError("agent ids must be unique")
        known = set(ids)
        for (src, dst), delay in self.links:
            if src not in known or dst not in known:
                raise ValueError(f"link {src}->{dst}: unknown agent")
            if not (math.isfinite(delay) and delay >= 0):
                raise ValueError(f"link {src}->{dst}: delay must be finite and >= 0")
        if self.comm_range is not None and not (math.isfinite(self.comm_range)
                                                and self.comm_range > 0):
            raise ValueError("comm_range must be finite and > 0")
        if self.controller == "navigation":
            bad = [a.id for a in self.agents if a.model.command == "unicycle"]
            if bad:
                raise ValueError(f"the navigation law needs holonomic models; {bad[0]} is a "
                                 f"unicycle")

    # --- derived, cached per (immutable) instance ---------------------------------------
    @cached_property
    def index(self) -> dict[str, int]:
        return {a.id: i for i, a in enumerate(self.agents)}

    @cached_property
    def delay_steps(self) -> np.ndarray | None:
        """``(N, N)`` int: d[i, j] = steps of age with which agent i hears j; None if all 0."""
        if not self.links and not any(a.faulty and a.delay > 0 for a in self.agents):
            return None  # no (N, N) array for a fault-free team
        n = len(self.agents)
        sec = np.zeros((n, n))
        for j, a in enumerate(self.agents):
            if a.faulty and a.delay > 0:
                sec[:, j] = np.maximum(sec[:, j], a.delay)
                sec[j, :] = np.maximum(sec[j, :], a.delay)
        for (src, dst), delay in self.links:
            sec[self.index[dst], self.index[src]] = delay
        np.fill_diagonal(sec, 0.0)
        if not sec.any():
            return None
        return np.rint(sec / self.dt).astype(np.int64)

    @cached_property
    def agent_ranges(self) -> np.ndarray | None:
        """``(N,)`` each agent's communication range, m (inf: none) when some agent has one
        of its own (``AgentParams.comm_range``); None when all share ``comm_range``."""
        if all(a.comm_range is None for a in self.agents):
            return None
        shared = math.inf if self.comm_range is None else self.comm_range
        return np.array([shared if a.comm_range is None else a.comm_range
                         for a in self.agents])

    @cached_property
    def arrays(self) -> dict[str, np.ndarray]:
        a = self.agents
        return {
            "alpha": np.array([x.alpha for x in a]),
            "health": np.array([x.health for x in a]),
            "v_max": np.array([x.v_max for x in a]),
            "radius": np.array([x.body_radius for x in a]),
            "k1": np.array([x.gains.k1 for x in a]),
            "k2": np.array([x.gains.k2 for x in a]),
            "kv": np.array([x.gains.kv for x in a]),
            "kw": np.array([x.gains.kw for x in a]),
            "nav": np.array([x.gains.nav for x in a]),
            "active": np.array([x.active for x in a], dtype=bool),
        }

    @property
    def cost_coefficient(self) -> np.ndarray:
        """a_i with f_i = a_i ||q - p_i||^2 in H."""
        if self.cost == "half":
            return np.full(len(self.agents), 0.5)
        ar = self.arrays
        with np.errstate(divide="ignore"):
            return ar["alpha"] / ar["health"]

    @property
    def cell_kind(self) -> PartitionKind:
        """The partition the cells are built with: without uncertainty discs the guaranteed
        partitions are the plain ones, gv -> voronoi [4.3], gmw -> mw [4.9]."""
        if self.uncertainty:
            return self.kind
        return partition_traits(self.kind).certain

    # --- edits ----------------------------------------------------------------------------
    def with_agent(self, agent_id: str, **changes: Any) -> Params:
        """A copy with one agent's fields changed (``health=0.5``, ``gains=Gains(...)``)."""
        i = self._require(agent_id)
        agents = list(self.agents)
        agents[i] = replace(agents[i], **changes)
        return replace(self, agents=tuple(agents))

    def with_link(self, source: str, target: str, delay: float | None) -> Params:
        """A copy with the directed link's delay set (``None`` clears the override)."""
        self._require(source)
        self._require(target)
        links = tuple(x for x in self.links if x[0] != (source, target))
        if delay is not None:
            links = (*links, ((source, target), float(delay)))
        return replace(self, links=links)

    def _require(self, agent_id: str) -> int:
        try:
            return self.index[agent_id]
        except KeyError:
            raise KeyError(f"unknown agent {agent_id!r}") from None


@dataclass(frozen=True)
class Pose:
    """A pose supplied by the caller for an external agent."""

    p: tuple[float, float]  #: planar position, m
    yaw: float | None = None  #: heading, rad
    v: tuple[float, float] | None = None  #: planar velocity, m/s
    z: float | None = None  #: altitude, m
    #: age of the pose when the step uses it, s (now - sender's timestamp). The other
    #: agents hold this agent as a disc of radius v_max * age in guaranteed partitions
    #: (A4.3 with real delays instead of whole steps); 0: fresh.
    age: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.age) and self.age >= 0):
            raise ValueError(f"pose age must be finite and >= 0, got {self.age!r}")


@dataclass(frozen=True)
class Inputs:
    """Per-step inputs from outside the engine: poses of external agents by id."""

    poses: Mapping[str, Pose] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Observation:
    """What the engine computed at one instant (arrays are ``(N, ...)`` in agent order).

    centroid, mass: each agent's own cell from its own information (C_i = p_i, M_i = 0 for
    held or zero-health agents); radius ``(N, N)``: r_j^i of agent i's view of j (None when
    no link is delayed); command ``(N, 2)``: the planar command of each agent's model.
    metrics: name -> float (see :data:`METRICS`). heard ``(N, N, 2)``, heard_k ``(N, N)``:
    what each agent knows of the others after this instant's exchange (``Params.limited``
    "heard"; see :class:`SimState`), None otherwise.
    """

    t: float
    positions: np.ndarray
    centroid: np.ndarray
    mass: np.ndarray
    command: np.ndarray
    metrics: Mapping[str, float]
    cells: Cells | None = None
    radius: np.ndarray | None = None
    heard: np.ndarray | None = None
    heard_k: np.ndarray | None = None


METRICS = (
    "H", "mean_centroid_error", "max_centroid_error", "min_pairwise_distance", "collisions",
    "obstacle_intrusions", "neutral_mass", "kinetic_energy", "lyapunov",
)
"""Per-step metrics: H on the conventional (MW-)Voronoi of the true positions with the
scenario's cost (Figs. 4.8, 4.10); centroid errors ||p_i - C_i|| over tracking agents; the
smallest distance between agents; colliding pairs (distance < r_i + r_j of body radii);
agents whose body overlaps an obstacle; the mass no agent covers (total - sum M_i, >= 0);
sum of kinetic energies; and sum_i [k1_i H_i + 1/2 |v_i|^2] over the agents' own cells
([3.12]; k_v,i H_i for unicycles [2.23], k1_i H_i for single integrators). Under the
normalised law an acceleration-commanded agent's term is k1_i H_i + 1/2 M_i |v_i|^2: its
derivative is -k2 M_i |v_i|^2 + 1/2 (dM_i/dt) |v_i|^2, so it is non-increasing only up to
that last term (third order in the speeds: cells gain and lose mass as agents move); no
strict Lyapunov function of that law is known."""


@dataclass(frozen=True, eq=False)
class _Group:
    model: veh.VehicleModel
    index: np.ndarray  # (n_g,) agent indices into params.agents
    state: veh.AgentBatch


@dataclass(frozen=True, eq=False)
class SimState:
    """The engine's state at time ``t`` (step ``k``).

    groups: the vehicles, batched per model; history ``(D + 1, N, 2)``: true planar
    positions at t_k, t_k-1, ... (newest first), long enough for the largest link delay;
    last: the observation the previous step acted on (None before the first step).
    heard ``(N, N, 2)`` and heard_k ``(N, N)`` (``Params.limited`` "heard" only): where
    agent i last heard agent j, m, and the step that position is from; None until the
    first step with that reading (then everyone starts knowing everyone's position).
    """

    t: float
    k: int
    ids: tuple[str, ...]
    groups: tuple[_Group, ...]
    history: np.ndarray
    last: Observation | None = None
    heard: np.ndarray | None = None
    heard_k: np.ndarray | None = None

    def _column(self, getter: str) -> np.ndarray:
        n = len(self.ids)
        first = getattr(self.groups[0].model, getter)(self.groups[0].state)
        out = np.zeros((n, *first.shape[1:]))
        for g in self.groups:
            out[g.index] = getattr(g.model, getter)(g.state)
        return out

    @property
    def altitude_setpoints(self) -> np.ndarray:
        """``(N,)`` altitude set-points, m: the UAVs' altitude hold's, the current altitude
        of every other agent."""
        out = self.altitudes
        for g in self.groups:
            z_ref = getattr(g.state, "z_ref", None)
            if z_ref is not None:
                out[g.index] = z_ref
        return out

    @property
    def positions(self) -> np.ndarray:
        """Planar positions ``(N, 2)``, m."""
        return self._column("position")

    @property
    def velocities(self) -> np.ndarray:
        """Planar velocities ``(N, 2)``, m/s."""
        return self._column("velocity")

    @property
    def altitudes(self) -> np.ndarray:
        """Altitudes ``(N,)``, m."""
        return self._column("altitude")

    @property
    def headings(self) -> np.ndarray:
        """Headings ``(N,)``, rad."""
        return self._column("heading")

    @property
    def kinetic_energy(self) -> np.ndarray:
        """Per-agent kinetic energy ``(N,)``, J."""
        return self._column("kinetic_energy")


def _model_key(model: veh.VehicleModel) -> object:
    return model  # frozen dataclasses: equal parameters batch together


def _regroup(agents: tuple[AgentParams, ...], batches: list[tuple[int, veh.AgentBatch]]
             ) -> tuple[_Group, ...]:
    """Batch single-agent states by model (stable agent order inside each batch)."""
    by: dict[object, list[int]] = {}
    for i, a in enumerate(agents):
        by.setdefault(_model_key(a.model), []).append(i)
    lookup = dict(batches)
    groups = []
    for idx in by.values():
        model = agents[idx[0]].model
        state = veh.concat_states(*[lookup[i] for i in idx])
        groups.append(_Group(model=model, index=np.array(idx, dtype=np.int64), state=state))
    return tuple(groups)


def _split(state: SimState) -> list[tuple[int, veh.AgentBatch]]:
    out = []
    for g in state.groups:
        for r, i in enumerate(g.index):
            out.append((int(i), veh.with_agents(g.state, [r])))
    return out


def initial_state(params: Params, positions: np.ndarray, altitudes: np.ndarray | None = None,
                  headings: np.ndarray | None = None, altitude_refs: np.ndarray | None = None,
                  t0: float = 0.0) -> SimState:
    """The state at ``t0`` with agents at ``positions (N, 2)`` (validated against the field).

    altitudes, headings, altitude_refs ``(N,)``: initial z (m), yaw (rad) and, for UAVs,
    the altitude set-point (default: the initial altitude, i.e. hovering).
    """
    p = np.array(positions, dtype=np.float64)
    n = len(params.agents)
    if p.shape != (n, 2):
        raise ValueError(f"positions must have shape ({n}, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("positions contain NaN or infinity")
    params.field.validate_positions(p)
    z = np.zeros(n) if altitudes is None else np.asarray(altitudes, dtype=np.float64)
    yaw = np.zeros(n) if headings is None else np.asarray(headings, dtype=np.float64)
    zr = z if altitude_refs is None else np.asarray(altitude_refs, dtype=np.float64)
    batches = [(i, _initial(a.model, p[i:i + 1], z[i:i + 1], yaw[i:i + 1], zr[i:i + 1]))
               for i, a in enumerate(params.agents)]
    return SimState(t=float(t0), k=0, ids=tuple(a.id for a in params.agents),
                    groups=_regroup(params.agents, batches), history=p[None].copy())


def _initial(model: veh.VehicleModel, p: np.ndarray, z: np.ndarray, yaw: np.ndarray,
             z_ref: np.ndarray) -> veh.AgentBatch:
    setpoint = {"z_ref": z_ref} if model.airborne else {}  # UAVs hold an altitude set-point
    return model.initial_state(p, z=z, yaw=yaw, **setpoint)


# --- one step ------------------------------------------------------------------------------

def _apply_poses(state: SimState, params: Params, inputs: Inputs) -> SimState:
    if not inputs.poses:
        return state
    at: dict[int, Pose] = {}
    for agent_id, pose in inputs.poses.items():
        i = params._require(agent_id)
        if not params.agents[i].external:
            raise ValueError(f"agent {agent_id!r} is not external; its pose is simulated")
        vals = [*pose.p, *(pose.v or (0.0, 0.0)), pose.yaw or 0.0, pose.z or 0.0]
        if not all(math.isfinite(x) for x in vals):
            raise ValueError(f"pose of {agent_id!r} contains NaN or infinity")
        at[i] = pose
    pts = np.array([pose.p for pose in at.values()], dtype=np.float64)
    if not np.all(params.field.contains(pts)):  # one vectorised test; name the culprit
        for i, pose in at.items():
            params.field.validate_positions(np.array([pose.p]),
                                            what=f"pose of {params.agents[i].id}")
    groups = list(state.groups)
    for gi, g in enumerate(groups):
        rows = [(r, at[int(i)]) for r, i in enumerate(g.index) if int(i) in at]
        if rows:
            groups[gi] = replace(g, state=_set_poses(g.state, rows))
    return replace(state, groups=tuple(groups))


def _column(batch: veh.AgentBatch, name: str) -> np.ndarray:
    """Field ``name`` of a state batch. The state classes have different fields (all have
    ``p`` and ``z``), so code generic over them checks ``__dataclass_fields__`` first."""
    return getattr(batch, name)


def _set_poses(batch: veh.AgentBatch, rows: list[tuple[int, Pose]]) -> veh.AgentBatch:
    """A copy of ``batch`` with some agents' poses replaced (fields the model has)."""
    names = set(batch.__dataclass_fields__)
    yaw_key = "theta" if "theta" in names else "yaw" if "yaw" in names else None
    p = np.array(_column(batch, "p"))
    changes: dict[str, np.ndarray] = {"p": p}
    yaw = np.array(_column(batch, yaw_key)) if yaw_key else None
    v = (np.array(_column(batch, "v"))
         if "v" in names and np.ndim(_column(batch, "v")) == 2 else None)
    z = np.array(_column(batch, "z")) if "z" in names else None
    for row, pose in rows:
        p[row] = pose.p
        if pose.yaw is not None and yaw is not None:
            yaw[row] = pose.yaw
        if pose.v is not None and v is not None:
            v[row] = pose.v
        if pose.z is not None and z is not None:
            z[row] = pose.z
    if yaw_key is not None and yaw is not None:  # yaw is set exactly when yaw_key is
        changes[yaw_key] = yaw
    if v is not None:
        changes["v"] = v
    if z is not None:
        changes["z"] = z
    return replace(batch, **changes)


def with_poses(state: SimState, p: np.ndarray, z: np.ndarray | None = None,
               yaw: np.ndarray | None = None, v: np.ndarray | None = None, *, t: float,
               k: int) -> SimState:
    """``state`` (the same team: its models, set-points and ids) with every agent's pose
    replaced, standing at time ``t`` s, step ``k``: planar positions ``p (N, 2)`` m,
    altitudes ``z (N,)`` m, headings ``yaw (N,)`` rad and planar velocities ``v (N, 2)``
    m/s (None: kept), as a run recorded them. Its history starts again at ``p`` and it has
    heard nothing (no delays: the state a replay of stored poses observes). The poses are
    not checked against the field (a recorded pose may sit on its edge, rounded); NaN and
    infinity are refused."""
    p = np.asarray(p, dtype=np.float64)
    n = len(state.ids)
    if p.shape != (n, 2):
        raise ValueError(f"positions must have shape ({n}, 2), got {p.shape}")
    cols = [np.asarray(c, dtype=np.float64) for c in (p, z, yaw, v) if c is not None]
    if not all(np.all(np.isfinite(c)) for c in cols):
        raise ValueError("poses contain NaN or infinity")
    groups = []
    for g in state.groups:
        rows = [(r, Pose(p=(float(p[i, 0]), float(p[i, 1])),
                         yaw=None if yaw is None else float(yaw[i]),
                         v=None if v is None else (float(v[i, 0]), float(v[i, 1])),
                         z=None if z is None else float(z[i])))
                for r, i in enumerate(g.index.tolist())]
        groups.append(replace(g, state=_set_poses(g.state, rows)))
    return replace(state, t=float(t), k=int(k), groups=tuple(groups), history=p[None].copy(),
                   last=None, heard=None, heard_k=None)


def _ages(params: Params, inputs: Inputs | None) -> np.ndarray | None:
    """``(N,)`` ages of the external poses in ``inputs`` (s); None when all are fresh."""
    if inputs is None or not inputs.poses:
        return None
    age = np.zeros(len(params.agents))
    for agent_id, pose in inputs.poses.items():
        age[params._require(agent_id)] = pose.age
    return age if age.any() else None


def _true_cost(params: Params, p: np.ndarray, own: Cells | None,
               cost: float | None = None) -> float:
    """H on the conventional (MW-)Voronoi of the true positions (Figs. 4.8, 4.10); ``cost``:
    that number from the team's pass (``team_cells``), when it gave it."""
    if cost is not None:
        return cost
    ar = params.arrays
    act = np.flatnonzero(ar["health"] > 0)
    if act.size == 0:
        return 0.0
    coef = params.cost_coefficient[act]
    # H's rule: the certain partition that is optimal for the cost [2.3, 3.2, 4.8]
    kind: PartitionKind = "mw" if params.cost == "weighted" else "voronoi"
    # Without delays the agents' own cells are the conventional ones (gv / gmw with r = 0
    # are voronoi / mw), so they serve for H too (on the raster when the kind is gv / gmw).
    fresh = (params.delay_steps is None and params.comm_range is None
             and params.agent_ranges is None and params.densities is None
             and np.all(ar["active"]) and own is not None
             and partition_traits(own.kind).certain == kind
             and partition_traits(params.kind).certain == kind)
    if fresh:
        assert own is not None  # checked in ``fresh``
        return own.cost(coef)
    # Otherwise the cost alone, on the raster the agents' cells use when they are gv / gmw
    # (so H does not change method when a delay appears), else as partition() would.
    res = params.resolution
    if res is None and partition_traits(params.kind).guaranteed:
        res = DEFAULT_RESOLUTION
    w = 1.0 / np.sqrt(coef) if partition_traits(kind).weighted else None
    return coverage_cost(p[act], params.field, params.density, coef, kind=kind, weights=w,
                         resolution=res)


def _commands(params: Params, state: SimState, p: np.ndarray, v: np.ndarray,
              centroid: np.ndarray, mass: np.ndarray) -> np.ndarray:
    ar = params.arrays
    n = len(p)
    u = np.zeros((n, 2))
    coef = params.cost_coefficient
    nav_v = nav_step = None
    if params.controller == "navigation":  # [5.7] with bodies (sim._navigation)
        nav_v, nav_step = navigation_commands(params.field, p, centroid, ar["radius"],
                                              ar["nav"], ar["v_max"], params.r_col,
                                              params.nav_k, params.dt)
    for g in state.groups:
        idx = g.index
        if nav_step is not None and g.model.command == "velocity":
            u[idx] = nav_step[idx]
        elif nav_v is not None and g.model.command == "acceleration":  # track nav's velocity
            u[idx] = np.maximum(ar["k2"][idx], 1.0)[:, None] * (nav_v[idx] - v[idx])
        else:
            u[idx] = coverage_command(g.model, g.state, centroid[idx], mass[idx],
                                      k1=ar["k1"][idx], k2=ar["k2"][idx], kv=ar["kv"][idx],
                                      kw=ar["kw"][idx], cost_coefficient=coef[idx],
                                      law=params.law)
        hold = ~ar["active"][idx]
        if hold.any():  # held or zero-health agents stop
            u[idx[hold]] = hold_command(g.model, g.state, ar["k2"][idx])[hold]
    bad = ~np.isfinite(u).all(axis=1)
    if bad.any():  # e.g. alpha or a gain so large that k M 2 alpha / h overflows
        ids = ", ".join(params.agents[i].id for i in np.flatnonzero(bad)[:5])
        raise ValueError(f"the control law gives a non-finite command for agent(s) {ids}: "
                         f"their gains or alpha / health are out of range")
    return u


def _metrics(params: Params, state: SimState, p: np.ndarray, views: Views
             ) -> dict[str, float]:
    ar = params.arrays
    act = ar["active"]
    err = np.linalg.norm(p - views.centroid, axis=1)
    n = len(p)
    if n > 1:
        dist, _ = cKDTree(p).query(p, k=2)
        min_d = float(dist[:, 1].min())
        rad = ar["radius"]
        collisions = 0
        if rad.max() > 0:
            pairs = cKDTree(p).query_pairs(2 * rad.max(), output_type="ndarray")
            if len(pairs):
                dd = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
                collisions = int(np.sum(dd < rad[pairs[:, 0]] + rad[pairs[:, 1]]))
    else:
        min_d, collisions = math.inf, 0
    intrusions = 0
    if params.field.has_obstacles:
        geoms = shapely.points(p)
        inside = np.zeros(n, bool)
        for ob in params.field.obstacles:
            poly = shapely.Polygon(ob)
            inside |= shapely.distance(poly, geoms) < np.maximum(ar["radius"], 1e-12)
        intrusions = int(inside.sum())
    ke = state.kinetic_energy
    # Lyapunov value from the agents' own cells: H_i = a_i int ||q - p_i||^2 phi on W_i.
    h_own = params.cost_coefficient * views.second
    lyap = 0.0
    for g in state.groups:
        idx = g.index
        if g.model.command == "unicycle":
            lyap += float(np.sum(ar["kv"][idx] * h_own[idx]))
        else:
            lyap += float(np.sum(ar["k1"][idx] * h_own[idx]))
            if g.model.command == "acceleration":
                vel = g.model.velocity(g.state)
                # the normalised law is -(k1 / M_i) dH/dp_i - k2 p': its kinetic term
                # carries the cell mass, so the cross terms cancel as in [3.12]
                if params.law == "normalised" and params.controller == "coverage":
                    lyap += 0.5 * float(np.sum(views.mass[idx] * np.sum(vel * vel, axis=1)))
                else:
                    lyap += 0.5 * float(np.sum(vel * vel))
    return {
        "H": _true_cost(params, p, views.team if views.conventional else None, views.cost),
        "mean_centroid_error": float(err[act].mean()) if act.any() else 0.0,
        "max_centroid_error": float(err[act].max()) if act.any() else 0.0,
        "min_pairwise_distance": min_d,
        "collisions": float(collisions),
        "obstacle_intrusions": float(intrusions),
        "neutral_mass": float(views.neutral),
        "kinetic_energy": float(ke.sum()),
        "lyapunov": lyap,
    }


def observe(state: SimState, params: Params, inputs: Inputs | None = None,
            cache: StepCache | None = None) -> Observation:
    """Cells, commands and metrics at the state's time (pure; nothing is integrated).

    Exactly the observation :func:`step` acts on from this state (same information
    vectors: the history it pushes), so a caller may hand it to that step. ``cache``: the
    run's :class:`StepCache`, as for :func:`step`.
    """
    _check_ids(state, params)
    if inputs is not None:
        state = _apply_poses(state, params, inputs)
    p = state.positions
    return _observe(state, params, p, _push(state.history, p, params), _ages(params, inputs),
                    cache=cache)


def _observe(state: SimState, params: Params, p: np.ndarray, history: np.ndarray,
             ages: np.ndarray | None = None, per_view: bool = False,
             cache: StepCache | None = None) -> Observation:
    heard = _gossip(state, params, p)
    views = cells_for_views(params, p, history, ages, per_view,
                            None if heard is None else (heard[0], state.k - heard[1]), cache)
    u = _commands(params, state, p, state.velocities, views.centroid, views.mass)
    return Observation(t=state.t, positions=p, centroid=views.centroid, mass=views.mass,
                       command=u, metrics=_metrics(params, state, p, views), cells=views.team,
                       radius=views.radius, heard=None if heard is None else heard[0],
                       heard_k=None if heard is None else heard[1])


def _heard_tables(heard: np.ndarray | None, stamp: np.ndarray | None, p: np.ndarray, k: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The 'heard' tables (heard ``(N, N, 2)``, heard_k ``(N, N)``) as they are, or, before
    the first exchange (None, or another team), everyone knowing everyone at ``p`` (N, 2)
    as of step k."""
    n = len(p)
    if heard is None or stamp is None or heard.shape != (n, n, 2):
        return np.repeat(p[None], n, axis=0), np.full((n, n), k, dtype=np.int64)
    return heard, stamp


def _gossip(state: SimState, params: Params, p: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray] | None:
    """The 'heard' reading of a communication range (docs/model.md A5): every agent keeps the last
    position it heard of every other, with the step it is from. At each step the agents
    within range of each other form a graph; in each connected component everyone learns
    everyone's current position and, of the others, the newest any member holds (the
    information floods the component, as the maps do, A8). Returns (heard ``(N, N, 2)``,
    heard_k ``(N, N)``), None unless ``params.limited`` is "heard"."""
    if params.limited != "heard":
        return None
    n, k = len(p), state.k
    heard, stamp = _heard_tables(state.heard, state.heard_k, p, k)
    reach = link_reach(params)
    if reach is None:
        reach = np.inf
    adj = np.linalg.norm(p[:, None] - p[None], axis=-1) <= reach
    _, label = connected_components(adj, directed=False)
    heard, stamp = heard.copy(), stamp.copy()
    cols = np.arange(n)
    for c in range(label.max() + 1):
        members = np.flatnonzero(label == c)
        newest = members[np.argmax(stamp[members], axis=0)]  # per agent j: who heard it last
        heard[members] = heard[newest, cols]
        stamp[members] = stamp[newest, cols]
        heard[np.ix_(members, members)] = p[members][None]
        stamp[np.ix_(members, members)] = k
    heard.setflags(write=False)
    stamp.setflags(write=False)
    return heard, stamp


def _push(history: np.ndarray, p: np.ndarray, params: Params) -> np.ndarray:
    d = params.delay_steps
    depth = 1 + (int(d.max()) if d is not None else 0)
    if history.shape[1] != len(p):
        history = p[None]
    return np.concatenate([p[None], history[: depth - 1]], axis=0)


def _check_ids(state: SimState, params: Params) -> None:
    if state.ids != tuple(a.id for a in params.agents):
        raise ValueError("state and params disagree on the agents (use add_agent / "
                         "remove_agent to change the team)")


def step(state: SimState, inputs: Inputs | None, params: Params,
         rng: np.random.Generator | None = None,
         observation: Observation | None = None, per_view: bool = False,
         cache: StepCache | None = None) -> SimState:
    """Advance one step of dt: observe at t_k, apply the commands, integrate to t_k+1.

    External agents take their poses from ``inputs`` and are not integrated (their command
    is in ``result.last.command`` for the caller to send). ``rng`` is accepted for models
    with noise; the coverage step itself draws nothing, so it is deterministic.
    ``observation``: ``observe(state, params, inputs)`` if the caller already has it (a live
    loop that publishes every state), so it is not computed twice; it is used only if it
    is of this very instant and positions. ``per_view``: build the cells of agents with
    views of their own one focused partition each (the reference path, for tests and
    benchmarks) instead of all in one pass; the results are the same to the bit.
    ``cache``: a :class:`StepCache` the caller keeps for the run and passes to every step,
    so the views' delay structure is not rebuilt each step (None: rebuilt; the same
    results to the bit).
    """
    del rng
    _check_ids(state, params)
    if inputs is not None:
        state = _apply_poses(state, params, inputs)
    p = state.positions
    history = _push(state.history, p, params)
    if (observation is not None and observation.t == state.t
            and np.array_equal(observation.positions, p)):
        obs = observation
    else:
        obs = _observe(state, params, p, history, _ages(params, inputs), per_view, cache)
    groups = []
    ext = np.array([a.external for a in params.agents], dtype=bool)
    for g in state.groups:
        u = obs.command[g.index]
        new = g.model.step(g.state, u, params.dt)
        if ext[g.index].any():  # external vehicles move by themselves
            keep = np.flatnonzero(ext[g.index])
            new = _merge_rows(new, g.state, keep)
        new = _confine(new, g.state, params.field, np.flatnonzero(~ext[g.index]))
        groups.append(replace(g, state=new))
    return SimState(t=state.t + params.dt, k=state.k + 1, ids=state.ids, groups=tuple(groups),
                    history=history, last=obs, heard=obs.heard, heard_k=obs.heard_k)


def _confine(new: veh.AgentBatch, old: veh.AgentBatch, field: Field, rows: np.ndarray
             ) -> veh.AgentBatch:
    """Keep simulated vehicles in the free area (obstacles are solid, see :class:`Field`).

    A vehicle whose step ends outside the field or inside an obstacle (a law without
    avoidance, or a double integrator overshooting a wall) is stopped on the nearest free
    point, and its velocity into the wall is removed (planar velocity: the normal
    component; scalar forward speed: zeroed). Without this the next partition would reject
    the position and the run would abort.
    """
    p = np.asarray(_column(new, "p"))
    if rows.size == 0:
        return new
    bad = rows[~field.contains(p[rows])]
    if bad.size == 0:
        return new
    raw = p[bad]
    lines = shapely.shortest_line(field.shape, shapely.points(raw))
    proj = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0]
    step = proj - raw
    norm = np.linalg.norm(step, axis=1, keepdims=True)
    nrm = np.where(norm > 0, step / np.maximum(norm, 1e-300), 0.0)  # into the free area
    q = proj + 1e-9 * max(1.0, field.diameter) * nrm
    still = ~field.contains(q)
    q[still] = np.asarray(_column(old, "p"))[bad[still]]  # degenerate corner: stay where it was
    changes: dict[str, np.ndarray] = {}
    p1 = np.array(p)
    p1[bad] = q
    changes["p"] = p1
    names = set(new.__dataclass_fields__)
    if "v" in names:
        v = np.array(_column(new, "v"))
        if v.ndim == 2:
            vn = np.minimum(np.einsum("ij,ij->i", v[bad], nrm), 0.0)
            v[bad] -= vn[:, None] * nrm
        else:
            v[bad] = 0.0
        changes["v"] = v
    if "xi" in names:
        xi = np.array(_column(new, "xi"))
        xi[bad] = 0.0
        changes["xi"] = xi
    return replace(new, **changes)


def _merge_rows(new: veh.AgentBatch, old: veh.AgentBatch, rows: np.ndarray) -> veh.AgentBatch:
    changes = {}
    for name in new.__dataclass_fields__:
        a = np.array(getattr(new, name))
        a[rows] = getattr(old, name)[rows]
        changes[name] = a
    return replace(new, **changes)


# --- changing the team ---------------------------------------------------------------------

def add_agent(state: SimState, params: Params, agent: AgentParams, p: tuple[float, float],
              z: float = 0.0, yaw: float = 0.0) -> tuple[SimState, Params]:
    """A new agent at ``p``; returns the new (state, params)."""
    if agent.id in params.index:
        raise ValueError(f"agent id {agent.id!r} already exists")
    pt = np.array([p], dtype=np.float64)
    if not np.all(np.isfinite(pt)):
        raise ValueError("position contains NaN or infinity")
    params.field.validate_positions(pt, what=f"position of {agent.id}")
    dens = None if params.densities is None else (*params.densities, params.density)
    new_params = replace(params, agents=(*params.agents, agent), densities=dens)
    batches = _split(state)
    batches.append((len(params.agents), _initial(agent.model, pt, np.array([z]),
                                                 np.array([yaw]), np.array([z]))))
    hist = np.concatenate([state.history, np.repeat(pt[None], len(state.history), 0)], axis=1)
    return (replace(state, ids=(*state.ids, agent.id), groups=_regroup(new_params.agents,
                    batches), history=hist, last=None), new_params)


def remove_agent(state: SimState, params: Params, agent_id: str) -> tuple[SimState, Params]:
    """Drop an agent (and links naming it); returns the new (state, params)."""
    i = params._require(agent_id)
    agents = params.agents[:i] + params.agents[i + 1:]
    if not agents:
        raise ValueError("cannot remove the last agent")
    links = tuple(x for x in params.links if agent_id not in x[0])
    dens = None if params.densities is None else params.densities[:i] + params.densities[i + 1:]
    new_params = replace(params, agents=agents, links=links, densities=dens)
    batches = [(j if j < i else j - 1, b) for j, b in _split(state) if j != i]
    hist = np.delete(state.history, i, axis=1)
    return (replace(state, ids=tuple(a.id for a in agents),
                    groups=_regroup(agents, batches), history=hist, last=None), new_params)


_warm_lock = threading.Lock()
_warm_done = False


def warm_up() -> None:
    """Compile every kernel a step can reach (or load it from numba's disk cache), once per
    process; later calls return at once.

    numba compiles a kernel on its first call, and each path of the step has kernels of its
    own: the team's raster (the first step of any run), the agents' own views (the first
    step where the agents know different things: a delayed link, or a 'heard' or 'clip'
    range shorter than the agents' spacing, which leaves every agent on its own), the
    threaded variants for larger teams, the cells' outlines. On a cold cache one such
    compilation takes 10-20 s, inside whichever step first takes that path: a command
    waiting behind that step times out (the server's 5 s) although the step itself costs
    milliseconds. A server calls this before it runs anything, so no step compiles.
    """
    global _warm_done
    with _warm_lock:
        if _warm_done:
            return
        _warm_paths()
        _warm_done = True


def _warm_paths() -> None:
    """A few tiny steps down every path (kinds x ranges and readings x delays and densities
    x team sizes); ``test_warm_up_compiles_the_entry_kernels`` names the kernels it must
    reach."""

    field = Field.rectangle(0.0, 0.0, 10.0, 10.0)
    density = GaussianMixture(((3.0, 3.0), (7.0, 7.0)), sigma=1.5)
    other = GaussianMixture(((5.0, 5.0),), sigma=2.0)
    rng = np.random.default_rng(0)
    model = veh.make_model("single", v_max=1.0)
    for n in (4, PARALLEL_VIEWS + 1):  # the views in one thread, then in threads
        p = rng.uniform(1.0, 9.0, (n, 2))
        agents = tuple(AgentParams(id=f"w{i}", model=model) for i in range(n))
        base = Params(field=field, density=density, agents=agents, dt=0.05, resolution=32)
        delayed = replace(base, agents=(replace(agents[0], faulty=True, delay=0.1),
                                        *agents[1:]))
        for kind in PARTITION_KINDS:
            variants = [replace(base, kind=kind), replace(delayed, kind=kind),
                        # delayed views built in full: in range of some, a density each
                        replace(delayed, kind=kind, limited="neighbours", comm_range=4.0),
                        replace(delayed, kind=kind, densities=(other, *(density,) * (n - 1)))]
            for limited in LIMITED_KINDS:  # in range of all, and of nobody
                variants += [replace(base, kind=kind, limited=limited, comm_range=r)
                             for r in (4.0, 1e-9)]
            for params in variants:
                state = initial_state(params, p)
                for _ in range(3):  # views differ from the second step on ('heard')
                    state = step(state, None, params)
                obs = state.last
                if obs is not None and obs.cells is not None:
                    obs.cells.boundaries()
    # the exact cells of a large team (threaded clipping)
    partition(rng.uniform(0.0, 10.0, (PARALLEL_CELLS, 2)), field, density)
