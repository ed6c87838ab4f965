"""The console's H(t) and minimum-distance charts in a real headless Chromium against a real
``covcon serve``: after a reload, selecting an ended or a paused run draws its whole
history from the stored metrics (whichever of the metrics, the stream and the state comes
first), a reset clears it, switching runs quickly never mixes two runs' series, a long run
is drawn decimated and bounded, and the speed selector shows a pace it does not list."""

import itertools

import httpx
import pytest

from .conftest import SMALL, console_server, free_port, start_server, stop_server, wait_for
from .test_browser import chromium

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

RELOADS = 5  # each reload races the metrics against the stream and the state

# pixels of the chart's line colour in its plot area (right of the y labels, between the
# title and the x label): the axis labels and the frame are greys, never these
INK = """([id, rgb]) => {
  const c = document.getElementById(id), g = c.getContext('2d');
  const {data} = g.getImageData(30, 17, c.width - 36, c.height - 32);
  let n = 0;
  for (let i = 0; i < data.length; i += 4) {
    if (data[i + 3] > 100 && Math.abs(data[i] - rgb[0]) + Math.abs(data[i + 1] - rgb[1])
        + Math.abs(data[i + 2] - rgb[2]) < 60) n++;
  }
  return n;
}"""
BLUE, RED = (0x25, 0x63, 0xEB), (0xDC, 0x26, 0x26)  # #2563eb (H), #dc2626 (distance)
CURVE = 150  # a line across the plot (about 340 px wide) has far more than this


def ink(page) -> tuple[int, int]:
    return (page.evaluate(INK, ["chart-h", list(BLUE)]),
            page.evaluate(INK, ["chart-d", list(RED)]))


def curves(page, timeout: float = 8.0) -> tuple[int, int]:
    """Both charts' ink once both hold a curve; fails naming what they hold if they do
    not within ``timeout`` s."""
    try:
        return wait_for(lambda: (lambda h, d: (h, d) if min(h, d) >= CURVE else None)(*ink(page)),
                        timeout=timeout, interval=0.1)
    except AssertionError:
        raise AssertionError(f"the charts hold no curve: ink {ink(page)}") from None


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from console_server(tmp_path_factory, "history")


@pytest.fixture(scope="module")
def browser():
    with chromium(1500, 1000) as ctx:
        yield ctx


def create(base: str, t_final: float = 5, **kw) -> str:
    r = httpx.post(base + "/api/runs", json={"scenario": {**SMALL, "t_final": t_final}, **kw},
                   timeout=60)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def ended_run(base: str, t_final: float = 5) -> str:
    rid = create(base, t_final, start=True, speed="max")
    wait_for(lambda: httpx.get(f"{base}/api/runs/{rid}").json()["status"] == "finished",
             timeout=60)
    return rid


def paused_run(base: str, steps: int = 60) -> str:
    rid = create(base)
    r = httpx.post(f"{base}/api/runs/{rid}/step", json={"steps": steps}, timeout=60)
    assert r.status_code == 200 and r.json()["status"] == "paused", r.text
    return rid


def stored(base: str, rid: str) -> list[dict]:
    return httpx.get(f"{base}/api/runs/{rid}/metrics", timeout=60).json()


def series(page) -> dict:
    return page.evaluate("""() => { const h = covcon.history;
        return {run: h.run, t: h.H.t, H: h.H.y, d: h.d.t, loading: h.loading}; }""")


def open_run(page, base: str, rid: str) -> None:
    """Reload the console and select run ``rid`` in its table."""
    page.goto(base + "/")
    page.click(f"#runs tbody tr[data-id='{rid}']")
    wait_for(lambda: page.text_content("#run-title") == rid)


def whole(page, base: str, rid: str) -> None:
    """The charts hold run ``rid``'s whole stored series (every step, in order) and draw it."""
    curves(page)
    want = [m["t"] for m in stored(base, rid)]
    wait_for(lambda: (lambda s: s["run"] == rid and not s["loading"] and s["t"] == want
                      and s["d"] == want)(series(page)), timeout=10)


@pytest.mark.parametrize("kind", ["ended", "paused"])
def test_a_reloaded_console_draws_the_selected_runs_whole_history(server, browser, kind):
    rid = (ended_run if kind == "ended" else paused_run)(server)
    other = paused_run(server, 10)  # the newest run: the one a reload selects by itself
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    for _ in range(RELOADS):  # each reload draws the curves
        open_run(page, server, rid)
        curves(page)
    whole(page, server, rid)  # of the whole stored series
    page.click(f"#runs tbody tr[data-id='{other}']")  # and back: no mixing
    wait_for(lambda: series(page)["run"] == other and not series(page)["loading"])
    assert len(series(page)["t"]) == 11
    page.click(f"#runs tbody tr[data-id='{rid}']")
    whole(page, server, rid)
    assert not errors, errors
    page.close()


