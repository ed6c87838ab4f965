"""The Viser 3D view, checked through Viser's server-side handles after state changes."""

import asyncio
import socket

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server import _schemas as S
from covcon.server.api import create_app

from .conftest import SMALL, free_port, settings, wait_for


@pytest.fixture
def app(tmp_path):
    with TestClient(create_app(settings(tmp_path, viser=True,
                                        viser_port=free_port()))) as c:
        yield c, c.app.state.covcon.view


def make_run(client, scenario=SMALL, **kw):
    r = client.post("/api/runs", json={"scenario": scenario, "speed": "max", **kw})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def drawn(view, rid, client):
    """Wait until the view has drawn the run's newest state."""
    run = client.app.state.covcon.runs.get(rid)
    wait_for(lambda: view.run_id == rid and view.last_push[0] == run.version, timeout=10)
    return run


def pixel(view, x, y):
    """The drawn density at (x, y)."""
    x0, y0, x1, y1 = view.density_extent
    ny, nx = view.density.shape
    return view.density[int((y - y0) / (y1 - y0) * ny), int((x - x0) / (x1 - x0) * nx)]


def test_config_reports_the_port_viser_really_took(tmp_path):
    with socket.socket() as busy:  # the asked-for port is taken: Viser moves on
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with TestClient(create_app(settings(tmp_path, viser=True, viser_port=port))) as c:
            url = c.get("/api/config").json()["viser_url"]
            assert url.startswith("http://127.0.0.1:") and not url.endswith(f":{port}")
            page = httpx.get(url + "/", timeout=5)
            assert page.status_code == 200 and "<html" in page.text.lower()
            assert c.get("/api/view").json()["viser_url"] == url


def test_view_follows_the_newest_run_or_the_one_asked_for(app):
    client, view = app
    first = make_run(client)
    drawn(view, first, client)
    second = make_run(client)
    drawn(view, second, client)
    r = client.put("/api/view", json={"run_id": first})
    assert r.status_code == 200 and r.json()["following"] == first
    drawn(view, first, client)
    assert view.gui["run"].value == first
    assert client.put("/api/view", json={"run_id": "nope"}).status_code == 404
    assert client.put("/api/view", json={"run_id": None}).json()["following"] is None
    drawn(view, second, client)


def test_view_route_without_viser(client):
    assert client.get("/api/view").json() == {"enabled": False, "viser_url": None,
                                              "following": None, "run_id": None,
                                              "read_only": False, "step": None,
                                              "epoch": None, "t": None}
    assert client.put("/api/view", json={"run_id": None}).status_code == 409


def test_scene_has_every_layer(app, small):
    client, view = app
    sc = {**small, "agents": [{**a, "body_radius": 0.2} for a in small["agents"]],
          "field": {"polygon": [[0, 0], [10, 0], [10, 10], [0, 10]],
                    "obstacles": [[[4, 4], [6, 4], [5, 6]]]},
          "partition": {"kind": "gv"}}
    rid = make_run(client, sc)
    client.post(f"/api/runs/{rid}/step", json={"steps": 20})
    client.patch(f"/api/runs/{rid}/agents/a2", json={"faulty": True, "delay": 0.5})
    client.post(f"/api/runs/{rid}/agents/a3/hold")
    client.post(f"/api/runs/{rid}/step", json={"steps": 20})
    drawn(view, rid, client)
    nodes = view.nodes
    for name in ("field", "obstacle0", "density", "cells/raster", "cells/boundary",
                 "agents/ugv", "centroids", "collision", "uncertainty", "trails",
                 "peaks/0", "peaks/1"):
        assert name in nodes, name
    assert len(nodes["agents/ugv"].batched_positions) == 4
    # the camera starts framing the whole 10 m x 10 m field from above at an angle
    cam = view.server.initial_camera
    # the box of the field and the altitudes, looked at from its centre
    assert np.allclose(cam.look_at[:2], (5, 5)) and 0 <= cam.look_at[2] < 1
    assert cam.position[1] < 0 < cam.position[2]
    badges = [h.text for k, h in nodes.items() if k.startswith("badges/")]
    assert any("a3" in b and "HOLD" in b for b in badges)
    labels = [h.text for k, h in nodes.items() if k.startswith("links/label")]
    assert any("a2 faulty 0.50 s" in t for t in labels)
    # the gv raster has neutral pixels; the label raster owns every free pixel
    assert (view.cell_owner == -1).any() and {0, 1, 2} <= set(np.unique(view.cell_owner))
    # the obstacle (a triangle) is extruded: 6 vertices, 2 caps + 3 walls of 2 triangles
    assert nodes["obstacle0"].vertices.shape == (6, 3) and len(nodes["obstacle0"].faces) == 8


