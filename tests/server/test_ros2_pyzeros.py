"""ROS 2 vehicles end to end against implementations no one here wrote: a real `covcon serve`
and, on loopback Zenoh (multicast scouting off, free ports),

* pyzeros (a pure-Python rmw_zenoh: its own node, graph tokens, attachment and CDR from
  ros2_pyterfaces) as the robot, in a closed loop: it integrates the velocity it receives
  into its next pose;
* a mixed team: a pyzeros UGV (profile twist, Odometry, rmw_zenoh), a Crazyflie on
  zenoh-bridge-ros2dds's keys with rclpy's PoseStamped bytes, a CovCon-JSON vehicle and
  simulated agents in one run;
* a PX4 vehicle's OffboardControlMode heartbeat while the run is paused.

Timings are upper bounds for "never" (a busy machine is slow, not wrong); poses are put again
until a condition holds (a put before the routes are up is lost)."""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from typing import Any

import pytest
import zenoh

from covcon.server.ros2 import _msgs
from covcon.server.ros2._rmw_zenoh import (
    EntityKind,
    data_key,
    dds_type_name,
    decode_attachment,
    entity_gid,
    parse_token,
    subscription_key,
)
from covcon.server.ros2._ros2dds import data_key as dds_key

from ._ros2_env import (
    Samples,
    agent,
    config,
    http,
    make_run,
    open_session,
    scenario,
    serve,
    state,
    to_field,
    to_field_vec,
    to_map,
)
from ._ros2_ref import require
from .conftest import wait_for

pytestmark = pytest.mark.slow  # real server, other sessions (not in scripts/test --quick)

HOLD = 2.0  # the server's default hold timeout, s
POSE = "geometry_msgs/msg/PoseStamped"
ODOM = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
CF_VEL = "crazyflie_interfaces/msg/VelocityWorld"
PX4_POS = "px4_msgs/msg/VehicleLocalPosition"
PX4_MODE = "px4_msgs/msg/OffboardControlMode"
PX4_TRAJ = "px4_msgs/msg/TrajectorySetpoint"


def cosine(a, b):
    return (a[0] * b[0] + a[1] * b[1]) / (math.hypot(*a) * math.hypot(*b))


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def pz():
    """pyzeros and the ros2_pyterfaces message classes (skip without; fail under CI)."""
    pyzeros = require("pyzeros")
    msgs = require("ros2_pyterfaces.cyclone.all_msgs")
    sub = require("pyzeros.sub")
    return pyzeros, msgs, sub.RawSub


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from serve(tmp_path_factory, "pyzeros")


@pytest.fixture
def zs(server):
    s = open_session(server[1])
    yield s
    s.close()


# ----------------------------------------------------------------------------- helpers


def event(base, rid, aid, kind):
    evs = http.get(f"{base}/api/runs/{rid}/events").json()
    return next((e for e in evs if e["kind"] == kind and e["source"] == "zenoh"
                 and e["body"]["agent"] == aid), None)


def at(a, p, tol=1e-6):
    return abs(a["p"][0] - p[0]) < tol and abs(a["p"][1] - p[1]) < tol


def dist_to_centroid(a):
    return math.hypot(a["centroid"][0] - a["p"][0], a["centroid"][1] - a["p"][1])


def stamp_of(t):
    return int(t), int((t % 1) * 1e9)


class Graph:
    """The ROS graph as a robot's session sees it: rmw_zenoh liveliness tokens, parsed
    (pyzeros has no graph API; rmw_zenoh's graph cache reads exactly these)."""

    def __init__(self, session, domain_id=0):
        self.lock = threading.Lock()
        self.live: set[str] = set()
        self.sub = session.liveliness().declare_subscriber(f"@ros2_lv/{domain_id}/**",
                                                           self._on, history=True)

    def _on(self, sample):
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.live.add(str(sample.key_expr))
            else:
                self.live.discard(str(sample.key_expr))

    def of(self, zid):
        with self.lock:
            keys = list(self.live)
        return [t for t in map(parse_token, keys) if t.zid == zid]


