"""From a scenario to the engine: fields, densities, params, starts, events and horizons.

:func:`build` gives a coverage run's params, initial state and random generator;
:func:`build_mission` a chapter 6 mission's (search vehicles, targets, maps). Both draw
everything random from the generator of the run's seed, so a (scenario, seed) pair always
builds the same run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from . import _vehicles as veh
from ._density import Density, GaussianMixture, Uniform
from ._engine import AgentParams, Gains, Params, SimState, initial_state
from ._field import Field
from ._mission import MissionParams, MissionState
from ._scenario import (
    AgentSpec,
    DensitySpec,
    EventSpec,
    FieldSpec,
    GainsSpec,
    PlacementSpec,
    Scenario,
    ScenarioError,
    SearchSpec,
)
from ._search import (
    MapGrid,
    ProbabilityMaps,
    SearchParams,
    initial_search_state,
    map_priority,
    presence_table,
)
from ._vocab import partition_traits

__all__ = ["apply_event", "build", "build_density", "build_field", "build_mission", "horizon"]


def build_field(spec: FieldSpec) -> Field:
    """The Field of a scenario (ScenarioError naming ``field`` when it is invalid)."""
    try:
        if spec.rectangle is not None:
            return Field.rectangle(*spec.rectangle, obstacles=spec.obstacles)
        assert spec.polygon is not None  # FieldSpec: exactly one of rectangle / polygon
        return Field(polygon=tuple(spec.polygon),
                     obstacles=tuple(tuple(ob) for ob in spec.obstacles))
    except ValueError as exc:
        raise ScenarioError(f"field: {exc}") from None


def build_density(spec: DensitySpec) -> Density:
    """The priority density of a scenario."""
    if spec.kind == "uniform":
        return Uniform()
    return GaussianMixture(tuple(pk.mean for pk in spec.peaks),
                           sigmas=tuple(pk.sigma for pk in spec.peaks),
                           weights=tuple(pk.weight for pk in spec.peaks),
                           normalisation=spec.normalisation)


def _model(spec: AgentSpec, v_max: float) -> veh.VehicleModel:
    kw: dict[str, float | bool] = {"v_max": v_max}
    if spec.model == "unicycle":
        kw["dynamics"] = spec.dynamics
    return veh.make_model(spec.model, **kw)


def _gains(spec: AgentSpec, default: GainsSpec) -> Gains:
    g = spec.gains or default
    return Gains(k1=g.k1, k2=g.k2, kv=g.kv, kw=g.kw, nav=g.nav)


def _body_overlaps(field: Field, p: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``(M,)`` index of the first obstacle each body (centre ``p (M, 2)``, ``radius (M,)``
    m) overlaps, -1 where it is clear (docs/model.md A12: a body touching an obstacle is a
    crash)."""
    dist, _ = field.obstacle_distances(p)
    hit = dist < radius[None, :]
    return np.where(hit.any(axis=0), np.argmax(hit, axis=0), -1)


