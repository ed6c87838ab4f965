"""Compiled kernels (numba, cached on disk): raster cell assignment and half-plane clipping.

Kept free of Python objects so numba compiles them in nopython mode; the callers in
``_partition`` validate input and shape the results.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# Work is split into a fixed number of chunks (not one per thread) so that the summation
# order, hence every bit of the result, does not depend on the machine's core count.
N_CHUNKS = 32
TILE = 16
SUPER = 4  # super-tile = SUPER x SUPER tiles


@nb.njit(cache=True, inline="always")
def _rect_dist(px: float, py: float, xa: float, xb: float, ya: float, yb: float
               ) -> tuple[float, float]:
    """Smallest and largest distance from (px, py) to the rectangle [xa, xb] x [ya, yb]."""
    dx = max(xa - px, 0.0, px - xb)
    dy = max(ya - py, 0.0, py - yb)
    fx = max(abs(px - xa), abs(px - xb))
    fy = max(abs(py - ya), abs(py - yb))
    return math.sqrt(dx * dx + dy * dy), math.sqrt(fx * fx + fy * fy)


@nb.njit(cache=True)
def _cull(cand_in: np.ndarray, n_in: int, px: np.ndarray, py: np.ndarray, inv_w: np.ndarray,
          r: np.ndarray, xa: float, xb: float, ya: float, yb: float, cand_out: np.ndarray) -> int:
    """Keep the agents that can own or contest a point of the rectangle.

    Upper (worst-case) distance of agent i at q: (|q - p_i| + r_i) / w_i; lower: (|q - p_i| -
    r_i) / w_i. The owner at q is the agent of least upper distance, so its upper distance is
    at most ``hi = min_i max_rect upper_i``. An agent whose least possible lower distance over
    the rectangle exceeds ``hi`` can neither own a point nor beat the owner's guarantee there.
    """
    hi = np.inf
    for c in range(n_in):
        i = cand_in[c]
        _, dmax = _rect_dist(px[i], py[i], xa, xb, ya, yb)
        u = (dmax + r[i]) * inv_w[i]
        if u < hi:
            hi = u
    k = 0
    for c in range(n_in):
        i = cand_in[c]
        dmin, _ = _rect_dist(px[i], py[i], xa, xb, ya, yb)
        if (dmin - r[i]) * inv_w[i] <= hi:
            cand_out[k] = i
            k += 1
    return k


@nb.njit(cache=True, inline="always")
def _add(a: np.ndarray, i: int, m: float, x: float, y: float, inertia: float, px: float,
         py: float) -> None:
    """Accumulate a pixel (mass m, centroid (x, y), own inertia) into agent i's moments."""
    a[i, 0] += m
    a[i, 1] += m * x
    a[i, 2] += m * y
    ex = x - px
    ey = y - py
    a[i, 3] += m * (ex * ex + ey * ey) + inertia


@nb.njit(cache=True, inline="always")
def _has(cand: np.ndarray, k: int, i: int) -> bool:
    for c in range(k):
        if cand[c] == i:
            return True
    return False


