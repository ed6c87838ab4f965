"""The unicycle-type UGV [2.14, 2.15] with its position law [2.21, 2.22], and the same
vehicle under the dynamic feedback linearisation [6.10] (``ugv_fbl``)."""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass, replace
from typing import ClassVar, TypeVar

import numpy as np
import numpy.typing as npt

from .._vocab import CommandKind, ModelName
from ._base import (
    EPS_SPEED,
    AgentBatch,
    FloatArray,
    VehicleModel,
    check_dt,
    check_positive,
    clip_norm,
    col,
    command_array,
    per_agent,
    points,
    rk4,
    start_velocity,
    substeps,
    wrap_angle,
)


def _heading_vectors(theta: FloatArray) -> FloatArray:
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


@dataclass(frozen=True, eq=False)
class GroundState(AgentBatch):
    """What the two UGV states share: ``p`` is the mid-axis point of the rear wheels (m),
    ``theta (n,)`` the orientation from the x axis (rad, not wrapped; see ``heading``) and
    ``w (n,)`` the turn rate (rad/s)."""

    theta: FloatArray = col("orientation, rad")
    w: FloatArray = col("turn rate, rad/s")


@dataclass(frozen=True, eq=False)
class UnicycleState(GroundState):
    """State of ``n`` unicycle UGVs [2.14, 2.15].

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Position of the mid-axis point of the rear wheels, m.
    z : ndarray, shape (n,)
        Altitude, m (constant, normally 0).
    theta : ndarray, shape (n,)
        Orientation from the x axis, rad (not wrapped; see ``heading``).
    w : ndarray, shape (n,)
        Turn rate, rad/s.
    v : ndarray, shape (n,)
        Forward speed, m/s (signed).
    """

    v: FloatArray = col("forward speed, m/s")


@dataclass(frozen=True, eq=False)
class FBLUGVState(GroundState):
    """State of ``n`` unicycle UGVs under dynamic feedback linearisation [6.10].

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Position of the mid-axis point of the rear wheels, m.
    z : ndarray, shape (n,)
        Altitude, m (constant, normally 0).
    theta : ndarray, shape (n,)
        Orientation, rad (not wrapped; see ``heading``).
    w : ndarray, shape (n,)
        Turn rate applied at the end of the last step, rad/s (output, for energy/display).
    xi : ndarray, shape (n,)
        Compensator state = forward speed ``v``, m/s (signed) [6.10].
    """

    xi: FloatArray = col("forward speed, m/s")


GS = TypeVar("GS", bound=GroundState)


class _Ground(VehicleModel[GS]):
    """Shared by the UGVs: the initial pose and the read-outs of the kinematics [2.14]."""

    m: float
    j: float

    airborne: ClassVar[bool] = False

    @staticmethod
    def _pose(p: npt.ArrayLike, z: npt.ArrayLike | None, yaw: npt.ArrayLike | None,
              v: npt.ArrayLike | None) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Positions ``(n, 2)``, orientations, forward speeds and altitudes ``(n,)`` of
        :meth:`Unicycle.initial_state`'s arguments."""
        pp = points(p)
        n = len(pp)
        vv = start_velocity(v, pp)
        speed_norm = np.linalg.norm(vv, axis=1)
        if yaw is None:
            th = np.where(speed_norm > EPS_SPEED, np.arctan2(vv[:, 1], vv[:, 0]), 0.0)
        else:
            th = per_agent(yaw, n, 0.0, "yaw")
        hv = _heading_vectors(th)
        fwd = np.einsum("ij,ij->i", vv, hv)
        lateral = vv[:, 1] * hv[:, 0] - vv[:, 0] * hv[:, 1]
        if np.any(np.abs(lateral) > 1e-9 * (1.0 + speed_norm)):
            raise ValueError(
                "a UGV's initial velocity must point along its heading (nonholonomic)")
        return pp, th, fwd, per_agent(z, n, 0.0, "z")

    @abstractmethod
    def _speed(self, state: GS) -> FloatArray:
        """Signed forward speed ``(n,)``, m/s."""

    def velocity(self, state: GS) -> FloatArray:
        """Planar velocity ``v (cos theta, sin theta)`` ``(n, 2)``, m/s."""
        s = self._state(state)
        return self._speed(s)[:, None] * _heading_vectors(s.theta)

    def heading(self, state: GS) -> FloatArray:
        """Orientation ``theta`` wrapped to ``(-pi, pi]`` ``(n,)``, rad."""
        return wrap_angle(self._state(state).theta)

    def kinetic_energy(self, state: GS) -> FloatArray:
        """``1/2 m v^2 + 1/2 j w^2`` per agent ``(n,)``, J [2.15]."""
        s = self._state(state)
        return 0.5 * self.m * self._speed(s)**2 + 0.5 * self.j * s.w**2


