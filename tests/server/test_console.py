"""The console's modules in a real headless Chromium against a real ``covcon serve``: the
stream comes back after the server is killed and started again, the tables keep their rows
by id, the choices come from ``/api/vocabulary``, and the cells are fetched only when the
state changes."""

import time

import httpx
import pytest

from .conftest import SMALL, console_server, free_port, start_server, stop_server, wait_for
from .test_browser import chromium


def until(page, script: str, timeout: float = 30.0, arg=None):
    """Poll ``script`` (a function of ``arg``) in the page until it gives a truthy value
    (evaluated through Playwright, which the console's Content-Security-Policy lets by)."""
    return wait_for(lambda: page.evaluate(script, arg), timeout=timeout, interval=0.1)


def seen(page, fn, timeout: float = 15.0):
    """Wait until ``fn()`` is true of what the page's events recorded (Playwright delivers
    them only while it is called: the wait is the page's own)."""
    end = time.monotonic() + timeout
    while not fn():
        assert time.monotonic() < end, "condition not met in time"
        page.wait_for_timeout(100)


def text(page, selector: str) -> str:
    return page.text_content(selector) or ""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from console_server(tmp_path_factory, "console")


@pytest.fixture(scope="module")
def browser():
    with chromium(1500, 1000) as ctx:
        yield ctx


def small_run(base: str, **kw) -> str:
    r = httpx.post(base + "/api/runs", json={"scenario": SMALL, **kw}, timeout=60)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_the_stream_comes_back_after_the_server_is_killed_and_restarted(tmp_path, browser):
    db, port, vport = tmp_path / "k.sqlite", free_port(), free_port()
    flags = ("--viser-port", str(vport), "--no-zenoh", "--no-default-run")
    # (its waits are upper bounds for "never": a busy machine may take long to re-render
    # the embedded view and reconnect; 60 s each)
    proc, base = start_server(db, port, *flags)
    try:
        rid = small_run(base, start=True)
        url = f"{base}/api/runs/{rid}"
        wait_for(lambda: httpx.get(url + "/state").json()["t"] > 0.3, timeout=30)
        assert httpx.post(url + "/pause", timeout=30).status_code == 200  # paused: live
        step = httpx.get(url + "/state").json()["step"]
        page = browser.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
        sockets: list[str] = []
        page.on("websocket", lambda ws: "/stream" in ws.url and sockets.append(ws.url))
        views: list[str] = []
        page.on("framenavigated", lambda f: f.parent_frame is not None and views.append(f.url))
        page.goto(base + "/")
        until(page, "(k) => covcon.state && covcon.state.step === k && !!covcon.cells", arg=step)
        assert text(page, "#run-title") == rid and text(page, "#run-status") == "paused"
        assert text(page, "#conn") == "online" and len(sockets) == 1
        views_before = len(views)

        proc.kill()  # SIGKILL: no goodbye to anyone
        proc.wait(timeout=30)
        wait_for(lambda: text(page, "#conn").startswith("reconnecting (attempt "), timeout=60)
        assert "next try in" in text(page, "#conn")
        # a few tries fail, each waiting longer (a busy machine makes each try slower)
        wait_for(lambda: int(text(page, "#conn").split("attempt ")[1].split(",")[0]) >= 2,
                 timeout=60)

        proc, base2 = start_server(db, port, *flags)
        assert base2 == base
        wait_for(lambda: text(page, "#conn") == "online", timeout=60)
        # the run, live at the kill, is interrupted now: the list, the title, the status and
        # the state at the kill (its cells, for the same step) come back
        wait_for(lambda: text(page, "#run-status") == "interrupted", timeout=60)
        assert text(page, "#run-title") == rid
        wait_for(lambda: text(page, f"#runs tbody tr[data-id='{rid}'] .badge") == "interrupted",
                 timeout=60)
        assert page.evaluate("() => [covcon.state.step, !!covcon.cells]") == [step, True]
        seen(page, lambda: len(views) > views_before, timeout=60)  # the 3D view reloaded
        assert f":{vport}" in views[-1]

        # a live run on the new server streams into the same page
        # (the embedded view, loading again in software WebGL, may hold the page a while)
        new = small_run(base, start=True)
        page.click(f"#runs tbody tr[data-id='{new}']", timeout=60_000)
        wait_for(lambda: text(page, "#run-title") == new, timeout=60)
        until(page, "(id) => covcon.state && covcon.state.run_id === id", arg=new, timeout=60)
        t1 = page.evaluate("() => covcon.state.t")
        until(page, "(t1) => covcon.state.t > t1 + 0.5", arg=t1, timeout=60)  # its frames come
        assert sockets[-1].endswith(f"/runs/{new}/stream")
        assert page.evaluate("() => covcon.link.ws.readyState") == 1
        httpx.post(f"{base}/api/runs/{new}/stop", timeout=30)
        assert not errors, errors
        page.close()
    finally:
        stop_server(proc)


