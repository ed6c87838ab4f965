"""The field <-> lab map transform (docs/ros2.md, "Frames"). Pure math, no I/O.

Frames
------
* **field**: the engine's frame. x, y in the plane, z up (altitude above the field's ground),
  yaw from x toward y (counter-clockwise seen from above), rad. Right-handed.
* **map**: the lab's frame (mocap, SLAM map, PX4 local frame), in its own convention
  (:data:`sim.MapConvention`): ``enu`` (x east, y north, z up, yaw from x toward y) or ``ned``
  (x north, y east, z down, yaw from north toward east).

:class:`sim.FrameSpec` places the field in the map, in the map's convention: ``(x, y, z)`` is the
field origin (z: the field's ground, altitude 0) and ``yaw`` the heading of the field's x axis.

Conventions
-----------
Any map coordinates can also be expressed in the other convention by the standard ENU <-> NED
conversion (the same origin; self-inverse, :func:`enu_ned`)::

    x_n = y_e,  y_n = x_e,  z_d = -z_u,  yaw_ned = pi/2 - yaw_enu;  yaw rates: r_ned = -r_enu

Every method takes the convention its map-side numbers are in (``convention``, default: the
map's own). So a profile whose messages are NED (PX4) gets the standard conversion from an
ENU map frame and none from an NED one; an ENU profile (REP 103) the other way round.

Internally the map is handled as ENU: the transform is a rotation about the vertical by the
field x axis's ENU heading plus a translation, so it preserves distances and its inverse is
exact up to rounding. Yaws come back wrapped to ``(-pi, pi]``.

Quaternions (ROS ``geometry_msgs/Quaternion``: x, y, z, w) carry a yaw about the frame's own
vertical axis (:func:`yaw_from_quaternion`, roll and pitch are ignored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from covcon.sim import FrameSpec, MapConvention

__all__ = [
    "MapFrame",
    "enu_ned",
    "in_convention",
    "quaternion_from_yaw",
    "rotate_by_quaternion",
    "vel_in_convention",
    "wrap",
    "yaw_from_quaternion",
]

Pose4 = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def wrap(a: float) -> float:
    """An angle wrapped to ``(-pi, pi]``, rad."""
    w = math.remainder(a, math.tau)  # in [-pi, pi]
    return math.pi if w == -math.pi else w


def enu_ned(x: float, y: float, z: float, yaw: float) -> Pose4:
    """The standard ENU <-> NED conversion of a pose (self-inverse): swap x and y, negate z,
    yaw -> pi/2 - yaw (wrapped)."""
    return y, x, -z, wrap(0.5 * math.pi - yaw)


def in_convention(x: float, y: float, z: float, yaw: float, src: MapConvention,
                  dst: MapConvention) -> Pose4:
    """A map pose given in convention ``src`` expressed in ``dst`` (same origin)."""
    return enu_ned(x, y, z, yaw) if src != dst else (x, y, z, wrap(yaw))


def vel_in_convention(vx: float, vy: float, vz: float, src: MapConvention,
                      dst: MapConvention) -> Vec3:
    """A map velocity (or any vector) given in ``src`` expressed in ``dst``."""
    return (vy, vx, -vz) if src != dst else (vx, vy, vz)


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (rotation about the frame's z axis, from x toward y; the ZYX Euler yaw) of a
    quaternion, rad in ``(-pi, pi]``; roll and pitch are ignored. The quaternion need not be
    normalised; a zero one raises ValueError."""
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not (n2 > 1e-12 and math.isfinite(n2)):
        raise ValueError("orientation quaternion is zero or not finite")
    return wrap(math.atan2(2.0 * (qw * qz + qx * qy), n2 - 2.0 * (qy * qy + qz * qz)))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)`` of a rotation by ``yaw`` about z (level)."""
    h = 0.5 * yaw
    return 0.0, 0.0, math.sin(h), math.cos(h)


def rotate_by_quaternion(q: tuple[float, float, float, float], v: Vec3) -> Vec3:
    """``v`` (in the rotated frame, e.g. a body velocity) expressed in the reference frame:
    ``q v q*`` for the quaternion ``q = (x, y, z, w)`` (normalised here; zero: ValueError)."""
    qx, qy, qz, qw = q
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not (n > 1e-6 and math.isfinite(n)):
        raise ValueError("orientation quaternion is zero or not finite")
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + (qy * tz - qz * ty),
            vy + qw * ty + (qz * tx - qx * tz),
            vz + qw * tz + (qx * ty - qy * tx))


@dataclass(frozen=True)
class MapFrame:
    """The field's place in the map (from a :class:`sim.FrameSpec`, :meth:`from_spec`).

    ``convention`` is the map's own; ``frame_id`` the ROS frame of poses and setpoints. The
    ENU twin of the spec (origin ``ox, oy, oz`` and the field x axis's ENU heading ``heading``)
    is what the transforms use."""

    ox: float
    oy: float
    oz: float
    heading: float
    convention: MapConvention = "enu"
    frame_id: str = "map"

    @classmethod
    def from_spec(cls, spec: FrameSpec) -> MapFrame:
        x, y, z, yaw = in_convention(spec.x, spec.y, spec.z, spec.yaw, spec.convention, "enu")
        return cls(x, y, z, yaw, spec.convention, spec.frame_id)

    @property
    def _cs(self) -> tuple[float, float]:
        return math.cos(self.heading), math.sin(self.heading)

    def _conv(self, convention: MapConvention | None) -> MapConvention:
        return self.convention if convention is None else convention

    def in_convention(self, X: float, Y: float, Z: float, YAW: float,
                      convention: MapConvention) -> Pose4:
        """A map pose in the map's own convention expressed in ``convention``."""
        return in_convention(X, Y, Z, YAW, self.convention, convention)

    # -- poses ------------------------------------------------------------------------------
    def to_map(self, x: float, y: float, z: float, yaw: float,
               convention: MapConvention | None = None) -> Pose4:
        """A field pose (m, m, altitude m, rad) in the map, in ``convention`` (default: the
        map's own)."""
        c, s = self._cs
        X, Y = self.ox + c * x - s * y, self.oy + s * x + c * y
        return in_convention(X, Y, self.oz + z, yaw + self.heading, "enu",
                             self._conv(convention))

    def to_field(self, X: float, Y: float, Z: float, YAW: float,
                 convention: MapConvention | None = None) -> Pose4:
        """A map pose, given in ``convention`` (default: the map's own), in the field."""
        X, Y, Z, YAW = in_convention(X, Y, Z, YAW, self._conv(convention), "enu")
        c, s = self._cs
        dx, dy = X - self.ox, Y - self.oy
        return c * dx + s * dy, -s * dx + c * dy, Z - self.oz, wrap(YAW - self.heading)

    # -- velocities and rates ---------------------------------------------------------------
    def vel_to_map(self, vx: float, vy: float, vz: float,
                   convention: MapConvention | None = None) -> Vec3:
        """A field velocity (m/s; vz: climb rate) in the map, in ``convention``."""
        c, s = self._cs
        return vel_in_convention(c * vx - s * vy, s * vx + c * vy, vz, "enu",
                                 self._conv(convention))

    def vel_to_field(self, vx: float, vy: float, vz: float,
                     convention: MapConvention | None = None) -> Vec3:
        """A map velocity, given in ``convention``, in the field."""
        ex, ey, ez = vel_in_convention(vx, vy, vz, self._conv(convention), "enu")
        c, s = self._cs
        return c * ex + s * ey, -s * ex + c * ey, ez

    def yaw_rate_to_map(self, r: float, convention: MapConvention | None = None) -> float:
        """A field yaw rate (counter-clockwise from above, rad/s) in ``convention``: NED
        yaw rates turn from north toward east, the other way."""
        return r if self._conv(convention) == "enu" else -r

    def yaw_rate_to_field(self, r: float, convention: MapConvention | None = None) -> float:
        """A map yaw rate, given in ``convention``, in the field (inverse of
        :meth:`yaw_rate_to_map`)."""
        return r if self._conv(convention) == "enu" else -r
