"""REST routes through the app with its lifespan (TestClient)."""

import math
import re
import threading

import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app

from .conftest import SMALL, settings, wait_for


def make_run(client, **kw):
    body = {"scenario": SMALL, "speed": "max", **kw}
    r = client.post("/api/runs", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def test_health_config_and_presets(client):
    assert client.get("/api/health").json()["status"] == "ok"
    cfg = client.get("/api/config").json()
    assert cfg["viser_url"] is None and cfg["auth"] is False and "numpy" in cfg["versions"]
    presets = client.get("/api/presets").json()
    ids = {p["id"] for p in presets}
    assert {"ch3-s1", "ch4-s1"} <= ids
    full = client.get("/api/presets/ch4-s1").json()
    assert full["partition"]["kind"] == "gv"
    assert client.get("/api/presets/nope").status_code == 404


def test_scenarios_are_validated_and_stored(client, small):
    r = client.post("/api/scenarios", json={"scenario": small, "name": "mine"})
    assert r.status_code == 201
    sid = r.json()["id"]
    assert client.get(f"/api/scenarios/{sid}").json()["scenario"]["name"] == "small"
    yaml_text = "field: {rectangle: [0, 0, 5, 5]}\nagents: [{model: single}, {model: single}]\n"
    assert client.post("/api/scenarios", json={"content": yaml_text}).status_code == 201
    bad = client.post("/api/scenarios", json={"content": "field: [", "format": "yaml"})
    assert bad.status_code == 422 and "not valid YAML" in bad.text
    bad = client.post("/api/scenarios", json={"scenario": {**small, "dt": -1}})
    assert bad.status_code == 422
    assert bad.json()["detail"][0]["loc"][-1] == "dt"
    assert len(client.get("/api/scenarios").json()) == 2
    run = client.post("/api/runs", json={"scenario_id": sid}).json()
    assert run["name"] == "small"


def test_run_lifecycle_step_pause_stop_reset(client):
    run = make_run(client)
    rid = run["id"]
    assert run["status"] == "created" and run["fleet"] == rid
    r = client.post(f"/api/runs/{rid}/step", json={"steps": 10})
    assert r.json()["status"] == "paused" and r.json()["steps"] == 10
    st = client.get(f"/api/runs/{rid}/state").json()
    assert st["step"] == 10 and st["t"] == pytest.approx(0.5)
    assert client.post(f"/api/runs/{rid}/start").json()["status"] == "running"
    assert client.post(f"/api/runs/{rid}/step", json={"steps": 1}).status_code == 409
    assert client.post(f"/api/runs/{rid}/start").status_code == 409
    wait_for(lambda: client.get(f"/api/runs/{rid}").json()["steps"] > 30)
    assert client.post(f"/api/runs/{rid}/pause").json()["status"] == "paused"
    # (a step in flight when the pause was answered is stored after the answer)
    wait_for(lambda: client.get(f"/api/runs/{rid}/metrics").json()[-1]["step"]
             == client.get(f"/api/runs/{rid}").json()["steps"])
    steps = client.get(f"/api/runs/{rid}").json()["steps"]
    metrics = client.get(f"/api/runs/{rid}/metrics").json()
    assert [m["step"] for m in metrics] == list(range(steps + 1))  # every step stored
    assert client.post(f"/api/runs/{rid}/reset").json()["steps"] == 0
    assert client.get(f"/api/runs/{rid}/metrics").json()[-1]["step"] == 0
    assert len(client.get(f"/api/runs/{rid}/metrics?epoch=0").json()) == steps + 1
    assert client.post(f"/api/runs/{rid}/stop").json()["status"] == "stopped"
    assert client.patch(f"/api/runs/{rid}/agents/a0", json={"health": 0.5}).status_code == 409
    kinds = [e["kind"] for e in client.get(f"/api/runs/{rid}/events").json()]
    assert kinds == ["step", "start", "pause", "reset", "stop"]  # every command recorded


def test_run_finishes_at_t_final(client, small):
    rid = make_run(client, scenario={**small, "t_final": 1.0}, start=True)["id"]
    wait_for(lambda: client.get(f"/api/runs/{rid}").json()["status"] == "finished")
    run = client.get(f"/api/runs/{rid}").json()
    assert run["steps"] == 20 and run["t"] == pytest.approx(1.0)
    assert len(client.get(f"/api/runs/{rid}/metrics").json()) == 21


def test_operator_edits_change_the_state_and_are_recorded(client):
    rid = make_run(client)["id"]
    client.post(f"/api/runs/{rid}/step", json={"steps": 5})
    before = client.get(f"/api/runs/{rid}/state").json()
    st = client.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.3, "alpha": 2.0,
                                                           "gains": {"k1": 4.0}}).json()
    a1 = next(a for a in st["agents"] if a["id"] == "a1")
    assert a1["health"] == 0.3 and a1["alpha"] == 2.0 and a1["gains"]["k1"] == 4.0
    st = client.put(f"/api/runs/{rid}/density",
                    json={"peaks": [{"mean": [5, 5], "sigma": 0.8, "weight": 2}]}).json()
    assert st["peaks"] == [{"mean": [5.0, 5.0], "sigma": 0.8, "weight": 2.0}]
    assert st["agents"][0]["centroid"] != before["agents"][0]["centroid"]
    st = client.put(f"/api/runs/{rid}/partition", json={"kind": "gv"}).json()
    assert st["partition"]["kind"] == "gv"
    st = client.put(f"/api/runs/{rid}/links/a0/a2", json={"delay": 0.5}).json()
    assert st["links"] == [{"source": "a0", "target": "a2", "delay": 0.5}]
    st = client.post(f"/api/runs/{rid}/agents/a3/hold").json()
    assert next(a for a in st["agents"] if a["id"] == "a3")["mode"] == "hold"
    st = client.post(f"/api/runs/{rid}/agents/a3/resume").json()
    assert next(a for a in st["agents"] if a["id"] == "a3")["mode"] == "track"
    st = client.patch(f"/api/runs/{rid}/agents/a2", json={"faulty": True, "delay": 0.3}).json()
    a2 = next(a for a in st["agents"] if a["id"] == "a2")
    assert a2["faulty"] and a2["delay"] == 0.3
    client.post(f"/api/runs/{rid}/step", json={"steps": 8})
    st = client.get(f"/api/runs/{rid}/state").json()
    assert next(a for a in st["agents"] if a["id"] == "a2")["uncertainty"] > 0
    events = client.get(f"/api/runs/{rid}/events").json()
    assert [e["kind"] for e in events] == ["step", "agent", "density", "partition", "link",
                                           "hold", "track", "agent", "step"]
    assert all(e["source"] == "rest" for e in events)