def test_the_runs_table_keeps_its_rows_across_refreshes(server, browser):
    older, newer = small_run(server), small_run(server, start=True, speed=1)
    page = browser.new_page()
    page.goto(server + "/?refresh=100")  # the runs list ten times a second
    page.wait_for_selector(f"#runs tbody tr[data-id='{older}']")
    first = page.query_selector("#runs tbody tr")
    assert first.get_attribute("data-id") == newer  # newest first
    page.evaluate("""() => { window.removed = 0; new MutationObserver((ms) => {
        for (const m of ms) for (const n of m.removedNodes) window.removed += n.nodeName === 'TR';
      }).observe(document.querySelector('#runs tbody'), {childList: true, subtree: true}); }""")
    t0 = float(first.query_selector("td:nth-child(4)").text_content())
    wait_for(lambda: float(first.query_selector("td:nth-child(4)").text_content()) > t0 + 0.3,
             timeout=20)  # its time moved on, in the same row
    for _ in range(3):
        page.click(f"#runs tbody tr[data-id='{older}']", timeout=2000)
        wait_for(lambda: text(page, "#run-title") == older)
        page.click("#runs tbody tr:first-child", timeout=2000)  # no "detached" retries
        wait_for(lambda: text(page, "#run-title") == newer)
    assert page.evaluate("(tr) => tr.isConnected && tr === document.querySelector("
                         "'#runs tbody tr')", first)
    assert page.evaluate("() => window.removed") == 0
    assert first.get_attribute("class") == "sel"
    httpx.post(f"{server}/api/runs/{newer}/stop", timeout=30)
    page.close()


def _shown(v) -> str:
    return v if v == "max" else (str(int(v)) if float(v).is_integer() else str(v))


def test_the_choices_come_from_the_vocabulary(server, browser):
    vocab = httpx.get(server + "/api/vocabulary").json()
    page = browser.new_page()
    page.goto(server + "/")
    page.wait_for_selector("#kind option", state="attached")
    page.wait_for_selector("#run-speed option", state="attached")

    def options(sel: str) -> list[list[str]]:
        return page.eval_on_selector_all(sel + " option", "os => os.map(o => [o.value, o.title])")

    kinds = options("#kind")
    assert [v for v, _ in kinds] == [k["name"] for k in vocab["partition_kinds"]]
    assert [t for _, t in kinds] == [f"{k['label']} {k['equation']}"
                                     for k in vocab["partition_kinds"]]
    assert options("#law") == [[x["name"], x["label"]] for x in vocab["laws"]]
    speeds = [_shown(s) for s in vocab["speeds"]]
    assert [v for v, _ in options("#speed")] == speeds
    assert [v for v, _ in options("#run-speed")] == speeds
    assert page.input_value("#speed") == "1"
    page.close()


def test_cells_follow_the_state_and_a_touched_slider_leaves_the_table_live(server, browser):
    rid = small_run(server)
    assert httpx.post(f"{server}/api/runs/{rid}/step", json={"steps": 3},
                      timeout=60).status_code == 200
    page = browser.new_page()
    asked: list[str] = []
    page.on("request", lambda r: f"/runs/{rid}/cells" in r.url and asked.append(r.url))
    page.goto(server + "/")
    page.wait_for_selector(f"#runs tbody tr[data-id='{rid}']")
    page.click(f"#runs tbody tr[data-id='{rid}']")
    until(page, "(rid) => covcon.state && covcon.state.run_id === rid && !!covcon.cells",
          arg=rid)
    n = len(asked)
    assert n == 1
    page.wait_for_timeout(3000)  # a paused run: its state does not change
    assert len(asked) == n

    def thumb(agent: str):  # (health 1: the thumb at the slider's right end)
        box = page.query_selector(f"#agents tbody tr[data-id='{agent}'] input").bounding_box()
        page.mouse.move(box["x"] + box["width"] - 3, box["y"] + box["height"] / 2)

    def health(agent: str) -> tuple[str, str]:
        cell = f"#agents tbody tr[data-id='{agent}'] td:nth-child(4)"
        return page.input_value(cell + " input"), text(page, cell + " span")

    def patch(agent: str, value: float) -> None:
        r = httpx.patch(f"{server}/api/runs/{rid}/agents/{agent}", json={"health": value},
                        timeout=30)
        assert r.status_code == 200, r.text

    # a click on a0's slider without moving it (the old console froze the table here)
    row = page.query_selector("#agents tbody tr[data-id='a0']")
    thumb("a0")
    page.mouse.down()
    page.mouse.up()
    assert health("a0") == ("1", " 1.00")
    patch("a0", 0.5)
    seen(page, lambda: len(asked) == n + 1)  # the edit's new state: its cells
    wait_for(lambda: health("a0") == ("0.5", " 0.50"))  # the table is live
    assert page.evaluate("(tr) => tr === document.querySelector("
                         "\"#agents tbody tr[data-id='a0']\")", row)  # the same row
    # a slider held down is not moved under the operator's hand; let go, it shows the state
    thumb("a1")
    page.mouse.down()
    patch("a1", 0.3)
    wait_for(lambda: health("a1")[1] == " 0.30")
    assert health("a1")[0] == "1"
    page.mouse.up()
    wait_for(lambda: health("a1") == ("0.3", " 0.30"))
    seen(page, lambda: len(asked) == n + 2)
    page.wait_for_timeout(1500)
    assert len(asked) == n + 2
    page.close()
