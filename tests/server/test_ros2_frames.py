"""The field <-> map transform (covcon.server.ros2._frames): exact inverses, ENU / NED."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcon import sim
from covcon.server.ros2._frames import (
    MapFrame,
    enu_ned,
    in_convention,
    quaternion_from_yaw,
    rotate_by_quaternion,
    vel_in_convention,
    wrap,
    yaw_from_quaternion,
)

coord = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-20.0, 20.0, allow_nan=False)
conv = st.sampled_from(["enu", "ned"])
specs = st.builds(sim.FrameSpec, x=coord, y=coord, z=st.floats(-100, 100), yaw=angle,
                  convention=conv)
poses = st.tuples(coord, coord, st.floats(-100, 100), angle)

TOL = 1e-7


def ang_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(wrap(a - b)) <= tol


def close(p: tuple[float, ...], q: tuple[float, ...], tol: float = TOL) -> bool:
    return all(abs(a - b) <= tol * (1 + abs(a) + abs(b)) for a, b in zip(p, q, strict=True))


def pose_close(p: tuple[float, ...], q: tuple[float, ...]) -> bool:
    return close(p[:3], q[:3]) and ang_close(p[3], q[3], 1e-9)


# -- conversions ------------------------------------------------------------------------------
def test_enu_ned_standard_conversion() -> None:
    x, y, z, yaw = enu_ned(1.0, 2.0, 3.0, 0.0)  # east 1, north 2, up 3, facing east
    assert (x, y, z) == (2.0, 1.0, -3.0)
    assert yaw == pytest.approx(math.pi / 2)  # east is 90 deg from north
    assert enu_ned(0, 0, 0, math.pi / 2)[3] == pytest.approx(0.0)  # facing north
    assert vel_in_convention(1.0, 2.0, 3.0, "enu", "ned") == (2.0, 1.0, -3.0)
    assert vel_in_convention(1.0, 2.0, 3.0, "ned", "ned") == (1.0, 2.0, 3.0)


@given(poses, conv, conv)
def test_in_convention_round_trip(p: tuple[float, ...], a: str, b: str) -> None:
    q = in_convention(*p, a, b)
    assert pose_close(in_convention(*q, b, a), p)
    assert pose_close(enu_ned(*enu_ned(*p)), p)


@given(st.floats(-1e6, 1e6))
def test_wrap_range(a: float) -> None:
    w = wrap(a)
    assert -math.pi < w <= math.pi
    assert ang_close(w, a, 1e-6)


# -- quaternions ------------------------------------------------------------------------------
def qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


@given(angle, st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(0.01, 100))
def test_yaw_from_quaternion_ignores_roll_pitch_and_scale(yaw: float, roll: float,
                                                          pitch: float, scale: float) -> None:
    assert ang_close(yaw_from_quaternion(*quaternion_from_yaw(yaw)), yaw)
    # ZYX: q = qz(yaw) qy(pitch) qx(roll), |pitch| < pi/2
    qx = (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2))
    qy = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    q = qmul(quaternion_from_yaw(yaw), qmul(qy, qx))
    assert ang_close(yaw_from_quaternion(*(scale * c for c in q)), yaw, 1e-7)


def test_zero_quaternion_raises() -> None:
    with pytest.raises(ValueError):
        yaw_from_quaternion(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        rotate_by_quaternion((0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        yaw_from_quaternion(math.nan, 0.0, 0.0, 1.0)


@given(angle, st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10))
def test_rotate_by_yaw_quaternion(yaw: float, vx: float, vy: float, vz: float) -> None:
    c, s = math.cos(yaw), math.sin(yaw)
    r = rotate_by_quaternion(quaternion_from_yaw(yaw), (vx, vy, vz))
    assert close(r, (c * vx - s * vy, s * vx + c * vy, vz), 1e-9)


def test_rotate_pitched_body_velocity() -> None:
    # pitched nose-down 90 deg: body x points down (ENU -z)
    q = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
    assert close(rotate_by_quaternion(q, (1.0, 0.0, 0.0)), (0.0, 0.0, -1.0), 1e-12)


# -- the map frame ----------------------------------------------------------------------------
def test_identity_and_known_values() -> None:
    f = MapFrame.from_spec(sim.FrameSpec())
    assert f.to_map(1.0, 2.0, 3.0, 0.5) == (1.0, 2.0, 3.0, 0.5)
    assert f.frame_id == "map" and f.convention == "enu"
    g = MapFrame.from_spec(sim.FrameSpec(x=10, y=20, z=1, yaw=math.pi / 2))
    assert close(g.to_map(1.0, 0.0, 2.0, 0.0), (10.0, 21.0, 3.0, math.pi / 2))  # x -> north
    assert close(g.vel_to_map(1.0, 0.0, 0.5), (0.0, 1.0, 0.5), 1e-12)


def test_ned_map_known_values() -> None:
    # field origin 5 m north, 1 m east, ground 2 m below the NED origin; field x points north
    f = MapFrame.from_spec(sim.FrameSpec(x=5, y=1, z=2, yaw=0.0, convention="ned"))
    assert close(f.to_map(1.0, 0.0, 0.0, 0.0), (6.0, 1.0, 2.0, 0.0), 1e-12)
    # field y is 90 deg counter-clockwise from x seen from above: west
    assert close(f.to_map(0.0, 1.0, 0.0, 0.0)[:3], (5.0, 0.0, 2.0), 1e-12)
    # altitude 3 m: 3 m up, z down smaller
    assert close(f.to_map(0.0, 0.0, 3.0, 0.0)[:3], (5.0, 1.0, -1.0), 1e-12)
    # a field yaw of +90 deg (toward field y = west) is heading -90 deg (west) in NED
    assert ang_close(f.to_map(0, 0, 0, math.pi / 2)[3], -math.pi / 2)
    assert f.yaw_rate_to_map(1.0) == -1.0 and f.yaw_rate_to_map(1.0, "enu") == 1.0
    # east of the field origin in ENU
    assert close(f.to_map(1.0, 0.0, 0.0, 0.0, "enu")[:3], (1.0, 6.0, -2.0), 1e-12)


@settings(max_examples=200)
@given(specs, poses, conv)
def test_round_trip(spec: sim.FrameSpec, p: tuple[float, ...], c: str) -> None:
    f = MapFrame.from_spec(spec)
    assert pose_close(f.to_field(*f.to_map(*p)), p)
    assert pose_close(f.to_field(*f.to_map(*p, c), c), p)
    assert pose_close(f.to_map(*f.to_field(*p, c), c), p)
    v = p[:3]
    assert close(f.vel_to_field(*f.vel_to_map(*v, c), c), v)
    assert close(f.vel_to_map(*f.vel_to_field(*v)), v)
    assert f.yaw_rate_to_field(f.yaw_rate_to_map(p[3], c), c) == p[3]


@given(specs)
def test_the_spec_is_the_field_origin(spec: sim.FrameSpec) -> None:
    f = MapFrame.from_spec(spec)
    assert pose_close(f.to_map(0.0, 0.0, 0.0, 0.0), (spec.x, spec.y, spec.z, spec.yaw))


@given(specs, poses, poses)
def test_distances_and_relative_yaw_preserved(spec: sim.FrameSpec, p: tuple[float, ...],
                                              q: tuple[float, ...]) -> None:
    f = MapFrame.from_spec(spec)
    P, Q = f.to_map(*p), f.to_map(*q)
    assert math.dist(P[:3], Q[:3]) == pytest.approx(math.dist(p[:3], q[:3]), rel=1e-9,
                                                    abs=1e-6)
    # yaw differences keep their magnitude (flip sign in NED: clockwise)
    sign = 1 if spec.convention == "enu" else -1
    assert ang_close(P[3] - Q[3], sign * (p[3] - q[3]), 1e-8)
    v = f.vel_to_map(p[0], p[1], p[2])
    assert math.hypot(*v) == pytest.approx(math.hypot(*p[:3]), rel=1e-9, abs=1e-9)


@given(specs, poses)
def test_enu_and_ned_specs_of_one_placement_agree(spec: sim.FrameSpec,
                                                  p: tuple[float, ...]) -> None:
    """A spec and its twin in the other convention are the same placement: each frame puts a
    field pose at the same physical place, in either convention."""
    other = "ned" if spec.convention == "enu" else "enu"
    x, y, z, yaw = in_convention(spec.x, spec.y, spec.z, spec.yaw, spec.convention, other)
    f = MapFrame.from_spec(spec)
    g = MapFrame.from_spec(sim.FrameSpec(x=x, y=y, z=z, yaw=yaw, convention=other))
    for c in ("enu", "ned"):
        assert pose_close(f.to_map(*p, c), g.to_map(*p, c))
        assert close(f.vel_to_map(*p[:3], c), g.vel_to_map(*p[:3], c))
    assert pose_close(g.to_map(*p), in_convention(*f.to_map(*p), spec.convention, other))
    assert pose_close(g.to_map(*p), f.in_convention(*f.to_map(*p), other))


@given(specs, poses, st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), conv)
def test_velocity_is_the_derivative_of_position(spec: sim.FrameSpec, p: tuple[float, ...],
                                                vx: float, vy: float, w: float, c: str) -> None:
    """vel_to_map / yaw_rate_to_map are what moving in the field does in the map."""
    f = MapFrame.from_spec(spec)
    h = 1e-3
    a = f.to_map(*p, c)
    b = f.to_map(p[0] + vx * h, p[1] + vy * h, p[2] + 0.5 * h, p[3] + w * h, c)
    v = f.vel_to_map(vx, vy, 0.5, c)
    for i in range(3):
        assert (b[i] - a[i]) / h == pytest.approx(v[i], abs=1e-4 * (1 + abs(a[i])))
    assert wrap(b[3] - a[3]) / h == pytest.approx(f.yaw_rate_to_map(w, c), abs=1e-6)
