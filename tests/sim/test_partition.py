"""Partition engine: properties (Hypothesis), brute-force and exact-vs-raster parity."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from covcon import sim
from covcon.sim import Field, GaussianMixture, GridDensity, RasterGrid, Uniform, partition

SQUARE = Field.rectangle(0.0, 0.0, 1.0, 1.0)
MIX = GaussianMixture([(0.25, 0.3), (0.8, 0.7), (0.4, 0.85)], sigma=0.15)
RES = 96  # small rasters keep the property tests fast; parity tests use the default


def brute_labels(p, grid, kind, w=None, r=None, comm_range=None):
    """Reference owner of each pixel centre, evaluating the rule over all agents."""
    n = len(p)
    w = np.ones(n) if w is None or kind in ("voronoi", "gv") else np.asarray(w)
    r = np.zeros(n) if r is None or kind in ("voronoi", "mw") else np.asarray(r)
    xc, yc = grid.centers()
    X, Y = np.meshgrid(xc, yc)
    d = np.hypot(X[..., None] - p[:, 0], Y[..., None] - p[:, 1])
    upper = (d + r) / w
    lower = (d - r) / w
    own = np.argmin(upper, axis=-1)
    best = np.take_along_axis(upper, own[..., None], -1)[..., 0]
    lower_others = np.where(np.arange(n) == own[..., None], np.inf, lower).min(-1)
    ok = best <= lower_others if n > 1 else np.ones_like(best, bool)
    if comm_range is not None:
        ok &= np.take_along_axis(d, own[..., None], -1)[..., 0] <= comm_range / 2
    return np.where(ok, own, -1)


positions = st.integers(1, 25).flatmap(
    lambda n: st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
                       min_size=n, max_size=n).map(lambda v: np.array(v, dtype=float)))
kinds = st.sampled_from(["voronoi", "mw", "gv", "gmw"])


def kind_args(kind, n, rng, r_max=0.08):
    kw = {}
    if kind in ("mw", "gmw"):
        kw["weights"] = rng.uniform(0.4, 1.6, n)
    if kind in ("gv", "gmw"):
        kw["radii"] = rng.uniform(0.0, r_max, n)
    return kw


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(positions, kinds, st.integers(0, 2**31 - 1), st.booleans(), st.sampled_from([0.08, 0.3]))
def test_raster_labels_equal_brute_force(p, kind, seed, limited, r_max):
    """Tile culling, and the parts found wholly neutral, never change an assignment
    (checked against all-agent evaluation); discs up to 0.3 wide cover many parts."""
    rng = np.random.default_rng(seed)
    kw = kind_args(kind, len(p), rng, r_max)
    cr = 0.5 if limited else None
    cells = partition(p, SQUARE, Uniform(), kind=kind, resolution=RES, comm_range=cr, **kw)
    ref = brute_labels(p, cells.grid, kind, kw.get("weights"), kw.get("radii"), cr)
    # exact float ties (coincident agents, a pixel centre on a bisector) may differ in
    # rounding between the two evaluations; they are measure-zero and rare
    assert np.mean(cells.labels != ref) <= 2.0 / cells.labels.size


@settings(max_examples=40, deadline=None)
@given(positions, kinds, st.integers(0, 2**31 - 1))
def test_masses_and_neutral_add_up_to_the_total(p, kind, seed):
    kw = kind_args(kind, len(p), np.random.default_rng(seed))
    cells = partition(p, SQUARE, MIX, kind=kind, resolution=RES, **kw)
    assert cells.mass.sum() + cells.neutral_mass == pytest.approx(cells.total_mass, rel=1e-12)
    assert cells.total_mass == pytest.approx(MIX.integrate(SQUARE), rel=1e-12)
    assert np.all(np.isfinite(cells.centroid)) and np.all(cells.mass >= 0)
    if kind in ("voronoi", "mw"):
        assert cells.neutral_mass == 0.0


@settings(max_examples=30, deadline=None)
@given(positions, kinds, st.integers(0, 2**31 - 1))
def test_relabelling_agents_permutes_the_cells(p, kind, seed):
    rng = np.random.default_rng(seed)
    assume(len(np.unique(p, axis=0)) == len(p))  # ties go to the lowest index by design
    kw = kind_args(kind, len(p), rng)
    perm = rng.permutation(len(p))
    a = partition(p, SQUARE, MIX, kind=kind, resolution=RES, **kw)
    b = partition(p[perm], SQUARE, MIX, kind=kind, resolution=RES,
                  **{k: v[perm] for k, v in kw.items()})
    inv = np.argsort(perm)
    np.testing.assert_allclose(b.mass[inv], a.mass, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.centroid[inv], a.centroid, rtol=1e-9, atol=1e-12)
    relabelled = np.where(b.labels >= 0, perm[np.maximum(b.labels, 0)], b.labels)
    # labels may differ only on pixel centres exactly tied between the two agents (a
    # grid-aligned boundary, or agents a denormal apart): the lowest index is labelled
    iy, ix = np.nonzero(relabelled != a.labels)
    la, lb = a.labels[iy, ix], relabelled[iy, ix]
    assert (la >= 0).all() and (lb >= 0).all()
    g = a.grid
    qx, qy = g.x0 + (ix + 0.5) * g.dx, g.y0 + (iy + 0.5) * g.dx
    iw = 1.0 / kw.get("weights", np.ones(len(p)))
    r = kw.get("radii", np.zeros(len(p)))

    def value(i):
        d2 = (qx - p[i, 0]) * (qx - p[i, 0]) + (qy - p[i, 1]) * (qy - p[i, 1])
        return (np.sqrt(d2) + r[i]) * iw[i] if "radii" in kw else d2 * iw[i] * iw[i]

    np.testing.assert_array_equal(value(la), value(lb))


def test_a_pixel_centre_tied_between_three_agents_is_shared_equally():
    """(0, 0), (0, 0.21875), (1, 1): their circumcentre (0.890625, 0.109375) is a pixel
    centre of the 96 x 96 raster, so three agents tie there (Hypothesis found it). Each gets
    a third of that pixel, whatever their order, in partition, coverage_cost and the
    focused / one-pass own cells."""
    p = np.array([[0.0, 0.0], [0.0, 0.21875], [1.0, 1.0]])
    grid = RasterGrid.for_field(SQUARE, RES)
    q = grid.x0 + (np.array([85, 10]) + 0.5) * grid.dx
    d2 = np.sum((p - q) ** 2, axis=1)
    assert d2[0] == d2[1] == d2[2]  # the input really ties at a centre
    coef = np.array([0.5, 1.0, 2.0])
    ref = partition(p, SQUARE, MIX, resolution=RES)
    for perm in ([1, 0, 2], [2, 1, 0], [1, 2, 0]):
        perm = np.array(perm)
        inv = np.argsort(perm)
        b = partition(p[perm], SQUARE, MIX, resolution=RES)
        np.testing.assert_allclose(b.mass[inv], ref.mass, rtol=1e-12)
        np.testing.assert_allclose(b.second_moment[inv], ref.second_moment, rtol=1e-12)
        assert sim.coverage_cost(p[perm], SQUARE, MIX, coef[perm], resolution=RES) == \
            pytest.approx(ref.cost(coef), rel=1e-12)
    for i in range(3):
        one = partition(p, SQUARE, MIX, resolution=RES, focus=i)
        assert one.mass[i] == pytest.approx(ref.mass[i], rel=1e-12)
    views = sim.view_cells(np.repeat(p[None], 3, axis=0), SQUARE, MIX, focus=np.arange(3),
                           resolution=RES)
    np.testing.assert_allclose(views.mass, ref.mass, rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(positions)
def test_special_cases_reduce_to_voronoi_and_mw(p):
    n = len(p)
    v = partition(p, SQUARE, MIX, resolution=RES)
    gv0 = partition(p, SQUARE, MIX, kind="gv", radii=np.zeros(n), resolution=RES)
    mw1 = partition(p, SQUARE, MIX, kind="mw", weights=np.full(n, 0.7), resolution=RES)
    np.testing.assert_array_equal(gv0.labels, v.labels)
    np.testing.assert_array_equal(mw1.labels, v.labels)
    np.testing.assert_allclose(gv0.mass, v.mass, rtol=1e-12)
    w = np.random.default_rng(n).uniform(0.5, 1.5, n)
    mw = partition(p, SQUARE, MIX, kind="mw", weights=w, resolution=RES)
    gmw0 = partition(p, SQUARE, MIX, kind="gmw", weights=w, radii=np.zeros(n), resolution=RES)
    np.testing.assert_array_equal(gmw0.labels, mw.labels)


@settings(max_examples=30, deadline=None)
@given(positions, st.integers(0, 2**31 - 1))
def test_guaranteed_cells_lie_inside_voronoi_cells_and_shrink_with_radius(p, seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0, 0.1, len(p))
    v = partition(p, SQUARE, Uniform(), resolution=RES)
    g = partition(p, SQUARE, Uniform(), kind="gv", radii=r, resolution=RES)
    g2 = partition(p, SQUARE, Uniform(), kind="gv", radii=2 * r, resolution=RES)
    owned = g.labels >= 0
    assert np.all(g.labels[owned] == v.labels[owned])
    assert np.all(g.mass <= v.mass + 1e-12)
    owned2 = g2.labels >= 0
    assert np.all(g.labels[owned2] == g2.labels[owned2])  # bigger discs: subsets again
    assert g2.neutral_mass >= g.neutral_mass - 1e-12


@settings(max_examples=25, deadline=None)
@given(positions, st.integers(0, 2**31 - 1))
def test_guaranteed_cells_are_disjoint(p, seed):
    """At every pixel at most one agent satisfies the guaranteed condition [4.3, 4.9]."""
    rng = np.random.default_rng(seed)
    n = len(p)
    w, r = rng.uniform(0.5, 1.5, n), rng.uniform(0, 0.1, n)
    grid = RasterGrid.for_field(SQUARE, 48)
    xc, yc = grid.centers()
    X, Y = np.meshgrid(xc, yc)
    d = np.hypot(X[..., None] - p[:, 0], Y[..., None] - p[:, 1])
    up, lo = (d + r) / w, (d - r) / w
    others = [np.delete(lo, i, axis=-1).min(-1) if n > 1 else np.inf for i in range(n)]
    count = sum((up[..., i] <= others[i]).astype(int) for i in range(n))
    assume(n > 1)
    assert count.max() <= 1 or np.all(r == 0)
    cells = partition(p, SQUARE, Uniform(), kind="gmw", weights=w, radii=r, resolution=48)
    assert np.all((cells.labels >= 0) == (count == 1)) or np.all(r == 0)


def _rotate(points, angle, centre):
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    return (np.asarray(points) - centre) @ R.T + centre


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 30), st.integers(0, 2**31 - 1), st.floats(0, 2 * math.pi),
       st.tuples(st.floats(-50, 50), st.floats(-50, 50)))
def test_exact_voronoi_is_rotation_and_translation_equivariant(n, seed, angle, shift):
    rng = np.random.default_rng(seed)
    hexagon = [(math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 7)[:-1]]
    f = Field(polygon=hexagon)
    p = rng.uniform(-0.6, 0.6, (n, 2))
    g = GaussianMixture([(0.3, 0.2), (-0.4, 0.1)], sigma=0.3)
    a = partition(p, f, g)
    t = np.array(shift)
    rf = Field(polygon=_rotate(hexagon, angle, 0) + t)
    rg = GaussianMixture(_rotate(g.mu, angle, 0) + t, sigma=0.3)
    b = partition(_rotate(p, angle, 0) + t, rf, rg)
    assert a.method == b.method == "exact"
    np.testing.assert_allclose(b.mass, a.mass, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(b.centroid, _rotate(a.centroid, angle, 0) + t, atol=1e-7)
    np.testing.assert_allclose(b.second_moment, a.second_moment, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("kind", ["voronoi", "mw", "gv", "gmw"])
def test_raster_rotation_by_a_quarter_turn_is_exact_and_arbitrary_within_tolerance(kind):
    rng = np.random.default_rng(3)
    n = 12
    p = rng.uniform(0.1, 0.9, (n, 2))
    kw = kind_args(kind, n, rng)
    a = partition(p, SQUARE, MIX, kind=kind, resolution=256, **kw)
    c = np.array([0.5, 0.5])
    q = _rotate(p, math.pi / 2, c)
    rot = GaussianMixture(_rotate(MIX.mu, math.pi / 2, c), sigma=0.15)
    b = partition(q, SQUARE, rot, kind=kind, resolution=256, **kw)
    np.testing.assert_allclose(b.mass, a.mass, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.centroid, _rotate(a.centroid, math.pi / 2, c), atol=1e-9)
    # 30 degrees about the centre of a rotated square field: raster tolerance
    ang = math.pi / 6
    rf = Field(polygon=_rotate(SQUARE.vertices, ang, c))
    rmix = GaussianMixture(_rotate(MIX.mu, ang, c), sigma=0.15)
    d = partition(_rotate(p, ang, c), rf, rmix, kind=kind, resolution=400, **kw)
    total = a.total_mass
    assert np.abs(d.mass - a.mass).sum() / total < 2e-2
    scale = math.sqrt(1.0 / n)
    big = a.mass > 0.02 * total
    err = np.linalg.norm(d.centroid - _rotate(a.centroid, ang, c), axis=1)
    assert np.all(err[big] < 0.02 * scale)


@pytest.mark.parametrize("density", [Uniform(), MIX], ids=["uniform", "mixture"])
def test_exact_and_raster_voronoi_agree_at_the_default_resolution(density):
    """Parity, and the raster accuracy targets of the engine at n = 100."""
    rng = np.random.default_rng(7)
    n = 100
    p = rng.random((n, 2))
    ex = partition(p, SQUARE, density)
    ra = partition(p, SQUARE, density, resolution=sim.DEFAULT_RESOLUTION)
    assert ex.method == "exact" and ra.method == "raster"
    total = ex.total_mass
    assert np.abs(ex.mass - ra.mass).sum() / total <= 2e-3
    assert np.max(np.linalg.norm(ex.centroid - ra.centroid, axis=1)) <= 0.01 * math.sqrt(1 / n)
    assert ra.second_moment.sum() == pytest.approx(ex.second_moment.sum(), rel=2e-3)
    # guaranteed cells: the raster's neutral mass against an independent fine raster
    r = np.full(n, 0.01)
    g = partition(p, SQUARE, density, kind="gv", radii=r)
    fine = partition(p, SQUARE, density, kind="gv", radii=r, resolution=2048)
    assert abs(g.neutral_mass - fine.neutral_mass) <= 2e-3 * total


def test_exact_cells_match_an_independent_geometry_library():
    import shapely

    rng = np.random.default_rng(11)
    p = rng.random((60, 2))
    cells = partition(p, SQUARE, Uniform())
    vor = shapely.voronoi_polygons(shapely.multipoints(p), extend_to=SQUARE.shape, ordered=True)
    ref = shapely.intersection(shapely.get_parts(vor), SQUARE.shape)
    for poly, r in zip(cells.polygons, ref, strict=True):
        mine = shapely.Polygon(poly)
        assert mine.symmetric_difference(r).area < 1e-12
    np.testing.assert_allclose(cells.mass, shapely.area(ref), rtol=1e-12)
    np.testing.assert_allclose(
        cells.centroid, shapely.get_coordinates(shapely.centroid(ref)), atol=1e-12)


def test_exact_moments_match_high_order_quadrature():
    from covcon.sim._gauss import polygon_moments_quadrature

    rng = np.random.default_rng(5)
    p = rng.random((40, 2))
    for density in (Uniform(), MIX):
        cells = partition(p, SQUARE, density)
        verts = np.concatenate(cells.polygons)
        offsets = np.cumsum([0] + [len(c) for c in cells.polygons])
        m, first, s2 = polygon_moments_quadrature(verts, offsets, density)
        np.testing.assert_allclose(cells.mass, m, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(cells.centroid, first / m[:, None], atol=1e-6 * SQUARE.diameter)
        # second moment about p_i from moments about the origin
        ref = s2 - 2 * np.sum(p * first, 1) + np.sum(p * p, 1) * m
        np.testing.assert_allclose(cells.second_moment, ref, rtol=1e-6, atol=1e-12)


def test_lloyd_reaches_the_hexagon_bound():
    """p <- C (Lloyd) with uniform density: H / H_hex <= 1.03 at n = 100 (docs/model.md 9)."""
    n = 100
    p = np.random.default_rng(0).random((n, 2))
    for _ in range(300):
        cells = partition(p, SQUARE, Uniform())
        p = cells.centroid.copy()
    h = partition(p, SQUARE, Uniform()).second_moment.sum()
    h_hex = 5 * 1.0**2 / (18 * math.sqrt(3) * n)
    assert 1.0 <= h / h_hex <= 1.03


def test_grid_density_and_obstacles_use_the_raster():
    f = Field.rectangle(0, 0, 1, 1, obstacles=[[(0.4, 0.4), (0.6, 0.4), (0.6, 0.6), (0.4, 0.6)]])
    vals = np.zeros((10, 10))
    vals[7, 2] = 1.0  # all the mass in one grid cell: [0.2, 0.3] x [0.7, 0.8]
    d = GridDensity(vals, (0, 0, 1, 1))
    p = np.array([[0.1, 0.1], [0.9, 0.9], [0.2, 0.9]])
    cells = partition(p, f, d)
    assert cells.method == "raster"
    assert cells.mass.sum() == pytest.approx(0.01, rel=1e-12)
    assert cells.mass[2] == pytest.approx(0.01, rel=1e-12)
    np.testing.assert_allclose(cells.centroid[2], [0.25, 0.75], atol=1e-9)
    assert np.all(cells.labels[cells.grid.ny // 2, cells.grid.nx // 2] == -2)  # obstacle


# --- degenerate input -------------------------------------------------------------------

def test_coincident_agents_share_their_region_equally():
    p = np.array([[0.3, 0.3], [0.7, 0.7], [0.3, 0.3], [0.3, 0.3]])
    alone = partition(p[:2], SQUARE, MIX)
    for res in (None, 128):
        c = partition(p, SQUARE, MIX, resolution=res)
        ref = alone if res is None else partition(p[:2], SQUARE, MIX, resolution=res)
        np.testing.assert_allclose(c.mass[[0, 2, 3]], ref.mass[0] / 3, rtol=1e-12)
        np.testing.assert_allclose(c.centroid[2], ref.centroid[0], rtol=1e-12)
        assert c.mass.sum() == pytest.approx(ref.mass.sum(), rel=1e-12)
        if c.labels is not None:
            assert set(np.unique(c.labels)) <= {0, 1}
    # with uncertainty radii coincident agents contest every point: empty guaranteed cells
    g = partition(p, SQUARE, MIX, kind="gv", radii=[0.05, 0.0, 0.05, 0.05], resolution=128)
    assert g.mass[0] == g.mass[2] == g.mass[3] == 0.0 and g.mass[1] > 0


def test_collinear_agents_and_a_single_agent():
    p = np.column_stack([np.linspace(0.1, 0.9, 7), np.full(7, 0.5)])
    c = partition(p, SQUARE, Uniform())
    # vertical strips: widths 0.1 + half gaps
    np.testing.assert_allclose(c.mass[1:-1], 0.8 / 6, rtol=1e-12)
    np.testing.assert_allclose(c.mass[[0, -1]], 0.1 + 0.8 / 12, rtol=1e-12)
    diag = np.column_stack([np.linspace(0.1, 0.9, 5)] * 2)
    assert partition(diag, SQUARE, Uniform()).mass.sum() == pytest.approx(1.0)
    one = partition(np.array([[0.2, 0.7]]), SQUARE, MIX)
    assert one.mass[0] == pytest.approx(MIX.integrate(SQUARE), rel=1e-10)


def test_ten_thousand_agents():
    p = np.random.default_rng(1).random((10_000, 2))
    c = partition(p, SQUARE, Uniform())
    assert c.mass.sum() == pytest.approx(1.0, rel=1e-10)
    assert np.all(c.mass > 0)


def test_radii_larger_than_distances_leave_empty_cells():
    p = np.array([[0.4, 0.5], [0.6, 0.5], [0.9, 0.9]])
    c = partition(p, SQUARE, Uniform(), kind="gv", radii=[0.3, 0.3, 0.0], resolution=128)
    assert c.mass[0] == 0.0 and c.mass[1] == 0.0
    np.testing.assert_array_equal(c.centroid[:2], p[:2])
    assert c.neutral_mass > 0 and np.all(np.isfinite(c.centroid))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"positions": [[1.5, 0.5]]}, "outside the field"),
    ({"positions": [[0.5, 0.5]], "kind": "mw", "weights": [0.0]}, "must be > 0"),
    ({"positions": [[0.5, 0.5]], "kind": "mw", "weights": [-1.0]}, "must be > 0"),
    ({"positions": [[0.5, 0.5]], "kind": "gv", "radii": [-0.1]}, ">= 0"),
    ({"positions": [[0.5, np.nan]]}, "NaN"),
    ({"positions": [[0.5, 0.5]], "kind": "mw", "weights": [np.inf]}, "NaN or infinity"),
    ({"positions": np.zeros((0, 2))}, "at least one"),
    ({"positions": [0.5, 0.5]}, "shape"),
    ({"positions": [[0.5, 0.5]], "kind": "bogus"}, "kind"),
    ({"positions": [[0.5, 0.5]], "weights": [1.0]}, "weights apply"),
    ({"positions": [[0.5, 0.5]], "kind": "gv", "comm_range": 0.0}, "comm_range"),
    ({"positions": [[0.5, 0.5]], "resolution": 1}, "resolution"),
    ({"positions": [[0.5, 0.5], [0.2, 0.2]], "kind": "mw", "weights": [1.0]}, "shape"),
])
def test_bad_input_raises_a_clear_error(kwargs, message):
    kwargs = {"field": SQUARE, "density": Uniform(), **kwargs}
    with pytest.raises(ValueError, match=message):
        partition(**kwargs)


def test_agent_inside_an_obstacle_is_an_error():
    f = Field.rectangle(0, 0, 1, 1, obstacles=[[(0.4, 0.4), (0.6, 0.4), (0.6, 0.6), (0.4, 0.6)]])
    with pytest.raises(ValueError, match=r"positions\[1\].*obstacle 0"):
        partition(np.array([[0.1, 0.1], [0.5, 0.5]]), f, Uniform())


def test_inputs_are_not_modified_and_outputs_are_frozen():
    p = np.array([[0.2, 0.2], [0.8, 0.8]])
    w = np.array([1.0, 2.0])
    before = p.copy(), w.copy()
    c = partition(p, SQUARE, MIX, kind="mw", weights=w)
    np.testing.assert_array_equal(p, before[0])
    np.testing.assert_array_equal(w, before[1])
    with pytest.raises(ValueError):
        c.mass[0] = 1.0


def test_comm_range_limits_cells_to_half_range_discs():
    p = np.array([[0.5, 0.5]])
    c = partition(p, SQUARE, Uniform(), comm_range=0.4, resolution=512)
    assert c.mass[0] == pytest.approx(math.pi * 0.2**2, rel=5e-3)
    assert c.neutral_mass == pytest.approx(1 - math.pi * 0.2**2, rel=5e-3)


def test_mw_cell_is_the_apollonian_disc():
    """Against a heavier agent, the lighter one's cell is the docs/model.md 9 disc."""
    p = np.array([[0.4, 0.5], [0.6, 0.5]])
    w = np.array([1.0, 2.0])
    c = partition(p, SQUARE, Uniform(), kind="mw", weights=w, resolution=1024)
    wi, wj = w
    centre = (wj**2 * p[0] - wi**2 * p[1]) / (wj**2 - wi**2)
    radius = wi * wj * np.linalg.norm(p[0] - p[1]) / (wj**2 - wi**2)
    assert c.mass[0] == pytest.approx(math.pi * radius**2, rel=2e-3)
    np.testing.assert_allclose(c.centroid[0], centre, atol=1e-3)