def _place(field: Field, spec: PlacementSpec, radii: np.ndarray, rng: np.random.Generator,
           taken: np.ndarray, taken_radii: np.ndarray) -> np.ndarray:
    """Draw one start per body radius in ``radii (M,)`` per the placement rule: inside the
    free area, each body clear of every obstacle, ``min_separation`` from the other starts
    and no two bodies touching."""
    x0, y0, x1, y1 = spec.region if spec.region is not None else field.bounds
    m = spec.margin
    out: list[np.ndarray] = []

    def draw() -> np.ndarray:
        if spec.kind == "random":
            return rng.uniform([x0 + m, y0 + m], [x1 - m, y1 - m])
        if spec.kind == "corner":
            s = spec.spread
            cx = x0 + m if spec.corner[1] == "w" else x1 - m - s
            cy = y0 + m if spec.corner[0] == "s" else y1 - m - s
            return rng.uniform([cx, cy], [cx + s, cy + s])
        # border: a random point on the boundary of the inset box
        w, h = (x1 - x0) - 2 * m, (y1 - y0) - 2 * m
        t = rng.uniform(0, 2 * (w + h))
        if t < w:
            return np.array([x0 + m + t, y0 + m])
        if t < w + h:
            return np.array([x1 - m, y0 + m + t - w])
        if t < 2 * w + h:
            return np.array([x1 - m - (t - w - h), y1 - m])
        return np.array([x0 + m, y1 - m - (t - 2 * w - h)])

    if x1 - x0 <= 2 * m or y1 - y0 <= 2 * m:
        raise ScenarioError("placement: the margin leaves no room")
    pts = list(taken)
    rads = list(taken_radii)
    for r in radii:
        for _attempt in range(10_000):
            q = draw()
            if not field.contains(q[None])[0]:
                continue
            if field.has_obstacles and _body_overlaps(field, q[None], np.array([r]))[0] >= 0:
                continue
            if pts:
                gap = np.linalg.norm(np.array(pts) - q, axis=1)
                if np.any(gap < np.maximum(spec.min_separation, np.array(rads) + r)):
                    continue
            break
        else:
            raise ScenarioError("placement: could not place the agents apart inside the free "
                                "area with their bodies clear; lower placement.min_separation")
        out.append(q)
        pts.append(q)
        rads.append(r)
    return np.array(out).reshape(-1, 2)


def build(scenario: Scenario, seed: int | None = None
          ) -> tuple[Params, SimState, np.random.Generator]:
    """Parameters, initial state and the run's random generator for a scenario.

    ``seed`` overrides the scenario's. Random starts are drawn from that generator, so a
    (scenario, seed) pair always gives the same run.
    """
    rng = np.random.default_rng(scenario.seed if seed is None else seed)
    field = build_field(scenario.field)
    ids = scenario.agent_ids()
    agents = []
    for spec, agent_id in zip(scenario.agents, ids, strict=True):
        v_max = spec.v_max if spec.v_max is not None else scenario.v_max
        agents.append(AgentParams(
            id=agent_id, model=_model(spec, v_max), alpha=spec.alpha, health=spec.health,
            body_radius=spec.body_radius, v_max=v_max, gains=_gains(spec, scenario.gains),
            faulty=spec.faulty, delay=spec.delay, external=spec.source == "external"))
    links = []
    for link in scenario.links:
        src = ids[link.source] if isinstance(link.source, int) else link.source
        dst = ids[link.target] if isinstance(link.target, int) else link.target
        links.append(((src, dst), link.delay))
    kind = scenario.partition.kind
    cost = scenario.cost if scenario.cost != "auto" else (
        "weighted" if partition_traits(kind).weighted else "half")
    try:
        params = Params(
            field=field, density=build_density(scenario.density), agents=tuple(agents),
            dt=scenario.dt, kind=kind, comm_range=scenario.partition.comm_range,
            limited=scenario.partition.limited, uncertainty=scenario.partition.uncertainty,
            resolution=scenario.partition.resolution, controller=scenario.controller.kind,
            r_col=scenario.controller.r_col, nav_k=scenario.controller.k, cost=cost,
            law=scenario.controller.law, links=tuple(links))
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None

    p = np.zeros((len(agents), 2))
    given = np.array([s.p is not None for s in scenario.agents])
    if given.any():
        p[given] = [s.p for s in scenario.agents if s.p is not None]
    radius = np.array([s.body_radius for s in scenario.agents])
    if (~given).any():
        p[~given] = _place(field, scenario.placement, radius[~given], rng, p[given],
                           radius[given])
    try:
        field.validate_positions(p, what="agents.p")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    if field.has_obstacles:
        hit = _body_overlaps(field, p, radius)
        if (hit >= 0).any():
            i = int(np.flatnonzero(hit >= 0)[0])
            raise ScenarioError(f"agents.p[{i}] = {p[i].tolist()}: the body (radius "
                                f"{radius[i]:g} m) overlaps obstacle {int(hit[i])}")
    z_ref = np.zeros(len(agents))
    level = 0
    for i, s in enumerate(scenario.agents):
        if agents[i].model.airborne:
            z_ref[i] = s.z if s.z is not None else 1.0 + 0.5 * level
            level += 1
        elif s.z is not None:
            z_ref[i] = s.z
    z0 = np.array([s.z0 if s.z0 is not None else z_ref[i]
                   for i, s in enumerate(scenario.agents)])
    yaw = np.array([s.yaw for s in scenario.agents])
    state = initial_state(params, p, altitudes=z0, headings=yaw, altitude_refs=z_ref)
    return params, state, rng


