"""The 3D view follows the console's replay (issue 30): ``PUT /view {"run_id", "step"}``
draws that stored step of the run, replayed by the replay service's worker process, in a
real Chromium on Viser's page, checked by pixels through the client's camera (as
test_presets_seen does): each agent's glyph where the frame puts it and not where the
other frame does, the cells in their agents' colours, the density of the edit in force;
``GET /view`` reports the step; leaving the replay follows the live run again; a run the
server no longer holds (only the store has it) can be shown; unknown runs and steps are
404, bad fields 422; the console's slider drives it (web_assets/replay.js). Screenshots
are kept (``$COVCON_SHOTS_DIR``) to look at."""

from __future__ import annotations

import time

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.view import _geometry as geo

from ._view3d import open_view, patch, projection, shot, show
from .conftest import SMALL, free_port, keep_shot, settings, wait_for
from .test_browser import chromium
from .test_console_layers import open_run
from .test_console_replay import seek
from .test_presets_seen import VIEW_H, VIEW_W, serving

MOVED = [{"mean": [3, 7], "sigma": 1.5}, {"mean": [7, 3], "sigma": 1.5}]  # the edit
SIZE = 10.0  # SMALL's field


def put_view(base: str, body: dict) -> httpx.Response:
    return httpx.put(f"{base}/api/view", json=body, timeout=60)


def frame_drawn(view, step: int, rid: str) -> None:
    """Wait until the view has drawn the replayed frame of ``step`` (its panel says so)."""
    wait_for(lambda: view._frame is not None and view._frame.step == step
             and view._frame.state.run_id == rid, timeout=30)


def uv_of(project, agents) -> np.ndarray:
    return np.array([project(np.array([*a["p"], a["z"] + 0.006 * SIZE])) for a in agents])


def glyph_at(img: np.ndarray, uv) -> bool:
    px = patch(img, uv, r=12)
    return px is not None and (px.min(axis=2) < 235).sum() >= 15


def look(view, page, path) -> None:
    """A screenshot of every layer, to look at (no pixel rule: a shorter settle)."""
    show(view)
    page.wait_for_timeout(1200)
    page.screenshot(path=str(path))
    keep_shot(path)


def density_at(view, x: float, y: float) -> float:
    x0, y0, x1, y1 = view.density_extent
    ny, nx = view.density.shape
    return float(view.density[int((y - y0) / (y1 - y0) * ny), int((x - x0) / (x1 - x0) * nx)])