def unicycle_law(p: npt.ArrayLike, theta: npt.ArrayLike, C: npt.ArrayLike,
                 k_v: float | npt.ArrayLike = 3.0,
                 k_w: float | npt.ArrayLike = 6.0) -> tuple[FloatArray, FloatArray]:
    """Position law of the unicycle UGV towards a target ``C`` [2.21, 2.22].

    ``[e_x, e_y] = R(theta) (p - C)`` with ``R = [[cos, sin], [-sin, cos]]`` [2.22]
    (the error in the vehicle frame), ``v = -k_v e_x`` and ``w = k_w atan(e_y / e_x)``
    [2.21]. The law drives forwards when the target is ahead (``e_x < 0``) and backwards
    when it is behind; in both cases ``w`` turns the driving axis towards the target.

    Parameters
    ----------
    p : array_like, shape (n, 2)
        Vehicle positions, m.
    theta : array_like, shape (n,)
        Orientations, rad.
    C : array_like, shape (n, 2)
        Targets (Voronoi centroids), m.
    k_v : float or array_like, shape (n,)
        Speed gain, 1/s (Table 1: 3).
    k_w : float or array_like, shape (n,)
        Turn gain, 1/s (Table 1: 6).

    Returns
    -------
    v : ndarray, shape (n,)
        Forward speed command, m/s.
    w : ndarray, shape (n,)
        Turn-rate command, rad/s, ``|w| <= k_w pi/2``.

    Notes
    -----
    ``atan(e_y/e_x)`` is evaluated as ``atan2(e_y, e_x)`` folded into ``[-pi/2, pi/2]``,
    which equals it for ``e_x != 0`` and takes the limit from ``e_x -> 0+`` at ``e_x = 0``
    (``w = k_w sign(e_y) pi/2``; ``w = 0`` at the target), so no NaN arises.
    Along [2.14] ``d/dt |p - C|^2 = 2 v e_x = -2 k_v e_x^2 <= 0``: the distance never
    grows. [2.24] prints ``-k_v^2 M ||p - C||^2``; the exact derivative has ``e_x^2``
    (only the heading component), so convergence also needs the bearing to settle:
    near the target the bearing error ``a`` obeys ``a' ~ (k_v - k_w) a``, which requires
    ``k_w > k_v`` (Table 1: 6 > 3).
    """
    pp = np.asarray(p, dtype=np.float64)
    th = np.asarray(theta, dtype=np.float64)
    cc = np.asarray(C, dtype=np.float64)
    d = pp - cc
    c, s = np.cos(th), np.sin(th)
    e_x = c * d[..., 0] + s * d[..., 1]
    e_y = -s * d[..., 0] + c * d[..., 1]
    v = -np.asarray(k_v, dtype=np.float64) * e_x
    a = np.arctan2(e_y, e_x)
    a = np.where(a > 0.5 * np.pi, a - np.pi, np.where(a < -0.5 * np.pi, a + np.pi, a))
    w = np.asarray(k_w, dtype=np.float64) * a
    return np.array(v, dtype=np.float64), np.array(w, dtype=np.float64)


