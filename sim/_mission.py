"""Search and coverage in an uncertain environment (chapter 6): the mission step.

A mission couples the search of :mod:`sim.search` with the coverage engine:

- the scenario's agents are the *service vehicles* (law [6.8]: double integrators on the
  Voronoi of the service vehicles, the engine with cost ``"half"``);
- ``scenario.search`` describes the *search vehicles*, the targets and the maps.

:func:`mission_step` is pure: ``(MissionState, MissionParams, rng) -> MissionState``. One
step of ``dt`` at ``t_k`` does, in this order:

1. **search** (from ``start_delay`` on, every decision period): the search vehicles decide
   (limited look-ahead DP with cooperation), fly one step, sense and update the one map set
   they share (:func:`sim.search.search_step`); the maps' *version* is the number of search
   steps taken (0: the a-priori maps);
2. **push** (every ``T_push``, from t = 0): :func:`exchange_maps`: each service vehicle
   within ``R_r`` of a search vehicle hears the search team's maps; then the maps flood over
   the service vehicles' communication graph (a link when the distance is within both ends'
   ranges; no range: all linked). Every vehicle keeps the newest version it has heard and
   otherwise its old one (docs/model.md A8);
3. **cover**: each service vehicle's priority is :func:`sim.search.map_priority` of the
   maps it holds (computed once per version and shared, so agents with the same version share
   one partition in the engine: ``Params.densities``), and the coverage team takes one engine
   step.

The communication range limits both the relay of step 2 and the service vehicles' own
cells (docs/model.md A9): one range, the coverage params' (``Params.comm_range``, or each agent's
``AgentParams.comm_range``), read every step (:func:`comm_ranges`), so an operator's edit
of the range changes both. With ``partition.limited = "clip"`` each vehicle's cell is the
r-limited Voronoi cell V_i cap B(p_i, r_i / 2) of the vehicles it hears (docs/model.md A5).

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

Built from a scenario by :func:`sim.mission.build_mission`; run by :class:`sim.MissionRunner`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse.csgraph import connected_components

from ._density import Density, GridDensity
from ._engine import (
    Inputs,
    Observation,
    Params,
    SimState,
    StepCache,
    _heard_tables,
    observe,
    step,
)
from ._partition import partition
from ._search import (
    MapGrid,
    PresenceTable,
    ProbabilityMaps,
    SearchParams,
    SearchState,
    entropy,
    map_priority,
    search_step,
)
from ._vocab import Normalisation, partition_traits

__all__ = [
    "MISSION_METRICS",
    "MissionParams",
    "MissionState",
    "comm_ranges",
    "engine_params",
    "exchange_maps",
    "mission_metrics",
    "mission_step",
    "relay_positions",
]

MISSION_METRICS = ("H_exact", "H_believed", "detected_targets", "map_entropy")


@dataclass(frozen=True, eq=False)
class MissionParams:
    """Everything a mission step needs besides the state.

    coverage: the engine's params of the service vehicles (``density`` = the exact
    priority, so the engine's H is ``H_exact``); search: the planner; targets ``(n, 2)`` m
    and regions ``(n, 4)`` m (the truth and the a-priori rectangles); ``exact``: the true
    priority; ``start_step``, ``decision_steps``, ``push_steps``: the search start, decision
    period and push period in engine steps (``substeps``: search decisions per decision
    instant, > 1 when the decision period is shorter than dt); ``receive_radius`` m;
    ``table``: the presence look-up table (None without cooperation). The communication
    ranges are the coverage params' (:func:`comm_ranges`).
    """

    coverage: Params
    search: SearchParams
    grid: MapGrid
    targets: np.ndarray
    regions: np.ndarray
    exact: Density
    sigma: float
    normalisation: Normalisation
    enabled: bool
    start_step: int
    decision_steps: int
    substeps: int
    push_steps: int
    receive_radius: float
    table: PresenceTable | None


@dataclass(frozen=True, eq=False)
class MissionState:
    """Coverage state, search state, and the map version each service vehicle holds.

    versions ``(N,)`` int: the search version (number of search steps) of the maps agent i
    holds; maps / priority: version -> maps / priority for the versions held (and the
    search team's current one); last_metrics: the mission metrics of the previous step's
    observation (empty before the first step). carried ``(N, 2)`` m and carried_k ``(N,)``
    (``partition.limited = heard`` only, else None): the service vehicles' positions the
    search team carries with its maps, and the step each is from (:func:`relay_positions`).
    """

    coverage: SimState
    search: SearchState
    versions: np.ndarray
    maps: Mapping[int, ProbabilityMaps]
    priority: Mapping[int, GridDensity]
    last_metrics: Mapping[str, float]
    carried: np.ndarray | None = None
    carried_k: np.ndarray | None = None

    @property
    def t(self) -> float:
        return self.coverage.t

    @property
    def k(self) -> int:
        return self.coverage.k


def comm_ranges(params: Params) -> np.ndarray | None:
    """``(N,)`` each service vehicle's communication range, m (inf: none), from the engine
    params: each agent's own or the shared ``comm_range``; None when nobody's is limited."""
    if params.agent_ranges is not None:
        return params.agent_ranges
    if params.comm_range is None:
        return None
    return np.full(len(params.agents), params.comm_range)


def exchange_maps(versions: np.ndarray, service: np.ndarray, searchers: np.ndarray,
                  search_version: int, receive_radius: float,
                  comm_range: np.ndarray | float | None) -> np.ndarray:
    """One map push (docs/model.md A6.3, A8): the map version each service vehicle holds after it.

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


def relay_positions(heard: np.ndarray | None, heard_k: np.ndarray | None,
                    carried: np.ndarray | None, carried_k: np.ndarray | None,
                    service: np.ndarray, searchers: np.ndarray, receive_radius: float, k: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One push of positions with the maps ('heard' reading, docs/model.md A5 / A8): the search team
    carries where it last heard of each service vehicle, as it carries the maps.

    heard ``(N, N, 2)`` / heard_k ``(N, N)``: the service vehicles' tables
    (:class:`sim.SimState`; None: not started, everyone where it starts, as the engine
    begins); carried ``(N, 2)`` / carried_k ``(N,)``: the search team's (None: the
    starts). Each service vehicle within ``receive_radius`` of a search vehicle exchanges
    with the team, which shares one table as it shares one map set: for every vehicle j
    the newest entry held by the team or by any of them wins, a vehicle's own entry being
    its position now (step k). Returns the four tables anew; the engine then floods the
    service vehicles' tables over their links (``sim._engine._gossip``).
    """
    p = np.asarray(service, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    heard, heard_k = _heard_tables(heard, heard_k, p, k)
    if carried is None or carried_k is None or carried.shape != (n, 2):
        carried, carried_k = heard[0].copy(), heard_k[0].copy()
    heard, heard_k = heard.copy(), heard_k.copy()
    carried, carried_k = carried.copy(), carried_k.copy()
    s = np.asarray(searchers, dtype=np.float64).reshape(-1, 2)
    near = np.zeros(n, bool) if len(s) == 0 else \
        (np.linalg.norm(p[:, None] - s[None], axis=-1) <= receive_radius).any(axis=1)
    for i in np.flatnonzero(near):  # what they tell the team
        heard[i, i], heard_k[i, i] = p[i], k
        newer = heard_k[i] > carried_k
        carried[newer], carried_k[newer] = heard[i, newer], heard_k[i, newer]
    for i in np.flatnonzero(near):  # what the team tells them
        newer = carried_k > heard_k[i]
        heard[i, newer], heard_k[i, newer] = carried[newer], carried_k[newer]
    for a in (heard, heard_k, carried, carried_k):
        a.setflags(write=False)
    return heard, heard_k, carried, carried_k


def _priority(cache: dict[int, GridDensity], maps: Mapping[int, ProbabilityMaps], v: int,
              mp: MissionParams) -> GridDensity:
    hit = cache.get(v)
    if hit is None:
        hit = map_priority(maps[v], mp.sigma, mp.normalisation)
        cache[v] = hit
    return hit


def mission_step(state: MissionState, mp: MissionParams, rng: np.random.Generator,
                 coverage: Params | None = None, inputs: Inputs | None = None,
                 step_cache: StepCache | None = None) -> MissionState:
    """Search (when due), push the maps (when due), one coverage step (module docstring).

    ``coverage``: the service vehicles' params if the caller changed them (events, operator
    edits); their ``densities`` are replaced by the maps' priorities. ``inputs``: poses of
    external service vehicles (:func:`sim.step`). ``step_cache``: the run's
    :class:`sim.StepCache`. The new state's ``coverage.last`` is the observation at ``t_k``
    and ``last_metrics`` its mission metrics.
    """
    k = state.coverage.k
    search = state.search
    maps = dict(state.maps)
    if mp.enabled and k >= mp.start_step and (k - mp.start_step) % mp.decision_steps == 0:
        for _ in range(mp.substeps):
            search, _ = search_step(search, mp.search, mp.targets, rng, mp.table)
        maps[search.k] = search.maps
    versions = state.versions
    cover = state.coverage
    carried, carried_k = state.carried, state.carried_k
    if k % mp.push_steps == 0:
        cparams = mp.coverage if coverage is None else coverage
        versions = exchange_maps(versions, cover.positions, search.positions, search.k,
                                 mp.receive_radius, comm_ranges(cparams))
        if cparams.limited == "heard":  # positions travel with the maps
            heard, heard_k, carried, carried_k = relay_positions(
                cover.heard, cover.heard_k, carried, carried_k, cover.positions,
                search.positions, mp.receive_radius, k)
            cover = replace(cover, heard=heard, heard_k=heard_k)
    keep = {int(v) for v in versions} | {search.k}  # the search team's maps: for later pushes
    maps = {v: m for v, m in maps.items() if v in keep}
    cache = {v: d for v, d in state.priority.items() if v in keep}
    for v in {int(v) for v in versions}:  # priorities only for the maps someone holds
        _priority(cache, maps, v, mp)
    mid = MissionState(coverage=cover, search=search, versions=versions, maps=maps,
                       priority=cache, last_metrics=state.last_metrics, carried=carried,
                       carried_k=carried_k)
    params = engine_params(mid, mp, coverage)
    cov = step(cover, inputs, params, rng, cache=step_cache)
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
            and params.delay_steps is None and comm_ranges(params) is None
            and partition_traits(params.kind).polygonal and np.all(params.arrays["active"])):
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
