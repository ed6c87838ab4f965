"""Exact cell boundaries (``Cells.boundaries``): every vertex lies on its pair's boundary
F_i = G_j and on the partition's boundary, the rings enclose the areas the label raster
measures, and traced Voronoi cells are the exact polygons."""

import numpy as np
import pytest
import shapely

from covcon import sim
from covcon.sim import Field, GaussianMixture, Uniform, partition

FIELD, NEUTRAL, RANGE = sim.Boundaries.FIELD, sim.Boundaries.NEUTRAL, sim.Boundaries.RANGE

SIZE = 10.0
SQUARE = Field.rectangle(0.0, 0.0, SIZE, SIZE)
HOLED = Field(polygon=[(0, 0), (10, 0), (10, 8), (4, 10), (0, 10)],
              obstacles=[[(3, 3), (5, 3.5), (4, 5)], [(6.5, 6), (8, 6), (8, 7.5), (6.5, 7.5)]])
MIX = GaussianMixture([(3, 3), (7, 7)], sigma=1.5)
TOL = 1e-6 * SIZE  # the bound: 1e-6 of the field size


def rule_values(cells, q):
    """F_i and G_j of every agent at points ``q (M, 2)``, straight from [4.9] (docs/model.md A4)."""
    d = np.hypot(q[:, None, 0] - cells.positions[:, 0], q[:, None, 1] - cells.positions[:, 1])
    return (d + cells.radii) / cells.weights, (d - cells.radii) / cells.weights, d


def check_vertices(cells, b, field):
    """Every vertex: its pair's equality, and it is a boundary point of agent i's cell
    (F_i = min over all others of G_j, or on i's range circle / the free area's edge)."""
    free = field.shape
    n_pair = 0
    for ring, pairs, owner in zip(b.rings, b.pairs, b.owner, strict=True):
        assert ring.shape == pairs.shape and len(ring) >= 3
        F, G, d = rule_values(cells, ring)
        for q, (i, j), f, g, dist in zip(ring, pairs, F, G, d, strict=True):
            if owner >= 0:
                assert i == owner
            if j == FIELD:
                assert shapely.distance(free.boundary, shapely.Point(q)) <= 1e-9 * SIZE
                continue
            assert i >= 0 and shapely.distance(free, shapely.Point(q)) <= 1e-9 * SIZE
            if j == RANGE:
                assert abs(dist[i] - cells.comm_range / 2) <= TOL
            else:
                assert abs(f[i] - g[j]) <= TOL, (i, j, f[i] - g[j])  # F_i = G_j
                n_pair += 1
            others = np.delete(g, i).min() if len(g) > 1 else np.inf
            h = max(f[i] - others, dist[i] - (cells.comm_range or np.inf) / 2)
            assert abs(h) <= TOL  # on the boundary of i's cell, not inside or beyond it
    assert n_pair > 0


def check_areas(cells, b, field):
    """Ring areas against the label raster's, within the raster's error (the pixels the
    boundaries cross), and together the free area."""
    n = cells.n
    area, neutral = b.areas(n)
    g = cells.grid
    lab = cells.labels
    raster = np.bincount(lab[lab >= 0], minlength=n) * g.dx ** 2
    # pixels whose centre is on one side of a boundary and part of them on the other
    perimeter = np.zeros(n)
    for ring, owner in zip(b.rings, b.owner, strict=True):
        if owner >= 0:
            perimeter[owner] += np.hypot(*(ring - np.roll(ring, -1, axis=0)).T).sum()
    assert np.all(np.abs(area - raster) <= 1.5 * g.dx * perimeter + 1e-9)
    assert area.sum() + neutral == pytest.approx(field.area, rel=1e-4)
    assert np.all(area >= 0)
    return area, neutral


def random_team(n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.5, 9.5, (n, 2)), rng.uniform(0.6, 1.6, n),
            rng.uniform(0.05, 0.4, n))


@pytest.mark.parametrize("kind", ["mw", "gv", "gmw"])
def test_curved_boundaries_are_exact_and_enclose_the_raster_areas(kind):
    p, w, r = random_team(14, 1)
    kw = {"weights": w} if kind != "gv" else {}
    if kind != "mw":
        kw["radii"] = r
    cells = partition(p, SQUARE, MIX, kind=kind, **kw, resolution=384)
    b = cells.boundaries()
    check_vertices(cells, b, SQUARE)
    area, neutral = check_areas(cells, b, SQUARE)
    if kind == "mw":
        assert neutral == 0 and not (b.owner == NEUTRAL).any()
    else:  # guaranteed partitions leave neutral points, and they are outlined too
        raster_neutral = (cells.labels == -1).sum() * cells.grid.dx ** 2
        assert neutral > 1.0 and neutral == pytest.approx(raster_neutral, rel=0.02)
    # a coarser lattice gives the same curves (its vertices are as exact) and areas
    coarse = cells.boundaries(resolution=96)
    check_vertices(cells, coarse, SQUARE)
    assert sum(map(len, coarse.rings)) < 0.5 * sum(map(len, b.rings))
    assert np.allclose(coarse.areas(cells.n)[0], area, atol=0.05)


def test_obstacles_and_the_comm_range_cut_the_cells():
    p = np.array([[1, 1], [8.5, 1.5], [2, 8], [6, 4.5], [9, 4], [5, 8.5], [1.5, 5]])
    cells = partition(p, HOLED, Uniform(), kind="gmw", weights=np.linspace(0.8, 1.3, 7),
                      radii=np.full(7, 0.1), comm_range=6.0, resolution=400)
    b = cells.boundaries()
    check_vertices(cells, b, HOLED)
    check_areas(cells, b, HOLED)
    tags = np.concatenate(b.pairs)
    assert (tags[:, 1] == RANGE).sum() > 20 and (tags[:, 1] == FIELD).any()
    for ring in b.rings:  # nothing inside an obstacle
        assert shapely.Polygon(ring).intersection(HOLED.outer_shape.difference(
            HOLED.shape)).area < 1e-9


