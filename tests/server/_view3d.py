"""Looking at the 3D view in Chromium (software WebGL): open Viser's page, show only some
of the scene's layers, screenshot it, and project world points through the camera the
client reports, so that pixel rules can say where each thing must be seen."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from covcon.server.view import _geometry as geo

from .conftest import keep_shot, wait_for
from .test_browser import _dismiss

OUTLINE = (17, 24, 39)  #: _scene's field outline


def open_view(page, v):
    """Open the view ``v``'s page in ``page``: the Viser client handle it has (open no
    other client meanwhile)."""
    before = set(v.server.get_clients())
    page.goto(v.url + "/")
    page.locator("canvas").first.wait_for(state="attached", timeout=60000)
    (cid,) = wait_for(lambda: set(v.server.get_clients()) - before, timeout=60)
    _dismiss(page)
    return v.server.get_clients()[cid]


def check_framed(v, page, client, run, stem: Path) -> None:
    """The pixel rules of a framed view of ``run`` in ``page`` (whose Viser client is
    ``client``; screenshots named after ``stem``):

    - the box of the field and the altitudes in use, projected through the client's camera
      (its position, look-at, up and field of view, read from Viser), lies inside the frame
      and fills most of its width or height;
    - the field's outline alone: its dark pixels where that camera projects the field (not
      a strip at the bottom, as a far plane cutting a 1 km field gave);
    - the agents' glyphs alone: a glyph within a few pixels of where the camera projects
      each agent;
    - the centroids alone (unlit diamonds, so their colours are exact): each agent's colour
      within a few pixels of where the camera projects its centroid;
    - the cells alone: at each agent's centroid, the agent's colour over the background;
    - a mission's search vehicles alone: a glyph where the camera projects each.
    """
    agents = run.snapshot["agents"]
    x0, y0, x1, y1 = run.params.field.bounds
    size = max(x1 - x0, y1 - y0)
    shot(v, page, None, stem.with_name(stem.name + "-all.png"))  # to look at
    h, w = page.viewport_size["height"], page.viewport_size["width"]

    # the box of the field and what stands on it (the agents' altitudes, a mission's
    # search layer at 8 % of the field's size) projects inside the frame and fills most
    # of its width or height; the outline's pixels are where the camera projects the field
    # (not cut by a far plane, not a strip at the bottom)
    project = projection(client, (h, w))
    top = max([a["z"] for a in agents] + [0.08 * size if run.snapshot.get("search") else 0])
    box = np.array([project(np.array([x, y, z])) for z in (0.0, top)
                    for x in (x0, x1) for y in (y0, y1)])
    assert np.all((box >= 0) & (box <= (w, h))), (stem.name, "box off the frame", box)
    span = max(np.ptp(box[:, 0]) / w, np.ptp(box[:, 1]) / h)
    assert span > 0.75, (stem.name, "the scene is small in the frame", span)
    outline = shot(v, page, ("field",), stem.with_name(stem.name + "-outline.png"))
    dark = np.linalg.norm(outline.astype(float) - OUTLINE, axis=2) < 60
    dark[: int(0.06 * h)] = False  # (Viser's panel bar, top right)
    vv, uu = np.nonzero(dark)
    assert len(uu) > 200, f"no outline on screen ({stem.name})"
    seen = np.array([uu.min(), vv.min(), uu.max(), vv.max()])
    field = np.concatenate([box[:4].min(axis=0), box[:4].max(axis=0)])
    assert np.all(np.abs(seen - field) < 0.03 * w), (stem.name, "outline", seen, field)

    glyphs = shot(v, page, ("agents/uav", "agents/ugv"),
                  stem.with_name(stem.name + "-agents.png")).astype(float)
    centroids = shot(v, page, ("centroids",),
                     stem.with_name(stem.name + "-centroids.png")).astype(float)
    cols = geo.colours(len(agents)).astype(float)
    missing = []
    for i, a in enumerate(agents):
        glyph = patch(glyphs, project(np.array([*a["p"], a["z"] + 0.006 * size])))
        if glyph is None or (glyph.min(axis=2) < 235).sum() < 15:
            missing.append((a["id"], "no glyph"))
        diamond = patch(centroids, project(np.array([*a["centroid"], 0.006 * size])))
        if diamond is None or (np.linalg.norm(diamond - cols[i], axis=2) < 40).sum() < 3:
            missing.append((a["id"], "no centroid in its colour"))
    # the cells alone: at each agent's centroid (inside its cell) the agent's colour blended
    # over the background, nearer it than any other agent's (not shaded away: flat fills
    # that shadowed themselves turned every cell of a field about the origin grey)
    fills = shot(v, page, tuple(k for k in v.nodes if k.startswith("cells/")),
                 stem.with_name(stem.name + "-cells.png")).astype(float)
    bg = np.median(fills[5:25, 5:25].reshape(-1, 3), axis=0)
    alpha = 115 / 255 if "cells/raster" in v.nodes else 0.45  # geo.owner_texture, _scene
    blends = bg + alpha * (cols - bg)
    wrong = []
    for i, a in enumerate(agents):
        px = patch(fills, project(np.array([*a["centroid"], 0.0])), r=2)
        if px is None:
            continue  # (reported above)
        seen = np.median(px.reshape(-1, 3), axis=0)
        nearest = int(np.argmin(np.linalg.norm(blends - seen, axis=1)))
        if nearest != i:
            wrong.append((a["id"], seen.tolist(), blends[i].round().tolist()))
    assert len(wrong) <= len(agents) // 5, (stem.name, "cells not in their colours", wrong)
    search = run.snapshot.get("search")
    if search and search["vehicles"]:
        seen = shot(v, page, ("search/vehicles",),
                    stem.with_name(stem.name + "-search.png")).astype(float)
        for sv in search["vehicles"]:
            glyph = patch(seen, project(np.array([*sv["p"], 0.08 * size])))
            if glyph is None or (glyph.min(axis=2) < 235).sum() < 15:
                missing.append((sv["id"], "no search vehicle"))
    show(v)
    assert not missing, (stem.name, missing)


def patch(img: np.ndarray, uv: tuple[float, float], r: int = 20) -> np.ndarray | None:
    """The pixels within ``r`` of ``uv`` (None: ``uv`` is off the screen)."""
    u, w = int(round(uv[0])), int(round(uv[1]))
    if not (0 <= u < img.shape[1] and 0 <= w < img.shape[0]):
        return None
    return img[max(w - r, 0):w + r + 1, max(u - r, 0):u + r + 1]


def projection(client, shape):
    """World point ``(3,)`` -> screen pixel ``(u, v)`` through the camera of the Viser
    ``client``, as it last reported it, for a screenshot of ``shape``."""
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


def show(v, layers: tuple[str, ...] | None = None) -> None:
    """Show only the nodes ``layers`` (None: all)."""
    for name, h in v.nodes.items():
        h.visible = layers is None or name in layers


def shot(v, page, layers: tuple[str, ...] | None, path: Path) -> np.ndarray:
    """A screenshot showing only the nodes ``layers`` (None: all): ``(H, W, 3)`` uint8. Also
    copied to ``$COVCON_SHOTS_DIR`` when that is set."""
    from PIL import Image

    show(v, layers)
    page.wait_for_timeout(3000)  # software WebGL: let the change arrive and render
    page.screenshot(path=str(path))
    keep_shot(path)
    return np.asarray(Image.open(io.BytesIO(path.read_bytes())).convert("RGB"))
