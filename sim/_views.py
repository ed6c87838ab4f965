"""Each agent's own cell from its information vector (Algorithms 1 and 2, section 4).

Agent i holds D^i = [p_i, (p_j^i, r_j^i)]: itself exact, the others as it heard them (over
delayed links, A4.1-A4.2; where it last heard them, the 'heard' reading of A5; an external
agent's pose as old as it is) with r_j^i = v_max,j * age in guaranteed partitions (A4.3).
:func:`cells_for_views` builds every active agent's cell from its own vector in three parts:

1. plan (:func:`_plan_views`): who holds what: delays, heard tables, ages, radii, visibility;
2. group (:func:`_group_views`): agents with identical information vectors share one
   partition, so a fault-free team costs one partition per step;
3. solve (:func:`_solve_views`): the largest group's partition in full (the team's cells),
   one partition per other group, the lone views' own cells in one pass; the mass nobody
   covers.

The delay structure depends only on the params and the history depth, so a run keeps it
from step to step in a :class:`StepCache` it owns. This module reads the engine's
:class:`sim.Params` as :class:`ViewParams` and does not import the engine (which imports
it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from . import _kernels
from ._cells import Cells
from ._density import Density
from ._field import Field
from ._partition import _sparse_view_cells, _view_cells, partition, team_cells
from ._vocab import LimitedKind, PartitionKind, partition_traits

__all__ = ["StepCache", "ViewParams", "Views", "cells_for_views", "link_reach", "mw_weights"]


class ViewParams(Protocol):
    """What the views read of :class:`sim.Params` (documented there)."""

    @property
    def field(self) -> Field: ...

    @property
    def density(self) -> Density: ...

    @property
    def densities(self) -> tuple[Density, ...] | None: ...

    @property
    def dt(self) -> float: ...

    @property
    def comm_range(self) -> float | None: ...

    @property
    def limited(self) -> LimitedKind: ...

    @property
    def resolution(self) -> int | None: ...

    @property
    def arrays(self) -> dict[str, np.ndarray]: ...

    @property
    def delay_steps(self) -> np.ndarray | None: ...

    @property
    def agent_ranges(self) -> np.ndarray | None: ...

    @property
    def cell_kind(self) -> PartitionKind: ...

    @property
    def cost_coefficient(self) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Views:
    """Each agent's own cell: centroid (N, 2), mass (N,), second moment about p_i (N,);
    radius (N, N) r_j^i or None; the largest view group's cells (for drawing); the mass no
    agent covers; conventional: those cells are of the true positions without radii;
    cost: H of the true positions when the team's pass gave it (``team_cells``)."""

    centroid: np.ndarray
    mass: np.ndarray
    second: np.ndarray
    radius: np.ndarray | None
    team: Cells | None
    neutral: float
    conventional: bool = True
    cost: float | None = None


@dataclass(frozen=True, eq=False)
class _DelayPlan:
    """The views' delay structure for a history of some depth, from d ``(N, N)``, the steps
    of age with which agent i hears j (at most depth - 1: before enough history, the
    initial positions; A4.2): radius r_j^i = v_max,j d dt ``(N, N)`` m (A4.3), sub_d
    ``(A, A)``: d among the active agents, rank ``(A,)``: each active agent's rank among
    the distinct rows of sub_d. Read-only: one plan serves every step of a run while it
    holds."""

    radius: np.ndarray
    sub_d: np.ndarray
    rank: np.ndarray


@dataclass(frozen=True, eq=False)
class _ViewMoves:
    """The lone delayed views as the entries where they differ from most views'
    (:func:`sim._kernels.view_moves`): base_d ``(A,)`` the delay most views hear agent j
    with, rep ``(A,)`` a view that hears j so (-1: none), mv_ptr ``(V + 1,)`` and cols
    ``(M,)``: each view's other-delay agents and its own (CSR)."""

    base_d: np.ndarray
    rep: np.ndarray
    mv_ptr: np.ndarray
    cols: np.ndarray


