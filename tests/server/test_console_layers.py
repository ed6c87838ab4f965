"""The 2D field's layers in a real headless Chromium against a real ``covcon serve``: the
priority density's heat map is most intense at the density's maximum, a mission's search
vehicles are drawn in their colours at their positions and along their trails, and each
layer's checkbox takes its pixels away. Screenshots go to the test's temporary directory
(and to ``$COVCON_SHOTS_DIR`` when set)."""

import base64
from pathlib import Path

import httpx
import numpy as np
import pytest

from covcon import sim

from .conftest import SMALL, console_server, keep_shot
from .test_browser import chromium
from .test_console import until

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

PAD = 16  #: field.js frame(): the margin around the field, canvas pixels
PEAK = (6.5, 3.0)
#: layers.js SEARCH_COLORS as RGB
SEARCH_RGB = [(0x00, 0xB8, 0xD9), (0xE6, 0x00, 0xE6), (0x66, 0xCC, 0x00)]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from console_server(tmp_path_factory, "layers")


@pytest.fixture(scope="module")
def browser():
    with chromium(1500, 1000) as ctx:
        yield ctx


def shoot(page, tmp_path: Path, name: str) -> None:
    page.screenshot(path=str(tmp_path / name), full_page=True)
    keep_shot(tmp_path / name)


def watch(page) -> list[str]:
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    page.on("console", lambda m: m.type == "error" and errors.append(f"console: {m.text}"))
    page.on("response", lambda r: r.status >= 400 and errors.append(f"{r.status} {r.url}"))
    return errors


def pixels(page) -> np.ndarray:
    """The field canvas as ``(H, W, 4)`` uint8 RGBA (its pixels, base64 over the wire)."""
    w, h, data = page.evaluate("""() => {
        const c = document.getElementById("field");
        const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
        let s = "";
        for (let i = 0; i < d.length; i += 0x8000)
            s += String.fromCharCode.apply(null, d.subarray(i, i + 0x8000));
        return [c.width, c.height, btoa(s)];
    }""")
    return np.frombuffer(base64.b64decode(data), dtype=np.uint8).reshape(h, w, 4)


def lightness(img: np.ndarray) -> np.ndarray:
    """Luminance over a white page (transparent canvas pixels are white)."""
    rgb = img[..., :3].astype(float) @ [0.299, 0.587, 0.114]
    a = img[..., 3] / 255.0
    return 255.0 - a * (255.0 - rgb)


def to_canvas(img: np.ndarray, extent, x: float, y: float) -> tuple[float, float]:
    """World metres -> canvas pixels (field.js frame() over the field's bounding box)."""
    h, w = img.shape[:2]
    x0, y0, x1, y1 = extent
    s = min((w - 2 * PAD) / (x1 - x0), (h - 2 * PAD) / (y1 - y0))
    return PAD + (x - x0) * s, h - PAD - (y - y0) * s


def open_run(page, base: str, rid: str) -> None:
    page.goto(base + "/")
    row = f"#runs tbody tr[data-id='{rid}']"
    page.wait_for_selector(row, timeout=30000)
    page.click(row)


def drawn(page, rid: str, settle_ms: int = 300) -> None:
    """The console draws run ``rid``'s newest state with its cells, density and maps."""
    until(page, """(rid) => { const s = covcon.state, L = covcon.layers;
        return s && s.run_id === rid && covcon.cells && L.density.data
          && L.density.data.run_id === rid && L.density.data.version === s.density_version
          && (!s.search || (L.maps.data && L.maps.data.run_id === rid
                            && L.maps.data.version === s.search.version)); }""",
          arg=rid, timeout=60)
    page.wait_for_timeout(settle_ms)


def toggle(page, layer: str, on: bool) -> None:
    box = page.locator(f"#layers input[data-layer='{layer}']")
    if box.is_checked() != on:
        box.click()
    page.wait_for_timeout(100)


