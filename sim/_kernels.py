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
BLOCK = 4  # the pixel blocks of ``raster_cost`` inside a tile a boundary crosses
# the guaranteed rule culls its candidates again in each PART x PART part of a tile (a
# block of ``block_moments`` with size BLOCK, whose moments a neutral part adds)
PART = BLOCK
PARTS = TILE // PART
PART_CULL_MIN = 2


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


@nb.njit(cache=True)
def _part_neutral(cand: np.ndarray, k: int, px: np.ndarray, py: np.ndarray,
                  inv_w: np.ndarray, r: np.ndarray, xa: float, xb: float, ya: float,
                  yb: float) -> bool:
    """Whether the guaranteed rule leaves every point of the rectangle neutral, judged by
    the candidates cand[:k] alone (those the pixels' rule looks at).

    It does when some agent a is held lower than everyone else's upper distance over the
    whole rectangle, max lo_a < min_{i != a} min u_i (so no other agent is guaranteed a
    point: a contests it), and some other j is held lower than a's upper distance, max lo_j
    < min u_a (so a is not guaranteed one either). Rectangle bounds of a distance bound the
    pixels' own (rounding is monotone), so the pixels' rule finds the same.
    """
    u1 = u2 = l1 = l2 = np.inf
    u1i = l1i = -1
    for c in range(k):
        i = cand[c]
        dmin, dmax = _rect_dist(px[i], py[i], xa, xb, ya, yb)
        u = (dmin + r[i]) * inv_w[i]
        lo = (dmax - r[i]) * inv_w[i]
        if u < u1:
            u2, u1, u1i = u1, u, i
        elif u < u2:
            u2 = u
        if lo < l1:
            l2, l1, l1i = l1, lo, i
        elif lo < l2:
            l2 = lo
    for c in range(k):
        a = cand[c]
        dmin, dmax = _rect_dist(px[a], py[a], xa, xb, ya, yb)
        if ((dmax - r[a]) * inv_w[a] < (u2 if a == u1i else u1)
                and (l2 if a == l1i else l1) < (dmin + r[a]) * inv_w[a]):
            return True
    return False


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
def _store(a: np.ndarray, i: int, s0: float, s1: float, s2: float, s3: float) -> None:
    """Write back agent i's moments, summed in registers as ``_add`` sums them."""
    a[i, 0] = s0
    a[i, 1] = s1
    a[i, 2] = s2
    a[i, 3] = s3


@nb.njit(cache=True, inline="always")
def _plain_owner(qx: float, qy: float, cand: np.ndarray, k: int, px: np.ndarray,
                 py: np.ndarray, inv_w: np.ndarray) -> tuple[int, int]:
    """Owner of the point q among the candidates cand[:k] by the (MW-)Voronoi rule [2.1,
    3.3], least |q - p_i| / w_i (compared squared), and the last candidate tied with it
    (-1: none; ``_tied`` finds them all)."""
    best = np.inf
    own = tie = -1
    for c in range(k):
        i = cand[c]
        ddx = qx - px[i]
        ddy = qy - py[i]
        d2 = (ddx * ddx + ddy * ddy) * inv_w[i] * inv_w[i]
        if d2 < best:
            best = d2
            own = i
            tie = -1
        elif d2 == best:
            tie = i
    return own, tie


@nb.njit(cache=True, inline="always")
def _row_owner(qx: float, p: int, cand: np.ndarray, kp: np.ndarray, gx: np.ndarray,
               gy2: np.ndarray, gw: np.ndarray, unit: bool) -> tuple[int, int]:
    """``_plain_owner`` for a point of a row in part p of a row of parts (``_plain_parts``):
    its candidates cand[p, :kp[p]], with x, squared y offset and 1 / w in gx, gy2, gw (the
    same values and arithmetic, so the same owner and ties; with unit weights the two
    multiplications by 1.0 change nothing and are left out)."""
    best = np.inf
    own = tie = -1
    for c in range(kp[p]):
        ddx = qx - gx[p, c]
        d2 = ddx * ddx + gy2[p, c]
        if not unit:
            d2 = d2 * gw[p, c] * gw[p, c]
        if d2 < best:
            best = d2
            own = c
            tie = -1
        elif d2 == best:
            tie = c
    return (cand[p, own] if own >= 0 else -1), (cand[p, tie] if tie >= 0 else -1)


@nb.njit(cache=True, inline="always")
def _guaranteed_owner(qx: float, q: int, cand: np.ndarray, kq: np.ndarray, gx: np.ndarray,
                      gy2: np.ndarray, gr: np.ndarray, gw: np.ndarray
                      ) -> tuple[int, int, bool]:
    """The guaranteed rule [4.3, 4.9] at a point of a pixel row in part q of a tile, among
    its candidates cand[q, :kq[q]] (x, squared y offset, r and 1 / w in gx, gy2, gr, gw):
    the agent of least upper distance (d + r_i) / w_i, the last one tied with it, and
    whether that distance is <= every other agent's lower one (d - r_j) / w_j."""
    own = tie = l1i = -1
    best = l1 = l2 = np.inf
    for c in range(kq[q]):
        ddx = qx - gx[q, c]
        d = math.sqrt(ddx * ddx + gy2[q, c])
        u = (d + gr[q, c]) * gw[q, c]
        lo = (d - gr[q, c]) * gw[q, c]
        if u < best:
            best = u
            own = c
            tie = -1
        elif u == best:
            tie = c
        if lo < l1:
            l2 = l1
            l1 = lo
            l1i = c
        elif lo < l2:
            l2 = lo
    ok = own >= 0 and best <= (l2 if l1i == own else l1)
    return (cand[q, own] if own >= 0 else -1), (cand[q, tie] if tie >= 0 else -1), ok


@nb.njit(cache=True)
def _plain_parts(cand: np.ndarray, k: int, px: np.ndarray, py: np.ndarray, inv_w: np.ndarray,
                 ix0: int, ix1: int, iy0: int, iy1: int, x0: float, y0: float, dx: float,
                 cand_p: np.ndarray, kp: np.ndarray, gx: np.ndarray, gw: np.ndarray) -> None:
    """Cull the candidates cand[:k] of a tile again for each PART-wide part of its pixel
    rows iy0..iy1 - 1 (columns ix0..ix1 - 1) by the plain rule (``_cull`` with r = 0): part
    p's into cand_p[p, :kp[p]], their x and 1 / w into gx[p], gw[p]. A culled agent owns no
    pixel centre of its part and ties with no owner there, so owners and ties are the
    tile's."""
    ya, yb = y0 + (iy0 + 0.5) * dx, y0 + (iy1 - 0.5) * dx
    for p in range(PARTS):
        bx0 = ix0 + p * PART
        kp[p] = 0
        if bx0 >= ix1:
            continue
        if k <= PART_CULL_MIN:  # too few to gain by culling: the tile's
            for c in range(k):
                i = cand[c]
                cand_p[p, c] = i
                gx[p, c] = px[i]
                gw[p, c] = inv_w[i]
            kp[p] = k
            continue
        # (``_cull`` written out with r = 0: calling it on a row of cand_p and gathering
        # after made the plain rule 1.04-1.07x slower at n = 100)
        bx1 = min(bx0 + PART, ix1)
        hi = np.inf
        for c in range(k):
            i = cand[c]
            _, dmax = _rect_dist(px[i], py[i], x0 + (bx0 + 0.5) * dx, x0 + (bx1 - 0.5) * dx,
                                 ya, yb)
            hi = min(hi, dmax * inv_w[i])
        m = 0
        for c in range(k):
            i = cand[c]
            dmin, _ = _rect_dist(px[i], py[i], x0 + (bx0 + 0.5) * dx, x0 + (bx1 - 0.5) * dx,
                                 ya, yb)
            if dmin * inv_w[i] <= hi:
                cand_p[p, m] = i
                gx[p, m] = px[i]
                gw[p, m] = inv_w[i]
                m += 1
        kp[p] = m


@nb.njit(cache=True)
def _rule_value(qx: float, qy: float, i: int, px: np.ndarray, py: np.ndarray,
                inv_w: np.ndarray, r: np.ndarray, guaranteed: bool) -> float:
    """Agent i's value at q by the rule an owner is chosen with: the upper distance
    (||q - p_i|| + r_i) / w_i, or the squared (MW-)Voronoi distance (the same arithmetic
    as the rules' loops, so equal values are exact ties)."""
    ddx = qx - px[i]
    ddy = qy - py[i]
    if guaranteed:
        return (math.sqrt(ddx * ddx + ddy * ddy) + r[i]) * inv_w[i]
    return (ddx * ddx + ddy * ddy) * inv_w[i] * inv_w[i]


