"""The team follows the operator: the demo run (the default of ``covcon serve``) re-forms on
a centroidal configuration of a dragged peak, and the coverage law is a live edit (REST,
the 3D view's panel, the console).

A drag is sent as the console sends it (web_assets/console.js, mouseup): ``PUT
/runs/{id}/density`` with the run's peaks from its state, the dragged one's mean changed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import httpx
import numba
import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon import sim
from covcon.server._settings import Settings
from covcon.server.api import create_app

from .conftest import free_port, settings, start_server, stop_server, wait_for

SIDE = 10.0  # m, the demo's field
TOL = 0.02 * SIDE  # every agent this close to its centroid
NEW_PEAK = [7.5, 2.5]  # dragged from (5, 5): 3.5 m, about 6 sigma
SETTLE_STEPS = 100  # 5 s at dt 0.05: the demo team gathers in 2-3 s
FOLLOW_STEPS = 400  # 20 s
FRESH_SEEDS = range(5)


@pytest.fixture(scope="module", autouse=True)
def one_numba_thread():
    """The fresh runs in this process on one thread (see tests/sim/conftest.py)."""
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(old)


def drag(client, rid: str, mean: list[float]) -> dict:
    """Peak 0 dragged to ``mean``; the state right after it (the reply)."""
    peaks = client.get(f"/api/runs/{rid}/state").json()["peaks"]
    body = {"peaks": [{**pk, "mean": mean} if k == 0 else pk for k, pk in enumerate(peaks)]}
    r = client.put(f"/api/runs/{rid}/density", json=body)
    assert r.status_code == 200, r.text
    return r.json()


def step(client, rid: str, steps: int) -> dict:
    r = client.post(f"/api/runs/{rid}/step", json={"steps": steps})
    assert r.status_code == 200, r.text
    return client.get(f"/api/runs/{rid}/state").json()


def centroid_errors(state: dict) -> np.ndarray:
    return np.array([np.hypot(a["p"][0] - a["centroid"][0], a["p"][1] - a["centroid"][1])
                     for a in state["agents"]])


def lowest_fresh_h(sc: sim.Scenario) -> float:
    """The lowest H after 20 s of five fresh seeded runs on the moved peak."""
    moved = sc.with_overrides({"density.peaks": [{"mean": NEW_PEAK, "sigma": p.sigma,
                                                  "weight": p.weight}
                                                 for p in sc.density.peaks]})
    return min(float(sim.simulate(moved, seed=s, t_final=FOLLOW_STEPS * sc.dt)
                     .metrics["H"][-1]) for s in FRESH_SEEDS)


def follows_a_drag(client, sc: sim.Scenario, create: dict) -> None:
    rid = client.post("/api/runs", json={**create, "speed": "max"}).json()["id"]
    before = step(client, rid, SETTLE_STEPS)
    assert centroid_errors(before).max() < TOL  # settled on the peak at (5, 5)
    dragged = drag(client, rid, NEW_PEAK)
    assert dragged["peaks"][0]["mean"] == NEW_PEAK
    assert centroid_errors(dragged).max() > 1.0  # the cells moved with the peak
    after = step(client, rid, FOLLOW_STEPS)
    assert after["t"] == pytest.approx((SETTLE_STEPS + FOLLOW_STEPS) * sc.dt)
    err = centroid_errors(after)
    assert err.max() < TOL, err
    near = [np.hypot(a["p"][0] - NEW_PEAK[0], a["p"][1] - NEW_PEAK[1]) for a in after["agents"]]
    assert max(near) < 2.0  # the whole team is around the new peak (~3 sigma)
    best = lowest_fresh_h(sc)
    assert after["H"] <= 1.10 * best, (after["H"], best)
    rows = client.get(f"/api/runs/{rid}/metrics?since_step={SETTLE_STEPS}").json()
    late = [m["step"] for m in rows if m["max_centroid_error"] >= TOL]
    assert late and late[-1] < SETTLE_STEPS + FOLLOW_STEPS  # it got there, and stays
    kinds = [(e["source"], e["kind"]) for e in client.get(f"/api/runs/{rid}/events").json()]
    assert kinds == [("rest", "step"), ("rest", "density"), ("rest", "step")]


@pytest.mark.slow  # long runs to the new centroidal configuration (not in scripts/test --quick)
def test_the_demo_team_follows_a_dragged_peak(client):
    follows_a_drag(client, sim.load_preset("demo"), {"preset": "demo"})


@pytest.mark.slow  # long runs to the new centroidal configuration (not in scripts/test --quick)
def test_the_demo_team_with_a_faulty_agent_follows_under_guaranteed_voronoi(client):
    """10 % faulty agents (one of ten, links delayed 0.25 s both ways: r = v_max tau = 0.5
    m, about the team's spacing) with guaranteed Voronoi cells [4.3] and the cost they are
    optimal for (1/2 ||q - p||^2): the agents steer to their guaranteed centroids. Raster
    256 pixels (4 cm) here and in the fresh runs, to keep the test short. (With 0.5 s, r = 1
    m, the team still follows within 3 s, but its H is 0.99-1.15x the lowest fresh one
    depending on the seed: the fresh runs themselves end up to 16 % apart.)"""
    sc = sim.load_preset("demo").with_overrides({
        "partition.kind": "gv", "partition.resolution": 256, "cost": "half",
        "agents.3.faulty": True, "agents.3.delay": 0.25})
    follows_a_drag(client, sc, {"scenario": sc.model_dump(mode="json", by_alias=True)})


def test_the_law_is_a_live_edit_over_rest(client):
    """Under the source's law (3.11) the demo team stalls after a drag; switching the law
    live makes it follow within a few seconds. Each switch is an event."""
    rid = client.post("/api/runs", json={"preset": "demo", "speed": "max"}).json()["id"]
    state = client.get(f"/api/runs/{rid}/state").json()
    assert state["controller"] == {"kind": "coverage", "law": "normalised"}
    step(client, rid, SETTLE_STEPS)
    r = client.put(f"/api/runs/{rid}/controller", json={"law": "source"})
    assert r.status_code == 200 and r.json()["controller"]["law"] == "source"
    drag(client, rid, NEW_PEAK)
    stalled = step(client, rid, 100)
    assert centroid_errors(stalled).max() > 1.0  # agents whose cells lost the peak stop
    client.put(f"/api/runs/{rid}/controller", json={"law": "normalised"})
    followed = step(client, rid, 100)
    assert centroid_errors(followed).max() < TOL
    events = client.get(f"/api/runs/{rid}/events").json()
    laws = [(e["source"], e["body"]) for e in events if e["kind"] == "controller"]
    assert laws == [("rest", {"law": "source"}), ("rest", {"law": "normalised"})]


def test_the_default_run_is_the_demo_and_a_preset_gives_the_source_run(tmp_path):
    default = Settings.model_fields["default_preset"].default
    assert default == "demo"
    with TestClient(create_app(settings(tmp_path, default_preset=default))) as c:
        (run,) = c.get("/api/runs").json()
        state = c.get(f"/api/runs/{run['id']}/state").json()
        assert run["preset"] == "demo" and state["controller"]["law"] == "normalised"
    with TestClient(create_app(settings(tmp_path, default_preset="ch3-s1"))) as c:
        run = c.get("/api/runs").json()[-1]
        state = c.get(f"/api/runs/{run['id']}/state").json()
        assert run["preset"] == "ch3-s1" and state["controller"]["law"] == "source"


def test_the_law_dropdown_of_the_3d_view(tmp_path):
    pytest.importorskip("viser")
    with TestClient(create_app(settings(tmp_path, viser=True, viser_port=free_port()))) as c:
        view = c.app.state.covcon.view
        rid = c.post("/api/runs", json={"preset": "ch3-s1", "speed": "max"}).json()["id"]
        run = c.app.state.covcon.runs.get(rid)
        wait_for(lambda: view.run_id == rid and view.last_push[0] == run.version)
        assert view.gui["law"].value == "source"
        view.gui["law"].value = "normalised"
        view.wait_edits()
        assert c.get(f"/api/runs/{rid}/state").json()["controller"]["law"] == "normalised"
        wait_for(lambda: view.last_push[0] == run.version)
        events = c.get(f"/api/runs/{rid}/events").json()
        assert [(e["source"], e["kind"], e["body"]) for e in events] == [
            ("viser", "controller", {"law": "normalised"})]
        c.put(f"/api/runs/{rid}/controller", json={"law": "source"})  # synced back quietly
        wait_for(lambda: view.gui["law"].value == "source")
        view.wait_edits()
        assert len(c.get(f"/api/runs/{rid}/events").json()) == 2


@pytest.mark.slow  # a real server and a browser (not in scripts/test --quick)
def test_the_law_selector_of_the_console(tmp_path):
    """In Chromium (skipped without it, as tests/server/test_browser.py): the console shows
    the selected run's law and switches it with PUT /controller."""
    chromium = os.environ.get("COVCON_CHROMIUM", "/usr/bin/chromium")
    if not Path(chromium).exists():
        pytest.skip(f"no Chromium at {chromium}")
    pw = pytest.importorskip("playwright.sync_api")
    proc, base = start_server(tmp_path / "c.sqlite", free_port(), "--no-viser", "--no-zenoh")
    profile = tempfile.mkdtemp(prefix="covcon-chromium-")
    try:
        (run,) = httpx.get(base + "/api/runs").json()  # the default run: the demo
        with pw.sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=chromium, headless=True,
                args=["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"])
            page = ctx.new_page()
            page.goto(base + "/")
            page.wait_for_function(f"() => document.getElementById('run-title').textContent"
                                   f" === '{run['id']}'")
            page.wait_for_function("() => document.getElementById('law').value === "
                                   "'normalised'")
            page.select_option("#law", "source")
            url = f"{base}/api/runs/{run['id']}"
            wait_for(lambda: httpx.get(url + "/state").json()["controller"]["law"] == "source")
            events = httpx.get(url + "/events").json()
            assert [(e["source"], e["kind"], e["body"]) for e in events] == [
                ("rest", "controller", {"law": "source"})]
            ctx.close()
    finally:
        stop_server(proc)
        shutil.rmtree(profile, ignore_errors=True)
