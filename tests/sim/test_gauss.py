"""Exact Gaussian moments over polygons (sim._gauss) against quadrature and closed forms."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from scipy.special import erf, ndtr

from covcon.sim._gauss import gaussian_polygon_moments, polygon_moments_quadrature


def _pack(polys):
    """Concatenate polygons into ``(vertices, offsets)``."""
    polys = [np.asarray(p, dtype=float).reshape(-1, 2) for p in polys]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in polys])]).astype(np.int64)
    return np.concatenate(polys) if polys else np.zeros((0, 2)), offsets


def _moments(poly, mu, sigma):
    v, o = _pack([poly])
    m0, m1, m2 = gaussian_polygon_moments(v, o, np.asarray(mu, float), sigma)
    return m0[0], m1[0], m2[0]


def _quad(poly, mu, sigma, order=40):
    """Reference by quadrature, centred at the mean (f sees q - mu), scaled by the value of g
    at the polygon's closest vertex so far cells stay clear of underflow."""
    p = np.asarray(poly, float) - mu
    r2min = float(np.min(np.sum(p * p, axis=1)))
    v, o = _pack([p])
    q0, q1, q2 = polygon_moments_quadrature(
        v, o, lambda q: np.exp(-(np.sum(q * q, axis=1) - r2min) / (2 * sigma**2)), order=order)
    return q0[0], q1[0], q2[0], math.exp(-r2min / (2 * sigma**2))


def _assert_close(got, poly, mu, sigma, rtol, order=40):
    m0, m1, m2 = got
    q0, q1, q2, s = _quad(poly, mu, sigma, order)
    diam = np.ptp(np.asarray(poly, float), axis=0).max()
    assert m0 == pytest.approx(s * q0, rel=rtol)
    # m1 can vanish by symmetry: measure it against m0 x the cell's extent from the mean
    r = np.abs(np.asarray(poly, float) - mu).max()
    assert np.abs(m1 / s - q1).max() <= rtol * (np.abs(q1).max() + 1e-3 * q0 * min(diam, r))
    assert m2 == pytest.approx(s * q2, rel=rtol)


def _regular(n, radius, centre=(0.0, 0.0), phase=0.0):
    ang = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)], 1)


def _rect_exact(x0, x1, y0, y1):
    """Moments of exp(-|q|^2/2) (mean 0, sigma 1) over a rectangle, tail-stable."""
    def one(a, b):
        if a > 0:
            i0 = math.sqrt(2 * math.pi) * (ndtr(-a) - ndtr(-b))
        elif b < 0:
            i0 = math.sqrt(2 * math.pi) * (ndtr(b) - ndtr(a))
        else:
            i0 = math.sqrt(math.pi / 2) * (erf(b / math.sqrt(2)) - erf(a / math.sqrt(2)))
        ea, eb = math.exp(-a * a / 2), math.exp(-b * b / 2)
        return i0, ea - eb, a * ea - b * eb + i0
    (x0_, x1_, x2_), (y0_, y1_, y2_) = one(x0, x1), one(y0, y1)
    return x0_ * y0_, np.array([x1_ * y0_, x0_ * y1_]), x2_ * y0_ + x0_ * y2_


def _rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


# --- near the mean: closed forms against quadrature (1e-10) ----------------------------------

@pytest.mark.parametrize("mu, sigma", [((0.3, -0.2), 1.0), ((2.0, 1.5), 0.7), ((0.5, 0.5), 3.0)])
def test_unit_square_matches_quadrature(mu, sigma):
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    _assert_close(_moments(square, mu, sigma), square, np.array(mu), sigma, 1e-10)


def test_unit_square_matches_erf_product():
    mu, sigma = np.array([0.3, -0.2]), 0.8
    m0, m1, m2 = _moments([(0, 0), (1, 0), (1, 1), (0, 1)], mu, sigma)
    e0, e1, e2 = _rect_exact(*(np.array([0 - mu[0], 1 - mu[0], 0 - mu[1], 1 - mu[1]]) / sigma))
    assert m0 == pytest.approx(sigma**2 * e0, rel=1e-13)
    np.testing.assert_allclose(m1, sigma**3 * e1, rtol=1e-12)
    assert m2 == pytest.approx(sigma**4 * e2, rel=1e-13)