def _arc_step(p: FloatArray, theta: FloatArray, v: FloatArray, w: FloatArray,
              dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact flow of [2.14] with constant ``v, w``: an arc (a segment when ``w = 0``)."""
    half = 0.5 * w * dt
    chord = v * dt * np.sinc(half / np.pi)  # sin(half)/half, = 1 at half = 0
    mid = theta + half
    p1 = p + chord[:, None] * _heading_vectors(mid)
    return p1, theta + w * dt


@dataclass(frozen=True)
class Unicycle(_Ground[UnicycleState]):
    """Unicycle-type UGV [2.14], optionally with its dynamics [2.15].

    The command is ``u (n, 2)`` with columns ``(v, w)``: forward speed (m/s) and turn rate
    (rad/s), normally from :func:`unicycle_law` [2.21].

    Parameters
    ----------
    v_max : float
        Forward-speed bound ``|v| <= v_max``, m/s (default ``inf``).
    w_max : float
        Turn-rate bound ``|w| <= w_max``, rad/s (default ``inf``); also ``u_max``.
    dynamics : bool
        ``False`` (default): kinematic model, ``(v, w)`` applied directly [2.14].
        ``True``: the commands are set-points of inner speed loops acting through [2.15],
        ``m v' = F``, ``j w' = T`` with ``F = m (v_d - v)/tau_v`` and
        ``T = j (w_d - w)/tau_w``, saturated at ``force_max`` and ``torque_max``.
    m : float
        Mass, kg (Table 1 lists 1.4 kg; we take it for the UGV too).
    j : float
        Moment of inertia, kg m^2 (Table 1: 1e-4).
    tau_v, tau_w : float
        Time constants of the inner speed loops, s (defaults 0.1 and 0.05; not in the
        source).
    force_max, torque_max : float
        Saturation of ``F`` (N) and ``T`` (N m), default ``inf``.
    max_substep : float
        Largest RK4 substep when ``dynamics`` is on, s.

    Notes
    -----
    Kinematic ``step`` is exact for ``(v, w)`` held over ``dt`` (a circular arc). With
    dynamics the state ``(p, theta, v, w)`` is integrated by classical RK4 with substeps
    ``<= max_substep`` (the loops are first-order lags, ``max_substep << tau``).
    """

    v_max: float = math.inf
    w_max: float = math.inf
    dynamics: bool = False
    m: float = 1.4
    j: float = 1e-4
    tau_v: float = 0.1
    tau_w: float = 0.05
    force_max: float = math.inf
    torque_max: float = math.inf
    max_substep: float = 0.005

    name: ClassVar[ModelName] = "unicycle"
    command: ClassVar[CommandKind] = "unicycle"
    state_type = UnicycleState
    _bounds = ("v_max", "w_max", "force_max", "torque_max")
    _positive = ("m", "j", "tau_v", "tau_w", "max_substep")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.dynamics, bool):
            raise ValueError(f"dynamics must be a bool, got {self.dynamics!r}")

    @property
    def u_max(self) -> float:
        """Turn-rate bound, rad/s (the speed command is bounded by ``v_max``)."""
        return self.w_max

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> UnicycleState:
        """UGVs at ``p (n, 2)`` m with orientation ``yaw`` (rad, default 0, [2.6]).

        Parameters
        ----------
        p : array_like, shape (n, 2)
            Positions, m.
        z : float or array_like, shape (n,), optional
            Altitude, m (default 0).
        yaw : float or array_like, shape (n,), optional
            Orientations ``theta``, rad (default: direction of ``v``, else 0).
        v : array_like, shape (n, 2), optional
            Planar velocity, m/s; must be along the heading (nonholonomic), its signed
            projection becomes the forward speed.

        Returns
        -------
        UnicycleState
        """
        pp, th, speed, zz = self._pose(p, z, yaw, v)
        return UnicycleState(p=pp, theta=th, v=speed, w=np.zeros(len(pp)), z=zz)

    def step(self, state: UnicycleState, u: npt.ArrayLike, dt: float) -> UnicycleState:
        """Advance by ``dt`` (s) with ``u = (v, w)`` ``(n, 2)`` (m/s, rad/s) held.

        Parameters
        ----------
        state : UnicycleState
            Current state.
        u : array_like, shape (n, 2)
            Columns: forward speed (m/s) and turn rate (rad/s) commands, clipped to
            ``v_max`` and ``w_max`` component-wise.
        dt : float
            Time step, s.

        Returns
        -------
        UnicycleState
        """
        s = self._state(state)
        h = check_dt(dt)
        cmd = command_array(u, s.n)
        vd = np.clip(cmd[:, 0], -self.v_max, self.v_max)
        wd = np.clip(cmd[:, 1], -self.w_max, self.w_max)
        if not self.dynamics:
            p1, th1 = _arc_step(s.p, s.theta, vd, wd, h)
            return replace(s, p=p1, theta=th1, v=vd, w=wd)

        def rhs(x: FloatArray) -> FloatArray:
            th, v, w = x[:, 2], x[:, 3], x[:, 4]
            F = np.clip(self.m * (vd - v) / self.tau_v, -self.force_max, self.force_max)
            T = np.clip(self.j * (wd - w) / self.tau_w, -self.torque_max, self.torque_max)
            return np.stack([v * np.cos(th), v * np.sin(th), w, F / self.m, T / self.j], axis=1)

        x = np.column_stack([s.p, s.theta, s.v, s.w])
        k, hs = substeps(h, self.max_substep)
        for _ in range(k):
            x = rk4(rhs, x, hs)
            x[:, 3] = np.clip(x[:, 3], -self.v_max, self.v_max)
            x[:, 4] = np.clip(x[:, 4], -self.w_max, self.w_max)
        return replace(s, p=x[:, :2], theta=x[:, 2], v=x[:, 3], w=x[:, 4])

    def _speed(self, state: UnicycleState) -> FloatArray:
        return state.v


# ---------------------------------------------------------------------------------------
# UGV under dynamic feedback linearisation [6.10]
# ---------------------------------------------------------------------------------------
def fbl_ugv(theta: npt.ArrayLike, xi: npt.ArrayLike, u: npt.ArrayLike,
            turn_time: float = 0.1) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Dynamic feedback-linearising compensator of the unicycle [6.10], sign corrected.

    With ``p' = xi (cos th, sin th)`` ([2.14], ``v = xi``),
    ``p'' = xi' (cos th, sin th) + xi w (-sin th, cos th)``; choosing

    ``xi' = u_x cos th + u_y sin th``  and  ``w = (u_y cos th - u_x sin th) / xi``

    gives ``p'' = u``. [6.10] prints ``w = (u_x cos th - u_y sin th)/xi``, which does not
    linearise the model (docs/model.md A6); we use the derived form.

    Parameters
    ----------
    theta : array_like, shape (n,)
        Orientations, rad.
    xi : array_like, shape (n,)
        Compensator state (forward speed), m/s.
    u : array_like, shape (n, 2)
        Desired planar acceleration, m/s^2.
    turn_time : float
        Regularisation of the singularity at ``xi = 0``, s: the division uses
        ``xi_eff = sign(xi) max(|xi|, turn_time |u|)`` (``sign(0) = +1``). Hence
        ``|w| <= 1/turn_time`` always, a vehicle at rest turns towards ``u`` in place at a
        rate ``sin(angle)/turn_time`` whatever ``|u|`` (so convergence does not stall as
        the error shrinks), and ``p'' = u`` holds exactly while ``|xi| >= turn_time |u|``.

    Returns
    -------
    v : ndarray, shape (n,)
        Forward-speed input ``v = xi``, m/s.
    w : ndarray, shape (n,)
        Turn-rate input, rad/s.
    xi_dot : ndarray, shape (n,)
        Compensator derivative ``xi'``, m/s^2.
    """
    check_positive("turn_time", turn_time)
    th = np.asarray(theta, dtype=np.float64)
    x = np.asarray(xi, dtype=np.float64)
    uu = np.asarray(u, dtype=np.float64)
    c, s = np.cos(th), np.sin(th)
    xi_dot = uu[..., 0] * c + uu[..., 1] * s
    lateral = uu[..., 1] * c - uu[..., 0] * s
    floor = np.maximum(turn_time * np.hypot(uu[..., 0], uu[..., 1]), 1e-300)
    xi_eff = np.where(x < 0, -1.0, 1.0) * np.maximum(np.abs(x), floor)
    return np.array(x, dtype=np.float64), lateral / xi_eff, xi_dot


@dataclass(frozen=True)
class FBLUGV(_Ground[FBLUGVState]):
    """Unicycle UGV [2.14] driven through the dynamic compensator [6.10] (``ugv_fbl``).

    The command is a planar acceleration ``u (n, 2)`` (m/s^2), e.g. the law
    ``u = k1 M (C - p) - k2 p'`` of section 6.6; the compensator (:func:`fbl_ugv`)
    turns it into ``(v, w)`` so that ``p'' = u`` (a double integrator) while the
    vehicle's speed ``|xi| >= turn_time |u|`` and no limit is active.

    Parameters
    ----------
    v_max : float
        Speed bound ``|xi| <= v_max``, m/s (default ``inf``): ``xi'`` is zeroed when it
        would push ``|xi|`` past the bound.
    u_max : float
        Norm bound of the acceleration command, m/s^2 (default ``inf``).
    w_max : float
        Turn-rate bound, rad/s (default ``inf``; the compensator itself keeps
        ``|w| <= 1/turn_time``).
    turn_time : float
        Regularisation of [6.10] at ``xi = 0``, s (default 0.1), see :func:`fbl_ugv`.
    m : float
        Mass, kg (for ``kinetic_energy``; Table 1: 1.4).
    j : float
        Moment of inertia, kg m^2 (for ``kinetic_energy``; Table 1: 1e-4).
    max_substep : float
        Largest RK4 substep, s (default 0.005).

    Notes
    -----
    The closed loop ``(p, theta, xi)`` is integrated with classical RK4 over substeps
    ``<= max_substep``, the compensator being evaluated continuously inside the step
    (only ``u`` is held).
    """

    v_max: float = math.inf
    u_max: float = math.inf
    w_max: float = math.inf
    turn_time: float = 0.1
    m: float = 1.4
    j: float = 1e-4
    max_substep: float = 0.005

    name: ClassVar[ModelName] = "ugv_fbl"
    command: ClassVar[CommandKind] = "acceleration"
    state_type = FBLUGVState
    _bounds = ("v_max", "u_max", "w_max")
    _positive = ("turn_time", "m", "j", "max_substep")

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> FBLUGVState:
        """UGVs at ``p (n, 2)`` m, orientation ``yaw`` (rad), speed from ``v`` (m/s).

        See :meth:`Unicycle.initial_state`; ``xi`` starts at the forward speed.
        """
        pp, th, speed, zz = self._pose(p, z, yaw, v)
        xi = np.clip(speed, -self.v_max, self.v_max)
        return FBLUGVState(p=pp, theta=th, xi=xi, w=np.zeros(len(pp)), z=zz)

    def _turn(self, theta: FloatArray, xi: FloatArray, u: FloatArray
              ) -> tuple[FloatArray, FloatArray]:
        _, w, xi_dot = fbl_ugv(theta, xi, u, self.turn_time)
        w = np.clip(w, -self.w_max, self.w_max)
        if math.isfinite(self.v_max):
            blocked = (np.abs(xi) >= self.v_max) & (xi * xi_dot > 0)
            xi_dot = np.where(blocked, 0.0, xi_dot)
        return w, xi_dot

    def step(self, state: FBLUGVState, u: npt.ArrayLike, dt: float) -> FBLUGVState:
        """Advance by ``dt`` (s) with the acceleration command ``u (n, 2)`` (m/s^2) held.

        Parameters
        ----------
        state : FBLUGVState
            Current state.
        u : array_like, shape (n, 2)
            Planar acceleration command, m/s^2, clipped to norm ``u_max``.
        dt : float
            Time step, s.

        Returns
        -------
        FBLUGVState
        """
        s = self._state(state)
        h = check_dt(dt)
        a = clip_norm(command_array(u, s.n), self.u_max)

        def rhs(x: FloatArray) -> FloatArray:
            th, xi = x[:, 2], x[:, 3]
            w, xi_dot = self._turn(th, xi, a)
            return np.stack([xi * np.cos(th), xi * np.sin(th), w, xi_dot], axis=1)

        x = np.column_stack([s.p, s.theta, np.clip(s.xi, -self.v_max, self.v_max)])
        k, hs = substeps(h, self.max_substep)
        for _ in range(k):
            x = rk4(rhs, x, hs)
            x[:, 3] = np.clip(x[:, 3], -self.v_max, self.v_max)
        w_end, _ = self._turn(x[:, 2], x[:, 3], a)
        return replace(s, p=x[:, :2], theta=x[:, 2], xi=x[:, 3], w=w_end if k else s.w)

    def _speed(self, state: FBLUGVState) -> FloatArray:
        return state.xi