class PzRobot:
    """A robot made of pyzeros: a node ``name`` in ``namespace`` on its own Zenoh session (a
    client of the console's endpoint), publishing its pose and subscribing to its commands
    with ros2_pyterfaces's messages. Create inside a running event loop (pyzeros's)."""

    def __init__(self, pz, endpoint, *, name, namespace, pose_cls, pose_topic, cmd_cls,
                 cmd_topic):
        pyzeros, _, raw_sub = pz
        self.session = open_session(endpoint)
        self.graph = Graph(self.session)
        self._ctx = pyzeros.auto_context(node=name, namespace=namespace,
                                         zenoh_session=self.session)
        self.node = self._ctx.__enter__()
        self.pub = self.node.create_publisher(pose_cls, pose_topic)
        self.pose_cls, self.cmd_cls = pose_cls, cmd_cls
        self.lock = threading.Lock()
        self.cmds: list[tuple[float, Any, bytes | None]] = []  # arrival, message, attachment
        self.sub = raw_sub(cmd_cls, cmd_topic, self._on_cmd, session=self.node)

    def _on_cmd(self, sample):
        msg = self.cmd_cls.deserialize(sample.payload.to_bytes())
        att = sample.attachment
        with self.lock:
            self.cmds.append((time.time(), msg, None if att is None else att.to_bytes()))

    def since(self, t):
        with self.lock:
            return [c for c in self.cmds if c[0] > t]

    def last(self):
        with self.lock:
            return self.cmds[-1][1] if self.cmds else None

    def close(self):
        self.sub.close()
        self.pub.close()
        self._ctx.__exit__(None, None, None)
        self.graph.sub.undeclare()
        self.session.close()


def pz_pose(cls, X, Y, z=0.0, yaw=0.0, t=None, frame_id="map"):
    """A ros2_pyterfaces PoseStamped (or the pose of an Odometry) in the map frame."""
    m = cls()
    sec, nsec = stamp_of(time.time() if t is None else t)
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = frame_id
    pose = m.pose.pose if hasattr(m.pose, "pose") else m.pose
    pose.position.x, pose.position.y, pose.position.z = X, Y, z
    pose.orientation.z, pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    if hasattr(m, "child_frame_id"):
        m.child_frame_id = "base_link"
    return m


def speed_ok(vx, vy, vz, v_max):
    vals = (vx, vy, vz)
    return all(math.isfinite(v) for v in vals) and math.hypot(vx, vy) <= v_max + 1e-9 \
        and abs(vz) <= v_max + 1e-9


# ----------------------------------------------------------- 1. pyzeros as the robot


def test_a_pyzeros_robot_moves_is_held_when_silent_and_resumed_after_a_restart(server, pz):
    asyncio.run(_pyzeros_robot(server, pz))


