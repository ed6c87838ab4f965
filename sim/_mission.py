"""Search and coverage in an uncertain environment (chapter 6): the mission runner.

A mission couples the search of :mod:`sim._search` with the coverage engine:

- the scenario's agents are the *service vehicles* (law [6.8]: double integrators on the
  Voronoi of the service vehicles, the engine with cost ``"half"``);
- ``scenario.search`` describes the *search vehicles*, the targets and the maps.

:func:`mission_step` is pure: ``(MissionState, MissionParams, rng) -> MissionState``. One
step of ``dt`` at ``t_k`` does, in this order:

1. **search** (from ``start_delay`` on, every decision period): the search vehicles decide
   (limited look-ahead DP with cooperation), fly one step, sense and update the one map set
   they share (:func:`sim._search.search_step`); the maps' *version* is the number of search
   steps taken (0: the a-priori maps);
2. **push** (every ``T_push``, from t = 0): :func:`exchange_maps`: each service vehicle
   within ``R_r`` of a search vehicle hears the search team's maps; then the maps flood over
   the service vehicles' communication graph (a link when the distance is within both ends'
   ranges; no range: all linked). Every vehicle keeps the newest version it has heard and
   otherwise its old one (SPEC A8);
3. **cover**: each service vehicle's priority is :func:`sim._search.map_priority` of the
   maps it holds (computed once per version and shared, so agents with the same version share
   one partition in the engine: ``Params.densities``), and the coverage team takes one engine
   step.

Metrics per step (besides the engine's): ``H_exact`` (H on the Voronoi of the true positions
with the true priority: a Gaussian mixture with the kernel sigma at the true targets; also
the engine's ``H``), ``H_believed`` (the same with the priority of the newest maps any
service vehicle holds: what the service team believes its coverage to be),
``detected_targets`` (targets whose map holds >= ``found_threshold`` in their true cell;
latched) and ``map_entropy`` (Shannon entropy of the real targets' maps, summed, nats).

Readings taken: the search vehicles jump one step length at each decision instant (the
motion between decisions is straight, and only the footprints matter); the flooding of
step 2 is instantaneous within one push (a push is long against a radio hop); targets and
regions that the scenario does not give are drawn from the run's generator after the
service vehicles' starts, so the coverage part of a scenario draws exactly what it drew
without a search section.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse.csgraph import connected_components

from ._density import Density, GaussianMixture, GridDensity
from ._engine import METRICS, Inputs, Observation, Params, SimState, observe, step
from ._partition import partition
from ._scenario import Scenario, ScenarioError, SearchSpec
from ._search import (
    MapGrid,
    PresenceTable,
    ProbabilityMaps,
    SearchParams,
    SearchState,
    entropy,
    initial_search_state,
    map_priority,
    presence_table,
    search_step,
)

__all__ = [
    "MISSION_METRICS",
    "MissionParams",
    "MissionState",
    "SOURCE_TABLE2",
    "TABLE2_VARIANTS",
    "build_mission",
    "engine_params",
    "exchange_maps",
    "mission_metrics",
    "mission_step",
    "simulate_mission",
    "sweep_table2",
    "table2",
]

MISSION_METRICS = ("H_exact", "H_believed", "detected_targets", "map_entropy")

#: Table 2 of the source: H with the exact priority at t = 0, 120, 160, 200, 240 s.
SOURCE_TABLE2: dict[str, tuple[float, ...]] = {
    "no limit": (2.4339, 0.6771, 0.6235, 0.5948, 0.5443),
    "200 m": (2.4339, 0.6884, 0.6294, 0.5989, 0.5468),
    "100 m": (2.4339, 0.7801, 0.6433, 0.6127, 0.5578),
    "75 m": (2.4339, 1.4026, 0.8925, 0.7127, 0.5872),
    "heterogeneous [75, 200] m": (2.4339, 0.8810, 0.6728, 0.6321, 0.5692),
}
SOURCE_TIMES = (0.0, 120.0, 160.0, 200.0, 240.0)


@dataclass(frozen=True, eq=False)
class MissionParams:
    """Everything a mission step needs besides the state.

    coverage: the engine's params of the service vehicles (``density`` = the exact
    priority, so the engine's H is ``H_exact``); search: the planner; targets ``(n, 2)`` m
    and regions ``(n, 4)`` m (the truth and the a-priori rectangles); ``exact``: the true
    priority; ``start_step``, ``decision_steps``, ``push_steps``: the search start, decision
    period and push period in engine steps (``substeps``: search decisions per decision
    instant, > 1 when the decision period is shorter than dt); ``receive_radius`` m;
    ``comm_range`` ``(N,)`` m or None (no limit); ``table``: the presence look-up table
    (None without cooperation).
    """

    coverage: Params
    search: SearchParams
    grid: MapGrid
    targets: np.ndarray
    regions: np.ndarray
    exact: Density
    sigma: float
    normalisation: str
    enabled: bool
    start_step: int
    decision_steps: int
    substeps: int
    push_steps: int
    receive_radius: float
    comm_range: np.ndarray | None
    table: PresenceTable | None


@dataclass(frozen=True, eq=False)
class MissionState:
    """Coverage state, search state, and the map version each service vehicle holds.

    versions ``(N,)`` int: the search version (number of search steps) of the maps agent i
    holds; maps / priority: version -> maps / priority for the versions held (and the
    search team's current one); last_metrics: the mission metrics of the previous step's
    observation (empty before the first step).
    """

    coverage: SimState
    search: SearchState
    versions: np.ndarray
    maps: Mapping[int, ProbabilityMaps]
    priority: Mapping[int, GridDensity]
    last_metrics: Mapping[str, float]

    @property
    def t(self) -> float:
        return self.coverage.t

    @property
    def k(self) -> int:
        return self.coverage.k


# --------------------------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------------------------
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


def build_mission(scenario: Scenario, seed: int | None = None
                  ) -> tuple[MissionParams, MissionState, np.random.Generator]:
    """Mission params, initial state and the run's generator for a scenario with ``search``."""
    from ._simulate import build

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
    exact = GaussianMixture([tuple(p) for p in targets], sigma=spec.sigma,
                            normalisation=spec.normalisation)
    n = len(params.agents)
    cr = spec.comm_range
    comm = None if cr is None else np.broadcast_to(np.asarray(cr, dtype=np.float64), (n,)).copy()
    prior = map_priority(maps, spec.sigma, spec.normalisation)
    coverage = replace(params, density=exact, densities=(prior,) * n)
    table = (presence_table(grid, sp) if spec.enabled and spec.cooperation and v.count > 1
             else None)
    mp = MissionParams(
        coverage=coverage, search=sp, grid=grid, targets=targets, regions=regions, exact=exact,
        sigma=spec.sigma, normalisation=spec.normalisation, enabled=spec.enabled,
        start_step=int(math.ceil(spec.start_delay / dt - 1e-9)), decision_steps=dec,
        substeps=sub,
        push_steps=_whole_steps("push_period", spec.push_period, dt, 1),
        receive_radius=spec.receive_radius, comm_range=comm, table=table)
    state = MissionState(coverage=cov, search=sstate, versions=np.zeros(n, dtype=np.int64),
                         maps={0: maps}, priority={0: prior}, last_metrics={})
    return mp, state, rng


# --------------------------------------------------------------------------------------------
# One step
# --------------------------------------------------------------------------------------------
def exchange_maps(versions: np.ndarray, service: np.ndarray, searchers: np.ndarray,
                  search_version: int, receive_radius: float,
                  comm_range: np.ndarray | float | None) -> np.ndarray:
    """One map push (SPEC A6.3, A8): the map version each service vehicle holds after it.

    ``versions (N,)``: held versions; ``service (N, 2)`` and ``searchers (V, 2)``: positions,
    m. A service vehicle within ``receive_radius`` of a search vehicle hears
    ``search_version``; then versions flood over the service graph (i-j linked when
    ``||p_i - p_j|| <= min(r_i, r_j)``; ``comm_range`` None: all linked) and each vehicle
    keeps the newest version of its component. Nobody's version goes down.
    """
    ver = np.asarray(versions, dtype=np.int64).copy()
    p = np.asarray(service, dtype=np.float64).reshape(-1, 2)
    s = np.asarray(searchers, dtype=np.float64).reshape(-1, 2)
    if len(s):
        d = np.linalg.norm(p[:, None] - s[None], axis=-1)
        hear = (d <= receive_radius).any(axis=1)
        ver[hear] = np.maximum(ver[hear], int(search_version))
    if len(p) == 0:
        return ver
    if comm_range is None:
        return np.full_like(ver, ver.max())
    r = np.broadcast_to(np.asarray(comm_range, dtype=np.float64), (len(p),))
    dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
    adj = dd <= np.minimum(r[:, None], r[None, :])
    _, label = connected_components(adj, directed=False)
    best = np.zeros(label.max() + 1, dtype=np.int64)
    np.maximum.at(best, label, ver)
    return best[label]


def _priority(cache: dict[int, GridDensity], maps: Mapping[int, ProbabilityMaps], v: int,
              mp: MissionParams) -> GridDensity:
    hit = cache.get(v)
    if hit is None:
        hit = map_priority(maps[v], mp.sigma, mp.normalisation)  # type: ignore[arg-type]
        cache[v] = hit
    return hit


def mission_step(state: MissionState, mp: MissionParams, rng: np.random.Generator,
                 coverage: Params | None = None, inputs: Inputs | None = None
                 ) -> MissionState:
    """Search (when due), push the maps (when due), one coverage step (module docstring).

    ``coverage``: the service vehicles' params if the caller changed them (events, operator
    edits); their ``densities`` are replaced by the maps' priorities. ``inputs``: poses of
    external service vehicles (:func:`sim.step`). The new state's ``coverage.last`` is the
    observation at ``t_k`` and ``last_metrics`` its mission metrics.
    """
    k = state.coverage.k
    search = state.search
    maps = dict(state.maps)
    if mp.enabled and k >= mp.start_step and (k - mp.start_step) % mp.decision_steps == 0:
        for _ in range(mp.substeps):
            search, _ = search_step(search, mp.search, mp.targets, rng, mp.table)
        maps[search.k] = search.maps
    versions = state.versions
    if k % mp.push_steps == 0:
        versions = exchange_maps(versions, state.coverage.positions, search.positions,
                                 search.k, mp.receive_radius, mp.comm_range)
    keep = {int(v) for v in versions} | {search.k}  # the search team's maps: for later pushes
    maps = {v: m for v, m in maps.items() if v in keep}
    cache = {v: d for v, d in state.priority.items() if v in keep}
    for v in {int(v) for v in versions}:  # priorities only for the maps someone holds
        _priority(cache, maps, v, mp)
    mid = MissionState(coverage=state.coverage, search=search, versions=versions, maps=maps,
                       priority=cache, last_metrics=state.last_metrics)
    params = engine_params(mid, mp, coverage)
    cov = step(state.coverage, inputs, params, rng)
    metrics = mission_metrics(mid, mp, params, cov.last)
    return replace(mid, coverage=cov, last_metrics=metrics)


def engine_params(state: MissionState, mp: MissionParams, coverage: Params | None = None
                  ) -> Params:
    """The service vehicles' engine params in ``state``: ``coverage`` (default
    ``mp.coverage``) with the exact priority as ``density`` (so the engine's H is
    ``H_exact``) and each vehicle's priority from the maps it holds as ``densities``."""
    base = mp.coverage if coverage is None else coverage
    return replace(base, density=mp.exact,
                   densities=tuple(state.priority[int(v)] for v in state.versions))


def mission_metrics(state: MissionState, mp: MissionParams, params: Params,
                    obs: Observation | None) -> dict[str, float]:
    """:data:`MISSION_METRICS` of ``state`` observed as ``obs`` under ``params``."""
    p = state.coverage.positions if obs is None else obs.positions
    h_exact = (obs.metrics["H"] if obs is not None
               else observe(state.coverage, params).metrics["H"])
    newest = int(state.versions.max())
    if (obs is not None and obs.cells is not None and np.all(state.versions == newest)
            and params.delay_steps is None and params.comm_range is None
            and params.kind == "voronoi" and np.all(params.arrays["active"])):
        h_bel = obs.cells.cost(0.5)  # everyone's cells are the Voronoi with that priority
    else:
        cells = partition(p, params.field, state.priority[newest],
                          resolution=params.resolution)
        h_bel = cells.cost(0.5)
    maps = state.search.maps
    return {
        "H_exact": float(h_exact),
        "H_believed": float(h_bel),
        "detected_targets": float(np.count_nonzero(state.search.found)),
        "map_entropy": float(entropy(maps)[:maps.n_targets].sum()),
    }


# --------------------------------------------------------------------------------------------
# Headless run
# --------------------------------------------------------------------------------------------
def simulate_mission(sc: Scenario, seed: int | None = None, t_final: float | None = None,
                     progress: Callable[[float, float], None] | None = None):
    """Run a scenario with a ``search`` section headless; a :class:`sim.Result`.

    ``Result.metrics`` holds the engine's metrics (``H`` = ``H_exact``) and
    :data:`MISSION_METRICS`; ``Result.search`` the search vehicles' positions ``(K, V, 2)``
    and headings ``(K, V)``, the targets, the regions and the service vehicles' map
    versions ``(K, N)``. Deterministic for a (scenario, seed).
    """
    from ._simulate import _horizon, _Recorder, apply_event

    run_seed = sc.seed if seed is None else int(seed)
    mp, state, rng = build_mission(sc, run_seed)
    t_end, n_steps = _horizon(sc, t_final, mp.coverage.dt)
    events = sorted(sc.events, key=lambda e: e.t)
    cov_params = mp.coverage
    rec = _Recorder((*METRICS, *MISSION_METRICS))
    tracks: dict[str, list] = {"sp": [], "sh": [], "ver": []}

    def record(s: MissionState, obs: Observation, mm: Mapping[str, float]) -> None:
        rec.add(s.coverage, obs, mm)
        tracks["sp"].append(s.search.positions)
        tracks["sh"].append(s.search.headings)
        tracks["ver"].append(s.versions)

    def final(s: MissionState) -> None:
        params = engine_params(s, mp, cov_params)
        obs = observe(s.coverage, params)
        record(s, obs, mission_metrics(s, mp, params, obs))

    stopped = "t_final"
    ev = 0
    for k in range(n_steps + 1):
        while ev < len(events) and events[ev].t <= state.t + 1e-9:
            cov_params = apply_event(cov_params, events[ev])
            ev += 1
        if k == n_steps:
            final(state)
            break
        new = mission_step(state, mp, rng, cov_params)
        # the observation at t_k, with the search and maps as they were used in that step
        record(replace(new, coverage=state.coverage), new.coverage.last, new.last_metrics)
        state = new
        if rec.settled(sc.stop_threshold):
            stopped = "threshold"
            final(state)
            break
        if progress is not None and k % 50 == 0:
            progress(state.t, t_end)
    if progress is not None:
        progress(state.t, t_end)
    final_params = engine_params(state, mp, cov_params)
    return rec.result(sc, run_seed, state.coverage, final_params, stopped, search={
        "positions": np.array(tracks["sp"]), "headings": np.array(tracks["sh"]),
        "versions": np.array(tracks["ver"]), "targets": mp.targets.copy(),
        "regions": mp.regions.copy(), "found_step": state.search.found_step.copy()})


# --------------------------------------------------------------------------------------------
# Table 2
# --------------------------------------------------------------------------------------------
def _h_at(item: object, times: Sequence[float]) -> np.ndarray:
    """H_exact at ``times`` of one run (a Result or a summary dict with ``H_at_times``)."""
    if hasattr(item, "metrics") and hasattr(item, "t"):
        return np.interp(times, item.t, item.metrics["H"])  # type: ignore[attr-defined]
    at = item["H_at_times"]  # type: ignore[index]
    return np.array([at.get(f"{t:g}", np.nan) for t in times], dtype=np.float64)


def _runs(value: object) -> list:
    summaries = getattr(value, "summaries", None)  # a SweepResult
    return list(summaries) if summaries is not None else list(value)  # type: ignore[arg-type]


def table2(results_by_variant: Mapping[str, object],
           times: Sequence[float] = SOURCE_TIMES, baseline: str | None = "nosearch",
           source: Mapping[str, Sequence[float]] | None = None) -> str:
    """A Table 2 style text table: mean +- std of H_exact at ``times`` per variant.

    ``results_by_variant``: label -> a :class:`sim._sweep.SweepResult`, or a sequence of
    :class:`sim.Result` or of summary dicts (with ``H_at_times`` at ``times``). Labels that
    are keys of ``source`` (default :data:`SOURCE_TABLE2`: "no limit", "200 m", "100 m",
    "75 m", "heterogeneous [75, 200] m") get the source's printed row beneath theirs. When
    ``baseline`` names a variant (the run without search), every other row also gets the
    relative gain of search at the last time, ``1 - H / H_baseline`` (means), beside the
    source's claim of about 25 %. H here has the units of this engine (m^3 with the source
    kernel); the source's scale differs, so compare the ratios H(t) / H(0) (given too).
    """
    src = SOURCE_TABLE2 if source is None else source
    tt = [float(t) for t in times]
    head = f"{'variant':<28}{'runs':>5}" + "".join(f"{f't={t:g} s':>22}" for t in tt)
    lines = [head, "-" * len(head)]
    means: dict[str, np.ndarray] = {}
    for label, value in results_by_variant.items():
        runs = _runs(value)
        h = np.array([_h_at(r, tt) for r in runs], dtype=np.float64).reshape(len(runs), -1)
        mu = np.nanmean(h, axis=0) if len(runs) else np.full(len(tt), np.nan)
        sd = np.nanstd(h, axis=0) if len(runs) else np.full(len(tt), np.nan)
        means[label] = mu
        lines.append(f"{label:<28}{len(runs):>5}"
                     + "".join(f"{m:>12.4g} +- {s:<7.2g}" for m, s in zip(mu, sd, strict=True)))
        if mu[0] > 0:
            lines.append(f"{'  H / H(0)':<33}" + "".join(f"{m / mu[0]:>22.4f}" for m in mu))
        if label in src:
            row = np.asarray(src[label], dtype=np.float64)
            if len(row) == len(tt):
                lines.append(f"{'  source':<33}" + "".join(f"{x:>22.4f}" for x in row))
                lines.append(f"{'  source H / H(0)':<33}"
                             + "".join(f"{x / row[0]:>22.4f}" for x in row))
    if baseline is not None and baseline in means:
        b = means[baseline][-1]
        lines.append("")
        lines.append(f"relative gain of search at t = {tt[-1]:g} s, 1 - H / H({baseline}) "
                     f"(source: about 25 % with no limit):")
        for label, mu in means.items():
            if label != baseline and b > 0:
                lines.append(f"  {label:<26}{100.0 * (1.0 - mu[-1] / b):>8.1f} %")
    return "\n".join(lines)


#: Table 2's rows: label -> preset (``nosearch`` is the baseline of the gain).
TABLE2_VARIANTS: dict[str, str] = {
    "no limit": "ch6-sim",
    "200 m": "ch6-sim-range200",
    "100 m": "ch6-sim-range100",
    "75 m": "ch6-sim-range75",
    "heterogeneous [75, 200] m": "ch6-sim-rangehet",
    "nosearch": "ch6-sim-nosearch",
}


def sweep_table2(seeds: Sequence[int], jobs: int | None = None,
                 variants: Mapping[str, str] | None = None,
                 progress: Callable[[str, int, int], None] | None = None,
                 t_final: float | None = None, done: Mapping[str, object] | None = None
                 ) -> tuple[str, dict]:
    """Run every Table 2 variant over ``seeds`` (:func:`sim._sweep.sweep`) and format it.

    Returns ``(table2(...) text, {label: SweepResult})``. ``progress(label, done, total)``;
    ``t_final`` s: shorter runs (the table keeps the report times up to it); ``done``:
    label -> a SweepResult already run over the same seeds (not run again).
    """
    from ._scenario import load_preset
    from ._sweep import sweep

    out: dict = {}
    for label, name in (TABLE2_VARIANTS if variants is None else variants).items():
        if done is not None and label in done:
            out[label] = done[label]
            continue
        cb = None if progress is None else (lambda d, n, lab=label: progress(lab, d, n))
        out[label] = sweep(load_preset(name), seeds, jobs=jobs, t_final=t_final, progress=cb)
    times = [t for t in SOURCE_TIMES if t_final is None or t <= t_final + 1e-9]
    return table2(out, times=times), out
