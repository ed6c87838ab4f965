"""The Zenoh bridge end to end: a real `covcon serve`, vehicles and test clients as other
processes / sessions on loopback, free ports, multicast scouting off."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
import zenoh
from fastapi.testclient import TestClient

from covcon import sim
from covcon.server._schemas import ZAgentState, ZCmd, ZScenario, ZWorld
from covcon.server.api import create_app
from covcon.server.bridge import session_config

from .conftest import SMALL, free_port, settings, start_server, stop_server, wait_for

pytestmark = pytest.mark.slow  # real server, vehicle processes (not in scripts/test --quick)

HOLD = 2.0  # the server's default hold timeout, s
# one client with a generous timeout: a busy machine makes a request slow, not a failure
http = httpx.Client(timeout=60.0)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("zenoh")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc, base = start_server(tmp / "z.sqlite", free_port(), "--no-viser", "--no-default-run",
                              "--zenoh-listen", endpoint)
    yield base, endpoint
    stop_server(proc)


@pytest.fixture
def zs(server):
    s = zenoh.open(session_config(connect=[server[1]], mode="client"))
    yield s
    s.close()


def make_run(base, fleet, external=("a2",), scenario=None, start=True, speed=1.0):
    sc = json.loads(json.dumps(scenario or SMALL))
    for a in sc["agents"]:
        if a.get("id") in external:
            a["source"] = "external"
    r = http.post(base + "/api/runs", json={"scenario": sc, "fleet": fleet, "start": start,
                                             "speed": speed})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def state(base, rid):
    return http.get(f"{base}/api/runs/{rid}/state").json()


def agent(base, rid, aid):
    return next(a for a in state(base, rid)["agents"] if a["id"] == aid)


def zinfo(base):
    return http.get(base + "/api/config").json()["zenoh"]


def pose(seq, p, t=None, **extra):
    return json.dumps({"seq": seq, "t": time.time() if t is None else t,
                       "p": [p[0], p[1], 0.0], "yaw": 0.0, **extra})


def feed_until(pub, p, done, timeout=30.0, period=0.05):
    """Put poses at ``p`` every ``period`` s until ``done()`` (fails after ``timeout`` s: an
    upper bound for "never", not a measurement)."""
    end = time.monotonic() + timeout
    k = 0
    while not done():
        assert time.monotonic() < end, "condition not met in time"
        pub.put(pose(k, p))
        k += 1
        time.sleep(period)
    return k


class Collector:
    def __init__(self, session, key):
        self.items: list[tuple[float, dict]] = []
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        self.items.append((time.time(), json.loads(sample.payload.to_bytes())))


def vehicle(endpoint, fleet, aid, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "covcon", "agent", "--fleet", fleet, "--id", aid,
         "--connect", endpoint, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_a_pose_moves_the_agent_and_cmds_arrive_in_sequence(server, zs, small):
    """Poses move the agent; its cmds come in sequence (their 10 Hz rate is bench/zenoh.py's
    target, "cmds >= 10 Hz per agent")."""
    base, endpoint = server
    rid = make_run(base, "move", speed=1.0)
    cmds = Collector(zs, "covcon/move/agents/a2/cmd")
    states = Collector(zs, "covcon/move/agents/*/state")
    world = Collector(zs, "covcon/move/world")
    token = zs.liveliness().declare_token("covcon/move/alive/a2")
    pub = zs.declare_publisher("covcon/move/agents/a2/pose")
    t0 = time.time()

    def arrived():
        mine = [s for _, s in states.items if s["id"] == "a2" and s["p"][:2] == [6.0, 6.5]]
        return (agent(base, rid, "a2")["p"] == [6.0, 6.5] and mine and world.items
                and sum(c["t"] > t0 for _, c in cmds.items) >= 10)

    feed_until(pub, (6.0, 6.5), arrived)
    a2 = agent(base, rid, "a2")
    assert a2["p"] == [6.0, 6.5] and a2["source"] == "external" and a2["mode"] == "track"
    assert t0 <= a2["last_seen"] <= time.time()  # the console's clock at the newest pose
    seqs = [c["seq"] for _, c in cmds.items]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    last = ZCmd.model_validate(cmds.items[-1][1])
    assert last.mode == "track" and last.u_kind == "acceleration" and len(last.u) == 2
    assert last.target[:2] == pytest.approx(agent(base, rid, "a2")["centroid"], abs=0.5)
    mine = [ZAgentState.model_validate(s) for _, s in states.items if s["id"] == "a2"]
    assert mine and mine[-1].p[:2] == (6.0, 6.5) and mine[-1].alive is True
    assert mine[-1].age is not None and 0 <= mine[-1].age <= time.time() - t0
    assert world.items and ZWorld.model_validate(world.items[-1][1]).run_id == rid
    reply = next(iter(zs.get("covcon/move/scenario", timeout=30.0))).ok
    sc = ZScenario.model_validate_json(reply.payload.to_bytes())
    assert sc.run_id == rid and sc.ids == ["a0", "a1", "a2", "a3"]
    info = zinfo(base)
    assert info["enabled"] and info["listen"] == [endpoint] and info["lease_ms"] <= 1000
    assert info["fleets"]["move"]["alive"] == ["a2"]
    # two live runs may not share a fleet
    r = http.post(base + "/api/runs", json={"scenario": small, "fleet": "move"})
    assert r.status_code == 409
    token.undeclare()
    http.post(f"{base}/api/runs/{rid}/stop")


def test_malformed_non_finite_unknown_and_outside_poses_are_rejected(server, zs):
    base, _ = server
    rid = make_run(base, "bad")
    before = zinfo(base)["counters"]
    p0 = agent(base, rid, "a2")["p"]
    bad = {
        "rejected_malformed": [b"not json", b'{"seq": 1}', json.dumps(
            {"seq": 1, "t": 1.0, "p": [1, 1, 0], "extra": 1})],
        "rejected_non_finite": [b'{"seq": 2, "t": 1e400, "p": [1, 1, 0]}',
                                b'{"seq": 3, "t": 1.0, "p": [NaN, 1, 0]}',
                                b'{"seq": 4, "t": 1.0, "p": [1, Infinity, 0]}'],
        "rejected_outside_field": [pose(5, (12.0, 5.0)), pose(6, (-0.5, 5.0))],
    }
    def send():  # again until counted: a put before the session's routes are up is lost
        for payloads in bad.values():
            for raw in payloads:
                zs.put("covcon/bad/agents/a2/pose", raw)
        zs.put("covcon/bad/agents/nobody/pose", pose(7, (5.0, 5.0)))
        zs.put("covcon/bad/agents/a0/pose", pose(8, (5.0, 5.0)))  # simulated: not external
        zs.put("covcon/nofleet/agents/a2/pose", pose(9, (5.0, 5.0)))

    def counted():
        now = zinfo(base)["counters"]
        return all(now[k] - before[k] >= len(v) for k, v in bad.items()) and \
            now["rejected_unknown_id"] > before["rejected_unknown_id"] and \
            now["rejected_not_external"] > before["rejected_not_external"] and \
            now["rejected_unknown_fleet"] > before["rejected_unknown_fleet"]

    wait_for(lambda: counted() or send(), timeout=30, interval=0.2)
    time.sleep(0.2)
    st = state(base, rid)
    assert st["status"] == "running"  # nothing reached the engine
    a2 = next(a for a in st["agents"] if a["id"] == "a2")
    assert a2["p"] == p0 and a2["last_seen"] is None
    assert zinfo(base)["counters"]["accepted"] == before["accepted"]
    http.post(f"{base}/api/runs/{rid}/stop")


def _event(base, rid, aid, kind):
    evs = http.get(f"{base}/api/runs/{rid}/events").json()
    return next((e for e in evs if e["kind"] == kind and e["source"] == "zenoh"
                 and e["body"]["agent"] == aid), None)


def _hold_event(base, rid, aid):
    return _event(base, rid, aid, "hold")


def _held_late_enough(base, rid, aid, hold):
    """The bridge held ``aid`` for a pose older than the hold timeout, never earlier: its
    ``link_lost`` event says how old the newest pose was when it decided. (How soon after
    the timeout it holds is bench/zenoh.py's target.)"""
    lost = _event(base, rid, aid, "link_lost")
    assert lost is not None and lost["body"]["hold_timeout"] == hold, lost
    assert lost["body"]["age"] >= hold, lost
    return lost


def test_link_loss_holds_the_agent_and_only_an_operator_resumes_it(server):
    """kill -9 and SIGSTOP of virtual vehicles: held once their newest pose is older than
    the hold timeout (timestamps, not liveliness), cells re-form, no automatic resume."""
    base, endpoint = server
    rid = make_run(base, "loss", external=("a2", "a3"), start=False)
    procs = {aid: vehicle(endpoint, "loss", aid, "--model", "double") for aid in ("a2", "a3")}
    try:
        # started once both publish: a vehicle slow to start is not held as never heard
        wait_for(lambda: zinfo(base)["fleets"].get("loss", {"agents": {}})["agents"].keys()
                 == procs.keys(), timeout=30)
        http.post(f"{base}/api/runs/{rid}/start")
        wait_for(lambda: all(a["last_seen"] for a in state(base, rid)["agents"]
                             if a["id"] in procs), timeout=30)
        assert all(a["mode"] == "track" for a in state(base, rid)["agents"])
        procs["a2"].send_signal(signal.SIGKILL)
        procs["a3"].send_signal(signal.SIGSTOP)
        wait_for(lambda: _hold_event(base, rid, "a2") and _hold_event(base, rid, "a3"),
                 timeout=HOLD + 30)
        st = state(base, rid)
        for aid in ("a2", "a3"):
            a = next(x for x in st["agents"] if x["id"] == aid)
            ev = _hold_event(base, rid, aid)
            assert a["mode"] == "hold"
            assert ev is not None
            _held_late_enough(base, rid, aid, HOLD)  # measured from the newest pose
        # the cells re-form without them: the simulated pair covers everything
        assert st["agents"][2]["mass"] == 0 and st["agents"][3]["mass"] == 0
        assert st["neutral_mass"] == pytest.approx(0.0, abs=1e-9)
        cells = http.get(f"{base}/api/runs/{rid}/cells").json()
        assert cells["agents"] == ["a0", "a1"]
        # link back: poses flow again, the agent stays held
        procs["a3"].send_signal(signal.SIGCONT)
        seen = agent(base, rid, "a3")["last_seen"]
        wait_for(lambda: agent(base, rid, "a3")["last_seen"] > seen + 0.5, timeout=30)
        assert agent(base, rid, "a3")["mode"] == "hold"
        r = http.post(f"{base}/api/runs/{rid}/agents/a3/resume")
        assert r.status_code == 200
        time.sleep(HOLD + 0.5)
        assert agent(base, rid, "a3")["mode"] == "track"  # fresh poses: not re-held
        assert agent(base, rid, "a2")["mode"] == "hold"
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGCONT)
            p.kill()
            p.wait()
    http.post(f"{base}/api/runs/{rid}/stop")


