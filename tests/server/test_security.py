"""Beyond loopback and against hostile pages and input: the Host and Origin guard, the
console's headers, reads behind the token (or the read token), the read-only 3D view, and
scenarios that try to be too large or too slow."""

import base64
import time

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from covcon import sim
from covcon.server.api import create_app

from .conftest import SMALL, answered, free_port, settings

TOKEN = "s3cret-token-0123456789"
READ = "read-only-token-0123456789"
BEARER = {"Authorization": f"Bearer {TOKEN}"}


def make_run(c, headers=None, **kw):
    r = c.post("/api/runs", json={"scenario": SMALL, "speed": "max", **kw}, headers=headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


# --- Host and Origin ---------------------------------------------------------------------

@pytest.mark.parametrize("host, status", [
    ("127.0.0.1:8000", 200), ("localhost:8000", 200), ("[::1]:8000", 200),
    ("10.1.2.3", 200),  # an IP address cannot be rebound
    ("testserver", 200),  # listed in trusted_hosts (conftest)
    ("evil.example", 400), ("evil.example:8000", 400), ("127.0.0.1.evil.example", 400),
    ("", 400), ("a b", 400), ("x:80; script-src *", 400), ("[evil]:80", 400)])
def test_a_host_header_must_name_this_server(client, host, status):
    r = client.get("/api/health", headers={"host": host})
    assert r.status_code == status, r.text
    if status == 400:
        assert "COVCON_TRUSTED_HOSTS" in r.json()["detail"]


def test_trusted_hosts_extend_the_names(tmp_path):
    with TestClient(create_app(settings(tmp_path, trusted_hosts=["covcon.lab"]))) as c:
        assert c.get("/", headers={"host": "covcon.lab:8000"}).status_code == 200
        assert c.get("/", headers={"host": "other.lab"}).status_code == 400
        with pytest.raises(WebSocketDisconnect):  # the stream too
            with c.websocket_connect("/api/runs/x/stream", headers={"host": "other.lab"}):
                pass


def test_cross_origin_changes_and_streams_are_refused(tmp_path):
    with TestClient(create_app(settings(tmp_path, cors_origins=["http://lab.local:9000"]))
                    ) as c:
        rid = make_run(c)
        start = f"/api/runs/{rid}/start"
        evil = {"Origin": "http://evil.example"}
        r = c.post(start, headers=evil)  # a cross-site form: body-less, so no preflight
        assert r.status_code == 403 and "COVCON_CORS_ORIGINS" in r.text
        assert c.post(start, headers={"Origin": "null"}).status_code == 403
        assert c.post(start, headers={"Sec-Fetch-Site": "cross-site"}).status_code == 403
        assert c.get(f"/api/runs/{rid}", headers=evil).status_code == 200  # reads: CORS
        assert c.app.state.covcon.runs.get(rid).status == "created"  # nothing started
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect(f"/api/runs/{rid}/stream", headers=evil):
                pass
        # the same origin, a listed one, and clients that are not browsers pass
        assert c.post(start, headers={"Origin": "http://testserver"}).status_code == 200
        assert c.post(f"/api/runs/{rid}/pause",
                      headers={"Origin": "http://lab.local:9000"}).status_code == 200
        assert c.post(start).status_code == 200
        with c.websocket_connect(f"/api/runs/{rid}/stream",
                                 headers={"Origin": "http://testserver"}) as ws:
            assert ws.receive_json()["run_id"] == rid


def test_the_console_page_has_a_content_security_policy(tmp_path):
    with TestClient(create_app(settings(tmp_path))) as c:
        r = c.get("/", headers={"host": "127.0.0.1:8000"})
        csp = dict(p.strip().split(" ", 1) for p in r.headers["content-security-policy"]
                   .split(";"))
        assert csp["script-src"] == "'self'" and csp["frame-ancestors"] == "'none'"
        assert csp["connect-src"] == "'self' ws://127.0.0.1:8000 wss://127.0.0.1:8000"
        assert csp["frame-src"] == "'none'"  # no 3D view in this app
        assert r.headers["x-frame-options"] == "DENY"
        assert c.get("/api/health").headers["x-content-type-options"] == "nosniff"


# --- reads behind the token ----------------------------------------------------------------

def ws_token(token: str) -> list[str]:
    """The subprotocols a browser sends its token in."""
    return ["covcon", "bearer." + base64.urlsafe_b64encode(token.encode()).decode().rstrip("=")]


def test_beyond_loopback_reads_and_the_stream_need_a_token(tmp_path):
    app = create_app(settings(tmp_path, host="0.0.0.0", token=TOKEN, read_token=READ))
    with TestClient(app) as c:
        rid = make_run(c, headers=BEARER)
        reader = {"Authorization": f"Bearer {READ}"}
        for path in ("/api/health", "/api/config", "/api/runs", f"/api/runs/{rid}/state",
                     f"/api/runs/{rid}/metrics", "/api/presets", "/api/scenarios"):
            assert c.get(path).status_code == 401, path
            assert c.get(path, headers=reader).status_code == 200, path
        r = c.post(f"/api/runs/{rid}/start", headers=reader)
        assert r.status_code == 403 and "read token" in r.text
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect(f"/api/runs/{rid}/stream"):
                pass
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect(f"/api/runs/{rid}/stream",
                                     subprotocols=ws_token("wrong-token-0123456789")):
                pass
        with c.websocket_connect(f"/api/runs/{rid}/stream", subprotocols=ws_token(READ)) as ws:
            assert ws.accepted_subprotocol == "covcon"  # a browser needs it echoed
            assert ws.receive_json()["run_id"] == rid
        with c.websocket_connect(f"/api/runs/{rid}/stream", headers=BEARER) as ws:
            assert ws.receive_json()["run_id"] == rid
        # the database path only for the token's holder
        assert c.get("/api/config", headers=reader).json()["db"] is None
        assert c.get("/api/config", headers=BEARER).json()["db"].endswith("covcon.sqlite")


def test_a_read_token_on_loopback_guards_the_reads_too(tmp_path):
    with pytest.raises(ValueError, match="COVCON_READ_TOKEN needs COVCON_TOKEN"):
        create_app(settings(tmp_path, read_token=READ))
    with TestClient(create_app(settings(tmp_path, token=TOKEN, read_token=READ))) as c:
        rid = make_run(c, headers=BEARER)
        assert c.get(f"/api/runs/{rid}/state").status_code == 401  # also the fast path
        r = c.get(f"/api/runs/{rid}/state", headers={"Authorization": f"Bearer {READ}"})
        assert r.status_code == 200 and r.json()["run_id"] == rid


def test_loopback_without_a_token_stays_open(client):
    rid = make_run(client)
    assert client.get(f"/api/runs/{rid}/state").status_code == 200
    assert client.get("/api/config").json()["db"].endswith("covcon.sqlite")
    assert client.get("/api/view").json()["read_only"] is False


# --- the 3D view ---------------------------------------------------------------------------

def test_with_a_token_the_3d_view_is_read_only(tmp_path):
    pytest.importorskip("viser")
    from covcon.server.view._edits import Edits

    app = create_app(settings(tmp_path, token=TOKEN, viser=True, viser_port=free_port()))
    with TestClient(app) as c:
        view = c.app.state.covcon.view
        assert c.get("/api/view").json()["read_only"] is True
        rid = make_run(c, headers=BEARER)
        run = c.app.state.covcon.runs.get(rid)
        end = time.monotonic() + 10
        while not (view.run_id == rid and view.last_push[0] == run.version):
            assert time.monotonic() < end, "the view did not draw the run"
            time.sleep(0.02)
        assert set(view.gui) == {"status", "message", "plot_H", "plot_d"}  # no controls
        assert "Read-only" in view.gui["message"].content and rid in view.gui["status"].content
        assert "cells/0" in view.nodes and not any(k.startswith("peaks/") for k in view.nodes)
        assert view.server.request_share_url() is None  # no public tunnel, ever
    applied = []
    edits = Edits(lambda _: None, read_only=True)
    edits.submit(run, applied.append)
    edits.submit_latest(run, applied.append)
    edits.wait()
    edits.close()
    assert applied == []


# --- hostile input ----------------------------------------------------------------------------

BOMB = ("field: {rectangle: [0, 0, 10, 10]}\nagents: [{model: single}]\n"
        "a: &a [[1, 1], [2, 1], [2, 2]]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\n"
        "field2: [*b, *b, *b, *b, *b, *b, *b, *b]\n")


def test_yaml_aliases_and_deep_nesting_are_refused(client):
    r = client.post("/api/scenarios", json={"content": BOMB, "format": "yaml"})
    assert r.status_code == 422 and "aliases" in r.text
    assert r.json()["detail"][0]["loc"] == ["body", "content"]
    for fmt, deep in (("yaml", "[" * 5000 + "]" * 5000), ("json", "[" * 5000 + "]" * 5000)):
        r = client.post("/api/scenarios", json={"content": deep, "format": fmt})
        assert r.status_code == 422, (fmt, r.text)
    with pytest.raises(sim.ScenarioError, match="aliases"):  # the CLI's path too
        sim.parse_scenario_text(BOMB, "my.yaml")


@pytest.mark.parametrize("path, value, loc", [
    ("field", {"polygon": [[0, 0], [1, 0], [1, 1]] * 334}, ["field", "polygon"]),
    ("field", {"rectangle": [0, 0, 10, 10], "obstacles": [[[1, 1], [2, 1], [2, 2]]] * 101},
     ["field", "obstacles"]),
    ("links", [{"from": 0, "to": 1, "delay": 0.1}] * 10_001, ["links"]),
    ("report_times", [1.0] * 1001, ["report_times"]),
    ("agents", [{"model": "single"}] * 5001, ["agents"]),
    ("density", {"peaks": [{"mean": [1, 1], "sigma": 1}] * 65}, ["density", "peaks"]),
    ("description", "x" * 10_001, ["description"])])
def test_every_list_has_a_cap(client, path, value, loc, small):
    r = client.post("/api/runs", json={"scenario": {**small, path: value}})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][2:] == loc