def test_a_moved_peak_moves_the_density_layer(app):
    client, view = app
    rid = make_run(client)
    drawn(view, rid, client)
    before = view.nodes["density"].image.copy()
    low = pixel(view, 3, 7)
    assert low < 0.2 * pixel(view, 3, 3)
    peaks = [{"mean": [3, 7], "sigma": 1.5}, {"mean": [7, 7], "sigma": 1.5}]
    assert client.put(f"/api/runs/{rid}/density", json={"peaks": peaks}).status_code == 200
    drawn(view, rid, client)
    assert not np.array_equal(view.nodes["density"].image, before)
    assert pixel(view, 3, 7) > 5 * low and pixel(view, 3, 3) < pixel(view, 3, 7) / 5
    assert np.allclose(view.nodes["peaks/0"].position[:2], [3, 7])


def test_a_health_change_changes_the_cells(app, small):
    client, view = app
    rid = make_run(client, {**small, "partition": {"kind": "mw"}})
    client.post(f"/api/runs/{rid}/step", json={"steps": 5})
    run = drawn(view, rid, client)
    view.gui["agent"].value = "a1"
    view.sync(force=True)
    area, image = view.cell_area.copy(), view.nodes["cells/raster"].image.copy()
    r = client.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.3})
    assert r.status_code == 200
    drawn(view, rid, client)
    assert view.cell_area[1] < 0.7 * area[1]  # its weight sqrt(h / alpha) shrank [4.9]
    assert not np.array_equal(view.nodes["cells/raster"].image, image)
    # the slider shows the new health, and showing it was no edit of the view's own
    assert view.gui["health"].value == pytest.approx(0.3)
    view.wait_edits()
    events = client.get(f"/api/runs/{rid}/events").json()
    assert [(e["source"], e["kind"]) for e in events][-1:] == [("rest", "agent")]
    assert all(e["source"] == "rest" for e in events)
    assert run.snapshot["agents"][1]["health"] == 0.3


def test_edits_from_the_view_are_events_with_source_viser(app):
    client, view = app
    rid = make_run(client)
    client.post(f"/api/runs/{rid}/step", json={"steps": 5})
    run = drawn(view, rid, client)
    cells = [h.vertices.copy() for k, h in view.nodes.items()
             if k.startswith("cells/") and k[6:].isdigit()]
    # a peak drag as the browser sends it: Viser's transform-controls update message
    from viser import _messages

    handle = view.nodes["peaks/0"]
    msg = _messages.TransformControlsUpdateMessage(handle.name, (1.0, 0.0, 0.0, 0.0),
                                                   (2.0, 8.0, 0.0))
    asyncio.run_coroutine_threadsafe(
        view.server.scene._handle_transform_controls_updates(0, msg),
        view.server.get_event_loop()).result(timeout=5)
    wait_for(lambda: run.snapshot["peaks"][0]["mean"] == [2.0, 8.0])
    view.gui["agent"].value = "a2"
    view.gui["health"].value = 0.5
    view.gui["hold"].value = True  # a button press
    view.gui["kind"].value = "mw"
    view.wait_edits()
    drawn(view, rid, client)
    events = client.get(f"/api/runs/{rid}/events").json()
    kinds = [(e["source"], e["kind"]) for e in events]
    assert kinds == [("rest", "step"), ("viser", "density"), ("viser", "agent"),
                     ("viser", "hold"), ("viser", "partition")], kinds
    assert events[2]["body"] == {"agent": "a2", "health": 0.5}
    snap = client.get(f"/api/runs/{rid}/state").json()
    a2 = snap["agents"][2]
    assert a2["health"] == 0.5 and a2["mode"] == "hold" and snap["partition"]["kind"] == "mw"
    assert "cells/raster" in view.nodes and not any(
        k.startswith("cells/") and k[6:].isdigit() for k in view.nodes)
    assert cells  # the exact cells were drawn before the switch to mw
    # a rejected edit tells the operator and changes nothing
    view.gui["agent"].value = "a0"
    client.post(f"/api/runs/{rid}/stop")
    view.gui["alpha"].value = 2.0
    view.wait_edits()
    assert "live run" in view.message
    assert len(client.get(f"/api/runs/{rid}/events").json()) == len(events) + 1  # the stop