def near(img: np.ndarray, u: float, v: float, rgb, radius: float, tol: int = 14) -> int:
    """How many pixels within ``radius`` of (u, v) have the colour ``rgb``."""
    h, w = img.shape[:2]
    r = int(np.ceil(radius))
    i0, i1 = max(0, int(v) - r), min(h, int(v) + r + 2)
    j0, j1 = max(0, int(u) - r), min(w, int(u) + r + 2)
    win = img[i0:i1, j0:j1]
    vv, uu = np.mgrid[i0:i1, j0:j1]
    disc = (uu - u) ** 2 + (vv - v) ** 2 <= radius**2
    match = (np.abs(win[..., :3].astype(int) - rgb).max(axis=-1) <= tol) & (win[..., 3] > 250)
    return int(np.count_nonzero(match & disc))


def test_the_heat_map_is_most_intense_at_the_density_maximum(server, browser, tmp_path):
    sc = {**SMALL, "density": {"peaks": [{"mean": list(PEAK), "sigma": 1.2}]}}
    rid = httpx.post(server + "/api/runs", json={"scenario": sc}, timeout=60).json()["id"]
    page = browser.new_page()
    errors = watch(page)
    open_run(page, server, rid)
    drawn(page, rid, 200)
    legend = page.text_content("[data-legend='density']") or ""
    assert legend.startswith("0 … ")
    with_heat = pixels(page)
    toggle(page, "density", False)
    without = pixels(page)
    # what the heat map adds: darkness, most where phi is largest
    dark = lightness(without) - lightness(with_heat)
    assert dark.max() > 100
    v, u = np.nonzero(dark >= 0.9 * dark.max())
    extent = page.evaluate("() => covcon.layers.density.data.extent")
    pu, pv = to_canvas(with_heat, extent, *PEAK)
    metres = (with_heat.shape[1] - 2 * PAD) / 10
    assert np.hypot(u.mean() - pu, v.mean() - pv) < 0.3 * metres, (u.mean(), v.mean(), pu, pv)
    # far from the peak (2 sigma and more) the heat map is faint
    x, y = np.meshgrid(np.arange(dark.shape[1]), np.arange(dark.shape[0]))
    far = np.hypot(x - pu, y - pv) > 2.5 * 1.2 * metres
    assert np.percentile(dark[far], 99) < 0.25 * dark.max()
    # toggled off, its pixels are gone: no change left where the heat map was
    assert np.abs(lightness(pixels(page)) - lightness(without)).max() == 0
    toggle(page, "density", True)
    assert np.abs(lightness(pixels(page)) - lightness(with_heat)).max() < 1
    # the other layers come off too: cells, centroids
    toggle(page, "cells", False)
    assert np.abs(lightness(pixels(page)) - lightness(with_heat)).sum() > 1000
    toggle(page, "cells", True)
    shoot(page, tmp_path, "layers-one-peak.png")
    # the peak still drags (over the heat map): a new density version, and the heat map
    # follows it
    version = page.evaluate("() => covcon.state.density_version")
    box = page.locator("#field").bounding_box()
    k = box["width"] / with_heat.shape[1]
    tu, tv = to_canvas(with_heat, extent, 2.0, 8.0)
    page.mouse.move(box["x"] + pu * k, box["y"] + pv * k)
    page.mouse.down()
    page.mouse.move(box["x"] + (pu + tu) / 2 * k, box["y"] + (pv + tv) / 2 * k)
    page.mouse.move(box["x"] + tu * k, box["y"] + tv * k)
    page.mouse.up()
    until(page, "(v) => covcon.layers.density.data.version > v", arg=version)
    mean = page.evaluate("() => covcon.state.peaks[0].mean")
    assert np.hypot(mean[0] - 2, mean[1] - 8) < 0.2, mean
    page.wait_for_timeout(300)
    toggle(page, "density", False)
    moved_without = pixels(page)
    toggle(page, "density", True)
    dark = lightness(moved_without) - lightness(pixels(page))
    v, u = np.nonzero(dark >= 0.9 * dark.max())
    assert np.hypot(u.mean() - tu, v.mean() - tv) < 0.3 * metres
    page.close()
    assert not errors, errors


