"""Looking back in the console (web_assets/replay.js), in a real headless Chromium against a
real ``covcon serve``: the slider shows replayed frames (GET /frame) in the field (agents
where the frame puts them), the agents table (an edit in force or not yet) and the H
chart's cursor; play advances it; a fork at the step shown is selected, names its parent
and draws the parent's H(t) under its own. Moving the slider never changes the run."""

import httpx
import numpy as np
import pytest

from .conftest import SMALL, console_server, keep_shot, wait_for
from .test_browser import chromium
from .test_console import until
from .test_console_layers import near, open_run, pixels, to_canvas, watch

pytestmark = pytest.mark.slow  # a browser (not in scripts/test --quick)

COLORS = [(0x25, 0x63, 0xEB), (0xDC, 0x26, 0x26), (0x16, 0xA3, 0x4A), (0x93, 0x33, 0xEA)]
EXTENT = (0, 0, 10, 10)  # SMALL's field
GREY = (0x9C, 0xA3, 0xAF)  # the parent's dashed curve (charts.js)

# the chart's columns holding the cursor (#111827) in the plot area
CURSOR = """() => {
  const c = document.getElementById("chart-h"), g = c.getContext("2d");
  const {data, width, height} = g.getImageData(0, 0, c.width, c.height);
  const cols = [];
  for (let u = 29; u < width - 6; u++) {
    let n = 0;
    for (let v = 17; v < height - 15; v++) {
      const i = (v * width + u) * 4;
      if (data[i + 3] > 200 && data[i] < 40 && data[i + 1] < 40 && data[i + 2] < 60) n++;
    }
    if (n > 0.6 * (height - 32)) cols.push(u);
  }
  return cols;
}"""