def test_play_pause_and_speed_from_the_view(app):
    client, view = app
    rid = make_run(client, speed=1.0)
    run = drawn(view, rid, client)
    view.gui["play"].value = True
    view.wait_edits()
    assert run.status == "running"
    view.gui["speed"].value = "max"
    view.gui["pause"].value = True
    view.wait_edits()
    assert run.status == "paused" and run.speed == "max"
    kinds = [(e["source"], e["kind"]) for e in client.get(f"/api/runs/{rid}/events").json()]
    assert kinds == [("viser", "start"), ("viser", "speed"), ("viser", "pause")]


def test_search_layers_follow_the_chapter_6_snapshot(app):
    client, view = app
    rid = make_run(client)
    run = drawn(view, rid, client)
    values = np.zeros((20, 20))
    values[5, 15] = 1.0
    run.map_layer = lambda: (values, (0.0, 0.0, 10.0, 10.0))
    search = S.SearchOut.model_validate({
        "vehicles": [{"id": "u1", "p": [1, 1], "yaw": 0.5, "plan": [[1, 1], [2, 2], [3, 3]]},
                     {"id": "u2", "p": [9, 1], "yaw": 2.0, "plan": [[9, 1], [8, 2]]}],
        "detected": [True, False], "targets": [[2, 8], [8, 8]],
        "regions": [[1, 7, 3, 9], [7, 7, 9, 9]], "version": 1, "versions": [1, 1, 1, 1],
        "started": True})
    run.state_out = run.state_out.model_copy(update={"search": search})
    run.version += 1
    drawn(view, rid, client)
    n = view.nodes
    assert len(n["search/vehicles"].batched_positions) == 2
    assert len(n["search/plans"].points) == 3 and len(n["search/regions"].points) == 8
    assert n["search/targets"].colors.tolist() == [[22, 163, 74], [220, 38, 38]]
    img = n["search/map"].image  # as the raster: row 0 at the lowest y
    assert np.unravel_index(np.argmax(img[..., 3]), img.shape[:2]) == (5, 15)


def test_a_live_chapter_6_mission_draws_its_search_vehicles_and_maps(app):
    """A real ch6-lab run (search from t = 1 s): the view draws its three search vehicles,
    their look-ahead paths and the maps, and the map layer changes as the search senses."""
    from covcon import sim

    client, view = app
    # the search UAVs start inside the uncertainty regions, so their reports reshape them
    sc = sim.load_preset("ch6-lab").with_overrides({
        "search.start_delay": 1.0,
        "search.vehicles.positions": [[0.5, 2.0], [2.0, 0.6], [2.1, 2.0]]})
    rid = make_run(client, sc.model_dump(mode="json", by_alias=True))
    client.post(f"/api/runs/{rid}/step", json={"steps": 12})
    run = drawn(view, rid, client)
    n = view.nodes
    assert len(n["search/vehicles"].batched_positions) == 3
    horizon = sc.search.horizon
    assert len(n["search/plans"].points) == 3 * horizon  # a segment per look-ahead step
    assert len(n["search/targets"].points) == 3
    before = n["search/map"].image.copy()
    client.post(f"/api/runs/{rid}/step", json={"steps": 20})
    drawn(view, rid, client)
    assert run.snapshot["search"]["version"] > 1
    assert not np.array_equal(view.nodes["search/map"].image, before)
