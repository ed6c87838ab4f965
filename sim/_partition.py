"""Partition of the field among agents: Voronoi [2.1], MW-Voronoi [3.3], guaranteed Voronoi
[4.3] and guaranteed MW-Voronoi [4.9] (the definition, docs/model.md A4), optionally r-limited (A5).

Two implementations share one entry point, :func:`partition`:

- **exact**: plain Voronoi of a convex field without obstacles under a Uniform or Gaussian
  mixture density. Cells are the field polygon cut by the bisectors of each agent's
  Delaunay neighbours (compiled clipping), moments are closed form per polygon.
- **raster**: everything else (curved mw / gv / gmw boundaries, obstacles, grid densities,
  r-limited cells). Pixel centres are assigned exactly by the partition's rule with
  tile culling; each pixel carries its exact density integral and moments, so the only
  error is that a pixel straddling a boundary goes wholly to one side.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import Delaunay, QhullError

from . import _kernels
from ._cells import Cells
from ._density import Density, GaussianMixture, PixelMoments, Uniform
from ._field import Field
from ._grid import RasterGrid
from ._vocab import PartitionKind, partition_kinds, partition_traits

__all__ = ["DEFAULT_RESOLUTION", "ViewCells", "coverage_cost", "partition", "view_cells"]

DEFAULT_RESOLUTION = 512
"""Raster pixels along the field's longer side when ``resolution`` is not given."""

MAX_AGENTS = 100_000
PARALLEL_VIEWS = 8  #: views from which ``view_cells`` uses threads
PARALLEL_CELLS = 4000  #: exact cells from which ``clip_cells`` uses threads


