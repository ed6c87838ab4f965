"""Exact outlines of a partition's cells and neutral regions [2.1, 3.3, 4.3, 4.9].

Under every kind agent i's region is W_i = {q in Q : F_i(q) <= G_j(q) for all j != i}, and
|q - p_i| <= r / 2 where cells are r-limited (docs/model.md A5), with the upper and lower (weighted)
distances F_i(q) = (|q - p_i| + r_i) / w_i and G_j(q) = (|q - p_j| - r_j) / w_j [4.9]
(docs/model.md A4). Its pairwise boundaries F_i = G_j are bisectors (voronoi), Apollonius circles of
ratio w_i / w_j (mw), hyperbola branches |q - p_j| - |q - p_i| = r_i + r_j (gv) and their
weighted analogues (gmw); W_i is where h_i(q) = max(F_i - min_{j != i} G_j, |q - p_i| - r/2)
is <= 0.

Tracing (``trace``): the cells' own label raster (exact at pixel centres), taken every s-th
pixel and widened by two lattice steps labelled by the rule (so every ring closes outside
the free area), gives every region's rings at once by marching squares (saddles decided by
the rule at the square's centre). Each ring vertex lies on a lattice edge between a point
inside its region and one outside; it is moved to the root of h_i on that edge (the first
root of the pairwise functions that can be active there, each by Newton; else bisection),
so it satisfies F_i = G_j (or the range circle) to rounding. Where consecutive vertices
change pair, the corner between them (F_i = G_j = G_k, or a pair and the range circle) is
solved for and inserted. Rings are then cut to the free area (shapely) and the points where
a boundary meets an edge of the field or of an obstacle are solved for on that edge. The
per-vertex work runs in compiled kernels (numba, cached on disk). The lattice cannot see a
region (or a part of one) that falls between its points, such as a sliver thinner than a
step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba as nb
import numpy as np
import shapely
from scipy import ndimage

from ._field import Field
from ._grid import RasterGrid
from ._vocab import PartitionKind, partition_traits

__all__ = ["FIELD", "NEUTRAL", "RANGE", "Boundaries", "trace"]

NEUTRAL = -1
"""``Boundaries.owner`` of a neutral region's ring (points no agent is assigned)."""
FIELD = -2
"""Partner of a vertex on the free area's boundary (the field's edge or an obstacle's)."""
RANGE = -3
"""Partner of a vertex on the agent's comm-range circle |q - p_i| = r / 2 (docs/model.md A5)."""
_BORDER = -4  # a vertex where a ring leaves the lattice: outside the field, clipped away
_NEWTON = 8  # iterations of Newton on one pairwise function along a lattice edge
_BISECT = 56  # bisection steps where several functions compete (2^-56 of a step)


@dataclass(frozen=True, eq=False)
class Boundaries:
    """The outlines of every cell and neutral region, in world coordinates (m).

    Attributes
    ----------
    rings: each ``(k, 2)`` a closed polyline (its first vertex not repeated) bounding one
        region: outer boundaries counter-clockwise, holes clockwise. The vertices are exact
        points of the boundary; the edges between them are chords no longer than a lattice
        step (a straight Voronoi boundary keeps only its end points).
    owner: ``(R,)`` the agent whose cell each ring bounds, ``Boundaries.NEUTRAL`` (-1) for a
        neutral region.
    pairs: per ring ``(k, 2)`` int, per vertex ``(i, j)``: it lies on the boundary of agent
        i's cell against agent j, F_i = G_j; j is ``Boundaries.FIELD`` (-2) on the free
        area's boundary (a field or obstacle corner, i then the ring's owner) or
        ``Boundaries.RANGE`` (-3) on i's comm-range circle. A corner where two pairs meet
        carries one of them.
    """

    rings: tuple[np.ndarray, ...]
    owner: np.ndarray
    pairs: tuple[np.ndarray, ...]

    NEUTRAL: ClassVar[int] = NEUTRAL
    FIELD: ClassVar[int] = FIELD
    RANGE: ClassVar[int] = RANGE

    def __post_init__(self) -> None:
        for a in (self.owner, *self.rings, *self.pairs):
            a.setflags(write=False)

    def areas(self, n: int) -> tuple[np.ndarray, float]:
        """The area ``(n,)`` m^2 each of n agents' rings enclose, and the neutral area."""
        out = np.zeros(n + 1)
        for ring, o in zip(self.rings, self.owner, strict=True):
            out[o if o >= 0 else n] += _signed_area(ring)
        return out[:n], float(out[n])

    def simplified(self, tolerance: float) -> Boundaries:
        """The same rings, each reduced by Douglas-Peucker to within ``tolerance`` m of the
        original (a subset of its vertices, so they stay exact points of the boundary,
        with their pairs); rings left with fewer than 3 vertices are dropped."""
        if tolerance <= 0 or not self.rings:
            return self
        sizes = np.array([len(r) for r in self.rings])
        kept = np.zeros(int(sizes.sum()), np.bool_)
        _douglas_peucker(np.concatenate(self.rings), np.cumsum(sizes) - sizes, sizes,
                         float(tolerance), kept)
        rings, owner, pairs = [], [], []
        for k, mask in enumerate(np.split(kept, np.cumsum(sizes)[:-1])):
            if mask.sum() >= 3:
                rings.append(self.rings[k][mask])
                owner.append(self.owner[k])
                pairs.append(self.pairs[k][mask])
        return Boundaries(tuple(rings), np.array(owner, dtype=np.int64), tuple(pairs))

    def segments(self, neutral: bool = False) -> np.ndarray:
        """The rings' edges ``(S, 2, 2)`` for drawing: the cells' rings, and the neutral
        regions' with ``neutral`` (they run along the cells' and the field's)."""
        segs = [np.stack([r, np.roll(r, -1, axis=0)], axis=1)
                for r, o in zip(self.rings, self.owner, strict=True) if neutral or o >= 0]
        return np.concatenate(segs) if segs else np.zeros((0, 2, 2))


