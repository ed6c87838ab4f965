"""The 3D view frames every field whole, whatever its size: Chromium renders the view
(software WebGL) of a 10 m preset (ch3-s1) and of the 1 km one (ch6-sim), and the pictures
must show the whole field from above at an angle, with every agent where the camera the
server set projects it.

Pixel rules, on screenshots with only some layers shown:

- the field's outline alone: its dark pixels span most of the frame's width and a good part
  of its height (not a strip at the bottom, as a far plane cutting a 1 km field gave);
- the agents' glyphs alone: a glyph within a few pixels of where the client's camera (its
  position, look-at, up and field of view, read from Viser) projects each agent;
- the centroids alone (unlit diamonds, so their colours are exact): each agent's colour
  within a few pixels of where the camera projects its centroid.

Both for a client that connects while the run is drawn and for one already connected when
the followed run (PUT /api/view) changes from the 10 m field to the 1 km one. Screenshots
go to the test's temporary directory, and also to ``COVCON_SHOTS_DIR`` when that is set.
"""

import io
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.view import _geometry as geo

from .conftest import free_port, settings, wait_for
from .test_browser import _dismiss, chromium

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

Image = pytest.importorskip("PIL.Image")

W, H = 1000, 700  # software WebGL: a modest page
OUTLINE = (17, 24, 39)  # _scene's field outline


@pytest.fixture(scope="module")
def browser():
    with chromium(W, H) as ctx:
        yield ctx


@pytest.fixture
def view(tmp_path):
    with TestClient(create_app(settings(tmp_path, viser=True, viser_port=free_port()))) as c:
        yield c, c.app.state.covcon.view


def test_a_10_m_and_a_1_km_field_are_framed_whole_with_every_agent_on_screen(
        view, browser, tmp_path):
    client, v = view
    small = _run(client, v, "ch3-s1")
    page = browser.new_page()
    _open(page, v)
    _check_framed(v, page, small, tmp_path / "ch3-s1")

    # the console selects the 1 km run: the client already connected is framed anew
    big = _run(client, v, "ch6-sim")
    r = client.put("/api/view", json={"run_id": big.id})
    assert r.status_code == 200, r.text
    wait_for(lambda: v.run_id == big.id and v.last_push[0] == big.version, timeout=30)
    _check_framed(v, page, big, tmp_path / "ch6-sim-switched")

    # and a client that connects now starts framed
    page.close()
    fresh = browser.new_page()
    _open(fresh, v)
    _check_framed(v, fresh, big, tmp_path / "ch6-sim-fresh")
    fresh.close()


def _run(client, v, preset: str):
    """A new (not started, so still) run of ``preset``, drawn by the view."""
    r = client.post("/api/runs", json={"preset": preset})
    assert r.status_code == 201, r.text
    run = client.app.state.covcon.runs.get(r.json()["id"])
    client.put("/api/view", json={"run_id": run.id})
    wait_for(lambda: v.run_id == run.id and v.last_push[0] == run.version, timeout=60)
    return run


def _open(page, v) -> None:
    before = set(v.server.get_clients())
    page.goto(v.url + "/")
    page.locator("canvas").first.wait_for(state="attached", timeout=60000)
    wait_for(lambda: set(v.server.get_clients()) - before, timeout=60)
    _dismiss(page)


def _check_framed(v, page, run, stem: Path) -> None:
    agents = run.snapshot["agents"]
    x0, y0, x1, y1 = run.params.field.bounds
    size = max(x1 - x0, y1 - y0)
    _shot(v, page, None, stem.with_name(stem.name + "-all.png"))  # to look at

    # 1. the outline: the field fills the frame, from above at an angle
    shot = _shot(v, page, ("field",), stem.with_name(stem.name + "-outline.png"))
    dark = np.linalg.norm(shot.astype(float) - OUTLINE, axis=2) < 60
    dark[: int(0.06 * H)] = False  # (Viser's panel bar, top right)
    vv, uu = np.nonzero(dark)
    assert len(uu) > 200, f"no outline on screen ({stem.name})"
    width, height = (uu.max() - uu.min()) / W, (vv.max() - vv.min()) / H
    assert width > 0.5 and height > 0.35, (stem.name, width, height)

    # 2. the agents: a glyph where the client's camera projects each one (lit, so its
    # colour is washed out) and its colour, exactly, where it projects the agent's centroid
    # (an unlit diamond)
    agents_shot = _shot(v, page, ("agents/uav", "agents/ugv"),
                        stem.with_name(stem.name + "-agents.png")).astype(float)
    centroids_shot = _shot(v, page, ("centroids",),
                           stem.with_name(stem.name + "-centroids.png")).astype(float)
    project = _projection(v, agents_shot.shape)
    cols = geo.colours(len(agents)).astype(float)
    missing = []
    for i, a in enumerate(agents):
        glyph = _patch(agents_shot, project(np.array([*a["p"], a["z"] + 0.006 * size])))
        if glyph is None or (glyph.min(axis=2) < 235).sum() < 15:
            missing.append((a["id"], "no glyph"))
        diamond = _patch(centroids_shot, project(np.array([*a["centroid"], 0.006 * size])))
        if diamond is None or (np.linalg.norm(diamond - cols[i], axis=2) < 40).sum() < 3:
            missing.append((a["id"], "no centroid in its colour"))
    _show(v)
    assert not missing, (stem.name, missing)


def _patch(shot: np.ndarray, uv: tuple[float, float], r: int = 20) -> np.ndarray | None:
    """The pixels within ``r`` of ``uv`` (None: ``uv`` is off the screen)."""
    u, w = int(round(uv[0])), int(round(uv[1]))
    if not (0 <= u < shot.shape[1] and 0 <= w < shot.shape[0]):
        return None
    return shot[max(w - r, 0):w + r + 1, max(u - r, 0):u + r + 1]


def _projection(v, shape):
    """World point ``(3,)`` -> screen pixel ``(u, v)`` through the camera of the (one) client
    the view has, as the client last reported it, for a screenshot of ``shape``."""
    (client,) = v.server.get_clients().values()
    cam = client.camera
    pos, look = np.asarray(cam.position, float), np.asarray(cam.look_at, float)
    up = np.asarray(cam.up_direction, float)
    f = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    upv = np.cross(right, f)
    h, w = shape[:2]
    focal = 0.5 * h / np.tan(cam.fov / 2)

    def project(p: np.ndarray) -> tuple[float, float]:
        d = p - pos
        depth = d @ f
        if depth <= 0:
            return -1.0, -1.0
        return w / 2 + focal * (d @ right) / depth, h / 2 - focal * (d @ upv) / depth

    return project


def _show(v, layers: tuple[str, ...] | None = None) -> None:
    """Show only the nodes ``layers`` (None: all)."""
    for name, h in v.nodes.items():
        h.visible = layers is None or name in layers


def _shot(v, page, layers: tuple[str, ...] | None, path: Path) -> np.ndarray:
    """A screenshot showing only the nodes ``layers`` (None: all): ``(H, W, 3)`` uint8."""
    _show(v, layers)
    page.wait_for_timeout(3000)  # software WebGL: let the change arrive and render
    page.screenshot(path=str(path))
    if os.environ.get("COVCON_SHOTS_DIR"):
        Path(os.environ["COVCON_SHOTS_DIR"]).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(os.environ["COVCON_SHOTS_DIR"]) / path.name)
    return np.asarray(Image.open(io.BytesIO(path.read_bytes())).convert("RGB"))
