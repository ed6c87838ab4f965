"""The 3D view's pure geometry (``server.view._geometry``), without a Viser server."""

import numpy as np
import pytest

from covcon import sim
from covcon.server.view import _geometry as geo


def test_colours_are_the_consoles_and_stable_per_agent_index():
    assert geo.colours(3).tolist() == geo.colours(30)[:3].tolist()
    assert tuple(geo.colours(1)[0]) == (0x25, 0x63, 0xEB)  # console.js's first colour
    assert (geo.colours(13)[12] == geo.colours(1)[0]).all()  # 12 colours, then again
    assert all(geo.colour(i) == tuple(geo.colours(20)[i]) for i in range(20))


def test_label_rasters_become_owners_areas_and_textures():
    grid = sim.RasterGrid(x0=1.0, y0=2.0, dx=0.1, nx=10, ny=5)
    labels = np.arange(50).reshape(5, 10)
    lab, extent, pixel = geo.downsample(labels, grid, 4)  # every 3rd pixel, from the 2nd
    assert lab.tolist() == [[11, 14, 17], [41, 44, 47]]
    assert extent == pytest.approx((1.0, 2.0, 1.9, 2.6)) and pixel == pytest.approx(0.3)

    owner = geo.owners(np.array([[0, 1], [-1, -2]]), active=[0, 2])  # agent 1 inactive
    assert owner.tolist() == [[0, 2], [-1, -2]]
    assert geo.cell_areas(owner, 3, 0.5).tolist() == [0.25, 0.0, 0.25]
    rgba = geo.owner_texture(owner, 3)
    assert rgba[0, 1].tolist() == [*geo.colour(2), 115]
    assert rgba[1, 0].tolist() == [*geo.NEUTRAL, 170] and rgba[1, 1, 3] == 0


def test_a_raster_is_laid_flat_with_row_zero_at_the_bottom():
    raster = np.arange(6).reshape(2, 3)
    img, w, h, centre = geo.flat_image(raster, (0.0, 1.0, 3.0, 3.0), 0.5)
    # unflipped: Viser lays image row 0 at the lowest y (seen on screen: test_browser.py)
    assert img.tolist() == raster.tolist()
    assert (w, h, centre) == (3.0, 2.0, (1.5, 2.0, 0.5))


def test_density_and_map_textures():
    values = np.array([[0.0, 1.0], [2.0, 4.0]])
    rgba = geo.density_texture(values, np.array([[True, True], [True, False]]))
    assert rgba.shape == (2, 2, 4) and rgba.dtype == np.uint8
    assert rgba[0, 0, :3].tolist() == geo.HEAT_STOPS[0].tolist()  # the minimum: lightest
    assert rgba[1, 1, :3].tolist() == geo.HEAT_STOPS[-1].tolist()  # the maximum: darkest
    assert rgba[..., 3].tolist() == [[255, 255], [255, 0]]  # clear outside the field
    m = geo.map_texture(values, (1, 2, 3))
    assert (m[..., :3] == (1, 2, 3)).all() and m[..., 3].tolist() == [[0, 57], [115, 230]]


def test_extruded_polygons_and_fans():
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    v, f = geo.prism(ell, 0.5)  # non-convex
    k = len(ell)
    assert v.shape == (2 * k, 3) and len(f) == 2 * (k - 2) + 2 * k
    assert set(v[:k, 2]) == {0.0} and set(v[k:, 2]) == {0.5}

    def up(face):  # +z component of the face's normal
        a, b, c = v[face]
        return np.cross(b - a, c - a)[2]
    caps = [face for face in f if (face >= k).all() or (face < k).all()]
    assert len(caps) == 2 * (k - 2)
    assert all(up(face) > 0 if face[0] >= k else up(face) < 0 for face in caps)
    assert sum(abs(up(face)) / 2 for face in caps) == pytest.approx(2 * 3.0)  # both caps

    v, f = geo.fan(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float), 0.25)
    assert v.shape == (4, 3) and (v[:, 2] == 0.25).all() and f.tolist() == [[0, 1, 2],
                                                                            [0, 2, 3]]


def test_glyphs_circles_and_poses():
    for kind, nv, nf in (("uav", 5, 6), ("ugv", 6, 8)):
        v, f = geo.glyph(kind, 2.0)
        assert v.shape == (nv, 3) and f.shape == (nf, 3) and v[:, 0].max() == 2.0  # nose +x
    segs = geo.circles(np.array([[1.0, 2.0, 0.5]]), np.array([3.0]), k=8)
    assert segs.shape == (8, 2, 3) and (segs[..., 2] == 0.5).all()
    assert np.allclose(np.linalg.norm(segs[..., :2] - [1, 2], axis=2), 3.0)
    assert geo.circles(np.zeros((0, 3)), np.zeros(0)).shape == (0, 2, 3)
    q = geo.yaw_wxyz([0.0, np.pi / 2])
    assert np.allclose(q, [[1, 0, 0, 0], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)]])


