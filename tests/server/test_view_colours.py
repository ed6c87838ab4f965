"""What a person sees in the 3D view: Chromium renders it (software WebGL) looking down on
the field, and the colours on screen are compared with the engine's cells and density.

World points are mapped to the screen through four markers (flat single-colour squares,
which have no orientation to get wrong) at known places: a homography fitted to them, so
the check does not depend on how the camera is set up. Screenshots go to the test's
temporary directory, and also to ``COVCON_SHOTS_DIR`` when that is set.
"""

import io
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.view import _geometry as geo

from .conftest import free_port, keep_shot, settings, wait_for
from .test_browser import _dismiss, chromium

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

Image = pytest.importorskip("PIL.Image")

# six agents, their cells curved (mw with unequal health), nothing symmetric in y
SCENARIO = {
    "name": "colours",
    "field": {"rectangle": [0, 0, 10, 10]},
    "density": {"peaks": [{"mean": [3, 7], "sigma": 2.0}]},
    "agents": [{"id": f"a{i}", "model": "single", "p": p, "health": h}
               for i, (p, h) in enumerate([([2.0, 2.5], 1.0), ([7.5, 2.0], 0.5),
                                            ([4.5, 5.0], 0.8), ([8.0, 7.0], 1.0),
                                            ([2.0, 8.0], 0.6), ([5.5, 8.5], 0.9)])],
    "partition": {"kind": "mw"},
    "dt": 0.05,
    "t_final": 10,
}
MARKERS = {(1.0, 1.0): (255, 0, 255), (9.0, 1.0): (0, 255, 255), (9.0, 9.0): (0, 255, 0),
           (1.0, 9.0): (0, 0, 255)}


@pytest.fixture(scope="module")
def page():
    with chromium(900, 900) as ctx:
        yield ctx.new_page()


@pytest.fixture
def view(tmp_path):
    with TestClient(create_app(settings(tmp_path, viser=True, viser_port=free_port()))) as c:
        yield c, c.app.state.covcon.view


def test_fills_and_density_on_screen_are_where_the_engine_has_them(view, page, tmp_path):
    client, v = view
    r = client.post("/api/runs", json={"scenario": SCENARIO})
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    run = client.app.state.covcon.runs.get(rid)
    wait_for(lambda: v.run_id == rid and v.last_push[0] == run.version, timeout=20)
    page.goto(v.url + "/")
    page.locator("canvas").first.wait_for(state="attached", timeout=30000)
    wait_for(lambda: v.server.get_clients(), timeout=30)
    _dismiss(page)
    for cl in v.server.get_clients().values():  # from high above, a little from -y
        cl.camera.position = (5.0, 2.0, 15.0)  # (moves look_at along: set it after)
        cl.camera.look_at = (5.0, 5.0, 0.0)
    for (x, y), rgb in MARKERS.items():
        v.server.scene.add_image(f"/test/marker_{x}_{y}", np.full((4, 4, 3), rgb, np.uint8),
                                 0.5, 0.5, format="png", position=(x, y, 0.1))

    # 1. the cell fills: each agent's colour at its position and at its cell's centroid
    shot = _only(v, page, "cells/raster", tmp_path / "fills.png")
    to_screen = _homography(shot)
    snap = run.snapshot
    cells = run.obs.cells  # the engine's label raster (all six agents active)
    g = cells.grid
    bg = _background(shot)
    alpha = 115 / 255  # geo.owner_texture's
    expected = bg + alpha * (geo.colours(6).astype(float) - bg)
    checked = 0
    for i, a in enumerate(snap["agents"]):
        for point in (a["p"], a["centroid"]):
            iy, ix = int((point[1] - g.y0) / g.dx), int((point[0] - g.x0) / g.dx)
            block = cells.labels[max(iy - 8, 0):iy + 9, max(ix - 8, 0):ix + 9]
            if not (block == i).all():  # a centroid outside (or at the edge of) its cell
                continue
            seen = _colour_at(shot, to_screen(point))
            nearest = int(np.argmin(np.linalg.norm(expected - seen, axis=1)))
            assert nearest == i, (i, point, seen.tolist(), expected[i].tolist())
            checked += 1
    assert checked >= 10  # every position, and most centroids

    # 2. a peak moved to (2.5, 7): the density's darkest texels go there, under its handle
    peaks = [{"mean": [2.5, 7.0], "sigma": 1.0, "weight": 1.0}]
    assert client.put(f"/api/runs/{rid}/density", json={"peaks": peaks}).status_code == 200
    wait_for(lambda: v.last_push[0] == run.version and "density" in v.nodes, timeout=20)
    shot = _only(v, page, "density", tmp_path / "density.png")
    to_screen = _homography(shot)
    img = shot.astype(float)
    dark = np.linalg.norm(img - geo.HEAT_STOPS[-1], axis=2)
    vv, uu = np.nonzero(dark <= dark.min() + 25)
    peak = _to_world(to_screen, np.array([uu.mean(), vv.mean()]))
    handle = np.asarray(v.nodes["peaks/0"].position[:2])
    assert np.allclose(handle, [2.5, 7.0])
    assert np.hypot(*(peak - handle)) < 0.25, (peak, handle)