INK = """([id, rgb]) => {
  const c = document.getElementById(id), g = c.getContext("2d");
  const {data} = g.getImageData(30, 17, c.width - 36, c.height - 32);
  let n = 0;
  for (let i = 0; i < data.length; i += 4)
    if (data[i + 3] > 100 && Math.abs(data[i] - rgb[0]) + Math.abs(data[i + 1] - rgb[1])
        + Math.abs(data[i + 2] - rgb[2]) < 40) n++;
  return n;
}"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from console_server(tmp_path_factory, "replay")


@pytest.fixture(scope="module")
def browser():
    with chromium(1500, 1000) as ctx:
        yield ctx


def seek(page, step: int) -> None:
    """Move the slider to ``step`` (as a drag does, once the bar shows) and wait for its
    frame."""
    until(page, "() => !document.getElementById('replay').hidden", timeout=60)
    page.evaluate("""(k) => { const s = document.getElementById("replay-step");
        s.value = String(k); s.dispatchEvent(new Event("input")); }""", step)
    try:
        until(page, "(k) => covcon.replay.frame && covcon.replay.frame.step === k", arg=step,
              timeout=60)
    except AssertionError:
        seen = page.evaluate("""() => { const r = covcon.replay;
            return {step: r.step, frame: r.frame && r.frame.step, busy: r.busy, run: r.run,
                    msg: document.getElementById("replay-msg").textContent}; }""")
        raise AssertionError(f"no frame of step {step}: {seen}") from None
    page.wait_for_timeout(150)  # (drawn in the same task; the charts at the next frame)


def health_shown(page, agent: str) -> str:
    return page.evaluate("""(id) => [...document.querySelectorAll("#agents tbody tr")]
        .find((tr) => tr.cells[0].textContent === id).cells[3].textContent.trim()""", agent)


def agents_at(img: np.ndarray, frame: dict) -> list[int]:
    """Per agent, the pixels of its colour around where ``frame`` puts it."""
    out = []
    for i, a in enumerate(frame["agents"]):
        u, v = to_canvas(img, EXTENT, *a["p"])
        out.append(near(img, u, v, COLORS[i], radius=7, tol=30))
    return out


def test_the_slider_replays_frames_play_advances_and_a_fork_compares(server, browser,
                                                                     tmp_path):
    base = server
    sc = {**SMALL, "agents": [{**a, "p": [1 + 2 * i, 1 + i]} for i, a in
                              enumerate(SMALL["agents"])], "t_final": 100}
    rid = httpx.post(base + "/api/runs", json={"scenario": sc}, timeout=60).json()["id"]
    step = lambda k: httpx.post(f"{base}/api/runs/{rid}/step", json={"steps": k}, timeout=60)  # noqa: E731
    assert step(40).status_code == 200
    assert httpx.patch(f"{base}/api/runs/{rid}/agents/a1", json={"health": 0.3},
                       timeout=60).status_code == 200
    assert step(40).json()["steps"] == 80
    frames = {k: httpx.get(f"{base}/api/runs/{rid}/frame", params={"step": k},
                           timeout=60).json() for k in (0, 80)}
    moved = [np.hypot(*np.subtract(a["p"], b["p"])) for a, b in
             zip(frames[0]["agents"], frames[80]["agents"], strict=True)]
    assert min(moved) > 0.3, moved  # (the agents left their start: step 0 looks different)

    page = browser.new_page()
    errors = watch(page)
    open_run(page, base, rid)
    until(page, "() => !document.getElementById('replay').hidden && "
                "document.getElementById('replay-step').max === '80'", timeout=60)

    # the field: each agent where the frame puts it, at step 0 and at step 80
    seek(page, 0)
    img0 = pixels(page)
    seek(page, 80)
    img80 = pixels(page)
    at0, at80 = agents_at(img0, frames[0]), agents_at(img80, frames[80])
    assert min(at0) >= 20 and min(at80) >= 20, (at0, at80)
    gone = agents_at(img80, frames[0])  # at step 80, nobody is where step 0 had them
    assert max(gone) < min(at0) / 2, (gone, at0)

    # the agents table: the health edit of step 40 is not yet in force at step 20
    seek(page, 20)
    assert health_shown(page, "a1") == "1.00"
    cursor20 = page.evaluate(CURSOR)
    seek(page, 70)
    assert health_shown(page, "a1") == "0.30"
    cursor70 = page.evaluate(CURSOR)
    assert cursor20 and cursor70 and min(cursor70) > max(cursor20) + 50, (cursor20, cursor70)
    keep = tmp_path / "replay-step70.png"
    page.screenshot(path=str(keep), full_page=True)
    keep_shot(keep)

    # play: from step 0 at 64x the frames move on by themselves
    seek(page, 0)
    page.select_option("#replay-speed", "16")
    page.click("#replay-play")
    until(page, "() => covcon.replay.frame && covcon.replay.frame.step >= 30", timeout=60)
    page.click("#replay-play")  # pause the replay
    until(page, "() => !covcon.replay.playing", timeout=10)

    # the run never changed
    rec = httpx.get(f"{base}/api/runs/{rid}", timeout=30).json()
    assert rec["steps"] == 80 and rec["status"] == "paused"

    # a fork at step 40: selected, naming its parent, the parent's H(t) dashed under its own
    seek(page, 40)
    page.click("#replay-fork")
    until(page, "(rid) => covcon.run && covcon.run !== rid", arg=rid, timeout=60)
    fork = page.evaluate("() => covcon.run")
    rec = httpx.get(f"{base}/api/runs/{fork}", timeout=30).json()
    assert (rec["parent"], rec["parent_step"], rec["status"]) == (rid, 40, "paused")
    wait_for(lambda: "forked from" in (page.text_content("#run-parent") or ""), timeout=30)
    assert httpx.post(f"{base}/api/runs/{fork}/step", json={"steps": 20},
                      timeout=60).status_code == 200
    wait_for(lambda: page.evaluate(INK, ["chart-h", list(GREY)]) > 60, timeout=30)
    keep = tmp_path / "replay-fork.png"
    page.screenshot(path=str(keep), full_page=True)
    keep_shot(keep)
    assert not errors, errors
