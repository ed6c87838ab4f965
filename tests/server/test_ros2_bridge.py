"""ROS 2 vehicles end to end: a real `covcon serve` and robots on loopback Zenoh that no one
here wrote the ROS side of: payloads made and read by rclpy (ROS 2 Kilted's own
serialisation) on zenoh-bridge-ros2dds's keys, and pyzeros (a pure-Python rmw_zenoh) as a
robot with its own node, graph tokens and attachment. Free ports, multicast scouting off."""

from __future__ import annotations

import json
import math
import time

import pytest

from covcon.server.ros2 import _msgs

from ._ros2_env import (
    Samples,
    agent,
    http,
    make_run,
    open_session,
    ros_links,
    scenario,
    serve,
    to_field_vec,
    to_map,
)
from .conftest import wait_for

pytestmark = pytest.mark.slow  # real server, other sessions (not in scripts/test --quick)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from serve(tmp_path_factory, "ros2")


@pytest.fixture
def zs(server):
    s = open_session(server[1])
    yield s
    s.close()


def stamp(t):
    return {"sec": int(t), "nanosec": int((t % 1) * 1e9)}


def pose_stamped(x, y, t=None, frame_id="map", z=0.0, yaw=0.0):
    t = time.time() if t is None else t
    return {"header": {"stamp": stamp(t), "frame_id": frame_id},
            "pose": {"position": {"x": x, "y": y, "z": z},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                     "w": math.cos(yaw / 2)}}}


def test_a_ros2dds_robot_made_of_rclpy_bytes_moves_in_the_map_frame(server, zs, rclpy_ref):
    """zenoh-bridge-ros2dds's keys (``tb1/pose`` in, ``tb1/cmd_vel`` out) carrying rclpy's
    own CDR: the pose lands in the field through the frame, and the world-frame
    TwistStamped that comes back is the agent's command turned into the map frame,
    saturated at v_max."""
    base, _ = server
    sc = scenario([
        {"id": "tb1", "model": "single", "p": [1, 1], "v_max": 0.5,
         "ros2": {"namespace": "/tb1", "profile": "twist_stamped", "dialect": "ros2dds"}},
        {"id": "a1", "model": "double", "p": [8, 2]},
        {"id": "a2", "model": "double", "p": [2, 8]}])
    rid = make_run(base, "dds", sc)
    cmds = Samples(zs, "tb1/cmd_vel")
    pub = zs.declare_publisher("tb1/pose")
    mx, my = to_map(6.0, 6.5)

    def seen():
        pub.put(rclpy_ref.serialize("geometry_msgs/msg/PoseStamped", pose_stamped(mx, my)))
        a = agent(base, rid, "tb1")
        return abs(a["p"][0] - 6.0) < 1e-6 and abs(a["p"][1] - 6.5) < 1e-6 and a

    a = wait_for(seen, timeout=30.0, interval=0.05)
    assert a["link"]["kind"] == "ros2" and a["link"]["dialect"] == "ros2dds"
    assert a["link"]["pose_topic"] == "/tb1/pose"
    assert a["link"]["cmd_topics"] == ["/tb1/cmd_vel"]
    wait_for(lambda: len(cmds.items) > 5, timeout=30.0)
    msg = rclpy_ref.deserialize("geometry_msgs/msg/TwistStamped", cmds.items[-1][2])
    assert msg["header"]["frame_id"] == "map"
    v = msg["twist"]["linear"]
    speed = math.hypot(v["x"], v["y"])
    assert 0 < speed <= 0.5 + 1e-9
    # the command points from the pose toward the centroid, in the field frame
    a = agent(base, rid, "tb1")
    fx, fy = to_field_vec(v["x"], v["y"])
    cx, cy = a["centroid"][0] - 6.0, a["centroid"][1] - 6.5
    # (the centroid moves a little between that command and this state: the others move)
    assert (fx * cx + fy * cy) / (math.hypot(fx, fy) * math.hypot(cx, cy)) > 0.95
    links = ros_links(base)
    row = next(r for r in links if r["run_id"] == rid and r["agent"] == "tb1")
    assert row["accepted"] >= 1 and row["sent"] >= 5 and row["pose_key"] == "tb1/pose"
    http.post(f"{base}/api/runs/{rid}/stop")


