"""The exported scene's cell fills (server/export/_scene.py): the triangles of a cell's
outline tile it exactly, over the outline's own vertices."""

import numpy as np
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from covcon.server.export._scene import _simplified, triangles


@st.composite
def star_polygons(draw):
    """Simple polygons (star-shaped about the origin), convex or not, 3 to 80 vertices."""
    k = draw(st.integers(3, 80))
    radii = np.array(draw(st.lists(st.floats(0.2, 5.0), min_size=k, max_size=k)))
    gaps = np.array(draw(st.lists(st.floats(0.1, 1.0), min_size=k, max_size=k)))
    assume(gaps.max() < 0.45 * gaps.sum())  # (every gap < pi: the origin sees every edge)
    a = np.cumsum(gaps) / gaps.sum() * 2 * np.pi
    return np.column_stack([radii * np.cos(a), radii * np.sin(a)])


@settings(max_examples=150, deadline=None)
@given(star_polygons())
def test_a_fills_triangles_tile_its_outline(ring):
    ring = np.ascontiguousarray(_simplified(ring))
    poly = shapely.Polygon(ring)
    pts, idx = triangles(ring)
    assert pts is ring  # (a valid outline: its own vertices, no copy to draw)
    assert idx.shape == (len(ring) - 2, 3) and idx.min() >= 0 and idx.max() < len(ring)
    tris = pts[idx]
    u, v = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    areas = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    assert abs(areas.sum() - poly.area) <= 1e-9 * (1 + poly.area)  # (no overlap)
    union = shapely.union_all([shapely.Polygon(t) for t in tris if shapely.Polygon(t).area])
    assert shapely.symmetric_difference(union, poly).area <= 1e-9 * (1 + poly.area)


def test_an_invalid_outline_is_filled_once_made_valid():
    bowtie = np.array([[0, 0], [2, 2], [2, 0], [0, 2]], dtype=float)
    pts, idx = triangles(bowtie)
    tris = pts[idx]
    u, v = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).sum()
    assert area == shapely.make_valid(shapely.Polygon(bowtie)).area


def test_a_read_only_outline_is_filled():  # (a frame's cells come pickled, read-only)
    ring = np.array([[0, 0], [2, 0], [2, 2], [1, 0.5], [0, 2]], dtype=float)
    ring.flags.writeable = False
    pts, idx = triangles(ring)
    assert len(idx) == 3 and np.array_equal(pts, ring)
