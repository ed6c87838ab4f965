"""One preset per chapter of the dissertation, looked at as an operator does: Chromium opens
the console and the 3D view of a real server (the app served by uvicorn on loopback, so
that the test can also reach its Viser scene), and pixel rules on the screenshots say what
a person must see.

- The 2D field: every agent's colour where the field's frame puts the agent; the heat map
  (the field with the density layer on, minus the field with it off) darkest where the
  density the server serves is highest, and as dark as it gets at that maximum; in chapter
  6, each search vehicle's colour along its trail.
- After a reload, selecting the run draws both charts from the stored metrics: a curve in
  the line's colour across most of the plot's width (the run no longer streams).
- The 3D view, one page kept open while the console selects each run in turn (so every run
  re-frames a client already connected) and a fresh page at the end: the field framed whole
  and every agent, centroid and search vehicle where the client's camera projects it
  (tests/server/_view3d.py).

Screenshots go to the test's temporary directory, to ``$COVCON_SHOTS_DIR`` when set, and
with ``COVCON_README_SHOTS=1`` the README's pictures are written to ``docs/img/``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import threading
from pathlib import Path

import httpx
import numpy as np
import pytest
from scipy import ndimage

from covcon import sim
from covcon.server._settings import Settings
from covcon.server.api import create_app

from ._view3d import check_framed, open_view
from .conftest import ROOT, free_port, keep_shot, wait_for
from .test_browser import _dismiss, chromium
from .test_console import until
from .test_console_layers import (
    SEARCH_RGB,
    drawn,
    lightness,
    near,
    open_run,
    pixels,
    to_canvas,
    toggle,
    watch,
)

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)
uvicorn = pytest.importorskip("uvicorn")

#: field.js COLORS as RGB
AGENT_RGB = [tuple(int(c[i:i + 2], 16) for i in (1, 3, 5)) for c in (
    "#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2", "#ca8a04", "#db2777",
    "#4b5563", "#65a30d", "#7c3aed", "#0d9488")]
#: layers.js LAYERS (index.html's checkboxes)
LAYERS = ("density", "maps", "search", "targets", "obstacles", "cells", "centroids", "discs")
BLUE, RED = (0x25, 0x63, 0xEB), (0xDC, 0x26, 0x26)  # charts.js: H(t), minimum distance

# preset -> (overrides, steps, steps per POST /step). Chapter 6's search starts after 1 s
# instead of 100 s, so that 48 steps show it under way (maps, trails, a map-fed priority)
PRESETS = {
    "ch2-uav-ugv": ({}, 40, 10),
    "ch3-s1": ({}, 40, 10),
    "ch4-s2": ({}, 40, 10),
    "ch5-s2": ({}, 40, 10),
    "ch6-sim": ({"search.start_delay": 1.0, "t_final": 60.0}, 48, 6),
}
VIEW_W, VIEW_H = 1000, 700  # software WebGL: a modest page


@contextlib.contextmanager
def serving(tmp: Path):
    """The app (3D view on, no Zenoh, no default run) served on a free loopback port in a
    thread: ``(base URL, the app's state)``."""
    app = create_app(Settings(db=tmp / "seen.sqlite", viser=True, viser_port=free_port(),
                              zenoh=False, default_preset=None))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=free_port(),
                                           log_level="warning"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    try:
        wait_for(lambda: server.started or not th.is_alive(), timeout=120)
        assert th.is_alive(), "the server did not start"
        yield f"http://127.0.0.1:{server.config.port}", app.state.covcon
    finally:
        server.should_exit = True
        th.join(60)


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    with serving(tmp_path_factory.mktemp("seen")) as (base, state):
        yield base, state


@pytest.fixture(scope="module")
def browser():
    with chromium(1500, 1000) as ctx:
        yield ctx


@pytest.fixture(scope="module")
def view_page(console, browser):
    """A page on the 3D view alone, opened before any console (its client is the one the
    pixel rules project through) and kept open across the presets."""
    _, state = console
    page = view_sized(browser)
    client = open_view(page, state.view)
    yield page, client
    page.close()


def view_sized(browser):
    page = browser.new_page()
    page.set_viewport_size({"width": VIEW_W, "height": VIEW_H})
    return page


#: the README's pictures (docs/img/, written under COVCON_README_SHOTS=1): the field of
#: every preset, the console of the mission and the 3D view of the flying team
README = {"console-ch6-sim.png": "console.png", "view-ch2-uav-ugv.png": "view.png",
          **{f"field-{p}.png": f"field-{p}.png" for p in PRESETS}}


def keep(src: Path, name: str) -> None:
    """Copy a screenshot to ``$COVCON_SHOTS_DIR`` as ``name``, and to docs/img/ under
    ``COVCON_README_SHOTS`` when it is one of the README's pictures."""
    keep_shot(src, name)
    if os.environ.get("COVCON_README_SHOTS") and name in README:
        (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
        shutil.copy(src, ROOT / "docs" / "img" / README[name])


def create(base: str, preset: str, overrides: dict) -> str:
    body = sim.load_preset(preset).with_overrides(overrides).model_dump(mode="json",
                                                                        by_alias=True)
    r = httpx.post(base + "/api/runs", json={"scenario": body}, timeout=120)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def select(page, base: str, rid: str) -> None:
    open_run(page, base, rid)
    _dismiss(page.query_selector("#view3d").content_frame())


def check_agents(img: np.ndarray, extent, state: dict) -> None:
    """Each agent's colour (a 5 px disc) within 6 px of where the frame puts it."""
    missing = []
    for i, a in enumerate(state["agents"]):
        u, v = to_canvas(img, extent, *a["p"])
        if near(img, u, v, AGENT_RGB[i % len(AGENT_RGB)], 6) < 12:
            missing.append((a["id"], round(u), round(v)))
    assert not missing, missing


def check_heat(page, base: str, rid: str, extent) -> None:
    """The heat map's darkest region lies where phi is highest, and phi's maximum is about
    as dark as the heat map gets (the other layers, drawn over it, off meanwhile)."""
    others = [k for k in LAYERS if k != "density"]
    for k in others:
        toggle(page, k, False)
    with_heat = pixels(page)
    toggle(page, "density", False)
    without = pixels(page)
    for k in ["density", *others]:
        toggle(page, k, True)
    # what the heat map adds; a 5 px median takes out the agents, labels and lines drawn
    # over it (they hide it equally with the layer on or off)
    dark = ndimage.median_filter(lightness(without) - lightness(with_heat), size=5)
    assert dark.max() > 60, dark.max()
    d = httpx.get(f"{base}/api/runs/{rid}/density", params={"pixels": 256}, timeout=60).json()
    phi = np.array([[np.nan if v is None else v for v in row] for row in d["values"]])
    (ny, nx), (x0, y0, x1, y1) = phi.shape, d["extent"]

    def phi_at(x: float, y: float) -> float:
        ix = min(nx - 1, max(0, int((x - x0) / (x1 - x0) * nx)))
        iy = min(ny - 1, max(0, int((y - y0) / (y1 - y0) * ny)))
        return float(phi[iy, ix])

    h, w = dark.shape
    fx0, fy0, fx1, fy1 = extent
    s = min((w - 32) / (fx1 - fx0), (h - 32) / (fy1 - fy0))  # (to_canvas, inverted)
    vv, uu = np.unravel_index(np.argmax(dark), dark.shape)
    x, y = fx0 + (uu - 16) / s, fy0 + (h - 16 - vv) / s
    top = np.nanmax(phi)
    assert phi_at(x, y) >= 0.75 * top, ("darkest pixel", (x, y), phi_at(x, y), top)
    iy, ix = np.unravel_index(np.nanargmax(phi), phi.shape)
    px, py = x0 + (ix + 0.5) * (x1 - x0) / nx, y0 + (iy + 0.5) * (y1 - y0) / ny
    pu, pv = to_canvas(dark, extent, px, py)
    at_max = dark[int(round(pv)), int(round(pu))]
    assert at_max >= 0.75 * dark.max(), ("phi's maximum", (px, py), at_max, dark.max())


def check_trails(page, img: np.ndarray, extent, state: dict) -> None:
    trails = page.evaluate("() => Object.fromEntries(covcon.layers.trails)")
    for k, veh in enumerate(state["search"]["vehicles"]):
        u, v = to_canvas(img, extent, *veh["p"])
        assert near(img, u, v, SEARCH_RGB[k], 9) >= 10, (veh["id"], u, v)
        t = trails[veh["id"]]
        assert len(t) >= 5, (veh["id"], t)
        hits = [near(img, *to_canvas(img, extent, *p), SEARCH_RGB[k], 3) > 0 for p in t[:-3]]
        assert np.mean(hits) > 0.7, (veh["id"], hits)


# per column of a chart's plot (charts.js: x from 28 px to the width less 6), the pixels
# of the line's colour: the labels and the frame are greys, never these
COLUMNS = """([id, rgb]) => {
  const c = document.getElementById(id), g = c.getContext('2d');
  const w = c.width - 34, {data} = g.getImageData(28, 0, w, c.height);
  const cols = new Array(w).fill(0);
  for (let i = 0; i < data.length; i += 4) {
    if (data[i + 3] > 100 && Math.abs(data[i] - rgb[0]) + Math.abs(data[i + 1] - rgb[1])
        + Math.abs(data[i + 2] - rgb[2]) < 60) cols[(i / 4) % w]++;
  }
  return cols;
}"""


def check_charts(page) -> None:
    """Both charts hold a curve across most of the plot: the whole history, not the last
    frame streamed."""
    def spans():
        out = []
        for cid, rgb in (("chart-h", BLUE), ("chart-d", RED)):
            cols = np.array(page.evaluate(COLUMNS, [cid, list(rgb)]))
            out.append((int(cols.sum()), float(np.mean(cols > 0))))
        return out

    try:
        wait_for(lambda: all(n >= 150 and span >= 0.8 for n, span in spans()), timeout=15,
                 interval=0.2)
    except AssertionError:
        raise AssertionError(f"the charts hold no whole curve: (ink, span) {spans()}") from None


@pytest.mark.parametrize("preset", list(PRESETS))
def test_a_preset_is_seen_whole_in_the_console_and_the_3d_view(
        preset, console, browser, view_page, tmp_path):
    base, state = console
    overrides, steps, chunk = PRESETS[preset]
    rid = create(base, preset, overrides)
    page = browser.new_page()
    errors = watch(page)
    select(page, base, rid)
    until(page, "(rid) => covcon.state && covcon.state.run_id === rid", arg=rid, timeout=60)
    for k in range(chunk, steps + 1, chunk):  # the console sees each chunk: trails grow
        r = httpx.post(f"{base}/api/runs/{rid}/step", json={"steps": chunk}, timeout=120)
        assert r.status_code == 200, r.text
        until(page, "(k) => covcon.state.step === k", arg=k, timeout=60)
    drawn(page, rid)
    snap = page.evaluate("() => covcon.state")
    assert snap["step"] == steps
    page.locator("#field").screenshot(path=str(tmp_path / "field.png"))
    keep(tmp_path / "field.png", f"field-{preset}.png")
    img = pixels(page)
    x0, y0, x1, y1 = state.runs.get(rid).params.field.bounds
    extent = (x0, y0, x1, y1)
    check_agents(img, extent, snap)
    if snap.get("search"):
        assert snap["search"]["started"]
        check_trails(page, img, extent, snap)
    check_heat(page, base, rid, extent)

    # the 3D view follows the console's run: framed anew for the page already open
    view, client = view_page
    run = state.runs.get(rid)
    wait_for(lambda: state.view.run_id == rid and state.view.last_push[0] == run.version,
             timeout=60)
    check_framed(state.view, view, client, run, tmp_path / f"view-{preset}")
    keep(tmp_path / f"view-{preset}-all.png", f"view-{preset}.png")

    # a reload: the charts come back whole from the stored metrics
    select(page, base, rid)
    drawn(page, rid)
    check_charts(page)
    page.wait_for_timeout(2500)  # the embedded view renders once
    page.screenshot(path=str(tmp_path / "console.png"), full_page=True)
    keep(tmp_path / "console.png", f"console-{preset}.png")
    page.close()
    assert not errors, errors

    if preset == list(PRESETS)[-1]:  # and a client that connects now starts framed
        fresh = view_sized(browser)
        check_framed(state.view, fresh, open_view(fresh, state.view), run,
                     tmp_path / f"view-{preset}-fresh")
        fresh.close()