@pytest.mark.slow  # a browser (not in scripts/test --quick)
def test_the_view_follows_the_replayed_step(tmp_path):
    with serving(tmp_path) as (base, state), chromium(1500, 1000) as browser:
        view = state.view
        api = f"{base}/api"
        r = httpx.post(f"{api}/runs", json={"scenario": SMALL, "speed": "max"}, timeout=30)
        rid = r.json()["id"]
        httpx.post(f"{api}/runs/{rid}/step", json={"steps": 20}, timeout=60).raise_for_status()
        httpx.put(f"{api}/runs/{rid}/density", json={"peaks": MOVED},
                  timeout=30).raise_for_status()
        httpx.post(f"{api}/runs/{rid}/agents/a3/hold", timeout=30).raise_for_status()
        httpx.post(f"{api}/runs/{rid}/step", json={"steps": 20}, timeout=60).raise_for_status()
        last = httpx.get(f"{api}/runs/{rid}/state", timeout=30).json()["step"]
        assert last == 40
        frames = {k: httpx.get(f"{api}/runs/{rid}/frame", params={"step": k},
                               timeout=60).json() for k in (0, last)}

        page = browser.new_page()
        page.set_viewport_size({"width": VIEW_W, "height": VIEW_H})
        client = open_view(page, view)
        wait_for(lambda: view.run_id == rid and view.last_push[0] >= 0, timeout=30)
        # the client's camera, as it reports it, is the one the view framed the run with
        # (a client that connected before the run was drawn is framed after: wait for it)
        wait_for(lambda: view._framed is not None and np.allclose(
            client.camera.position, view._framed.position, atol=1e-3) and np.allclose(
            client.camera.look_at, view._framed.look_at, atol=1e-3), timeout=30)
        page.wait_for_timeout(500)
        project = projection(client, (VIEW_H, VIEW_W))
        uv = {k: uv_of(project, f["agents"]) for k, f in frames.items()}
        far = np.linalg.norm(uv[0] - uv[last], axis=1) > 30  # agents that moved on screen
        assert far.sum() >= 2, ("the agents hardly moved between the frames", uv)

        timings = []
        for k in (0, last):
            t0 = time.perf_counter()
            r = put_view(base, {"run_id": rid, "step": k})
            assert r.status_code == 200, r.text
            frame_drawn(view, k, rid)
            timings.append(time.perf_counter() - t0)
            got = r.json()
            assert (got["run_id"], got["following"], got["step"], got["epoch"]) == \
                (rid, rid, k, 0)
            assert abs(got["t"] - frames[k]["t"]) < 1e-9
            assert httpx.get(f"{api}/view", timeout=10).json()["step"] == k
            # the panel says it replays and offers no edits
            assert f"replay: step {k}, t = {frames[k]['t']:.2f} s" in view.gui["status"].content
            assert view.gui["play"].disabled and view.gui["health"].disabled
            assert not any(n.startswith("peaks/") for n in view.nodes)  # nothing to drag
            assert "trails" not in view.nodes  # (no line across a jump of the slider)
            # the glyphs' positions are the frame's (to the float32 Viser sends)
            pos = np.asarray(view.nodes["agents/ugv"].batched_positions)[:, :2]
            assert np.allclose(pos, [a["p"] for a in frames[k]["agents"]], atol=1e-4)
            # the density of the edit in force then: the peaks at (3, 3) and (7, 7) at
            # step 0, moved to (3, 7) and (7, 3) at the last step
            hi, lo = ((3, 3), (3, 7)) if k == 0 else ((3, 7), (3, 3))
            assert density_at(view, *hi) > 5 * density_at(view, *lo), k

            # what a person sees: a glyph where this frame puts each agent, none where the
            # other frame does (for the agents that moved far enough on screen)
            other = last if k == 0 else 0
            img = shot(view, page, ("agents/uav", "agents/ugv"),
                       tmp_path / f"replay-{k}-agents.png").astype(float)
            missing = [a["id"] for a, at in zip(frames[k]["agents"], uv[k], strict=True)
                       if not glyph_at(img, at)]
            stale = [a["id"] for a, at, f in zip(frames[k]["agents"], uv[other], far,
                                                 strict=True) if f and glyph_at(img, at)]
            assert not missing and not stale, (k, missing, stale)
            # the cells alone: at each agent's centroid of the frame, its colour over the
            # background (translucent fills, 0.45); a held agent has no cell (the engine
            # leaves it out of the partition): a3 at the last step
            owners = frames[k]["cells"]["agents"]
            assert (k == 0) == ("a3" in owners)
            assert ("cells/3" in view.nodes) == (k == 0)
            fills = shot(view, page, tuple(n for n in view.nodes if n.startswith("cells/")),
                         tmp_path / f"replay-{k}-cells.png").astype(float)
            bg = np.median(fills[5:25, 5:25].reshape(-1, 3), axis=0)
            cols = geo.colours(len(frames[k]["agents"])).astype(float)
            blends = bg + 0.45 * (cols - bg)
            for i, a in enumerate(frames[k]["agents"]):
                if a["id"] not in owners:
                    continue
                px = patch(fills, project(np.array([*a["centroid"], 0.0])), r=2)
                assert px is not None, a["id"]
                seen = np.median(px.reshape(-1, 3), axis=0)
                assert int(np.argmin(np.linalg.norm(blends - seen, axis=1))) == i, \
                    (k, a["id"], seen, blends[i])
            look(view, page, tmp_path / f"replay-{k}-all.png")
        print("PUT /view -> frame drawn, s:", [round(x, 3) for x in timings],
              "draw (unpickle + scene), s:", [round(x, 4) for x in view.frame_draw_s])

        # bad requests: unknown run or step 404, bad fields 422; none changes what is shown
        assert put_view(base, {"run_id": "nope", "step": 0}).status_code == 404
        assert put_view(base, {"run_id": rid, "step": last + 100}).status_code == 404
        assert put_view(base, {"run_id": rid, "step": 0, "epoch": 7}).status_code == 404
        for bad in ({"run_id": rid, "step": -1}, {"step": 3}, {"run_id": rid, "epoch": 0},
                    {"run_id": rid, "step": "x"}, {"run_id": rid, "step": 1, "extra": 1}):
            assert put_view(base, bad).status_code == 422, bad
        assert httpx.get(f"{api}/view", timeout=10).json()["step"] == last

        # leaving the replay: the live run again, edits back, and it follows new steps
        r = put_view(base, {"run_id": rid})
        assert r.status_code == 200 and r.json()["step"] is None and r.json()["t"] is None
        run = state.runs.get(rid)
        wait_for(lambda: view._frame is None and view.last_push[0] == run.version, timeout=30)
        assert not view.gui["play"].disabled and "replay" not in view.gui["status"].content
        httpx.post(f"{api}/runs/{rid}/step", json={"steps": 5}, timeout=60).raise_for_status()
        wait_for(lambda: view.last_push[0] == run.version and run.snapshot["step"] == 45,
                 timeout=30)
        pos = np.asarray(view.nodes["agents/ugv"].batched_positions)[:, :2]
        assert np.allclose(pos, [a["p"] for a in run.snapshot["agents"]], atol=1e-4)
        assert any(n.startswith("peaks/") for n in view.nodes)  # draggable again

        # a run only the store has (the server forgot it, as it does old ended runs)
        httpx.post(f"{api}/runs/{rid}/stop", timeout=30).raise_for_status()
        del state.runs.live[rid]
        r = put_view(base, {"run_id": rid})  # without a step: its newest (last) stored step
        assert r.status_code == 200 and r.json()["step"] == 45, r.text
        frame_drawn(view, 45, rid)
        r = put_view(base, {"run_id": rid, "step": 30})
        assert r.status_code == 200 and r.json()["step"] == 30, r.text
        frame_drawn(view, 30, rid)
        f30 = httpx.get(f"{api}/runs/{rid}/frame", params={"step": 30}, timeout=60).json()
        img = shot(view, page, ("agents/uav", "agents/ugv"),
                   tmp_path / "replay-stored-agents.png").astype(float)
        missing = [a["id"] for a, at in zip(f30["agents"], uv_of(project, f30["agents"]),
                                            strict=True) if not glyph_at(img, at)]
        assert not missing, missing
        show(view)
        # the panel, opened, says what is shown (markdown rendered in the page)
        page.get_by_text("CovCon 3D view").first.click()
        page.get_by_text(f"replay: step 30, t = {f30['t']:.2f} s").first.wait_for(
            state="visible", timeout=30000)
        look(view, page, tmp_path / "replay-panel.png")
        page.close()

        # the console leads: selecting the run shows its newest state (the last stored
        # step), its slider sends the frame shown, leaving the replay sends the run again
        con = browser.new_page()
        open_run(con, base, rid)
        wait_for(lambda: view.shown is not None and view.shown[2] == 45, timeout=30)
        seek(con, 10)
        wait_for(lambda: view.shown is not None and view.shown[2] == 10, timeout=30)
        frame_drawn(view, 10, rid)
        con.locator("#view3d").scroll_into_view_if_needed()
        con.wait_for_timeout(2000)  # (the console's embedded view renders it)
        con.screenshot(path=str(tmp_path / "replay-console.png"))
        keep_shot(tmp_path / "replay-console.png")
        con.click("#replay-live")
        wait_for(lambda: view.shown is not None and view.shown[2] == 45, timeout=30)
        frame_drawn(view, 45, rid)
        con.close()