def test_a_hung_loop_with_a_live_session_is_caught_by_timestamps(server, zs):
    """The vehicle's session (and its liveliness token) lives on and keeps sending, but the
    pose timestamps stop advancing: held all the same, its clock skew flagged."""
    base, _ = server
    rid = make_run(base, "hung")
    token = zs.liveliness().declare_token("covcon/hung/alive/a2")
    pub = zs.declare_publisher("covcon/hung/agents/a2/pose")
    frozen = time.time()
    stop = threading.Event()

    def loop():
        k = 0
        while not stop.is_set():
            pub.put(pose(k, (6.0, 6.0), t=frozen))
            k += 1
            time.sleep(0.05)
    th = threading.Thread(target=loop)
    th.start()
    try:
        wait_for(lambda: _hold_event(base, rid, "a2"), timeout=HOLD + 30)
        ev = _hold_event(base, rid, "a2")
        assert ev["wall"] - frozen >= HOLD  # not before the timeout ran out
        _held_late_enough(base, rid, "a2", HOLD)
        assert zinfo(base)["fleets"]["hung"]["alive"] == ["a2"]  # liveliness alone: fine
        # a sender clock ahead of ours is clamped (age 0) and flagged
        before = zinfo(base)["counters"]["skewed"]
        zs.put("covcon/hung/agents/a2/pose", pose(10**6, (6.0, 6.0), t=time.time() + 5.0))
        wait_for(lambda: zinfo(base)["counters"]["skewed"] > before, timeout=30)
        assert zinfo(base)["fleets"]["hung"]["agents"]["a2"]["skew"] is True
    finally:
        stop.set()
        th.join()
        token.undeclare()
    http.post(f"{base}/api/runs/{rid}/stop")