@nb.njit(cache=True)
def _tied(qx: float, qy: float, own: int, cand: np.ndarray, k: int, px: np.ndarray,
          py: np.ndarray, inv_w: np.ndarray, r: np.ndarray, guaranteed: bool) -> np.ndarray:
    """The candidates cand[:k] exactly tied with the owner at q (own included), in order.
    Only called once a tie was seen, so the rules' loops stay lean."""
    best = _rule_value(qx, qy, own, px, py, inv_w, r, guaranteed)
    out = np.empty(k, np.int64)
    nt = 0
    for c in range(k):
        i = cand[c]
        if _rule_value(qx, qy, i, px, py, inv_w, r, guaranteed) == best:
            out[nt] = i
            nt += 1
    return out[:nt]


@nb.njit(cache=True, inline="always")
def _has(cand: np.ndarray, k: int, i: int) -> bool:
    for c in range(k):
        if cand[c] == i:
            return True
    return False


@nb.njit(cache=True, inline="always")
def _pixel_cost(qx: float, qy: float, iy: int, ix: int, cand: np.ndarray, k: int,
                px: np.ndarray, py: np.ndarray, inv_w: np.ndarray, coef: np.ndarray,
                mass: np.ndarray, cx: np.ndarray, cy: np.ndarray, inertia: np.ndarray
                ) -> float:
    """One pixel's coef_i int ||q - p_i||^2 phi, i its owner among cand[:k] by
    ``raster_assign``'s rule (r = 0; a tie splits the pixel equally between the tied)."""
    own, tie = _plain_owner(qx, qy, cand, k, px, py, inv_w)
    m = mass[iy, ix]
    ex, ey = cx[iy, ix] - px[own], cy[iy, ix] - py[own]
    e = coef[own] * (m * (ex * ex + ey * ey) + inertia[iy, ix])
    if tie >= 0:
        tied = _tied(qx, qy, own, cand, k, px, py, inv_w, inv_w, False)  # (no r: plain)
        nt = tied.shape[0]
        if nt == 2:
            ex, ey = cx[iy, ix] - px[tie], cy[iy, ix] - py[tie]
            e = 0.5 * (e + coef[tie] * (m * (ex * ex + ey * ey) + inertia[iy, ix]))
        else:  # several agents exactly equidistant from the pixel centre
            e = 0.0
            for c in range(nt):
                i = tied[c]
                ex, ey = cx[iy, ix] - px[i], cy[iy, ix] - py[i]
                e += coef[i] * (m * (ex * ex + ey * ey) + inertia[iy, ix])
            e /= nt
    return e


@nb.njit(cache=True)
def _deposit(a: np.ndarray, own: int, tie: int, iy: int, ix: int, qx: float, qy: float,
             cand: np.ndarray, k: int, px: np.ndarray, py: np.ndarray, inv_w: np.ndarray,
             r: np.ndarray, guaranteed: bool, focus: int, mass: np.ndarray, cx: np.ndarray,
             cy: np.ndarray, inertia: np.ndarray) -> None:
    """Add pixel (iy, ix) to its owner's moments; a centre exactly on a boundary
    (grid-aligned input, tie >= 0) is split equally between the agents tied there (found
    among cand[:k]), so relabelling agents relabels cells."""
    m = mass[iy, ix]
    if tie < 0:
        _add(a, own, m, cx[iy, ix], cy[iy, ix], inertia[iy, ix], px[own], py[own])
        return
    tied = _tied(qx, qy, own, cand, k, px, py, inv_w, r, guaranteed)
    nt = tied.shape[0]
    if nt > 2:
        share = 1.0 / nt
        for c in range(nt):
            i = tied[c]
            _add(a, i, share * m, cx[iy, ix], cy[iy, ix], share * inertia[iy, ix], px[i],
                 py[i])
    elif focus < 0 or focus == own or focus == tie:
        _add(a, own, 0.5 * m, cx[iy, ix], cy[iy, ix], 0.5 * inertia[iy, ix], px[own], py[own])
        _add(a, tie, 0.5 * m, cx[iy, ix], cy[iy, ix], 0.5 * inertia[iy, ix], px[tie], py[tie])
    else:
        _add(a, own, m, cx[iy, ix], cy[iy, ix], inertia[iy, ix], px[own], py[own])