@nb.njit(cache=True, nogil=True)
def _douglas_peucker(pts: np.ndarray, start: np.ndarray, size: np.ndarray, tol: float,
                     kept: np.ndarray) -> None:
    """Mark in ``kept`` the vertices Douglas-Peucker keeps of each closed ring ``pts[start[k]:
    start[k] + size[k]]``: its first vertex and the one farthest from it, then recursively
    every vertex farther than ``tol`` from the chord of the run it splits."""
    stack = np.empty((2 * int(size.max()) + 2, 2), np.int64)
    for k in range(len(start)):
        s0, n = start[k], size[k]
        far, best = 0, -1.0
        for m in range(n):
            d = (pts[s0 + m, 0] - pts[s0, 0]) ** 2 + (pts[s0 + m, 1] - pts[s0, 1]) ** 2
            if d > best:
                far, best = m, d
        kept[s0] = True
        kept[s0 + far] = True
        top = 0
        stack[top] = (0, far)
        stack[top + 1] = (far, n)  # index n is vertex 0 again (the ring closes)
        top = 2
        while top > 0:
            top -= 1
            a, b = stack[top, 0], stack[top, 1]
            if b - a < 2:
                continue
            ax, ay = pts[s0 + a, 0], pts[s0 + a, 1]
            bx, by = pts[s0 + b % n, 0], pts[s0 + b % n, 1]
            ex, ey = bx - ax, by - ay
            length = math.sqrt(ex * ex + ey * ey)
            worst, at = -1.0, -1
            for m in range(a + 1, b):
                px, py = pts[s0 + m, 0] - ax, pts[s0 + m, 1] - ay
                d = (abs(px * ey - py * ex) / length if length > 0
                     else math.sqrt(px * px + py * py))
                if d > worst:
                    worst, at = d, m
            if worst > tol:
                kept[s0 + at] = True
                stack[top] = (a, at)
                stack[top + 1] = (at, b)
                top += 2


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