def test_a_scenario_over_its_time_budget_is_refused_and_stopped(tmp_path):
    slow = {"field": {"rectangle": [0, 0, 100, 100]}, "agents": [{"model": "single"}] * 3000,
            "placement": {"min_separation": 1.5}}  # cannot fit: minutes of attempts
    with TestClient(create_app(settings(tmp_path, scenario_budget_s=1.0))) as c:
        make_run(c)  # the worker is up (its start is not counted)
        # refused by the budget: without it the check would run for minutes
        r = answered(lambda: c.post("/api/runs", json={"scenario": slow}), timeout=120)
        assert r.status_code == 413 and "took over 1 s" in r.text
        r = c.post("/api/scenarios", json={"content": sim.load_preset("ch3-s1").model_dump_json(
            by_alias=True), "format": "json"})
        assert r.status_code == 201  # a fresh worker
        assert len(c.get("/api/runs").json()) == 1  # no run came of the slow one


def test_integer_queries_and_override_paths_are_bounded(client):
    rid = make_run(client)
    for q in ("epoch=99999999999999999999999", "since_step=-1", "limit=0",
              "since_step=9223372036854775808"):
        assert client.get(f"/api/runs/{rid}/trajectory?{q}").status_code == 422, q
    r = client.get(f"/api/runs/{rid}/trajectory?epoch={2**62}")
    assert r.status_code == 200 and r.json() == []
    for path in ("agents.x.health", "agents.-1.health", "agents.99.health", "nope.x"):
        r = client.post("/api/sweeps", json={"preset": "ch3-s1", "count": 1,
                                             "overrides": {"t_final": 1, path: 1}})
        assert r.status_code == 422, (path, r.text)
        assert r.json()["detail"][0]["loc"] == ["body", "overrides", path]
    r = client.post("/api/sweeps", json={"preset": "ch3-s1", "count": 1,
                                         "overrides": {f"k{i}": 1 for i in range(101)}})
    assert r.status_code == 422


def test_a_large_body_is_decoded_off_the_event_loop(client, monkeypatch, small):
    import asyncio
    import json

    def on_loop() -> bool:
        try:
            asyncio.get_running_loop()
        except RuntimeError:
            return False
        return True

    seen = []
    real = json.loads
    monkeypatch.setattr(json, "loads", lambda b, **kw: (
        isinstance(b, bytes) and seen.append(on_loop())) or real(b, **kw))
    agents = [{"model": "single", "p": [0.5 + i % 45 * 0.2, 0.5 + i // 45 * 0.2]}
              for i in range(2000)]  # about 100 KB of JSON
    r = client.post("/api/scenarios", json={"scenario": {**small, "agents": agents}})
    assert r.status_code == 201, r.text[:300]
    assert seen == [False]  # the request body, decoded in a thread