def test_polylines_trails_and_links():
    square = geo.polyline(geo.rectangle((0, 0, 2, 1)), closed=True)
    assert square.shape == (4, 2, 2) and square[-1].tolist() == [[0, 1], [0, 0]]
    assert geo.polyline(np.zeros((3, 2))).shape == (2, 2, 2)
    assert geo.lift(square, 0.5)[..., 2].tolist() == [[0.5, 0.5]] * 4

    history = np.arange(18, dtype=float).reshape(3, 2, 3)  # 3 samples of 2 agents
    segs, cols = geo.trail_segments(history, geo.colours(2))
    assert segs.shape == cols.shape == (4, 2, 3)
    assert segs[1].tolist() == [history[0, 1].tolist(), history[1, 1].tolist()]
    assert cols[1].tolist() == [geo.colours(2)[1].tolist()] * 2

    p3 = np.array([[0.0, 0, 0], [1, 0, 5], [2.5, 0, 0]])  # z does not count
    ok, bad = geo.comm_links(p3, 1.5, faulty=[2])
    assert ok.tolist() == [[p3[0].tolist(), p3[1].tolist()]]
    assert bad.tolist() == [[p3[1].tolist(), p3[2].tolist()]]


def test_the_camera_frames_the_whole_field_from_above_at_an_angle():
    fov, el = np.radians(50), np.radians(55)
    pos, look = geo.framing((2.0, 1.0, 12.0, 6.0), fov, el, aspect=1.2)
    pos, look = np.array(pos), np.array(look)
    assert np.allclose(look, (7.0, 3.5, 0.0))
    view = look - pos
    assert np.degrees(np.arctan2(-view[2], np.hypot(*view[:2]))) == pytest.approx(55.0)
    fwd = view / np.linalg.norm(view)
    right = np.cross(fwd, (0, 0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    t = np.tan(fov / 2)
    ratios = []
    for c in [(2, 1, 0), (12, 1, 0), (12, 6, 0), (2, 6, 0)]:
        d = np.array(c, dtype=float) - pos
        depth = d @ fwd
        ratios += [abs(d @ up) / (t * depth), abs(d @ right) / (1.2 * t * depth)]
    assert max(ratios) <= 0.95 + 1e-9  # every corner on screen, a margin to spare
    assert max(ratios) > 0.94  # and no farther than that


@pytest.mark.parametrize("side", [3.0, 10.0, 1000.0])
def test_the_camera_is_the_same_view_of_any_field_and_clips_none_of_it(side):
    fov, el = np.radians(50), np.radians(55)
    cam = geo.camera((0.0, 0.0, side, side), fov, el, top=0.08 * side)
    ref = geo.camera((0.0, 0.0, 1.0, 1.0), fov, el, top=0.08)
    # the same view, scaled: a field k times larger framed from k times farther
    assert np.allclose(cam.position, np.array(ref.position) * side)
    assert np.allclose(cam.look_at, np.array(ref.look_at) * side)
    assert cam.fov == pytest.approx(fov) and cam.up == (0.0, 0.0, 1.0)
    pos, look = np.array(cam.position), np.array(cam.look_at)
    fwd = (look - pos) / np.linalg.norm(look - pos)
    corners = np.array([[x, y, z] for x in (0, side) for y in (0, side)
                        for z in (0, 0.08 * side)])
    depth = (corners - pos) @ fwd
    assert cam.near < 0.01 * depth.min() and depth.max() < 0.2 * cam.far  # none clipped
    # dollied out as far as allowed, the field is still inside the far plane
    assert cam.max_orbit + side < cam.far
    # the altitudes count: a tall box is framed from farther
    tall = geo.camera((0.0, 0.0, side, side), fov, el, top=side)
    assert np.linalg.norm(np.subtract(tall.position, tall.look_at)) > np.linalg.norm(
        pos - look)


def test_a_tall_box_is_centred_top_and_bottom():
    """A team flying 2.5 m over a 3 m field: the camera looks at the box's centre, so the
    box reaches near both the top and the bottom of the view (looking at the floor's centre
    left the field small in the lower half, the view's top empty)."""
    fov, el = np.radians(50), np.radians(55)
    pos, look = (np.array(v) for v in geo.framing((-1.5, -1.5, 1.5, 1.5), fov, el, 1.2,
                                                   (0.0, 2.5)))
    assert np.allclose(look, (0.0, 0.0, 1.25))
    fwd = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(fwd, (0, 0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    corners = np.array([[x, y, z] for x in (-1.5, 1.5) for y in (-1.5, 1.5) for z in (0, 2.5)])
    d = corners - pos
    v = (d @ up) / (np.tan(fov / 2) * (d @ fwd))  # -1 bottom edge .. 1 top edge
    assert v.max() <= 0.95 + 1e-9 and v.min() >= -0.95 - 1e-9
    assert v.max() > 0.6 and v.min() < -0.6, (v.min(), v.max())