def test_no_command_is_lost_while_telemetry_floods(server, zs, small):
    base, _ = server
    big = {**small, "agents": [{"id": f"a{i}", "model": "double", "p": [0.5 + (i % 8) * 1.2,
                                                                        0.5 + (i // 8) * 1.5]}
                               for i in range(40)], "dt": 0.02}
    ids = [a["id"] for a in big["agents"]]
    rid = make_run(base, "flood", external=ids, scenario=big)
    cmds = Collector(zs, "covcon/flood/agents/a5/cmd")
    states = Collector(zs, "covcon/flood/agents/*/state")
    pubs = [zs.declare_publisher(f"covcon/flood/agents/{a}/pose") for a in ids]
    junk = b"x" * 60_000
    stop = threading.Event()

    def flood():  # every vehicle at 50 Hz plus 60 kB junk frames as fast as they go
        k = 0
        while not stop.is_set():
            for i, p in enumerate(pubs):
                p.put(pose(k, big["agents"][i]["p"]))
            for _ in range(20):
                zs.put("covcon/flood/junk", junk)
            k += 1
            time.sleep(0.02)
    th = threading.Thread(target=flood)
    t0 = time.time()
    th.start()
    try:  # 25 cmds while it floods (their rate is bench/zenoh.py's target)
        wait_for(lambda: sum(w > t0 for w, _ in cmds.items) >= 25 and states.items, timeout=60)
    finally:
        stop.set()
        th.join()
    seqs = [c["seq"] for _, c in cmds.items]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # none lost, none reordered
    assert len(states.items) > 0
    assert state(base, rid)["status"] == "running"
    http.post(f"{base}/api/runs/{rid}/stop")


D20 = {
    "name": "d20", "field": {"rectangle": [0, 0, 10, 10]},
    "density": {"peaks": [{"mean": [3, 3], "sigma": 2.0}, {"mean": [7, 6], "sigma": 2.0}]},
    "agents": [{"id": f"d{i}", "model": "single"} for i in range(20)],
    "placement": {"kind": "random", "min_separation": 0.5},
    "partition": {"kind": "voronoi", "resolution": 128},
    "gains": {"k1": 2.0}, "dt": 0.1, "t_final": 600, "seed": 3,
}
RUN_S = 6.0


def test_20_distributed_agents_match_the_central_engine(server):
    """`covcon swarm --distributed`: 20 processes, each with its own cell and law.

    Tolerance 0.15 m (1.5 % of the 10 m field) per agent against the central engine at the
    same elapsed time. Why not exact: the vehicles integrate with their own clocks (start
    skew of a few ms, real periods around 0.1 s instead of exactly dt) and see each other
    with real message ages (~one period), so the flow is the same up to small delays; the
    Lloyd flow at t = 6 s moves at < 0.1 m/s, so 100 ms of timing error is < 0.01 m, the
    rest is delay and Euler-step differences. The reference runs for the wall time that
    passed between the start request and the reading of the positions.
    """
    base, endpoint = server
    rid = make_run(base, "d20", external=[a["id"] for a in D20["agents"]], scenario=D20,
                   start=False)
    swarm = subprocess.Popen(
        [sys.executable, "-m", "covcon", "swarm", "--fleet", "d20", "--count", "20",
         "--distributed", "--connect", endpoint, "--rate", "10"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        def steady():  # every vehicle up and publishing (not still starting)
            fleet = zinfo(base)["fleets"].get("d20", {"agents": {}})
            ages = [a["age"] for a in fleet["agents"].values()]
            return len(ages) == 20 and max(ages) < 0.3

        wait_for(lambda: steady() and (time.sleep(0.5) or steady()), timeout=90)
        t0 = time.time()
        http.post(f"{base}/api/runs/{rid}/start")
        time.sleep(RUN_S - (time.time() - t0))
        snap = state(base, rid)
        elapsed = time.time() - t0
        got = {a["id"]: a["p"] for a in snap["agents"]}
    finally:
        os.killpg(swarm.pid, signal.SIGTERM)
        swarm.wait(timeout=20)
    http.post(f"{base}/api/runs/{rid}/stop")
    sc = sim.parse_scenario(D20)
    ref = sim.simulate(sc, t_final=round(elapsed, 1))
    p_ref = ref.positions[-1]
    p_dist = np.array([got[i] for i in ref.ids])
    start = ref.positions[0]
    moved = np.linalg.norm(p_ref - start, axis=1)
    err = np.linalg.norm(p_dist - p_ref, axis=1)
    assert moved.max() > 1.0  # the team really moved
    print(f"distributed vs central: max {err.max():.3f} m, mean {err.mean():.3f} m")
    assert err.max() <= 0.15, (err.max(), err.round(3).tolist())


def test_a_lab_ugv_drives_in_a_chapter_6_mission_and_the_maps_are_published(server, zs):
    """ch6-lab with its UGV ugv1 external: the vehicle's pose drives it, it gets track cmds,
    and covcon/<fleet>/maps carries the probability maps as the search senses."""
    from covcon import sim
    from covcon.server._schemas import ZMaps

    base, _ = server
    # the search UAVs start inside the uncertainty regions: their reports reshape the maps
    sc = sim.load_preset("ch6-lab").with_overrides({
        "search.start_delay": 0.5,
        "search.vehicles.positions": [[0.5, 2.0], [2.0, 0.6], [2.1, 2.0]]})
    rid = make_run(base, "lab6", external=("ugv1",),
                   scenario=sc.model_dump(mode="json", by_alias=True), speed=2.0)
    maps = Collector(zs, "covcon/lab6/maps")
    cmds = Collector(zs, "covcon/lab6/agents/ugv1/cmd")
    pub = zs.declare_publisher("covcon/lab6/agents/ugv1/pose")
    feed_until(pub, (2.0, 0.5), lambda: agent(base, rid, "ugv1")["p"] == [2.0, 0.5]
               and any(c["mode"] == "track" for _, c in cmds.items) and len(maps.items) >= 2)
    ugv = agent(base, rid, "ugv1")
    assert ugv["p"] == [2.0, 0.5] and ugv["source"] == "external" and ugv["mode"] == "track"
    assert any(c["mode"] == "track" for _, c in cmds.items)
    got = [ZMaps.model_validate(m) for _, m in maps.items]
    assert got[0].shape == (100, 100) and got[0].extent == (0.0, 0.0, 3.0, 3.0)
    assert len({m.version for m in got}) == len(got)  # one message per new version
    first, last = np.array(got[0].values), np.array(got[-1].values)
    assert first.sum() == pytest.approx(3.0, abs=1e-4)  # three real targets' maps
    assert np.abs(first - last).max() > 0.1 * first.max()
    assert state(base, rid)["search"]["version"] >= got[-1].version
    http.post(f"{base}/api/runs/{rid}/stop")


def _ended(cmds, quiet=0.5, timeout=30.0):
    """Wait until a cmd stream has been silent for ``quiet`` s (its publisher is gone)."""
    wait_for(lambda: cmds.items and time.time() - cmds.items[-1][0] > quiet, timeout=timeout)


def _assert_burst(cmds):
    """Hold at least 3 times over at least 0.2 s (console clock) before a stream ends."""
    assert len(cmds) >= 3, cmds
    assert all(c["mode"] == "hold" for c in cmds), cmds
    assert cmds[-1]["t"] - cmds[0]["t"] >= 0.2, [c["t"] for c in cmds]


def _after_track(cmds):
    """The cmds after the last ``track`` one."""
    items = [c for _, c in cmds.items]
    last = max(k for k, c in enumerate(items) if c["mode"] == "track")
    return items[last + 1:]


def test_stop_and_finish_end_the_cmd_stream_with_a_hold_burst(server, zs, small):
    base, _ = server
    stopped = Collector(zs, "covcon/bstop/agents/a2/cmd")
    finished = Collector(zs, "covcon/bfin/agents/a2/cmd")
    time.sleep(0.2)  # the subscriptions reach the console
    rid = make_run(base, "bstop")
    fin = make_run(base, "bfin", scenario={**small, "t_final": 1.0})
    wait_for(lambda: any(c["mode"] == "track" for _, c in stopped.items), timeout=30)
    http.post(f"{base}/api/runs/{rid}/stop")
    wait_for(lambda: state(base, fin)["status"] == "finished", timeout=30)
    _ended(stopped)
    _ended(finished)
    _assert_burst(_after_track(stopped))
    final = _after_track(finished)
    _assert_burst(final)
    assert final[-1]["run_t"] == pytest.approx(1.0) and final[-1]["step"] == 20


def test_the_commands_sent_are_stored_and_exported(server, zs, small):
    """Per step, the newest command sent to each external agent is stored (schema 3) and
    exported on ``/<fleet>/<id>/cmd`` as the wire model's JSON: equal to what the vehicle
    got, the final hold included."""
    import io

    from mcap.reader import make_reader

    base, _ = server
    got = Collector(zs, "covcon/bcmd/agents/a2/cmd")
    time.sleep(0.2)
    rid = make_run(base, "bcmd")
    wait_for(lambda: sum(c["mode"] == "track" for _, c in got.items) >= 10, timeout=30)
    http.post(f"{base}/api/runs/{rid}/stop")
    _ended(got)
    newest: dict[int, dict] = {}
    for _, c in got.items:
        if c["step"] not in newest or c["seq"] > newest[c["step"]]["seq"]:
            newest[c["step"]] = c
    r = http.get(f"{base}/api/runs/{rid}/export.mcap", params={"scene": "false"}, timeout=60)
    assert r.status_code == 200, r.text
    reader = make_reader(io.BytesIO(r.content))
    out = [(ch.topic, sc.name, json.loads(m.data), m.log_time)
           for sc, ch, m in reader.iter_messages(topics=["/bcmd/a2/cmd"])]
    assert out and {name for _, name, _, _ in out} == {"covcon.Cmd"}
    sent = [c for _, _, c, _ in out]
    assert {c["step"]: c for c in sent} == newest
    assert [c["step"] for c in sent] == sorted(newest)
    assert sent[-1]["mode"] == "hold" and any(c["mode"] == "track" for c in sent)
    times = [t for _, _, _, t in out]
    assert times == sorted(times)


def test_a_reset_holds_before_an_agent_loses_its_commands(server, zs):
    """a1 made external by PATCH is simulated again after a reset: its stream ends with the
    burst, in the new epoch; a2 (external in the scenario) goes on with hold."""
    base, _ = server
    a1 = Collector(zs, "covcon/brst/agents/a1/cmd")
    a2 = Collector(zs, "covcon/brst/agents/a2/cmd")
    time.sleep(0.2)
    rid = make_run(base, "brst")
    r = http.patch(f"{base}/api/runs/{rid}/agents/a1", json={"source": "external"})
    assert r.status_code == 200, r.text
    wait_for(lambda: any(c["mode"] == "track" for _, c in a1.items), timeout=30)
    assert all(c["epoch"] == 0 for _, c in a1.items)
    http.post(f"{base}/api/runs/{rid}/pause")
    assert http.post(f"{base}/api/runs/{rid}/reset").status_code == 200
    _ended(a1)
    _assert_burst([c for _, c in a1.items if c["epoch"] == 1])
    wait_for(lambda: sum(c["epoch"] == 1 for _, c in a2.items) >= 10, timeout=30)
    assert all(c["mode"] == "hold" for _, c in a2.items if c["epoch"] == 1)
    http.post(f"{base}/api/runs/{rid}/stop")


def test_a_restarted_vehicle_is_accepted_and_a_replayed_seq_is_not(server, zs):
    base, endpoint = server
    rid = make_run(base, "again", external=("a2", "a3"))

    def a2_seq():
        fleet = zinfo(base)["fleets"].get("again", {"agents": {}})
        return fleet["agents"].get("a2", {}).get("seq", -1)

    first = vehicle(endpoint, "again", "a2", "--model", "double", "--p", "2", "2")
    second = None
    try:
        wait_for(lambda: a2_seq() >= 20, timeout=30)
        first.kill()
        first.wait()
        seq1 = a2_seq()
        # the same id again: a new session whose seq starts from 0
        second = vehicle(endpoint, "again", "a2", "--model", "double", "--p", "8", "8")
        wait_for(lambda: 0 <= a2_seq() < seq1, timeout=30)
        wait_for(lambda: np.hypot(*np.subtract(agent(base, rid, "a2")["p"], 8.0)) < 0.5,
                 timeout=30)
    finally:
        for proc in (first, second):
            if proc is not None:
                proc.kill()
                proc.wait()
    # within one session an old seq is a replay; a new session or token starts afresh
    pub = zs.declare_publisher("covcon/again/agents/a3/pose")

    def a3_at(p):
        return lambda: agent(base, rid, "a3")["p"] == list(p)

    def stale():
        return zinfo(base)["counters"]["rejected_stale_seq"]

    pub.put(pose(100, (5.0, 5.0), session="s1"))
    wait_for(a3_at((5.0, 5.0)), timeout=30)
    for seq, extra in ((100, {"session": "s1"}), (50, {"session": "s1"}), (7, {})):
        before = stale()
        pub.put(pose(seq, (6.0, 6.0), **extra))
        wait_for(lambda: stale() > before, timeout=30)  # noqa: B023
        assert agent(base, rid, "a3")["p"] == [5.0, 5.0]
    pub.put(pose(0, (7.0, 7.0), session="s2"))
    wait_for(a3_at((7.0, 7.0)), timeout=30)
    before = stale()
    pub.put(pose(0, (6.0, 6.0)))
    wait_for(lambda: stale() > before, timeout=30)
    # a client that does not name its session: a new liveliness token resets its seq
    token = zs.liveliness().declare_token("covcon/again/alive/a3")
    wait_for(lambda: "a3" in zinfo(base)["fleets"]["again"]["alive"], timeout=30)
    pub.put(pose(0, (3.0, 3.0)))
    wait_for(a3_at((3.0, 3.0)), timeout=30)
    token.undeclare()
    http.post(f"{base}/api/runs/{rid}/stop")


FAST_HOLD = 0.5  # s: the in-process console's hold timeout


@pytest.fixture
def inproc(tmp_path):
    """An in-process console (bridge on a free loopback port, short hold timeout) and a
    client session: for fault injection into a run's worker."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    app = create_app(settings(tmp_path, zenoh=True, zenoh_listen=endpoint,
                              hold_timeout=FAST_HOLD))
    with TestClient(app) as c:
        s = zenoh.open(session_config(connect=[endpoint], mode="client"))
        try:
            yield c, s
        finally:
            s.close()


def _start_fed_run(client, s, fleet, stop):
    """A running run with a2 external, its poses at 20 Hz (no link loss): the run."""
    pub = s.declare_publisher(f"covcon/{fleet}/agents/a2/pose")

    def feed():
        k = 0
        while not stop.is_set():
            pub.put(pose(k, (6.0, 6.0)))
            k += 1
            stop.wait(0.05)
    th = threading.Thread(target=feed, daemon=True)
    th.start()
    sc = json.loads(json.dumps(SMALL))
    sc["agents"][2]["source"] = "external"
    r = client.post("/api/runs", json={"scenario": sc, "fleet": fleet, "start": True})
    assert r.status_code == 201, r.text
    return client.app.state.covcon.runs.live[r.json()["id"]]


@pytest.mark.parametrize("fault", ["dies", "hangs"])
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_dead_or_hung_worker_holds_its_vehicles(inproc, monkeypatch, fault):
    """The worker's store write ends its thread (status still running) or blocks it: every
    cmd holds within the hold timeout (+ a tick), the console says which run stalled."""
    client, s = inproc
    cmds = Collector(s, "covcon/w/agents/a2/cmd")
    stop, release = threading.Event(), threading.Event()
    hit: list[float] = []
    run = _start_fed_run(client, s, "w", stop)
    try:
        wait_for(lambda: sum(c["mode"] == "track" for _, c in cmds.items) >= 5, timeout=30)
        real = run.store.append_steps

        def broken(*args, **kwargs):
            hit.append(time.time())
            if fault == "dies":
                raise SystemExit  # not an Exception: the thread ends, the status stays
            release.wait(30.0)
            return real(*args, **kwargs)
        monkeypatch.setattr(run.store, "append_steps", broken)
        wait_for(lambda: hit, timeout=30)

        def first_hold():
            return next((c for _, c in cmds.items if c["t"] > hit[0] and c["mode"] == "hold"),
                        None)
        first = wait_for(first_hold, timeout=30)  # (how soon: bench/zenoh.py's target)

        def later():
            return [c for _, c in cmds.items if c["t"] > first["t"]]
        wait_for(lambda: len(later()) >= 5, timeout=30)
        assert all(c["mode"] == "hold" for c in later())
        assert run.status == "running" and run.thread.is_alive() == (fault == "hangs")
        info = client.get("/api/config").json()["zenoh"]
        assert info["stalled_runs"] == [run.id] and info["counters"]["worker_holds"] >= 5
        assert run.id in info["last_error"]
    finally:
        release.set()
        stop.set()


def test_shutdown_sends_the_hold_burst_before_the_session_closes(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    s = None
    try:
        with TestClient(create_app(settings(tmp_path, zenoh=True,
                                            zenoh_listen=endpoint))) as client:
            s = zenoh.open(session_config(connect=[endpoint], mode="client"))
            cmds = Collector(s, "covcon/down/agents/a2/cmd")
            _start_fed_run(client, s, "down", stop)
            wait_for(lambda: any(c["mode"] == "track" for _, c in cmds.items), timeout=30)
        stop.set()
        _assert_burst(_after_track(cmds))
    finally:
        stop.set()
        if s is not None:
            s.close()


def test_the_zenoh_key_space_doc_is_generated_from_the_models():
    from covcon.server.bridge.doc import DOC, render

    from .conftest import ROOT

    assert (ROOT / DOC).read_text() == render(), "run: python -m covcon.server.bridge.doc"
