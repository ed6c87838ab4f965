"""Vehicle profiles: the pose a kind of vehicle publishes, the setpoint it takes, its send rate
and its failsafe hold (docs/ros2.md). Pure logic: messages are plain nested dicts keyed by the
ROS field names (``_msgs`` encodes / decodes them as CDR); topics are relative to the
vehicle's namespace (the dialects put them on Zenoh keys).

Profiles
--------
============= ================================ ===================================== ==== == ===
profile       pose in (first: default)         setpoint out                          conv Hz air
============= ================================ ===================================== ==== == ===
twist         ``odom`` Odometry,               ``cmd_vel`` Twist (body frame:        enu  20 no
              ``pose`` PoseStamped             linear.x, angular.z; unicycle UGVs)
twist_stamped ``pose`` PoseStamped             ``cmd_vel`` TwistStamped (world)      enu  20 yes
crazyswarm2   ``pose`` PoseStamped             ``cmd_velocity_world`` VelocityWorld, enu  20 yes
                                               or ``cmd_position`` Position
px4           ``fmu/out/vehicle_local_         ``fmu/in/offboard_control_mode``      ned  20 yes
              position`` VehicleLocalPosition  + ``fmu/in/trajectory_setpoint``
pose_goal     ``pose`` PoseStamped,            ``goal_pose`` PoseStamped (Nav2)      enu  2  no
              ``odom`` Odometry
============= ================================ ===================================== ==== == ===

(conv: the messages' convention; Hz: the send rate, hold included; air: airborne-capable,
i.e. it gets a climb rate / an altitude.) Full type names: geometry_msgs/msg/Twist,
geometry_msgs/msg/TwistStamped, geometry_msgs/msg/PoseStamped, nav_msgs/msg/Odometry,
crazyflie_interfaces/msg/VelocityWorld, crazyflie_interfaces/msg/Position,
px4_msgs/msg/VehicleLocalPosition, px4_msgs/msg/TrajectorySetpoint,
px4_msgs/msg/OffboardControlMode.

A link's ``pose_topic`` replaces the pose topic; its ``cmd_topic`` the main setpoint topic
(px4: ``trajectory_setpoint``; the OffboardControlMode heartbeat keeps its topic).

* **twist_stamped** is the convention of pac-ws and of ArduPilot's DDS interface (AP_DDS):
  ArduPilot publishes ``ap/pose/filtered`` (PoseStamped) and takes ``ap/cmd_vel``
  (TwistStamped; a header ``frame_id`` of ``map`` means ENU world, ``base_link`` body):
  set ``pose_topic: ap/pose/filtered`` and ``cmd_topic: ap/cmd_vel`` on the link
  (namespace ``/`` unless the vehicle runs under one) and keep the frame_id ``map``.
* **crazyswarm2**: NOT ``cmd_vel_legacy`` (a roll/pitch/yaw-rate/thrust attitude command).
  Crazyswarm2's yaw units are degrees: ``Position.yaw`` deg, ``VelocityWorld.yaw_rate`` deg/s.
  Velocity-world setpoints need the PID controller (not Mellinger).
* **px4**: PX4 messages are NED (x north, y east, z down, yaw from north toward east) and
  stamped in microseconds since PX4's boot (no usable stamp: receipt time applies).
  TrajectorySetpoint NaN = "not controlled": a velocity setpoint has position / acceleration
  / jerk NaN, a position setpoint velocity / acceleration / jerk NaN; the OffboardControlMode
  flag matching it (``velocity`` or ``position``) is set, every other flag false.

Engine command -> setpoint
--------------------------
``T = 1 / rate``; ``sat`` scales a horizontal velocity down to ``|v| <= v_max`` (``clip``:
``|v| <= v_max`` for a signed speed); yaw rates are capped at ``k_w pi/2`` (the unicycle law's
own bound); ``vz = K_Z (z* - z)`` with ``|vz| <= v_max`` is the climb toward the target
altitude ``z*`` (airborne profiles; 0 with no pose). Every frame change goes through
:class:`MapFrame` (field -> map, then the profile's convention).

============ ========================= ========================== =======================
u_kind       twist (body frame)        world velocity             position setpoints
                                       (twist_stamped,            (crazyswarm2, px4,
                                       crazyswarm2, px4)          pose_goal)
============ ========================= ========================== =======================
velocity     unicycle law toward the   ``sat(u)``                 the centroid at ``z*``
(m/s)        centroid (below)                                     (ground profiles:
                                                                  ``z = 0``), yaw = the
acceleration unicycle law toward the   ``sat(v0 + u T)``, v0 =    vehicle's current yaw
(m/s^2)      centroid                  measured velocity, else    (every u_kind)
                                       ``v_prev``, else 0
unicycle     ``linear.x = clip(v)``,   ``sat(v (cos, sin)(yaw))``
[v, w]       ``angular.z = w``         and yaw rate ``w``
============ ========================= ========================== =======================

* A world velocity for the body-frame ``twist`` profile goes through the engine's own
  unicycle law (:func:`sim.unicycle_law`, [2.21, 2.22]) toward the centroid with the agent's
  gains ``k_v, k_w``, rather than projecting the world velocity on the heading: it is the law
  the engine's unicycles are proven with (the distance to the centroid never grows, and it
  converges for ``k_w > k_v``), it drives backwards to a target behind instead of stalling
  and turning on the spot, and it keeps the same equilibrium (the centroid) as the engine's
  velocity / acceleration laws. With no pose (no heading) it sends zero.
* World-velocity profiles with a velocity / acceleration command keep their heading: yaw rate
  0 (twist_stamped ``angular.z``, crazyswarm2 ``yaw_rate``) and, on PX4, ``yaw`` = the
  current heading (NaN with no pose), ``yawspeed`` NaN. A unicycle command turns them at
  ``w`` (PX4: ``yaw`` NaN, ``yawspeed`` = ``-w`` in NED).
* Position setpoints are not speed-limited by the console: the vehicle's own limits apply
  (PX4 ``MPC_XY_VEL_MAX``, the Crazyflie position controller's velocity limit, Nav2's).
* Acceleration integration needs the velocity the vehicle is moving at: its measured one
  (Odometry twist, PX4 vx/vy), else the one commanded last (``Setpoint.v_prev``, kept by the
  caller from :meth:`Profile.world_velocity`).
* A command or target that is not finite, or any outgoing number that would not be finite
  or not a float32 (other than PX4's NaN "unused" fields), turns the output into the hold
  below (and a hold that would not be, into zero velocity / nothing).

Hold (failsafe)
---------------
Hold is the profile's own safe setpoint, **streamed at the profile's rate** like tracking
(never silence), at the pose latched when the hold began (``Setpoint.anchor``, default the
last pose):

* twist / twist_stamped / crazyswarm2 velocity: zero velocity;
* crazyswarm2 position: ``cmd_position`` at the anchor (x, y, z, yaw);
* px4 (both setpoints): a position hold at the anchor (velocity NaN, OffboardControlMode
  ``position``): the heartbeat keeps streaming;
* pose_goal: the goal = the anchor (Nav2 stops where it is);
* with no pose yet: zero velocity (crazyswarm2 / px4 position: their velocity setpoint, so
  PX4's heartbeat goes on); pose_goal, which has only position setpoints: nothing.

Failsafe facts the rates are chosen for: a Crazyflie levels out 0.5 s after its last
low-level setpoint and cuts its motors after 2 s (Crazyswarm2 asks for >= 5 Hz); PX4 leaves
offboard mode (to its failsafe, ``COM_OBL_RC_ACT``) when the OffboardControlMode heartbeat
stops for ``COM_OF_LOSS_T`` (>= 2 Hz required); a ROS base driver usually stops on a
``cmd_vel`` timeout. The console never arms, takes off, lands or switches a flight mode:
the pilot / the vehicle's own stack does; the console streams setpoints only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from numbers import Real
from typing import Any, Literal, NamedTuple

import numpy as np

from covcon.sim import (
    ROS2_POSE_TYPES,
    ROS2_PROFILES,
    ROS2_SETPOINTS,
    CommandKind,
    MapConvention,
    Ros2LinkSpec,
    Ros2PoseType,
    Ros2Profile,
    Ros2Setpoint,
    unicycle_law,
)

from ._frames import MapFrame, quaternion_from_yaw, rotate_by_quaternion, yaw_from_quaternion

__all__ = [
    "K_Z",
    "POSE_MSG_TYPES",
    "PROFILES",
    "Mode",
    "Out",
    "PoseError",
    "Profile",
    "RosPose",
    "Setpoint",
    "Topics",
    "profile",
]

Mode = Literal["track", "hold"]

#: vertical gain of the climb toward the altitude setpoint, 1/s
K_Z = 1.0
#: inputs are clipped to this magnitude before any arithmetic (no overflow), m, m/s, rad/s
_BIG = 1e9

#: full type names of the pose messages
POSE_MSG_TYPES: dict[Ros2PoseType, str] = {
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "Odometry": "nav_msgs/msg/Odometry",
    "VehicleLocalPosition": "px4_msgs/msg/VehicleLocalPosition",
}
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CF_VELOCITY_WORLD = "crazyflie_interfaces/msg/VelocityWorld"
CF_POSITION = "crazyflie_interfaces/msg/Position"
PX4_TRAJECTORY = "px4_msgs/msg/TrajectorySetpoint"
PX4_OFFBOARD = "px4_msgs/msg/OffboardControlMode"
_OFFBOARD_FLAGS = ("position", "velocity", "acceleration", "attitude", "body_rate",
                   "thrust_and_torque", "direct_actuator")
_NAN = math.nan
_F32_MAX = 3.4028234663852886e38


class PoseError(ValueError):
    """A pose message that cannot be used (the reason is short, for a counter / log)."""


@dataclass(frozen=True)
class RosPose:
    """A vehicle's pose in the field frame: m, m, altitude m, yaw rad (from x toward y).

    ``stamp``: unix seconds of its header, None where the message has none usable (0, or
    PX4's time since boot); ``velocity``: horizontal field-frame velocity m/s when the message
    carries one (Odometry twist rotated from the body frame, PX4 vx/vy); ``frame_id``: the
    header's, None when empty or absent."""

    x: float
    y: float
    z: float
    yaw: float
    stamp: float | None = None
    velocity: tuple[float, float] | None = None
    frame_id: str | None = None


@dataclass(frozen=True)
class Setpoint:
    """What to send this tick; everything in the field frame.

    - mode: ``track`` the engine's command, or ``hold``;
    - u, u_kind: the engine's command: velocity m/s or acceleration m/s^2 as (x, y), or
      unicycle (v m/s, w rad/s);
    - v_max: the speed limit, m/s;
    - target: the centroid (x, y) and the altitude setpoint z, m;
    - pose: the vehicle's last accepted pose (None: none yet);
    - kv, kw: the unicycle gains, 1/s (the agent's :class:`sim.GainsSpec`);
    - now: unix s (header stamps; PX4's ``timestamp`` in µs);
    - kind: velocity or position setpoint (the link's ``setpoint_kind``; None: the
      profile's first);
    - frame_id: of the outgoing headers (None: the frame's);
    - v_prev: the horizontal velocity commanded last (:meth:`Profile.world_velocity`), for
      acceleration commands when the pose carries no velocity;
    - anchor: the pose latched when the hold began (None: pose).
    """

    mode: Mode
    u: tuple[float, ...]
    u_kind: CommandKind
    v_max: float
    target: tuple[float, float, float]
    pose: RosPose | None = None
    kv: float = 3.0
    kw: float = 6.0
    now: float = 0.0
    kind: Ros2Setpoint | None = None
    frame_id: str | None = None
    v_prev: tuple[float, float] | None = None
    anchor: RosPose | None = None

    def __post_init__(self) -> None:
        for name in ("v_max", "kv", "kw"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, not {v}")
        if not (math.isfinite(self.now) and self.now >= 0):
            raise ValueError(f"now must be finite and >= 0, not {self.now}")
        if len(self.u) != 2:
            raise ValueError(f"u has 2 components, not {len(self.u)}")


class Out(NamedTuple):
    """One outgoing message: its topic (relative to the namespace), full type name, fields."""

    topic: str
    type: str
    msg: dict[str, Any]


class Topics(NamedTuple):
    """A link's topics as (topic, type): the pose it reads, the setpoints it sends, and
    ``fallback``: what hold may send besides (the velocity setpoint of a position link, for
    a vehicle with no pose yet: crazyswarm2; empty where it shares ``cmd``'s topics)."""

    pose: tuple[str, str]
    cmd: tuple[tuple[str, str], ...]
    fallback: tuple[tuple[str, str], ...] = ()


# -- small helpers ----------------------------------------------------------------------------
def _clip(v: float, lim: float = _BIG) -> float:
    """v within [-lim, lim]; NaN -> 0 (a caller's unknown)."""
    return 0.0 if v != v else max(-lim, min(lim, v))


def _sat(vx: float, vy: float, v_max: float) -> tuple[float, float]:
    """Scale (vx, vy) down to a norm <= v_max (no overflow for any finite input)."""
    m = max(abs(vx), abs(vy))
    if m == 0.0:
        return 0.0, 0.0
    ux, uy = vx / m, vy / m
    h = math.hypot(ux, uy)
    speed = min(v_max, m * h)
    return speed * ux / h, speed * uy / h


def _stamp(now: float) -> dict[str, int]:
    sec = math.floor(now)
    nsec = min(999_999_999, max(0, round((now - sec) * 1e9)))
    return {"sec": int(sec), "nanosec": int(nsec)}


def _header(cmd: Setpoint) -> dict[str, Any]:
    return {"stamp": _stamp(cmd.now), "frame_id": cmd.frame_id or ""}


def _vec(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x) + 0.0, "y": float(y) + 0.0, "z": float(z) + 0.0}  # no -0.0


def _all_finite(obj: Any, nan_ok: frozenset[str] = frozenset(), key: str = "") -> bool:
    # plain loops, not all() over generators: this runs on every setpoint of every vehicle
    # (bench.ros2), and the generators were most of a setpoint's cost
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not _all_finite(v, nan_ok, k):
                return False
        return True
    if isinstance(obj, (list, tuple)):
        for v in obj:
            if not _all_finite(v, nan_ok, key):
                return False
        return True
    if isinstance(obj, float):  # finite and a float32 (PX4 / Crazyswarm2 fields are)
        return abs(obj) <= _F32_MAX or (key in nan_ok and math.isnan(obj))
    return True


def _get(msg: Any, *path: str) -> Any:
    cur = msg
    for k in path:
        # a decoded message is plain dicts: ``type(...) is dict`` spares them the ABC
        # isinstance check (slow: ten per pose, 5000 poses/s with 100 vehicles at 50 Hz)
        if not (type(cur) is dict or isinstance(cur, Mapping)) or k not in cur:
            raise PoseError(f"missing {'.'.join(path)}")
        cur = cur[k]
    return cur


def _num(msg: Any, *path: str) -> float:
    v = _get(msg, *path)
    # float / int first: the decoder's own types, without the ABC check (bool is not int here)
    if type(v) is not float and type(v) is not int and (
            isinstance(v, bool) or not isinstance(v, Real)):
        raise PoseError(f"{'.'.join(path)} is not a number")
    f = float(v)
    if not math.isfinite(f):
        raise PoseError(f"{'.'.join(path)} is not finite")
    return f


def _flag(msg: Any, name: str) -> bool:
    """A bool field (Python's or numpy's bool)."""
    v = _get(msg, name)
    if isinstance(v, bool | np.bool_):
        return bool(v)
    raise PoseError(f"{name} is not a bool")


def _header_of(msg: Any) -> tuple[float | None, str | None]:
    """(stamp unix s or None, frame_id or None) of a std_msgs/Header."""
    h = _get(msg, "header")
    sec, nsec = _num(h, "stamp", "sec"), _num(h, "stamp", "nanosec")
    stamp = sec + nsec * 1e-9 if sec > 0 else None
    fid = h.get("frame_id") if isinstance(h, Mapping) else None
    return stamp, (fid if isinstance(fid, str) and fid else None)


def _quat(msg: Any, *path: str) -> tuple[float, float, float, float]:
    return (_num(msg, *path, "x"), _num(msg, *path, "y"), _num(msg, *path, "z"),
            _num(msg, *path, "w"))


# -- the profile ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Profile:
    """One kind of vehicle (the module docstring's tables)."""

    name: Ros2Profile
    convention: MapConvention
    rate_hz: float
    airborne: bool
    body_frame: bool
    pose_topics: Mapping[Ros2PoseType, str]
    setpoint_topics: Mapping[Ros2Setpoint, tuple[str, str]]
    heartbeat: tuple[str, str] | None = None

    @property
    def pose_types(self) -> tuple[Ros2PoseType, ...]:
        return ROS2_POSE_TYPES[self.name]

    @property
    def setpoint_kinds(self) -> tuple[Ros2Setpoint, ...]:
        return ROS2_SETPOINTS[self.name]

    @property
    def period(self) -> float:
        """The send period 1 / rate, s."""
        return 1.0 / self.rate_hz

    # -- topics ---------------------------------------------------------------------------
    def pose_topic(self, pose_type: Ros2PoseType | None = None,
                   override: str | None = None) -> tuple[str, str]:
        """(topic, full type name) of the pose it reads."""
        pt = pose_type or self.pose_types[0]
        if pt not in self.pose_types:
            raise ValueError(f"profile {self.name} reads {' or '.join(self.pose_types)}, "
                             f"not {pt}")
        return override or self.pose_topics[pt], POSE_MSG_TYPES[pt]

    def cmd_topics(self, kind: Ros2Setpoint | None = None,
                   override: str | None = None) -> tuple[tuple[str, str], ...]:
        """(topic, type) of what a ``kind`` setpoint sends: the heartbeat (px4) first, then
        the main setpoint topic (``override`` replaces its name)."""
        k = kind or self.setpoint_kinds[0]
        if k not in self.setpoint_kinds:
            raise ValueError(f"profile {self.name} sends "
                             f"{' or '.join(self.setpoint_kinds)} setpoints, not {k}")
        topic, typ = self.setpoint_topics[k]
        main = (override or topic, typ)
        return (self.heartbeat, main) if self.heartbeat else (main,)

    def topics(self, link: Ros2LinkSpec) -> Topics:
        """A link's topics, with its overrides, relative to its namespace."""
        if link.profile != self.name:
            raise ValueError(f"link of profile {link.profile}, not {self.name}")
        cmd = self.cmd_topics(link.setpoint_kind, link.cmd_topic)
        fallback: tuple[tuple[str, str], ...] = ()
        if link.setpoint_kind == "position" and "velocity" in self.setpoint_kinds:
            main = self.setpoint_topics[link.setpoint_kind]
            vel = self.setpoint_topics["velocity"]
            if vel != main:
                fallback = (vel,)
        return Topics(self.pose_topic(link.pose_kind, link.pose_topic), cmd, fallback)

    # -- pose in --------------------------------------------------------------------------
    def read_pose(self, pose_type: Ros2PoseType, msg: Mapping[str, Any],
                  frame: MapFrame) -> RosPose:
        """A pose message (dict, in the profile's convention) in the field frame; PoseError
        with a short reason when it cannot be used (missing or non-numeric fields, non-finite
        values, a zero quaternion, PX4 ``xy_valid`` / ``z_valid`` false). Checking
        ``RosPose.frame_id`` against the link's and choosing header / receipt time
        (``Ros2LinkSpec.stamp``) are the caller's."""
        if pose_type not in self.pose_types:
            raise PoseError(f"profile {self.name} does not read {pose_type}")
        if not isinstance(msg, Mapping):
            raise PoseError("not a message")
        conv = self.convention
        try:
            if pose_type == "VehicleLocalPosition":
                return _read_px4(msg, frame, conv)
            stamp, fid = _header_of(msg)
            base = ("pose", "pose") if pose_type == "Odometry" else ("pose",)
            X, Y, Z = (_num(msg, *base, "position", a) for a in "xyz")
            q = _quat(msg, *base, "orientation")
            yaw_map = yaw_from_quaternion(*q)
            x, y, z, yaw = frame.to_field(X, Y, Z, yaw_map, conv)
            vel = None
            if pose_type == "Odometry":
                vb = tuple(_num(msg, "twist", "twist", "linear", a) for a in "xyz")
                vm = rotate_by_quaternion(q, (vb[0], vb[1], vb[2]))  # body -> map
                fx, fy, _ = frame.vel_to_field(*vm, conv)
                vel = (fx, fy)
        except PoseError:
            raise
        except (ValueError, TypeError, OverflowError) as e:
            raise PoseError(str(e)) from None
        return _checked(RosPose(x, y, z, yaw, stamp, vel, fid))

    # -- setpoint out ---------------------------------------------------------------------
    def world_velocity(self, cmd: Setpoint) -> tuple[float, float, float, float]:
        """The field-frame velocity a tracking command asks for: (vx, vy, vz m/s, yaw rate
        rad/s), saturated (for ``twist`` the world equivalent of its body command). Keep
        (vx, vy) as the next ``Setpoint.v_prev``."""
        ux, uy = _clip(cmd.u[0]), _clip(cmd.u[1])
        p = cmd.pose
        w_max = cmd.kw * 0.5 * math.pi
        vz = 0.0
        if self.airborne and p is not None:
            vz = max(-cmd.v_max, min(cmd.v_max, K_Z * (_clip(cmd.target[2]) - p.z)))
        if self.body_frame:
            v, w = self._body(cmd)
            if p is None:
                return 0.0, 0.0, 0.0, 0.0
            return v * math.cos(p.yaw), v * math.sin(p.yaw), 0.0, w
        if cmd.u_kind == "velocity":
            vx, vy = _sat(ux, uy, cmd.v_max)
            return vx, vy, vz, 0.0
        if cmd.u_kind == "acceleration":
            v0 = (p.velocity if p is not None and p.velocity is not None
                  else cmd.v_prev or (0.0, 0.0))
            vx, vy = _sat(_clip(v0[0]) + ux * self.period, _clip(v0[1]) + uy * self.period,
                          cmd.v_max)
            return vx, vy, vz, 0.0
        if p is None:  # unicycle command with no heading
            return 0.0, 0.0, vz, 0.0
        v = max(-cmd.v_max, min(cmd.v_max, ux))
        return v * math.cos(p.yaw), v * math.sin(p.yaw), vz, max(-w_max, min(w_max, uy))

    def _body(self, cmd: Setpoint) -> tuple[float, float]:
        """(v, w) of the body-frame twist profile."""
        p = cmd.pose
        w_max = cmd.kw * 0.5 * math.pi
        if cmd.u_kind == "unicycle":
            v, w = _clip(cmd.u[0]), _clip(cmd.u[1])
        elif p is None:
            return 0.0, 0.0
        else:
            vv, ww = unicycle_law([[p.x, p.y]], [p.yaw],
                                  [[_clip(cmd.target[0]), _clip(cmd.target[1])]],
                                  cmd.kv, cmd.kw)
            v, w = float(vv[0]), float(ww[0])
        return max(-cmd.v_max, min(cmd.v_max, v)), max(-w_max, min(w_max, w))

    def setpoints(self, cmd: Setpoint, frame: MapFrame, *,
                  cmd_topic: str | None = None) -> list[Out]:
        """The messages to send this tick (``cmd_topic``: the link's override of the main
        setpoint topic). Never a non-finite number except PX4's NaN "unused" fields."""
        cmd = self._resolved(cmd, frame)
        if cmd.mode == "track" and _finite(cmd.u) and _finite(cmd.target):
            try:
                out = self._track(cmd, frame, cmd_topic)
            except (ValueError, OverflowError):
                out = None
            if out is not None and all(self._ok(o) for o in out):
                return out
        out = self._hold(cmd, frame, cmd_topic)
        return out if all(self._ok(o) for o in out) else self._zero(cmd, frame, cmd_topic)

    def hold(self, cmd: Setpoint, frame: MapFrame, *, cmd_topic: str | None = None
             ) -> list[Out]:
        """The hold messages whatever ``cmd.mode`` says."""
        cmd = self._resolved(cmd, frame)
        out = self._hold(cmd, frame, cmd_topic)
        return out if all(self._ok(o) for o in out) else self._zero(cmd, frame, cmd_topic)

    # -- internals ------------------------------------------------------------------------
    def _resolved(self, cmd: Setpoint, frame: MapFrame) -> Setpoint:
        if cmd.kind is not None and cmd.kind not in self.setpoint_kinds:
            raise ValueError(f"profile {self.name} sends "
                             f"{' or '.join(self.setpoint_kinds)} setpoints, not {cmd.kind}")
        if cmd.kind is None or cmd.frame_id is None:
            return replace(cmd, kind=cmd.kind or self.setpoint_kinds[0],
                           frame_id=cmd.frame_id or frame.frame_id)
        return cmd

    def _ok(self, o: Out) -> bool:
        nan_ok = frozenset({"position", "velocity", "acceleration", "jerk", "yaw",
                            "yawspeed"}) if o.type == PX4_TRAJECTORY else frozenset()
        return _all_finite(o.msg, nan_ok)

    def _topic(self, kind: Ros2Setpoint, cmd: Setpoint, cmd_topic: str | None
               ) -> tuple[str, str]:
        topic, typ = self.setpoint_topics[kind]
        # the override replaces the main topic
        main = self.setpoint_topics[cmd.kind or self.setpoint_kinds[0]][0]
        return (cmd_topic if cmd_topic and topic == main else topic), typ

    def _track(self, cmd: Setpoint, frame: MapFrame, cmd_topic: str | None
               ) -> list[Out] | None:
        p = cmd.pose
        if cmd.kind == "position":
            if p is None:
                return None
            z = _clip(cmd.target[2]) if self.airborne else 0.0
            return self._position(cmd, frame, cmd_topic,
                                  (_clip(cmd.target[0]), _clip(cmd.target[1]), z, p.yaw))
        if self.body_frame:
            v, w = self._body(cmd)
            return [Out(*self._topic("velocity", cmd, cmd_topic), _twist(v, w))]
        vx, vy, vz, w = self.world_velocity(cmd)
        return self._velocity(cmd, frame, cmd_topic, (vx, vy, vz), w,
                              turning=cmd.u_kind == "unicycle")

    def _hold(self, cmd: Setpoint, frame: MapFrame, cmd_topic: str | None) -> list[Out]:
        a = cmd.anchor or cmd.pose
        if a is not None and (cmd.kind == "position" or self.name == "px4"):
            return self._position(cmd, frame, cmd_topic, (a.x, a.y, a.z, a.yaw))
        return self._zero(cmd, frame, cmd_topic)

    def _zero(self, cmd: Setpoint, frame: MapFrame, cmd_topic: str | None) -> list[Out]:
        if "velocity" not in self.setpoint_kinds:
            return []
        if self.body_frame:
            return [Out(*self._topic("velocity", cmd, cmd_topic), _twist(0.0, 0.0))]
        return self._velocity(cmd, frame, cmd_topic, (0.0, 0.0, 0.0), 0.0, turning=False,
                              zero=True)

    def _velocity(self, cmd: Setpoint, frame: MapFrame, cmd_topic: str | None,
                  v: tuple[float, float, float], w: float, *, turning: bool,
                  zero: bool = False) -> list[Out]:
        conv = self.convention
        mx, my, mz = frame.vel_to_map(*v, conv)
        r = frame.yaw_rate_to_map(w, conv)
        topic = self._topic("velocity", cmd, cmd_topic)
        if self.name == "twist_stamped":
            return [Out(*topic, {"header": _header(cmd),
                                 "twist": {"linear": _vec(mx, my, mz),
                                           "angular": _vec(0.0, 0.0, r)}})]
        if self.name == "crazyswarm2":
            return [Out(*topic, {"header": _header(cmd), "vel": _vec(mx, my, mz),
                                 "yaw_rate": float(math.degrees(r))})]
        # px4
        p = cmd.pose
        if turning:
            yaw, yawspeed = _NAN, float(r)
        elif p is not None and not zero:
            yaw, yawspeed = float(frame.to_map(p.x, p.y, p.z, p.yaw, conv)[3]), _NAN
        else:
            yaw, yawspeed = _NAN, _NAN
        return self._px4(cmd, topic, "velocity", {
            "position": [_NAN] * 3,
            "velocity": [float(mx) + 0.0, float(my) + 0.0, float(mz) + 0.0],
            "yaw": yaw, "yawspeed": yawspeed})

    def _position(self, cmd: Setpoint, frame: MapFrame, cmd_topic: str | None,
                  pose: tuple[float, float, float, float]) -> list[Out]:
        conv = self.convention
        X, Y, Z, YAW = frame.to_map(*pose, conv)
        topic = self._topic("position", cmd, cmd_topic)
        if self.name == "crazyswarm2":
            return [Out(*topic, {"header": _header(cmd), "x": float(X), "y": float(Y),
                                 "z": float(Z), "yaw": float(math.degrees(YAW))})]
        if self.name == "px4":
            return self._px4(cmd, topic, "position", {
                "position": [float(X), float(Y), float(Z)], "velocity": [_NAN] * 3,
                "yaw": float(YAW), "yawspeed": _NAN})
        qx, qy, qz, qw = quaternion_from_yaw(YAW)
        return [Out(*topic, {"header": _header(cmd), "pose": {
            "position": _vec(X, Y, Z),
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}})]

    def _px4(self, cmd: Setpoint, topic: tuple[str, str], flag: str,
             fields: dict[str, Any]) -> list[Out]:
        us = int(cmd.now * 1e6)
        assert self.heartbeat is not None
        mode = {"timestamp": us, **{f: f == flag for f in _OFFBOARD_FLAGS}}
        traj = {"timestamp": us, "position": fields["position"],
                "velocity": fields["velocity"], "acceleration": [_NAN] * 3,
                "jerk": [_NAN] * 3, "yaw": fields["yaw"], "yawspeed": fields["yawspeed"]}
        return [Out(*self.heartbeat, mode), Out(*topic, traj)]


def _twist(v: float, w: float) -> dict[str, Any]:
    return {"linear": _vec(v, 0.0, 0.0), "angular": _vec(0.0, 0.0, w)}


def _finite(xs: Iterable[float]) -> bool:
    try:
        return all(math.isfinite(x) for x in xs)
    except TypeError:
        return False


def _checked(p: RosPose) -> RosPose:
    vals = [p.x, p.y, p.z, p.yaw, *(p.velocity or ())]
    if not all(math.isfinite(v) for v in vals):
        raise PoseError("pose is not finite in the field frame")
    return p


def _read_px4(msg: Mapping[str, Any], frame: MapFrame, conv: MapConvention) -> RosPose:
    for flag in ("xy_valid", "z_valid"):
        if not _flag(msg, flag):
            raise PoseError(f"{flag} false")
    X, Y, Z = _num(msg, "x"), _num(msg, "y"), _num(msg, "z")
    heading = _num(msg, "heading")
    _num(msg, "timestamp")
    x, y, z, yaw = frame.to_field(X, Y, Z, heading, conv)
    vel = None
    if "v_xy_valid" in msg and _flag(msg, "v_xy_valid"):
        vx, vy = _num(msg, "vx"), _num(msg, "vy")
        fx, fy, _ = frame.vel_to_field(vx, vy, 0.0, conv)
        vel = (fx, fy)
    # timestamp: microseconds since PX4's boot, not a unix time
    return _checked(RosPose(x, y, z, yaw, None, vel, None))


def _make() -> dict[Ros2Profile, Profile]:
    ps = [
        Profile("twist", "enu", 20.0, False, True,
                {"Odometry": "odom", "PoseStamped": "pose"},
                {"velocity": ("cmd_vel", TWIST)}),
        Profile("twist_stamped", "enu", 20.0, True, False,
                {"PoseStamped": "pose"},
                {"velocity": ("cmd_vel", TWIST_STAMPED)}),
        Profile("crazyswarm2", "enu", 20.0, True, False,
                {"PoseStamped": "pose"},
                {"velocity": ("cmd_velocity_world", CF_VELOCITY_WORLD),
                 "position": ("cmd_position", CF_POSITION)}),
        Profile("px4", "ned", 20.0, True, False,
                {"VehicleLocalPosition": "fmu/out/vehicle_local_position"},
                {"velocity": ("fmu/in/trajectory_setpoint", PX4_TRAJECTORY),
                 "position": ("fmu/in/trajectory_setpoint", PX4_TRAJECTORY)},
                heartbeat=("fmu/in/offboard_control_mode", PX4_OFFBOARD)),
        Profile("pose_goal", "enu", 2.0, False, False,
                {"PoseStamped": "pose", "Odometry": "odom"},
                {"position": ("goal_pose", POSE_STAMPED)}),
    ]
    reg = {p.name: p for p in ps}
    assert tuple(reg) == ROS2_PROFILES
    return reg


#: one Profile per name of sim.ROS2_PROFILES
PROFILES: Mapping[Ros2Profile, Profile] = _make()


def profile(name: Ros2Profile | str) -> Profile:
    """The profile called ``name`` (KeyError naming the known ones otherwise)."""
    try:
        return PROFILES[name]  # type: ignore[index]
    except KeyError:
        raise KeyError(f"unknown ROS 2 profile {name!r}: one of "
                       f"{', '.join(ROS2_PROFILES)}") from None