async def _pyzeros_robot(server, pz):
    """Profile twist_stamped on rmw_zenoh: the pose follows, the commands are sane and
    bring it closer to its centroid (closed loop); the graph shows the console's node and
    entities; silent, it is held within the hold timeout and gets zero velocity streamed;
    restarted (new node, seq from 0) and resumed by the operator, it is accepted again."""
    base, endpoint = server
    _, msgs, _ = pz
    v_max = 0.5
    sc = scenario([
        {"id": "r1", "model": "single", "p": [1, 1], "v_max": v_max,
         "ros2": {"namespace": "/r1", "profile": "twist_stamped"}},
        {"id": "a1", "model": "double", "p": [8, 2]},
        {"id": "a2", "model": "double", "p": [2, 8]}])
    # started once its pose is in: a robot slow to come up is not held as never heard
    rid = make_run(base, "pz1", sc, start=False)
    robot = PzRobot(pz, endpoint, name="robot", namespace="/r1", pose_cls=msgs.PoseStamped,
                    pose_topic="/r1/pose", cmd_cls=msgs.TwistStamped, cmd_topic="/r1/cmd_vel")
    try:
        # -- the pose lands in the field through the frame ---------------------------
        field0 = (1.5, 1.0)
        X, Y = to_map(*field0)
        z = 0.0

        def seen():
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y, z))
            a = agent(base, rid, "r1")
            return at(a, field0) and robot.since(time.time() - 0.5) and a

        def heard():  # (a run not started yet shows its initial state: ask the bridge)
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y, z))
            return "r1" in config(base)["fleets"].get("pz1", {"agents": {}})["agents"] \
                and robot.since(time.time() - 0.5)

        wait_for(heard, timeout=30.0, interval=0.05)
        assert http.post(f"{base}/api/runs/{rid}/start").status_code == 200
        a = wait_for(lambda: seen() and len(robot.since(0)) >= 5 and seen(), timeout=30.0,
                     interval=0.05)
        assert a["link"]["kind"] == "ros2" and a["link"]["dialect"] == "rmw_zenoh"
        assert a["link"]["profile"] == "twist_stamped" and a["link"]["namespace"] == "/r1"
        assert a["link"]["pose_topic"] == "/r1/pose"
        assert a["link"]["cmd_topics"] == ["/r1/cmd_vel"]
        assert a["mode"] == "track" and a["source"] == "external", a

        # -- the commands: finite, within v_max, toward the centroid -----------------
        def steady_cmd():
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y, z))
            m = robot.last()
            v = m.twist.linear
            fx, fy = to_field_vec(v.x, v.y)
            a = agent(base, rid, "r1")
            c = (a["centroid"][0] - a["p"][0], a["centroid"][1] - a["p"][1])
            return math.hypot(fx, fy) > 1e-3 and cosine((fx, fy), c) > 0.95 and (m, a)

        m, a = wait_for(steady_cmd, timeout=30.0, interval=0.05)
        assert m.header.frame_id == "map"
        assert speed_ok(m.twist.linear.x, m.twist.linear.y, m.twist.linear.z, v_max)
        assert (m.twist.angular.x, m.twist.angular.y, m.twist.angular.z) == (0.0, 0.0, 0.0)

        # the console's samples carry rmw_zenoh's attachment: its publisher's GID, in order
        zid = config(base)["ros2"]["nodes"][0]["zid"]
        ents = wait_for(lambda: (e := robot.graph.of(zid)) and len(e) >= 3 and e, timeout=30)
        node = next(t for t in ents if t.kind == EntityKind.NODE)
        assert node.node_fqn == "/covcon" and node.namespace == "/"
        sub = next(t for t in ents if t.kind == EntityKind.SUBSCRIPTION)
        pub = next(t for t in ents if t.kind == EntityKind.PUBLISHER)
        assert (sub.node_fqn, sub.topic, sub.type_name, sub.type_hash) == (
            "/covcon", "/r1/pose", "geometry_msgs::msg::dds_::PoseStamped_",
            msgs.PoseStamped.hash_rihs01())
        assert (pub.node_fqn, pub.topic, pub.type_name, pub.type_hash) == (
            "/covcon", "/r1/cmd_vel", "geometry_msgs::msg::dds_::TwistStamped_",
            msgs.TwistStamped.hash_rihs01())
        # (the robot is in the graph too, as the console's GET /api/config says)
        row = next(r for r in config(base)["ros2"]["links"] if r["run_id"] == rid)
        assert row["publisher_seen"] is True and row["pose_key"] == subscription_key(
            0, "/r1/pose", "geometry_msgs::msg::dds_::PoseStamped_")
        atts = [decode_attachment(att) for _, _, att in robot.since(0) if att is not None]
        assert len(atts) == len(robot.since(0)) and len(atts) >= 3
        assert {x.source_gid for x in atts} == {entity_gid(pub.key)}
        seqs = [x.sequence_number for x in atts]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)

        # -- closed loop: the robot integrates what it gets, the distance shrinks ----
        d0 = dist_to_centroid(a)
        assert d0 > 0.8
        t_prev = time.monotonic()
        end = t_prev + 30.0
        k = 0
        bad: list[Any] = []
        t_loop = time.time()
        while True:
            now = time.monotonic()
            assert now < end, "the robot did not get closer to its centroid in time"
            m = robot.last()
            v = m.twist.linear
            if not speed_ok(v.x, v.y, v.z, v_max):
                bad.append(m)
            dt = min(now - t_prev, 0.2)  # a stalled test process does not jump the robot
            X, Y, z = X + v.x * dt, Y + v.y * dt, max(0.0, z + v.z * dt)
            t_prev = now
            last_stamp = time.time()
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y, z, t=last_stamp))
            k += 1
            if k % 5 == 0:
                a = agent(base, rid, "r1")
                if a["mode"] == "track" and dist_to_centroid(a) < d0 - 0.5:
                    break
            await asyncio.sleep(0.05)
        assert not bad, bad[:3]
        assert event(base, rid, "r1", "hold") is None  # never held while it reported
        assert all(speed_ok(c.twist.linear.x, c.twist.linear.y, c.twist.linear.z, v_max)
                   for _, c, _ in robot.since(t_loop))
        fx, fy = to_field(X, Y)
        a = agent(base, rid, "r1")
        assert math.hypot(a["p"][0] - fx, a["p"][1] - fy) < 0.5  # the state follows

        # -- silent: held within the hold timeout, zero velocity streamed ------------
        held = wait_for(lambda: event(base, rid, "r1", "hold"), timeout=HOLD + 30)
        lost = event(base, rid, "r1", "link_lost")
        assert lost is not None and lost["body"]["hold_timeout"] == HOLD, lost
        assert lost["body"]["age"] >= HOLD, lost  # not before the timeout ran out
        assert held["wall"] - last_stamp >= HOLD - 1e-3  # measured from the newest pose
        assert agent(base, rid, "r1")["mode"] == "hold"
        t_seen = time.time() + 0.3  # cmds still in flight when we saw the hold: not counted
        wait_for(lambda: len(robot.since(t_seen)) >= 10, timeout=30)
        time.sleep(0.5)
        after = robot.since(t_seen)
        assert state(base, rid)["status"] == "running"
        for _, c, _ in after:
            assert (c.twist.linear.x, c.twist.linear.y, c.twist.linear.z) == (0.0, 0.0, 0.0)
            assert (c.twist.angular.x, c.twist.angular.y, c.twist.angular.z) == (0, 0, 0)
        gaps = [b[0] - a_[0] for a_, b in zip(after, after[1:], strict=False)]
        assert max(gaps) < 1.0, max(gaps)  # streamed, never silence ("never": generous)
        rejected = agent(base, rid, "r1")["link"]["rejected"]
    finally:
        robot.close()

    # -- restarted: a new node and session, its seq from 0 again ---------------------
    robot = PzRobot(pz, endpoint, name="robot", namespace="/r1", pose_cls=msgs.PoseStamped,
                    pose_topic="/r1/pose", cmd_cls=msgs.TwistStamped, cmd_topic="/r1/cmd_vel")
    try:
        field1 = (2.0, 1.5)
        X, Y = to_map(*field1)

        def back():
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y))
            return at(agent(base, rid, "r1"), field1)

        wait_for(back, timeout=30.0, interval=0.05)
        a = agent(base, rid, "r1")
        assert a["mode"] == "hold"  # only an operator resumes it
        t_back = time.time()
        wait_for(lambda: len(robot.since(t_back)) >= 5, timeout=30)
        for _, c, _ in robot.since(t_back):  # the new node is held too
            assert (c.twist.linear.x, c.twist.linear.y, c.twist.linear.z) == (0.0, 0.0, 0.0)
        assert a["link"]["rejected"] == rejected  # a new sender: its seq 0 is no replay
        r = http.post(f"{base}/api/runs/{rid}/agents/r1/resume")
        assert r.status_code == 200, r.text
        t_resume = time.time()
        field2 = (2.5, 2.0)
        X, Y = to_map(*field2)

        def tracking():
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y))
            a = agent(base, rid, "r1")
            moving = [c for _, c, _ in robot.since(t_resume + 0.3)
                      if math.hypot(c.twist.linear.x, c.twist.linear.y) > 1e-3]
            return at(a, field2) and a["mode"] == "track" and moving

        wait_for(tracking, timeout=30.0, interval=0.05)
        # fresh poses: not held again
        t_end = time.monotonic() + HOLD + 0.5
        while time.monotonic() < t_end:
            robot.pub.publish(pz_pose(msgs.PoseStamped, X, Y))
            await asyncio.sleep(0.05)
        assert agent(base, rid, "r1")["mode"] == "track"
    finally:
        robot.close()
    http.post(f"{base}/api/runs/{rid}/stop")