def apply_event(params: Params, event: EventSpec) -> Params:
    """Params after a scheduled edit."""
    if event.density is not None:
        params = replace(params, density=build_density(event.density))
    agents = list(params.agents)
    if event.alpha is not None:
        agents = [replace(a, alpha=float(v)) for a, v in zip(agents, event.alpha, strict=True)]
    if event.health is not None:
        agents = [replace(a, health=float(v)) for a, v in zip(agents, event.health, strict=True)]
    params = replace(params, agents=tuple(agents))
    if event.partition is not None:
        pt = event.partition
        params = replace(params, kind=pt.kind, comm_range=pt.comm_range, limited=pt.limited,
                         uncertainty=pt.uncertainty, resolution=pt.resolution)
    return params


def horizon(sc: Scenario, t_final: float | None, dt: float) -> tuple[float, int]:
    """``(t_end, whole steps of dt to reach it)``: ``t_final`` s or the scenario's (a run
    ends at the last whole step at or before it)."""
    t_end = sc.t_final if t_final is None else float(t_final)
    if not (math.isfinite(t_end) and t_end > 0):
        raise ScenarioError(f"t_final must be finite and > 0, got {t_final!r}")
    return t_end, int(math.floor(t_end / dt + 1e-9))


def _draw_targets(spec: SearchSpec, bounds: tuple[float, float, float, float],
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    t = spec.targets
    if t.positions is not None:
        return (np.array(t.positions, dtype=np.float64).reshape(-1, 2),
                np.array(t.regions, dtype=np.float64).reshape(-1, 4))
    x0, y0, x1, y1 = bounds
    s = t.region_size
    if s > min(x1 - x0, y1 - y0):
        raise ScenarioError("search.targets.region_size: larger than the field")
    lo = rng.uniform([x0, y0], [x1 - s, y1 - s], size=(t.count, 2))
    regions = np.concatenate([lo, lo + s], axis=1)
    pos = lo + rng.uniform(0.0, s, size=(t.count, 2))
    return pos, regions


def _search_starts(spec: SearchSpec, bounds: tuple[float, float, float, float]) -> np.ndarray:
    v = spec.vehicles
    if v.positions is not None:
        return np.array(v.positions, dtype=np.float64).reshape(-1, 2)
    x0, y0 = bounds[0], bounds[1]
    # a line across the heading, centred on the point `margin` in from the corner
    h = v.heading
    across = np.array([-math.sin(h), math.cos(h)])
    off = (np.arange(v.count) - (v.count - 1) / 2.0) * v.spacing
    base = np.array([x0 + v.margin, y0 + v.margin])
    return base + off[:, None] * across[None, :]


def _whole_steps(name: str, seconds: float, dt: float, minimum: int) -> int:
    n = int(round(seconds / dt))
    if abs(n * dt - seconds) > 1e-6 * max(1.0, seconds) or n < minimum:
        raise ScenarioError(f"search.{name}: {seconds} s is not a whole number (>= {minimum}) "
                            f"of dt = {dt} s")
    return n


def _with_ranges(params: Params, search_range: float | list[float] | None) -> Params:
    """The service vehicles' params with the mission's communication range (docs/model.md A9): it
    limits their cells as well as the map relay. ``search.comm_range`` (one for all or one
    per vehicle) or ``partition.comm_range``, not two different ones."""
    if search_range is None:
        return params
    shared = params.comm_range
    if isinstance(search_range, list):
        if shared is not None:
            raise ScenarioError("search.comm_range: per-vehicle ranges and "
                                "partition.comm_range both set; set the range once")
        if len(set(search_range)) > 1:
            return replace(params, agents=tuple(replace(a, comm_range=float(r)) for a, r in
                                                zip(params.agents, search_range, strict=True)))
        search_range = search_range[0]
    if shared is not None and shared != search_range:
        raise ScenarioError(f"search.comm_range = {search_range:g} m and partition.comm_range"
                            f" = {shared:g} m: the range limits both the cells and the map "
                            f"relay; set it once")
    return replace(params, comm_range=float(search_range))


def build_mission(scenario: Scenario, seed: int | None = None
                  ) -> tuple[MissionParams, MissionState, np.random.Generator]:
    """Mission params, initial state and the run's generator for a scenario with ``search``."""
    spec = scenario.search
    if spec is None:
        raise ScenarioError("build_mission: the scenario has no search section")
    if spec.targets.count < 1:
        raise ScenarioError("search.targets.count: a mission needs at least one real target")
    params, cov, rng = build(scenario, seed)
    if params.cost != "half":
        raise ScenarioError("a search mission uses law [6.8] with cost 'half'")
    bounds = params.field.bounds
    grid = MapGrid(bounds=bounds, nx=spec.nx, ny=spec.ny)
    targets, regions = _draw_targets(spec, bounds, rng)
    try:
        maps = ProbabilityMaps.prior(grid, regions.tolist(), virtual=spec.targets.virtual)
    except ValueError as exc:
        raise ScenarioError(f"search.targets: {exc}") from None
    dt = params.dt
    v = spec.vehicles
    if v.step_length is not None:
        period = v.step_length / v.speed
    else:
        period = v.decision_period if v.decision_period is not None else dt
    if period >= dt:
        dec, sub = _whole_steps("vehicles.decision_period", period, dt, 1), 1
    else:  # several decisions per engine step
        dec, sub = 1, _whole_steps("vehicles.decision_period (dt / period)", dt / period,
                                   1.0, 1)
    try:
        sp = SearchParams(speed=v.speed, dt=dec * dt / sub,
                          turn_angles_deg=tuple(spec.turn_angles_deg), horizon=spec.horizon,
                          discount=spec.discount, survival=spec.survival, gamma=spec.gamma,
                          eps=spec.eps, cooperation=spec.cooperation,
                          terminal_weight=spec.terminal_weight)
        starts = _search_starts(spec, bounds)
        sstate = initial_search_state(maps, starts, v.heading)
    except ValueError as exc:
        raise ScenarioError(f"search: {exc}") from None
    exact = GaussianMixture(tuple((float(x), float(y)) for x, y in targets), sigma=spec.sigma,
                            normalisation=spec.normalisation)
    n = len(params.agents)
    prior = map_priority(maps, spec.sigma, spec.normalisation)
    coverage = replace(_with_ranges(params, spec.comm_range), density=exact,
                       densities=(prior,) * n)
    table = (presence_table(grid, sp) if spec.enabled and spec.cooperation and v.count > 1
             else None)
    mp = MissionParams(
        coverage=coverage, search=sp, grid=grid, targets=targets, regions=regions, exact=exact,
        sigma=spec.sigma, normalisation=spec.normalisation, enabled=spec.enabled,
        start_step=int(math.ceil(spec.start_delay / dt - 1e-9)), decision_steps=dec,
        substeps=sub,
        push_steps=_whole_steps("push_period", spec.push_period, dt, 1),
        receive_radius=spec.receive_radius, table=table)
    state = MissionState(coverage=cov, search=sstate, versions=np.zeros(n, dtype=np.int64),
                         maps={0: maps}, priority={0: prior}, last_metrics={})
    return mp, state, rng