class StepCache:
    """What the steps of one run keep from one step to the next; the caller owns it (one
    per run, passed to every :func:`sim.step` and :func:`sim.observe`; None there: computed
    afresh each step, the same results to the bit, only slower).

    It keeps, for the params object it was filled under (by identity: under any other
    params, e.g. after an operator's edit or an event, it forgets everything first; the
    params fix the delays and the active agents), one entry each, as the next step
    needs the latest:

    - the delay plan (``_DelayPlan``) of the latest history depth: the depth only grows
      while the history fills, then stays;
    - the lone delayed views' moves (``_ViewMoves``) of the latest (history depth, lone
      views): the lone views change only with the staleness of external poses;
    - the latest :class:`Views` with their inputs (positions, history, ages, 'heard'
      table): a team at rest (the same inputs to the bit, as a converged team's recorded
      float32 poses are, or a paused run observed again) gets them without a partition.
    """

    __slots__ = ("_moves", "_params", "_plan", "_views")

    def __init__(self) -> None:
        self._params: object = None  # held, so that identity cannot be reused
        self._plan: tuple[int, _DelayPlan] | None = None
        self._moves: tuple[tuple[int, bytes], _ViewMoves] | None = None
        self._views: tuple[tuple[Any, ...], Views] | None = None

    def _bind(self, params: object) -> None:
        if params is not self._params:  # an entry never serves other params
            self._params, self._plan, self._moves, self._views = params, None, None, None


@dataclass(frozen=True, eq=False)
class _Plan:
    """Who holds what at this instant (the information vectors D^i).

    active ``(A,)``: the agents in the partition; kind: the cells' partition, guaranteed:
    it uses the radii; weights ``(N,)``: the MW weights [3.3, 4.9] or None; clip: the shared
    r-limit of ``limited`` "clip", m, or None. Link delays (None without, or under 'heard'):
    sub_d ``(A, A)`` steps of age among the active agents, rank ``(A,)`` of its rows.
    radius ``(N, N)``: r_j^i of the delays, heard ages and stale poses, or None. 'heard'
    (else None): known ``(N, N, 2)`` where i last heard j, age ``(N, N)`` steps since.
    stale ``(A,)``: active agents with a stale pose, when some has one and the partition is
    guaranteed, else None. vis ``(A, A)``: who hears whom ('neighbours', or ranges of their
    own) or None; own_range ``(N,)``: ranges of their own (not under 'heard') or None.
    conventional: every view is the true positions without radii.
    """

    active: np.ndarray
    kind: PartitionKind
    guaranteed: bool
    weights: np.ndarray | None
    clip: float | None
    sub_d: np.ndarray | None
    rank: np.ndarray | None
    radius: np.ndarray | None
    known: np.ndarray | None
    age: np.ndarray | None
    stale: np.ndarray | None
    vis: np.ndarray | None
    own_range: np.ndarray | None
    conventional: bool

    @property
    def radii(self) -> np.ndarray | None:
        """``(N, N)`` r_j^i as the cells use them: only guaranteed partitions hold discs."""
        return self.radius if self.guaranteed else None


def mw_weights(params: ViewParams) -> np.ndarray:
    """The multiplicatively weighted partition's weights ``(N,)``: w_i = 1 / sqrt(alpha_i /
    h_i) [3.3, 4.9], from each agent's operating cost alpha_i and health h_i."""
    ar = params.arrays
    return np.sqrt(ar["health"] / ar["alpha"])


def link_reach(params: ViewParams) -> np.ndarray | float | None:
    """How far agents i and j hear each other, m: ``(N, N)`` min(r_i, r_j) when agents have
    ranges of their own, else ``Params.comm_range``; None when nobody's is limited."""
    own = params.agent_ranges
    if own is not None:
        return np.minimum.outer(own, own)
    return params.comm_range


