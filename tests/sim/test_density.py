import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcon.sim import Field, GaussianMixture, GridDensity, RasterGrid, Uniform


def _brute_pixel(density, grid, iy, ix, k=84):
    """Midpoint-rule moments of one pixel (k x k sub-samples; with 7 pixels a side, 84 lines
    the sub-samples up with grid cells of 1/3 and 1/4, so piecewise-constant is exact)."""
    xs = grid.x0 + (ix + (np.arange(k) + 0.5) / k) * grid.dx
    ys = grid.y0 + (iy + (np.arange(k) + 0.5) / k) * grid.dx
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X.ravel(), Y.ravel()], 1)
    v = density(pts) * (grid.dx / k) ** 2
    m = v.sum()
    c = (pts * v[:, None]).sum(0) / m
    inertia = (np.sum((pts - c) ** 2, axis=1) * v).sum()
    return m, c, inertia


def test_gaussian_source_normalisation_is_the_1d_factor():
    g = GaussianMixture([(0.0, 0.0)], sigma=0.5)
    assert g(np.array([[0.0, 0.0]]))[0] == pytest.approx(1 / (0.5 * math.sqrt(2 * math.pi)))
    p = GaussianMixture([(0.0, 0.0)], sigma=0.5, normalisation="pdf")
    assert p(np.array([[0.0, 0.0]]))[0] == pytest.approx(1 / (2 * math.pi * 0.25))


def test_gaussian_integrates_exactly_over_the_field():
    f = Field.rectangle(-20, -20, 20, 20)
    g = GaussianMixture([(0, 0), (3, 1)], sigmas=[1.0, 2.0], weights=[1.0, 0.5],
                        normalisation="pdf")
    assert g.integrate(f) == pytest.approx(1.5, rel=1e-12)
    # half plane cut: a peak on the boundary loses exactly half its mass
    half = Field.rectangle(0, -20, 20, 20)
    assert GaussianMixture([(0, 0)], sigma=1, normalisation="pdf").integrate(half) == \
        pytest.approx(0.5, rel=1e-12)


def test_integrate_subtracts_obstacles():
    f = Field.rectangle(0, 0, 10, 10, obstacles=[[(4, 4), (6, 4), (6, 6), (4, 6)]])
    assert Uniform().integrate(f) == pytest.approx(96.0)
    g = GaussianMixture([(5, 5)], sigma=0.2, normalisation="pdf")
    # the peak sits inside the obstacle: only its tail beyond 5 sigma is left
    assert g.integrate(f) == pytest.approx(1 - math.erf(5 / math.sqrt(2)) ** 2, rel=1e-6)


@pytest.mark.parametrize("density", [
    Uniform(2.0),
    GaussianMixture([(0.3, 0.4), (0.9, 0.1)], sigma=0.15),
    GridDensity(np.arange(1.0, 13.0).reshape(3, 4), (0.0, 0.0, 1.0, 1.0)),
])
def test_pixel_moments_match_subsampling(density):
    f = Field.rectangle(0, 0, 1, 1)
    grid = RasterGrid.for_field(f, 7)  # 7 pixels do not line up with the 3 x 4 grid cells
    pm = density.pixel_moments(f, grid)
    for iy, ix in [(0, 0), (3, 2), (6, 6), (2, 5)]:
        m, c, inertia = _brute_pixel(density, grid, iy, ix)
        assert pm.mass[iy, ix] == pytest.approx(m, rel=1e-3)
        assert pm.cx[iy, ix] == pytest.approx(c[0], abs=2e-3 * grid.dx)
        assert pm.cy[iy, ix] == pytest.approx(c[1], abs=2e-3 * grid.dx)
        assert pm.inertia[iy, ix] == pytest.approx(inertia, rel=5e-3)
    assert pm.mass.sum() == pytest.approx(density.integrate(f), rel=1e-12)


def test_pixel_moments_clip_to_a_non_rectangular_field():
    tri = Field(polygon=[(0, 0), (1, 0), (0, 1)])
    pm = Uniform().pixel_moments(tri, RasterGrid.for_field(tri, 64))
    assert pm.mass.sum() == pytest.approx(0.5, rel=1e-9)
    assert not pm.inside[-1, -1] and pm.inside[0, 0]


def test_far_tail_pixels_keep_their_digits():
    f = Field.rectangle(0, 0, 100, 100)
    g = GaussianMixture([(0.0, 0.0)], sigma=1.0)
    pm = g.pixel_moments(f, RasterGrid.for_field(f, 10))
    # pixel [10, 20] x [0, 10]: exact value from erfc, not 0 or noise
    from scipy.special import erfc
    ex = math.sqrt(math.pi / 2) * (erfc(10 / math.sqrt(2)) - erfc(20 / math.sqrt(2)))
    ey = math.sqrt(math.pi / 2) * math.erf(10 / math.sqrt(2))
    assert pm.mass[0, 1] == pytest.approx(ex * ey / math.sqrt(2 * math.pi), rel=1e-10)
    assert np.all(np.isfinite(pm.cx)) and np.all(pm.mass >= 0)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=2, max_size=2),
       st.floats(0.02, 0.5))
def test_grid_density_matches_its_values(point, scale):
    vals = np.array([[1.0, 2.0], [3.0, 4.0]]) * scale
    d = GridDensity(vals, (0, 0, 1, 1))
    x, y = point
    expect = vals[min(int(y * 2), 1), min(int(x * 2), 1)]
    assert d(np.array([[x, y]]))[0] == pytest.approx(expect)
    assert d(np.array([[1.5, 0.5]]))[0] == 0.0
    assert d.integrate(Field.rectangle(0, 0, 1, 1)) == pytest.approx(vals.sum() / 4)


@pytest.mark.parametrize(("make", "message"), [
    (lambda: Uniform(0.0), "> 0"),
    (lambda: GaussianMixture([(0, 0)], sigma=0.0), "sigma"),
    (lambda: GaussianMixture([(0, 0)], sigma=float("nan")), "sigma"),
    (lambda: GaussianMixture([(0, 0)]), "exactly one"),
    (lambda: GaussianMixture([(0, np.inf)], sigma=1), "NaN"),
    (lambda: GaussianMixture([(0, 0)], sigma=1, weights=[-1]), "weights"),
    (lambda: GaussianMixture([(0, 0)], sigma=1, normalisation="x"), "normalisation"),
    (lambda: GridDensity(np.array([[1.0, -1.0]]), (0, 0, 1, 1)), ">= 0"),
    (lambda: GridDensity(np.array([[1.0, np.nan]]), (0, 0, 1, 1)), "NaN"),
    (lambda: GridDensity(np.ones((2, 2)), (0, 0, 0, 1)), "bounds"),
])
def test_bad_densities_raise(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_grid_density_copies_its_input():
    vals = np.ones((2, 2))
    d = GridDensity(vals, (0, 0, 1, 1))
    vals[0, 0] = 5
    assert d.values[0, 0] == 1
    with pytest.raises(ValueError):
        d.values[0, 0] = 3