def test_cost_and_boundary_segments():
    p = np.array([[0.25, 0.5], [0.75, 0.5]])
    c = partition(p, SQUARE, Uniform())
    # two 0.5 x 1 halves, each with its agent at the centre: int |q-p|^2 = (0.5^2 + 1) / 12 / 2
    expect = 2 * 0.5 * (0.5**2 + 1.0**2) / 12
    assert c.cost(1.0) == pytest.approx(expect)
    assert c.cost() == pytest.approx(expect / 2)
    assert c.boundary_segments().shape == (8, 2, 2)
    r = partition(p, SQUARE, Uniform(), resolution=64)
    segs = r.boundary_segments()
    # the only owner change is the bisector x = 0.5, drawn as pixel edges of total length 1
    np.testing.assert_allclose(segs[:, :, 0], 0.5)
    assert np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1).sum() == pytest.approx(1.0)


@settings(max_examples=25, deadline=None)
@given(positions, kinds, st.integers(0, 2**31 - 1))
def test_focus_computes_one_cell_exactly_like_the_full_partition(p, kind, seed):
    rng = np.random.default_rng(seed)
    kw = kind_args(kind, len(p), rng)
    i = int(rng.integers(len(p)))
    full = partition(p, SQUARE, MIX, kind=kind, resolution=RES, **kw)
    one = partition(p, SQUARE, MIX, kind=kind, resolution=RES, focus=i, **kw)
    assert one.mass[i] == pytest.approx(full.mass[i], rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(one.centroid[i], full.centroid[i], rtol=1e-12, atol=1e-12)
    assert one.second_moment[i] == pytest.approx(full.second_moment[i], rel=1e-12, abs=1e-15)
    # only the focus agent's region is computed (an agent coinciding with it shares it)
    elsewhere = ~np.all(p == p[i], axis=1) | (kind in ("gv", "gmw"))
    elsewhere[i] = False
    assert np.all(one.mass[elsewhere] == 0)
    seen = one.labels != -3
    np.testing.assert_array_equal(one.labels[seen], full.labels[seen])
    assert np.all(full.labels[~seen] != i)


def _free(field, q):
    try:
        field.validate_positions(q[None])
    except ValueError:
        return False
    return True


OBSTACLE_FIELD = Field.rectangle(0.0, 0.0, 1.0, 1.0, obstacles=[[(0.3, 0.3), (0.6, 0.3),
                                                                  (0.6, 0.55)]])


def _field_for(p, obstacles):
    """SQUARE, or OBSTACLE_FIELD with the positions inside obstacles dropped (at least one
    left, else the example is discarded)."""
    if not obstacles:
        return SQUARE, p
    p = np.array([q for q in p if _free(OBSTACLE_FIELD, q)]).reshape(-1, 2)
    assume(len(p) > 0)
    return OBSTACLE_FIELD, p


@settings(max_examples=40, deadline=None)
@given(positions, st.sampled_from(["voronoi", "mw"]), st.integers(0, 2**31 - 1),
       st.sampled_from([RES, 100, 257]), st.booleans())
def test_coverage_cost_equals_the_cells_cost(p, kind, seed, res, obstacles):
    """H without the cells (tile / block moments where one agent owns them) is the cells'
    H to rounding, on any grid (tiles cut by the grid's edge too); coincident agents
    (duplicated rows) share their region as in partition()."""
    rng = np.random.default_rng(seed)
    if rng.random() < 0.3:  # coincident agents
        p = np.vstack([p, p[rng.integers(len(p), size=2)]])
    field, p = _field_for(p, obstacles)
    n = len(p)
    w = rng.uniform(0.4, 1.6, n) if kind == "mw" else None
    coef = rng.uniform(0.2, 2.0, n)
    want = partition(p, field, MIX, kind=kind, weights=w, resolution=res).cost(coef)
    got = sim.coverage_cost(p, field, MIX, coef, kind=kind, weights=w, resolution=res)
    assert got == pytest.approx(want, rel=1e-11, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(positions, st.sampled_from(["gv", "gmw"]), st.integers(0, 2**31 - 1),
       st.sampled_from([RES, 100]), st.booleans())
def test_team_cells_give_the_true_positions_cost(p, kind, seed, res, obstacles):
    """The engine's team pass: guaranteed cells bit for bit as partition(), and H of the
    true positions (each within its disc, some on the rim, the rest exact) as
    coverage_cost to rounding; when a true position leaves its disc or the cost
    coefficients are not 1 / w^2, no cost (the engine then uses coverage_cost)."""
    from covcon.sim._partition import team_cells

    rng = np.random.default_rng(seed)
    field, p = _field_for(p, obstacles)
    n = len(p)
    r = np.where(rng.random(n) < 0.4, rng.uniform(0.0, 0.15, n), 0.0)
    ang = rng.uniform(0, 2 * np.pi, n)
    reach = r * np.where(rng.random(n) < 0.3, 1.0, rng.random(n))  # some on the rim
    t = p + reach[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    off = np.array([not _free(field, q) for q in t], dtype=bool)
    t[off] = p[off]  # true positions stay in the free area
    w = rng.uniform(0.4, 1.6, n) if kind == "gmw" else None
    coef = 0.7 / w**2 if w is not None else np.full(n, 0.5)
    cells, cost = team_cells(p, field, MIX, kind, w, r, res, t, coef)
    want = partition(p, field, MIX, kind=kind, weights=w, radii=r, resolution=res)
    for name in ("mass", "centroid", "second_moment", "labels"):
        np.testing.assert_array_equal(getattr(cells, name), getattr(want, name))
    assert cells.neutral_mass == want.neutral_mass
    xs = np.sort(p[:, 0]), np.sort(t[:, 0])
    if any(np.any(x[1:] == x[:-1]) for x in xs):  # coincident agents: the general path
        assert cost is None
        return
    ref = sim.coverage_cost(t, field, MIX, coef, kind="mw" if w is not None else "voronoi",
                            weights=w, resolution=res)
    assert cost == pytest.approx(ref, rel=1e-9, abs=1e-15)
    moved = np.flatnonzero(r > 0)
    if moved.size:
        out = t.copy()
        out[moved[0]] = p[moved[0]] + 1.01 * r[moved[0]] * np.array([1.0, 0.0])
        assert team_cells(p, field, MIX, kind, w, r, res, out, coef)[1] is None
    if w is not None and n > 1 and np.ptp(w) > 0:
        assert team_cells(p, field, MIX, kind, w, r, res, t, np.full(n, 0.5))[1] is None


def test_coverage_cost_takes_the_exact_path_where_partition_does():
    rng = np.random.default_rng(3)
    p = rng.uniform(0.05, 0.95, (30, 2))
    coef = rng.uniform(0.5, 1.5, 30)
    assert sim.coverage_cost(p, SQUARE, MIX, coef) == pytest.approx(
        partition(p, SQUARE, MIX).cost(coef), rel=1e-12)
    assert partition(p, SQUARE, MIX).method == "exact"
    with pytest.raises(ValueError, match="kind"):
        sim.coverage_cost(p, SQUARE, MIX, coef, kind="gv")