# ------------------------------------------------------------------------ 2. mixed team


def test_a_mixed_team_of_ros_json_and_simulated_agents_moves(server, zs, pz, rclpy_ref):
    asyncio.run(_mixed_team(server, zs, pz, rclpy_ref))


async def _mixed_team(server, zs, pz, rclpy_ref):
    """One run: a pyzeros UGV (twist, Odometry, rmw_zenoh), a Crazyflie on ros2dds keys
    (rclpy's PoseStamped, VelocityWorld read by our decoder: no wheel has it), a CovCon-JSON
    vehicle and two simulated agents. Each external one follows its poses and is driven in
    a closed loop by the commands on its own link only; the simulated ones move."""
    base, endpoint = server
    _, msgs, _ = pz
    fleet = "mix"
    v_max = 0.5
    starts = {"ugv": (1.0, 1.5), "cf": (8.5, 1.0), "js": (1.0, 8.5), "s1": (5, 5),
              "s2": (9, 9)}
    sc = scenario([
        {"id": "ugv", "model": "unicycle", "p": list(starts["ugv"]), "v_max": v_max,
         "ros2": {"namespace": "/r2", "profile": "twist", "pose_type": "Odometry"}},
        {"id": "cf", "model": "single", "p": list(starts["cf"]), "v_max": v_max,
         "ros2": {"namespace": "/cf2", "profile": "crazyswarm2", "dialect": "ros2dds"}},
        {"id": "js", "model": "single", "p": list(starts["js"]), "v_max": v_max,
         "source": "external"},
        {"id": "s1", "model": "double", "p": list(starts["s1"])},
        {"id": "s2", "model": "double", "p": list(starts["s2"])}])
    spy = Samples(zs, "**")  # every data sample on the router: who gets what
    # started once every vehicle is heard: one slow to come up is not held as never heard
    rid = make_run(base, fleet, sc, start=False)
    ugv = PzRobot(pz, endpoint, name="base", namespace="/r2", pose_cls=msgs.Odometry,
                  pose_topic="/r2/odom", cmd_cls=msgs.Twist, cmd_topic="/r2/cmd_vel")
    cf_cmds = Samples(zs, "cf2/cmd_velocity_world")
    js_cmds = Samples(zs, f"covcon/{fleet}/agents/js/cmd")
    cf_pub = zs.declare_publisher("cf2/pose")
    js_pub = zs.declare_publisher(f"covcon/{fleet}/agents/js/pose")
    try:
        # field-frame positions the three vehicles integrate (map frame for the ROS ones)
        ugv_m = [*to_map(*starts["ugv"]), math.pi / 2]  # X, Y, yaw in the map
        cf_m = [*to_map(*starts["cf"]), 0.0]  # X, Y, Z
        js_f = list(starts["js"])
        js_seq = 0

        def put_all():
            nonlocal js_seq
            ugv.pub.publish(pz_pose(msgs.Odometry, ugv_m[0], ugv_m[1], yaw=ugv_m[2]))
            sec, nsec = stamp_of(time.time())
            cf_pub.put(rclpy_ref.serialize(POSE, {
                "header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": "map"},
                "pose": {"position": {"x": cf_m[0], "y": cf_m[1], "z": cf_m[2]},
                         "orientation": {"w": 1.0}}}))
            js_pub.put(json.dumps({"seq": js_seq, "t": time.time(),
                                   "p": [js_f[0], js_f[1], 0.0], "yaw": 0.0}))
            js_seq += 1

        def all_heard():  # (a run not started yet shows its initial state: ask the bridge)
            put_all()
            heard = config(base)["fleets"].get(fleet, {"agents": {}})["agents"]
            return heard.keys() >= {"ugv", "cf", "js"} and ugv.last() is not None \
                and cf_cmds.last() and js_cmds.last()

        wait_for(all_heard, timeout=30.0, interval=0.05)
        assert http.post(f"{base}/api/runs/{rid}/start").status_code == 200

        def all_seen():
            put_all()
            st = {a["id"]: a for a in state(base, rid)["agents"]}
            return (all(at(st[a], starts[a]) and st[a]["last_seen"] is not None
                        and st[a]["link"]["accepted"] > 0 for a in ("ugv", "cf", "js"))
                    and ugv.last() is not None
                    and cf_cmds.last() and js_cmds.last() and st)

        st = wait_for(all_seen, timeout=30.0, interval=0.05)
        kinds = {aid: a["link"] and a["link"]["kind"] for aid, a in st.items()}
        assert kinds == {"ugv": "ros2", "cf": "ros2", "js": "zenoh", "s1": "simulated",
                         "s2": "simulated"}, kinds
        assert (st["ugv"]["link"]["dialect"], st["ugv"]["link"]["profile"]) == (
            "rmw_zenoh", "twist")
        assert st["ugv"]["link"]["pose_topic"] == "/r2/odom"
        assert (st["cf"]["link"]["dialect"], st["cf"]["link"]["profile"]) == (
            "ros2dds", "crazyswarm2")
        assert st["cf"]["link"]["cmd_topics"] == ["/cf2/cmd_velocity_world"]
        assert st["js"]["link"]["pose_topic"] == f"covcon/{fleet}/agents/js/pose"
        assert st["js"]["link"]["cmd_topics"] == [f"covcon/{fleet}/agents/js/cmd"]
        d0 = {aid: dist_to_centroid(st[aid]) for aid in ("ugv", "cf", "js")}
        assert all(d > 0.8 for d in d0.values()), d0

        # -- closed loop: each vehicle integrates the commands of its own link -------
        bad: list[Any] = []
        t_prev = time.monotonic()
        end = t_prev + 40.0
        k = 0
        while True:
            now = time.monotonic()
            assert now < end, ("the team did not close in on its centroids in time",
                               {a: dist_to_centroid(st[a]) for a in d0}, d0)
            dt = min(now - t_prev, 0.2)
            t_prev = now
            tw = ugv.last()  # body frame: forward speed, yaw rate
            if not (math.isfinite(tw.linear.x) and abs(tw.linear.x) <= v_max + 1e-9
                    and math.isfinite(tw.angular.z) and tw.linear.y == 0.0):
                bad.append(("ugv", tw))
            ugv_m[0] += tw.linear.x * math.cos(ugv_m[2]) * dt
            ugv_m[1] += tw.linear.x * math.sin(ugv_m[2]) * dt
            ugv_m[2] += tw.angular.z * dt
            vw = _msgs.decode(CF_VEL, cf_cmds.last()[2])
            v = vw["vel"]
            if not (speed_ok(v["x"], v["y"], v["z"], v_max) and vw["yaw_rate"] == 0.0
                    and vw["header"]["frame_id"] == "map"):
                bad.append(("cf", vw))
            cf_m[0] += v["x"] * dt
            cf_m[1] += v["y"] * dt
            cf_m[2] = max(0.0, cf_m[2] + v["z"] * dt)
            cmd = json.loads(js_cmds.last()[2])
            u = cmd["u"]
            if not (cmd["u_kind"] == "velocity" and all(map(math.isfinite, u))):
                bad.append(("js", cmd))
            if cmd["mode"] != "track":  # a held vehicle stays where it is
                u = [0.0, 0.0]
            n = math.hypot(*u)
            sc_ = min(1.0, v_max / n) if n > 0 else 0.0  # the vehicle's own speed limit
            js_f[0] += u[0] * sc_ * dt
            js_f[1] += u[1] * sc_ * dt
            put_all()
            k += 1
            if k % 5 == 0:
                st = {a["id"]: a for a in state(base, rid)["agents"]}
                if all(st[a]["mode"] == "track" and dist_to_centroid(st[a]) < d0[a] - 0.4
                       for a in d0):
                    break
            await asyncio.sleep(0.05)
        assert not bad, bad[:3]
        # the state follows each vehicle
        for aid, (fx, fy) in (("ugv", to_field(*ugv_m[:2])), ("cf", to_field(*cf_m[:2])),
                              ("js", js_f)):
            assert math.hypot(st[aid]["p"][0] - fx, st[aid]["p"][1] - fy) < 0.5, aid
        # each moved itself, not only its centroid toward it
        for aid, m0 in (("ugv", to_field(*ugv_m[:2])), ("cf", to_field(*cf_m[:2])),
                        ("js", js_f)):
            assert math.hypot(m0[0] - starts[aid][0], m0[1] - starts[aid][1]) > 0.2, aid
        # the simulated ones moved on their own
        for aid in ("s1", "s2"):
            assert math.hypot(st[aid]["p"][0] - starts[aid][0],
                              st[aid]["p"][1] - starts[aid][1]) > 0.05, st[aid]["p"]

        # -- each link's counters, in GET /api/config ------------------------------
        rows = {r["agent"]: r for r in config(base)["ros2"]["links"] if r["run_id"] == rid}
        assert rows.keys() == {"ugv", "cf"}
        for aid, r in rows.items():
            assert r["accepted"] > 0 and r["sent"] > 0 and r["rejected"] == 0, (aid, r)
        assert rows["ugv"]["dialect"] == "rmw_zenoh" and rows["ugv"]["pose_type"] == ODOM
        assert rows["ugv"]["cmd_topics"] == ["/r2/cmd_vel"]
        assert rows["cf"]["dialect"] == "ros2dds" and rows["cf"]["pose_key"] == "cf2/pose"
        assert st["js"]["link"]["accepted"] > 0 and st["js"]["link"]["sent"] > 0
    finally:
        ugv.close()
    http.post(f"{base}/api/runs/{rid}/stop")

    # -- nobody got the others' commands: the only keys of this run's vehicles --------
    keys = spy.keys()
    mine = {k for k in keys if "r2" in k.split("/") or "cf2" in k.split("/")
            or k.startswith(f"covcon/{fleet}/agents/")}
    twist_h = _msgs.type_hash(TWIST)
    expected = {
        data_key(0, "/r2/odom", dds_type_name(ODOM), _msgs.type_hash(ODOM)),  # ugv's pose
        data_key(0, "/r2/cmd_vel", dds_type_name(TWIST), twist_h),
        dds_key("/cf2/pose"), dds_key("/cf2/cmd_velocity_world"),
        *(f"covcon/{fleet}/agents/{a}/state" for a in starts),
        f"covcon/{fleet}/agents/js/pose", f"covcon/{fleet}/agents/js/cmd",
    }
    # (the Crazyflie's stream may end with notify_setpoints_stop once the run stops)
    extra = mine - expected - {dds_key("/cf2/notify_setpoints_stop")}
    assert not extra, extra
    assert expected - mine == set(), expected - mine


