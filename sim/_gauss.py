"""Exact moments of an isotropic Gaussian over many polygons at once.

For ``g(q) = exp(-|q - mu|^2 / (2 sigma^2))`` (unnormalised) and polygons ``P_c``,
:func:`gaussian_polygon_moments` returns ``m0 = int g``, ``m1 = int (q - mu) g`` and
``m2 = int |q - mu|^2 g`` per polygon, vectorised over all edges of all polygons.

Work is in whitened coordinates ``p = (q - mu) / sigma`` with ``G(p) = exp(-|p|^2 / 2)``;
results are scaled back by ``sigma^2``, ``sigma^3``, ``sigma^4``. Each oriented edge
``a -> b`` lies on the line ``{h n + s d}``: ``d`` the unit direction, ``n = (d_y, -d_x)`` the
outward normal of a counter-clockwise polygon, ``h = a.n`` the signed distance of the line from
the mean, ``s`` in ``[t_a, t_b]``, ``t_b = t_a + L`` (``L`` the edge length).

First and second moments (every polygon). ``grad G = -p G`` gives ``int_P p G = -sum_e n_e J_e``
with the edge integral ``J_e = int G ds = exp(-h^2/2) sqrt(pi/2) [erf(t_b/sqrt2) -
erf(t_a/sqrt2)]`` (``2 pi I0`` in the spec's notation; ``I1`` is not needed), and
``div(p G) = (2 - |p|^2) G`` with ``p.n = h`` on an edge gives
``int_P |p|^2 G = 2 int_P G - sum_e h_e J_e``. ``J`` is taken as an ``erfcx`` difference on
the tail side when both ends lie on one side of the foot, or by the quadrature below.

Mass near the mean (polygons less than one sigma away, or winding around the mean). The polygon
is the signed sum of the triangles ``(0, a, b)``; in polar coordinates a triangle holds
``int (1 - exp(-r(theta)^2 / 2)) dtheta`` with ``dtheta = h ds / (h^2 + s^2)``, so

    int_(0,a,b) G = h int_{t_a}^{t_b} E(h^2 + s^2) ds,   E(x) = -expm1(-x/2) / x
                  = sgn(h) 2 pi [R(t_b) - R(t_a)],     R(t) = atan2(t, |h|)/(2 pi) - T(|h|, t/|h|)

(``T`` Owen's T; ``R`` is odd and vanishes as ``h -> 0``, so an edge whose line passes through
the mean contributes nothing). Long edges use the Owen's T form. On short ones
(``L (1 + r_far) <= 2``, ``r_far`` the far end's distance) ``R(t_b) - R(t_a)`` is a difference
of nearly equal O(1) numbers, so there the entire integrands ``E`` and ``G`` are integrated by
4-8 point Gauss-Legendre instead: exact to round-off (< 5e-15 relative against composite
quadrature) and cheaper than two Owen's T calls.

Mass away from the mean (every point of the polygon at least one sigma away). There the
triangles are O(angle) while the polygon holds ~``exp(-dist^2/2)``: their sum cancels
catastrophically (a unit cell at 8 sigma keeps ~1e-13 of the terms). Instead, away from the
origin ``div(-p G / |p|^2) = G``, so

    int_P G = -sum_e h_e int_{t_a}^{t_b} exp(-(h^2 + s^2)/2) / (h^2 + s^2) ds,

whose terms are each ``O(exp(-d_e^2/2))`` (``d_e`` the edge's distance from the mean): they
cancel by no more than ~``2 / min(1, dist L)``. The integrand is even in ``s``; an edge is
integrated from its point nearest the mean (one straddling the foot is split there). The exact
factor ``exp(-(d_e^2 - R^2)/2)`` is pulled out, with ``d_e^2 - R^2`` formed from coordinate
differences to the polygon's first vertex (``R`` about its distance) and ``exp(-R^2/2)``
applied to the polygon's sums: otherwise each exponent carries ~``eps dist^2`` of rounding,
which the near-cancellation in ``m1`` of a tiny cell amplifies. The rest
``exp(-r (lo + r/2)) / (h^2 + s^2)`` is cut where its exponent reaches 40 and integrated by
8-32 point Gauss-Legendre chosen from its exponent range and pole distance (< 1e-13 relative
against composite quadrature); ``J`` comes from the same nodes. Polygons 40 sigma or more away
get exact zeros (their moments underflow: ``int_{|p| > 40} G = 2 pi e^-800 < 1e-340``).

Fallback. A polygon is recomputed when a per-polygon sum still cancels: ``sum |terms| >
1e5 |result|`` for ``m0``, ``m1`` or ``m2`` (the result would keep fewer than ~11 digits), or
``sum |J| > 1e6 m0 half_perimeter`` (its centroid would be off by more than ~1e-10 of its
diameter). Then, if the exponent of ``G`` varies by at most 64 over it
(``half_perimeter * (dist + half_perimeter)``), all three moments come from
:func:`polygon_moments_quadrature` of order 4-32 chosen from that variation (< 1e-13
relative); the fan from a vertex has no cancellation for convex cells. In practice these are
cells ~1e-3 sigma across or smaller (at the mean, where ``m1`` and ``m2`` cancel, or far out)
and slivers. Flagged polygons that vary more keep the closed forms, whose error is then a few
ulp of the polygon's edge terms rather than of its near-zero result. A polygon whose whitened
mass is exactly 0 gets ``m1 = 0`` and ``m2 = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.special import erf, erfcx, owens_t

__all__ = ["gaussian_polygon_moments", "polygon_moments_quadrature"]

_TWO_PI = 2.0 * math.pi
_SQRT2 = math.sqrt(2.0)
_SQRT_PI_2 = math.sqrt(math.pi / 2.0)

# Near-form edges: Gauss-Legendre tiers (largest L (1 + r_far), order); longer edges use
# Owen's T. Orders checked against composite quadrature: < 5e-15 relative.
_NEAR_TIERS = ((0.1, 4), (1.0, 6), (2.0, 8))
# Far-form pieces: tiers (largest exponent range + 4 span / distance, order); < 1e-13 relative.
_FAR_TIERS = ((1.0, 8), (4.0, 12), (8.0, 16), (32.0, 24), (math.inf, 32))
# Far-form pieces are cut where their integrand has decayed by e^-40.
_TAIL_CUT = 40.0
# The far form is used for polygons at least this far (whitened) from the mean: its
# 1/|p|^2 weight is singular at the mean.
_FAR_DIST = 1.0
# Beyond this whitened distance every moment underflows to exactly 0.0 in float64.
_ZERO_DIST = 40.0
# Gauss-Legendre temporaries are built for at most this many (node, item) pairs at a time.
_BLOCK = 8192
# Polygons are processed in blocks of about this many edges (cache-sized temporaries).
_CHUNK_EDGES = 8192
# Recompute a polygon when sum |terms| / |result| exceeds this for m0, m1 or m2 (the result
# would keep fewer than ~11 digits) ...
_COND_MAX = 1e5
# ... or when sum |J| / (m0 half_perimeter) does: its centroid error would exceed ~1e-10 of
# its diameter (J sums to m1 = m0 centroid; this matters for tiny cells far out).
_CENTROID_COND = 1e6
# Quadrature tiers for flagged polygons (largest exponent variation over the cell, order): the
# rule is exact for degree 2 order - 2; orders as for 1-D Gauss-Legendre on exp(-var x), with
# < 1e-13 relative error.
_QUAD_TIERS = ((0.02, 4), (0.2, 6), (1.0, 10), (4.0, 12), (8.0, 16), (32.0, 24), (64.0, 32))
# Far polygons factor exp(-R^2/2) out of their sums (R about their first vertex's distance),
# so that the exponents of their edge terms are formed as accurate differences: their rounding
# would otherwise grow like eps dist^2 and, in m1 of a tiny cell, be amplified by 1/(dist L).
_REF_SPREAD = 100.0
_REF_MAX = 1400.0


def _gauss_legendre01(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1], each ``(order,)``."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


_GL01 = {order: _gauss_legendre01(order)
         for _, order in _NEAR_TIERS + _FAR_TIERS + _QUAD_TIERS}


def _check_polygons(vertices: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert ``vertices (V, 2)`` to float64 and ``offsets (C + 1,)`` to int64."""
    verts = np.asarray(vertices, dtype=np.float64)
    offs = np.asarray(offsets)
    if verts.ndim != 2 or verts.shape[1] != 2:
        raise ValueError(f"vertices must have shape (V, 2), got {verts.shape}")
    if offs.ndim != 1 or offs.size < 1:
        raise ValueError(f"offsets must have shape (C + 1,), got {offs.shape}")
    if not np.issubdtype(offs.dtype, np.integer):
        raise ValueError("offsets must be integers")
    offs = offs.astype(np.int64, copy=False)
    if offs[0] < 0 or offs[-1] > verts.shape[0] or np.any(np.diff(offs) < 0):
        raise ValueError("offsets must be non-decreasing and within [0, V]")
    if not np.all(np.isfinite(verts[offs[0]:offs[-1]])):
        raise ValueError("vertices must be finite")
    return verts, offs


