"""From a scenario to a run: build parameters and initial state, simulate, collect history."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from . import _vehicles as veh
from ._density import Density, GaussianMixture, Uniform
from ._engine import (
    METRICS,
    AgentParams,
    Gains,
    Observation,
    Params,
    SimState,
    initial_state,
    observe,
    step,
)
from ._field import Field
from ._scenario import (
    AgentSpec,
    DensitySpec,
    EventSpec,
    FieldSpec,
    PlacementSpec,
    Scenario,
    ScenarioError,
    load_scenario,
)

__all__ = ["Result", "build", "build_density", "build_field", "simulate"]


def build_field(spec: FieldSpec) -> Field:
    """The Field of a scenario (ScenarioError naming ``field`` when it is invalid)."""
    try:
        if spec.rectangle is not None:
            return Field.rectangle(*spec.rectangle, obstacles=spec.obstacles)
        return Field(polygon=spec.polygon, obstacles=spec.obstacles)
    except ValueError as exc:
        raise ScenarioError(f"field: {exc}") from None


def build_density(spec: DensitySpec) -> Density:
    """The priority density of a scenario."""
    if spec.kind == "uniform":
        return Uniform()
    return GaussianMixture([pk.mean for pk in spec.peaks], sigmas=[pk.sigma for pk in spec.peaks],
                           weights=[pk.weight for pk in spec.peaks],
                           normalisation=spec.normalisation)


def _model(spec: AgentSpec, v_max: float) -> veh.VehicleModel:
    kw: dict = {"v_max": v_max}
    if spec.model == "unicycle":
        kw["dynamics"] = spec.dynamics
    return veh.make_model(spec.model, **kw)


def _gains(spec: AgentSpec, default) -> Gains:
    g = spec.gains or default
    return Gains(k1=g.k1, k2=g.k2, kv=g.kv, kw=g.kw, nav=g.nav)


def _place(field: Field, spec: PlacementSpec, count: int, rng: np.random.Generator,
           taken: np.ndarray) -> np.ndarray:
    """Draw ``count`` starts per the placement rule, inside the free area, apart."""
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
    for _ in range(count):
        for _attempt in range(10_000):
            q = draw()
            if not field.contains(q[None])[0]:
                continue
            if spec.min_separation > 0 and pts and np.min(
                    np.linalg.norm(np.array(pts) - q, axis=1)) < spec.min_separation:
                continue
            break
        else:
            raise ScenarioError("placement: could not place the agents apart inside the free "
                                "area; lower placement.min_separation")
        out.append(q)
        pts.append(q)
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
        "weighted" if kind in ("mw", "gmw") else "half")
    try:
        params = Params(
            field=field, density=build_density(scenario.density), agents=tuple(agents),
            dt=scenario.dt, kind=kind, comm_range=scenario.partition.comm_range,
            limited=scenario.partition.limited, uncertainty=scenario.partition.uncertainty,
            resolution=scenario.partition.resolution, controller=scenario.controller.kind,
            r_col=scenario.controller.r_col, nav_k=scenario.controller.k, cost=cost,
            links=tuple(links))
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None

    p = np.zeros((len(agents), 2))
    given = np.array([s.p is not None for s in scenario.agents])
    if given.any():
        p[given] = [s.p for s in scenario.agents if s.p is not None]
    if (~given).any():
        p[~given] = _place(field, scenario.placement, int((~given).sum()), rng, p[given])
    try:
        field.validate_positions(p, what="agents.p")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    z_ref = np.zeros(len(agents))
    level = 0
    for i, s in enumerate(scenario.agents):
        if s.model in ("quadrotor", "qball"):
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
    for name in ("alpha", "health"):
        vals = getattr(event, name)
        if vals is not None:
            agents = [replace(a, **{name: float(v)}) for a, v in zip(agents, vals, strict=True)]
    params = replace(params, agents=tuple(agents))
    if event.partition is not None:
        pt = event.partition
        params = replace(params, kind=pt.kind, comm_range=pt.comm_range, limited=pt.limited,
                         uncertainty=pt.uncertainty, resolution=pt.resolution)
    return params


@dataclass(frozen=True, eq=False)
class Result:
    """A finished run. Arrays are indexed by recorded step (K) and agent (N).

    t ``(K,)`` s; positions, velocities, centroids ``(K, N, 2)``; altitudes, headings,
    masses ``(K, N)``; metrics: name -> ``(K,)`` (see ``sim.METRICS``); the final state and
    params; ``stopped``: "t_final" or "threshold". ``search``: for a scenario with a
    ``search`` section (chapter 6), the search vehicles' positions ``(K, V, 2)`` and
    headings ``(K, V)``, the service vehicles' map versions ``(K, N)``, the true targets,
    their a-priori regions and ``found_step``; metrics then also hold
    ``sim._mission.MISSION_METRICS`` (``H`` is H with the exact priority). None otherwise.
    """

    scenario: Scenario
    seed: int
    ids: tuple[str, ...]
    models: tuple[str, ...]
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    altitudes: np.ndarray
    headings: np.ndarray
    centroids: np.ndarray
    masses: np.ndarray
    metrics: dict[str, np.ndarray]
    final_state: SimState
    final_params: Params
    stopped: str
    search: dict | None = None

    @property
    def steps(self) -> int:
        return len(self.t) - 1

    def summary(self) -> dict:
        """The run's summary (the fields of ``summary.json``)."""
        m = self.metrics
        finite_min = m["min_pairwise_distance"][np.isfinite(m["min_pairwise_distance"])]
        out = {
            "preset": self.scenario.name,
            "seed": self.seed,
            "steps": int(self.steps),
            "t_final": float(self.t[-1]),
            "stopped": self.stopped,
            "H_initial": float(m["H"][0]),
            "H_final": float(m["H"][-1]),
            "mean_centroid_error_final": float(m["mean_centroid_error"][-1]),
            "max_centroid_error_final": float(m["max_centroid_error"][-1]),
            "min_pairwise_distance": float(finite_min.min()) if finite_min.size else None,
            "collisions": int(m["collisions"].max(initial=0)),
            "collision_steps": int(np.count_nonzero(m["collisions"])),
            "obstacle_intrusions": int(m["obstacle_intrusions"].max(initial=0)),
            "neutral_mass_final": float(m["neutral_mass"][-1]),
            "agents": len(self.ids),
        }
        times = self.scenario.report_times
        if times:
            out["H_at_times"] = {f"{t:g}": float(np.interp(t, self.t, m["H"])) for t in times
                                 if t <= self.t[-1] + 1e-9}
        if "H_exact" in m:  # a search mission: H is H with the exact priority
            out["detected_targets"] = int(m["detected_targets"][-1])
            out["H_believed_final"] = float(m["H_believed"][-1])
            if times:
                out["H_at_times"] = {f"{t:g}": float(np.interp(t, self.t, m["H_exact"]))
                                     for t in times if t <= self.t[-1] + 1e-9}
        return out