def test_the_controller_law_is_a_recorded_live_edit(client):
    rid = make_run(client)["id"]
    assert client.get(f"/api/runs/{rid}/state").json()["controller"] == {
        "kind": "coverage", "law": "source"}
    r = client.put(f"/api/runs/{rid}/controller", json={"law": "normalised"})
    assert r.status_code == 200 and r.json()["controller"]["law"] == "normalised"
    client.post(f"/api/runs/{rid}/step", json={"steps": 2})
    assert client.get(f"/api/runs/{rid}/state").json()["controller"]["law"] == "normalised"
    events = client.get(f"/api/runs/{rid}/events").json()
    assert [(e["kind"], e["body"]) for e in events][:1] == [("controller",
                                                             {"law": "normalised"})]
    assert client.put("/api/runs/nope/controller", json={"law": "source"}).status_code == 404
    client.post(f"/api/runs/{rid}/stop")
    assert client.put(f"/api/runs/{rid}/controller",
                      json={"law": "source"}).status_code == 409


@pytest.mark.parametrize(("method", "path", "body", "loc"), [
    ("patch", "agents/a0", {"health": 1.5}, "health"),
    ("patch", "agents/a0", {"alpha": 0}, "alpha"),
    ("patch", "agents/a0", {"delay": -1}, "delay"),
    ("patch", "agents/a0", {"bogus": 1}, "bogus"),
    ("patch", "agents/a0", {"gains": {"k1": -1}}, "k1"),
    ("put", "density", {"peaks": [{"mean": [5, 5], "sigma": 0}]}, "sigma"),
    ("put", "density", {"peaks": [{"mean": [50, 5], "sigma": 1}]}, "mean"),
    ("put", "density", {"peaks": []}, "peaks"),
    ("put", "links/a0/a1", {"delay": -0.1}, "delay"),
    ("put", "partition", {"kind": "nope"}, "kind"),
    ("put", "controller", {"law": "cortes"}, "law"),
    ("put", "controller", {}, "law"),
    ("put", "controller", {"law": "source", "gain": 2}, "gain"),
    ("post", "step", {"steps": 0}, "steps"),
])
def test_bad_edits_get_422_naming_the_field_and_change_nothing(client, method, path, body,
                                                              loc):
    rid = make_run(client)["id"]
    before = client.get(f"/api/runs/{rid}/state").json()
    r = getattr(client, method)(f"/api/runs/{rid}/{path}", json=body)
    assert r.status_code == 422, r.text
    assert loc in [str(x) for x in r.json()["detail"][0]["loc"]]
    assert client.get(f"/api/runs/{rid}/state").json() == before
    assert client.get(f"/api/runs/{rid}/events").json() == []