@nb.njit(cache=True, parallel=True)
def raster_assign(px: np.ndarray, py: np.ndarray, inv_w: np.ndarray, r: np.ndarray,
                  clip2: np.ndarray, mass: np.ndarray, cx: np.ndarray, cy: np.ndarray,
                  inertia: np.ndarray, inside: np.ndarray, x0: float, y0: float, dx: float,
                  guaranteed: bool, focus: int, labels: np.ndarray, acc: np.ndarray,
                  neutral: np.ndarray, true_x: np.ndarray, true_y: np.ndarray, coef: np.ndarray,
                  h_neutral: np.ndarray, blocks: np.ndarray) -> None:
    """Assign every pixel centre to at most one agent and accumulate cell moments.

    Pixel q goes to i = argmin_i (|q - p_i| + r_i) / w_i when that upper distance is <= the
    lower distance (|q - p_j| - r_j) / w_j of every other agent j (the guaranteed
    (MW-)Voronoi condition [4.3, 4.9]; with r = 0 it is the (MW-)Voronoi rule [2.1, 3.3]) and
    |q - p_i|^2 <= clip2[i] (r-limited cells, docs/model.md A5); otherwise it is neutral. A centre
    exactly tied between agents is labelled with the lowest index and its mass split
    equally between them (so the moments do not depend on the agents' order).

    Arrays: px, py, inv_w, r, clip2 (N,); mass, cx, cy, inertia (ny, nx) float64 and inside
    (ny, nx) bool from the density's pixel moments. Outputs: labels (ny, nx) int32
    (agent, -1 neutral, -2 outside the free area); acc (N_CHUNKS, N, 4) gets per agent
    [mass, int x phi, int y phi, int |q - p_i|^2 phi]; neutral (N_CHUNKS,) the neutral mass.

    focus >= 0 computes only that agent's cell: tiles where it cannot own a point are
    skipped (their labels are left as -3) and only its moments are accumulated, so an
    agent with its own information vector pays for its own cell, not the whole field.

    h_neutral (N_CHUNKS,), when not empty, gets the cost H of the neutral pixels on the
    (MW-)Voronoi of the true positions (true_x, true_y) (N,) with coefficients coef (N,), each
    pixel as ``_pixel_cost``: a guaranteed owner is also the owner on those cells when
    every true position lies within r_i of p_i, so this completes H (``team_cells``). A part
    of a tile that is wholly neutral (``_part_neutral``) and has one true owner adds its
    moments from blocks (``block_moments`` with size PART) at once.
    """
    with_cost = h_neutral.shape[0] > 0
    ny, nx = labels.shape
    n = px.shape[0]
    ntx = (nx + TILE - 1) // TILE
    nty = (ny + TILE - 1) // TILE
    nsx = (ntx + SUPER - 1) // SUPER
    nsy = (nty + SUPER - 1) // SUPER
    ns = nsx * nsy
    zero = np.zeros(n)
    unit = bool(np.all(inv_w == 1.0))  # (x * 1.0 * 1.0 is x: the weights can be left out)
    # (the work stays in the parfor's body, which numba compiles with its arrays marked
    # noalias: in a function of its own the team pass with H was 15-20 % slower)
    for chunk in nb.prange(N_CHUNKS):
        every = np.arange(n)
        cand_s = np.empty(n, np.int64)
        cand_t = np.empty(n, np.int64)
        # the plain rule's candidates for each part of a row of parts, with their x,
        # squared y offset (from the row) and 1 / w side by side
        cand_p = np.empty((PARTS, n), np.int64)
        kp = np.zeros(PARTS, np.int64)
        gx = np.empty((PARTS, n))
        gy2 = np.empty((PARTS, n))
        gw = np.empty((PARTS, n))
        # the parts' lists, only for the guaranteed rule (at 10,000 agents they are
        # megabytes per chunk, which a fault-free call should not pay for)
        room = n if guaranteed else 1
        cand_q = np.empty((PARTS * PARTS, room), np.int64)
        # their x, y, r, 1 / w side by side, and squared y offsets from a pixel row
        qx_ = np.empty((PARTS * PARTS, room))
        qy_ = np.empty((PARTS * PARTS, room))
        qr_ = np.empty((PARTS * PARTS, room))
        qw_ = np.empty((PARTS * PARTS, room))
        qy2 = np.empty((PARTS * PARTS, room))
        cand_n = np.empty(room, np.int64)
        kq = np.zeros(PARTS * PARTS, np.int64)
        nq = np.zeros(PARTS * PARTS, np.bool_)  # the parts wholly neutral
        a = acc[chunk]
        neu = neutral[chunk]  # (summed here, in the same order)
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
                    # with r = 0 for every candidate the guaranteed rule is the plain one
                    # (same owner, same ties), and that is cheaper per pixel
                    g = False
                    if guaranteed:
                        for c in range(k):
                            g = g or r[cand_t[c]] > 0.0
                    if g:  # the dearer rule: cull again for each part of the tile
                        for q in range(PARTS * PARTS):
                            bx0 = ix0 + (q % PARTS) * PART
                            by0 = iy0 + (q // PARTS) * PART
                            kq[q] = 0
                            nq[q] = False
                            if bx0 >= ix1 or by0 >= iy1:
                                continue
                            bx1, by1 = min(bx0 + PART, ix1), min(by0 + PART, iy1)
                            xa, xb = x0 + (bx0 + 0.5) * dx, x0 + (bx1 - 0.5) * dx
                            ya, yb = y0 + (by0 + 0.5) * dx, y0 + (by1 - 0.5) * dx
                            kq[q] = _cull(cand_t, k, px, py, inv_w, r, xa, xb, ya, yb,
                                          cand_q[q])
                            for c in range(kq[q]):
                                i = cand_q[q, c]
                                qx_[q, c] = px[i]
                                qy_[q, c] = py[i]
                                qr_[q, c] = r[i]
                                qw_[q, c] = inv_w[i]
                            # (a part needs two candidates to be neutral)
                            nq[q] = kq[q] > 1 and _part_neutral(cand_q[q], kq[q], px, py, inv_w,
                                                                r, xa, xb, ya, yb)
                            if nq[q] and with_cost:  # H of the part, on the true cells
                                kt = _cull(cand_q[q], kq[q], true_x, true_y, inv_w, zero, xa,
                                           xb, ya, yb, cand_n)
                                if kt == 1:
                                    i = cand_n[0]
                                    h_neutral[chunk] += coef[i] * _moment_about(
                                        blocks, by0 // PART, bx0 // PART, true_x[i], true_y[i])
                                    continue
                                for iy in range(by0, by1):
                                    for ix in range(bx0, bx1):
                                        if inside[iy, ix]:
                                            h_neutral[chunk] += _pixel_cost(
                                                x0 + (ix + 0.5) * dx, y0 + (iy + 0.5) * dx,
                                                iy, ix, cand_n, kt, true_x, true_y, inv_w,
                                                coef, mass, cx, cy, inertia)
                    if not g:  # the plain rule, in a loop of its own to stay lean
                        cur = -1  # the agent whose moments are in s0..s3
                        s0 = s1 = s2 = s3 = cpx = cpy = 0.0
                        for iy in range(iy0, iy1):
                            qy = y0 + (iy + 0.5) * dx
                            if (iy - iy0) % PART == 0:  # a row of parts: cull for each
                                _plain_parts(cand_t, k, px, py, inv_w, ix0, ix1, iy,
                                             min(iy + PART, iy1), x0, y0, dx, cand_p, kp, gx,
                                             gw)
                            for p in range(PARTS):
                                # a lone candidate owns every free centre in its range
                                one = cand_p[p, 0] if kp[p] == 1 else -1
                                if one < 0:
                                    for c in range(kp[p]):
                                        ddy = qy - py[cand_p[p, c]]
                                        gy2[p, c] = ddy * ddy
                                for ix in range(ix0 + p * PART, min(ix0 + (p + 1) * PART, ix1)):
                                    if not inside[iy, ix]:
                                        labels[iy, ix] = -2
                                        continue
                                    qx = x0 + (ix + 0.5) * dx
                                    if one >= 0:
                                        own, tie = one, -1
                                    else:
                                        own, tie = _row_owner(qx, p, cand_p, kp, gx, gy2, gw, unit)
                                    ok = own >= 0
                                    if ok and clip2[own] < np.inf:
                                        ex = qx - px[own]
                                        ey = qy - py[own]
                                        ok = ex * ex + ey * ey <= clip2[own]
                                    if not ok:
                                        labels[iy, ix] = -1
                                        neu += mass[iy, ix]
                                        continue
                                    labels[iy, ix] = own
                                    if own != cur or tie >= 0:
                                        if cur >= 0:
                                            _store(a, cur, s0, s1, s2, s3)
                                            cur = -1
                                        if tie >= 0:
                                            _deposit(a, own, tie, iy, ix, qx, qy, cand_t, k, px,
                                                     py, inv_w, r, False, focus, mass, cx, cy,
                                                     inertia)
                                            continue
                                        cur = own
                                        s0, s1, s2, s3 = a[cur, 0], a[cur, 1], a[cur, 2], a[cur, 3]
                                        cpx, cpy = px[cur], py[cur]
                                    # _add's sums, held in registers while the owner stays
                                    m = mass[iy, ix]
                                    x, y = cx[iy, ix], cy[iy, ix]
                                    s0 += m
                                    s1 += m * x
                                    s2 += m * y
                                    ex = x - cpx
                                    ey = y - cpy
                                    s3 += m * (ex * ex + ey * ey) + inertia[iy, ix]
                        if cur >= 0:
                            _store(a, cur, s0, s1, s2, s3)
                        continue
                    cur = -1  # as in the plain rule's loop
                    s0 = s1 = s2 = s3 = cpx = cpy = 0.0
                    for iy in range(iy0, iy1):
                        qy = y0 + (iy + 0.5) * dx
                        for q in range((iy - iy0) // PART * PARTS,
                                       (iy - iy0) // PART * PARTS + PARTS):
                            bx0 = ix0 + (q % PARTS) * PART
                            bx1 = min(bx0 + PART, ix1)
                            if not nq[q]:
                                for c in range(kq[q]):
                                    ddy = qy - qy_[q, c]
                                    qy2[q, c] = ddy * ddy
                            for ix in range(bx0, bx1):
                                if not inside[iy, ix]:
                                    labels[iy, ix] = -2
                                    continue
                                if nq[q]:  # (its H, if wanted, is added above)
                                    labels[iy, ix] = -1
                                    neu += mass[iy, ix]
                                    continue
                                qx = x0 + (ix + 0.5) * dx
                                own, tie, ok = _guaranteed_owner(qx, q, cand_q, kq, qx_, qy2,
                                                                 qr_, qw_)
                                if ok and clip2[own] < np.inf:
                                    ex = qx - px[own]
                                    ey = qy - py[own]
                                    ok = ex * ex + ey * ey <= clip2[own]
                                if not ok:
                                    labels[iy, ix] = -1
                                    neu += mass[iy, ix]
                                    if with_cost:
                                        # this part's candidates (fewer than the tile's),
                                        # copied: a row view would cost a reference count
                                        for c in range(kq[q]):
                                            cand_n[c] = cand_q[q, c]
                                        h_neutral[chunk] += _pixel_cost(
                                            qx, qy, iy, ix, cand_n, kq[q], true_x, true_y,
                                            inv_w, coef, mass, cx, cy, inertia)
                                    continue
                                labels[iy, ix] = own
                                # (the plain loop's sums, written out again: an inline
                                # helper returning them made both loops 1.4-1.9x slower)
                                if own != cur or tie >= 0:
                                    if cur >= 0:
                                        _store(a, cur, s0, s1, s2, s3)
                                        cur = -1
                                    if tie >= 0:
                                        _deposit(a, own, tie, iy, ix, qx, qy, cand_t, k, px,
                                                 py, inv_w, r, True, focus, mass, cx, cy,
                                                 inertia)
                                        continue
                                    cur = own
                                    s0, s1, s2, s3 = a[cur, 0], a[cur, 1], a[cur, 2], a[cur, 3]
                                    cpx, cpy = px[cur], py[cur]
                                m = mass[iy, ix]
                                x, y = cx[iy, ix], cy[iy, ix]
                                s0 += m
                                s1 += m * x
                                s2 += m * y
                                ex = x - cpx
                                ey = y - cpy
                                s3 += m * (ex * ex + ey * ey) + inertia[iy, ix]
                    if cur >= 0:
                        _store(a, cur, s0, s1, s2, s3)

        neutral[chunk] = neu


@nb.njit(cache=True)
def block_moments(mass: np.ndarray, cx: np.ndarray, cy: np.ndarray, inertia: np.ndarray,
                  inside: np.ndarray, size: int, out: np.ndarray) -> None:
    """The density moments of each size x size pixel block over its free pixels.

    out (ceil(ny / size), ceil(nx / size), 4): [mass, centroid x, centroid y,
    int ||q - centroid||^2 phi]; the second moment is about the block's own centroid
    (parallel-axis sums, no cancellation).
    """
    ny, nx = mass.shape
    for by in range(out.shape[0]):
        for bx in range(out.shape[1]):
            m = sx = sy = 0.0
            for iy in range(by * size, min((by + 1) * size, ny)):
                for ix in range(bx * size, min((bx + 1) * size, nx)):
                    if inside[iy, ix]:
                        m += mass[iy, ix]
                        sx += mass[iy, ix] * cx[iy, ix]
                        sy += mass[iy, ix] * cy[iy, ix]
            gx, gy = (sx / m, sy / m) if m > 0 else (0.0, 0.0)
            s = 0.0
            for iy in range(by * size, min((by + 1) * size, ny)):
                for ix in range(bx * size, min((bx + 1) * size, nx)):
                    if inside[iy, ix]:
                        ex, ey = cx[iy, ix] - gx, cy[iy, ix] - gy
                        s += mass[iy, ix] * (ex * ex + ey * ey) + inertia[iy, ix]
            out[by, bx, 0], out[by, bx, 1], out[by, bx, 2], out[by, bx, 3] = m, gx, gy, s


@nb.njit(cache=True, inline="always")
def _moment_about(mom: np.ndarray, by: int, bx: int, px: float, py: float) -> float:
    """int ||q - p||^2 phi over a block of ``block_moments`` (parallel axis)."""
    ex, ey = mom[by, bx, 1] - px, mom[by, bx, 2] - py
    return mom[by, bx, 3] + mom[by, bx, 0] * (ex * ex + ey * ey)


@nb.njit(cache=True, parallel=True)
def raster_cost(px: np.ndarray, py: np.ndarray, inv_w: np.ndarray, coef: np.ndarray,
                mass: np.ndarray, cx: np.ndarray, cy: np.ndarray, inertia: np.ndarray,
                inside: np.ndarray, tiles: np.ndarray, blocks: np.ndarray, x0: float,
                y0: float, dx: float, out: np.ndarray) -> None:
    """H = sum_i coef_i int_{V_i} ||q - p_i||^2 phi on the (MW-)Voronoi raster [2.2, 3.1].

    The pixels go to agents by ``raster_assign``'s rule with r = 0 (a tie splits the pixel
    equally between the tied), but only the cost is summed: a tile, then a BLOCK x BLOCK
    block, that ``_cull`` leaves to one agent adds its moments at once (``block_moments``:
    tiles (nty, ntx, 4), blocks (nby, nbx, 4)), so only the blocks a boundary crosses are
    visited pixel by pixel. Other arrays as in ``raster_assign``; out (N_CHUNKS,) gets each chunk's
    partial sum.
    """
    ny, nx = mass.shape
    n = px.shape[0]
    ntx = (nx + TILE - 1) // TILE
    nty = (ny + TILE - 1) // TILE
    nsx = (ntx + SUPER - 1) // SUPER
    nsy = (nty + SUPER - 1) // SUPER
    ns = nsx * nsy
    per = TILE // BLOCK
    zero = np.zeros(n)
    for chunk in nb.prange(N_CHUNKS):
        every = np.arange(n)
        cand_s = np.empty(n, np.int64)
        cand_t = np.empty(n, np.int64)
        cand_b = np.empty(n, np.int64)
        h = 0.0
        for s in range(chunk * ns // N_CHUNKS, (chunk + 1) * ns // N_CHUNKS):
            sx, sy = s % nsx, s // nsx
            tx0, ty0 = sx * SUPER, sy * SUPER
            tx1, ty1 = min(tx0 + SUPER, ntx), min(ty0 + SUPER, nty)
            ks = _cull(every, n, px, py, inv_w, zero, x0 + (tx0 * TILE + 0.5) * dx,
                       x0 + (min(tx1 * TILE, nx) - 0.5) * dx, y0 + (ty0 * TILE + 0.5) * dx,
                       y0 + (min(ty1 * TILE, ny) - 0.5) * dx, cand_s)
            for ty in range(ty0, ty1):
                for tx in range(tx0, tx1):
                    if tiles[ty, tx, 0] <= 0.0:
                        continue
                    ix0, iy0 = tx * TILE, ty * TILE
                    k = _cull(cand_s, ks, px, py, inv_w, zero, x0 + (ix0 + 0.5) * dx,
                              x0 + (min(ix0 + TILE, nx) - 0.5) * dx, y0 + (iy0 + 0.5) * dx,
                              y0 + (min(iy0 + TILE, ny) - 0.5) * dx, cand_t)
                    if k == 1:
                        i = cand_t[0]
                        h += coef[i] * _moment_about(tiles, ty, tx, px[i], py[i])
                        continue
                    for by in range(ty * per, min((ty + 1) * per, blocks.shape[0])):
                        for bx in range(tx * per, min((tx + 1) * per, blocks.shape[1])):
                            if blocks[by, bx, 0] <= 0.0:
                                continue
                            jx0, jy0 = bx * BLOCK, by * BLOCK
                            jx1, jy1 = min(jx0 + BLOCK, nx), min(jy0 + BLOCK, ny)
                            kb = _cull(cand_t, k, px, py, inv_w, zero, x0 + (jx0 + 0.5) * dx,
                                       x0 + (jx1 - 0.5) * dx, y0 + (jy0 + 0.5) * dx,
                                       y0 + (jy1 - 0.5) * dx, cand_b)
                            if kb == 1:
                                i = cand_b[0]
                                h += coef[i] * _moment_about(blocks, by, bx, px[i], py[i])
                                continue
                            for iy in range(jy0, jy1):
                                qy = y0 + (iy + 0.5) * dx
                                for ix in range(jx0, jx1):
                                    if inside[iy, ix]:
                                        h += _pixel_cost(x0 + (ix + 0.5) * dx, qy, iy, ix,
                                                         cand_b, kb, px, py, inv_w, coef,
                                                         mass, cx, cy, inertia)
        out[chunk] = h


@nb.njit(cache=True, parallel=True)
def clip_cells(px: np.ndarray, py: np.ndarray, poly: np.ndarray, nbr_ptr: np.ndarray,
               nbr_idx: np.ndarray, out: np.ndarray, counts: np.ndarray) -> None:
    """Voronoi cell of each site as the field polygon cut by its neighbours' bisectors.

    V_i = Q  cap_{j in N(i)} {q : (q - (p_i + p_j)/2) . (p_j - p_i) <= 0} [2.1], exact for a
    convex Q when N(i) holds at least the Delaunay neighbours. poly (V, 2) CCW; neighbours of
    i are nbr_idx[nbr_ptr[i]:nbr_ptr[i+1]]. Writes each cell's CCW vertices into out (N, MAXV,
    2) and their number into counts (N,) (0 for an empty cell).
    """
    for i in nb.prange(px.shape[0]):
        _clip_cell(i, px, py, poly, nbr_ptr, nbr_idx, out, counts)


@nb.njit(cache=True, nogil=True)
def clip_cells_serial(px: np.ndarray, py: np.ndarray, poly: np.ndarray, nbr_ptr: np.ndarray,
                      nbr_idx: np.ndarray, out: np.ndarray, counts: np.ndarray) -> None:
    """``clip_cells`` in this thread."""
    for i in range(px.shape[0]):
        _clip_cell(i, px, py, poly, nbr_ptr, nbr_idx, out, counts)


@nb.njit(cache=True, inline="always")
def _clip_cell(i: int, px: np.ndarray, py: np.ndarray, poly: np.ndarray, nbr_ptr: np.ndarray,
               nbr_idx: np.ndarray, out: np.ndarray, counts: np.ndarray) -> None:
    maxv = out.shape[1]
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


# --- every view's own cell in one pass ------------------------------------------------------
#
# An agent with its own information vector D^i needs only its own cell [4.3, 4.9], and the
# views of a step differ from each other in few agents (their own exact position, the agents
# they hear with another delay). ``view_cells`` computes the focus agent's cell of many views
# in one call: one bucket index over the positions most views share (the base), each view's
# differing agents ("moved") scanned directly, and per tile only the agents that can own or
# contest a point there. Per tile and pixel it applies exactly the rule, candidate sets and
# summation order of ``raster_assign`` with ``focus``, so the result is the same to the bit.


@nb.njit(cache=True, nogil=True)
def _bucket(v: float, lo: float, size: float, count: int) -> int:
    k = int(math.floor((v - lo) / size))
    return min(max(k, 0), count - 1)


@nb.njit(cache=True, nogil=True)
def bucket_index(px: np.ndarray, py: np.ndarray, x0: float, y0: float, size: float, gnx: int,
                 gny: int) -> tuple[np.ndarray, np.ndarray]:
    """Agents by square bucket of side ``size`` (CSR ``ptr (gnx*gny + 1,)``, ``idx (N,)``)."""
    n = px.shape[0]
    cell = np.empty(n, np.int64)
    ptr = np.zeros(gnx * gny + 1, np.int64)
    for i in range(n):
        c = _bucket(py[i], y0, size, gny) * gnx + _bucket(px[i], x0, size, gnx)
        cell[i] = c
        ptr[c + 1] += 1
    for c in range(gnx * gny):
        ptr[c + 1] += ptr[c]
    fill = ptr[:-1].copy()
    idx = np.empty(n, np.int64)
    for i in range(n):
        idx[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return ptr, idx


@nb.njit(cache=True, nogil=True)
def gather_views(history: np.ndarray, sub_d: np.ndarray, rows: np.ndarray,
                 active: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> None:
    """The delayed views: vx[v, j], vy[v, j] = history[sub_d[rows[v], j], active[j]], where
    agent active[rows[v]] hears active agent j sub_d steps late; its own entry is its
    position now (history[0]). history (D, N, 2), sub_d (A, A), rows (V,), active (A,),
    vx and vy (V, A)."""
    for v in range(rows.shape[0]):
        d = sub_d[rows[v]]
        for j in range(active.shape[0]):
            vx[v, j] = history[d[j], active[j], 0]
            vy[v, j] = history[d[j], active[j], 1]
        vx[v, rows[v]] = history[0, active[rows[v]], 0]
        vy[v, rows[v]] = history[0, active[rows[v]], 1]


@nb.njit(cache=True, nogil=True)
def view_moves(sub_d: np.ndarray, rows: np.ndarray, base_d: np.ndarray, rep: np.ndarray,
               mv_ptr: np.ndarray) -> np.ndarray:
    """The delayed views' structure (``fill_views``): agent active[rows[v]] hears active
    agent j sub_d[rows[v], j] steps late (sub_d (A, A), rows (V,)). Writes base_d (A,) the
    delay most views hear j with (majority vote), rep (A,) a view that hears j so, not as
    its own agent (-1: none), mv_ptr (V + 1,); returns cols: view v's agents with another
    delay, and its own agent, in order (CSR)."""
    nv, n = rows.shape[0], sub_d.shape[0]
    count = np.zeros(n, np.int64)
    base_d[:] = 0
    for v in range(nv):
        d = sub_d[rows[v]]
        for j in range(n):
            if count[j] == 0:
                base_d[j] = d[j]
                count[j] = 1
            elif d[j] == base_d[j]:
                count[j] += 1
            else:
                count[j] -= 1
    rep[:] = -1
    mv_ptr[0] = 0
    for v in range(nv):
        d = sub_d[rows[v]]
        k = 0
        for j in range(n):
            if d[j] != base_d[j] or j == rows[v]:
                k += 1
            elif rep[j] < 0:
                rep[j] = v
        mv_ptr[v + 1] = mv_ptr[v] + k
    cols = np.empty(mv_ptr[nv], np.int64)
    for v in range(nv):
        d = sub_d[rows[v]]
        c = mv_ptr[v]
        for j in range(n):
            if d[j] != base_d[j] or j == rows[v]:
                cols[c] = j
                c += 1
    return cols


@nb.njit(cache=True, nogil=True)
def fill_views(history: np.ndarray, p: np.ndarray, radius: np.ndarray, sub_d: np.ndarray,
               rows: np.ndarray, active: np.ndarray, base_d: np.ndarray, rep: np.ndarray,
               mv_ptr: np.ndarray, cols: np.ndarray, base: np.ndarray, mv: np.ndarray,
               guaranteed: np.ndarray) -> None:
    """The delayed views of ``view_moves`` as ``view_base`` gives them, without the (V, A)
    arrays: base (A, 3) [x, y, r] as view rep[j] holds j (history[base_d[j]]), mv (M, 3) the
    entries cols of each view (history[sub_d], its own agent exact: p, r = 0) and
    guaranteed (V,) (the view holds an r > 0). history (D, N, 2), p (N, 2); radius (N, N):
    r_j^i (shape (0, 0): none), the same for every agent i that hears j with one delay (a
    function of the delay, or of j alone)."""
    with_r = radius.shape[0] > 0
    n = active.shape[0]
    n_pos = 0
    for j in range(n):
        a = active[j]
        base[j, 0] = history[base_d[j], a, 0]
        base[j, 1] = history[base_d[j], a, 1]
        base[j, 2] = radius[active[rows[rep[j]]], a] if with_r and rep[j] >= 0 else 0.0
        if base[j, 2] > 0.0:
            n_pos += 1
    for v in range(rows.shape[0]):
        i = active[rows[v]]
        d = sub_d[rows[v]]
        unmoved_pos = n_pos
        g = False
        for c in range(mv_ptr[v], mv_ptr[v + 1]):
            j = cols[c]
            if base[j, 2] > 0.0:
                unmoved_pos -= 1
            if j == rows[v]:
                mv[c, 0], mv[c, 1], mv[c, 2] = p[i, 0], p[i, 1], 0.0
            else:
                mv[c, 0] = history[d[j], active[j], 0]
                mv[c, 1] = history[d[j], active[j], 1]
                mv[c, 2] = radius[i, active[j]] if with_r else 0.0
            g = g or mv[c, 2] > 0.0
        guaranteed[v] = g or unmoved_pos > 0


@nb.njit(cache=True, nogil=True)
def view_base(vx: np.ndarray, vy: np.ndarray, vr: np.ndarray, present: np.ndarray,
              base: np.ndarray, mv_ptr: np.ndarray, guaranteed: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """The version of each agent most views hold (majority vote), and who differs from it.

    vx, vy, vr, present (V, N): each view's positions, radii and which agents it holds
    (present of shape (0, 0): all). Writes base (N, 3) [x, y, r], mv_ptr (V + 1,) and
    guaranteed (V,) (the view holds an agent with r > 0); returns (cols, mv): view v holds
    the agents cols[mv_ptr[v]:mv_ptr[v + 1]] with another position or radius than the
    base, at mv [x, y, r] (CSR, agents in order).
    """
    nv, n = vx.shape
    every = present.shape[0] == 0
    count = np.zeros(n, np.int64)
    if nv > 0:  # an agent no view holds keeps view 0's version
        base[:, 0], base[:, 1], base[:, 2] = vx[0], vy[0], vr[0]
    else:
        base[:] = 0.0
    for v in range(nv):  # views in order, agents inner: the rows are read contiguously
        for j in range(n):
            if not every and not present[v, j]:
                continue
            if count[j] == 0:
                base[j, 0], base[j, 1], base[j, 2] = vx[v, j], vy[v, j], vr[v, j]
                count[j] = 1
            elif vx[v, j] == base[j, 0] and vy[v, j] == base[j, 1] and vr[v, j] == base[j, 2]:
                count[j] += 1
            else:
                count[j] -= 1
    moved = np.zeros((nv, n), np.bool_)
    mv_ptr[0] = 0
    for v in range(nv):
        k = 0
        g = False
        for j in range(n):
            if every or present[v, j]:
                g = g or vr[v, j] > 0.0
                if not (vx[v, j] == base[j, 0] and vy[v, j] == base[j, 1]
                        and vr[v, j] == base[j, 2]):
                    moved[v, j] = True
                    k += 1
        mv_ptr[v + 1] = mv_ptr[v] + k
        guaranteed[v] = g
    cols = np.empty(mv_ptr[nv], np.int64)
    mv = np.empty((mv_ptr[nv], 3))
    for v in range(nv):
        c = mv_ptr[v]
        for j in range(n):
            if moved[v, j]:
                cols[c] = j
                mv[c, 0], mv[c, 1], mv[c, 2] = vx[v, j], vy[v, j], vr[v, j]
                c += 1
    return cols, mv


@nb.njit(cache=True, nogil=True)
def _ring(k: int, ix0: int, ix1: int, iy0: int, iy1: int, gnx: int, gny: int,
          buf: np.ndarray) -> int:
    """Buckets at Chebyshev distance k from the range [ix0, ix1] x [iy0, iy1] into buf;
    their number, or -1 when the ring lies wholly outside the grid (nothing left)."""
    a, b, c, d = ix0 - k, ix1 + k, iy0 - k, iy1 + k
    if a < 0 and b >= gnx and c < 0 and d >= gny:
        return -1
    m = 0
    for y in range(max(c, 0), min(d, gny - 1) + 1):
        if k == 0 or y == c or y == d:
            for x in range(max(a, 0), min(b, gnx - 1) + 1):
                buf[m] = y * gnx + x
                m += 1
        else:
            if a >= 0:
                buf[m] = y * gnx + a
                m += 1
            if b < gnx:
                buf[m] = y * gnx + b
                m += 1
    return m


@nb.njit(cache=True, nogil=True)
def _gap(k: int, size: float) -> float:
    """Lower bound on the distance from a rectangle to an agent in a bucket of ring k (the
    factor covers an agent rounded into a neighbouring bucket)."""
    return 0.0 if k == 0 else (k - 1) * size * (1.0 - 1e-9)


@nb.njit(cache=True, nogil=True)
def _min_upper(xa: float, xb: float, ya: float, yb: float, stop_below: float, exact: bool,
               base: np.ndarray, inv_w: np.ndarray, ptr: np.ndarray, idx: np.ndarray,
               x0: float, y0: float, size: float, gnx: int, gny: int, v: int,
               present: np.ndarray, mark: np.ndarray, mv_j: np.ndarray, mv: np.ndarray,
               m0: int, m1: int, iw_min: float, buf: np.ndarray, f: int, uf_lo: float,
               r_max: float) -> float:
    """hi = min over the view's agents of the largest upper distance over the rectangle
    (as ``_cull``), exact; or any value below ``stop_below`` as soon as one is found. Not
    ``exact``: only whether there is one (a value >= stop_below, not hi, when there is not).

    -inf when two agents other than f have lower distances below uf_lo (f's least upper
    distance over the rectangle; -inf: not asked) all over it: f then gets no point there
    (f is guaranteed none, and an owner tied with f is not guaranteed either, one of the
    two being another agent)."""
    reach = 0.5 * math.hypot(xb - xa, yb - ya) * iw_min  # no agent is nearer to all corners
    if not exact and reach >= stop_below and (reach - r_max * iw_min) >= uf_lo:
        return stop_below  # there is none
    best = np.inf
    nc = 0
    for c in range(m0, m1):
        j = mv_j[c]
        _, dmax = _rect_dist(mv[c, 0], mv[c, 1], xa, xb, ya, yb)
        u = (dmax + mv[c, 2]) * inv_w[j]
        if u < stop_below:
            return u
        if u < best:
            best = u
        if j != f and (dmax - mv[c, 2]) * inv_w[j] < uf_lo:
            nc += 1
            if nc == 2:
                return -np.inf
    every = present.shape[0] == 0
    bx0, bx1 = _bucket(xa, x0, size, gnx), _bucket(xb, x0, size, gnx)
    by0, by1 = _bucket(ya, y0, size, gny), _bucket(yb, y0, size, gny)
    k = 0
    # agents in ring k have upper distances >= gap * iw_min: none beats best (or stop_below)
    while not _gap(k, size) * iw_min > (best if exact else min(best, stop_below)):
        m = _ring(k, bx0, bx1, by0, by1, gnx, gny, buf)
        if m < 0:
            break
        for e in range(m):
            b = buf[e]
            for t in range(ptr[b], ptr[b + 1]):
                j = idx[t]
                if mark[j] >= 0 or not (every or present[v, j]):
                    continue
                _, dmax = _rect_dist(base[j, 0], base[j, 1], xa, xb, ya, yb)
                u = (dmax + base[j, 2]) * inv_w[j]
                if u < stop_below:
                    return u
                if u < best:
                    best = u
                if j != f and (dmax - base[j, 2]) * inv_w[j] < uf_lo:
                    nc += 1
                    if nc == 2:
                        return -np.inf
        k += 1
    return best


@nb.njit(cache=True, nogil=True)
def _collect(xa: float, xb: float, ya: float, yb: float, hi: float, reach: float,
             base: np.ndarray, inv_w: np.ndarray, ptr: np.ndarray, idx: np.ndarray,
             x0: float, y0: float, size: float, gnx: int, gny: int, v: int,
             present: np.ndarray, mark: np.ndarray, mv_j: np.ndarray, mv: np.ndarray,
             m0: int, m1: int, buf: np.ndarray, out_j: np.ndarray, out_lo: np.ndarray,
             out_x: np.ndarray, out_y: np.ndarray, out_r: np.ndarray) -> int:
    """The view's agents that can own or contest a point of the rectangle (``_cull``'s
    test against hi); ``reach`` bounds how far they can be (hi * max w + max r)."""
    k = 0
    for c in range(m0, m1):
        j = mv_j[c]
        dmin, _ = _rect_dist(mv[c, 0], mv[c, 1], xa, xb, ya, yb)
        lo = (dmin - mv[c, 2]) * inv_w[j]
        if lo <= hi:
            out_j[k], out_lo[k] = j, lo
            out_x[k], out_y[k], out_r[k] = mv[c, 0], mv[c, 1], mv[c, 2]
            k += 1
    every = present.shape[0] == 0
    bx0, bx1 = _bucket(xa, x0, size, gnx), _bucket(xb, x0, size, gnx)
    by0, by1 = _bucket(ya, y0, size, gny), _bucket(yb, y0, size, gny)
    ring = 0
    while not _gap(ring, size) > reach:
        m = _ring(ring, bx0, bx1, by0, by1, gnx, gny, buf)
        if m < 0:
            break
        for e in range(m):
            b = buf[e]
            for t in range(ptr[b], ptr[b + 1]):
                j = idx[t]
                if mark[j] >= 0 or not (every or present[v, j]):
                    continue
                dmin, _ = _rect_dist(base[j, 0], base[j, 1], xa, xb, ya, yb)
                lo = (dmin - base[j, 2]) * inv_w[j]
                if lo <= hi:
                    out_j[k], out_lo[k] = j, lo
                    out_x[k], out_y[k], out_r[k] = base[j, 0], base[j, 1], base[j, 2]
                    k += 1
        ring += 1
    return k


@nb.njit(cache=True, nogil=True)
def _coincident(v: int, base: np.ndarray, wk: np.ndarray, ptr: np.ndarray, idx: np.ndarray,
                x0: float, y0: float, size: float, gnx: int, gny: int, present: np.ndarray,
                mark: np.ndarray, mv_j: np.ndarray, mv: np.ndarray, m0: int, m1: int,
                dup_ptr: np.ndarray, dup_idx: np.ndarray) -> bool:
    """Whether two of the view's agents coincide (same position and weight, both r = 0):
    ``partition`` then shares their region, which this kernel leaves to it. dup_ptr /
    dup_idx: groups of base agents that coincide with each other."""
    every = present.shape[0] == 0
    for g in range(dup_ptr.shape[0] - 1):
        count = 0
        for t in range(dup_ptr[g], dup_ptr[g + 1]):
            j = dup_idx[t]
            if mark[j] < 0 and (every or present[v, j]):
                count += 1
        if count >= 2:
            return True
    for c in range(m0, m1):
        if mv[c, 2] != 0.0:
            continue
        i = mv_j[c]
        b = _bucket(mv[c, 1], y0, size, gny) * gnx + _bucket(mv[c, 0], x0, size, gnx)
        for t in range(ptr[b], ptr[b + 1]):
            j = idx[t]
            if (j != i and mark[j] < 0 and (every or present[v, j]) and base[j, 2] == 0.0
                    and base[j, 0] == mv[c, 0] and base[j, 1] == mv[c, 1] and wk[j] == wk[i]):
                return True
        for c2 in range(c + 1, m1):
            if (mv[c2, 2] == 0.0 and mv[c2, 0] == mv[c, 0] and mv[c2, 1] == mv[c, 1]
                    and wk[mv_j[c2]] == wk[i]):
                return True
    return False


@nb.njit(cache=True, nogil=True)
def _sort_by(keys: np.ndarray, order: np.ndarray, k: int) -> None:
    """order[:k] = 0..k-1 sorted by keys (insertion sort: the lists are short)."""
    for a in range(k):
        order[a] = a
    for a in range(1, k):
        o = order[a]
        key = keys[o]
        b = a - 1
        while b >= 0 and keys[order[b]] > key:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = o


@nb.njit(cache=True, nogil=True, inline="always")
def _note(x: float, y: float, r: float, iw: float, fx: float, fy: float, fiw: float, g: bool,
          out: np.ndarray, k: int, reach: float) -> tuple[int, float]:
    """``_near_focus``'s look at one agent [x, y, r, 1 / w]: a covering agent into
    out[k], and the reach."""
    d = math.hypot(x - fx, y - fy)
    if g and r > d:
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = x, y, r, iw
        k += 1
    if iw < fiw * (1.0 - 1e-6):
        reach = min(reach, (d + r) * iw / (fiw - iw))
    return k, reach


@nb.njit(cache=True, nogil=True)
def _near_focus(fx: float, fy: float, f: int, g: bool, base: np.ndarray, inv_w: np.ndarray,
                ptr: np.ndarray, idx: np.ndarray, x0: float, y0: float, size: float, gnx: int,
                gny: int, v: int, present: np.ndarray, mark: np.ndarray, mv_j: np.ndarray,
                mv: np.ndarray, m0: int, m1: int, r_max: float, buf: np.ndarray,
                out: np.ndarray) -> tuple[int, float]:
    """The view's agents near the focus agent f that bound its cell.

    Covering agents (guaranteed rule only), whose disc holds f's position (r_j > D,
    D = |p_j - p_f|): only they can contest f's whole cell; into out (N, 4) [x, y, r, 1 / w].
    Reach: f owns no point farther than min_j (D + r_j) / (w_j (1/w_f - 1/w_j)) over the
    heavier agents j (1/w_j < 1/w_f), since its upper distance must not exceed theirs
    (d_f / w_f <= (d_f + D + r_j) / w_j); inf when there is none (plain or guaranteed
    Voronoi). Returns (covering agents, reach with a margin over rounding).
    """
    fiw = inv_w[f]
    reach = np.inf
    k = 0
    for c in range(m0, m1):
        j = mv_j[c]
        if j != f:
            k, reach = _note(mv[c, 0], mv[c, 1], mv[c, 2], inv_w[j], fx, fy, fiw, g, out, k,
                             reach)
    every = present.shape[0] == 0
    bx, by = _bucket(fx, x0, size, gnx), _bucket(fy, y0, size, gny)
    # covering agents lie within r_max; a few buckets more find heavier agents (if any)
    scan = (r_max if g else 0.0) + (2.0 * size if fiw > inv_w.min() else 0.0)
    ring = 0
    while not _gap(ring, size) > scan:
        m = _ring(ring, bx, bx, by, by, gnx, gny, buf)
        if m < 0:
            break
        for e in range(m):
            b = buf[e]
            for t in range(ptr[b], ptr[b + 1]):
                j = idx[t]
                if j == f or mark[j] >= 0 or not (every or present[v, j]):
                    continue
                k, reach = _note(base[j, 0], base[j, 1], base[j, 2], inv_w[j], fx, fy, fiw, g,
                                 out, k, reach)
        ring += 1
    return k, reach * (1.0 + 1e-6) + 1e-9


@nb.njit(cache=True, nogil=True)
def _ruled_out(cov: np.ndarray, ncov: int, fx: float, fy: float, fr: float, fiw: float,
               x1: float, x2: float, margin: float) -> bool:
    """Whether one covering agent j leaves the focus agent nothing where its distance to
    the focus lies in [x1, x2]: there (triangle inequality, D = |p_j - p_f|)
    lower_j <= (x + D - r_j) / w_j < (x + r_f) / w_f = upper_f and
    upper_j >= (x - D + r_j) / w_j > upper_f, both linear in x, so their ends decide; the
    margin keeps rounding from deciding (``_focus_share`` then rules it out pixel by pixel)."""
    for c in range(ncov):
        d = math.hypot(cov[c, 0] - fx, cov[c, 1] - fy)
        r = cov[c, 2]
        iw = cov[c, 3]
        ok = True
        for x in (x1, x2):
            a = (x + fr) * fiw
            if not ((x + d - r) * iw < a - margin and (x - d + r) * iw > a + margin):
                ok = False
        if ok:
            return True
    return False


@nb.njit(cache=True, nogil=True)
def view_cells(base: np.ndarray, inv_w: np.ndarray, wk: np.ndarray, clip2: float,
               present: np.ndarray, mv_ptr: np.ndarray, mv_j: np.ndarray, mv: np.ndarray,
               focus: np.ndarray, guaranteed: np.ndarray, dup_ptr: np.ndarray,
               dup_idx: np.ndarray, size: float, r_max: float, margin: float,
               mass: np.ndarray, cx: np.ndarray, cy: np.ndarray, inertia: np.ndarray,
               inside: np.ndarray, x0: float, y0: float, dx: float, ptr: np.ndarray,
               idx: np.ndarray, gnx: int, gny: int, status: np.ndarray, acc: np.ndarray) -> None:
    """The focus agent's cell of each view, as ``raster_assign`` with ``focus``. In this
    thread.

    base (N, 3) [x, y, r]: the agents' positions and radii that views hold unless moved;
    moved agents of view v: mv_j[mv_ptr[v]:mv_ptr[v+1]] with [x, y, r] in mv; present (V, N)
    bool or (0, 0) for all; focus (V,) agent index; guaranteed (V,): the view has radii > 0;
    inv_w, wk (N,) the rule's 1 / w and w; clip2: the r-limited squared radius, inf for
    none; dup_ptr / dup_idx: coincident base agents; size, r_max: bucket side and the
    largest radius; margin: a distance well above rounding; mass ... inside (ny, nx): the
    pixel moments; ptr, idx, gnx, gny: ``bucket_index`` of the base positions. Writes
    status (V,): 0 nothing (a covering agent leaves the focus no point of the field), 1
    left to ``partition`` (two of the view's agents coincide: it shares their region), 2
    the pixels; and for those, acc (N_CHUNKS, V, 4): the focus agent's [mass, int x phi,
    int y phi, int |q - p|^2 phi] per chunk.
    """
    n = inv_w.shape[0]
    mark = np.full(n, -1, np.int64)
    buf = np.empty(gnx * gny, np.int64)
    iscr = np.empty((4, n), np.int64)
    fscr = np.empty((5, n))
    cov = np.empty((n, 4))
    for v in range(focus.shape[0]):
        _view(v, base, inv_w, wk, clip2, present, mv_ptr, mv_j, mv, focus[v], guaranteed[v],
              dup_ptr, dup_idx, size, r_max, margin, mass, cx, cy, inertia, inside, x0, y0,
              dx, ptr, idx, gnx, gny, mark, buf, iscr, fscr, cov, status, acc)


@nb.njit(cache=True, parallel=True, nogil=True)
def view_cells_parallel(base: np.ndarray, inv_w: np.ndarray, wk: np.ndarray, clip2: float,
                        present: np.ndarray, mv_ptr: np.ndarray, mv_j: np.ndarray,
                        mv: np.ndarray, focus: np.ndarray, guaranteed: np.ndarray,
                        dup_ptr: np.ndarray, dup_idx: np.ndarray, size: float, r_max: float,
                        margin: float, mass: np.ndarray, cx: np.ndarray, cy: np.ndarray,
                        inertia: np.ndarray, inside: np.ndarray, x0: float, y0: float,
                        dx: float, ptr: np.ndarray, idx: np.ndarray, gnx: int, gny: int,
                        status: np.ndarray, acc: np.ndarray) -> None:
    """``view_cells`` over the threads; each view in one thread, so the result does not
    depend on their number."""
    n = inv_w.shape[0]
    nv = focus.shape[0]
    slots = min(nv, 4 * N_CHUNKS)
    for slot in nb.prange(slots):
        mark = np.full(n, -1, np.int64)
        buf = np.empty(gnx * gny, np.int64)
        iscr = np.empty((4, n), np.int64)
        fscr = np.empty((5, n))
        cov = np.empty((n, 4))
        for v in range(slot, nv, slots):
            _view(v, base, inv_w, wk, clip2, present, mv_ptr, mv_j, mv, focus[v],
                  guaranteed[v], dup_ptr, dup_idx, size, r_max, margin, mass, cx, cy, inertia,
                  inside, x0, y0, dx, ptr, idx, gnx, gny, mark, buf, iscr, fscr, cov, status,
                  acc)


@nb.njit(cache=True, nogil=True)
def _view(v: int, base: np.ndarray, inv_w: np.ndarray, wk: np.ndarray, clip2: float,
          present: np.ndarray, mv_ptr: np.ndarray, mv_j: np.ndarray, mv: np.ndarray, f: int,
          g: bool, dup_ptr: np.ndarray, dup_idx: np.ndarray, size: float, r_max: float,
          margin: float, mass: np.ndarray, cx: np.ndarray, cy: np.ndarray,
          inertia: np.ndarray, inside: np.ndarray, x0: float, y0: float, dx: float,
          ptr: np.ndarray, idx: np.ndarray, gnx: int, gny: int, mark: np.ndarray,
          buf: np.ndarray, iscr: np.ndarray, fscr: np.ndarray, cov: np.ndarray,
          status: np.ndarray, acc: np.ndarray) -> None:
    """View v's focus cell f into status[v] and acc[:, v] (``view_cells``; mark: all -1,
    scratch).

    Coincident agents: left to ``partition``; a covering agent that rules the focus out
    over the whole field: nothing. Else per super-tile and tile: skipped beyond the focus
    agent's reach, where a covering agent rules it out, where another agent's upper
    distance is below its lower one or two others' lower distances are below its upper one
    (``_min_upper``); every free pixel is its own where no other candidate can contest it;
    else pixel by pixel (``_focus_share``), with the candidates of ``_cull`` in its order.
    """
    ny, nx = mass.shape
    ntx = (nx + TILE - 1) // TILE
    nty = (ny + TILE - 1) // TILE
    nsx = (ntx + SUPER - 1) // SUPER
    nsy = (nty + SUPER - 1) // SUPER
    ns = nsx * nsy
    iw_min = inv_w.min()
    reach_w = 1.0 / iw_min
    cj, cont, near, order = iscr[0], iscr[1], iscr[2], iscr[3]
    clo, cxs, cys, crs, ckey = fscr[0], fscr[1], fscr[2], fscr[3], fscr[4]
    m0, m1 = mv_ptr[v], mv_ptr[v + 1]
    for c in range(m0, m1):
        mark[mv_j[c]] = c
    c = mark[f]
    if c >= 0:
        fx, fy, fr = mv[c, 0], mv[c, 1], mv[c, 2]
    else:
        fx, fy, fr = base[f, 0], base[f, 1], base[f, 2]
    fiw = inv_w[f]
    status[v] = 1
    ncov = 0
    reach = 0.0
    if not _coincident(v, base, wk, ptr, idx, x0, y0, size, gnx, gny, present, mark, mv_j, mv,
                       m0, m1, dup_ptr, dup_idx):
        ncov, reach = _near_focus(fx, fy, f, g, base, inv_w, ptr, idx, x0, y0, size, gnx,
                                  gny, v, present, mark, mv_j, mv, m0, m1, r_max, buf, cov)
        dmin, dmax = _rect_dist(fx, fy, x0 + 0.5 * dx, x0 + (nx - 0.5) * dx, y0 + 0.5 * dx,
                                y0 + (ny - 0.5) * dx)
        ruled = ncov > 0 and _ruled_out(cov, ncov, fx, fy, fr, fiw, dmin, min(dmax, reach),
                                        margin)
        status[v] = 0 if ruled else 2
    if status[v] != 2:
        for c in range(m0, m1):
            mark[mv_j[c]] = -1
        return
    for chunk in range(N_CHUNKS):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for s in range(chunk * ns // N_CHUNKS, (chunk + 1) * ns // N_CHUNKS):
            sx, sy = s % nsx, s // nsx
            tx0, ty0 = sx * SUPER, sy * SUPER
            tx1, ty1 = min(tx0 + SUPER, ntx), min(ty0 + SUPER, nty)
            sxa = x0 + (tx0 * TILE + 0.5) * dx
            sxb = x0 + (min(tx1 * TILE, nx) - 0.5) * dx
            sya = y0 + (ty0 * TILE + 0.5) * dx
            syb = y0 + (min(ty1 * TILE, ny) - 0.5) * dx
            dmin, dmax = _rect_dist(fx, fy, sxa, sxb, sya, syb)
            lf = (dmin - fr) * fiw
            if dmin > reach or ncov and _ruled_out(cov, ncov, fx, fy, fr, fiw, dmin,
                                                   min(dmax, reach), margin):
                continue
            if _min_upper(sxa, sxb, sya, syb, lf, False, base, inv_w, ptr, idx, x0, y0,
                          size, gnx, gny, v, present, mark, mv_j, mv, m0, m1, iw_min, buf, f,
                          (dmin + fr) * fiw if g else -np.inf, r_max) < lf:
                continue  # the focus agent gets nothing here
            for ty in range(ty0, ty1):
                for tx in range(tx0, tx1):
                    ix0, iy0 = tx * TILE, ty * TILE
                    ix1, iy1 = min(ix0 + TILE, nx), min(iy0 + TILE, ny)
                    xa = x0 + (ix0 + 0.5) * dx
                    xb = x0 + (ix1 - 0.5) * dx
                    ya = y0 + (iy0 + 0.5) * dx
                    yb = y0 + (iy1 - 0.5) * dx
                    dmin, dmax = _rect_dist(fx, fy, xa, xb, ya, yb)
                    lf = (dmin - fr) * fiw
                    if dmin > reach or ncov and _ruled_out(cov, ncov, fx, fy, fr, fiw, dmin,
                                                           min(dmax, reach), margin):
                        continue
                    hi = _min_upper(xa, xb, ya, yb, lf, True, base, inv_w, ptr, idx, x0,
                                    y0, size, gnx, gny, v, present, mark, mv_j, mv,
                                    m0, m1, iw_min, buf, f, (dmin + fr) * fiw if g else -np.inf,
                                    r_max)
                    if hi < lf:
                        continue
                    k = _collect(xa, xb, ya, yb, hi, hi * reach_w + r_max, base,
                                 inv_w, ptr, idx, x0, y0, size, gnx, gny, v, present,
                                 mark, mv_j, mv, m0, m1, buf, cj, clo, cxs, cys, crs)
                    # the focus agent's largest distance here, and who can contest
                    # it somewhere in the tile (the others never matter to it)
                    if g:
                        umax = (dmax + fr) * fiw
                    else:
                        ex = max(abs(fx - xa), abs(fx - xb))
                        ey = max(abs(fy - ya), abs(fy - yb))
                        umax = (ex * ex + ey * ey) * fiw * fiw
                    kc = 0
                    for c in range(k):
                        j = cj[c]
                        if j == f:
                            continue
                        lo = clo[c]
                        if not g:
                            ex = max(xa - cxs[c], 0.0, cxs[c] - xb)
                            ey = max(ya - cys[c], 0.0, cys[c] - yb)
                            lo = (ex * ex + ey * ey) * inv_w[j] * inv_w[j]
                        if lo <= umax:
                            cont[kc] = c
                            ckey[kc] = lo
                            kc += 1
                    _sort_by(ckey, near, kc)  # nearest first: quick rejections
                    for c in range(kc):
                        near[c] = cont[near[c]]
                    sorted_ = False
                    for iy in range(iy0, iy1):
                        qy = y0 + (iy + 0.5) * dx
                        for ix in range(ix0, ix1):
                            if not inside[iy, ix]:
                                continue
                            qx = x0 + (ix + 0.5) * dx
                            share = _focus_share(qx, qy, fx, fy, fr, fiw, g, kc, cj,
                                                 cxs, cys, crs, inv_w, near, clip2)
                            if share < 0.0:  # an exact tie: the rule in full
                                if not sorted_:
                                    _sort_by(cj, order, k)
                                    sorted_ = True
                                share = _tied_share(qx, qy, f, g, k, cj, cxs, cys,
                                                    crs, inv_w, order, clip2)
                            if share > 0.0:
                                m = share * mass[iy, ix]
                                px_, py_ = cx[iy, ix], cy[iy, ix]
                                s0 += m
                                s1 += m * px_
                                s2 += m * py_
                                ex = px_ - fx
                                ey = py_ - fy
                                s3 += m * (ex * ex + ey * ey) + share * inertia[iy, ix]
        acc[chunk, v, 0] = s0
        acc[chunk, v, 1] = s1
        acc[chunk, v, 2] = s2
        acc[chunk, v, 3] = s3
    for c in range(m0, m1):
        mark[mv_j[c]] = -1


@nb.njit(cache=True, nogil=True)
def _focus_share(qx: float, qy: float, fx: float, fy: float, fr: float, fiw: float,
                 guaranteed: bool, kc: int, cj: np.ndarray, cxs: np.ndarray, cys: np.ndarray,
                 crs: np.ndarray, inv_w: np.ndarray, near: np.ndarray, clip2: float) -> float:
    """1 if ``raster_assign`` gives the focus agent the pixel centre (qx, qy) whole, 0 if
    nothing, -1 for an exact tie (then ``_tied_share`` decides); near[:kc]: the candidates
    that can contest it, as indices into cj, cxs, cys, crs.

    The focus owns q alone iff every other candidate j has a lower distance >= its upper
    distance a and an upper distance != a (then u_j > a: it is the unique argmin and the
    guarantee holds); a candidate with lower distance < a and upper != a rules it out.
    """
    ddx = qx - fx
    ddy = qy - fy
    if guaranteed:
        a = (math.sqrt(ddx * ddx + ddy * ddy) + fr) * fiw
    else:
        a = (ddx * ddx + ddy * ddy) * fiw * fiw
    for c in range(kc):
        o = near[c]
        j = cj[o]
        ex = qx - cxs[o]
        ey = qy - cys[o]
        if guaranteed:
            d = math.sqrt(ex * ex + ey * ey)
            if (d + crs[o]) * inv_w[j] == a:
                return -1.0
            if (d - crs[o]) * inv_w[j] < a:
                return 0.0
        else:
            d2 = (ex * ex + ey * ey) * inv_w[j] * inv_w[j]
            if d2 == a:
                return -1.0
            if d2 < a:
                return 0.0
    if clip2 < np.inf and not ddx * ddx + ddy * ddy <= clip2:
        return 0.0
    return 1.0


@nb.njit(cache=True, nogil=True)
def _tied_share(qx: float, qy: float, f: int, guaranteed: bool, k: int, cj: np.ndarray,
                cxs: np.ndarray, cys: np.ndarray, crs: np.ndarray, inv_w: np.ndarray,
                order: np.ndarray, clip2: float) -> float:
    """The focus agent's share of the pixel centre by ``raster_assign``'s rule itself over
    the candidates cj[order[:k]] (index order): equal shares to the agents tied at the
    centre."""
    own = -1
    tie = -1
    nt = 0
    ok = True
    best = np.inf
    if not guaranteed:
        for c in range(k):
            o = order[c]
            i = cj[o]
            ex = qx - cxs[o]
            ey = qy - cys[o]
            d2 = (ex * ex + ey * ey) * inv_w[i] * inv_w[i]
            if d2 < best:
                best = d2
                own = o
                tie = -1
                nt = 1
            elif d2 == best:
                tie = o
                nt += 1
    else:
        l1 = np.inf
        l2 = np.inf
        l1i = -1
        for c in range(k):
            o = order[c]
            i = cj[o]
            ex = qx - cxs[o]
            ey = qy - cys[o]
            d = math.sqrt(ex * ex + ey * ey)
            u = (d + crs[o]) * inv_w[i]
            lo = (d - crs[o]) * inv_w[i]
            if u < best:
                best = u
                own = o
                tie = -1
                nt = 1
            elif u == best:
                tie = o
                nt += 1
            if lo < l1:
                l2 = l1
                l1 = lo
                l1i = o
            elif lo < l2:
                l2 = lo
        ok = best <= (l2 if l1i == own else l1)
    if own >= 0 and ok and clip2 < np.inf:
        ex = qx - cxs[own]
        ey = qy - cys[own]
        ok = ex * ex + ey * ey <= clip2
    if own < 0 or not ok:
        return 0.0
    if nt > 2:  # several agents tied: is the focus agent one of them?
        for c in range(k):
            o = order[c]
            if cj[o] == f:
                ex = qx - cxs[o]
                ey = qy - cys[o]
                if guaranteed:
                    v = (math.sqrt(ex * ex + ey * ey) + crs[o]) * inv_w[f]
                else:
                    v = (ex * ex + ey * ey) * inv_w[f] * inv_w[f]
                return 1.0 / nt if v == best else 0.0
        return 0.0
    if tie >= 0:
        return 0.5 if cj[own] == f or cj[tie] == f else 0.0
    return 1.0 if cj[own] == f else 0.0