def test_a_preset_with_every_layer(server, browser, tmp_path):
    rid = httpx.post(server + "/api/runs", json={"preset": "ch3-s1"}, timeout=60).json()["id"]
    assert httpx.post(f"{server}/api/runs/{rid}/step", json={"steps": 20},
                      timeout=60).status_code == 200
    page = browser.new_page()
    errors = watch(page)
    open_run(page, server, rid)
    drawn(page, rid)
    shoot(page, tmp_path, "layers-ch3.png")
    # a uniform priority: one light shade and a legend that says so
    sc = {**SMALL, "density": {"kind": "uniform"}}
    rid = httpx.post(server + "/api/runs", json={"scenario": sc}, timeout=60).json()["id"]
    page.click(f"#runs tbody tr[data-id='{rid}']", timeout=30000)
    until(page, """(rid) => covcon.layers.density.data
        && covcon.layers.density.data.run_id === rid""", arg=rid)
    page.wait_for_timeout(200)
    assert (page.text_content("[data-legend='density']") or "").startswith("uniform")
    page.close()
    assert not errors, errors


def test_a_missions_search_vehicles_trails_maps_and_targets(server, browser, tmp_path):
    sc = sim.load_preset("ch6-sim").with_overrides({"search.start_delay": 1.0,
                                                    "t_final": 60.0})
    body = sc.model_dump(mode="json", by_alias=True)
    r = httpx.post(server + "/api/runs", json={"scenario": body}, timeout=120)
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    page = browser.new_page()
    errors = watch(page)
    open_run(page, server, rid)
    until(page, "(rid) => covcon.state && covcon.state.run_id === rid", arg=rid, timeout=60)
    step = 0
    for _ in range(8):  # a few steps at a time: the console sees each state, trails grow
        assert httpx.post(f"{server}/api/runs/{rid}/step", json={"steps": 6},
                          timeout=60).status_code == 200
        step += 6
        until(page, "(k) => covcon.state.step === k", arg=step, timeout=30)
    until(page, """(rid) => covcon.layers.maps.data && covcon.layers.maps.data.run_id === rid
        && covcon.layers.maps.data.version === covcon.state.search.version
        && covcon.layers.density.data
        && covcon.layers.density.data.version === covcon.state.density_version""", arg=rid)
    page.wait_for_timeout(300)
    state = page.evaluate("() => covcon.state")
    assert state["search"]["started"] and len(state["search"]["vehicles"]) == 3
    assert page.evaluate("() => covcon.layers.density.data.kind") == "GridDensity"
    trails = page.evaluate("() => Object.fromEntries(covcon.layers.trails)")
    img = pixels(page)
    extent = [0.0, 0.0, 1000.0, 1000.0]
    for k, v in enumerate(state["search"]["vehicles"]):
        u, w = to_canvas(img, extent, *v["p"])
        assert near(img, u, w, SEARCH_RGB[k], 9) >= 10, (v["id"], u, w)
        t = trails[v["id"]]
        assert len(t) >= 5
        # along the trail (away from the marker), the line in the vehicle's colour
        hits = [near(img, *to_canvas(img, extent, *p), SEARCH_RGB[k], 3) > 0
                for p in t[:-3]]
        assert np.mean(hits) > 0.7, (v["id"], hits)
    legend = page.text_content("[data-legend='search']") or ""
    assert legend == "u1u2u3"
    assert "detected" in (page.text_content("[data-legend='targets']") or "")
    shoot(page, tmp_path, "layers-ch6.png")
    # the search layer off: none of its colours left
    toggle(page, "search", False)
    off = pixels(page)
    for k, v in enumerate(state["search"]["vehicles"]):
        assert near(off, *to_canvas(off, extent, *v["p"]), SEARCH_RGB[k], 12) == 0
    toggle(page, "search", True)
    # maps and density off: the field loses their colour
    before = lightness(pixels(page))
    toggle(page, "maps", False)
    toggle(page, "density", False)
    plain = lightness(pixels(page))
    assert (plain - before).sum() > 10_000
    toggle(page, "maps", True)
    toggle(page, "density", True)
    toggle(page, "cells", False)
    shoot(page, tmp_path, "layers-ch6-nocells.png")
    page.close()
    assert not errors, errors