def cells_for_views(params: ViewParams, p: np.ndarray, history: np.ndarray,
                    ages: np.ndarray | None = None, per_view: bool = False,
                    heard: tuple[np.ndarray, np.ndarray] | None = None,
                    cache: StepCache | None = None) -> Views:
    """Each active agent's own cell from its information vector (Algorithms 1 and 2).

    p ``(N, 2)``: true positions, m; history ``(D + 1, N, 2)``: positions at t_k, t_k-1, ...
    ages ``(N,)``: age of each external agent's newest pose; the others hold it with
    r = v_max * age on top of any link delay (its own view stays exact). per_view: one
    focused partition per lone view (the reference the one-pass path equals bit for bit).
    heard: (positions ``(N, N, 2)``, age in steps ``(N, N)``) of the 'heard' reading
    (``sim._engine._gossip``): agent i holds j where it last heard it, with r = v_max * age
    in guaranteed partitions; that table is then the information vector (link delays do
    not apply on top). cache: the run's :class:`StepCache` (None: a fresh one)."""
    active = np.flatnonzero(params.arrays["active"])
    if active.size == 0:
        return Views(p.copy(), np.zeros(len(p)), np.zeros(len(p)), None, None, 0.0)
    cache = StepCache() if cache is None else cache
    cache._bind(params)
    # (the views are a function of these and the params alone)
    key = (per_view, p.shape, history.shape, p.tobytes(), history.tobytes(),
           None if ages is None else ages.tobytes(),
           None if heard is None else (heard[0].tobytes(), heard[1].tobytes()))
    if cache._views is not None and cache._views[0] == key:
        return cache._views[1]
    plan = _plan_views(params, p, len(history), active, ages, heard, cache)
    views = _solve_views(params, plan, _group_views(params, plan), p, history, per_view,
                         cache)
    for a in (views.centroid, views.mass, views.second, views.radius):
        if a is not None:  # (shared by every observation of the same inputs)
            a.flags.writeable = False
    cache._views = (key, views)
    return views


def _plan_views(params: ViewParams, p: np.ndarray, depth: int, active: np.ndarray,
                ages: np.ndarray | None, heard: tuple[np.ndarray, np.ndarray] | None,
                cache: StepCache) -> _Plan:
    """Who holds what (the arguments of :func:`cells_for_views`; depth: the history's)."""
    n = len(p)
    ar = params.arrays
    kind = params.cell_kind
    guaranteed = partition_traits(kind).guaranteed
    known = age = sub_d = rank = radius = None
    if heard is not None:  # the heard table is the information vector: no link delays
        known, age = heard
        radius = age * (params.dt * ar["v_max"][None, :]) if age.any() else None
    elif (delays := _delay_plan(params, depth, active, cache)) is not None:
        sub_d, rank, radius = delays.sub_d, delays.rank, delays.radius
    stale = None
    if ages is not None:
        extra = np.broadcast_to(ages * ar["v_max"], (n, n)).copy()
        np.fill_diagonal(extra, 0.0)
        radius = extra if radius is None else np.maximum(radius, extra)
        if guaranteed and (ages[active] > 0).any():  # only guaranteed partitions use radii
            stale = ages[active] > 0
    # ranges of their own: links within min(r_i, r_j), each its own disc; under 'heard' they
    # only decide who hears whom (in _gossip)
    own_range = None if heard is not None else params.agent_ranges
    vis = None
    if heard is None and (own_range is not None or (params.comm_range is not None
                                                    and params.limited == "neighbours")):
        pa = p[active]
        reach = link_reach(params)
        if isinstance(reach, np.ndarray):
            reach = reach[np.ix_(active, active)]
        vis = np.linalg.norm(pa[:, None] - pa[None], axis=-1) <= reach
    return _Plan(
        active=active, kind=kind, guaranteed=guaranteed,
        weights=mw_weights(params) if partition_traits(kind).weighted else None,
        clip=params.comm_range if params.limited == "clip" else None,
        sub_d=sub_d, rank=rank, radius=radius, known=known, age=age, stale=stale, vis=vis,
        own_range=own_range,
        conventional=sub_d is None and stale is None and (age is None or not age.any()))


