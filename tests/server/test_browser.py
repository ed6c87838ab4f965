"""The console in a real headless Chromium (Debian's, driven by Playwright) against a real
``covcon serve`` with its 3D view.

Screenshots go to a temporary directory (the README's pictures come from
test_presets_seen.py).
"""

import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import httpx
import pytest

from .conftest import ROOT, free_port, start_server, stop_server, wait_for

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

CHROMIUM = os.environ.get("COVCON_CHROMIUM", "/usr/bin/chromium")

if not Path(CHROMIUM).exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (Debian: apt-get install chromium; .ci/run "
                f"installs it)", allow_module_level=True)
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
pytest.importorskip("viser")

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        # software WebGL, so the 3D view renders without a GPU
        "--enable-unsafe-swiftshader", "--use-angle=swiftshader"]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("browser")
    proc, base = start_server(tmp / "b.sqlite", free_port(), "--viser-port", str(free_port()),
                              "--no-zenoh", "--no-default-run")
    try:
        yield base
    finally:
        stop_server(proc)


@contextlib.contextmanager
def chromium(width: int, height: int):
    """Debian's Chromium (headless, software WebGL) in a fresh profile, removed after."""
    profile = tempfile.mkdtemp(prefix="covcon-chromium-")
    with playwright.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=ARGS, headless=True,
            viewport={"width": width, "height": height})
        try:
            yield ctx
        finally:
            ctx.close()
            shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    with chromium(1500, 1000) as ctx:
        yield ctx


def test_console_runs_a_preset_with_live_metrics_and_the_3d_view(server, browser, tmp_path):
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    page.on("console", lambda m: m.type == "error" and errors.append(f"console: {m.text}"))
    page.on("response", lambda r: r.status >= 400 and errors.append(f"{r.status} {r.url}"))
    page.goto(server + "/")
    page.wait_for_selector("#preset option[value='ch3-s1']", state="attached")
    page.select_option("#preset", "ch3-s1")
    page.select_option("#speed", "1")
    page.click("#create")
    page.wait_for_selector("#runs tbody tr.sel")
    rid = page.text_content("#run-title")
    page.click("button[data-cmd='start']")
    page.wait_for_selector("#runs .badge.running")

    def t_now() -> float:
        m = re.search(r"t = ([\d.]+) s, H = ([\d.e+-]+)", page.text_content("#t-now") or "")
        return float(m.group(1)) if m else -1.0

    page.wait_for_function("() => /t = [1-9]/.test(document.getElementById('t-now')"
                           ".textContent)", timeout=20000)
    first = t_now()
    page.wait_for_timeout(700)
    assert t_now() > first  # the metrics keep coming
    points = page.evaluate("() => covcon.history.t.length")
    assert points > 5  # the H(t) chart has a line
    assert page.locator("#agents tbody tr").count() == 10  # ch3-s1's team
    page.click("button[data-cmd='pause']")
    page.wait_for_selector("#runs .badge.paused")
    # the 3D view: Viser in the iframe, drawing the selected run
    wait_for(lambda: httpx.get(server + "/api/view").json()["run_id"] == rid, timeout=10)
    frame = page.frame_locator("#view3d")
    canvas = frame.locator("canvas").first
    canvas.wait_for(state="attached", timeout=30000)
    box = canvas.bounding_box()
    assert box and box["width"] > 100 and box["height"] > 100
    _dismiss(page.query_selector("#view3d").content_frame())
    page.wait_for_timeout(1500)  # let the scene arrive and render once
    page.screenshot(path=str(tmp_path / "console.png"), full_page=True)
    assert not errors, errors

    view = browser.new_page()
    view.set_viewport_size({"width": 1280, "height": 800})
    view.on("pageerror", lambda exc: errors.append(f"view pageerror: {exc}"))
    view.goto(httpx.get(server + "/api/config").json()["viser_url"] + "/")
    view.locator("canvas").first.wait_for(state="attached", timeout=30000)
    _dismiss(view)
    view.wait_for_timeout(2500)
    view.screenshot(path=str(tmp_path / "view.png"))
    assert (tmp_path / "view.png").stat().st_size > 10_000
    assert not errors, errors
    page.close()
    view.close()