def test_nan_malformed_json_and_unknown_fields(client, small):
    rid = make_run(client)["id"]
    url = f"/api/runs/{rid}/agents/a0"
    for raw in ('{"health": NaN}', '{"health": Infinity}', '{"health": 0.5', "[]", ""):
        r = client.patch(url, content=raw, headers={"content-type": "application/json"})
        assert r.status_code == 422, raw
    r = client.post("/api/runs", json={"preset": "ch3-s1", "extra": 1})
    assert r.status_code == 422
    r = client.post("/api/runs", json={"preset": "ch3-s1", "scenario": small})
    assert r.status_code == 422
    bad = {**small, "agents": [{"model": "double", "p": [20, 1]}]}
    r = client.post("/api/runs", json={"scenario": bad})
    assert r.status_code == 422 and "outside the field" in r.text
    state = client.get(f"/api/runs/{rid}/state").json()
    assert all(math.isfinite(a["p"][0]) for a in state["agents"])


def test_unknown_ids_and_sizes(client, small):
    assert client.get("/api/runs/nope").status_code == 404
    assert client.get("/api/runs/nope/state").status_code == 404
    assert client.post("/api/runs/nope/start").status_code == 404
    assert client.post("/api/runs", json={"preset": "nope"}).status_code == 404
    rid = make_run(client)["id"]
    assert client.patch(f"/api/runs/{rid}/agents/zz", json={"health": 1}).status_code == 404
    assert client.put(f"/api/runs/{rid}/links/a0/zz", json={"delay": 1}).status_code == 404
    big = {**small, "agents": [{"model": "single"}] * 6000}
    assert client.post("/api/runs", json={"scenario": big}).status_code == 422
    huge = "x" * 5_000_000
    r = client.post("/api/scenarios", content=huge, headers={"content-type": "application/json"})
    assert r.status_code == 413

    def chunks():  # no content-length: the limit still holds while streaming
        for _ in range(50):
            yield b"x" * 100_000

    r = client.post("/api/scenarios", content=chunks(),
                    headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_fleet_conflict(client, small):
    make_run(client, fleet="lab")
    r = client.post("/api/runs", json={"scenario": small, "fleet": "lab"})
    assert r.status_code == 409


def test_exports_json_and_csv(client):
    rid = make_run(client)["id"]
    client.post(f"/api/runs/{rid}/step", json={"steps": 3})
    csv_text = client.get(f"/api/runs/{rid}/metrics?format=csv").text
    assert csv_text.splitlines()[0].startswith("step,t,H")
    assert len(csv_text.strip().splitlines()) == 5
    traj = client.get(f"/api/runs/{rid}/trajectory").json()
    assert len(traj) == 4 * 4 and {"agent", "x", "y", "z", "yaw", "vx", "vy"} <= set(traj[0])
    assert client.get(f"/api/runs/{rid}/trajectory?format=xml").status_code == 422


def test_stream_sends_the_latest_state_and_edits_show_up(client):
    rid = make_run(client)["id"]
    with client.websocket_connect(f"/api/runs/{rid}/stream") as ws:
        first = ws.receive_json()
        assert first["run_id"] == rid and first["step"] == 0
        client.put(f"/api/runs/{rid}/density",
                   json={"peaks": [{"mean": [8, 2], "sigma": 1.0, "weight": 1}]})
        msg = ws.receive_json()
        assert msg["peaks"][0]["mean"] == [8.0, 2.0]


def test_many_clients_poll_and_stream_while_edits_arrive(client, small):
    rid = make_run(client, scenario={**small, "t_final": 600}, speed=5.0, start=True)["id"]
    errors: list = []
    stop = threading.Event()

    def poll():
        while not stop.is_set():
            r = client.get(f"/api/runs/{rid}/state")
            if r.status_code != 200:
                errors.append(r.status_code)

    threads = [threading.Thread(target=poll) for _ in range(4)]
    for t in threads:
        t.start()
    frames = 0
    try:
        with client.websocket_connect(f"/api/runs/{rid}/stream") as ws:
            for k in range(20):
                r = client.patch(f"/api/runs/{rid}/agents/a{k % 4}",
                                 json={"health": 0.5 + k / 50})
                assert r.status_code == 200, r.text
                frames += 1 if ws.receive_json()["run_id"] == rid else 0
    finally:
        stop.set()
        for t in threads:
            t.join()
    assert not errors and frames == 20
    assert len(client.get(f"/api/runs/{rid}/events").json()) == 21


def test_sweep_runs_in_the_background(client):
    r = client.post("/api/sweeps", json={"preset": "ch3-s1", "count": 2, "t_final": 0.5,
                                         "jobs": 1})
    assert r.status_code == 201
    sid = r.json()["id"]
    out = wait_for(lambda: (s := client.get(f"/api/sweeps/{sid}").json())["status"]
                   == "finished" and s, timeout=60)
    assert out["done"] == 2 and len(out["results"]) == 2 and len(out["mean"]["t"]) == 11
    assert client.post("/api/sweeps", json={"preset": "ch3-s1"}).status_code == 422
    assert client.post("/api/sweeps", json={"preset": "ch3-s1", "count": 1,
                                            "overrides": {"nope": 1}}).status_code == 422


def test_token_rule(tmp_path, small):
    with pytest.raises(ValueError, match="COVCON_TOKEN"):
        create_app(settings(tmp_path, host="0.0.0.0"))
    token = "s3cret-token-0123456789"
    app = create_app(settings(tmp_path, host="0.0.0.0", token=token))
    with TestClient(app) as c:
        assert c.get("/api/runs").status_code == 401  # beyond loopback reads need it too
        assert c.get("/api/runs", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        assert c.post("/api/runs", json={"scenario": small}).status_code == 401
        bad = {"Authorization": "Bearer wrong-token-0123456789"}
        assert c.post("/api/runs", json={"scenario": small}, headers=bad).status_code == 401
        ok = {"Authorization": f"Bearer {token}"}
        assert c.post("/api/runs", json={"scenario": small}, headers=ok).status_code == 201


def test_cors_is_closed_unless_listed(tmp_path):
    with TestClient(create_app(settings(tmp_path))) as c:
        r = c.options("/api/runs", headers={"Origin": "http://evil.example",
                                             "Access-Control-Request-Method": "POST"})
        assert "access-control-allow-origin" not in r.headers
    app = create_app(settings(tmp_path, cors_origins=["http://lab.local"]))
    with TestClient(app) as c:
        r = c.get("/api/health", headers={"Origin": "http://lab.local"})
        assert r.headers["access-control-allow-origin"] == "http://lab.local"


def test_default_run_at_startup(tmp_path):
    with TestClient(create_app(settings(tmp_path, default_preset="ch3-s1"))) as c:
        runs = c.get("/api/runs").json()
        assert len(runs) == 1 and runs[0]["preset"] == "ch3-s1"


def test_extreme_but_valid_values_do_not_break_the_run(client):
    rid = make_run(client)["id"]
    r = client.put(f"/api/runs/{rid}/partition", json={"comm_range": 5.6e307})
    assert r.status_code == 200
    r = client.put(f"/api/runs/{rid}/density", json={"peaks": [{"mean": [5, 5],
                                                                 "sigma": 5e-324}]})
    assert r.status_code == 422
    assert client.post(f"/api/runs/{rid}/step", json={"steps": 3}).json()["steps"] == 3


def test_an_engine_failure_fails_that_run_only(client):
    rid = make_run(client)["id"]
    other = make_run(client)["id"]
    run = client.app.state.covcon.runs.get(rid)
    run.submit(lambda: run.engine.inject_fault("raise"))  # its next step raises
    client.post(f"/api/runs/{rid}/start")
    wait_for(lambda: client.get(f"/api/runs/{rid}").json()["status"] == "failed")
    events = client.get(f"/api/runs/{rid}/events").json()
    assert events[-1]["kind"] == "error" and "boom" in events[-1]["body"]["error"]
    assert client.post(f"/api/runs/{other}/step", json={"steps": 2}).json()["steps"] == 2


def test_console_page_assets_and_cells(client):
    page = client.get("/")
    assert page.status_code == 200 and "/assets/console.js" in page.text
    # every ES module the entry module reaches is served, and none loads anything remote
    todo, seen = ["console.js"], {}
    while todo:
        name = todo.pop()
        js = client.get(f"/assets/{name}")
        assert js.status_code == 200, name
        assert "http://" not in js.text and "https://" not in js.text, name  # no CDN
        seen[name] = js.text
        todo += [m for m in re.findall(r"""from\s+["']\./([\w.-]+\.js)["']""", js.text)
                 if m not in seen]
    assert len(seen) > 3 and any("new WebSocket" in t for t in seen.values()), sorted(seen)
    rid = make_run(client)["id"]
    exact = client.get(f"/api/runs/{rid}/cells").json()
    assert exact["method"] == "exact" and len(exact["polygons"]) == 4
    client.put(f"/api/runs/{rid}/partition", json={"kind": "gv"})
    raster = client.get(f"/api/runs/{rid}/cells?max_pixels=32").json()
    labels = raster["labels"]
    assert raster["method"] == "raster" and len(labels) <= 32 and len(labels[0]) <= 32
    assert {v for row in labels for v in row} <= {-2, -1, 0, 1, 2, 3}


def test_cells_carry_their_exact_boundaries(client):
    import numpy as np

    def area(points):
        x, y = np.array(points).T
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))

    rid = make_run(client)["id"]
    exact = client.get(f"/api/runs/{rid}/cells").json()
    rings = {r["agent"]: r["points"] for r in exact["boundaries"]}
    assert [rings[a] for a in exact["agents"]] == exact["polygons"]  # the exact polygons
    client.put(f"/api/runs/{rid}/partition", json={"kind": "mw"})
    client.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.3})  # unequal weights
    mw = client.get(f"/api/runs/{rid}/cells?max_pixels=64").json()
    assert mw["method"] == "raster" and {r["agent"] for r in mw["boundaries"]} <= set(
        mw["agents"])
    # the rings tile the 10 m x 10 m field (up to the chords of arcs simplified to within a
    # quarter of a 64th of it); an Apollonius arc keeps many vertices
    assert sum(area(r["points"]) for r in mw["boundaries"]) == pytest.approx(100.0, rel=1e-3)
    assert max(len(r["points"]) for r in mw["boundaries"]) > 12