@nb.njit(cache=True, parallel=True)
def raster_assign(px: np.ndarray, py: np.ndarray, inv_w: np.ndarray, r: np.ndarray,
                  clip2: np.ndarray, mass: np.ndarray, cx: np.ndarray, cy: np.ndarray,
                  inertia: np.ndarray, inside: np.ndarray, x0: float, y0: float, dx: float,
                  guaranteed: bool, focus: int, labels: np.ndarray, acc: np.ndarray,
                  neutral: np.ndarray) -> None:
    """Assign every pixel centre to at most one agent and accumulate cell moments.

    Pixel q goes to i = argmin_i (|q - p_i| + r_i) / w_i when that upper distance is <= the
    lower distance (|q - p_j| - r_j) / w_j of every other agent j (the guaranteed
    (MW-)Voronoi condition [4.3, 4.9]; with r = 0 it is the (MW-)Voronoi rule [2.1, 3.3]) and
    |q - p_i|^2 <= clip2[i] (r-limited cells, SPEC A5); otherwise it is neutral. A centre
    exactly tied between two agents is labelled with the lower index and its mass split
    between both (so the moments do not depend on the agents' order).

    Arrays: px, py, inv_w, r, clip2 (N,); mass, cx, cy, inertia (ny, nx) float64 and inside
    (ny, nx) bool from the density's pixel moments. Outputs: labels (ny, nx) int32
    (agent, -1 neutral, -2 outside the free area); acc (N_CHUNKS, N, 4) gets per agent
    [mass, int x phi, int y phi, int |q - p_i|^2 phi]; neutral (N_CHUNKS,) the neutral mass.

    focus >= 0 computes only that agent's cell: tiles where it cannot own a point are
    skipped (their labels are left as -3) and only its moments are accumulated, so an
    agent with its own information vector pays for its own cell, not the whole field.
    """
    ny, nx = labels.shape
    n = px.shape[0]
    ntx = (nx + TILE - 1) // TILE
    nty = (ny + TILE - 1) // TILE
    nsx = (ntx + SUPER - 1) // SUPER
    nsy = (nty + SUPER - 1) // SUPER
    ns = nsx * nsy
    for chunk in nb.prange(N_CHUNKS):
        every = np.arange(n)
        cand_s = np.empty(n, np.int64)
        cand_t = np.empty(n, np.int64)
        a = acc[chunk]
        for s in range(chunk * ns // N_CHUNKS, (chunk + 1) * ns // N_CHUNKS):
            sx, sy = s % nsx, s // nsx
            tx0, ty0 = sx * SUPER, sy * SUPER
            tx1, ty1 = min(tx0 + SUPER, ntx), min(ty0 + SUPER, nty)
            # Bounds of pixel centres, not pixel edges: the assignment looks only at centres.
            sxa = x0 + (tx0 * TILE + 0.5) * dx
            sxb = x0 + (min(tx1 * TILE, nx) - 0.5) * dx
            sya = y0 + (ty0 * TILE + 0.5) * dx
            syb = y0 + (min(ty1 * TILE, ny) - 0.5) * dx
            ks = _cull(every, n, px, py, inv_w, r, sxa, sxb, sya, syb, cand_s)
            if focus >= 0 and not _has(cand_s, ks, focus):
                for iy in range(ty0 * TILE, min(ty1 * TILE, ny)):
                    for ix in range(tx0 * TILE, min(tx1 * TILE, nx)):
                        labels[iy, ix] = -3
                continue
            for ty in range(ty0, ty1):
                for tx in range(tx0, tx1):
                    ix0, iy0 = tx * TILE, ty * TILE
                    ix1, iy1 = min(ix0 + TILE, nx), min(iy0 + TILE, ny)
                    k = _cull(cand_s, ks, px, py, inv_w, r,
                              x0 + (ix0 + 0.5) * dx, x0 + (ix1 - 0.5) * dx,
                              y0 + (iy0 + 0.5) * dx, y0 + (iy1 - 0.5) * dx, cand_t)
                    if focus >= 0 and not _has(cand_t, k, focus):
                        for iy in range(iy0, iy1):
                            for ix in range(ix0, ix1):
                                labels[iy, ix] = -3
                        continue
                    for iy in range(iy0, iy1):
                        qy = y0 + (iy + 0.5) * dx
                        for ix in range(ix0, ix1):
                            if not inside[iy, ix]:
                                labels[iy, ix] = -2
                                continue
                            qx = x0 + (ix + 0.5) * dx
                            own = -1
                            tie = -1
                            ok = True
                            if not guaranteed:
                                best = np.inf
                                for c in range(k):
                                    i = cand_t[c]
                                    ddx = qx - px[i]
                                    ddy = qy - py[i]
                                    d2 = (ddx * ddx + ddy * ddy) * inv_w[i] * inv_w[i]
                                    if d2 < best:
                                        best = d2
                                        own = i
                                        tie = -1
                                    elif d2 == best:
                                        tie = i
                            else:
                                best = np.inf
                                l1 = np.inf
                                l2 = np.inf
                                l1i = -1
                                for c in range(k):
                                    i = cand_t[c]
                                    ddx = qx - px[i]
                                    ddy = qy - py[i]
                                    d = math.sqrt(ddx * ddx + ddy * ddy)
                                    u = (d + r[i]) * inv_w[i]
                                    lo = (d - r[i]) * inv_w[i]
                                    if u < best:
                                        best = u
                                        own = i
                                        tie = -1
                                    elif u == best:
                                        tie = i
                                    if lo < l1:
                                        l2 = l1
                                        l1 = lo
                                        l1i = i
                                    elif lo < l2:
                                        l2 = lo
                                other = l2 if l1i == own else l1
                                ok = best <= other
                            m = mass[iy, ix]
                            if own >= 0 and ok and clip2[own] < np.inf:
                                ex = qx - px[own]
                                ey = qy - py[own]
                                ok = ex * ex + ey * ey <= clip2[own]
                            if own >= 0 and ok:
                                labels[iy, ix] = own
                                if tie >= 0 and (focus < 0 or focus == own or focus == tie):
                                    # a centre exactly on a boundary (grid-aligned input):
                                    # split the pixel so relabelling agents relabels cells
                                    _add(a, own, 0.5 * m, cx[iy, ix], cy[iy, ix],
                                         0.5 * inertia[iy, ix], px[own], py[own])
                                    _add(a, tie, 0.5 * m, cx[iy, ix], cy[iy, ix],
                                         0.5 * inertia[iy, ix], px[tie], py[tie])
                                else:
                                    _add(a, own, m, cx[iy, ix], cy[iy, ix], inertia[iy, ix],
                                         px[own], py[own])
                            else:
                                labels[iy, ix] = -1
                                neutral[chunk] += m


@nb.njit(cache=True, parallel=True)
def clip_cells(px: np.ndarray, py: np.ndarray, poly: np.ndarray, nbr_ptr: np.ndarray,
               nbr_idx: np.ndarray, out: np.ndarray, counts: np.ndarray) -> None:
    """Voronoi cell of each site as the field polygon cut by its neighbours' bisectors.

    V_i = Q  cap_{j in N(i)} {q : (q - (p_i + p_j)/2) . (p_j - p_i) <= 0} [2.1], exact for a
    convex Q when N(i) holds at least the Delaunay neighbours. poly (V, 2) CCW; neighbours of
    i are nbr_idx[nbr_ptr[i]:nbr_ptr[i+1]]. Writes each cell's CCW vertices into out (N, MAXV,
    2) and their number into counts (N,) (0 for an empty cell).
    """
    n = px.shape[0]
    maxv = out.shape[1]
    for i in nb.prange(n):
        cur = np.empty((maxv, 2))
        nxt = np.empty((maxv, 2))
        m = poly.shape[0]
        for v in range(m):
            cur[v, 0] = poly[v, 0]
            cur[v, 1] = poly[v, 1]
        for c in range(nbr_ptr[i], nbr_ptr[i + 1]):
            j = nbr_idx[c]
            nxv = px[j] - px[i]
            nyv = py[j] - py[i]
            mx = 0.5 * (px[i] + px[j])
            my = 0.5 * (py[i] + py[j])
            k = 0
            for v in range(m):
                ax, ay = cur[v, 0], cur[v, 1]
                w = (v + 1) % m
                bx, by = cur[w, 0], cur[w, 1]
                sa = (ax - mx) * nxv + (ay - my) * nyv
                sb = (bx - mx) * nxv + (by - my) * nyv
                if sa <= 0.0:
                    if k < maxv:
                        nxt[k, 0] = ax
                        nxt[k, 1] = ay
                        k += 1
                if (sa < 0.0 < sb) or (sb < 0.0 < sa):
                    t = sa / (sa - sb)
                    if k < maxv:
                        nxt[k, 0] = ax + t * (bx - ax)
                        nxt[k, 1] = ay + t * (by - ay)
                        k += 1
            m = k
            for v in range(m):
                cur[v, 0] = nxt[v, 0]
                cur[v, 1] = nxt[v, 1]
            if m == 0:
                break
        counts[i] = m if m >= 3 else 0
        for v in range(m):
            out[i, v, 0] = cur[v, 0]
            out[i, v, 1] = cur[v, 1]