class _Recorder:
    """Per-step history of a run: the coverage team's state and observation (and any
    extra metrics), turned into a :class:`Result` at the end."""

    FIELDS = ("t", "p", "v", "z", "yaw", "c", "m")

    def __init__(self, metric_names: tuple[str, ...]) -> None:
        self.rec: dict[str, list] = {k: [] for k in self.FIELDS}
        self.metrics: dict[str, list[float]] = {k: [] for k in metric_names}

    def add(self, s: SimState, obs: Observation, extra: Mapping[str, float] | None = None
            ) -> None:
        for key, value in zip(self.FIELDS, (s.t, obs.positions, s.velocities, s.altitudes,
                                            s.headings, obs.centroid, obs.mass), strict=True):
            self.rec[key].append(value)
        for key, values in self.metrics.items():
            values.append(obs.metrics[key] if key in obs.metrics else extra[key])

    def settled(self, threshold: float | None) -> bool:
        """|H(t_k) - H(t_k-1)| below the scenario's stop threshold (Algorithm 1)."""
        h = self.metrics["H"]
        return threshold is not None and len(h) > 1 and abs(h[-1] - h[-2]) < threshold

    def result(self, sc: Scenario, seed: int, state: SimState, params: Params, stopped: str,
               search: dict | None = None) -> Result:
        r = self.rec
        return Result(
            scenario=sc, seed=seed, ids=state.ids,
            models=tuple(a.model.name for a in params.agents), t=np.array(r["t"]),
            positions=np.array(r["p"]), velocities=np.array(r["v"]),
            altitudes=np.array(r["z"]), headings=np.array(r["yaw"]),
            centroids=np.array(r["c"]), masses=np.array(r["m"]),
            metrics={k: np.array(v) for k, v in self.metrics.items()}, final_state=state,
            final_params=params, stopped=stopped, search=search)


def _horizon(sc: Scenario, t_final: float | None, dt: float) -> tuple[float, int]:
    """``(t_end, whole steps of dt to reach it)``: ``t_final`` s or the scenario's."""
    t_end = sc.t_final if t_final is None else float(t_final)
    if not (math.isfinite(t_end) and t_end > 0):
        raise ScenarioError(f"t_final must be finite and > 0, got {t_final!r}")
    return t_end, int(math.floor(t_end / dt + 1e-9))


def simulate(scenario: Scenario | str | dict, seed: int | None = None,
             t_final: float | None = None,
             progress: Callable[[float, float], None] | None = None) -> Result:
    """Run a scenario headless from t = 0 to ``t_final`` (or its stop threshold).

    Deterministic: the same scenario and seed give bit-identical results. ``progress(t,
    t_final)`` is called now and then for a progress bar.
    """
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    if sc.search is not None:  # chapter 6: search vehicles and maps drive the priority
        from ._mission import simulate_mission

        return simulate_mission(sc, seed, t_final, progress)
    run_seed = sc.seed if seed is None else int(seed)
    params, state, rng = build(sc, run_seed)
    t_end, n_steps = _horizon(sc, t_final, params.dt)
    events = sorted(sc.events, key=lambda e: e.t)
    rec = _Recorder(METRICS)
    stopped = "t_final"
    ev = 0
    for k in range(n_steps + 1):
        while ev < len(events) and events[ev].t <= state.t + 1e-9:
            params = apply_event(params, events[ev])
            ev += 1
        if k == n_steps:
            rec.add(state, observe(state, params))
            break
        prev = state
        state = step(state, None, params, rng)
        rec.add(prev, state.last)
        if rec.settled(sc.stop_threshold):
            stopped = "threshold"
            rec.add(state, observe(state, params))
            break
        if progress is not None and k % 50 == 0:
            progress(state.t, t_end)
    if progress is not None:
        progress(state.t, t_end)
    return rec.result(sc, run_seed, state, params, stopped)
