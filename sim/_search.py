"""Cooperative search with probability maps and the priority they induce (chapter 6).

Everything here is pure and standalone: functions take frozen values and return new ones;
randomness comes only from a passed :class:`numpy.random.Generator` (the presence look-up
table is a pure function of its parameters, its seed included).

Pieces
------
- :class:`MapGrid`: the search grid (100 x 100 cells in the source), row 0 at ``y0`` like
  :class:`sim.GridDensity`.
- :class:`ProbabilityMaps`: one map ``P(E_xy^l)`` per target, ``p (L, ny, nx)``, real targets
  first, then virtual ones (uniform over the whole terrain, pushing search into unexplored
  areas, docs/model.md 6). :func:`bayes_update` applies the Bayes rules of section 6.3.1 to
  every map at once; :func:`entropy` measures what is left to learn.
- Search vehicles (constant speed, one turn per decision step among
  ``SearchParams.turn_angles_deg``): :func:`footprint_cells` (cells swept by a segment),
  :func:`path_scores` / :func:`decide` (limited look-ahead DP [6.2] with gain [6.3] and the
  cooperative gain [6.4]), :func:`presence_table` (the offline look-up table of a vehicle's
  presence t steps ahead), :func:`search_step` (decide, move, sense, update).
- :func:`map_priority`: the priority of the service vehicles from the maps [6.6]-[6.7] as a
  :class:`sim.GridDensity`.

Readings taken (where the source leaves a choice)
-------------------------------------------------
Sensing and detection rule.
    Each step, every search vehicle ``v`` reports for every real target ``l`` a detection
    ``D_v^l``, drawn ``u < gamma`` when the target's true cell is in ``v``'s footprint and
    ``u < eps`` (false alarm) otherwise, ``u = rng.random((V, n_targets))`` (one draw per step,
    vehicle-major). That is exactly the sensor model the Bayes update assumes
    (``gamma = P(D | E_Omega)``, ``eps = P(D | not E_Omega)``). A vehicle whose footprint is
    empty (outside the terrain) observes nothing. Virtual targets have no position: their maps
    always receive "not detected". The reports of the vehicles are applied one after another,
    in vehicle order (independent measurements), each vectorised over all maps.
    A target counts as *found* from the first step after whose updates its map holds at least
    ``found_threshold`` (0.5) of its mass in the target's true cell; the flag is latched
    (``SearchState.found``, ``found_step``). This uses the truth and is for metrics only.
    The vehicles use a belief-only rule instead: a real map whose largest cell holds
    ``found_threshold`` is *localised* (:func:`localised`) and, with ``ignore_localised``, is
    left out of the search gain, so vehicles do not circle a target they have already pinned
    down (its map still feeds the priority).
Footprint.
    ``Omega`` = the cells under the half-open segment ``(start, end]`` travelled in the last
    step, sampled at ``S = ceil(step / (min(dx, dy) / samples_per_cell))`` equally spaced points
    (default 4 a cell), duplicates removed. A cell clipped by less than about a quarter cell
    near a corner may be missed.
DP [6.2], [6.3].
    Rolling horizon ``T``: every one of the ``A^T`` action sequences (3^5 = 243) is scored
    exactly (exhaustive tree search; with deterministic motion the DP recursion is the maximum
    over paths of the summed single-step gains). Gain of look-ahead step ``k = 1..T``:
    ``g_k = lambda^k delta_k sigma_k`` with ``delta_k = survival^k`` and ``sigma_k`` = sum over
    the cells swept in step ``k`` of the (weighted) map probabilities, all from the current
    maps. A cell swept twice on one path counts at its first visit only (a second pass over it
    finds nothing new to first order). Only the first action of the best path is executed.
    Ties go to the lowest path index, i.e. to the action listed first (straight).
Staying inside.
    A path is infeasible when one of its footprint samples lies off the map bounds or (with
    ``terminal_orbit``, default) when the vehicle could not circle at its tightest turn from
    the path's final pose without leaving the terrain; the latter makes the rolling horizon
    recursively feasible, so a vehicle that starts with room to turn never leaves. Scores are
    ``gain - (L + 1) (infeasible + penalty)``, the penalty measuring how far out (in steps)
    a path goes; the gain never exceeds ``L``, so an infeasible path is chosen only when
    every path is, and then the one that goes least far out: a vehicle outside heads back in.
Cost-to-go (an extension, off by default).
    ``terminal_weight > 0`` adds the map mass, blurred over ``terminal_scale``, at each path's
    final cell. With 15-degree turns a vehicle needs 12 steps to turn around, so with ``T = 5``
    the pure rolling horizon loses sight of a region it has flown out of; this brings it back.
Cooperation [6.4].
    ``sigma^_k = sum_l sum_{Omega_k} rho_xy^k P(E_xy^l)``,
    ``rho_xy^k = exp(-sum_{j != i} sum_{t=1..k} p_j(x, y, t))``, ``p_j`` read from the look-up
    table at vehicle ``j``'s current cell and heading bin. ``p(dx, dy, t | heading)`` is the
    probability that a vehicle is in cell offset ``(dx, dy)`` at a uniformly random instant of
    look-ahead step ``t`` (the time average over the swept segment: a distribution per ``t``
    that covers the footprint, and the source's "position t steps ahead" as steps shrink).
    The table marginalises the start point over the start cell and the heading over its bin.
    Decisions are simultaneous: every vehicle plans from the same state and the other vehicles'
    current poses (no vehicle waits for another's choice), as in the decentralised scheme of
    6.3.3. ``cooperation=False`` gives ``rho = 1``.
Look-up table cache.
    Built by seeded random-action rollouts (``lut_rollouts`` per heading bin, 20,000 by
    default; 90-degree symmetry reuses a quarter of the bins on square cells), stored as
    ``presence-<sha256 of the parameters>.npz`` in ``cache_dir`` (the caller's, else
    ``$XDG_CACHE_HOME/covcon``, else ``~/.cache/covcon``), written atomically (temporary file
    plus :func:`os.replace`), checked against its parameters on load, and memoised in-process.
Priority [6.7].
    See :func:`map_priority`: the density form of [6.6] (cell probability over cell area) with
    exact per-cell Gaussian integrals, real targets only by default.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.special import erf, erfc, xlogy

from ._density import GridDensity
from ._field import Field
from ._vocab import Normalisation

__all__ = [
    "MapGrid",
    "PresenceTable",
    "ProbabilityMaps",
    "SearchParams",
    "SearchState",
    "StepRecord",
    "apply_observations",
    "bayes_update",
    "decide",
    "default_cache_dir",
    "entropy",
    "footprint_cells",
    "initial_search_state",
    "localised",
    "lookahead_paths",
    "map_priority",
    "move",
    "observe_targets",
    "path_scores",
    "presence_maps",
    "presence_table",
    "search_step",
    "targets_found",
]

_TABLE_VERSION = 1
_SQRT2 = math.sqrt(2.0)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _finite_float(name: str, v: float) -> float:
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


# --------------------------------------------------------------------------------------------
# Grid
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MapGrid:
    """A regular grid of ``ny x nx`` cells over ``bounds = (x0, y0, x1, y1)`` (metres).

    Cell ``(iy, ix)`` covers ``[x0 + ix dx, x0 + (ix+1) dx] x [y0 + iy dy, y0 + (iy+1) dy]``,
    row 0 at ``y0``: the layout of :class:`sim.GridDensity`. Flat cell index ``iy * nx + ix``.
    Points on the far edges belong to the last cells. Hashable, so caches key on it.
    """

    bounds: tuple[float, float, float, float]
    nx: int = 100
    ny: int = 100

    def __post_init__(self) -> None:
        b = tuple(float(x) for x in self.bounds)
        if len(b) != 4 or not all(math.isfinite(x) for x in b) or not (b[2] > b[0]
                                                                        and b[3] > b[1]):
            raise ValueError(f"MapGrid.bounds must be finite (x0, y0, x1, y1) with x1 > x0 and "
                             f"y1 > y0, got {self.bounds!r}")
        for name in ("nx", "ny"):
            n = getattr(self, name)
            if int(n) != n or n < 1 or n > 4096:
                raise ValueError(f"MapGrid.{name} must be an integer in [1, 4096], got {n!r}")
            object.__setattr__(self, name, int(n))
        object.__setattr__(self, "bounds", b)

    @classmethod
    def for_field(cls, field: Field, nx: int = 100, ny: int = 100) -> MapGrid:
        """The grid over a field's bounding box (the terrain of chapter 6)."""
        return cls(bounds=field.bounds, nx=nx, ny=ny)

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return (self.ny, self.nx)

    @property
    def n_cells(self) -> int:
        """``ny * nx``."""
        return self.ny * self.nx

    @property
    def dx(self) -> float:
        """Cell width, metres."""
        return (self.bounds[2] - self.bounds[0]) / self.nx

    @property
    def dy(self) -> float:
        """Cell height, metres."""
        return (self.bounds[3] - self.bounds[1]) / self.ny

    @property
    def cell_area(self) -> float:
        """``dx * dy``, square metres."""
        return self.dx * self.dy

    def x_edges(self) -> np.ndarray:
        """Column edges ``(nx + 1,)``, metres."""
        return np.linspace(self.bounds[0], self.bounds[2], self.nx + 1)

    def y_edges(self) -> np.ndarray:
        """Row edges ``(ny + 1,)``, metres."""
        return np.linspace(self.bounds[1], self.bounds[3], self.ny + 1)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres ``xc (nx,)``, ``yc (ny,)``, metres."""
        xe, ye = self.x_edges(), self.y_edges()
        return 0.5 * (xe[:-1] + xe[1:]), 0.5 * (ye[:-1] + ye[1:])

    def cell_center(self, flat: np.ndarray) -> np.ndarray:
        """Centres ``(M, 2)`` (metres) of flat cell indices ``(M,)``."""
        f = np.asarray(flat, dtype=np.int64).reshape(-1)
        if np.any((f < 0) | (f >= self.n_cells)):
            raise ValueError("cell_center: flat index out of range")
        xc, yc = self.centers()
        return np.stack([xc[f % self.nx], yc[f // self.nx]], axis=1)

    def cell_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column ``iy, ix (M,)`` (int64) of points ``(M, 2)``; -1 for points outside."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise ValueError("cell_index: points contain NaN or infinity")
        flat = _flat_cells(self, pts[:, 0], pts[:, 1])
        ok = flat >= 0
        return np.where(ok, flat // self.nx, -1), np.where(ok, flat % self.nx, -1)

    def flat_index(self, points: np.ndarray) -> np.ndarray:
        """Flat cell index ``(M,)`` (int64) of points ``(M, 2)``; -1 for points outside."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise ValueError("flat_index: points contain NaN or infinity")
        return _flat_cells(self, pts[:, 0], pts[:, 1])

    def rectangle_weights(self, rect: Sequence[float]) -> np.ndarray:
        """Area of each cell inside ``rect = (x0, y0, x1, y1)`` (metres), ``(ny, nx)``, m^2."""
        r = [_finite_float("rectangle", v) for v in rect]
        if len(r) != 4 or r[2] < r[0] or r[3] < r[1]:
            raise ValueError(f"rectangle must be (x0, y0, x1, y1) with x1 >= x0, y1 >= y0, "
                             f"got {rect!r}")
        xe, ye = self.x_edges(), self.y_edges()
        wx = np.clip(np.minimum(xe[1:], r[2]) - np.maximum(xe[:-1], r[0]), 0.0, None)
        wy = np.clip(np.minimum(ye[1:], r[3]) - np.maximum(ye[:-1], r[1]), 0.0, None)
        return np.outer(wy, wx)