def _group_views(params: ViewParams, plan: _Plan) -> list[np.ndarray]:
    """The groups of active agents (positions in ``plan.active``) with identical information
    vectors, largest first: one partition serves each. Equal keys (delays, heard table and
    ages, visibility, own disc, staleness, density) as rows of bytes, the groups in the
    order of their keys (which decides the team's partition and the sums)."""
    active = plan.active
    keys = [] if plan.rank is None else [_byte_rows(plan.rank[:, None])]
    if plan.known is not None:
        keys.append(_byte_rows(plan.known[np.ix_(active, active)].reshape(active.size, -1)
                               .view(np.int64).copy()))
    if plan.age is not None and plan.age.any():
        keys.append(_byte_rows(plan.age[np.ix_(active, active)]))
    if plan.vis is not None:
        keys.append(np.packbits(plan.vis, axis=1))
    if plan.own_range is not None:
        keys.append(_byte_rows(np.unique(plan.own_range[active], return_inverse=True)[1]
                               .reshape(-1, 1)))
    if plan.stale is not None:
        # a stale agent sees itself exactly but the others see it as a disc: its view
        # differs from everyone else's, so it gets a partition of its own
        keys.append(_byte_rows(np.where(plan.stale, np.arange(1, active.size + 1), 0)[:, None]))
    if params.densities is not None:
        # agents holding the same density object share one partition
        slot: dict[int, int] = {}
        dk = np.array([slot.setdefault(id(params.densities[i]), len(slot)) for i in active],
                      dtype=np.int64)
        keys.append(_byte_rows(dk[:, None]))
    groups = [np.arange(active.size)] if not keys else \
        _row_groups(np.concatenate(keys, axis=1))[1]
    groups.sort(key=lambda m: -m.size)
    return groups


def _solve_views(params: ViewParams, plan: _Plan, groups: list[np.ndarray], p: np.ndarray,
                 history: np.ndarray, per_view: bool, cache: StepCache) -> Views:
    """The cells of the groups (:func:`_group_views`) and the mass nobody covers.

    The largest group's partition is computed in full (the team's cells, for drawing);
    lone agents with views of their own only need their own cell: all of those in one pass
    (:func:`_lone_cells`), or one focused partition each (``per_view``, the reference)."""
    n = len(p)
    ar = params.arrays
    active, kind = plan.active, plan.kind
    centroid = p.copy()
    mass = np.zeros(n)
    second = np.zeros(n)
    team: Cells | None = None
    team_cost: float | None = None
    own_range = plan.own_range
    fused_cost = (plan.guaranteed and plan.vis is None and plan.clip is None
                  and own_range is None and params.densities is None
                  and np.array_equal(active, np.flatnonzero(ar["health"] > 0)))
    lone: list[int] = []
    for gi, members in enumerate(groups):
        if members.size == 1 and gi > 0 and not per_view and own_range is None:
            lone.append(int(members[0]))
            continue
        row = members[0]
        view = (plan.known[active[row], active] if plan.known is not None
                else history[plan.sub_d[row], active] if plan.sub_d is not None
                else p[active])
        r = None if plan.radii is None else plan.radii[active[row], active]
        sel = np.arange(active.size) if plan.vis is None else np.flatnonzero(plan.vis[row])
        w = None if plan.weights is None else plan.weights[active][sel]
        pos = view[sel].copy()
        rad = None if r is None else r[sel].copy()
        # each member knows its own position exactly (r = 0); members share the rest
        own = np.searchsorted(sel, members)
        pos[own] = p[active[members]]
        if rad is not None:
            rad[own] = 0.0
        # a lone agent with its own view needs only its own cell
        focus = int(own[0]) if members.size == 1 and gi > 0 else None
        dens = params.density if params.densities is None else params.densities[active[row]]
        clip = plan.clip
        if own_range is not None and params.limited == "clip":  # each its own disc r_i / 2
            clip = float(own_range[active[row]]) if np.isfinite(own_range[active[row]]) \
                else None
        if gi == 0 and fused_cost and rad is not None and rad.any():
            # the team's guaranteed cells also give H of the true positions (_true_cost)
            cells, team_cost = team_cells(pos, params.field, dens, kind, w, rad,
                                          params.resolution, p[active],
                                          params.cost_coefficient[active])
        else:
            cells = partition(pos, params.field, dens, kind=kind, weights=w, radii=rad,
                              comm_range=clip, resolution=params.resolution, focus=focus)
        idx = active[members]
        centroid[idx] = cells.centroid[own]
        mass[idx] = cells.mass[own]
        second[idx] = cells.second_moment[own]
        if gi == 0:
            team = cells
    if lone:
        _lone_cells(params, plan, p, history, np.array(lone), centroid, mass, second, cache)
    covered = 0.0
    for members in groups:  # in the groups' order, so the sum is the same either way
        covered += (mass[active[members]].sum() if members.size > 1
                    else float(mass[active[members[0]]]))
    total = team.total_mass if team is not None else 0.0
    return Views(centroid, mass, second, plan.radius, team, max(total - covered, 0.0),
                 plan.conventional, team_cost)