def test_curved_cells_of_a_frame_and_the_newest_request_wins(tmp_path, small):
    """Multiplicatively weighted (mw) cells of a frame: each agent's ring filled
    (triangulated: a ring need not be convex) and every exact boundary outlined; of two
    requests, the one that took the later ticket wins whichever is applied last (no
    browser)."""
    sc = {**small, "partition": {"kind": "mw"}}
    with TestClient(create_app(settings(tmp_path, viser=True, viser_port=free_port()))) as c:
        view = c.app.state.covcon.view
        rid = c.post("/api/runs", json={"scenario": sc, "speed": "max"}).json()["id"]
        # a weaker a1: its weight sqrt(h / alpha) shrinks, its cell a disc-like Apollonius one
        c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.3}).raise_for_status()
        c.post(f"/api/runs/{rid}/step", json={"steps": 20}).raise_for_status()
        r = c.put("/api/view", json={"run_id": rid, "step": 10, "epoch": 0})
        assert r.status_code == 200 and r.json()["step"] == 10, r.text
        frame_drawn(view, 10, rid)
        frame = view._frame
        for i, ring in enumerate(frame.cells):
            h = view.nodes[f"cells/{i}"]
            t = np.asarray(h.vertices, dtype=float)[np.asarray(h.faces)][..., :2]  # (T, 3, 2)
            e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
            area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
            x, y = ring[:, 0], ring[:, 1]
            exact = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
            assert abs(area - exact) < 1e-3 * exact, (i, area, exact)  # the ring, filled
        # (a non-convex ring is triangulated, not fanned from its first vertex)
        assert any(len(view.nodes[f"cells/{i}"].vertices) - 2 != len(ring)  # (2: anchors)
                   for i, ring in enumerate(frame.cells))
        assert "cells/raster" not in view.nodes and view.boundaries is frame.boundaries
        assert len(view.nodes["cells/boundary"].points) > 20  # curved: many chords
        assert "density" in view.nodes and view.density is not None
        # frames played forward draw a trail; a jump back starts it again
        for k in (14, 18):  # (a trail keeps a sample per 10 s / 60)
            c.put("/api/view", json={"run_id": rid, "step": k}).raise_for_status()
            frame_drawn(view, k, rid)
        assert len(view.nodes["trails"].points) > 0
        c.put("/api/view", json={"run_id": rid, "step": 2}).raise_for_status()
        frame_drawn(view, 2, rid)
        assert "trails" not in view.nodes
        # two requests in flight: the later ticket wins, though applied first
        older, newer = view.ticket(), view.ticket()
        c.put("/api/view", json={"run_id": rid, "step": 3})  # (takes its own, later, ticket)
        assert c.get("/api/view").json()["step"] == 3
        view.follow(rid, newer)  # stale: a later request (the PUT) was applied
        assert c.get("/api/view").json()["step"] == 3
        assert not view.show_frame(rid, (0, 5, 0.25), b"", older)
        assert c.get("/api/view").json()["step"] == 3
        assert c.put("/api/view", json={"run_id": rid}).json()["step"] is None