def test_ros_poses_in_another_frame_outside_or_garbled_are_rejected_and_counted(
        server, zs, rclpy_ref):
    base, _ = server
    sc = scenario([
        {"id": "tb2", "model": "single", "p": [1, 1],
         "ros2": {"namespace": "/tb2", "profile": "twist_stamped", "dialect": "ros2dds"}},
        {"id": "a1", "model": "double", "p": [8, 2]}])
    rid = make_run(base, "rej", sc)
    pub = zs.declare_publisher("tb2/pose")
    mx, my = to_map(5.0, 5.0)
    bad = {
        "frame_id": rclpy_ref.serialize("geometry_msgs/msg/PoseStamped",
                                        pose_stamped(mx, my, frame_id="odom")),
        "outside_field": rclpy_ref.serialize("geometry_msgs/msg/PoseStamped",
                                             pose_stamped(*to_map(50.0, 5.0))),
        "malformed": b"\x00\x01\x00\x00\x07",
    }
    before = http.get(base + "/api/config").json()["zenoh"]["counters"]

    def counted():  # put again until counted: a put before the routes are up is lost
        for data in bad.values():
            pub.put(data)
        c = http.get(base + "/api/config").json()["zenoh"]["counters"]
        return all(c[f"rejected_{k}"] > before[f"rejected_{k}"] for k in bad)

    wait_for(counted, timeout=30.0, interval=0.1)
    # the run's state shows them on the agent's link (with its next step)
    a = wait_for(lambda: (a := agent(base, rid, "tb2"))["link"]["rejected"] >= 3 and a,
                 timeout=60.0, interval=0.1)
    assert a["p"] == [1.0, 1.0] and a["link"]["accepted"] == 0
    http.post(f"{base}/api/runs/{rid}/stop")


def test_patching_a_live_agent_links_and_unlinks_it_with_a_hold_burst(server, zs, rclpy_ref):
    base, _ = server
    sc = scenario([{"id": "a0", "model": "single", "p": [1, 1]},
                   {"id": "a1", "model": "double", "p": [8, 2]}])
    rid = make_run(base, "patch", sc)
    cmds = Samples(zs, "cf9/cmd_velocity_world")
    r = http.patch(f"{base}/api/runs/{rid}/agents/a0", json={
        "ros2": {"namespace": "/cf9", "profile": "crazyswarm2", "dialect": "ros2dds"}})
    assert r.status_code == 200, r.text
    a = next(x for x in r.json()["agents"] if x["id"] == "a0")
    assert a["source"] == "external" and a["link"]["kind"] == "ros2"
    wait_for(lambda: len(cmds.items) > 3, timeout=30.0)
    r = http.patch(f"{base}/api/runs/{rid}/agents/a0", json={"clear_ros2": True})
    assert r.status_code == 200, r.text
    time.sleep(1.0)
    n = len(cmds.items)
    time.sleep(0.5)
    assert len(cmds.items) == n  # silent once the burst is out
    # crazyflie_interfaces has no wheel: our decoder, checked against rosbags and
    # mcap-ros2-support in test_ros2_msgs.py
    last = _msgs.decode("crazyflie_interfaces/msg/VelocityWorld", cmds.items[-1][2])
    assert last["vel"] == {"x": 0.0, "y": 0.0, "z": 0.0}  # ends on hold
    bad = http.patch(f"{base}/api/runs/{rid}/agents/a0", json={
        "ros2": {"namespace": "cf9", "profile": "crazyswarm2"}})
    assert bad.status_code == 422 and "namespace" in json.dumps(bad.json())
    http.post(f"{base}/api/runs/{rid}/stop")


def test_moving_the_frame_live_moves_where_a_map_pose_lands(server, zs, rclpy_ref):
    """PUT /frame takes effect on the next pose; a bad frame is a 422 that changes nothing."""
    base, _ = server
    sc = scenario([
        {"id": "tb3", "model": "single", "p": [1, 1],
         "ros2": {"namespace": "/tb3", "profile": "twist_stamped", "dialect": "ros2dds"}},
        {"id": "a1", "model": "double", "p": [8, 2]}])
    rid = make_run(base, "frame", sc)
    pub = zs.declare_publisher("tb3/pose")

    def lands_at(mx, my, fx, fy):
        def ok():
            pub.put(rclpy_ref.serialize("geometry_msgs/msg/PoseStamped",
                                        pose_stamped(mx, my)))
            p = agent(base, rid, "tb3")["p"]
            return abs(p[0] - fx) < 1e-6 and abs(p[1] - fy) < 1e-6
        wait_for(ok, timeout=30.0, interval=0.05)

    lands_at(*to_map(4.0, 3.0), 4.0, 3.0)
    bad = http.put(f"{base}/api/runs/{rid}/frame", content='{"x": NaN}',
                   headers={"content-type": "application/json"})
    assert bad.status_code == 422
    bad = http.put(f"{base}/api/runs/{rid}/frame", json={"convention": "nwu"})
    assert bad.status_code == 422 and "convention" in bad.text
    r = http.put(f"{base}/api/runs/{rid}/frame", json={"x": 1.0, "y": 1.0})
    assert r.status_code == 200 and r.json()["frame"]["x"] == 1.0
    lands_at(4.0, 3.0, 3.0, 2.0)  # yaw 0: the map pose minus the new origin
    http.post(f"{base}/api/runs/{rid}/stop")