@pytest.mark.parametrize("poly", [
    [(0, 0), (2, 0.5), (0.3, 1.7)],                  # triangle, mean outside
    [(-1, -1), (1.5, -0.5), (-0.2, 2)],              # triangle around the mean
    _regular(6, 1.0, (0.4, -0.3)),                    # hexagon around the mean
    _regular(6, 0.05, (0.8, 0.2), 0.3),               # small hexagon: short-edge path
    _regular(6, 3.0, (1.0, 0.0), 0.1),                # big hexagon: Owen's T path
    [(-4, -4), (4, -4), (4, 4), (-4, 4)],             # mostly all of the mass
])
def test_polygons_near_the_mean_match_quadrature(poly):
    _assert_close(_moments(poly, (0.0, 0.0), 1.0), poly, np.zeros(2), 1.0, 1e-10, order=60)


@st.composite
def _convex(draw, spread=3.0):
    """A random convex polygon (counter-clockwise hull) near the mean, and sigma."""
    n = draw(st.integers(3, 10))
    centre = draw(st.tuples(*[st.floats(-spread, spread)] * 2))
    size = draw(st.floats(0.01, 2.0))
    seed = draw(st.integers(0, 2**32 - 1))
    pts = np.asarray(centre) + size * np.random.default_rng(seed).uniform(-1, 1, (n, 2))
    hull = ConvexHull(pts)
    sigma = draw(st.floats(0.5, 2.0))
    return pts[hull.vertices], sigma


@settings(max_examples=60, deadline=None)
@given(_convex())
def test_random_convex_polygons_match_quadrature(case):
    poly, sigma = case
    mu = np.array([0.1, -0.3])
    _assert_close(_moments(poly, mu, sigma), poly, mu, sigma, 1e-10, order=50)


def test_mean_inside_versus_outside():
    sq = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    inside = _moments(sq, (0.0, 0.0), 1.0)
    outside = _moments(sq + (1.5, 0.0), (0.0, 0.0), 1.0)
    a = math.sqrt(math.pi / 2) * erf(0.5 / math.sqrt(2)) * 2
    assert inside[0] == pytest.approx(a * a, rel=1e-14)
    np.testing.assert_allclose(inside[1], 0.0, atol=1e-15)  # symmetric cell
    assert outside[0] < inside[0] and outside[1][0] > 0 and abs(outside[1][1]) < 1e-15
    _assert_close(outside, sq + (1.5, 0.0), np.zeros(2), 1.0, 1e-10)


@pytest.mark.parametrize("mu, sigma, theta", [((0, 0), 1.0, 0.0), ((3.0, -2.0), 0.5, 0.4),
                                             ((0.1, 0.2), 7.0, 1.1)])
def test_whole_plane(mu, sigma, theta):
    big = 200.0 * sigma * np.array([(-1, -1), (1, -1), (1, 1), (-1, 1)]) @ _rot(theta).T + mu
    m0, m1, m2 = _moments(big, mu, sigma)
    assert m0 == pytest.approx(2 * math.pi * sigma**2, rel=1e-13)
    np.testing.assert_allclose(m1, 0.0, atol=1e-12 * sigma**3)
    assert m2 == pytest.approx(4 * math.pi * sigma**4, rel=1e-13)


def test_half_plane_and_quadrant():
    big = 1e3
    half = [(-big, 0), (big, 0), (big, big), (-big, big)]
    m0, m1, m2 = _moments(half, (0.0, 0.0), 1.0)  # the mean on an edge
    assert m0 == pytest.approx(math.pi, rel=1e-13)
    np.testing.assert_allclose(m1, [0.0, math.sqrt(2 * math.pi)], rtol=1e-13, atol=1e-13)
    assert m2 == pytest.approx(2 * math.pi, rel=1e-13)
    quad = [(0, 0), (big, 0), (big, big), (0, big)]  # the mean on a vertex
    assert _moments(quad, (0.0, 0.0), 1.0)[0] == pytest.approx(math.pi / 2, rel=1e-13)


@settings(max_examples=40, deadline=None)
@given(_convex(spread=12.0), st.integers(1, 8), st.floats(0.05, 0.95))
def test_additivity_under_splitting(case, k, t):
    poly, sigma = case
    n = len(poly)
    k = 1 + k % (n - 1)
    # split along the chord from a point on edge (0, 1) to vertex k (k >= 2), or across
    a = poly[0] + t * (poly[1] - poly[0])
    if k == 1:
        k = 2
    part1 = np.vstack([a, poly[1:k + 1]])
    part2 = np.vstack([poly[k:], poly[0], a])
    mu = np.array([0.2, -0.1])
    whole = _moments(poly, mu, sigma)
    v, o = _pack([part1, part2])
    p0, p1, p2 = gaussian_polygon_moments(v, o, mu, sigma)
    if whole[0] < 1e-280:  # (sub)normal underflow range: no relative accuracy to test
        assert abs(p0.sum() - whole[0]) <= 1e-290
        return
    assert p0.sum() == pytest.approx(whole[0], rel=1e-9)
    cen = whole[1] / whole[0]
    diam = np.ptp(poly, axis=0).max()
    assert np.abs(p1.sum(axis=0) / whole[0] - cen).max() <= 1e-7 * diam  # the spec's bound
    assert p2.sum() == pytest.approx(whole[2], rel=1e-9)