def _dismiss(page) -> None:
    """Keep Viser's notices (the "software WebGL" one: this machine has no GPU) out of the
    pictures, whenever they show (a page, or the frame of the embedded view)."""
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")


def test_console_without_the_3d_view_says_so(tmp_path, browser):
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "covcon", "serve", "--port", str(port), "--db",
         str(tmp_path / "n.sqlite"), "--no-viser", "--no-zenoh", "--no-default-run"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    base = f"http://127.0.0.1:{port}"
    try:
        def up():
            try:
                return httpx.get(base + "/api/health", timeout=0.5).status_code == 200
            except httpx.HTTPError:
                return False
        wait_for(up, timeout=60)
        page = browser.new_page()
        page.goto(base + "/")
        page.wait_for_function("() => document.getElementById('view-msg').textContent"
                               ".includes('--no-viser')")
        assert page.locator("#view3d").is_hidden()
        page.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)


XSS = '<img src=x onerror="window.pwned=1">'


def test_user_strings_are_shown_as_text_never_run(server, browser, small):
    """A stored scenario (and its run) named as an HTML payload: the console lists both,
    shows the name as it is, and runs nothing (every user string goes in as text)."""
    r = httpx.post(server + "/api/scenarios", json={"scenario": {**small, "name": XSS}})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    rid = httpx.post(server + "/api/runs", json={"scenario_id": sid}).json()["id"]
    page = browser.new_page()
    page.goto(server + "/")
    page.wait_for_selector(f"#stored option[value='{sid}']", state="attached")
    page.wait_for_selector(f"#runs tbody tr[data-id='{rid}']")
    assert page.text_content(f"#stored option[value='{sid}']") == f"{XSS} ({sid})"
    assert page.text_content(f"#runs tbody tr[data-id='{rid}'] td:nth-child(2)") == XSS
    page.wait_for_timeout(500)  # an image that fails to load would have fired by now
    assert page.evaluate("() => [window.pwned, document.querySelectorAll('img').length]"
                         ) == [None, 0]
    page.close()


def test_with_a_token_the_console_asks_once_and_sends_it(tmp_path, browser, monkeypatch):
    """Reads need a token too (a read token is set): the console asks for the token once,
    keeps it in the tab's session storage, and sends it with every request and the
    stream (whose frames move t on)."""
    token = "browser-token-0123456789"
    monkeypatch.setenv("COVCON_TOKEN", token)
    monkeypatch.setenv("COVCON_READ_TOKEN", "browser-reader-0123456789")
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "covcon", "serve", "--port", str(port), "--db",
         str(tmp_path / "t.sqlite"), "--no-viser", "--no-zenoh", "--no-default-run"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    base = f"http://127.0.0.1:{port}"
    try:
        def up():
            try:
                return httpx.get(base + "/api/health", timeout=0.5).status_code == 401
            except httpx.HTTPError:
                return False
        wait_for(up, timeout=60)
        page = browser.new_page()
        refused: list[str] = []
        page.on("response", lambda r: r.status == 401 and refused.append(r.url))
        page.goto(base + "/")
        page.wait_for_selector("#auth-dlg[open]")
        page.fill("#auth-token", token)
        page.click("#auth-ok")
        page.wait_for_selector("#preset option[value='ch3-s1']", state="attached")
        assert page.evaluate("() => sessionStorage.getItem('covcon.token')") == token
        page.select_option("#preset", "ch3-s1")
        page.click("#create")
        page.wait_for_selector("#runs tbody tr.sel")
        page.click("button[data-cmd='start']")
        page.wait_for_function("() => /t = [1-9]/.test(document.getElementById('t-now')"
                               ".textContent)", timeout=20000)
        page.click("button[data-cmd='pause']")
        page.wait_for_selector("#runs .badge.paused")
        n = len(refused)  # the requests sent before the token was given
        page.reload()  # the same tab: no second question
        page.wait_for_selector("#runs tbody tr")
        page.wait_for_timeout(1500)
        assert page.evaluate("() => document.getElementById('auth-dlg').open") is False
        assert len(refused) == n, refused[n:]
        page.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