class _Rule:
    """The partition rule: F, G and h of agents at p with weights w, radii r, range c."""

    def __init__(self, p: np.ndarray, w: np.ndarray, r: np.ndarray, c: float | None) -> None:
        self.p, self.w, self.r = p, w, r
        self.px, self.py = p[:, 0].copy(), p[:, 1].copy()  # for the kernels
        self.half = np.inf if c is None else 0.5 * c

    def upper(self, i: np.ndarray, q: np.ndarray) -> np.ndarray:
        """F_i(q) for ``i (...)`` and ``q (..., 2)``."""
        return (np.hypot(*np.moveaxis(q - self.p[i], -1, 0)) + self.r[i]) / self.w[i]

    def lower(self, j: np.ndarray, q: np.ndarray) -> np.ndarray:
        """G_j(q) for ``j (E, K)`` (-1: none, +inf) and ``q (E, 2)``: ``(E, K)``."""
        jj = np.maximum(j, 0)
        d = np.hypot(q[:, None, 0] - self.p[jj, 0], q[:, None, 1] - self.p[jj, 1])
        return np.where(j >= 0, (d - self.r[jj]) / self.w[jj], np.inf)

    def h(self, i: np.ndarray, cand: np.ndarray, q: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
        """h_i(q) with the minimum over ``cand (E, K)`` (i itself left out), and the
        partner that decides it."""
        cand = np.where(cand == i[:, None], -1, cand)
        g = self.lower(cand, q)
        k = np.argmin(g, axis=1)
        rows = np.arange(len(q))
        h = self.upper(i, q) - g[rows, k]
        partner = np.where(np.isfinite(g[rows, k]), cand[rows, k], RANGE)
        if np.isfinite(self.half):
            hr = np.hypot(*(q - self.p[i]).T) - self.half
            partner = np.where(hr > h, RANGE, partner)
            h = np.maximum(h, hr)
        return h, partner


def trace(positions: np.ndarray, kind: PartitionKind, field: Field, weights: np.ndarray,
          radii: np.ndarray, comm_range: float | None, labels: np.ndarray | None,
          grid: RasterGrid | None, polygons: tuple[np.ndarray, ...] | None,
          resolution: int | None = None) -> Boundaries:
    """The boundaries of cells built by the rule (see the module's docstring).

    ``polygons`` (exact Voronoi cells) are their own outlines. Otherwise ``labels (ny, nx)``
    on ``grid`` (the raster method's) are traced every s-th pixel, s the smallest stride
    giving at most ``resolution`` lattice points along the longer side (default: all).
    """
    p = np.asarray(positions, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    # coincident agents (same position and weight, no radius) share one region, which the
    # raster labels with the lowest of them: trace the distinct ones
    key = np.column_stack([p, w, np.where(r > 0, np.arange(len(p)), -1.0)])
    keep = np.sort(np.unique(key, axis=0, return_index=True)[1])
    if len(keep) < len(p):
        distinct = np.full(len(p), -1)
        distinct[keep] = np.arange(len(keep))
        if labels is not None:
            labels = np.where(labels >= 0, distinct[np.maximum(labels, 0)], labels)
        b = trace(p[keep], kind, field, w[keep], r[keep], comm_range, labels, grid,
                  None if polygons is None else tuple(polygons[k] for k in keep), resolution)
        back = np.append(keep, [RANGE, FIELD, NEUTRAL])  # index -1, -2, -3 stay as they are
        return Boundaries(b.rings, back[b.owner], tuple(back[t] for t in b.pairs))
    rule = _Rule(p, w, r, comm_range)
    x0, y0, x1, y1 = field.bounds
    size = max(x1 - x0, y1 - y0)
    if polygons is not None:
        return _from_polygons(rule, polygons, 1e-9 * size)
    if labels is None or grid is None:
        raise ValueError("cells without polygons or a label raster have no boundaries")
    if (labels == -3).any():
        raise ValueError("cells computed for one agent only (focus) have no team boundaries")
    if resolution is not None and (int(resolution) != resolution or resolution < 4):
        raise ValueError(f"resolution must be an integer >= 4, got {resolution!r}")
    s = 1 if resolution is None else max(1, -(-max(grid.nx, grid.ny) // int(resolution)))
    lat, ox, oy, step = _lattice(rule, labels, grid, s)
    tol = 1e-12 * size

    inner, outer, rid, region = _rings(rule, lat, ox, oy, step)
    if rid.size == 0:
        return Boundaries((), np.zeros(0, np.int64), ())
    reg = region[rid]
    rows, cols = lat.shape

    def label(ix: np.ndarray) -> np.ndarray:
        ok = (ix[:, 0] >= 0) & (ix[:, 0] < rows) & (ix[:, 1] >= 0) & (ix[:, 1] < cols)
        out = np.full(len(ix), _BORDER)
        out[ok] = lat[ix[ok, 0], ix[ok, 1]]
        return out

    def world(ix: np.ndarray) -> np.ndarray:
        return np.column_stack([ox + ix[:, 1] * step, oy + ix[:, 0] * step])

    lab_out = label(outer)
    # the agent whose boundary each vertex lies on: the region's, or (neutral rings) the
    # agent on the other side; a0 is the end in that agent's cell (h <= 0), a1 the other
    agent = np.where(reg >= 0, reg, lab_out)
    neutral = (reg < 0)[:, None]
    a0 = np.where(neutral, world(outer), world(inner))
    a1 = np.where(neutral, world(inner), world(outer))
    ok = (lab_out >= -1) & (agent >= 0)  # both ends labelled by the rule
    pts = 0.5 * (a0 + a1)
    pair = np.column_stack([np.where(ok, agent, reg), np.full(len(agent), _BORDER)])
    cand = _Tiles(rule, lat.shape, ox, oy, step)
    if ok.any():
        pts[ok], pair[ok, 1] = _roots(rule, agent[ok], cand, a0[ok], a1[ok], tol)
    pts, pair, rid = _corners(rule, cand, pts, pair, rid, step, tol)
    if _straight(rule, kind):
        pts, pair, rid = _drop_collinear(pts, pair, rid)
    rings, pairs, owner = _clip(rule, field, cand, pts, pair, rid, region, step, tol)
    return Boundaries(tuple(rings), np.array(owner, dtype=np.int64), tuple(pairs))


def _lattice(rule: _Rule, labels: np.ndarray, grid: RasterGrid, s: int
             ) -> tuple[np.ndarray, float, float, float]:
    """Every s-th pixel centre's label, two steps wider on every side, with the points
    outside the free area within two steps of a labelled one labelled by the rule (the
    rest -2): the lattice ``(rows, cols)``, its point (0, 0) in world coordinates and its
    step."""
    lab = labels[s // 2::s, s // 2::s]
    free = labels >= -1
    if s > 1:  # a lattice point stands for the s x s block of pixels it was taken from
        ny, nx = lab.shape
        free = np.pad(free, ((0, max(0, ny * s - free.shape[0])),
                             (0, max(0, nx * s - free.shape[1]))))[:ny * s, :nx * s]
        free = np.asarray(free.reshape(ny, s, nx, s).any(axis=(1, 3)))
    lat = np.pad(lab, 2, constant_values=-2).astype(np.int64)
    free = np.pad(free, 2, constant_values=False)
    step = s * grid.dx
    ox = grid.x0 + (s // 2 + 0.5) * grid.dx - 2 * step
    oy = grid.y0 + (s // 2 + 0.5) * grid.dx - 2 * step
    band = np.argwhere(ndimage.binary_dilation(free, np.ones((5, 5), bool)) & (lat == -2))
    if len(band):
        q = np.column_stack([ox + band[:, 1] * step, oy + band[:, 0] * step])
        lat[band[:, 0], band[:, 1]] = _assign(rule, q)
    return lat, ox, oy, step


def _assign(rule: _Rule, q: np.ndarray) -> np.ndarray:
    """The rule's owner of each point ``q (M, 2)`` (-1 neutral), as the raster kernel
    assigns a pixel centre: the least F, if it is <= every other G and within range."""
    out = np.empty(len(q), np.int64)
    _assign_kernel(rule.px, rule.py, rule.w, rule.r, rule.half,
                   np.ascontiguousarray(q), out)
    return out


@nb.njit(cache=True, nogil=True)
def _assign_kernel(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, half: float,
                   q: np.ndarray, out: np.ndarray) -> None:
    for m in range(len(q)):
        x, y = q[m, 0], q[m, 1]
        best, own, lo1, lo1i, lo2 = np.inf, -1, np.inf, -1, np.inf
        for i in range(len(px)):
            d = math.sqrt((x - px[i]) ** 2 + (y - py[i]) ** 2)
            f = (d + r[i]) / w[i]
            g = (d - r[i]) / w[i]
            if f < best:
                best, own = f, i
            if g < lo1:
                lo1, lo1i, lo2 = g, i, lo1
            elif g < lo2:
                lo2 = g
        other = lo2 if lo1i == own else lo1
        d = math.sqrt((x - px[own]) ** 2 + (y - py[own]) ** 2)
        out[m] = own if best <= other and d <= half else -1


# Marching squares with the region on the left of every segment. A lattice square has
# corners 0 (row r, col c), 1 (r, c + 1), 2 (r + 1, c + 1), 3 (r + 1, c), counter-clockwise,
# and edges 0 (0-1), 1 (1-2), 2 (3-2), 3 (0-3); a region's corners give a 4-bit pattern and
# its segments (from edge, to edge). Saddles (5, 10) join through the square's centre when
# the rule gives the centre to that region.
_SEGS = np.full((16, 2, 2, 2), -1, dtype=np.int64)  # [pattern, joined, segment] -> edges
for _k in range(4):
    _SEGS[1 << _k, :, 0] = (_k, (_k - 1) % 4)  # one corner in
    _SEGS[15 ^ (1 << _k), :, 0] = ((_k - 1) % 4, _k)  # one corner out
    _SEGS[(1 << _k) | (1 << ((_k + 1) % 4)), :, 0] = ((_k + 1) % 4, (_k - 1) % 4)
_SEGS[5, 0] = ((0, 3), (2, 1))
_SEGS[5, 1] = ((0, 1), (2, 3))
_SEGS[10, 0] = ((1, 0), (3, 2))
_SEGS[10, 1] = ((3, 0), (1, 2))


def _rings(rule: _Rule, lat: np.ndarray, ox: float, oy: float, step: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every region's rings on the lattice: per vertex (in ring order) the lattice indices
    (row, col) of its edge's end in the region and of the other end ``(E, 2)`` and its
    ring ``(E,)``; and each ring's region (agent, -1 neutral). Outer rings run counter-
    clockwise, holes clockwise (the region on the left)."""
    lab = np.pad(lat, 1, constant_values=-9)  # so that every ring closes
    rows, cols = lab.shape
    a, b = lab[:-1, :-1], lab[:-1, 1:]
    c, d = lab[1:, 1:], lab[1:, :-1]
    sq = np.flatnonzero(((a != b) | (a != c) | (a != d)).ravel())
    corners = np.stack([x.ravel()[sq] for x in (a, b, c, d)], axis=1)  # (Q, 4)
    # each region once per square: the corners where its value first appears
    first = np.ones((len(sq), 4), bool)
    for k in range(1, 4):
        first[:, k] = (corners[:, :k] != corners[:, k:k + 1]).all(axis=1)
    first &= corners >= -1
    qi, kk = np.nonzero(first)
    v = corners[qi, kk]
    pattern = ((corners[qi] == v[:, None]) * (1 << np.arange(4))).sum(axis=1)
    joined = np.zeros(len(qi), np.int64)
    saddle = np.flatnonzero((pattern == 5) | (pattern == 10))
    r0, c0 = np.divmod(sq[qi], cols - 1)
    if saddle.size:  # the rule at the square's centre decides
        centre = np.column_stack([ox + (c0[saddle] - 0.5) * step, oy + (r0[saddle] - 0.5) * step])
        joined[saddle] = _assign(rule, centre) == v[saddle]
    segs = _SEGS[pattern, joined]  # (M, 2, 2)
    has = segs[:, :, 0] >= 0
    m, s = np.nonzero(has)
    e_from, e_to = segs[m, s, 0], segs[m, s, 1]
    # global edge ids: horizontal edge (r, c)-(r, c + 1) is r * cols + c, vertical edge
    # (r, c)-(r + 1, c) is rows * cols + r * cols + c
    base_r, base_c = r0[m], c0[m]

    def edge_id(e: np.ndarray) -> np.ndarray:
        er = base_r + (e == 2)
        ec = base_c + (e == 1)
        return np.where((e == 0) | (e == 2), 0, rows * cols) + er * cols + ec

    nreg = len(rule.p) + 1
    key_from = edge_id(e_from) * nreg + (v[m] + 1)
    key_to = edge_id(e_to) * nreg + (v[m] + 1)
    order = np.argsort(key_from)
    keys = key_from[order]
    nxt = np.searchsorted(keys, key_to[order])  # each vertex's successor
    ring, pos = _cycles(nxt)
    seq = np.lexsort((pos, ring))
    key = keys[seq]
    rid = ring[seq]
    _, rid = np.unique(rid, return_inverse=True)
    edge, value = np.divmod(key, nreg)
    value -= 1
    horizontal = edge < rows * cols
    er, ec = np.divmod(np.where(horizontal, edge, edge - rows * cols), cols)
    e0 = np.column_stack([er, ec]) - 1  # back to lattice indices (without the pad)
    e1 = e0 + np.where(horizontal[:, None], (0, 1), (1, 0))
    pad = np.pad(lat, ((0, 1), (0, 1)), constant_values=-9)  # -1 indexes the pad too
    in0 = pad[e0[:, 0], e0[:, 1]] == value
    inner = np.where(in0[:, None], e0, e1)
    outer = np.where(in0[:, None], e1, e0)
    region = np.zeros(rid.max() + 1 if rid.size else 0, np.int64)
    region[rid] = value
    return inner, outer, rid, region


def _cycles(nxt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cycles of the permutation ``nxt``: each element's cycle (its least member) and
    its position along it from there (pointer jumping: log2 of the longest cycle rounds)."""
    n = len(nxt)
    head = np.arange(n)
    jump = nxt.copy()
    rounds = max(1, int(np.ceil(np.log2(max(n, 2)))) + 1)
    for _ in range(rounds):
        head = np.minimum(head, head[jump])
        jump = jump[jump]
    # steps to the end of the cycle (the head's predecessor), by doubling along a list cut
    # before each head
    last = nxt == head
    succ = np.where(last, np.arange(n), nxt)
    dist = (~last).astype(np.int64)
    for _ in range(rounds):
        dist = dist + dist[succ]
        succ = succ[succ]
    return head, -dist


class _Tiles:
    """Per tile of ``TILE`` x ``TILE`` lattice steps, the agents that can give the least G
    at a point of it (or within 3 steps of it), as the raster kernel culls: an agent whose
    least possible G there exceeds the second least greatest possible G is never the least
    G of the others of any agent."""

    TILE = 8

    def __init__(self, rule: _Rule, shape: tuple[int, int], ox: float, oy: float,
                 step: float) -> None:
        self.ox, self.oy, self.span = ox, oy, self.TILE * step
        ty, tx = -(-shape[0] // self.TILE), -(-shape[1] // self.TILE)
        self.nx, self.ny = tx, ty
        keep = np.zeros((tx * ty, len(rule.p)), np.bool_)
        _tile_kernel(rule.px, rule.py, rule.w, rule.r, ox, oy,
                     self.span, 3 * step, tx, keep)
        k = max(1, int(keep.sum(axis=1).max()))
        order = np.argsort(~keep, axis=1, kind="stable")[:, :k]
        self.cand = np.where(np.take_along_axis(keep, order, axis=1), order, -1)

    def at(self, q: np.ndarray) -> np.ndarray:
        """The candidates ``(E, K)`` (-1 padded) for points ``q (E, 2)``."""
        tx = np.clip(((q[:, 0] - self.ox) // self.span).astype(np.int64), 0, self.nx - 1)
        ty = np.clip(((q[:, 1] - self.oy) // self.span).astype(np.int64), 0, self.ny - 1)
        return self.cand[ty * self.nx + tx]


@nb.njit(cache=True, nogil=True)
def _tile_kernel(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, ox: float,
                 oy: float, span: float, margin: float, tx: int, keep: np.ndarray) -> None:
    """keep[t, j]: agent j's least possible G on tile t (plus ``margin``) is at most the
    second least of the agents' greatest possible G there."""
    n = len(px)
    lo = np.empty(n)
    for t in range(keep.shape[0]):
        xa = ox + (t % tx) * span - margin
        ya = oy + (t // tx) * span - margin
        xb, yb = xa + span + 2 * margin, ya + span + 2 * margin
        up1, up2 = np.inf, np.inf
        for j in range(n):
            ex = max(0.0, xa - px[j], px[j] - xb)
            ey = max(0.0, ya - py[j], py[j] - yb)
            fx = max(abs(px[j] - xa), abs(px[j] - xb))
            fy = max(abs(py[j] - ya), abs(py[j] - yb))
            lo[j] = (math.sqrt(ex * ex + ey * ey) - r[j]) / w[j]
            up = (math.sqrt(fx * fx + fy * fy) - r[j]) / w[j]
            if up < up1:
                up1, up2 = up, up1
            elif up < up2:
                up2 = up
        for j in range(n):
            keep[t, j] = lo[j] <= up2


def _roots(rule: _Rule, i: np.ndarray, cand: _Tiles, a0: np.ndarray, a1: np.ndarray,
           tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The point on each segment a0 -> a1 ``(E, 2)`` where h_i crosses 0 (h_i(a0) <= 0 <=
    h_i(a1)), and the partner there (``_root_kernel``)."""
    q = np.empty_like(a0)
    partner = np.empty(len(i), np.int64)
    c = cand.at(0.5 * (a0 + a1))
    _root_kernel(rule.px, rule.py, rule.w, rule.r, rule.half,
                 i.astype(np.int64), c, np.ascontiguousarray(a0), np.ascontiguousarray(a1),
                 tol, q, partner)
    return q, partner


@nb.njit(cache=True, nogil=True, inline="always")
def _pair_f(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, half: float,
            i: int, j: int, x: float, y: float) -> tuple[float, float, float]:
    """F_i - G_j at (x, y) (|q - p_i| - r / 2 for j = RANGE) and its gradient."""
    ux, uy = x - px[i], y - py[i]
    du = max(math.sqrt(ux * ux + uy * uy), 1e-300)
    if j == RANGE:
        return du - half, ux / du, uy / du
    vx, vy = x - px[j], y - py[j]
    dv = max(math.sqrt(vx * vx + vy * vy), 1e-300)
    f = (du + r[i]) / w[i] - (dv - r[j]) / w[j]
    return f, ux / (du * w[i]) - vx / (dv * w[j]), uy / (du * w[i]) - vy / (dv * w[j])


@nb.njit(cache=True, nogil=True)
def _root_kernel(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, half: float,
                 agent: np.ndarray, cand: np.ndarray, a0: np.ndarray, a1: np.ndarray,
                 tol: float, q: np.ndarray, partner: np.ndarray) -> None:
    """Per edge e: the root of h_i along a0[e] -> a1[e] (i = agent[e]), into q[e], and the
    function that gives it, into partner[e].

    h_i = max_j f_j over the pairwise functions f_j = F_i - G_j (and the range circle's),
    all <= 0 at a0. Only the agents j among ``cand[e]`` whose G_j can be the least on the
    edge (G_j is 1 / w_j-Lipschitz) compete; each one's root is found by safeguarded Newton
    from the chord's, and the first is h_i's. Where that does not check out (h_i there not
    0: a function with two roots on the edge), bisection on h_i.
    """
    live = np.empty(cand.shape[1] + 1, np.int64)
    for e in range(len(agent)):
        i = agent[e]
        ax, ay, bx, by = a0[e, 0], a0[e, 1], a1[e, 0], a1[e, 1]
        dx, dy = bx - ax, by - ay
        mx, my = ax + 0.5 * dx, ay + 0.5 * dy
        hl = 0.5 * math.sqrt(dx * dx + dy * dy)
        up = np.inf
        for k in range(cand.shape[1]):
            j = cand[e, k]
            if j >= 0 and j != i:
                g = (math.sqrt((mx - px[j]) ** 2 + (my - py[j]) ** 2) - r[j]) / w[j]
                up = min(up, g + hl / w[j])
        n = 0
        for k in range(cand.shape[1]):
            j = cand[e, k]
            if j >= 0 and j != i:
                g = (math.sqrt((mx - px[j]) ** 2 + (my - py[j]) ** 2) - r[j]) / w[j]
                if g - hl / w[j] <= up:
                    live[n] = j
                    n += 1
        if math.sqrt((mx - px[i]) ** 2 + (my - py[i]) ** 2) + hl >= half:
            live[n] = RANGE
            n += 1
        best, who = np.inf, RANGE
        for m in range(n):
            j = live[m]
            f1 = _pair_f(px, py, w, r, half, i, j, bx, by)[0]
            if f1 < 0:
                continue  # never reaches 0 on the edge (it is <= 0 at a0)
            f0 = _pair_f(px, py, w, r, half, i, j, ax, ay)[0]
            lo, hi = 0.0, 1.0
            t = f0 / (f0 - f1) if f0 < f1 else 0.5
            done = False
            for _ in range(_NEWTON + 4):
                f, gx, gy = _pair_f(px, py, w, r, half, i, j, ax + t * dx, ay + t * dy)
                if f <= 0:
                    lo = t
                else:
                    hi = t
                slope = gx * dx + gy * dy
                nt = t - f / slope if slope != 0 else -1.0
                t = nt if lo <= nt <= hi else 0.5 * (lo + hi)
                if done:
                    break
                done = abs(f) <= tol  # one more step: to the last digits
            f = _pair_f(px, py, w, r, half, i, j, ax + t * dx, ay + t * dy)[0]
            if abs(f) <= tol and t < best:
                best, who = t, j
        ok = np.isfinite(best)
        if ok and n > 1:  # does the first root check out against all of them?
            x, y = ax + best * dx, ay + best * dy
            ok = abs(_h_at(px, py, w, r, half, i, live, n, x, y)[0]) <= tol
        if not ok:
            lo, hi = 0.0, 1.0
            for _ in range(_BISECT):
                t = 0.5 * (lo + hi)
                if _h_at(px, py, w, r, half, i, live, n, ax + t * dx, ay + t * dy)[0] <= 0:
                    lo = t
                else:
                    hi = t
            best = 0.5 * (lo + hi)
            who = _h_at(px, py, w, r, half, i, live, n, ax + best * dx, ay + best * dy)[1]
        q[e, 0], q[e, 1] = ax + best * dx, ay + best * dy
        partner[e] = who


@nb.njit(cache=True, nogil=True)
def _h_at(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, half: float, i: int,
          live: np.ndarray, n: int, x: float, y: float) -> tuple[float, int]:
    """h_i at (x, y) over the functions ``live[:n]``, and the one that gives it."""
    h, who = -np.inf, RANGE
    for m in range(n):
        f = _pair_f(px, py, w, r, half, i, live[m], x, y)[0]
        if f > h:
            h, who = f, live[m]
    return h, who


def _corners(rule: _Rule, cand: _Tiles, pts: np.ndarray, pair: np.ndarray,
             rid: np.ndarray, step: float, tol: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Insert, between consecutive vertices of a ring whose pairs differ, the corner where
    both pairs' boundaries meet (where it is a point of the boundary near them); an agent
    found to cut that corner gets the two corners with its boundary instead. Rings are
    ``rid (E,)`` runs of ``pts (E, 2)`` and ``pair (E, 2)``."""
    nxt = _next(rid)
    real = (pair[:, 1] != _BORDER)
    change = np.flatnonzero((pair != pair[nxt]).any(axis=1) & real & real[nxt])
    if change.size == 0:
        return pts, pair, rid
    p1, p2 = pair[change], pair[nxt[change]]
    start = 0.5 * (pts[change] + pts[nxt[change]])
    q, good = _meet(rule, cand, p1, p2, start, step, tol)
    at = [change[good]]
    vals = [q[good]]
    tags = [p1[good]]
    # a corner cut by a third agent x (an edge shorter than a step): i-j1-x, then i-x-j2
    bad = np.flatnonzero(~good & (p1[:, 0] == p2[:, 0]))
    if bad.size:
        i = p1[bad, 0]
        _, x = rule.h(i, cand.at(q[bad]), q[bad])
        fine = (x >= 0) & (x != p1[bad, 1]) & (x != p2[bad, 1])
        bad, x = bad[fine], x[fine]
        px = np.column_stack([p1[bad, 0], x])
        qa, ga = _meet(rule, cand, p1[bad], px, start[bad], step, tol)
        qb, gb = _meet(rule, cand, px, p2[bad], start[bad], step, tol)
        both = ga & gb
        # interleaved so that each a comes before its b at the same place
        at.append(np.repeat(change[bad[both]], 2))
        vals.append(np.stack([qa[both], qb[both]], axis=1).reshape(-1, 2))
        tags.append(np.stack([p1[bad[both]], px[both]], axis=1).reshape(-1, 2))
    where = np.concatenate(at)
    ins = np.argsort(where, kind="stable")
    where = where[ins] + 1  # after the vertex where the pair changes
    return (np.insert(pts, where, np.concatenate(vals)[ins], axis=0),
            np.insert(pair, where, np.concatenate(tags)[ins], axis=0),
            np.insert(rid, where, rid[where - 1]))


def _next(rid: np.ndarray) -> np.ndarray:
    """Each vertex's successor in its ring (rings: runs of equal ``rid``)."""
    nxt = np.arange(1, len(rid) + 1)
    last = np.flatnonzero(np.append(rid[1:] != rid[:-1], True))
    first = np.concatenate([[0], last[:-1] + 1])
    nxt[last] = first
    return nxt


def _meet(rule: _Rule, cand: _Tiles, p1: np.ndarray, p2: np.ndarray, start: np.ndarray,
          step: float, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Newton from ``start (M, 2)`` for the point on both pairs' boundaries ``p1, p2 (M, 2)``,
    and whether it converged within 1.5 steps to a point of the partition's boundary (else
    it is where Newton ended: past a third agent's boundary where that cuts the corner)."""
    q = np.empty_like(start)
    good = np.empty(len(start), np.bool_)
    _meet_kernel(rule.px, rule.py, rule.w, rule.r, rule.half,
                 p1.astype(np.int64), p2.astype(np.int64), np.ascontiguousarray(start),
                 cand.at(start), step, tol, q, good)
    return q, good


@nb.njit(cache=True, nogil=True)
def _meet_kernel(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, half: float,
                 p1: np.ndarray, p2: np.ndarray, start: np.ndarray, cand: np.ndarray,
                 step: float, tol: float, q: np.ndarray, good: np.ndarray) -> None:
    for m in range(len(start)):
        x, y = start[m, 0], start[m, 1]
        for _ in range(12):
            f1, ax, ay = _pair_f(px, py, w, r, half, p1[m, 0], p1[m, 1], x, y)
            f2, bx, by = _pair_f(px, py, w, r, half, p2[m, 0], p2[m, 1], x, y)
            det = ax * by - ay * bx
            if det == 0 or not (np.isfinite(x) and np.isfinite(y)):
                break
            x, y = x - (f1 * by - f2 * ay) / det, y - (ax * f2 - bx * f1) / det
        ok = np.isfinite(x) and np.isfinite(y)
        ok = ok and math.sqrt((x - start[m, 0]) ** 2 + (y - start[m, 1]) ** 2) <= 1.5 * step
        for i, j in ((p1[m, 0], p1[m, 1]), (p2[m, 0], p2[m, 1])):
            if ok:
                ok = (abs(_pair_f(px, py, w, r, half, i, j, x, y)[0]) <= tol
                      and abs(_h_cand(px, py, w, r, half, i, cand[m], x, y)) <= tol)
        finite = np.isfinite(x) and np.isfinite(y)
        q[m, 0], q[m, 1] = (x, y) if finite else (start[m, 0], start[m, 1])
        good[m] = ok


@nb.njit(cache=True, nogil=True)
def _h_cand(px: np.ndarray, py: np.ndarray, w: np.ndarray, r: np.ndarray, half: float, i: int,
            cand: np.ndarray, x: float, y: float) -> float:
    """h_i at (x, y) with the least G over the agents ``cand`` (-1 padded, i left out)."""
    g = np.inf
    for j in cand:
        if j >= 0 and j != i:
            g = min(g, (math.sqrt((x - px[j]) ** 2 + (y - py[j]) ** 2) - r[j]) / w[j])
    d = math.sqrt((x - px[i]) ** 2 + (y - py[i]) ** 2)
    return max((d + r[i]) / w[i] - g, d - half)


def _straight(rule: _Rule, kind: PartitionKind) -> bool:
    """Whether every pairwise boundary is a straight line (bisectors)."""
    return partition_traits(kind).polygonal or (bool(np.all(rule.w == rule.w[0]))
                                                and not rule.r.any())


def _drop_collinear(pts: np.ndarray, pair: np.ndarray, rid: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop the vertices inside a run of one straight pairwise boundary (bisectors)."""
    nxt = _next(rid)
    prv = np.empty_like(nxt)
    prv[nxt] = np.arange(len(nxt))
    keep = ~((pair == pair[prv]).all(axis=1) & (pair == pair[nxt]).all(axis=1)
             & (pair[:, 1] >= 0))
    return pts[keep], pair[keep], rid[keep]


def _clip(rule: _Rule, field: Field, cand: _Tiles, pts: np.ndarray, pair: np.ndarray,
          rid: np.ndarray, region: np.ndarray, step: float, tol: float
          ) -> tuple[list[np.ndarray], list[np.ndarray], list[int]]:
    """The rings cut to the free area (outer parts counter-clockwise, holes clockwise), the
    pairs of their vertices and their regions. Where a chord crossed the free area's
    boundary, the point where the region's boundary itself crosses it is solved for."""
    free = field.shape
    cut = np.flatnonzero(np.append(rid[1:] != rid[:-1], True)) + 1
    rings = np.split(pts, cut[:-1])
    tags = np.split(pair, cut[:-1])
    owner = region[rid[cut - 1]]
    big = np.flatnonzero([len(r) >= 3 for r in rings])
    polys = shapely.polygons(shapely.linearrings(
        np.concatenate([rings[k] for k in big]),
        indices=np.repeat(np.arange(big.size), [len(rings[k]) for k in big])))
    shapely.prepare(free)
    whole = shapely.contains_properly(free, polys)
    out_r = [rings[k] for k in big[whole]]
    out_t = [tags[k] for k in big[whole]]
    out_o = [int(owner[k]) for k in big[whole]]
    corner = _complex(shapely.get_coordinates(free.boundary))
    fresh: list[np.ndarray] = []  # per clipped ring: its vertices that are new crossings
    first_clipped = len(out_r)
    for k, poly in zip(big[~whole], polys[~whole], strict=True):
        if not shapely.is_valid(poly):
            poly = shapely.make_valid(poly)
        v = int(owner[k])
        known = _complex(rings[k])
        order = np.argsort(known)
        hole = _signed_area(rings[k]) < 0
        for g in shapely.get_parts(shapely.intersection(poly, free)):
            if not isinstance(g, shapely.Polygon) or g.area <= 1e-12 * free.area:
                continue
            for m, lr in enumerate([g.exterior, *g.interiors]):
                c = shapely.get_coordinates(lr)[:-1]
                # exteriors counter-clockwise; a hole's ring bounds its region on the other
                # side, so all its parts turn the other way
                if (_signed_area(c) < 0) == (m == 0) != hole:
                    c = c[::-1]
                z = _complex(c)
                at = np.minimum(np.searchsorted(known, z, sorter=order), len(known) - 1)
                hit = known[order[at]] == z
                t = np.tile(np.array([v, FIELD], np.int64), (len(c), 1))  # field corners
                t[hit] = tags[k][order[at[hit]]]
                fresh.append(np.flatnonzero(~hit & ~np.isin(z, corner)))
                out_r.append(c)
                out_t.append(t)
                out_o.append(v)
    if any(len(f) for f in fresh):
        _on_field(rule, field, cand, out_r[first_clipped:], out_t[first_clipped:],
                  out_o[first_clipped:], fresh, step, tol)
    return out_r, out_t, out_o


def _complex(xy: np.ndarray) -> np.ndarray:
    """Points ``(M, 2)`` as complex numbers, to match coordinates exactly."""
    return xy[:, 0] + 1j * xy[:, 1]


def _on_field(rule: _Rule, field: Field, cand: _Tiles, rings: list[np.ndarray],
              tags: list[np.ndarray], owner: list[int], fresh: list[np.ndarray],
              step: float, tol: float) -> None:
    """Move each fresh vertex of a clipped ring (where a chord crossed the free area's
    boundary) to where the region's boundary crosses that edge, and tag it (in place)."""
    segs = np.concatenate([np.stack([v, np.roll(v, -1, axis=0)], axis=1)
                           for v in (field.vertices, *field.obstacle_vertices)])
    a, ab = segs[:, 0], segs[:, 1] - segs[:, 0]
    ring_of = np.concatenate([np.full(len(f), k) for k, f in enumerate(fresh)])
    vert = np.concatenate(fresh).astype(np.int64)
    pts = np.array([rings[k][n] for k, n in zip(ring_of, vert, strict=True)])
    t = np.clip(np.einsum("emk,mk->em", pts[:, None] - a[None], ab)
                / np.einsum("mk,mk->m", ab, ab), 0, 1)
    d = np.hypot(*np.moveaxis(a[None] + t[..., None] * ab[None] - pts[:, None], -1, 0))
    m = np.argmin(d, axis=1)
    # the agent whose boundary crosses here: the ring's, or (neutral) a neighbour vertex's
    agent = np.array([owner[k] for k in ring_of], dtype=np.int64)
    for e in np.flatnonzero(agent < 0):
        tg = tags[ring_of[e]]
        for side in (tg[(vert[e] - 1) % len(tg)], tg[(vert[e] + 1) % len(tg)]):
            if side[0] >= 0 and side[1] != FIELD:
                agent[e] = side[0]
                break
    length = np.hypot(*ab[m].T)
    unit = ab[m] / length[:, None]
    along = np.einsum("ek,ek->e", pts - a[m], unit)
    lo = a[m] + np.clip(along - 1.5 * step, 0, length)[:, None] * unit
    hi = a[m] + np.clip(along + 1.5 * step, 0, length)[:, None] * unit
    q = pts.copy()
    partner = np.full(len(pts), FIELD)
    ok = np.flatnonzero((d[np.arange(len(pts)), m] <= 1e-9 * field.diameter) & (agent >= 0))
    if ok.size:
        i = agent[ok]
        h_lo, _ = rule.h(i, cand.at(lo[ok]), lo[ok])
        h_hi, _ = rule.h(i, cand.at(hi[ok]), hi[ok])
        flip = (h_lo > h_hi)[:, None]  # each bracket from h <= 0 to h >= 0
        found = (np.minimum(h_lo, h_hi) <= 0) & (np.maximum(h_lo, h_hi) >= 0)
        ok, i, flip = ok[found], i[found], flip[found]
        x0 = np.where(flip, hi[ok], lo[ok])
        x1 = np.where(flip, lo[ok], hi[ok])
        if ok.size:
            q[ok], partner[ok] = _roots(rule, i, cand, x0, x1, tol)
    for m, (k, n) in enumerate(zip(ring_of, vert, strict=True)):
        rings[k][n] = q[m]
        if agent[m] >= 0:
            tags[k][n, 0] = agent[m]
        tags[k][n, 1] = partner[m]


def _from_polygons(rule: _Rule, polygons: tuple[np.ndarray, ...], tol: float) -> Boundaries:
    """Exact Voronoi cells as their own rings; each vertex's pair is the nearest other agent
    where it is equidistant from it, else the field."""
    rings, owner, pairs = [], [], []
    n = len(rule.p)
    for i, poly in enumerate(polygons):
        if len(poly) < 3:
            continue
        d = np.hypot(poly[:, None, 0] - rule.p[None, :, 0], poly[:, None, 1] - rule.p[None, :, 1])
        di = d[:, i].copy()
        d[:, i] = np.inf
        j = np.argmin(d, axis=1) if n > 1 else np.zeros(len(poly), np.int64)
        on = (np.abs(d[np.arange(len(poly)), j] - di) <= tol) if n > 1 else np.zeros(len(poly),
                                                                                       bool)
        rings.append(np.array(poly, dtype=np.float64))
        owner.append(i)
        pairs.append(np.column_stack([np.full(len(poly), i), np.where(on, j, FIELD)]))
    return Boundaries(tuple(rings), np.array(owner, dtype=np.int64), tuple(pairs))