def _flat_cells(grid: MapGrid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Flat cell index (int64, shape of ``x``) of points, -1 outside (same rule as GridDensity).

    Points on the far edges belong to the last cells.
    """
    x0, y0, x1, y1 = grid.bounds
    fx = (x - x0) / (x1 - x0) * grid.nx
    fy = (y - y0) / (y1 - y0) * grid.ny
    ok = (fx >= 0) & (fx <= grid.nx) & (fy >= 0) & (fy <= grid.ny)
    ix = np.clip(fx, 0, grid.nx - 1).astype(np.int64)
    iy = np.clip(fy, 0, grid.ny - 1).astype(np.int64)
    return np.where(ok, iy * grid.nx + ix, -1)


def _cell_coords(grid: MapGrid, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column and row ``(V,)`` of the cells of points ``(V, 2)``, not clipped to the grid
    (bounded to +-2^40 so far-off points cannot overflow)."""
    x0, y0, x1, y1 = grid.bounds
    fx = np.clip((pos[:, 0] - x0) / (x1 - x0) * grid.nx, -2.0**40, 2.0**40)
    fy = np.clip((pos[:, 1] - y0) / (y1 - y0) * grid.ny, -2.0**40, 2.0**40)
    return np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Probability maps and Bayes updates (6.3.1)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ProbabilityMaps:
    """Probability maps ``P(E_xy^l)``: one distribution over the cells per target.

    Parameters
    ----------
    grid:
        The search grid.
    p:
        ``(L, ny, nx)`` cell probabilities (dimensionless, >= 0, each map summing to 1; a
        sum off by up to 1e-6 is renormalised). Copied and frozen.
    n_targets:
        Maps ``0 .. n_targets-1`` belong to real targets, the rest (``L - n_targets``) to
        virtual targets (no position; never detected).
    """

    grid: MapGrid
    p: np.ndarray
    n_targets: int

    def __post_init__(self) -> None:
        p = np.array(self.p, dtype=np.float64, copy=True)
        if p.ndim == 2:
            p = p[None]
        if p.ndim != 3 or p.shape[1:] != self.grid.shape or p.shape[0] < 1:
            raise ValueError(f"ProbabilityMaps.p must have shape (L, {self.grid.ny}, "
                             f"{self.grid.nx}) with L >= 1, got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError("ProbabilityMaps.p must be finite and >= 0")
        s = p.sum(axis=(1, 2))
        if np.any(np.abs(s - 1.0) > 1e-6):
            raise ValueError(f"ProbabilityMaps: every map must sum to 1, got sums {s}")
        p /= s[:, None, None]
        n = self.n_targets
        if int(n) != n or not 0 <= n <= p.shape[0]:
            raise ValueError(f"ProbabilityMaps.n_targets must be an integer in [0, L], got {n!r}")
        object.__setattr__(self, "n_targets", int(n))
        object.__setattr__(self, "p", _readonly(p))

    @classmethod
    def _make(cls, grid: MapGrid, p: np.ndarray, n_targets: int) -> ProbabilityMaps:
        """Trusted constructor for the hot path (``p`` already valid and owned)."""
        out = object.__new__(cls)
        object.__setattr__(out, "grid", grid)
        object.__setattr__(out, "p", _readonly(p))
        object.__setattr__(out, "n_targets", n_targets)
        return out

    @classmethod
    def prior(cls, grid: MapGrid, regions: Sequence[Sequence[float]],
              virtual: bool = True) -> ProbabilityMaps:
        """A-priori maps: uniform over each target's uncertainty rectangle (section 6.5).

        ``regions``: one ``(x0, y0, x1, y1)`` rectangle (metres) per real target; each cell gets
        a probability proportional to its area inside the rectangle. ``virtual`` appends the
        virtual target's map, uniform over the whole terrain.
        """
        maps = []
        for k, r in enumerate(regions):
            w = grid.rectangle_weights(r)
            tot = w.sum()
            if not tot > 0:
                raise ValueError(f"prior: uncertainty region {k} {tuple(r)!r} has no area on "
                                 f"the grid")
            maps.append(w / tot)
        if virtual:
            maps.append(np.full(grid.shape, 1.0 / grid.n_cells))
        if not maps:
            raise ValueError("prior: need at least one region or the virtual target")
        return cls(grid=grid, p=np.stack(maps), n_targets=len(regions))

    @property
    def n_maps(self) -> int:
        """``L``, real and virtual maps together."""
        return int(self.p.shape[0])

    @property
    def is_virtual(self) -> np.ndarray:
        """``(L,)`` bool, True for virtual targets' maps."""
        return np.arange(self.n_maps) >= self.n_targets


def _as_cells(grid: MapGrid, footprint: np.ndarray) -> np.ndarray:
    """A footprint as sorted unique flat cell indices ``(K,)`` int64.

    ``footprint``: a boolean mask ``(ny, nx)`` or flat indices ``(K,)`` (negatives, i.e.
    outside cells, are dropped).
    """
    f = np.asarray(footprint)
    if f.dtype == np.bool_:
        if f.shape != grid.shape:
            raise ValueError(f"footprint mask must have shape {grid.shape}, got {f.shape}")
        return np.flatnonzero(f)
    if f.size == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError("footprint must be a boolean mask or integer flat cell indices")
    f = f.reshape(-1).astype(np.int64)
    if np.any(f >= grid.n_cells):
        raise ValueError("footprint: flat cell index out of range")
    return np.unique(f[f >= 0])


def _check_rates(gamma: float, eps: float) -> tuple[float, float]:
    g, e = float(gamma), float(eps)
    if not (0.0 < g < 1.0 and 0.0 < e < 1.0):
        raise ValueError(f"gamma and eps must lie in (0, 1), got gamma={gamma!r}, eps={eps!r}")
    return g, e


def bayes_update(maps: ProbabilityMaps, footprint: np.ndarray, detected: np.ndarray | bool,
                 gamma: float = 0.9, eps: float = 0.1) -> ProbabilityMaps:
    """One sensor report over footprint ``Omega`` applied to every map (section 6.3.1).

    With ``N^l = sum_{Omega} P(E^l)``:

    - not detected: ``P' = P (1-gamma) / D`` in ``Omega``, ``P (1-eps) / D`` outside,
      ``D = (1-gamma) N + (1-eps) (1-N)``;
    - detected: ``P' = P gamma / D`` in ``Omega``, ``P eps / D`` outside,
      ``D = gamma N + eps (1-N)``.

    ``D`` is evaluated with the map's actual total in place of 1 (equal up to round-off), so
    every map stays a distribution. ``D >= min(rates) > 0``: no division by zero.

    Parameters
    ----------
    maps:
        Current maps, ``p (L, ny, nx)``.
    footprint:
        ``Omega``: boolean mask ``(ny, nx)`` or flat cell indices ``(K,)``.
    detected:
        ``(L,)`` bool, or one bool for every map: was target ``l`` detected in ``Omega``.
    gamma, eps:
        True- and false-positive rates ``P(D | E)``, ``P(D | not E)``, in (0, 1).

    Returns
    -------
    New maps; the input is not modified.
    """
    g, e = _check_rates(gamma, eps)
    cells = _as_cells(maps.grid, footprint)
    L = maps.n_maps
    det = np.asarray(detected, dtype=bool)
    if det.shape not in ((), (L,)):
        raise ValueError(f"detected must be one bool or ({L},) bools, got shape {det.shape}")
    det = np.broadcast_to(det, (L,))
    p = maps.p.reshape(L, -1)
    if cells.size == 0:
        return maps
    inside = p[:, cells]
    total = p.sum(axis=1)
    n_in = inside.sum(axis=1)
    l_in = np.where(det, g, 1.0 - g)
    l_out = np.where(det, e, 1.0 - e)
    d = l_in * n_in + l_out * np.maximum(total - n_in, 0.0)
    out = p * (l_out / d)[:, None]
    out[:, cells] = inside * (l_in / d)[:, None]
    return ProbabilityMaps._make(maps.grid, out.reshape(maps.p.shape), maps.n_targets)


def apply_observations(maps: ProbabilityMaps, footprints: Sequence[np.ndarray],
                       detected: np.ndarray, gamma: float = 0.9,
                       eps: float = 0.1) -> ProbabilityMaps:
    """Several vehicles' reports, applied one after another (vehicle order).

    ``footprints``: ``V`` footprints (masks or flat indices); ``detected (V, L)`` bool, or
    ``(V, n_targets)`` for the real targets only (virtual maps then get "not detected").
    """
    det = np.asarray(detected, dtype=bool)
    V = len(footprints)
    if det.ndim != 2 or det.shape[0] != V or det.shape[1] not in (maps.n_maps, maps.n_targets):
        raise ValueError(f"detected must have shape ({V}, {maps.n_maps}) or ({V}, "
                         f"{maps.n_targets}), got {det.shape}")
    if det.shape[1] != maps.n_maps:
        det = np.concatenate([det, np.zeros((V, maps.n_maps - maps.n_targets), bool)], axis=1)
    for v in range(V):
        maps = bayes_update(maps, footprints[v], det[v], gamma, eps)
    return maps


def entropy(maps: ProbabilityMaps) -> np.ndarray:
    """Shannon entropy ``-sum P ln P`` of each map ``(L,)``, nats (``0 ln 0 = 0``)."""
    return -xlogy(maps.p, maps.p).sum(axis=(1, 2))


def localised(maps: ProbabilityMaps, threshold: float = 0.5) -> np.ndarray:
    """``(L,)`` bool: real maps whose largest cell holds at least ``threshold`` (belief only).

    Virtual maps are never localised.
    """
    peak = maps.p.reshape(maps.n_maps, -1).max(axis=1)
    return (peak >= threshold) & ~maps.is_virtual


def targets_found(maps: ProbabilityMaps, targets: np.ndarray,
                  threshold: float = 0.5) -> np.ndarray:
    """``(n_targets,)`` bool: the map of target l holds >= ``threshold`` in its true cell.

    ``targets (n_targets, 2)``: true positions, metres. A target off the grid is never found.
    """
    cells = _target_cells(maps, targets)
    if cells.size == 0:
        return np.zeros(0, dtype=bool)
    p = maps.p.reshape(maps.n_maps, -1)
    val = np.where(cells >= 0, p[np.arange(len(cells)), np.maximum(cells, 0)], 0.0)
    return val >= threshold


def _target_cells(maps: ProbabilityMaps, targets: np.ndarray) -> np.ndarray:
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    if len(t) != maps.n_targets:
        raise ValueError(f"need {maps.n_targets} target positions, got {len(t)}")
    return maps.grid.flat_index(t)


# --------------------------------------------------------------------------------------------
# Search vehicles: parameters, state, footprints
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SearchParams:
    """Search vehicles and their planner (sections 6.3, 6.5, 6.6).

    Parameters
    ----------
    speed:
        Constant speed, m/s.
    dt:
        Decision period, s; one step travels ``step_length = speed * dt`` metres.
    turn_angles_deg:
        The actions: heading change (degrees, positive = left/counter-clockwise) applied at the
        decision instant, then straight flight for one step. Default straight, left 15, right 15.
    horizon:
        Look-ahead ``T`` of the DP [6.2] (5 in the source).
    discount:
        ``lambda`` in [0, 1] of [6.3].
    survival:
        Per-step probability of staying operational: ``delta_k = survival^k`` [6.3].
    gamma, eps:
        True- and false-positive rates of the sensor (0.9, 0.1).
    cooperation:
        Use the interference discount ``rho`` [6.4]; False: ``rho = 1``.
    ignore_localised:
        Leave localised real maps (:func:`localised`) out of the search gain.
    terminal_orbit:
        A path is feasible only if the vehicle could circle at its tightest left or right turn
        from the path's final pose without leaving the terrain (checked on the orbit's
        circumscribed circle). This makes the rolling horizon recursively feasible: the
        tail of the chosen path followed by one orbit step is again feasible. Ignored for an
        orbit wider than the terrain.
    terminal_weight, terminal_scale:
        Not in the source (default 0: off). Adds ``terminal_weight lambda^(T+1)
        delta_(T+1) B(final cell)`` to each path's gain, ``B`` the map mass blurred by a
        Gaussian of spread ``terminal_scale`` metres (default ``T * step``): a cost-to-go
        heuristic that draws vehicles back to mass beyond the horizon, which the rolling
        horizon alone cannot see (with 15-degree turns a vehicle needs 12 steps to turn
        around).
    found_threshold:
        Mass in a cell that makes a map localised / a target found.
    samples_per_cell:
        Footprint sampling density along a segment (samples per min(dx, dy)).
    lut_headings, lut_rollouts, lut_seed:
        Look-up table: heading bins (a multiple of 4 uses the 90-degree symmetry on square
        cells), random-action rollouts per heading bin, and the seed.
    """

    speed: float
    dt: float
    turn_angles_deg: tuple[float, ...] = (0.0, 15.0, -15.0)
    horizon: int = 5
    discount: float = 0.9
    survival: float = 1.0
    gamma: float = 0.9
    eps: float = 0.1
    cooperation: bool = True
    ignore_localised: bool = True
    terminal_orbit: bool = True
    terminal_weight: float = 0.0
    terminal_scale: float | None = None
    found_threshold: float = 0.5
    samples_per_cell: float = 4.0
    lut_headings: int = 24
    lut_rollouts: int = 20_000
    lut_seed: int = 0

    def __post_init__(self) -> None:
        for name in ("speed", "dt"):
            v = _finite_float(name, getattr(self, name))
            if v <= 0:
                raise ValueError(f"SearchParams.{name} must be > 0, got {v}")
            object.__setattr__(self, name, v)
        turns = tuple(_finite_float("turn_angles_deg", a) for a in self.turn_angles_deg)
        if not 1 <= len(turns) <= 9:
            raise ValueError("SearchParams.turn_angles_deg needs 1 to 9 actions")
        object.__setattr__(self, "turn_angles_deg", turns)
        if int(self.horizon) != self.horizon or not 1 <= self.horizon <= 8:
            raise ValueError(f"SearchParams.horizon must be an integer in [1, 8], "
                             f"got {self.horizon!r}")
        object.__setattr__(self, "horizon", int(self.horizon))
        if len(turns) ** self.horizon > 20_000:
            raise ValueError("SearchParams: too many paths (actions ** horizon > 20000)")
        for name in ("discount", "survival"):
            v = _finite_float(name, getattr(self, name))
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"SearchParams.{name} must lie in [0, 1], got {v}")
            object.__setattr__(self, name, v)
        g, e = _check_rates(self.gamma, self.eps)
        object.__setattr__(self, "gamma", g)
        object.__setattr__(self, "eps", e)
        th = _finite_float("found_threshold", self.found_threshold)
        if not 0.0 < th <= 1.0:
            raise ValueError(f"SearchParams.found_threshold must lie in (0, 1], got {th}")
        object.__setattr__(self, "found_threshold", th)
        tw = _finite_float("terminal_weight", self.terminal_weight)
        if tw < 0:
            raise ValueError(f"SearchParams.terminal_weight must be >= 0, got {tw}")
        object.__setattr__(self, "terminal_weight", tw)
        if self.terminal_scale is not None:
            ts = _finite_float("terminal_scale", self.terminal_scale)
            if ts <= 0:
                raise ValueError(f"SearchParams.terminal_scale must be > 0, got {ts}")
            object.__setattr__(self, "terminal_scale", ts)
        spc = _finite_float("samples_per_cell", self.samples_per_cell)
        if not 0.5 <= spc <= 64:
            raise ValueError(f"SearchParams.samples_per_cell must lie in [0.5, 64], got {spc}")
        object.__setattr__(self, "samples_per_cell", spc)
        for name, lo in (("lut_headings", 1), ("lut_rollouts", 1)):
            v = getattr(self, name)
            if int(v) != v or v < lo:
                raise ValueError(f"SearchParams.{name} must be an integer >= {lo}, got {v!r}")
            object.__setattr__(self, name, int(v))
        object.__setattr__(self, "lut_seed", int(self.lut_seed))

    @property
    def step_length(self) -> float:
        """Distance travelled per decision step, metres."""
        return self.speed * self.dt

    @property
    def turns_rad(self) -> np.ndarray:
        """Heading changes of the actions ``(A,)``, radians."""
        return np.deg2rad(np.asarray(self.turn_angles_deg, dtype=np.float64))

    def samples(self, grid: MapGrid) -> int:
        """Footprint samples ``S`` per step on ``grid``."""
        return max(1, math.ceil(self.step_length * self.samples_per_cell
                                / min(grid.dx, grid.dy) - 1e-9))


@dataclass(frozen=True, eq=False)
class SearchState:
    """The search mission: shared maps and the search vehicles' poses.

    ``positions (V, 2)`` metres, ``headings (V,)`` radians (counter-clockwise from +x, wrapped
    to [-pi, pi)), ``found (n_targets,)`` bool latched, ``found_step (n_targets,)`` the step
    after which each target was found (-1: not yet), ``k`` steps taken.
    """

    maps: ProbabilityMaps
    positions: np.ndarray
    headings: np.ndarray
    found: np.ndarray
    found_step: np.ndarray
    k: int = 0


def initial_search_state(maps: ProbabilityMaps, positions: np.ndarray,
                         headings: np.ndarray | float) -> SearchState:
    """Search state at step 0: ``positions (V, 2)`` metres, ``headings (V,)`` (or one) radians."""
    pos = np.array(positions, dtype=np.float64, copy=True).reshape(-1, 2)
    hd = np.array(np.broadcast_to(np.asarray(headings, dtype=np.float64), (len(pos),)))
    if len(pos) == 0:
        raise ValueError("initial_search_state: need at least one search vehicle")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(hd))):
        raise ValueError("initial_search_state: positions and headings must be finite")
    n = maps.n_targets
    return SearchState(maps=maps, positions=_readonly(pos), headings=_readonly(_wrap(hd)),
                       found=_readonly(np.zeros(n, dtype=bool)),
                       found_step=_readonly(np.full(n, -1, dtype=np.int64)), k=0)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def footprint_cells(grid: MapGrid, start: np.ndarray, end: np.ndarray,
                    samples_per_cell: float = 4.0) -> np.ndarray:
    """Cells swept by the segment ``(start, end]`` (metres): sorted unique flat indices ``(K,)``.

    Sampled at ``ceil(length / (min(dx, dy) / samples_per_cell))`` equally spaced points
    (the start excluded, the end included); cells off the grid are dropped.
    """
    a = np.asarray(start, dtype=np.float64).reshape(2)
    b = np.asarray(end, dtype=np.float64).reshape(2)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("footprint_cells: start and end must be finite")
    n = max(1, math.ceil(float(np.hypot(*(b - a))) * samples_per_cell
                         / min(grid.dx, grid.dy) - 1e-9))
    return _segment_cells(grid, a, b, n)