def _only(v, page, layer: str, path: Path) -> np.ndarray:
    """A screenshot with only ``layer`` and the markers shown: ``(H, W, 3)`` uint8."""
    for name, h in v.nodes.items():
        h.visible = name == layer
    page.wait_for_timeout(2500)
    page.screenshot(path=str(path))
    keep_shot(path)
    return np.asarray(Image.open(io.BytesIO(path.read_bytes())).convert("RGB"))


def _homography(shot: np.ndarray):
    """World (x, y) -> screen (u, v) from the markers' centres on ``shot``."""
    img = shot.astype(int)
    src, dst = [], []
    for (x, y), rgb in MARKERS.items():
        vv, uu = np.nonzero(np.abs(img - rgb).max(axis=2) < 40)
        assert len(uu) > 20, f"marker {rgb} not on screen"
        src.append((x, y))
        dst.append((uu.mean(), vv.mean()))
    rows = []
    for (x, y), (u, w) in zip(src, dst, strict=True):
        rows.append([x, y, 1, 0, 0, 0, -u * x, -u * y, -u])
        rows.append([0, 0, 0, x, y, 1, -w * x, -w * y, -w])
    h = np.linalg.svd(np.array(rows, dtype=float))[2][-1].reshape(3, 3)

    def to_screen(p) -> np.ndarray:
        q = h @ np.array([p[0], p[1], 1.0])
        return q[:2] / q[2]

    to_screen.h = h  # type: ignore[attr-defined]
    return to_screen


def _to_world(to_screen, uv: np.ndarray) -> np.ndarray:
    q = np.linalg.solve(to_screen.h, np.array([uv[0], uv[1], 1.0]))
    return q[:2] / q[2]


def _colour_at(shot: np.ndarray, uv: np.ndarray) -> np.ndarray:
    u, w = int(round(uv[0])), int(round(uv[1]))
    return np.median(shot[w - 2:w + 3, u - 2:u + 3].reshape(-1, 3), axis=0).astype(float)


def _background(shot: np.ndarray) -> np.ndarray:
    """The scene's clear colour: the screen's top-left corner, far from the field."""
    return np.median(shot[5:25, 5:25].reshape(-1, 3), axis=0).astype(float)


def test_the_density_shows_through_every_replayed_cell_fill(view, page, tmp_path):
    """A replayed frame's cells are translucent meshes: wherever the density is dark, it
    shows through each of them, not only through the fills that happen to be nearer the
    camera than the density's centre (three.js draws translucent meshes far to near)."""
    import shapely

    from .test_view_replay import frame_drawn

    client, v = view
    rid = client.post("/api/runs", json={"scenario": SCENARIO, "speed": "max"}).json()["id"]
    client.post(f"/api/runs/{rid}/step", json={"steps": 20}).raise_for_status()
    page.goto(v.url + "/")
    page.locator("canvas").first.wait_for(state="attached", timeout=30000)
    wait_for(lambda: v.server.get_clients(), timeout=30)
    _dismiss(page)
    for cl in v.server.get_clients().values():  # from +z, a little from -y (as above)
        cl.camera.position = (5.0, 2.0, 15.0)
        cl.camera.look_at = (5.0, 5.0, 0.0)
    for (x, y), rgb in MARKERS.items():
        v.server.scene.add_image(f"/test/marker_{x}_{y}", np.full((4, 4, 3), rgb, np.uint8),
                                 0.5, 0.5, format="png", position=(x, y, 0.1))
    assert client.put("/api/view", json={"run_id": rid, "step": 10}).status_code == 200
    frame_drawn(v, 10, rid)
    fills = [k for k in v.nodes if k.startswith("cells/") and k[6:].isdigit()]

    def only(names, file):
        for name, h in v.nodes.items():
            h.visible = name in names
        page.wait_for_timeout(2500)
        page.screenshot(path=str(tmp_path / file))
        keep_shot(tmp_path / file)
        return np.asarray(Image.open(tmp_path / file).convert("RGB")).astype(float)

    dens = only({"density"}, "replay-density.png")
    cells = only(set(fills), "replay-fills.png")
    both = only({"density", *fills}, "replay-density-fills.png")
    to_screen = _homography(dens)
    bg = _background(dens)
    checked = 0
    for i, ring in enumerate(v._frame.cells):
        if len(ring) < 3:
            continue
        poly = shapely.Polygon(ring)
        for p in (poly.representative_point(), poly.centroid):
            if not poly.buffer(-0.3).contains(p):
                continue
            uv = to_screen((p.x, p.y))
            d, c, b = (_colour_at(s, uv) for s in (dens, cells, both))
            if np.linalg.norm(d - bg) < 60:  # the density is pale here: nothing to see
                continue
            assert np.linalg.norm(b - c) > 0.3 * np.linalg.norm(d - bg), (i, d, c, b)
            checked += 1
    assert checked >= 3  # (the peak's cells and their neighbours)