# --- far tail ---------------------------------------------------------------------------------

@pytest.mark.parametrize("dist", [8.0, 12.0, 20.0, 30.0, 37.0])
@pytest.mark.parametrize("width", [1.0, 0.05])
@pytest.mark.parametrize("theta", [0.0, 0.7, 2.5])
def test_far_rectangles_match_erf_products(dist, width, theta):
    x0, x1, y0, y1 = dist, dist + width, -0.3 * width, 0.7 * width
    e0, e1, e2 = _rect_exact(x0, x1, y0, y1)
    rect = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)]) @ _rot(theta).T
    m0, m1, m2 = _moments(rect, (0.0, 0.0), 1.0)
    assert m0 > 0 and m0 == pytest.approx(e0, rel=1e-11)  # spec: 1e-7
    centroid = _rot(theta) @ e1 / e0
    assert np.abs(m1 / m0 - centroid).max() <= 1e-8 * width  # spec: 1e-7 x diameter
    assert m2 == pytest.approx(e2, rel=1e-11)


@pytest.mark.parametrize("dist", [6.0, 15.0, 35.0])
def test_far_hexagon_with_sigma_and_offset_mean(dist):
    mu, sigma = np.array([10.0, -4.0]), 0.25
    hexa = _regular(6, 0.5 * sigma, tuple(mu + sigma * dist * np.array([0.6, 0.8])), 0.2)
    m0, m1, m2 = _moments(hexa, mu, sigma)
    q0, q1, q2, s = _quad(hexa, mu, sigma, order=80)
    assert m0 == pytest.approx(s * q0, rel=1e-10)
    assert np.abs(m1 / m0 - q1 / q0).max() <= 1e-9 * sigma
    assert m2 == pytest.approx(s * q2, rel=1e-10)


def test_long_far_edges_straddling_the_foot():
    # a thin long strip whose near edge crosses the foot of the perpendicular: split pieces
    strip = np.array([(-20.0, 9.0), (25.0, 9.0), (25.0, 9.5), (-20.0, 9.5)]) @ _rot(0.3).T
    m0, m1, m2 = _moments(strip, (0.0, 0.0), 1.0)
    e0, e1, e2 = _rect_exact(-20.0, 25.0, 9.0, 9.5)
    assert m0 == pytest.approx(e0, rel=1e-11)
    np.testing.assert_allclose(m1, _rot(0.3) @ e1, rtol=1e-10)
    assert m2 == pytest.approx(e2, rel=1e-11)


@pytest.mark.parametrize("dist", [5.0, 17.0, 34.0])
def test_tiny_far_cells_keep_their_centroid(dist):
    # edge exponents ~dist^2 / 2 carry ~eps dist^2 rounding each; m1 of a cell 1e-3 sigma
    # across amplifies that by 1/(dist L) unless the exponents are formed as differences
    tri = np.array([(0.0, 0.0), (8e-4, 1e-4), (3e-4, 6e-4)]) + dist * np.array([0.6, -0.8])
    m0, m1, m2 = _moments(tri, (0.0, 0.0), 1.0)
    q0, q1, q2, s = _quad(tri, np.zeros(2), 1.0, order=12)
    assert m0 == pytest.approx(s * q0, rel=1e-11)
    assert np.abs(m1 / m0 - q1 / q0).max() <= 1e-8 * 8e-4
    assert m2 == pytest.approx(s * q2, rel=1e-11)


def test_slivers_near_the_mean():
    # nearly collinear: the triangle fan from the mean cancels to 1e-6 of its terms
    for poly in ([(0.63, -0.46), (1.2037443586474446, -1.1239951294661272), (2.16, -2.22)],
                 [(-1.0, 0.3), (1.0, 0.3), (0.0, 0.3 + 1e-6)]):
        _assert_close(_moments(poly, (0.0, 0.0), 1.0), poly, np.zeros(2), 1.0, 1e-10)


def test_underflow_gives_exact_zeros():
    sq = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], float)
    v, o = _pack([sq + (38.7, 0.0), sq + (45.0, 3.0), sq + (1e6, 0.0)])
    m0, m1, m2 = gaussian_polygon_moments(v, o, np.zeros(2), 1.0)
    assert np.all(m0 == 0.0) and np.all(m1 == 0.0) and np.all(m2 == 0.0)