def _byte_rows(a: np.ndarray) -> np.ndarray:
    """``(R, 8 C)`` uint8: the rows of ``a (R, C)`` (ints >= 0) as big-endian bytes, whose
    lexicographic order is that of the rows."""
    return np.ascontiguousarray(a, dtype=">i8").view(np.uint8).reshape(len(a), -1)


def _row_groups(rows: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Rank of each row of ``rows (R, B)`` uint8 among the distinct rows (in lexicographic
    order, as ``np.unique(axis=0)``) and the groups of equal rows (ascending members)."""
    flat = np.ascontiguousarray(rows).view(np.dtype((np.void, rows.shape[1]))).ravel()
    _, inv = np.unique(flat, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    return inv, np.split(order, np.cumsum(np.bincount(inv))[:-1])


def _delay_plan(params: ViewParams, depth: int, active: np.ndarray, cache: StepCache
                ) -> _DelayPlan | None:
    """The views' delay structure for a history of ``depth`` steps (kept in ``cache``);
    None without delays."""
    d = params.delay_steps
    if d is None:
        return None
    if cache._plan is None or cache._plan[0] != depth:
        d = np.minimum(d, depth - 1)
        sub_d = d if active.size == len(d) else d[np.ix_(active, active)]
        plan = _DelayPlan(radius=d * params.dt * params.arrays["v_max"][None, :],
                          sub_d=sub_d, rank=_row_groups(_byte_rows(sub_d))[0])
        for a in (plan.radius, plan.sub_d, plan.rank):
            a.setflags(write=False)  # shared by the steps the cache serves
        cache._plan = (depth, plan)
    return cache._plan[1]


def _lone_cells(params: ViewParams, plan: _Plan, p: np.ndarray, history: np.ndarray,
                rows: np.ndarray, centroid: np.ndarray, mass: np.ndarray, second: np.ndarray,
                cache: StepCache) -> None:
    """The own cells of the agents ``plan.active[rows]`` whose views are their own, in one
    pass per density (:func:`sim.view_cells`); written into centroid, mass, second.

    View v holds every active agent j as agent ``active[rows[v]]`` hears it (history[d],
    r = radius) or where it last heard j (known ``(N, N, 2)``), itself exact, and for
    'neighbours' only those in range (vis)."""
    active, sub_d, vis, known, radius = plan.active, plan.sub_d, plan.vis, plan.known, plan.radii
    w = np.ones(active.size) if plan.weights is None else plan.weights[active]
    if known is None and sub_d is not None and vis is None and params.densities is None:
        # delayed views (the common case): built from the delays, not as (V, A) arrays
        m, c, s = _delayed_views(params, plan, p, history, w, rows, cache)
        idx = active[rows]
        centroid[idx], mass[idx], second[idx] = c, m, s
        return
    nv = len(rows)
    at = np.arange(nv)
    every = active.size == len(p)
    if known is not None:
        vx = known[np.ix_(active[rows], active)][..., 0].copy()
        vy = known[np.ix_(active[rows], active)][..., 1].copy()
    elif sub_d is None:
        vx = np.repeat(p[active, 0][None], nv, axis=0)
        vy = np.repeat(p[active, 1][None], nv, axis=0)
    else:  # agent active[rows[v]] holds j as it was sub_d[rows[v], j] steps ago
        vx = np.empty((nv, active.size))
        vy = np.empty((nv, active.size))
        _kernels.gather_views(np.ascontiguousarray(history), sub_d, rows, active, vx, vy)
    vx[at, rows] = p[active[rows], 0]
    vy[at, rows] = p[active[rows], 1]
    rad = None
    if radius is not None:
        rad = radius[active[rows]] if every else radius[np.ix_(active[rows], active)]
        rad[at, rows] = 0.0
    if params.densities is None:
        by_density = [at]
    else:  # agents holding the same density object share one pass
        slot: dict[int, list[int]] = {}
        for v in at:
            slot.setdefault(id(params.densities[active[rows[v]]]), []).append(int(v))
        by_density = [np.array(x) for x in slot.values()]
    for sub in by_density:
        dens = params.density if params.densities is None else \
            params.densities[active[rows[sub[0]]]]
        one = len(by_density) == 1  # then sub is every view: no copies
        m, c, s = _view_cells(vx if one else vx[sub], vy if one else vy[sub], params.field,
                              dens, plan.kind, w,
                              None if rad is None else rad if one else rad[sub],
                              plan.clip, params.resolution, rows[sub].astype(np.int64),
                              None if vis is None else vis[rows[sub]])
        idx = active[rows[sub]]
        centroid[idx], mass[idx], second[idx] = c, m, s


def _delayed_views(params: ViewParams, plan: _Plan, p: np.ndarray, history: np.ndarray,
                   w: np.ndarray, rows: np.ndarray, cache: StepCache
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``_lone_cells`` of delayed views (mass, centroid, second moment of each agent
    active[rows[v]]'s own cell): each view as the entries where its delays differ from
    most views' (``view_moves``, kept in ``cache``), filled from the history each step
    (``fill_views``); the same cells to the bit as the views in full."""
    active, sub_d = plan.active, plan.sub_d
    assert sub_d is not None  # delayed views only
    key = (len(history), rows.tobytes())
    if cache._moves is None or cache._moves[0] != key:
        base_d = np.empty(active.size, np.int64)
        rep = np.empty(active.size, np.int64)
        mv_ptr = np.empty(len(rows) + 1, np.int64)
        cols = _kernels.view_moves(sub_d, rows, base_d, rep, mv_ptr)
        cache._moves = (key, _ViewMoves(base_d=base_d, rep=rep, mv_ptr=mv_ptr, cols=cols))
    mv_of = cache._moves[1]
    base = np.empty((active.size, 3))
    mv = np.empty((len(mv_of.cols), 3))
    guaranteed = np.empty(len(rows), bool)
    _kernels.fill_views(np.ascontiguousarray(history), p,
                        np.zeros((0, 0)) if plan.radii is None else plan.radii, sub_d, rows,
                        active, mv_of.base_d, mv_of.rep, mv_of.mv_ptr, mv_of.cols, base, mv,
                        guaranteed)
    return _sparse_view_cells(base, mv_of.mv_ptr, mv_of.cols, mv, guaranteed, params.field,
                              params.density, plan.kind, w, plan.clip, params.resolution,
                              rows.astype(np.int64), np.zeros((0, 0), bool))