def test_one_vehicle_is_commanded_by_one_agent_only(server, zs):
    """Within a run a second link to the same vehicle is a 422; a second live run's agent
    on it gets no outlet (GET /api/config says why) until the first run lets go."""
    base, _ = server
    link = {"namespace": "/cf7", "profile": "crazyswarm2", "dialect": "ros2dds"}
    sc = scenario([{"id": "c1", "model": "single", "p": [1, 1], "ros2": link},
                   {"id": "c2", "model": "single", "p": [8, 8]}])
    first = make_run(base, "own1", sc)
    r = http.patch(f"{base}/api/runs/{first}/agents/c2", json={"ros2": link})
    assert r.status_code == 422 and "c1" in r.text
    wait_for(lambda: any(x["agent"] == "c1" and x["run_id"] == first
                         for x in ros_links(base)), timeout=30.0)
    second = make_run(base, "own2", sc)
    err = wait_for(lambda: (e := http.get(base + "/api/config").json()["zenoh"]["last_error"])
                   and second in e and e, timeout=30.0)
    assert "commanded by run " + first in err
    assert not any(x["run_id"] == second for x in ros_links(base))
    http.post(f"{base}/api/runs/{first}/stop")  # its hold burst, then the vehicle is free
    wait_for(lambda: any(x["run_id"] == second for x in ros_links(base)), timeout=30.0)
    http.post(f"{base}/api/runs/{second}/stop")


def test_a_uav_climbs_to_its_altitude_set_point_and_a_changed_link_takes_poses_at_once(
        server, zs):
    """A Crazyflie's setpoint climbs toward the scenario's altitude (not its own height);
    changing its link (velocity -> position setpoints) keeps its poses coming (the new link
    counts from scratch), and the position setpoint is the centroid at that altitude."""
    base, _ = server
    link = {"namespace": "/cf5", "profile": "crazyswarm2", "dialect": "ros2dds"}
    sc = scenario([{"id": "cf5", "model": "quadrotor", "p": [2, 2], "z": 2.0, "v_max": 0.5,
                    "ros2": link},
                   {"id": "a1", "model": "double", "p": [8, 8]}])
    sc["frame"] = {}
    rid = make_run(base, "uav", sc)
    vel = Samples(zs, "cf5/cmd_velocity_world")
    pos = Samples(zs, "cf5/cmd_position")
    pub = zs.declare_publisher("cf5/pose")

    def fed(x, y):
        def ok():
            pub.put(_msgs.encode("geometry_msgs/msg/PoseStamped", pose_stamped(x, y, z=1.0)))
            p = agent(base, rid, "cf5")["p"]
            return abs(p[0] - x) < 1e-6 and abs(p[1] - y) < 1e-6
        wait_for(ok, timeout=30.0, interval=0.05)

    fed(2.5, 2.5)
    wait_for(lambda: len(vel.items) > 3, timeout=30.0)
    v = _msgs.decode("crazyflie_interfaces/msg/VelocityWorld", vel.items[-1][2])["vel"]
    assert 0 < v["z"] <= 0.5 + 1e-6  # up toward 2 m from 1 m, saturated
    r = http.patch(f"{base}/api/runs/{rid}/agents/cf5",
                   json={"ros2": {**link, "setpoint": "position"}})
    assert r.status_code == 200, r.text
    fed(3.0, 2.5)  # the new link takes the next pose (its own count starts again)
    wait_for(lambda: len(pos.items) > 3, timeout=30.0)
    m = _msgs.decode("crazyflie_interfaces/msg/Position", pos.items[-1][2])
    a = agent(base, rid, "cf5")
    assert abs(m["z"] - 2.0) < 1e-5
    assert abs(m["x"] - a["centroid"][0]) < 0.5 and abs(m["y"] - a["centroid"][1]) < 0.5
    http.post(f"{base}/api/runs/{rid}/stop")


def test_a_run_not_yet_started_shows_its_vehicles_where_they_are(server, zs):
    """Before the start (and while paused) the operator sees each vehicle's pose and link
    counters follow it; no step is taken."""
    base, _ = server
    sc = scenario([
        {"id": "tb4", "model": "single", "p": [1, 1],
         "ros2": {"namespace": "/tb4", "profile": "twist_stamped", "dialect": "ros2dds"}},
        {"id": "a1", "model": "double", "p": [8, 2]}])
    sc["frame"] = {}
    rid = make_run(base, "idle", sc, start=False)
    pub = zs.declare_publisher("tb4/pose")
    for x in (3.0, 4.0):
        def there(x=x):
            pub.put(_msgs.encode("geometry_msgs/msg/PoseStamped", pose_stamped(x, 5.0)))
            a = agent(base, rid, "tb4")
            return abs(a["p"][0] - x) < 1e-6 and a["link"]["accepted"] > 0 and a
        a = wait_for(there, timeout=30.0, interval=0.05)
        assert a["link"]["age"] is not None and a["link"]["pose_topic"] == "/tb4/pose"
    assert http.get(f"{base}/api/runs/{rid}").json()["steps"] == 0
    http.post(f"{base}/api/runs/{rid}/stop")