def test_tiny_cells_at_the_mean_keep_their_digits():
    # m1 and m2 cancel in the closed forms for cells ~1e-4 sigma next to the mean
    for centre in [(0.0, 0.0), (2e-4, -1e-4), (0.3, 0.0)]:
        hexa = _regular(6, 1e-4, centre, 0.1)
        _assert_close(_moments(hexa, (0.0, 0.0), 1.0), hexa, np.zeros(2), 1.0, 1e-10,
                      order=10)


# --- degenerate input -----------------------------------------------------------------------

def test_degenerate_polygons_are_finite_and_sensible():
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    ref = _moments(sq, (0.2, 0.3), 1.0)
    polys = [
        [(0, 0), (0, 0), (1, 0), (1, 0), (1, 1), (0, 1), (0, 1)],  # zero-length edges
        [(0, 0), (0.5, 0), (1, 0), (1, 0.25), (1, 1), (0, 1)],     # collinear vertices
        [(0, 0), (1, 0), (2, 0)],                                   # zero area
        [(0, 0), (1, 1)],                                           # two vertices
        [(0.5, 0.5)],                                               # one vertex
        [],                                                         # empty
        [(0.2, 0.3), (1, 0), (1, 1)],                               # mean on a vertex
        [(0, 0.3), (1, 0.3), (1, 1), (0, 1)],                       # mean on an edge
    ]
    v, o = _pack(polys)
    m0, m1, m2 = gaussian_polygon_moments(v, o, np.array([0.2, 0.3]), 1.0)
    assert np.all(np.isfinite(m0)) and np.all(np.isfinite(m1)) and np.all(np.isfinite(m2))
    for i in (0, 1):
        assert m0[i] == pytest.approx(ref[0], rel=1e-13)
        np.testing.assert_allclose(m1[i], ref[1], rtol=1e-12)
        assert m2[i] == pytest.approx(ref[2], rel=1e-13)
    for i in (2, 3, 4, 5):
        assert abs(m0[i]) <= 1e-15 and np.abs(m1[i]).max() <= 1e-15 and abs(m2[i]) <= 1e-15
    for i in (6, 7):
        _assert_close((m0[i], m1[i], m2[i]), polys[i], np.array([0.2, 0.3]), 1.0, 1e-10)


def test_mean_exactly_on_an_edge():
    tri = [(-1.0, 0.0), (1.0, 0.0), (0.0, 1.5)]
    _assert_close(_moments(tri, (0.0, 0.0), 1.0), tri, np.zeros(2), 1.0, 1e-10)
    long = [(-3.0, 0.0), (5.0, 0.0), (0.0, 4.0)]  # long edge through the mean: Owen's T path
    _assert_close(_moments(long, (0.0, 0.0), 1.0), long, np.zeros(2), 1.0, 1e-10, order=60)


@pytest.mark.parametrize("centre", [(0.2, 0.1), (2.5, -1.0), (9.0, 4.0)])
def test_nonconvex_star(centre):
    ang = np.pi * np.arange(10) / 5
    rad = np.where(np.arange(10) % 2 == 0, 1.0, 0.4)
    star = np.stack([centre[0] + rad * np.cos(ang), centre[1] + rad * np.sin(ang)], 1)
    _assert_close(_moments(star, (0.0, 0.0), 1.0), star, np.zeros(2), 1.0, 1e-10, order=60)


def test_astronomically_long_edges():
    strip = np.array([(-1e200, 5.0), (1e200, 5.0), (1e200, 6.0), (-1e200, 6.0)])
    m0, m1, m2 = _moments(strip, (0.0, 0.0), 1.0)
    e0, e1, e2 = _rect_exact(-1e300, 1e300, 5.0, 6.0)
    assert m0 == pytest.approx(e0, rel=1e-13)
    np.testing.assert_allclose(m1, e1, rtol=1e-12, atol=1e-20)
    assert m2 == pytest.approx(e2, rel=1e-12)


def test_clockwise_negates():
    hexa = _regular(6, 0.8, (0.5, 0.2))
    ccw = _moments(hexa, (0.0, 0.0), 1.0)
    cw = _moments(hexa[::-1], (0.0, 0.0), 1.0)
    assert cw[0] == pytest.approx(-ccw[0], rel=1e-13)
    np.testing.assert_allclose(cw[1], -ccw[1], rtol=1e-12)