# ---------------------------------------------------------------------- 3. PX4 heartbeat


@pytest.mark.parametrize("dialect", ["rmw_zenoh", "ros2dds"])
def test_px4_heartbeat_streams_and_the_setpoint_holds_while_paused(server, zs, dialect):
    """While the run is paused, PX4's OffboardControlMode comes at >= 2 Hz (its offboard
    loss rule; it is sent at 20 Hz) and every TrajectorySetpoint is a position hold where
    the vehicle was. Decoded with our _msgs (px4_msgs has no wheel; _msgs is cross-checked
    against rosbags in test_ros2_msgs.py)."""
    base, _ = server
    ns = f"/px{'z' if dialect == 'rmw_zenoh' else 'd'}"
    # the default frame: map = field, ENU; PX4's NED: north = y, east = x, down = -alt
    sc = scenario([
        {"id": "px", "model": "single", "p": [1, 1], "v_max": 0.5,
         "ros2": {"namespace": ns, "profile": "px4", "dialect": dialect}},
        {"id": "a1", "model": "double", "p": [8, 2]}])
    del sc["frame"]
    fleet = f"px4{dialect[:3]}"
    rid = make_run(base, fleet, sc, start=False)

    def keys(topic, typ):
        full = f"{ns}/{topic}"
        if dialect == "rmw_zenoh":
            return subscription_key(0, full, dds_type_name(typ))
        return dds_key(full)

    beats = Samples(zs, keys("fmu/in/offboard_control_mode", PX4_MODE))
    trajs = Samples(zs, keys("fmu/in/trajectory_setpoint", PX4_TRAJ))
    pose_key = (data_key(0, f"{ns}/fmu/out/vehicle_local_position", dds_type_name(PX4_POS),
                         _msgs.type_hash(PX4_POS))
                if dialect == "rmw_zenoh" else dds_key(f"{ns}/fmu/out/vehicle_local_position"))
    pub = zs.declare_publisher(pose_key)
    field = (4.0, 6.0)
    north, east, down = field[1], field[0], -1.5

    def put():
        pub.put(_msgs.encode(PX4_POS, {
            "timestamp": 123_456_789, "xy_valid": True, "z_valid": True, "v_xy_valid": True,
            "x": north, "y": east, "z": down, "vx": 0.0, "vy": 0.0, "heading": 0.25}))

    # started once heard: a vehicle slow to come up is not held as never heard
    wait_for(lambda: put() or "px" in config(base)["fleets"].get(fleet, {"agents": {}})[
        "agents"], timeout=30.0, interval=0.05)
    assert http.post(f"{base}/api/runs/{rid}/start").status_code == 200
    wait_for(lambda: put() or (at(a := agent(base, rid, "px"), field) and a["mode"] == "track"
                               and beats.last()), timeout=30.0, interval=0.05)
    r = http.post(f"{base}/api/runs/{rid}/pause")
    assert r.status_code == 200, r.text
    assert state(base, rid)["status"] == "paused"
    t_pause = time.time()

    def holding():  # the first hold setpoint after the pause
        put()
        for _, _, data, _ in trajs.since(t_pause):
            if math.isnan(_msgs.decode(PX4_TRAJ, data)["velocity"][0]):
                return True
        return False

    wait_for(holding, timeout=30.0, interval=0.05)
    t0 = time.time()
    window = 2.5
    while time.time() < t0 + window:  # the vehicle goes on reporting where it is
        put()
        time.sleep(0.05)
    t1 = time.time()
    hb = [x for x in beats.since(t0) if x[0] <= t1]
    tr = [x for x in trajs.since(t0) if x[0] <= t1]
    assert state(base, rid)["status"] == "paused"
    assert len(hb) / (t1 - t0) >= 2.0, len(hb)  # PX4's minimum; it is sent at 20 Hz
    gaps = [b[0] - a[0] for a, b in zip(hb, hb[1:], strict=False)]
    assert max(gaps) < 1.0, max(gaps)  # < COM_OF_LOSS_T's default (an upper bound)
    for _, _, data, att in hb:
        mode = _msgs.decode(PX4_MODE, data)
        assert mode["position"] is True, mode
        assert not any(mode[f] for f in ("velocity", "acceleration", "attitude", "body_rate",
                                         "thrust_and_torque", "direct_actuator")), mode
        assert mode["timestamp"] > 0
        assert (att is not None) == (dialect == "rmw_zenoh")
    assert len(tr) >= 2
    for _, _, data, _ in tr:
        sp = _msgs.decode(PX4_TRAJ, data)
        assert sp["position"] == pytest.approx([north, east, down], abs=1e-4), sp
        assert all(math.isnan(v) for v in (*sp["velocity"], *sp["acceleration"],
                                           *sp["jerk"])), sp
        assert sp["yaw"] == pytest.approx(0.25, abs=1e-5) and math.isnan(sp["yawspeed"])
    http.post(f"{base}/api/runs/{rid}/stop")