def test_a_light_agent_inside_a_heavy_ones_cell_is_an_apollonius_circle():
    p = np.array([[5.0, 5.0], [6.0, 5.5], [1.0, 1.0]])
    w = np.array([2.0, 0.5, 1.0])
    cells = partition(p, SQUARE, Uniform(), kind="mw", weights=w, resolution=256)
    b = cells.boundaries()
    check_vertices(cells, b, SQUARE)
    # agent 1's cell is the disc [docs/model.md 9] of centre (w0^2 p1 - w1^2 p0) / (w0^2 - w1^2)
    centre = (w[0] ** 2 * p[1] - w[1] ** 2 * p[0]) / (w[0] ** 2 - w[1] ** 2)
    radius = w[0] * w[1] * np.hypot(*(p[1] - p[0])) / (w[0] ** 2 - w[1] ** 2)
    (disc,) = [ring for ring, o in zip(b.rings, b.owner, strict=True) if o == 1]
    assert np.allclose(np.hypot(*(disc - centre).T), radius, atol=1e-12)
    signed = [shapely.Polygon(r).area * (1 if shapely.LinearRing(r).is_ccw else -1)
              for r, o in zip(b.rings, b.owner, strict=True) if o == 0]
    assert min(signed) < 0 < max(signed)  # agent 0's cell: an outer ring and the hole
    # the chords of ~50 vertices on the circle miss (2 pi^2 / 3) / 50^2 of its area
    assert b.areas(3)[0][1] == pytest.approx(np.pi * radius ** 2, rel=5e-3)


def test_traced_voronoi_cells_are_the_exact_polygons():
    p, _, _ = random_team(9, 4)
    exact = partition(p, SQUARE, MIX)
    assert exact.method == "exact"
    rings = exact.boundaries()
    assert all(np.array_equal(r, exact.polygons[o]) for r, o in zip(rings.rings, rings.owner,
                                                                    strict=True))
    check_vertices(exact, rings, SQUARE)
    # a raster Voronoi (the path obstacles and grid densities take) traced from its labels
    raster = partition(p, SQUARE, MIX, resolution=512)
    step = SIZE / 512
    edges = np.concatenate([np.hypot(*(q - np.roll(q, -1, axis=0)).T) for q in exact.polygons])
    assert edges.min() > 3 * step  # every edge spans lattice points: every corner is found
    b = raster.boundaries()
    check_vertices(raster, b, SQUARE)
    assert len(b.rings) == 9 and sorted(b.owner) == list(range(9))
    for ring, o in zip(b.rings, b.owner, strict=True):
        mine, truth = shapely.Polygon(ring), shapely.Polygon(exact.polygons[o])
        assert mine.symmetric_difference(truth).area <= 1e-9 * SQUARE.area
        assert shapely.hausdorff_distance(mine, truth) <= 1e-9 * SIZE
        assert len(ring) <= 2 * len(exact.polygons[o])  # straight runs keep their ends only


def test_simplified_rings_keep_exact_points_and_segments_draw_them():
    p, w, _ = random_team(12, 2)
    cells = partition(p, SQUARE, MIX, kind="mw", weights=w, resolution=256)
    b = cells.boundaries()
    fewer = b.simplified(0.01)
    assert sum(map(len, fewer.rings)) < sum(map(len, b.rings)) / 3
    check_vertices(cells, fewer, SQUARE)  # a subset of the exact vertices, pairs kept
    assert np.allclose(fewer.areas(12)[0], b.areas(12)[0], atol=0.01 * 2 * SIZE)
    segs = fewer.segments()
    assert segs.shape == (sum(map(len, fewer.rings)), 2, 2)
    assert np.array_equal(segs[1, 0], fewer.rings[0][1]) and np.array_equal(
        segs[len(fewer.rings[0]) - 1, 1], fewer.rings[0][0])  # each ring closed


def test_coincident_agents_share_one_outlined_region():
    p, w, _ = random_team(6, 5)
    p[4], w[4] = p[1], w[1]  # agent 4 stands on agent 1
    for cells in (partition(p, SQUARE, MIX, kind="mw", weights=w, resolution=256),
                  partition(p, SQUARE, MIX)):  # raster mw, exact Voronoi
        b = cells.boundaries()
        assert 4 not in b.owner and 1 in b.owner and 4 not in np.concatenate(b.pairs)
        free = cells.positions[[0, 1, 2, 3, 5]]
        alone = partition(free, SQUARE, MIX, kind=cells.kind,
                          weights=None if cells.kind == "voronoi" else w[[0, 1, 2, 3, 5]],
                          resolution=None if cells.kind == "voronoi" else 256).boundaries()
        assert np.allclose(b.areas(6)[0][[0, 1, 2, 3, 5]], alone.areas(5)[0], atol=1e-9)


def test_boundaries_need_the_team_and_a_sane_resolution():
    p, _, r = random_team(5, 3)
    with pytest.raises(ValueError, match="focus"):
        partition(p, SQUARE, MIX, kind="gv", radii=r, focus=0).boundaries()
    cells = partition(p, SQUARE, MIX, kind="gv", radii=r, resolution=128)
    with pytest.raises(ValueError, match="resolution"):
        cells.boundaries(resolution=2)
    one = partition(p[:1], SQUARE, MIX, kind="mw", resolution=64).boundaries()
    assert one.areas(1)[0][0] == pytest.approx(SQUARE.area)  # one agent owns the field
    assert sim.Boundaries is type(one)