def test_extreme_scales_never_give_nan():
    sq = np.array([(-3.0, 0.0), (3.0, 0.0), (3.0, 3.0), (-3.0, 3.0)])
    v, o = _pack([sq, sq + 1.0, sq * 1e200, sq * 1e200 + 1e250])
    for sigma in (1e-320, 1e-200, 1e-5, 1.0, 1e70):
        with np.errstate(invalid="raise", divide="raise"):
            out = gaussian_polygon_moments(v, o, np.zeros(2), sigma)
        for m in out:
            assert np.all(np.isfinite(m))
    m0, m1, m2 = gaussian_polygon_moments(v[8:12], np.array([0, 4]), np.zeros(2), 1.0)
    assert m0[0] == pytest.approx(math.pi, rel=1e-13)  # the mean on the edge of a half plane


# --- batching ----------------------------------------------------------------------------------

def test_batch_equals_one_at_a_time():
    rng = np.random.default_rng(7)
    polys = []
    for i in range(2000):  # > one block of edges
        kind = i % 5
        if kind == 0:
            polys.append(_regular(6, rng.uniform(0.01, 0.3), rng.uniform(-3, 3, 2)))
        elif kind == 1:
            polys.append(_regular(5, rng.uniform(0.5, 3), rng.uniform(-2, 2, 2)))
        elif kind == 2:
            polys.append(_regular(6, rng.uniform(0.1, 1), rng.uniform(5, 30) * np.ones(2)))
        elif kind == 3:
            polys.append(np.array([(0, 0), (0, 0), (1, 0)]) * rng.uniform(0.1, 2))
        else:
            polys.append(_regular(4, 1e-4, rng.uniform(-1e-4, 1e-4, 2)))
    v, o = _pack(polys)
    mu = np.array([0.0, 0.0])
    m0, m1, m2 = gaussian_polygon_moments(v, o, mu, 1.0)
    for i in range(0, len(polys), 7):
        s0, s1, s2 = _moments(polys[i], mu, 1.0)
        # same closed forms, but summed in other blocks: equal to rounding
        extent = np.abs(polys[i]).max()
        assert m0[i] == pytest.approx(s0, rel=1e-13, abs=1e-300)
        np.testing.assert_allclose(m1[i], s1, rtol=1e-13, atol=1e-13 * abs(s0) * extent)
        assert m2[i] == pytest.approx(s2, rel=1e-13, abs=1e-300)


def test_offsets_may_skip_leading_and_trailing_vertices():
    hexa = _regular(6, 0.7, (0.3, 0.1))
    v = np.vstack([np.full((3, 2), 99.0), hexa, np.full((2, 2), -99.0)])
    got = gaussian_polygon_moments(v, np.array([3, 9]), np.zeros(2), 1.0)
    ref = _moments(hexa, (0.0, 0.0), 1.0)
    assert got[0][0] == pytest.approx(ref[0], rel=1e-15)


def test_invalid_input_raises():
    v, o = _pack([[(0, 0), (1, 0), (0, 1)]])
    with pytest.raises(ValueError):
        gaussian_polygon_moments(v, o, np.zeros(2), 0.0)
    with pytest.raises(ValueError):
        gaussian_polygon_moments(v, o, np.zeros(3), 1.0)
    with pytest.raises(ValueError):
        gaussian_polygon_moments(v, np.array([0, 4]), np.zeros(2), 1.0)
    with pytest.raises(ValueError):
        gaussian_polygon_moments(v[:, :1], o, np.zeros(2), 1.0)
    with pytest.raises(ValueError):
        gaussian_polygon_moments(np.full((3, 2), np.nan), o, np.zeros(2), 1.0)


# --- the quadrature reference itself ---------------------------------------------------------

def test_quadrature_is_exact_for_polynomials_on_nonconvex_polygons():
    # L-shape, area 3, listed from (2, 1) so that the fan has a negative triangle
    ell = [(2, 1), (1, 1), (1, 2), (0, 2), (0, 0), (2, 0)]
    v, o = _pack([ell, [(0, 0), (1, 0), (1, 1), (0, 1)]])
    q0, q1, q2 = polygon_moments_quadrature(v, o, lambda q: np.ones(len(q)), order=3)
    np.testing.assert_allclose(q0, [3.0, 1.0], rtol=1e-14)
    # the 2x2 square minus the unit square [1, 2]^2
    np.testing.assert_allclose(q1, [[4 - 1.5, 4 - 1.5], [0.5, 0.5]], rtol=1e-14)
    np.testing.assert_allclose(q2, [32 / 3 - 14 / 3, 2 / 3], rtol=1e-14)