def test_a_search_mission_runs_live_like_headless(client):
    """A scenario with a `search` section runs the chapter 6 mission live: same seed, same
    steps as `sim.simulate` headless; the state carries the search side and the metrics
    the mission's."""
    import numpy as np

    from covcon import sim

    sc = sim.load_preset("ch6-lab").with_overrides({"search.start_delay": 1.0})
    body = sc.model_dump(mode="json", by_alias=True)
    run = client.post("/api/runs", json={"scenario": body, "seed": 3}).json()
    rid = run["id"]
    assert client.post(f"/api/runs/{rid}/step", json={"steps": 30}).status_code == 200
    st = client.get(f"/api/runs/{rid}/state").json()
    ref = sim.simulate(sc, seed=3, t_final=3.0)
    assert st["step"] == ref.steps == 30
    np.testing.assert_allclose([a["p"] for a in st["agents"]], ref.positions[-1], atol=1e-9)
    assert st["metrics"]["H_exact"] == pytest.approx(ref.metrics["H_exact"][-1], rel=1e-9)
    assert st["metrics"]["map_entropy"] == pytest.approx(ref.metrics["map_entropy"][-1])
    s = st["search"]
    # decisions every 0.2 s = 2 steps from t = 1 s: steps 10, 12, ..., 28
    assert s["started"] and s["version"] == 10 and len(s["targets"]) == 3
    np.testing.assert_allclose([v["p"] for v in s["vehicles"]], ref.search["positions"][-1])
    horizon = sc.search.horizon
    for v in s["vehicles"]:
        assert len(v["plan"]) == horizon + 1 and v["plan"][0] == v["p"]
    assert st["peaks"] == []  # the priority is the maps', not editable peaks
    r = client.put(f"/api/runs/{rid}/density",
                   json={"peaks": [{"mean": [1, 1], "sigma": 0.3, "weight": 1}]})
    assert r.status_code == 409
    rows = client.get(f"/api/runs/{rid}/metrics").json()
    assert len(rows) == 31 and rows[-1]["detected_targets"] == ref.metrics["detected_targets"][-1]
    # operator edits still apply to the service vehicles
    r = client.patch(f"/api/runs/{rid}/agents/{st['agents'][0]['id']}", json={"health": 0.5})
    assert r.status_code == 200 and r.json()["agents"][0]["health"] == 0.5
    # a plain run has no search side
    plain = make_run(client)
    assert client.get(f"/api/runs/{plain['id']}/state").json()["search"] is None


def test_an_edit_that_would_make_a_command_non_finite_is_422_and_changes_nothing(client):
    rid = client.post("/api/runs", json={"preset": "ch3-s1"}).json()["id"]  # mw: 2 alpha / h
    before = client.get(f"/api/runs/{rid}/state").json()
    r = client.patch(f"/api/runs/{rid}/agents/2", json={"alpha": 6.6e306})
    assert r.status_code == 422 and "non-finite command" in r.text
    after = client.get(f"/api/runs/{rid}/state").json()
    assert after["agents"] == before["agents"]


def test_a_failed_start_closes_what_it_opened_and_frees_the_database(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    app = create_app(settings(tmp_path, zenoh=True, zenoh_config=bad, default_preset="ch3-s1"))
    with pytest.raises(Exception, match="could not start|Zenoh"), TestClient(app):
        pass
    with TestClient(create_app(settings(tmp_path))) as c:  # the lock was released
        assert c.get("/api/runs").json() == []  # the default run was never created