def test_a_stored_only_run_after_a_restart_draws_its_history(tmp_path, browser):
    db = tmp_path / "s.sqlite"
    flags = ("--no-viser", "--no-zenoh", "--no-default-run")
    proc, base = start_server(db, free_port(), *flags)
    try:
        rid = ended_run(base)
    finally:
        stop_server(proc)
    proc, base = start_server(db, free_port(), *flags)  # the run is in the store only now
    try:
        page = browser.new_page()
        for _ in range(RELOADS):
            open_run(page, base, rid)
            curves(page)
        whole(page, base, rid)
        page.close()
    finally:
        stop_server(proc)


def test_switching_runs_quickly_never_mixes_their_series(server, browser):
    a, b = ended_run(server), paused_run(server, 30)
    page = browser.new_page()
    page.goto(server + "/")
    for _ in range(4):
        for rid in (a, b, a):
            page.click(f"#runs tbody tr[data-id='{rid}']")
    whole(page, server, a)
    page.click(f"#runs tbody tr[data-id='{b}']")
    whole(page, server, b)
    page.close()


def test_a_reset_clears_the_charts_and_the_new_epoch_is_drawn(server, browser):
    rid = paused_run(server, 80)
    page = browser.new_page()
    open_run(page, server, rid)
    whole(page, server, rid)
    assert httpx.post(f"{server}/api/runs/{rid}/reset", timeout=30).status_code == 200
    wait_for(lambda: len(series(page)["t"]) == 1)  # step 0 of the new epoch only
    assert max(ink(page)) == 0  # no line of one point
    assert httpx.post(f"{server}/api/runs/{rid}/step", json={"steps": 40},
                      timeout=60).status_code == 200
    # the frames of the new epoch follow its step 0 (the stream skips steps: latest wins)
    wait_for(lambda: series(page)["t"][-1] == pytest.approx(2.0))
    t = series(page)["t"]
    assert t[0] == 0 and t == sorted(t) and len(t) >= 2
    curves(page)
    open_run(page, server, rid)  # and the reloaded console has all its steps
    whole(page, server, rid)
    assert series(page)["t"][-1] == pytest.approx(2.0)
    page.close()


def test_the_speed_selector_shows_a_pace_it_does_not_list(server, browser):
    rid = paused_run(server, 5)
    r = httpx.put(f"{server}/api/runs/{rid}/speed", json={"speed": 20}, timeout=30)
    assert r.status_code == 200, r.text
    page = browser.new_page()
    for _ in range(RELOADS):
        open_run(page, server, rid)
        wait_for(lambda: page.evaluate("() => { const s = document.getElementById('run-speed');"
                                       " return s.selectedIndex >= 0 && s.value === '20' &&"
                                       " s.options[s.selectedIndex].text === '20'; }"),
                 timeout=10)
    page.close()


def test_a_long_run_loads_in_pages_and_is_kept_bounded_and_drawn_decimated(server, browser):
    rid = ended_run(server, 50)  # 1,000 steps; the page and the bound lowered to match
    rows = stored(server, rid)
    page = browser.new_page()
    asked: list[str] = []
    page.on("request", lambda r: f"/runs/{rid}/metrics" in r.url and asked.append(r.url))
    page.goto(server + "/")
    page.evaluate("() => Object.assign(covcon.history.constructor.limits, {page: 150, cap: 256})")
    page.click(f"#runs tbody tr[data-id='{rid}']")
    wait_for(lambda: (lambda s: s["run"] == rid and not s["loading"])(series(page)))
    assert len(asked) == -(-len(rows) // 150)  # every page, each from where the last ended
    assert all("epoch=0" in u for u in asked) and "since_step=" in asked[-1]
    s = series(page)
    t = s["t"]
    assert len(t) <= 256 and len(s["d"]) <= 256  # merged past the bound, the whole run kept:
    assert t[0] == 0 and t[-1] == rows[-1]["t"] and t == sorted(t)  # from its first step,
    assert max(b - a for a, b in itertools.pairwise(t)) < 1.0  # evenly (of 50 s),
    hs = [m["H"] for m in rows]
    assert (min(s["H"]), max(s["H"])) == (min(hs), max(hs))  # with its extremes
    curves(page)
    ms = page.evaluate("""() => { const h = covcon.history, t0 = performance.now();
        for (let i = 0; i < 10; i++) h.draw(document.getElementById('chart-h'),
                                            document.getElementById('chart-d'));
        return (performance.now() - t0) / 10; }""")
    assert ms < 50
    page.close()