def _segment_cells(grid: MapGrid, a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    f = np.arange(1, n + 1) / n
    c = _flat_cells(grid, a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
    return np.unique(c[c >= 0])


# --------------------------------------------------------------------------------------------
# Presence look-up table (6.3.3)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PresenceTable:
    """Offline table ``p(dx, dy, t | heading)`` of a vehicle's presence t steps ahead.

    ``table (n_headings, T, W, W)``: ``table[b, t-1, R + oy, R + ox]`` = probability that a
    vehicle starting in some cell with a heading in bin ``b`` (bin centres ``b 2 pi /
    n_headings``) lies in the cell offset ``(ox, oy)`` (cells) at a uniformly random instant of
    look-ahead step ``t``, under uniformly random actions. ``W = 2 R + 1``. Each
    ``table[b, t-1]`` sums to 1.
    """

    table: np.ndarray
    radius: int
    key: str
    params: dict = dc_field(repr=False)

    @property
    def n_headings(self) -> int:
        return int(self.table.shape[0])

    def heading_bin(self, headings: np.ndarray) -> np.ndarray:
        """Bin ``(V,)`` int of headings ``(V,)`` radians."""
        n = self.n_headings
        h = np.asarray(headings, dtype=np.float64)
        return np.rint(h / (2.0 * math.pi) * n).astype(np.int64) % n


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/covcon`` if set, else ``~/.cache/covcon``."""
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "covcon"


def _table_params(grid: MapGrid, params: SearchParams) -> dict:
    return {
        "version": _TABLE_VERSION,
        "step_x_cells": float(f"{params.step_length / grid.dx:.12g}"),
        "step_y_cells": float(f"{params.step_length / grid.dy:.12g}"),
        "turn_angles_deg": [float(f"{a:.12g}") for a in params.turn_angles_deg],
        "horizon": params.horizon,
        "headings": params.lut_headings,
        "rollouts": params.lut_rollouts,
        "seed": params.lut_seed,
        "samples": params.samples(grid),
    }


_TABLE_MEMO: dict[tuple[str, str], PresenceTable] = {}


def presence_table(grid: MapGrid, params: SearchParams,
                   cache_dir: str | os.PathLike | None = None,
                   use_cache: bool = True) -> PresenceTable:
    """The presence look-up table for these vehicles on this grid: loaded, or built and cached.

    The table depends only on the step length in cells, the actions, the horizon, the heading
    bins, the rollouts, the seed and the footprint samples; it is keyed by the SHA-256 of those
    and stored as ``presence-<key>.npz`` in ``cache_dir`` (default :func:`default_cache_dir`).
    ``use_cache=False`` builds it afresh and touches no file. An unwritable cache only warns.
    """
    tp = _table_params(grid, params)
    key = hashlib.sha256(json.dumps(tp, sort_keys=True).encode()).hexdigest()[:24]
    if not use_cache:
        return _make_table(_build_table(tp), key, tp)
    cdir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    memo_key = (key, str(cdir.resolve()))
    hit = _TABLE_MEMO.get(memo_key)
    if hit is not None:
        return hit
    path = cdir / f"presence-{key}.npz"
    tab = _load_table(path, key, _table_shape(tp))
    if tab is None:
        tab = _build_table(tp)
        _save_table(path, tab, key, tp)
    out = _make_table(tab, key, tp)
    if len(_TABLE_MEMO) > 16:
        _TABLE_MEMO.clear()
    _TABLE_MEMO[memo_key] = out
    return out


def _make_table(tab: np.ndarray, key: str, tp: dict) -> PresenceTable:
    r = (tab.shape[-1] - 1) // 2
    return PresenceTable(table=_readonly(tab), radius=r, key=key, params=dict(tp))


def _load_table(path: Path, key: str, shape: tuple[int, ...]) -> np.ndarray | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            tab = np.array(z["table"], dtype=np.float64)
    except (OSError, KeyError, ValueError):
        return None
    if tab.shape != shape or not np.all(np.isfinite(tab)) or np.any(tab < 0):
        return None
    return tab


def _save_table(path: Path, tab: np.ndarray, key: str, tp: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".presence-", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, table=tab, key=np.array(key), params=np.array(json.dumps(tp)))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        warnings.warn(f"presence table not cached at {path}: {exc}", RuntimeWarning,
                      stacklevel=3)


def _table_shape(tp: dict) -> tuple[int, int, int, int]:
    W = 2 * (math.ceil(tp["horizon"] * max(tp["step_x_cells"], tp["step_y_cells"])) + 1) + 1
    return (tp["headings"], tp["horizon"], W, W)


def _build_table(tp: dict) -> np.ndarray:
    """Monte-Carlo presence table ``(n_headings, T, W, W)`` from its parameters ``tp``."""
    sx, sy = tp["step_x_cells"], tp["step_y_cells"]
    turns = np.deg2rad(np.asarray(tp["turn_angles_deg"], dtype=np.float64))
    T, nh, n_roll, S = tp["horizon"], tp["headings"], tp["rollouts"], tp["samples"]
    R = math.ceil(T * max(sx, sy)) + 1
    W = 2 * R + 1
    symmetric = nh % 4 == 0 and abs(sx - sy) <= 1e-9 * max(sx, sy)
    n_sim = nh // 4 if symmetric else nh
    delta = 2.0 * math.pi / nh
    rng = np.random.default_rng(tp["seed"])
    frac = np.arange(1, S + 1) / S
    counts = np.zeros(n_sim * T * W * W)
    chunk = max(64, 2**19 // (T * S))        # bounded memory; fixed by tp, so deterministic
    t_off = (np.arange(T) * W * W)[None, :, None]
    for b in range(n_sim):
        done = 0
        while done < n_roll:
            m = min(chunk, n_roll - done)
            done += m
            start = rng.random((m, 2))                        # start point in its cell, cells
            th = (b + rng.random(m) - 0.5) * delta            # heading within bin b
            acts = rng.integers(0, len(turns), size=(m, T))
            head = th[:, None] + np.cumsum(turns[acts], axis=1)          # (m, T)
            ddx, ddy = sx * np.cos(head), sy * np.sin(head)
            ex = start[:, :1] + np.cumsum(ddx, axis=1)
            ey = start[:, 1:] + np.cumsum(ddy, axis=1)
            px = (ex - ddx)[:, :, None] + frac * ddx[:, :, None]         # (m, T, S)
            py = (ey - ddy)[:, :, None] + frac * ddy[:, :, None]
            ox = np.floor(px).astype(np.int64) + R
            oy = np.floor(py).astype(np.int64) + R
            idx = b * T * W * W + t_off + oy * W + ox
            counts += np.bincount(idx.ravel(), minlength=counts.size)
    tab = counts.reshape(n_sim, T, W, W) / (n_roll * S)
    if symmetric:
        q = [tab]
        for _ in range(3):
            # +90 degrees about the start cell's centre: offset (ox, oy) -> (-oy, ox).
            q.append(np.swapaxes(q[-1][..., ::-1, :], -1, -2))
        tab = np.concatenate(q, axis=0)
    return np.ascontiguousarray(tab)


def presence_maps(grid: MapGrid, table: PresenceTable, positions: np.ndarray,
                  headings: np.ndarray) -> np.ndarray:
    """Each vehicle's presence ``p_j(x, y, t)`` on the grid, ``(V, T, ny, nx)``.

    Read from the look-up table at the vehicle's current cell (its window clipped to the grid;
    presence off the grid is dropped) and heading bin. ``positions (V, 2)`` metres,
    ``headings (V,)`` radians.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    bins = table.heading_bin(headings)
    T, R = table.table.shape[1], table.radius
    ny, nx = grid.shape
    out = np.zeros((len(pos), T, ny, nx))
    cx, cy = _cell_coords(grid, pos)
    for j in range(len(pos)):
        gy0, gy1 = max(cy[j] - R, 0), min(cy[j] + R + 1, ny)
        gx0, gx1 = max(cx[j] - R, 0), min(cx[j] + R + 1, nx)
        if gy0 >= gy1 or gx0 >= gx1:
            continue
        ty0, tx0 = gy0 - (cy[j] - R), gx0 - (cx[j] - R)
        out[j, :, gy0:gy1, gx0:gx1] = table.table[bins[j], :, ty0:ty0 + gy1 - gy0,
                                                  tx0:tx0 + gx1 - gx0]
    return out


# --------------------------------------------------------------------------------------------
# Limited look-ahead DP (6.3.2) with cooperation (6.3.3)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Tree:
    """The look-ahead tree in the vehicle frame (origin at the vehicle, heading along +x).

    Nodes are the segments: depth ``k = 1..T`` holds ``A^k`` nodes, in base-``A`` order of
    their action prefixes. ``node_rel (Nn, S, 2)`` footprint samples (metres), ``node_depth
    (Nn,)`` 0-based, ``path_nodes (P, T)`` the node of each path at each depth, ``first (P,)``
    each path's first action, ``end_rel (P, 2)`` / ``end_head (P,)`` its final pose. Path
    ``p`` takes actions ``(a_1..a_T)`` with ``p = sum_k a_k A^(T-k)``.
    """

    node_rel: np.ndarray
    node_depth: np.ndarray
    path_nodes: np.ndarray
    first: np.ndarray
    end_rel: np.ndarray
    end_head: np.ndarray


@lru_cache(maxsize=32)
def _path_tree(step: float, turns: tuple[float, ...], T: int, S: int) -> _Tree:
    A = len(turns)
    P = A ** T
    acts = np.stack(np.unravel_index(np.arange(P), (A,) * T), axis=1)      # (P, T)
    head = np.cumsum(np.deg2rad(np.asarray(turns))[acts], axis=1)
    d = step * np.stack([np.cos(head), np.sin(head)], axis=-1)             # (P, T, 2)
    ends = np.cumsum(d, axis=1)
    frac = (np.arange(1, S + 1) / S)[None, None, :, None]
    rel = (ends - d)[:, :, None, :] + frac * d[:, :, None, :]              # (P, T, S, 2)
    offsets = np.concatenate([[0], np.cumsum(A ** np.arange(1, T + 1))])
    path_nodes = np.stack([offsets[k] + np.arange(P) // A ** (T - 1 - k) for k in range(T)],
                          axis=1)
    node_rel = np.empty((offsets[-1], S, 2))
    node_depth = np.empty(offsets[-1], dtype=np.int64)
    for k in range(T):
        q = np.arange(A ** (k + 1))
        node_rel[offsets[k] + q] = rel[q * A ** (T - 1 - k), k]
        node_depth[offsets[k] + q] = k
    return _Tree(node_rel=_readonly(node_rel), node_depth=_readonly(node_depth),
                 path_nodes=_readonly(path_nodes), first=_readonly(acts[:, 0].copy()),
                 end_rel=_readonly(ends[:, -1].copy()), end_head=_readonly(head[:, -1].copy()))


def _gain_weights(maps: ProbabilityMaps, params: SearchParams) -> np.ndarray:
    w = np.ones(maps.n_maps)
    if params.ignore_localised:
        w[localised(maps, params.found_threshold)] = 0.0
    return w


def _others_windows(grid: MapGrid, table: PresenceTable, pos: np.ndarray, hd: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sum_{j != i} sum_{t <= k} p_j`` on each vehicle's own window ``(V, T, W, W)``.

    Window ``i`` is centred on vehicle ``i``'s cell ``(cy_i, cx_i)`` (returned, unclipped):
    local ``(a, b)`` is grid cell ``(cy_i - R + a, cx_i - R + b)``.
    """
    V, R = len(pos), table.radius
    W = 2 * R + 1
    cum = np.cumsum(table.table[table.heading_bin(hd)], axis=1)           # (V, T, W, W)
    cx, cy = _cell_coords(grid, pos)
    loc = np.zeros_like(cum)
    for i in range(V):
        for j in range(V):
            ddx, ddy = int(cx[j] - cx[i]), int(cy[j] - cy[i])
            if j == i or abs(ddx) >= W or abs(ddy) >= W:
                continue
            a0, a1, b0, b1 = max(0, ddy), min(W, W + ddy), max(0, ddx), min(W, W + ddx)
            loc[i, :, a0:a1, b0:b1] += cum[j, :, a0 - ddy:a1 - ddy, b0 - ddx:b1 - ddx]
    return loc, cx, cy


def _orbits(params: SearchParams, grid: MapGrid) -> list[tuple[float, float]]:
    """``(turn, radius)`` of the tightest left and right circling orbits that fit the terrain.

    Circling with a constant turn ``theta`` visits the vertices of a regular polygon inscribed
    in a circle of radius ``step / (2 sin(|theta| / 2))``.
    """
    if not params.terminal_orbit:
        return []
    t = params.turns_rad
    x0, y0, x1, y1 = grid.bounds
    out = []
    left, right = t[(t > 0) & (t < math.pi)], t[(t < 0) & (t > -math.pi)]
    for th in ([float(left.max())] if left.size else []) + \
              ([float(right.min())] if right.size else []):
        r = params.step_length / (2.0 * math.sin(abs(th) / 2.0))
        if 2.0 * r < min(x1 - x0, y1 - y0):
            out.append((th, r))
    return out


def _terminal_values(grid: MapGrid, psum: np.ndarray, params: SearchParams, pos: np.ndarray,
                     hd: np.ndarray, tree: _Tree) -> np.ndarray:
    """Blurred map mass at each path's final cell ``(V, P)`` (0 off the grid).

    ``B = Ky @ M @ Kx^T`` with the 1-D Gaussian cell integrals of spread ``terminal_scale``
    (default ``T * step``): the map mass around a cell, per cell; evaluated on the rows and
    columns of the final cells only.
    """
    scale = params.terminal_scale or params.horizon * params.step_length
    ky, kx = _cell_kernels(grid, float(scale))
    ce, se = np.cos(hd)[:, None], np.sin(hd)[:, None]
    ex = pos[:, 0, None] + ce * tree.end_rel[None, :, 0] - se * tree.end_rel[None, :, 1]
    ey = pos[:, 1, None] + se * tree.end_rel[None, :, 0] + ce * tree.end_rel[None, :, 1]
    cell = _flat_cells(grid, ex, ey)
    ok = cell >= 0
    rows, ri = np.unique(np.where(ok, cell // grid.nx, 0), return_inverse=True)
    cols, ci = np.unique(np.where(ok, cell % grid.nx, 0), return_inverse=True)
    sub = ky[rows] @ psum.reshape(grid.shape) @ kx[cols].T
    return np.where(ok, sub[ri.reshape(cell.shape), ci.reshape(cell.shape)], 0.0)


def path_scores(state: SearchState, params: SearchParams,
                table: PresenceTable | None = None,
                cache_dir: str | os.PathLike | None = None) -> np.ndarray:
    """Score of every look-ahead path of every vehicle ``(V, A^T)`` [6.2]-[6.4].

    ``score = G - (L + 1) (infeasible + penalty)``. ``G = sum_k lambda^k delta_k sigma^_k``,
    ``sigma^_k`` the sum over the cells first swept at look-ahead step ``k`` of
    ``rho_xy^k sum_l w_l P(E_xy^l)`` (``w_l = 0`` for localised maps with
    ``ignore_localised``; ``rho = 1`` without cooperation); ``G <= L``. ``penalty`` (0 for a
    feasible path): over the footprint samples off the grid, ``1 + (distance off) / step``,
    plus (``terminal_orbit``) by how far, in steps, the smaller of the two circling orbits
    from the final pose sticks out of the terrain. Path ``p`` takes actions ``(a_1..a_T)``
    with ``p = sum_k a_k A^(T-k)``. ``table``: the presence table (loaded or built from
    ``cache_dir`` when needed and not given).
    """
    grid, maps = state.maps.grid, state.maps
    T, S = params.horizon, params.samples(grid)
    tree = _path_tree(params.step_length, params.turn_angles_deg, T, S)
    pos, hd = state.positions, state.headings
    V, ncell, nx = len(pos), grid.n_cells, grid.nx
    x0, y0, x1, y1 = grid.bounds
    step = params.step_length
    c, s = np.cos(hd)[:, None, None], np.sin(hd)[:, None, None]
    rx, ry = tree.node_rel[None, :, :, 0], tree.node_rel[None, :, :, 1]
    wx = pos[:, 0, None, None] + c * rx - s * ry                          # (V, Nn, S)
    wy = pos[:, 1, None, None] + s * rx + c * ry
    cells = _flat_cells(grid, wx, wy)
    ok = cells >= 0
    cells = np.where(ok, cells, ncell)                                    # ncell: dummy slot
    off = (np.maximum(x0 - wx, 0) + np.maximum(wx - x1, 0) + np.maximum(y0 - wy, 0)
           + np.maximum(wy - y1, 0))
    node_pen = np.where(ok, 0.0, 1.0 + off / step).sum(axis=-1)          # (V, Nn)
    pen = node_pen[:, tree.path_nodes].sum(axis=-1)                       # (V, P)
    orbits = _orbits(params, grid)
    if orbits:
        ce, se = np.cos(hd)[:, None], np.sin(hd)[:, None]
        ex = pos[:, 0, None] + ce * tree.end_rel[None, :, 0] - se * tree.end_rel[None, :, 1]
        ey = pos[:, 1, None] + se * tree.end_rel[None, :, 0] + ce * tree.end_rel[None, :, 1]
        he = hd[:, None] + tree.end_head[None, :]
        viol = np.full(pen.shape, np.inf)
        for th, r in orbits:
            ang = he + th / 2.0 + math.copysign(math.pi / 2.0, th)
            ocx, ocy = ex + r * np.cos(ang), ey + r * np.sin(ang)
            v = np.maximum.reduce([np.zeros_like(ocx), x0 - (ocx - r), ocx + r - x1,
                                   y0 - (ocy - r), ocy + r - y1])
            viol = np.minimum(viol, v)
        pen = pen + viol / step

    # Samples of each path, then the first visit of each cell: sorting key = cell * TS + sample
    # index puts each cell's earliest sample first.
    TS = T * S
    pc = cells[:, tree.path_nodes].reshape(V, -1, TS)                     # (V, P, TS)
    key = np.sort(pc * TS + np.arange(TS), axis=-1)
    cell_s = key // TS
    dep = (key - cell_s * TS) // S
    first = np.ones(key.shape, dtype=bool)
    first[..., 1:] = cell_s[..., 1:] != cell_s[..., :-1]

    w = _gain_weights(maps, params)
    psum = np.zeros(ncell + 1)
    psum[:ncell] = w @ maps.p.reshape(maps.n_maps, -1)
    wk = (params.discount * params.survival) ** np.arange(1, T + 1)      # lambda^k delta_k
    val = psum[cell_s] * wk[dep] * first
    if params.cooperation and V > 1:
        if table is None:
            table = presence_table(grid, params, cache_dir)
        elif table.params != _table_params(grid, params):
            raise ValueError("the presence table was built for other vehicles, grid or table "
                             "parameters than these")
        loc, cx, cy = _others_windows(grid, table, pos, hd)
        R, W = table.radius, 2 * table.radius + 1
        a = np.clip(cell_s // nx - (cy - R)[:, None, None], 0, W - 1)
        b = np.clip(cell_s % nx - (cx - R)[:, None, None], 0, W - 1)
        idx = ((np.arange(V)[:, None, None] * T + dep) * W + a) * W + b
        val = val * np.exp(-loc.reshape(-1)[idx])
    gain = val.sum(axis=-1)
    if params.terminal_weight > 0:
        gain = gain + params.terminal_weight * wk[-1] * (params.discount * params.survival) \
            * _terminal_values(grid, psum[:ncell], params, pos, hd, tree)
    return gain - (maps.n_maps + 1.0) * ((pen > 0) + pen)


def decide(state: SearchState, params: SearchParams, table: PresenceTable | None = None,
           cache_dir: str | os.PathLike | None = None) -> np.ndarray:
    """Next action of every vehicle ``(V,)`` (indices into ``turn_angles_deg``).

    The first action of the best path of :func:`path_scores` (rolling horizon); decisions are
    simultaneous, all from the same state.
    """
    scores = path_scores(state, params, table, cache_dir)
    tree = _path_tree(params.step_length, params.turn_angles_deg, params.horizon,
                      params.samples(state.maps.grid))
    return tree.first[np.argmax(scores, axis=1)]


def lookahead_paths(state: SearchState, params: SearchParams,
                    table: PresenceTable | None = None,
                    cache_dir: str | os.PathLike | None = None) -> np.ndarray:
    """Each vehicle's best look-ahead path [6.2]: ``(V, T + 1, 2)`` metres, the vehicle's
    position then the end of each of the T steps of the path whose first action
    :func:`decide` takes (for drawing; the rolling horizon re-plans every step)."""
    scores = path_scores(state, params, table, cache_dir)
    T = params.horizon
    tree = _path_tree(params.step_length, params.turn_angles_deg, T,
                      params.samples(state.maps.grid))
    best = np.argmax(scores, axis=1)                                         # (V,)
    # step k of path P ends at its node at depth k: that node's last footprint sample
    rel = tree.node_rel[tree.path_nodes[best], -1]                          # (V, T, 2)
    c, s = np.cos(state.headings)[:, None], np.sin(state.headings)[:, None]
    pts = np.stack([c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1]],
                   axis=-1) + state.positions[:, None, :]
    return np.concatenate([state.positions[:, None, :], pts], axis=1)


def move(state: SearchState, params: SearchParams, actions: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Apply one action per vehicle: turn, then fly one step straight.

    Returns new ``positions (V, 2)`` metres, ``headings (V,)`` radians and each vehicle's
    footprint (sorted unique flat cell indices of the cells swept in this step).
    """
    a = np.asarray(actions, dtype=np.int64).reshape(-1)
    V = len(state.positions)
    if a.shape != (V,) or np.any((a < 0) | (a >= len(params.turn_angles_deg))):
        raise ValueError(f"actions must be {V} indices into turn_angles_deg")
    hd = state.headings + params.turns_rad[a]
    step = params.step_length
    new = state.positions + step * np.stack([np.cos(hd), np.sin(hd)], axis=1)
    S = params.samples(state.maps.grid)
    fps = tuple(_segment_cells(state.maps.grid, state.positions[v], new[v], S)
                for v in range(V))
    return _readonly(new), _readonly(_wrap(hd)), fps


def observe_targets(footprints: Sequence[np.ndarray], target_cells: np.ndarray, gamma: float,
                    eps: float, rng: np.random.Generator) -> np.ndarray:
    """Draw detections ``(V, n_targets)`` bool (the sensing rule of the module docstring).

    ``target_cells (n_targets,)``: the true flat cells (-1: off the grid, never in a
    footprint). A detection is ``u < gamma`` when the cell is in the footprint, ``u < eps``
    otherwise, with ``u = rng.random((V, n_targets))``; an empty footprint observes nothing.
    """
    g, e = _check_rates(gamma, eps)
    tc = np.asarray(target_cells, dtype=np.int64).reshape(-1)
    V = len(footprints)
    u = rng.random((V, len(tc)))
    hit = np.array([[t >= 0 and bool(np.any(fp == t)) for t in tc] for fp in footprints],
                   dtype=bool).reshape(V, len(tc))
    empty = np.array([np.asarray(fp).size == 0 for fp in footprints], dtype=bool)
    det = np.where(hit, u < g, u < e)
    det[empty] = False
    return det


@dataclass(frozen=True, eq=False)
class StepRecord:
    """What one search step did: ``actions (V,)``, ``footprints`` (V arrays of flat cells),
    ``detected (V, n_targets)`` bool, ``newly_found (n_targets,)`` bool."""

    actions: np.ndarray
    footprints: tuple[np.ndarray, ...]
    detected: np.ndarray
    newly_found: np.ndarray


def search_step(state: SearchState, params: SearchParams, targets: np.ndarray,
                rng: np.random.Generator, table: PresenceTable | None = None,
                cache_dir: str | os.PathLike | None = None) -> tuple[SearchState, StepRecord]:
    """One decision step of the search mission: decide, move, sense, update the maps.

    ``targets (n_targets, 2)``: the true target positions, metres (the world, not the belief).
    Deterministic for a given ``rng`` state.
    """
    maps = state.maps
    tcells = _target_cells(maps, targets)
    actions = decide(state, params, table, cache_dir)
    pos, hd, fps = move(state, params, actions)
    det = observe_targets(fps, tcells, params.gamma, params.eps, rng)
    new_maps = apply_observations(maps, fps, det, params.gamma, params.eps)
    hit = targets_found(new_maps, targets, params.found_threshold)
    newly = hit & ~state.found
    found = state.found | hit
    found_step = np.where(newly, state.k + 1, state.found_step)
    new = SearchState(maps=new_maps, positions=pos, headings=hd, found=_readonly(found),
                      found_step=_readonly(found_step), k=state.k + 1)
    return new, StepRecord(actions=_readonly(actions.copy()), footprints=fps,
                           detected=_readonly(det), newly_found=_readonly(newly))


# --------------------------------------------------------------------------------------------
# Priority from the maps (6.4.1)
# --------------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _cell_kernels(grid: MapGrid, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """1-D cell integrals of the normalised Gaussian: ``Ky (ny, ny)``, ``Kx (nx, nx)``.

    ``K[i, j] = Phi((e_{j+1} - c_i) / sigma) - Phi((e_j - c_i) / sigma)`` (centres ``c``, edges
    ``e``), taken on the tail side so far cells keep their digits; always >= 0.
    """
    xc, yc = grid.centers()
    out = []
    for cen, edges in ((yc, grid.y_edges()), (xc, grid.x_edges())):
        za = (edges[None, :-1] - cen[:, None]) / (sigma * _SQRT2)
        zb = (edges[None, 1:] - cen[:, None]) / (sigma * _SQRT2)
        k = 0.5 * (erf(zb) - erf(za))
        k = np.where(za > 0, 0.5 * (erfc(za) - erfc(zb)), k)
        k = np.where(zb < 0, 0.5 * (erfc(-zb) - erfc(-za)), k)
        out.append(_readonly(np.maximum(k, 0.0)))
    return out[0], out[1]


def map_priority(maps: ProbabilityMaps, sigma: float,
                 normalisation: Normalisation = "source",
                 include_virtual: bool = False) -> GridDensity:
    """Priority of the service vehicles from the probability maps [6.6], [6.7].

    ``phi(q) = sum_l sum_cells (P(E_cell^l) / A_cell) int_cell phi_k(q, q_c) dq_c`` with the
    Gaussian kernel ``phi_k(q, q_c) = c exp(-||q - q_c||^2 / (2 sigma^2))``:
    ``normalisation="source"``: ``c = 1 / (sigma sqrt(2 pi))`` as printed in [6.9]
    (docs/model.md A1);
    ``"pdf"``: ``c = 1 / (2 pi sigma^2)``, the normalised 2-D kernel.
    ``P / A_cell`` is the piecewise-constant target density that [6.7] discretises ([6.7] as
    printed omits the ``1/A_cell``, which only rescales phi by the cell area); with it a map
    concentrated on a target's cell gives, for ``sigma >> cell``, the exact priority
    ``phi_k(q, q_target)``.

    The cell integrals are exact (separable erf differences) and the convolution is separable:
    ``phi = (c 2 pi sigma^2 / A_cell) Ky @ (sum_l P_l) @ Kx^T``. The result is evaluated at the
    cell centres and returned as a :class:`sim.GridDensity` on the maps' grid (value per cell).

    Its integral over the plane is ``c 2 pi sigma^2`` times the number of targets summed
    (each map holds one expected target): ``n_targets`` for ``"pdf"``,
    ``n_targets sigma sqrt(2 pi)`` (metres) for ``"source"``; over the terrain it is less by
    the kernel mass that falls outside. ``include_virtual`` adds the virtual maps (off by
    default: a virtual target needs no service). With no map to sum, phi is 0 everywhere.

    Parameters
    ----------
    maps:
        ``p (L, ny, nx)``.
    sigma:
        Kernel spread, metres (70 m in simulation, 0.2 m in the lab).
    """
    sg = _finite_float("sigma", sigma)
    if sg <= 0:
        raise ValueError(f"sigma must be > 0, got {sigma!r}")
    if normalisation not in ("source", "pdf"):
        raise ValueError(f"normalisation must be 'source' or 'pdf', got {normalisation!r}")
    grid = maps.grid
    n = maps.n_maps if include_virtual else maps.n_targets
    total = maps.p[:n].sum(axis=0)
    ky, kx = _cell_kernels(grid, sg)
    scale = (1.0 if normalisation == "pdf" else sg * math.sqrt(2.0 * math.pi)) / grid.cell_area
    phi = (ky @ total @ kx.T) * scale
    return GridDensity(values=phi, bounds=grid.bounds)