def _norm(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``sqrt(x^2 + y^2)``, ``(K,)``; ``np.hypot`` (10x slower) only where squares overflow."""
    r = np.sqrt(x * x + y * y)
    if not np.isfinite(r.sum()):
        r = np.hypot(x, y)
    return r


def _sum_by(poly: np.ndarray, values: np.ndarray, n_poly: int) -> np.ndarray:
    """Per-polygon sums ``(C,)`` of edge ``values (E,)`` owned by ``poly (E,)``."""
    return np.bincount(poly, values, minlength=n_poly)


def polygon_moments_quadrature(
    vertices: np.ndarray,
    offsets: np.ndarray,
    f: Callable[[np.ndarray], np.ndarray],
    order: int = 20,
    *,
    max_points: int = 1 << 20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments of a generic integrand over polygons by tensor Gauss-Legendre quadrature.

    Each polygon is fanned into signed triangles ``(v_0, v_k, v_k+1)`` and each triangle
    integrated by an ``order x order`` Gauss-Legendre rule on the unit square collapsed onto it
    (Duffy: ``p = A + u (B - A) + u v (C - B)``, Jacobian ``2 area u``). The rule is exact for
    polynomials of degree ``2 order - 2``; a smooth ``f`` that varies by a factor ``e^k``
    across a cell needs ``order`` somewhat above ``k``. The fan is exact for any simple
    polygon, but for a non-convex one its triangles overlap with opposite signs, which costs
    digits where ``f`` varies strongly. For a far-tail Gaussian pass it divided by its value
    near the cell (``f`` only sees points, so that scaling is the caller's) to stay clear of
    underflow.

    Parameters
    ----------
    vertices : (V, 2) float64
        All polygons' vertices, concatenated, each polygon not closed.
    offsets : (C + 1,) int
        Polygon c is ``vertices[offsets[c]:offsets[c + 1]]``.
    f : callable
        ``f(points (K, 2)) -> (K,)`` float64 values of the integrand.
    order : int
        Gauss-Legendre points per direction per triangle.
    max_points : int
        Largest batch of points passed to ``f`` at once (bounds memory).

    Returns
    -------
    m0 : (C,) float64
        ``int_P f``.
    m1 : (C, 2) float64
        ``int_P q f`` (plain ``q``: ``f`` is generic, there is no centre).
    m2 : (C,) float64
        ``int_P |q|^2 f``.
    """
    verts, offs = _check_polygons(vertices, offsets)
    if order < 1:
        raise ValueError("order must be >= 1")
    counts = np.diff(offs)
    n_poly = counts.size
    n_tri = np.maximum(counts - 2, 0)
    tri_poly = np.repeat(np.arange(n_poly), n_tri)
    k = np.arange(tri_poly.size) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    base = offs[:-1][tri_poly]
    va, vb, vc = verts[base], verts[base + k + 1], verts[base + k + 2]
    ab, bc = vb - va, vc - vb
    twice_area = ab[:, 0] * (vc[:, 1] - va[:, 1]) - ab[:, 1] * (vc[:, 0] - va[:, 0])

    x, w = _gauss_legendre01(order)
    u = np.repeat(x, order)
    uv = u * np.tile(x, order)
    wt = np.repeat(w, order) * np.tile(w, order) * u  # Duffy Jacobian factor u

    t0 = np.zeros(tri_poly.size)
    t1 = np.zeros((tri_poly.size, 2))
    t2 = np.zeros(tri_poly.size)
    step = max(1, max_points // (order * order))
    for lo in range(0, tri_poly.size, step):  # memory chunks, not a per-polygon loop
        sl = slice(lo, lo + step)
        px = va[sl, 0, None] + u * ab[sl, 0, None] + uv * bc[sl, 0, None]
        py = va[sl, 1, None] + u * ab[sl, 1, None] + uv * bc[sl, 1, None]
        vals = np.asarray(f(np.stack([px.ravel(), py.ravel()], axis=1)), dtype=np.float64)
        wv = vals.reshape(px.shape) * wt * twice_area[sl, None]
        t0[sl] = wv.sum(axis=1)
        t1[sl, 0] = np.einsum("tk,tk->t", wv, px)
        t1[sl, 1] = np.einsum("tk,tk->t", wv, py)
        t2[sl] = np.einsum("tk,tk->t", wv, px * px + py * py)
    m1 = np.stack([_sum_by(tri_poly, t1[:, 0], n_poly), _sum_by(tri_poly, t1[:, 1], n_poly)],
                  axis=1)
    return _sum_by(tri_poly, t0, n_poly), m1, _sum_by(tri_poly, t2, n_poly)


def _select(mask: np.ndarray) -> np.ndarray | slice:
    """Indices where ``mask (K,)`` holds; the full slice when it holds everywhere (a view
    instead of gathered copies)."""
    return slice(None) if mask.all() else np.flatnonzero(mask)


def _blocks(items: np.ndarray | slice, n: int, step: int) -> list[np.ndarray | slice]:
    """Split ``items`` (indices, or a slice over ``n`` items) into blocks of ``step``."""
    if isinstance(items, slice):
        return [items] if n <= step else [slice(i, i + step) for i in range(0, n, step)]
    return [items[i:i + step] for i in range(0, items.size, step)]


def _tiers(crit: np.ndarray, tiers: tuple[tuple[float, int], ...]
           ) -> list[tuple[np.ndarray | slice, np.ndarray, np.ndarray]]:
    """Split items by difficulty ``crit (K,)`` into Gauss-Legendre tiers.

    ``tiers`` lists ``(largest crit, order)`` in increasing order; items above the last bound
    are dropped. Returns blocks ``(items, nodes, weights)``: the items (indices or a slice) of
    one tier, its nodes on [0, 1] as a column ``(order, 1)`` (node-major arrays keep numpy's
    inner loops long) and weights ``(order,)``. Blocks hold at most ``_BLOCK // order`` items,
    so the ``(order, items)`` temporaries stay small enough to be recycled by the allocator
    instead of page-faulted afresh.
    """
    tier = np.searchsorted(np.array([t[0] for t in tiers]), crit)  # first bound >= crit
    out = []
    for j in np.flatnonzero(np.bincount(tier, minlength=len(tiers))[: len(tiers)]):
        x, w = _GL01[tiers[j][1]]
        for block in _blocks(_select(tier == j), crit.size, max(1, _BLOCK // x.size)):
            out.append((block, x[:, None], w))
    return out


def _edge_line_integral(h: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """``J = int_{ta}^{tb} exp(-(h^2 + s^2)/2) ds`` for ``ta <= tb``, all ``(K,)``.

    When both ends are on one side of the foot the difference is taken between tail values
    ``exp(-(h^2 + u^2)/2) erfcx(u/sqrt2)``, so far edges keep their relative accuracy.
    """
    out = np.empty_like(h)
    h2 = h * h
    across = (ta < 0.0) & (tb > 0.0)
    k = np.flatnonzero(across)
    out[k] = np.exp(-0.5 * h2[k]) * (erf(tb[k] / _SQRT2) - erf(ta[k] / _SQRT2))
    k = np.flatnonzero(~across)
    near = np.where(ta[k] >= 0.0, ta[k], -tb[k])  # |s| at the end nearer the foot
    far = np.where(ta[k] >= 0.0, tb[k], -ta[k])
    out[k] = (np.exp(-0.5 * (h2[k] + near * near)) * erfcx(near / _SQRT2)
              - np.exp(-0.5 * (h2[k] + far * far)) * erfcx(far / _SQRT2))
    return _SQRT_PI_2 * out


def _near_terms(h: np.ndarray, ta: np.ndarray, length: np.ndarray, crit: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mass ``h int E(h^2 + s^2) ds`` and ``J`` over ``[ta, ta + L]``, ``(K,)`` each.

    Gauss-Legendre on the entire integrands, order from ``crit = L (1 + r_far) <= 2``.
    ``E(x) = -expm1(-x/2) / x`` keeps its digits near the mean.
    """
    tri = np.empty_like(h)
    jl = np.empty_like(h)
    for k, x, w in _tiers(crit, _NEAR_TIERS):
        # In-place on two (order, K) buffers: fresh large temporaries cost page faults.
        r2 = np.multiply(x, length[k])
        r2 += ta[k]
        r2 *= r2
        r2 += h[k] ** 2
        em = np.multiply(r2, -0.5)
        np.expm1(em, out=em)
        jl[k] = length[k] * (w @ em + 1.0)  # sum w = 1
        np.divide(em, r2, out=r2, where=r2 > 0.0)
        r2[r2 == 0.0] = -0.5  # E(0) = 1/2 (here r2 holds -E)
        tri[k] = -h[k] * length[k] * (w @ r2)
    return tri, jl


def _far_pieces(h2: np.ndarray, lo: np.ndarray, span: np.ndarray, expo: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Integrals over ``|s|`` in ``[lo, lo + span]`` (``lo >= 0``) of the far integrands.

    Returns ``int exp(-(h^2 + s^2)/2) / (h^2 + s^2) ds`` and ``int exp(-(h^2 + s^2)/2) ds``,
    ``(K,)`` each, times ``exp(R^2/2)`` for the ``R^2`` with ``expo = h^2 + lo^2 - R^2``; needs
    ``h^2 + lo^2 >= 1``. The factor ``exp(-expo/2)`` is exact; the rest, ``exp(-q)`` with
    ``q = r (lo + r/2)``, ``r = s - lo``, is cut where ``q`` reaches 40 (relative remainder
    < e^-40), and integrated by Gauss-Legendre of an order chosen from its exponent range and
    its poles' distance ``sqrt(h^2 + lo^2)`` from the start, where the nodes cluster.
    """
    span = np.minimum(span, 2.0 * _TAIL_CUT / (lo + np.sqrt(lo * lo + 2.0 * _TAIL_CUT)))
    d2 = h2 + lo * lo
    crit = span * (lo + 0.5 * span) + 4.0 * span / np.sqrt(d2)
    scale = np.exp(-0.5 * expo) * span
    c1 = -lo * span  # -q at node x is x (c1 + c2 x), both terms <= 0: no cancellation
    c2 = -0.5 * span * span
    shadow = np.empty_like(lo)
    jl = np.empty_like(lo)
    for k, x, w in _tiers(crit, _FAR_TIERS):
        # In-place on two (order, K) buffers: fresh large temporaries cost page faults.
        nq = np.multiply(x, c2[k])
        nq += c1[k]
        nq *= x
        ex = np.exp(nq)
        jl[k] = scale[k] * (w @ ex)
        nq *= -2.0
        nq += d2[k]  # h^2 + s^2 = d^2 + 2 q
        np.divide(ex, nq, out=nq)
        shadow[k] = scale[k] * (w @ nq)
    return shadow, jl


def _far_terms(h: np.ndarray, ta: np.ndarray, length: np.ndarray, t_near: np.ndarray,
               expo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Far-form mass term ``-h int exp(-(h^2+s^2)/2) / (h^2+s^2) ds`` and ``J``, ``(K,)`` each.

    Both times ``exp(R^2/2)``, with ``expo = d_e^2 - R^2`` (``d_e`` the edge's distance). The
    integrands are even in ``s``: an edge straddling the foot is split there, so that every
    piece starts at its point nearest the mean (``t_near``).
    """
    across = (ta < 0.0) & (ta + length > 0.0)
    h2 = h * h
    shadow, jl = _far_pieces(h2, t_near, np.where(across, -ta, length), expo)
    k = np.flatnonzero(across)
    if k.size:
        s2, j2 = _far_pieces(h2[k], np.zeros(k.size), ta[k] + length[k], expo[k])
        shadow[k] += s2
        jl[k] += j2
    return -h * shadow, jl


def _quadrature_moments(ax: np.ndarray, ay: np.ndarray, starts: np.ndarray, counts: np.ndarray,
                        variation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whitened moments of cells by quadrature, ``(K,)``, ``(K, 2)``, ``(K,)``.

    Cell ``i`` has whitened vertices ``(ax, ay)[starts[i] : starts[i] + counts[i]]``; its order
    is the lowest tier of :data:`_QUAD_TIERS` covering its ``variation``.
    """
    m0 = np.zeros(starts.size)
    m1 = np.zeros((starts.size, 2))
    m2 = np.zeros(starts.size)
    for tier, x, _ in _tiers(variation, _QUAD_TIERS):
        sub_counts = counts[tier]
        sub_offs = np.concatenate([[0], np.cumsum(sub_counts)])
        gather = np.arange(sub_offs[-1]) + np.repeat(starts[tier] - sub_offs[:-1], sub_counts)
        m0[tier], m1[tier], m2[tier] = polygon_moments_quadrature(
            np.stack([ax[gather], ay[gather]], axis=1), sub_offs,
            lambda q: np.exp(-0.5 * np.einsum("kj,kj->k", q, q)), order=x.shape[0])
    return m0, m1, m2


def _whitened_moments(ax: np.ndarray, ay: np.ndarray, counts: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments of ``G(p) = exp(-|p|^2/2)`` over polygons with whitened vertices ``(ax, ay)``.

    ``ax, ay (V,)`` hold the polygons' vertices back to back, polygon ``c`` owning
    ``counts[c]`` of them. Returns ``m0 (C,)``, ``m1 (C, 2)``, ``m2 (C,)``.
    """
    # Edge i runs from vertex i to the next vertex of its polygon (wrapping to the first).
    n_poly = counts.size
    starts = np.cumsum(counts) - counts
    nonempty = counts > 0
    poly = np.repeat(np.arange(n_poly), counts)
    nxt = np.arange(1, ax.size + 1)
    nxt[(starts + counts - 1)[nonempty]] = starts[nonempty]
    ex, ey = ax[nxt] - ax, ay[nxt] - ay
    length = _norm(ex, ey)
    live = length > 0.0  # zero-length edges contribute nothing
    inv_len = np.divide(1.0, length, out=np.zeros_like(length), where=live)
    dx, dy = ex * inv_len, ey * inv_len
    h = ax * dy - ay * dx  # a.n with n = (dy, -dx); (a x b) / L could overflow
    ta = ax * dx + ay * dy
    tb = ta + length
    ah = np.abs(h)
    ra2 = ax * ax + ay * ay
    ra = np.sqrt(ra2) if np.isfinite(ra2.sum()) else np.hypot(ax, ay)
    rb = ra[nxt]
    crit = length * (1.0 + np.maximum(ra, rb))

    # Distance from the mean to each polygon, 0 if the polygon winds around the mean.
    across = (ta < 0.0) & (tb > 0.0)
    t_near = np.where(across, 0.0, np.minimum(np.abs(ta), np.abs(tb)))
    dist = np.full(n_poly, np.inf)
    dist[nonempty] = np.minimum.reduceat(np.where(across, ah, np.minimum(ra, rb)),
                                         starts[nonempty])
    wedge = np.sign(h) * (np.arctan2(tb, ah) - np.arctan2(ta, ah))  # subtended angle
    dist[np.abs(_sum_by(poly, wedge, n_poly)) > math.pi] = 0.0  # winding number != 0
    near_e = (dist < _FAR_DIST)[poly] & live
    far_e = ((dist >= _FAR_DIST) & (dist < _ZERO_DIST))[poly] & live  # the rest stay 0

    # Per edge: mass term (triangle near the mean, shadow away from it), J, and the size of the
    # rounding each carries.
    term = np.zeros_like(h)
    size = np.zeros_like(h)
    jl = np.zeros_like(h)
    jsize = np.zeros_like(h)
    short = crit <= _NEAR_TIERS[-1][0]
    k = _select(near_e & short)
    term[k], jl[k] = _near_terms(h[k], ta[k], length[k], crit[k])
    size[k] = np.abs(term[k])
    jsize[k] = length[k]  # J = L sum w (1 + expm1): rounding ~ ulp(L), not ulp(J)
    k = np.flatnonzero(near_e & ~short)
    jl[k] = _edge_line_integral(h[k], ta[k], tb[k])
    jsize[k] = jl[k]
    k = k[h[k] != 0.0]
    with np.errstate(over="ignore"):  # t/|h| -> +-inf is fine: T(h, +-inf) is finite
        ang_a, ang_b = np.arctan2(ta[k], ah[k]), np.arctan2(tb[k], ah[k])
        ow_a = _TWO_PI * owens_t(ah[k], ta[k] / ah[k])
        ow_b = _TWO_PI * owens_t(ah[k], tb[k] / ah[k])
    term[k] = np.sign(h[k]) * ((ang_b - ow_b) - (ang_a - ow_a))
    size[k] = np.abs(ang_a) + np.abs(ang_b) + np.abs(ow_a) + np.abs(ow_b)
    k = _select(far_e)
    far_p = (dist >= _FAR_DIST) & (dist < _ZERO_DIST)
    ref_expo = np.zeros(n_poly)  # R^2 factored out of each far polygon's sums
    if far_p.any():
        # Edge exponents d_e^2 - R^2. For cells not much larger than their distance spread,
        # R = |r| (r the first vertex) and d_e^2 - R^2 = (|a|^2 - |r|^2) - (|a|^2 - d_e^2), both
        # formed as accurate differences; for big cells (nothing to gain) plainly, R = dist.
        # R^2 is capped so that exp(-R^2/2) stays a normal number.
        fp = np.flatnonzero(far_p)
        r2 = ra2[starts[fp]]
        dist2 = dist[fp] ** 2
        small = r2 - dist2 <= _REF_SPREAD
        ref_expo[fp] = np.minimum(np.where(small, r2, dist2), _REF_MAX)
        offset = np.zeros(n_poly)
        offset[fp] = np.where(small, r2, dist2) - ref_expo[fp]
        accurate = np.zeros(n_poly, dtype=bool)
        accurate[fp] = small
        pk = poly[k]
        first = starts[pk]
        rx, ry = ax[first], ay[first]
        axk, ayk, tak, lk, tnk = ax[k], ay[k], ta[k], length[k], t_near[k]
        drop = np.where(tak >= 0.0, 0.0,  # |a|^2 - d_e^2 = ta^2 - t_near^2, from L not tb - ta
                        np.where(across[k], tak * tak, lk * (np.abs(tak) + np.abs(tb[k]))))
        with np.errstate(invalid="ignore"):  # inf - inf for astronomically far vertices: unused
            expo = np.where(accurate[pk],
                            (axk - rx) * (axk + rx) + (ayk - ry) * (ayk + ry) - drop,
                            h[k] ** 2 + tnk * tnk - dist[pk] ** 2) + offset[pk]
        term[k], jl[k] = _far_terms(h[k], tak, lk, tnk, expo)
        size[k] = np.abs(term[k])
        jsize[k] = jl[k]

    m0 = _sum_by(poly, term, n_poly)
    m1 = np.stack([-_sum_by(poly, dy * jl, n_poly), _sum_by(poly, dx * jl, n_poly)], axis=1)
    m2 = 2.0 * m0 - _sum_by(poly, h * jl, n_poly)

    # Cancellation per polygon: sum |terms| against the result, for each moment.
    scale0 = _sum_by(poly, size, n_poly)
    scale1 = _sum_by(poly, jsize, n_poly)
    scale2 = 2.0 * scale0 + _sum_by(poly, ah * jsize, n_poly)
    lim = 1.0 / _COND_MAX
    half_perim = 0.5 * _sum_by(poly, length, n_poly)  # >= diameter
    bad = ((lim * scale0 > np.abs(m0))
           | (lim * scale1 > np.abs(m1).max(axis=1, initial=0.0))
           | (lim * scale2 > np.abs(m2)) | (scale1 > _CENTROID_COND * np.abs(m0) * half_perim))
    bad &= dist < _ZERO_DIST
    fac = np.exp(-0.5 * ref_expo)
    m0 *= fac
    m1 *= fac[:, None]
    m2 *= fac
    if np.any(bad):
        variation = half_perim * (np.minimum(dist, _ZERO_DIST) + half_perim)  # no 0 * inf
        k = np.flatnonzero(bad & (variation <= _QUAD_TIERS[-1][0]))
        if k.size:
            m0[k], m1[k], m2[k] = _quadrature_moments(ax, ay, starts[k], counts[k],
                                                      variation[k])
    return m0, m1, m2


def gaussian_polygon_moments(
    vertices: np.ndarray,
    offsets: np.ndarray,
    mu: np.ndarray,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact moments of ``g(q) = exp(-|q - mu|^2 / (2 sigma^2))`` over many polygons.

    Closed forms per edge summed per polygon: the triangle (Owen's T) form near the mean, the
    tail-stable line-integral form one sigma or more away, and quadrature for the few cells
    whose sums still cancel (see the module docstring). Cells 40 sigma or more from the mean,
    and any whose mass underflows, give exact zeros. Finite input never gives NaN, nor inf
    unless ``sigma^4`` itself overflows (``sigma > 1e77``).

    Parameters
    ----------
    vertices : (V, 2) float64
        All polygons' vertices, concatenated; each polygon counter-clockwise (clockwise gives
        negated moments), not closed (last vertex != first). Degenerate polygons (repeated or
        collinear vertices, zero area, fewer than 3 vertices) are allowed.
    offsets : (C + 1,) int64
        Polygon c is ``vertices[offsets[c]:offsets[c + 1]]``.
    mu : (2,) float64
        Mean of the Gaussian.
    sigma : float
        Standard deviation, > 0.

    Returns
    -------
    m0 : (C,) float64
        ``int_P g``.
    m1 : (C, 2) float64
        ``int_P (q - mu) g``.
    m2 : (C,) float64
        ``int_P |q - mu|^2 g``.
    """
    verts, offs = _check_polygons(vertices, offsets)
    mu = np.asarray(mu, dtype=np.float64)
    if mu.shape != (2,) or not np.all(np.isfinite(mu)):
        raise ValueError(f"mu must be a finite (2,) array, got {mu!r}")
    sigma = float(sigma)
    if not (math.isfinite(sigma) and sigma > 0.0):
        raise ValueError(f"sigma must be finite and > 0, got {sigma}")

    # Blocks of whole polygons with ~_CHUNK_EDGES edges keep the temporaries in cache.
    n_poly = offs.size - 1
    cuts = np.searchsorted(offs, np.arange(offs[0], offs[-1], _CHUNK_EDGES), side="right") - 1
    cuts = np.unique(np.concatenate([cuts, [0, n_poly]]))
    m0 = np.zeros(n_poly)
    m1 = np.zeros((n_poly, 2))
    m2 = np.zeros(n_poly)
    # Squares of huge whitened coordinates may overflow to inf and tails underflow to 0: both
    # are exact limits here (exp(-inf) = 0), never NaN.
    with np.errstate(over="ignore", under="ignore"):
        for c0, c1 in zip(cuts[:-1], cuts[1:], strict=True):  # blocks, not polygons
            seg = verts[offs[c0]:offs[c1]]
            ax = (seg[:, 0] - mu[0]) / sigma
            ay = (seg[:, 1] - mu[1]) / sigma
            if not (np.isfinite(ax).all() and np.isfinite(ay).all()):
                # Tiny sigma: clip overflowed coordinates; such cells lie > 1e300 sigma out,
                # where every moment underflows anyway.
                np.clip(ax, -1e300, 1e300, out=ax)
                np.clip(ay, -1e300, 1e300, out=ay)
            m0[c0:c1], m1[c0:c1], m2[c0:c1] = _whitened_moments(
                ax, ay, np.diff(offs[c0:c1 + 1]))

    # Underflowed mass: the caller treats the cell as empty; keep the triple consistent.
    empty = m0 == 0.0
    m1[empty] = 0.0
    m2[empty] = 0.0
    s2 = sigma * sigma
    with np.errstate(under="ignore"):
        return s2 * m0, (s2 * sigma) * m1, (s2 * s2) * m2
