"""The console's sweep panel in a real headless Chromium against a real ``covcon serve``: a
grid sweep started from the panel shows its progress and per grid point results."""

import shutil
import tempfile
from pathlib import Path

import pytest

from .conftest import free_port, start_server, stop_server
from .test_browser import ARGS, CHROMIUM

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

if not Path(CHROMIUM).exists():  # (test_browser skips itself, naming why)
    pytest.skip(f"no Chromium at {CHROMIUM}", allow_module_level=True)
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")


def test_the_sweep_panel_runs_a_grid_and_shows_each_points_results(tmp_path):
    proc, base = start_server(tmp_path / "s.sqlite", free_port(), "--no-viser", "--no-zenoh",
                              "--no-default-run")
    profile = tempfile.mkdtemp(prefix="covcon-chromium-")
    try:
        with playwright.sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM,
                                                        args=ARGS, headless=True)
            page = ctx.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
            page.goto(base + "/")
            page.wait_for_selector("#sweep-preset option[value='ch3-s1']", state="attached")
            page.select_option("#sweep-preset", "ch3-s1")
            page.fill("#sweep-count", "2")
            page.fill("#sweep-tfinal", "0.5")
            page.fill("#sweep-grid", "nosuch=1,2")
            page.click("#sweep-start")
            expect = playwright.expect  # (the console's CSP forbids wait_for_function's eval)
            expect(page.locator("#sweep-msg")).to_contain_text("nosuch: no such field")
            page.fill("#sweep-grid", "gains.k1=1,3\npartition.kind=voronoi,gv")
            page.click("#sweep-start")
            expect(page.locator("#sweep-status")).to_have_text(
                "finished: 8 / 8 runs over 4 grid points", timeout=120_000)
            rows = page.locator("#sweep-points tbody tr")
            assert rows.count() == 4
            assert rows.nth(3).locator("td").nth(0).text_content() == (
                'gains.k1=3, partition.kind="gv"')
            assert rows.nth(3).locator("td").nth(1).text_content() == "2"
            assert "+-" in rows.nth(3).locator("td").nth(2).text_content()
            rows.nth(2).click()
            assert rows.nth(2).get_attribute("class") == "sel"
            assert page.locator("#sweep-cancel").is_hidden()
            assert errors == []
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
        stop_server(proc)
