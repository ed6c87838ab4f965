"""Vehicle profiles (covcon.server.ros2._profiles): topics, types, rates, pose in, setpoints
out, saturation, hold, NED, and no NaN / inf where none may be."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcon import sim
from covcon.server.ros2._frames import MapFrame, quaternion_from_yaw, wrap
from covcon.server.ros2._profiles import (
    K_Z,
    POSE_MSG_TYPES,
    PROFILES,
    Out,
    PoseError,
    Profile,
    RosPose,
    Setpoint,
    profile,
)

ENU = MapFrame.from_spec(sim.FrameSpec())
NED = MapFrame.from_spec(sim.FrameSpec(convention="ned"))

#: fields of each outgoing message, as the message definitions have them
FIELDS = {
    "geometry_msgs/msg/Twist": {"linear", "angular"},
    "geometry_msgs/msg/TwistStamped": {"header", "twist"},
    "geometry_msgs/msg/PoseStamped": {"header", "pose"},
    "crazyflie_interfaces/msg/VelocityWorld": {"header", "vel", "yaw_rate"},
    "crazyflie_interfaces/msg/Position": {"header", "x", "y", "z", "yaw"},
    "px4_msgs/msg/TrajectorySetpoint": {"timestamp", "position", "velocity", "acceleration",
                                        "jerk", "yaw", "yawspeed"},
    "px4_msgs/msg/OffboardControlMode": {"timestamp", "position", "velocity", "acceleration",
                                         "attitude", "body_rate", "thrust_and_torque",
                                         "direct_actuator"},
}
PX4_NAN_OK = {"position", "velocity", "acceleration", "jerk", "yaw", "yawspeed"}


def numbers(obj: Any, key: str = "") -> list[tuple[str, float]]:
    if isinstance(obj, dict):
        return [n for k, v in obj.items() for n in numbers(v, k)]
    if isinstance(obj, list):
        return [n for v in obj for n in numbers(v, key)]
    if isinstance(obj, float | int) and not isinstance(obj, bool):
        return [(key, float(obj))]
    return []


def assert_clean(outs: list[Out]) -> None:
    for o in outs:
        assert set(o.msg) == FIELDS[o.type], o
        for k, v in numbers(o.msg):
            assert math.isnan(v) or abs(v) <= 3.4028234663852886e38, (o, k)  # a float32
            if not math.isfinite(v):
                assert o.type == "px4_msgs/msg/TrajectorySetpoint" and k in PX4_NAN_OK
                assert math.isnan(v), (o, k)
        if "header" in o.msg:
            st_ = o.msg["header"]["stamp"]
            assert isinstance(st_["sec"], int) and 0 <= st_["nanosec"] < 10**9
        if "timestamp" in o.msg:
            assert isinstance(o.msg["timestamp"], int) and o.msg["timestamp"] >= 0


def sp(**kw: Any) -> Setpoint:
    base: dict[str, Any] = {"mode": "track", "u": (0.0, 0.0), "u_kind": "velocity",
                            "v_max": 1.0, "target": (0.0, 0.0, 1.0), "pose": None,
                            "now": 1700000000.25}
    return Setpoint(**{**base, **kw})


def header(sec: int = 1700000000, nsec: int = 5, frame_id: str = "map") -> dict[str, Any]:
    return {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": frame_id}


def pose_stamped(x: float, y: float, z: float, yaw: float, **h: Any) -> dict[str, Any]:
    qx, qy, qz, qw = quaternion_from_yaw(yaw)
    return {"header": header(**h), "pose": {"position": {"x": x, "y": y, "z": z},
                                            "orientation": {"x": qx, "y": qy, "z": qz,
                                                            "w": qw}}}


def odometry(x: float, y: float, z: float, yaw: float, vb: tuple[float, float, float],
             **h: Any) -> dict[str, Any]:
    ps = pose_stamped(x, y, z, yaw, **h)
    lin = dict(zip("xyz", vb, strict=True))
    return {"header": ps["header"], "child_frame_id": "base_link",
            "pose": {"pose": ps["pose"], "covariance": [0.0] * 36},
            "twist": {"twist": {"linear": lin, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                      "covariance": [0.0] * 36}}


def vlp(x: float, y: float, z: float, heading: float, v: tuple[float, float, float] = (0, 0, 0),
        **flags: bool) -> dict[str, Any]:
    m: dict[str, Any] = {"timestamp": 123456789, "timestamp_sample": 123456000,
                         "xy_valid": True, "z_valid": True, "v_xy_valid": True,
                         "v_z_valid": True, "x": x, "y": y, "z": z, "vx": v[0], "vy": v[1],
                         "vz": v[2], "heading": heading}
    return {**m, **flags}


# -- the registry and its tables ----------------------------------------------------------------
TABLE = {
    # name: (conv, Hz, airborne, {pose type: topic}, {setpoint: [(topic, type), ...]})
    "twist": ("enu", 20, False, {"Odometry": "odom", "PoseStamped": "pose"},
              {"velocity": [("cmd_vel", "geometry_msgs/msg/Twist")]}),
    "twist_stamped": ("enu", 20, True, {"PoseStamped": "pose"},
                      {"velocity": [("cmd_vel", "geometry_msgs/msg/TwistStamped")]}),
    "crazyswarm2": ("enu", 20, True, {"PoseStamped": "pose"},
                    {"velocity": [("cmd_velocity_world",
                                   "crazyflie_interfaces/msg/VelocityWorld")],
                     "position": [("cmd_position", "crazyflie_interfaces/msg/Position")]}),
    "px4": ("ned", 20, True, {"VehicleLocalPosition": "fmu/out/vehicle_local_position"},
            {k: [("fmu/in/offboard_control_mode", "px4_msgs/msg/OffboardControlMode"),
                 ("fmu/in/trajectory_setpoint", "px4_msgs/msg/TrajectorySetpoint")]
             for k in ("velocity", "position")}),
    "pose_goal": ("enu", 2, False, {"PoseStamped": "pose", "Odometry": "odom"},
                  {"position": [("goal_pose", "geometry_msgs/msg/PoseStamped")]}),
}


def test_registry_covers_the_vocabulary() -> None:
    assert tuple(PROFILES) == sim.ROS2_PROFILES == tuple(TABLE)
    for name in sim.ROS2_PROFILES:
        assert profile(name) is PROFILES[name] and profile(name).name == name
    with pytest.raises(KeyError, match="unknown ROS 2 profile"):
        profile("mavros")


@pytest.mark.parametrize("name", list(TABLE))
def test_profile_table(name: str) -> None:
    conv, hz, air, poses, cmds = TABLE[name]
    p = profile(name)
    assert (p.convention, p.rate_hz, p.airborne) == (conv, hz, air)
    assert p.period == pytest.approx(1 / hz)
    assert p.rate_hz >= 2  # PX4's heartbeat, a Crazyflie's 0.5 s, a driver's cmd timeout
    assert p.pose_types == sim.ROS2_POSE_TYPES[name]
    assert p.setpoint_kinds == sim.ROS2_SETPOINTS[name]
    for pt, topic in poses.items():
        assert p.pose_topic(pt) == (topic, POSE_MSG_TYPES[pt])
    assert p.pose_topic() == p.pose_topic(p.pose_types[0])
    assert set(cmds) == set(p.setpoint_kinds)
    for kind, topics in cmds.items():
        assert list(p.cmd_topics(kind)) == topics
    with pytest.raises(ValueError):
        p.pose_topic("NoSuch")


def test_no_attitude_topic_for_crazyflies() -> None:
    p = profile("crazyswarm2")
    assert all("legacy" not in t for k in p.setpoint_kinds for t, _ in p.cmd_topics(k))


def test_link_overrides() -> None:
    ap = sim.Ros2LinkSpec(namespace="/", profile="twist_stamped",
                          pose_topic="ap/pose/filtered", cmd_topic="ap/cmd_vel")
    t = profile("twist_stamped").topics(ap)
    assert t.pose == ("ap/pose/filtered", "geometry_msgs/msg/PoseStamped")
    assert t.cmd == (("ap/cmd_vel", "geometry_msgs/msg/TwistStamped"),)
    px = sim.Ros2LinkSpec(namespace="/px4_1", profile="px4", setpoint="position",
                          cmd_topic="fmu/in/trajectory_setpoint_v1")
    t = profile("px4").topics(px)
    assert t.cmd == (("fmu/in/offboard_control_mode", "px4_msgs/msg/OffboardControlMode"),
                     ("fmu/in/trajectory_setpoint_v1", "px4_msgs/msg/TrajectorySetpoint"))
    assert t.fallback == ()
    cf = sim.Ros2LinkSpec(namespace="/cf1", profile="crazyswarm2", setpoint="position")
    t = profile("crazyswarm2").topics(cf)
    assert t.cmd == (("cmd_position", "crazyflie_interfaces/msg/Position"),)
    assert t.fallback == (("cmd_velocity_world", "crazyflie_interfaces/msg/VelocityWorld"),)
    tw = profile("twist").topics(sim.Ros2LinkSpec(namespace="/r1", profile="twist",
                                                  pose_type="PoseStamped"))
    assert tw.pose == ("pose", "geometry_msgs/msg/PoseStamped")
    with pytest.raises(ValueError):
        profile("px4").topics(ap)


def test_cmd_topic_override_in_setpoints_and_hold() -> None:
    px4, pose = profile("px4"), RosPose(0, 0, 1, 0)
    for mode in ("track", "hold"):
        for kind in ("velocity", "position"):
            outs = px4.setpoints(sp(mode=mode, kind=kind, pose=pose), ENU, cmd_topic="x/ts")
            assert [o.topic for o in outs] == ["fmu/in/offboard_control_mode", "x/ts"]
    cf = profile("crazyswarm2")
    outs = cf.setpoints(sp(mode="hold", kind="position"), ENU, cmd_topic="my_pos")
    assert outs[0].topic == "cmd_velocity_world"  # no pose: the velocity topic, not overridden
    outs = cf.setpoints(sp(mode="hold", kind="position", pose=pose), ENU, cmd_topic="my_pos")
    assert outs[0].topic == "my_pos"


# -- pose in --------------------------------------------------------------------------------
def test_pose_stamped() -> None:
    f = MapFrame.from_spec(sim.FrameSpec(x=1, y=2, z=0.5, yaw=math.pi / 2, frame_id="world"))
    r = profile("crazyswarm2").read_pose("PoseStamped", pose_stamped(1, 5, 2.5, math.pi / 2,
                                                                      frame_id="world"), f)
    assert (r.x, r.y, r.z, r.yaw) == pytest.approx((3, 0, 2, 0), abs=1e-12)
    assert r.stamp == pytest.approx(1700000000 + 5e-9)
    assert r.frame_id == "world" and r.velocity is None


def test_stamp_zero_and_empty_frame_id_are_none() -> None:
    r = profile("twist").read_pose("PoseStamped", pose_stamped(0, 0, 0, 0, sec=0, nsec=0,
                                                               frame_id=""), ENU)
    assert r.stamp is None and r.frame_id is None


def test_odometry_body_twist_rotated_to_world() -> None:
    # facing north (ENU yaw pi/2) and driving forward at 1 m/s, sliding left 0.5 m/s
    m = odometry(0, 0, 0, math.pi / 2, (1.0, 0.5, 0.0))
    r = profile("twist").read_pose("Odometry", m, ENU)
    assert r.velocity == pytest.approx((-0.5, 1.0), abs=1e-12)
    # in a field turned by 90 deg, that is along field +x
    f = MapFrame.from_spec(sim.FrameSpec(yaw=math.pi / 2))
    r = profile("pose_goal").read_pose("Odometry", m, f)
    assert r.velocity == pytest.approx((1.0, 0.5), abs=1e-12)
    assert r.yaw == pytest.approx(0.0, abs=1e-12)


@given(st.floats(-10, 10), st.floats(-3, 3), st.floats(-3, 3), st.floats(-4, 4))
def test_odometry_velocity_matches_heading(yaw: float, vx: float, vy: float,
                                           fyaw: float) -> None:
    f = MapFrame.from_spec(sim.FrameSpec(x=3, y=-2, yaw=fyaw))
    r = profile("twist").read_pose("Odometry", odometry(1, 2, 0, yaw, (vx, vy, 0.0)), f)
    assert r.velocity is not None
    c, s = math.cos(r.yaw), math.sin(r.yaw)  # body axes in the field
    assert r.velocity == pytest.approx((c * vx - s * vy, s * vx + c * vy), abs=1e-9)


def test_px4_local_position_enu_and_ned_maps() -> None:
    px4 = profile("px4")
    m = vlp(2.0, 1.0, -3.0, math.pi / 2, (0.0, 1.0, -0.5))  # 2 m N, 1 m E, 3 m up, facing E
    r = px4.read_pose("VehicleLocalPosition", m, ENU)  # ENU map: the standard conversion
    assert (r.x, r.y, r.z, r.yaw) == pytest.approx((1.0, 2.0, 3.0, 0.0), abs=1e-12)
    assert r.velocity == pytest.approx((1.0, 0.0))  # east
    assert r.stamp is None and r.frame_id is None  # PX4: microseconds since boot
    # NED map: no conversion; its field has x north, y west (left of x), z up
    r = px4.read_pose("VehicleLocalPosition", m, NED)
    assert (r.x, r.y, r.z) == pytest.approx((2.0, -1.0, 3.0), abs=1e-12)
    assert r.yaw == pytest.approx(-math.pi / 2)  # facing east: clockwise from field x
    assert r.velocity == pytest.approx((0.0, -1.0))
    r = px4.read_pose("VehicleLocalPosition", vlp(0, 0, 0, 0, (1, 1, 0), v_xy_valid=False), ENU)
    assert r.velocity is None
    # what a decoder may hand over: numpy scalars
    m = vlp(*(np.float32(v) for v in (2.0, 1.0, -3.0, math.pi / 2)), xy_valid=np.bool_(True))
    r = px4.read_pose("VehicleLocalPosition", m, ENU)
    assert (r.x, r.y, r.z) == pytest.approx((1.0, 2.0, 3.0), abs=1e-6)


BAD: list[tuple[str, str, Any, str]] = [
    ("px4", "VehicleLocalPosition", vlp(0, 0, 0, 0, xy_valid=False), "xy_valid"),
    ("px4", "VehicleLocalPosition", vlp(0, 0, 0, 0, z_valid=False), "z_valid"),
    ("px4", "VehicleLocalPosition", vlp(math.nan, 0, 0, 0), "not finite"),
    ("px4", "VehicleLocalPosition", vlp(0, 0, 0, math.nan), "heading"),
    ("px4", "VehicleLocalPosition", vlp(0, 0, 0, 0, (math.inf, 0, 0)), "vx"),
    ("px4", "VehicleLocalPosition", {"x": 1.0}, "missing"),
    ("px4", "VehicleLocalPosition", vlp(0, 0, 0, 0, xy_valid=1), "not a bool"),
    ("px4", "PoseStamped", pose_stamped(0, 0, 0, 0), "does not read"),
    ("twist", "PoseStamped", pose_stamped(math.inf, 0, 0, 0), "not finite"),
    ("twist", "PoseStamped", {"header": header()}, "missing pose"),
    ("twist", "PoseStamped", {"pose": pose_stamped(0, 0, 0, 0)["pose"]}, "missing header"),
    ("twist", "PoseStamped", {**pose_stamped(0, 0, 0, 0), "pose": {
        "position": {"x": 0.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}}}, "quaternion"),
    ("twist", "PoseStamped", {**pose_stamped(0, 0, 0, 0), "pose": {
        "position": {"x": "1", "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}, "not a number"),
    ("twist", "PoseStamped", {**pose_stamped(0, 0, 0, 0), "pose": {
        "position": {"x": True, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}, "not a number"),
    ("twist", "Odometry", odometry(0, 0, 0, 0, (math.nan, 0, 0)), "twist.twist.linear.x"),
    ("twist", "Odometry", pose_stamped(0, 0, 0, 0), "missing"),
    ("twist", "PoseStamped", [1, 2, 3], "not a message"),
]


@pytest.mark.parametrize(("name", "pt", "msg", "reason"), BAD)
def test_pose_errors(name: str, pt: str, msg: Any, reason: str) -> None:
    with pytest.raises(PoseError, match=reason):
        profile(name).read_pose(pt, msg, ENU)
    assert issubclass(PoseError, ValueError)


# -- setpoints out --------------------------------------------------------------------------
def vel_of(o: Out) -> tuple[float, float, float]:
    m = o.msg
    if o.type.endswith("TwistStamped"):
        v = m["twist"]["linear"]
    elif o.type.endswith("VelocityWorld"):
        v = m["vel"]
    else:
        return tuple(m["velocity"])
    return v["x"], v["y"], v["z"]


WORLD = ["twist_stamped", "crazyswarm2", "px4"]


@pytest.mark.parametrize("name", WORLD)
def test_velocity_command_saturated(name: str) -> None:
    p = profile(name)
    pose = RosPose(0, 0, 1.0, 0.0)
    out = p.setpoints(sp(u=(3.0, 4.0), v_max=0.5, pose=pose, target=(0, 0, 1.0)), ENU)
    v = p.convention == "ned" and (lambda a: (a[1], a[0], -a[2])) or (lambda a: a)
    vx, vy, vz = v(vel_of(out[-1]))
    assert (vx, vy, vz) == pytest.approx((0.3, 0.4, 0.0))
    out = p.setpoints(sp(u=(0.1, -0.2), pose=pose), ENU)
    assert v(vel_of(out[-1]))[:2] == pytest.approx((0.1, -0.2))
    assert_clean(out)


@settings(max_examples=150)
@given(st.sampled_from(WORLD), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3),
       st.floats(0.05, 5), st.sampled_from(["velocity", "acceleration", "unicycle"]),
       st.floats(-4, 4), st.floats(-10, 10))
def test_speed_never_exceeds_v_max(name: str, ux: float, uy: float, v_max: float,
                                   kind: str, fyaw: float, z: float) -> None:
    p = profile(name)
    f = MapFrame.from_spec(sim.FrameSpec(x=2, y=3, yaw=fyaw))
    pose = RosPose(0.5, 0.5, z, 0.3, velocity=(ux / 10, uy / 10))
    c = sp(u=(ux, uy), u_kind=kind, v_max=v_max, pose=pose, target=(1, 1, 1.0))
    vx, vy, vz = vel_of(p.setpoints(c, f)[-1])
    assert math.hypot(vx, vy) <= v_max * (1 + 1e-9)
    assert abs(vz) <= v_max * (1 + 1e-9)
    assert vz == pytest.approx((-1 if p.convention == "ned" else 1)
                               * max(-v_max, min(v_max, K_Z * (1.0 - z))))
    wx, wy, _, _ = p.world_velocity(c)
    assert math.hypot(wx, wy) == pytest.approx(math.hypot(vx, vy), abs=1e-9)


def test_acceleration_integrates_from_measured_then_commanded_velocity() -> None:
    p = profile("crazyswarm2")  # 20 Hz
    pose = RosPose(0, 0, 1, 0, velocity=(0.2, 0.0))
    c = sp(u=(2.0, 1.0), u_kind="acceleration", pose=pose, v_prev=(-5.0, 0.0))
    assert p.world_velocity(c)[:2] == pytest.approx((0.3, 0.05))
    c = sp(u=(2.0, 1.0), u_kind="acceleration", pose=RosPose(0, 0, 1, 0), v_prev=(0.1, 0.0))
    assert p.world_velocity(c)[:2] == pytest.approx((0.2, 0.05))
    c = sp(u=(2.0, 1.0), u_kind="acceleration")
    assert p.world_velocity(c) == pytest.approx((0.1, 0.05, 0.0, 0.0))
    c = sp(u=(100.0, 0.0), u_kind="acceleration", pose=pose, v_max=0.7)
    assert p.world_velocity(c)[:2] == pytest.approx((0.7, 0.0))


def test_unicycle_command_on_world_profiles() -> None:
    pose = RosPose(0, 0, 1.0, math.pi / 2)
    c = sp(u=(0.4, 0.3), u_kind="unicycle", pose=pose)
    ts = profile("twist_stamped").setpoints(c, ENU)[0].msg["twist"]
    assert (ts["linear"]["x"], ts["linear"]["y"]) == pytest.approx((0.0, 0.4), abs=1e-12)
    assert ts["angular"]["z"] == pytest.approx(0.3)
    cf = profile("crazyswarm2").setpoints(c, ENU)[0].msg
    assert cf["yaw_rate"] == pytest.approx(math.degrees(0.3))  # deg/s
    traj = profile("px4").setpoints(c, ENU)[1].msg
    assert traj["velocity"][:2] == pytest.approx([0.4, 0.0], abs=1e-12)  # north in NED
    assert traj["yawspeed"] == pytest.approx(-0.3) and math.isnan(traj["yaw"])
    # no pose: no heading, no motion
    assert profile("twist_stamped").world_velocity(sp(u=(1, 1), u_kind="unicycle")) == \
        (0.0, 0.0, 0.0, 0.0)


@settings(max_examples=100)
@given(st.floats(-20, 20), st.floats(-20, 20), st.floats(-4, 4), st.floats(-20, 20),
       st.floats(-20, 20), st.floats(0.1, 3), st.floats(0.5, 5), st.floats(0.5, 10),
       st.sampled_from(["velocity", "acceleration"]))
def test_twist_uses_the_engine_unicycle_law(x: float, y: float, yaw: float, cx: float,
                                            cy: float, v_max: float, kv: float, kw: float,
                                            kind: str) -> None:
    p = profile("twist")
    f = MapFrame.from_spec(sim.FrameSpec(x=1, y=-1, yaw=0.7))
    c = sp(u=(5.0, -5.0), u_kind=kind, v_max=v_max, kv=kv, kw=kw,
           pose=RosPose(x, y, 0.0, yaw), target=(cx, cy, 2.0))
    (o,) = p.setpoints(c, f)
    vv, ww = sim.unicycle_law(np.array([[x, y]]), np.array([yaw]), np.array([[cx, cy]]), kv, kw)
    assert o.msg["linear"]["x"] == pytest.approx(max(-v_max, min(v_max, float(vv[0]))))
    assert o.msg["angular"]["z"] == pytest.approx(float(ww[0]))
    assert o.msg["linear"]["y"] == 0.0 and o.msg["linear"]["z"] == 0.0
    assert_clean([o])


def test_twist_unicycle_command_passes_through() -> None:
    (o,) = profile("twist").setpoints(sp(u=(2.0, 0.5), u_kind="unicycle", v_max=1.5), ENU)
    assert (o.msg["linear"]["x"], o.msg["angular"]["z"]) == (1.5, 0.5)
    (o,) = profile("twist").setpoints(sp(u=(0.0, 100.0), u_kind="unicycle", kw=2.0), ENU)
    assert o.msg["angular"]["z"] == pytest.approx(math.pi)  # capped at k_w pi / 2
    (o,) = profile("twist").setpoints(sp(u=(1.0, 1.0)), ENU)  # no pose: no heading
    assert o.msg["linear"]["x"] == 0.0 and o.msg["angular"]["z"] == 0.0


@pytest.mark.parametrize("spec", [sim.FrameSpec(x=3, y=4, z=0.2, yaw=0.8),
                                  sim.FrameSpec(x=-1, y=7, z=-0.2, yaw=2.5, convention="ned")])
@pytest.mark.parametrize(("name", "pt"), [("crazyswarm2", "PoseStamped"),
                                          ("px4", "VehicleLocalPosition"),
                                          ("pose_goal", "PoseStamped")])
def test_position_setpoint_reads_back_as_the_target(spec: sim.FrameSpec, name: str,
                                                    pt: str) -> None:
    """A position setpoint, read back as the pose it asks for, is the centroid at the
    altitude setpoint (ground profiles: the ground) with the current yaw."""
    f, p = MapFrame.from_spec(spec), profile(name)
    c = sp(kind="position", pose=RosPose(1.0, 2.0, 0.7, 0.4), target=(5.0, -3.0, 1.5))
    out = p.setpoints(c, f)
    assert_clean(out)
    m = out[-1].msg
    if name == "crazyswarm2":
        back = pose_stamped(m["x"], m["y"], m["z"], math.radians(m["yaw"]))
    elif name == "px4":
        assert out[0].msg["position"] is True and out[0].msg["velocity"] is False
        assert all(math.isnan(v) for v in m["velocity"] + m["acceleration"] + m["jerk"])
        back = vlp(*m["position"], m["yaw"])
    else:
        back = m
    r = p.read_pose(pt, back, f)
    z = 1.5 if p.airborne else 0.0
    assert (r.x, r.y, r.z) == pytest.approx((5.0, -3.0, z), abs=1e-9)
    assert wrap(r.yaw - 0.4) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("convention", ["enu", "ned"])
def test_px4_velocity_setpoint_ned(convention: str) -> None:
    """Field velocity east (ENU map, identity) is NED (0, v, 0); a climb is -vz; in an NED map
    whose field x is north, field x velocity is NED x."""
    f = MapFrame.from_spec(sim.FrameSpec(convention=convention))
    pose = RosPose(0, 0, 1.0, 0.0)
    mode, traj = profile("px4").setpoints(sp(u=(0.5, 0.0), pose=pose, target=(0, 0, 1.2)), f)
    assert mode.msg["velocity"] is True and not any(
        mode.msg[k] for k in FIELDS[mode.type] - {"timestamp", "velocity"})
    assert mode.msg["timestamp"] == traj.msg["timestamp"] == 1700000000250000  # us
    want = (0.0, 0.5, -0.2) if convention == "enu" else (0.5, 0.0, -0.2)
    assert traj.msg["velocity"] == pytest.approx(list(want))
    assert all(math.isnan(v) for v in traj.msg["position"] + traj.msg["acceleration"])
    # yaw = the current heading: field yaw 0 is east (ENU map) or north (NED map)
    assert traj.msg["yaw"] == pytest.approx(math.pi / 2 if convention == "enu" else 0.0)
    assert math.isnan(traj.msg["yawspeed"])


# -- hold -----------------------------------------------------------------------------------
POSE = RosPose(1.0, 2.0, 1.5, 0.3)


def test_hold_outputs() -> None:
    u = {"u": (0.7, 0.7)}
    (tw,) = profile("twist").setpoints(sp(mode="hold", pose=POSE, **u), ENU)
    assert numbers(tw.msg) == [(k, 0.0) for k in "xyzxyz"]
    (ts,) = profile("twist_stamped").setpoints(sp(mode="hold", pose=POSE, **u), ENU)
    assert vel_of(ts) == (0.0, 0.0, 0.0) and ts.msg["twist"]["angular"]["z"] == 0.0
    (cv,) = profile("crazyswarm2").setpoints(sp(mode="hold", pose=POSE, **u), ENU)
    assert vel_of(cv) == (0.0, 0.0, 0.0) and cv.msg["yaw_rate"] == 0.0
    (cp,) = profile("crazyswarm2").setpoints(sp(mode="hold", kind="position", pose=POSE), ENU)
    assert cp.type.endswith("Position")
    assert (cp.msg["x"], cp.msg["y"], cp.msg["z"]) == (1.0, 2.0, 1.5)
    assert cp.msg["yaw"] == pytest.approx(math.degrees(0.3))
    for kind in ("velocity", "position"):  # px4: a position hold, the heartbeat streams
        mode, traj = profile("px4").setpoints(sp(mode="hold", kind=kind, pose=POSE, **u), ENU)
        assert mode.msg["position"] is True and mode.msg["velocity"] is False
        assert traj.msg["position"] == pytest.approx([2.0, 1.0, -1.5])
        assert traj.msg["yaw"] == pytest.approx(math.pi / 2 - 0.3)
        assert all(math.isnan(v) for v in traj.msg["velocity"])
    (g,) = profile("pose_goal").setpoints(sp(mode="hold", pose=POSE), ENU)
    r = profile("pose_goal").read_pose("PoseStamped", g.msg, ENU)
    assert (r.x, r.y, r.z, r.yaw) == pytest.approx((1.0, 2.0, 1.5, 0.3))


def test_hold_at_the_anchor() -> None:
    anchor = RosPose(-1.0, -2.0, 1.0, 0.0)
    (cp,) = profile("crazyswarm2").setpoints(
        sp(mode="hold", kind="position", pose=POSE, anchor=anchor), ENU)
    assert (cp.msg["x"], cp.msg["y"], cp.msg["z"]) == (-1.0, -2.0, 1.0)
    c = sp(mode="hold", pose=POSE, anchor=anchor)
    assert profile("px4").hold(c, ENU) == profile("px4").setpoints(c, ENU)


def test_hold_without_a_pose() -> None:
    for name in ("twist", "twist_stamped", "crazyswarm2", "px4"):
        p = profile(name)
        for kind in p.setpoint_kinds:
            outs = p.setpoints(sp(mode="hold", kind=kind, u=(1.0, 1.0)), ENU)
            assert outs and all(v == 0.0 for v in vel_of_any(outs[-1]))
            assert outs[-1].topic == p.cmd_topics("velocity")[-1][0]
            if name == "px4":
                assert outs[0].msg["velocity"] is True  # the heartbeat goes on
            assert_clean(outs)
    # pose_goal has only position setpoints: nothing to send without a pose
    assert profile("pose_goal").setpoints(sp(mode="hold", kind="position"), ENU) == []
    assert profile("pose_goal").setpoints(sp(kind="position", u=(1, 1)), ENU) == []


def vel_of_any(o: Out) -> tuple[float, ...]:
    if o.type.endswith("/Twist"):
        return tuple(o.msg["linear"].values()) + tuple(o.msg["angular"].values())
    return vel_of(o)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_non_finite_command_holds(bad: tuple[float, float]) -> None:
    for name, p in PROFILES.items():
        for kind in p.setpoint_kinds:
            c = sp(u=bad, kind=kind, pose=POSE)
            assert p.setpoints(c, ENU) == p.hold(c, ENU), name
            c = sp(u=(0.1, 0.1), kind=kind, pose=POSE, target=(bad[0], bad[1], 1.0))
            assert p.setpoints(c, ENU) == p.hold(c, ENU), name


def test_setpoint_validation() -> None:
    for kw in ({"v_max": 0.0}, {"v_max": math.inf}, {"kv": -1.0}, {"kw": math.nan},
               {"now": -1.0}, {"now": math.nan}, {"u": (1.0,)}):
        with pytest.raises(ValueError):
            sp(**kw)
    with pytest.raises(ValueError):
        profile("pose_goal").setpoints(sp(kind="velocity"), ENU)


def test_header_stamp_and_frame_id() -> None:
    (o,) = profile("twist_stamped").setpoints(sp(now=12.75, frame_id="odom"), ENU)
    assert o.msg["header"] == {"stamp": {"sec": 12, "nanosec": 750000000}, "frame_id": "odom"}
    f = MapFrame.from_spec(sim.FrameSpec(frame_id="world"))
    (o,) = profile("crazyswarm2").setpoints(sp(), f)
    assert o.msg["header"]["frame_id"] == "world"


# -- nothing non-finite, whatever comes in ---------------------------------------------------------
big = st.floats(allow_nan=True, allow_infinity=True)
fin = st.floats(-1e12, 1e12, allow_nan=False)
ros_poses = st.builds(RosPose, fin, fin, fin, st.floats(-1e3, 1e3),
                      velocity=st.none() | st.tuples(fin, fin))
setpoints = st.builds(
    Setpoint, mode=st.sampled_from(["track", "hold"]), u=st.tuples(big, big),
    u_kind=st.sampled_from(sim.COMMAND_KINDS), v_max=st.floats(1e-3, 1e3),
    target=st.tuples(big, big, big), pose=st.none() | ros_poses,
    kv=st.floats(1e-3, 1e3), kw=st.floats(1e-3, 1e3), now=st.floats(0, 4e9),
    v_prev=st.none() | st.tuples(fin, fin), anchor=st.none() | ros_poses)
huge = st.floats(-1e300, 1e300) | fin
frames = st.builds(sim.FrameSpec, x=huge, y=huge, z=huge, yaw=st.floats(-1e3, 1e3),
                   convention=st.sampled_from(["enu", "ned"]))


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(list(PROFILES.values())), setpoints, frames, st.booleans())
def test_outputs_always_finite(p: Profile, c: Setpoint, spec: sim.FrameSpec,
                               position: bool) -> None:
    kind = "position" if position and "position" in p.setpoint_kinds else p.setpoint_kinds[0]
    c = Setpoint(**{**c.__dict__, "kind": kind})
    f = MapFrame.from_spec(spec)
    outs = p.setpoints(c, f)
    assert_clean(outs)
    assert outs or p.name == "pose_goal"
    for o in outs:
        if o.type != "px4_msgs/msg/OffboardControlMode":
            vx, vy, vz = vel_of_any(o)[:3] if "Position" not in o.type and \
                "PoseStamped" not in o.type and "Trajectory" not in o.type else (0, 0, 0)
            assert math.hypot(vx, vy) <= c.v_max * (1 + 1e-9)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["PoseStamped", "Odometry"]), st.tuples(big, big, big),
       st.tuples(big, big, big, big), st.tuples(big, big, big), frames)
def test_read_pose_finite_or_pose_error(pt: str, pos: tuple[float, ...],
                                        q: tuple[float, ...], vb: tuple[float, ...],
                                        spec: sim.FrameSpec) -> None:
    m = odometry(0, 0, 0, 0, vb) if pt == "Odometry" else pose_stamped(0, 0, 0, 0)
    body = m["pose"]["pose"] if pt == "Odometry" else m["pose"]
    body["position"] = dict(zip("xyz", pos, strict=True))
    body["orientation"] = dict(zip("xyzw", q, strict=True))
    try:
        r = profile("twist").read_pose(pt, m, MapFrame.from_spec(spec))
    except PoseError:
        return
    assert all(math.isfinite(v) for v in (r.x, r.y, r.z, r.yaw, *(r.velocity or ())))