def _vector(values: object, n: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contain NaN or infinity")
    return arr


def _names(*, weighted: bool | None = None, guaranteed: bool | None = None) -> str:
    """The kinds with these traits for a message: 'mw' and 'gmw'."""
    return " and ".join(repr(k) for k in partition_kinds(weighted=weighted,
                                                          guaranteed=guaranteed))


def _check(positions: object, field: Field, density: Density, kind: str, weights: object,
           radii: object, comm_range: float | None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    traits = partition_traits(kind)
    if not isinstance(field, Field):
        raise TypeError(f"field must be a sim.Field, got {type(field).__name__}")
    if not isinstance(density, Density):
        raise TypeError(f"density must be a sim density, got {type(density).__name__}")
    p = np.array(positions, dtype=np.float64, copy=True)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {p.shape}")
    n = len(p)
    if n == 0:
        raise ValueError("positions: need at least one agent")
    if n > MAX_AGENTS:
        raise ValueError(f"positions: at most {MAX_AGENTS} agents, got {n}")
    if not np.all(np.isfinite(p)):
        raise ValueError("positions contain NaN or infinity")
    if not np.all(field.contains(p)):  # inside the free area: valid (the quick test)
        field.validate_positions(p)

    if weights is not None and not traits.weighted:
        raise ValueError(f"weights apply to kinds {_names(weighted=True)}, not {kind!r}")
    w = np.ones(n) if weights is None else _vector(weights, n, "weights")
    if np.any(w <= 0):
        i = int(np.flatnonzero(w <= 0)[0])
        raise ValueError(f"weights[{i}] = {w[i]} must be > 0 (an agent with health 0 leaves "
                         f"the partition: drop it before partitioning)")
    if radii is not None and not traits.guaranteed:
        raise ValueError(f"radii apply to kinds {_names(guaranteed=True)}, not {kind!r}")
    r = np.zeros(n) if radii is None else _vector(radii, n, "radii")
    if np.any(r < 0):
        i = int(np.flatnonzero(r < 0)[0])
        raise ValueError(f"radii[{i}] = {r[i]} must be >= 0")
    if comm_range is None:
        clip = np.inf
    else:
        clip = float(comm_range)
        if not (np.isfinite(clip) and clip > 0):
            raise ValueError(f"comm_range must be finite and > 0, got {comm_range!r}")
    return p, w, r, clip


def partition(positions: np.ndarray, field: Field, density: Density,
              kind: PartitionKind = "voronoi", weights: np.ndarray | None = None,
              radii: np.ndarray | None = None, comm_range: float | None = None,
              resolution: int | None = None, focus: int | None = None) -> Cells:
    """Partition ``field`` among agents at ``positions`` and integrate ``density`` over cells.

    Parameters
    ----------
    positions: ``(N, 2)`` agent positions p_i, m; inside the field, outside obstacles.
    field: the mission area.
    density: priority phi (``Uniform``, ``GaussianMixture``, ``GridDensity``).
    kind: "voronoi" [2.1]; "mw" [3.3] with d_i = ||q - p_i|| / w_i; "gv" [4.3] with discs
        (p_i, r_i); "gmw" [4.9]: q in W_i iff (||q - p_i|| + r_i) / w_i <= (||q - p_j|| -
        r_j) / w_j for all j != i (the definition, not the printed boundary; docs/model.md A4).
    weights: ``(N,)`` w_i > 0 for mw / gmw (alpha_i = 1 / w_i^2 in [3.2]; health h_i gives
        w_i = sqrt(h_i) in [4.8]). Default all 1.
    radii: ``(N,)`` r_i >= 0 for gv / gmw (r = v_max * age of the information). Default 0.
    comm_range: r-limited cells W_i cap B(p_i, r/2) (docs/model.md A5); points outside every
        agent's disc are neutral.
    resolution: raster pixels along the longer side. ``None`` uses the exact path where it
        applies (voronoi, no obstacles, no comm_range, Uniform or GaussianMixture) and
        ``DEFAULT_RESOLUTION`` otherwise; an integer always uses the raster.
    focus: compute only this agent's cell (raster path; the others get mass 0, the neutral
        mass is not computed (0) and pixels not examined are labelled -3). For an agent that
        builds its own cell from its own information vector, this costs about its cell's
        area instead of the field's.

    Returns
    -------
    Cells. Agents that coincide (same position, weight and zero radius) share one region
    equally: each gets its full shape and centroid and an equal share of its mass and
    second moment, so the result does not depend on their order; raster labels name the
    lowest of their indices. (Coincident agents with radii > 0 contest every point, so
    their guaranteed cells are empty, as [4.3] says.) Inputs are never modified.
    """
    p, w, r, clip = _check(positions, field, density, kind, weights, radii, comm_range)
    if clip >= 2.0 * field.diameter:  # discs of radius r/2 cover the field: no limit
        clip = np.inf
    if focus is not None and not (0 <= int(focus) < len(p)):
        raise ValueError(f"focus must be an agent index in 0..{len(p) - 1}, got {focus!r}")
    traits = partition_traits(kind)
    wk = w if traits.weighted else np.ones(len(p))
    rk = r if traits.guaranteed else np.zeros(len(p))
    # Coincident zero-radius agents: partition the distinct ones, then share.
    shared = None
    if _may_coincide(p):
        key = np.column_stack([p, wk, np.where(rk > 0, np.arange(len(p)), -1.0)])
        _, first, inverse, counts = np.unique(key, axis=0, return_index=True,
                                              return_inverse=True, return_counts=True)
        if len(first) < len(p):
            shared = (first, inverse.ravel(), counts)
    if shared is not None:
        cells = _shared(p, w, r, clip, field, density, kind, resolution, focus, *shared)
    else:
        cells = _partition_distinct(p, w, r, clip, field, density, kind, resolution, focus)
    # the rule the cells were built by, so they can trace their exact boundaries
    return replace(cells, field=field, weights=wk.copy(), radii=rk.copy(),
                   comm_range=None if clip == np.inf else clip)


def _shared(p, w, r, clip, field, density, kind, resolution, focus, first, inverse, counts
            ) -> Cells:
    """Partition distinct agents and give coincident ones equal shares of their region."""
    order = np.argsort(first)  # unique rows in order of their lowest original index
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    keep = first[order]
    u_of = rank[inverse]  # original agent -> index among the distinct agents
    sub_focus = None if focus is None else int(u_of[int(focus)])
    sub = _partition_distinct(p[keep], w[keep], r[keep], clip, field, density, kind,
                              resolution, sub_focus)
    share = 1.0 / counts[order][u_of]
    labels = None
    if sub.labels is not None:
        labels = np.where(sub.labels >= 0, keep[np.maximum(sub.labels, 0)], sub.labels)
        labels = labels.astype(np.int32)
    mass = sub.mass[u_of] * share
    if focus is not None:
        mass = np.where(u_of == sub_focus, mass, 0.0)
    polygons = None if sub.polygons is None else tuple(sub.polygons[j] for j in u_of)
    return Cells(kind=sub.kind, method=sub.method, positions=p, mass=mass,
                 centroid=np.where((mass > 0)[:, None], sub.centroid[u_of], p),
                 second_moment=np.where(mass > 0, sub.second_moment[u_of] * share, 0.0),
                 neutral_mass=sub.neutral_mass, total_mass=sub.total_mass, polygons=polygons,
                 labels=labels, grid=sub.grid)


def _may_coincide(p: np.ndarray) -> bool:
    """Whether two of the positions ``(N, 2)`` may coincide: only where two x are equal
    (a cheap test before the exact one)."""
    xs = np.sort(p[:, 0])
    return bool(np.any(xs[1:] == xs[:-1]))


def _partition_distinct(p, w, r, clip, field, density, kind, resolution, focus) -> Cells:
    exact_ok = (partition_traits(kind).polygonal and clip == np.inf and not field.has_obstacles
                and isinstance(density, (Uniform, GaussianMixture)))
    if resolution is None and exact_ok and focus is None:
        return _exact_voronoi(p, field, density)
    grid = RasterGrid.for_field(field, DEFAULT_RESOLUTION if resolution is None else resolution)
    return _raster(p, w, r, clip, field, density, kind, grid,
                   -1 if focus is None else int(focus))[0]


def _raster(p: np.ndarray, w: np.ndarray, r: np.ndarray, clip: float, field: Field,
            density: Density, kind: PartitionKind, grid: RasterGrid, focus: int = -1,
            truth: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Cells, float]:
    """The raster cells; with ``truth`` = (true positions ``(N, 2)``, coef ``(N,)``) also
    the cost on the (MW-)Voronoi of the true positions (``team_cells``), else NaN."""
    n = len(p)
    pm = density.pixel_moments(field, grid)
    traits = partition_traits(kind)
    inv_w = 1.0 / w if traits.weighted else np.ones(n)
    rr = r if traits.guaranteed else np.zeros(n)
    clip2 = np.full(n, (clip / 2.0) ** 2 if np.isfinite(clip) else np.inf)
    labels = np.empty(grid.shape, dtype=np.int32)
    acc = np.zeros((_kernels.N_CHUNKS, n, 4))
    neutral = np.zeros(_kernels.N_CHUNKS)
    t, coef = (p, np.zeros(0)) if truth is None else truth
    h_neutral = np.zeros(0 if truth is None else _kernels.N_CHUNKS)
    blocks = np.zeros((0, 0, 4)) if truth is None else _block_sums(pm, grid)[1]
    _kernels.raster_assign(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
                           inv_w, rr, clip2, pm.mass, pm.cx, pm.cy, pm.inertia, pm.inside,
                           grid.x0, grid.y0, grid.dx, bool(np.any(rr > 0)), focus, labels,
                           acc, neutral, np.ascontiguousarray(t[:, 0]),
                           np.ascontiguousarray(t[:, 1]), coef, h_neutral, blocks)
    tot = acc.sum(axis=0)
    neutral_mass = float(neutral.sum())
    if focus >= 0:  # the others were seen only near the focus agent: drop their partials
        keep = tot[focus].copy()
        tot[:] = 0.0
        tot[focus] = keep
        neutral_mass = 0.0
    mass = tot[:, 0]
    first = tot[:, 1:3] - mass[:, None] * p  # int (q - p_i) phi over the cell
    centroid = _centroids(p, mass, first)
    cost = math.nan
    if truth is not None:  # the cells' second moments about the true positions (parallel
        e = p - t          # axis; 0 for the agents held exactly), plus the neutral pixels
        about = tot[:, 3] + 2.0 * np.sum(e * first, axis=1) + mass * np.sum(e * e, axis=1)
        cost = float(coef @ about + h_neutral.sum())
    return Cells(kind=kind, method="raster", positions=p, mass=mass, centroid=centroid,
                 second_moment=tot[:, 3], neutral_mass=neutral_mass, total_mass=pm.total,
                 labels=labels, grid=grid), cost


def team_cells(positions: np.ndarray, field: Field, density: Density, kind: PartitionKind,
               weights: np.ndarray | None, radii: np.ndarray | None, resolution: int | None,
               truth: np.ndarray, coef: np.ndarray) -> tuple[Cells, float | None]:
    """``partition(positions, ...)`` of a guaranteed kind and, from the same pass when it
    can, H = sum_i coef_i int_{V_i} ||q - t_i||^2 phi on the (MW-)Voronoi cells V_i of the
    true positions ``truth (N, 2)`` [4.7; Figs. 4.8, 4.10] (else None: use
    ``coverage_cost``).

    It can when every true position lies within its disc (||t_i - p_i|| <= r_i, exactly
    where r_i = 0) and coef_i = 1 / w_i^2 (or all coef equal for gv): a point of a
    guaranteed cell W_i then has the same owner on the true cells, since (||q - t_i|| /
    w_i <= (||q - p_i|| + r_i) / w_i <= (||q - p_j|| - r_j) / w_j <= ||q - t_j|| / w_j), so
    only the neutral pixels need the (MW-)Voronoi rule. The same number as
    ``coverage_cost`` to rounding (1e-9 of r is allowed for the discs, whose radii come
    from v_max * age: a vehicle at its top speed reaches the rim).
    """
    p, w, r, _ = _check(positions, field, density, kind, weights, radii, None)
    t = np.asarray(truth, dtype=np.float64).reshape(p.shape)
    coef = np.broadcast_to(np.asarray(coef, dtype=np.float64), (len(p),))
    traits = partition_traits(kind)
    wk = w if traits.weighted else np.ones(len(p))
    cw = coef * wk * wk  # the same for every agent when coef_i = c / w_i^2
    held = np.where(r > 0, np.linalg.norm(t - p, axis=1) <= r * (1.0 + 1e-9),
                    np.all(t == p, axis=1))
    usable = bool(traits.guaranteed and np.all(held)
                  and np.allclose(cw, cw[0], rtol=1e-12, atol=0.0))
    # coincident agents share regions: the general path handles them
    if not usable or _may_coincide(p) or _may_coincide(t):
        return partition(p, field, density, kind=kind, weights=weights, radii=radii,
                         resolution=resolution), None
    grid = RasterGrid.for_field(field, DEFAULT_RESOLUTION if resolution is None else resolution)
    cells, cost = _raster(p, w, r, np.inf, field, density, kind, grid,
                          truth=(t, np.ascontiguousarray(coef)))
    return replace(cells, field=field, weights=wk.copy(), radii=r.copy(),
                   comm_range=None), cost


# Tile and block sums of each pixel-moment raster, for ``coverage_cost`` (kept while the
# raster is).
_BLOCK_SUMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _block_sums(pm: PixelMoments, grid: RasterGrid) -> tuple[np.ndarray, np.ndarray]:
    """The density's moments over each tile and each block of the raster
    (``block_moments``: ``(nty, ntx, 4)``, ``(nby, nbx, 4)``), kept while ``pm`` is."""
    sums = _BLOCK_SUMS.get(pm)
    if sums is None:
        sums = tuple(np.empty((-(-grid.ny // size), -(-grid.nx // size), 4))
                     for size in (_kernels.TILE, _kernels.BLOCK))
        for size, a in zip((_kernels.TILE, _kernels.BLOCK), sums, strict=True):
            _kernels.block_moments(pm.mass, pm.cx, pm.cy, pm.inertia, pm.inside, size, a)
        _BLOCK_SUMS[pm] = sums
    return sums


def coverage_cost(positions: np.ndarray, field: Field, density: Density, coef: np.ndarray,
                  kind: PartitionKind = "voronoi", weights: np.ndarray | None = None,
                  resolution: int | None = None) -> float:
    """H = sum_i coef_i int_{V_i} ||q - p_i||^2 phi over the (MW-)Voronoi cells V_i [2.2,
    3.1, 4.7] of ``positions (N, 2)``, without building the cells.

    The same number as ``partition(...).cost(coef)`` (to rounding: the sums run in another
    order), with the same choice of exact or raster path. On the raster only the pixels
    near a cell boundary are visited one by one; a tile wholly inside one cell adds its
    precomputed moments. ``kind`` "voronoi" or "mw" (``weights (N,)`` w_i); coincident
    agents share their region equally, as in ``partition``.
    """
    traits = partition_traits(kind)
    if traits.guaranteed:
        raise ValueError(f"kind must be {' or '.join(map(repr, partition_kinds(guaranteed=False)))}"
                         f", got {kind!r}")
    p, w, _, _ = _check(positions, field, density, kind, weights, None, None)
    coef = np.broadcast_to(np.asarray(coef, dtype=float), (len(p),))
    exact_ok = traits.polygonal and not field.has_obstacles and isinstance(
        density, (Uniform, GaussianMixture))
    if resolution is None and exact_ok:
        return partition(p, field, density, kind, resolution=resolution).cost(coef)
    wk = w if traits.weighted else np.ones(len(p))
    if _may_coincide(p):
        uniq, inverse = np.unique(np.column_stack([p, wk]), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        if len(uniq) < len(p):  # equal shares of one region: the group's mean coefficient
            coef = np.bincount(inverse, coef) / np.bincount(inverse)
            p, wk = uniq[:, :2], uniq[:, 2]
    grid = RasterGrid.for_field(field, DEFAULT_RESOLUTION if resolution is None else resolution)
    pm = density.pixel_moments(field, grid)
    tiles, blocks = _block_sums(pm, grid)
    out = np.zeros(_kernels.N_CHUNKS)
    _kernels.raster_cost(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
                         1.0 / wk, np.ascontiguousarray(coef, dtype=float), pm.mass, pm.cx,
                         pm.cy, pm.inertia, pm.inside, tiles, blocks, grid.x0, grid.y0, grid.dx,
                         out)
    return float(out.sum())


def _centroids(p: np.ndarray, mass: np.ndarray, first_about_p: np.ndarray) -> np.ndarray:
    """C_i = p_i + int (q - p_i) phi / M_i; C_i = p_i for an empty region (never NaN)."""
    safe = np.where(mass > 0, mass, 1.0)
    c = p + first_about_p / safe[:, None]
    return np.where((mass > 0)[:, None] & np.isfinite(c), c, p)


def _neighbours(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (CSR) that include every Voronoi neighbour of the distinct sites q."""
    m = len(q)
    if m == 1:
        return np.zeros(2, np.int64), np.zeros(0, np.int64)
    if m >= 3:
        try:
            ptr, idx = Delaunay(q).vertex_neighbor_vertices
            return ptr.astype(np.int64), idx.astype(np.int64)
        except QhullError:
            pass  # collinear (or numerically so): handled below
    centred = q - q.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if len(s) < 2 or s[1] <= 1e-9 * max(s[0], 1e-300):
        # Collinear sites: the Voronoi neighbours are the adjacent sites along the line.
        order = np.argsort(centred @ vt[0], kind="stable")
        rank = np.empty(m, np.int64)
        rank[order] = np.arange(m)
        lists = [[order[k] for k in (rank[i] - 1, rank[i] + 1) if 0 <= k < m]
                 for i in range(m)]
    else:
        lists = [[j for j in range(m) if j != i] for i in range(m)]  # tiny/odd sets only
    ptr = np.cumsum([0] + [len(x) for x in lists]).astype(np.int64)
    idx = np.array([j for x in lists for j in x], dtype=np.int64)
    return ptr, idx


# Densities are immutable: their integral over a field is kept per instance (weakly) and field.
_TOTALS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _total_mass(density: Density, field: Field) -> float:
    per = _TOTALS.setdefault(density, {})
    if field not in per:
        if len(per) >= 4:
            per.clear()
        per[field] = density.integrate(field)
    return per[field]


def _exact_voronoi(p: np.ndarray, field: Field, density: Uniform | GaussianMixture) -> Cells:
    """Exact Voronoi cells of distinct positions ``p`` (``partition`` shares coincident
    agents' cells before it gets here)."""
    ptr, idx = _neighbours(p)
    poly = field.vertices
    deg = int(np.max(np.diff(ptr))) if len(p) > 1 else 0
    maxv = len(poly) + deg + 2
    out = np.zeros((len(p), maxv, 2))
    counts = np.zeros(len(p), np.int64)
    # few cells: this thread (a parallel launch costs more than it saves)
    clip_cells = _kernels.clip_cells if len(p) >= PARALLEL_CELLS else _kernels.clip_cells_serial
    clip_cells(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), poly, ptr, idx,
               out, counts)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    verts = out[np.arange(maxv)[None, :] < counts[:, None]]
    mass, first_about, second = density.polygon_moments(verts, offsets, p)
    ends = offsets.tolist()
    polys = tuple(verts[a:b] for a, b in zip(ends[:-1], ends[1:], strict=True))
    return Cells(kind="voronoi", method="exact", positions=p, mass=mass,
                 centroid=_centroids(p, mass, first_about), second_moment=second,
                 neutral_mass=0.0, total_mass=_total_mass(density, field), polygons=polys)


@dataclass(frozen=True, eq=False)
class ViewCells:
    """The focus agent's own cell in each of V views (information vectors)."""

    mass: np.ndarray  #: ``(V,)`` M = int_W phi over the focus agent's cell
    centroid: np.ndarray  #: ``(V, 2)`` C, m (the focus agent's position for an empty cell)
    second_moment: np.ndarray  #: ``(V,)`` int_W ||q - p||^2 phi about the focus agent, m^2

    def __post_init__(self) -> None:
        for a in (self.mass, self.centroid, self.second_moment):
            a.setflags(write=False)


def view_cells(views: np.ndarray, field: Field, density: Density, focus: np.ndarray,
               kind: PartitionKind = "voronoi", weights: np.ndarray | None = None,
               radii: np.ndarray | None = None, comm_range: float | None = None,
               resolution: int | None = None, present: np.ndarray | None = None
               ) -> ViewCells:
    """Each view's own (focused) cell, all views in one pass.

    View v is the partition input ``views[v]`` ``(V, N, 2)`` (positions, m), ``radii[v]``
    ``(V, N)`` (gv / gmw), the shared ``weights`` ``(N,)`` (mw / gmw) and, when ``present``
    ``(V, N)`` bool is given, only the agents it marks; ``focus[v]`` is the agent whose cell
    is wanted (present in its view). The result equals, to the last bit,
    ``partition(views[v][present[v]], ..., focus=...)`` of each view on the raster (as
    ``focus`` always does), at a cost of about the focus cells' areas: the work the views
    share (the agents most of them hold alike) is done once [4.3, 4.9, Algorithms 1-2].
    """
    v = np.array(views, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 2 or v.shape[0] == 0:
        raise ValueError(f"views must have shape (V, N, 2) with V >= 1, got {v.shape}")
    nv, n = v.shape[:2]
    f = np.asarray(focus)
    if f.shape != (nv,) or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"focus must be ({nv},) agent indices, got shape {f.shape}")
    if np.any((f < 0) | (f >= n)):
        raise ValueError(f"focus must be agent indices in 0..{n - 1}")
    held = np.ones((nv, n), bool)
    if present is not None:
        held = np.asarray(present)
        if held.shape != (nv, n) or held.dtype != bool:
            raise ValueError(f"present must be a ({nv}, {n}) bool array")
        if not np.all(held[np.arange(nv), f]):
            raise ValueError("present: each view must hold its focus agent")
    # kind, field, density and comm_range as partition checks them, then every view
    _check(v[0][held[0]], field, density, kind, None, None, comm_range)
    traits = partition_traits(kind)
    if weights is not None and not traits.weighted:
        raise ValueError(f"weights apply to kinds {_names(weighted=True)}, not {kind!r}")
    w = np.ones(n) if weights is None else _vector(weights, n, "weights")
    if np.any(w <= 0):
        raise ValueError(f"weights[{int(np.flatnonzero(w <= 0)[0])}] must be > 0")
    pts = v[held]
    if not np.all(np.isfinite(pts)):
        raise ValueError("views contain NaN or infinity")
    if not np.all(field.contains(pts)):
        field.validate_positions(pts, what="views (the positions held)")
    v[~held] = pts[0]  # what a view does not hold is never looked at: any valid point
    r = None
    if radii is not None:
        if not traits.guaranteed:
            raise ValueError(f"radii apply to kinds {_names(guaranteed=True)}, not {kind!r}")
        r = np.array(radii, dtype=np.float64)
        if r.shape != (nv, n):
            raise ValueError(f"radii must have shape ({nv}, {n}), got {r.shape}")
        r[~held] = 0.0
        if not np.all(np.isfinite(r)) or np.any(r < 0):
            raise ValueError("radii must be finite and >= 0")
    mass, centroid, second = _view_cells(np.ascontiguousarray(v[:, :, 0]),
                                         np.ascontiguousarray(v[:, :, 1]), field, density,
                                         kind, w, r, comm_range, resolution,
                                         f.astype(np.int64),
                                         None if present is None else held)
    return ViewCells(mass=mass, centroid=centroid, second_moment=second)


def _view_cells(vx: np.ndarray, vy: np.ndarray, field: Field, density: Density,
                kind: PartitionKind, w: np.ndarray, r: np.ndarray | None,
                comm_range: float | None, resolution: int | None, focus: np.ndarray,
                present: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`view_cells` on checked input (the engine's views: positions it validated),
    with the views' x and y ``(V, N)`` apart (C-contiguous)."""
    nv, n = vx.shape
    rr = r if partition_traits(kind).guaranteed and r is not None else np.zeros((nv, n))
    vr = np.ascontiguousarray(rr, dtype=np.float64)
    pres = np.zeros((0, 0), bool) if present is None else np.ascontiguousarray(present)
    base = np.empty((n, 3))
    mv_ptr = np.empty(nv + 1, np.int64)
    guaranteed = np.empty(nv, bool)
    cols, mv = _kernels.view_base(vx, vy, vr, pres, base, mv_ptr, guaranteed)
    return _sparse_view_cells(base, mv_ptr, cols, mv, guaranteed, field, density, kind, w,
                              comm_range, resolution, focus, pres)


def _sparse_view_cells(base: np.ndarray, mv_ptr: np.ndarray, cols: np.ndarray,
                       mv: np.ndarray, guaranteed: np.ndarray, field: Field,
                       density: Density, kind: PartitionKind, w: np.ndarray,
                       comm_range: float | None, resolution: int | None, focus: np.ndarray,
                       pres: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`view_cells` of views given as ``view_base`` writes them: base ``(N, 3)`` [x,
    y, r] and each view's other entries (mv_ptr, cols, mv: CSR), guaranteed ``(V,)``; pres
    ``(V, N)`` bool or ``(0, 0)`` for all."""
    nv, n = len(mv_ptr) - 1, len(base)
    grid = RasterGrid.for_field(field, DEFAULT_RESOLUTION if resolution is None else resolution)
    pm = density.pixel_moments(field, grid)
    traits = partition_traits(kind)
    weighted = traits.weighted
    wk = w if weighted else np.ones(n)
    if not traits.guaranteed:
        guaranteed = np.zeros(nv, bool)
    clip = np.inf if comm_range is None else float(comm_range)
    if clip >= 2.0 * field.diameter:
        clip = np.inf
    dup_ptr, dup_idx = _coincident_groups(base, wk)
    iw = 1.0 / wk if weighted else np.ones(n)
    r_max = float(max(base[:, 2].max(initial=0.0), mv[:, 2].max(initial=0.0)))
    margin = 1e-9 * (field.diameter + r_max) * float(iw.max())
    size = float(max(_kernels.TILE * grid.dx, grid.dx * np.sqrt(grid.nx * grid.ny / n)))
    gnx = int(np.floor(grid.nx * grid.dx / size)) + 1
    gny = int(np.floor(grid.ny * grid.dx / size)) + 1
    ptr, idx = _kernels.bucket_index(np.ascontiguousarray(base[:, 0]),
                                     np.ascontiguousarray(base[:, 1]), grid.x0, grid.y0, size,
                                     gnx, gny)
    status = np.empty(nv, np.int8)
    acc = np.zeros((_kernels.N_CHUNKS, nv, 4))
    # few views: this thread (a parallel launch costs more than it saves; from about 8 views
    # threads win, on a quiet machine and beside two CPU hogs alike)
    run = _kernels.view_cells_parallel if nv >= PARALLEL_VIEWS else _kernels.view_cells
    run(base, iw, wk, (clip / 2.0) ** 2 if np.isfinite(clip) else np.inf, pres, mv_ptr, cols,
        mv, focus, guaranteed, dup_ptr, dup_idx, size, r_max, margin, pm.mass, pm.cx, pm.cy,
        pm.inertia, pm.inside, grid.x0, grid.y0, grid.dx, ptr, idx, gnx, gny, status, acc)
    tot = acc.sum(axis=0)  # over the chunks in order, as ``_raster``
    mass = tot[:, 0]
    pf = base[focus, :2].copy()  # the focus agent's position in its view (moved or not)
    owner = np.repeat(np.arange(nv), np.diff(mv_ptr))
    hit = np.flatnonzero(cols == focus[owner])
    pf[owner[hit]] = mv[hit, :2]
    centroid = _centroids(pf, mass, tot[:, 1:3] - mass[:, None] * pf)
    second = tot[:, 3]
    for k in np.flatnonzero(status == 1):  # coincident agents share their region: the
        view = base.copy()                  # reference
        view[cols[mv_ptr[k]:mv_ptr[k + 1]]] = mv[mv_ptr[k]:mv_ptr[k + 1]]
        sel = np.arange(n) if pres.shape[0] == 0 else np.flatnonzero(pres[k])
        i = int(np.searchsorted(sel, focus[k]))
        cells = partition(view[sel, :2], field, density, kind=kind,
                          weights=w[sel] if weighted else None,
                          radii=view[sel, 2] if traits.guaranteed else None,
                          comm_range=comm_range, resolution=resolution, focus=i)
        mass[k], centroid[k], second[k] = cells.mass[i], cells.centroid[i], \
            cells.second_moment[i]
    return mass, centroid, second


def _coincident_groups(base: np.ndarray, wk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Groups (CSR) of agents with the same base position and weight and radius 0."""
    zero = np.flatnonzero(base[:, 2] == 0.0)
    keys = np.column_stack([base[zero, 0], base[zero, 1], wk[zero]])
    order = np.lexsort(keys.T[::-1])
    k = keys[order]
    same = np.all(k[1:] == k[:-1], axis=1) if len(k) > 1 else np.zeros(0, bool)
    if not same.any():
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    start = np.flatnonzero(np.concatenate([[True], ~same]))
    sizes = np.diff(np.concatenate([start, [len(k)]]))
    groups = [zero[order[s:s + c]] for s, c in zip(start, sizes, strict=True) if c > 1]
    ptr = np.cumsum([0] + [len(g) for g in groups]).astype(np.int64)
    return ptr, np.concatenate(groups).astype(np.int64)
