"""The rotorcraft: the quadrotor of chapter 2 [2.9-2.13, 2.16] and the Quanser Qball-X4
[3.16, 3.17], over their shared small-angle machinery (inner loops, governor, RK4)."""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass, replace
from functools import cached_property
from typing import ClassVar

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_continuous_are

from .._vocab import CommandKind, ModelName
from ._base import (
    EPS_SPEED,
    AgentBatch,
    FloatArray,
    G,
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
    vec,
    wrap_angle,
)


@dataclass(frozen=True, eq=False)
class RotorcraftState(AgentBatch):
    """State of ``n`` quadrotors (:class:`Quadrotor` or :class:`QballX4`).

    Attributes
    ----------
    p, v : ndarray, shape (n, 2)
        Planar position (m) and velocity (m/s), earth frame.
    z, vz : ndarray, shape (n,)
        Altitude (m, up) and climb rate (m/s).
    roll, pitch, yaw : ndarray, shape (n,)
        Euler angles ``phi, theta, psi``, rad (yaw not wrapped; see ``heading``).
    roll_rate, pitch_rate, yaw_rate : ndarray, shape (n,)
        Their time derivatives, rad/s.
    z_ref : ndarray, shape (n,)
        Altitude set-point of each agent's altitude hold, m.
    yaw_ref : ndarray, shape (n,)
        Yaw set-point of each agent's yaw hold, rad.
    """

    v: FloatArray = vec("velocity, m/s")
    vz: FloatArray = col("climb rate, m/s")
    roll: FloatArray = col("roll phi, rad")
    pitch: FloatArray = col("pitch theta, rad")
    yaw: FloatArray = col("yaw psi, rad")
    roll_rate: FloatArray = col("roll rate, rad/s")
    pitch_rate: FloatArray = col("pitch rate, rad/s")
    yaw_rate: FloatArray = col("yaw rate, rad/s")
    z_ref: FloatArray = col("altitude set-point, m")
    yaw_ref: FloatArray = col("yaw set-point, rad")



def lqr_double_integrator(b: float, q: tuple[float, float], r: float) -> tuple[float, float]:
    """LQR gains of one double-integrator axis ``x'' = b U`` (Table 1 weights).

    Solves the continuous algebraic Riccati equation for ``A = [[0, 1], [0, 0]]``,
    ``B = [[0], [b]]``, ``Q = diag(q)``, ``R = r`` with
    :func:`scipy.linalg.solve_continuous_are`; the control is
    ``U = -(k_pos e + k_vel e')`` with ``e`` the error from the set-point.

    Parameters
    ----------
    b : float
        Input gain of the axis (e.g. ``1/m`` in 1/kg for thrust, ``1/I_z`` for yaw torque).
    q : tuple of float
        Diagonal of ``Q`` (position, velocity weights), ``>= 0`` with ``q[0] > 0``.
    r : float
        Input weight ``R > 0``.

    Returns
    -------
    (k_pos, k_vel) : tuple of float
        Gains in input units per unit error and per unit error rate.
    """
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [float(b)]])
    Q = np.diag(np.asarray(q, dtype=np.float64))
    R = np.array([[float(r)]])
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    return float(K[0, 0]), float(K[0, 1])


def _check_nonneg(name: str, value: float) -> None:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


def _check_lqr(q: tuple[float, float], r: float) -> None:
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (2,) or not np.all(np.isfinite(qa)) or np.any(qa < 0) or qa[0] <= 0:
        raise ValueError(f"lqr_q must be two finite weights >= 0 with q[0] > 0, got {q!r}")
    check_positive("lqr_r", r)


# internal column layout of the stacked rotorcraft state
_X, _Y, _VX, _VY, _Z, _VZ, _PHI, _THE, _PSI, _P, _Q, _R = range(12)


class _Rotorcraft(VehicleModel[RotorcraftState]):
    """Shared machinery of the two quadrotor models (small-angle decoupled model).

    Translational model, as [2.12] and [3.16] print it (``F~ = m g``, yaw does not enter):
    ``x'' = g theta``, ``y'' = -g phi``, ``z'' = T/m - g`` (plus optional linear drag
    ``-K v / m`` of [2.11]). The planar command ``u (n, 2)`` (m/s^2) becomes the attitude
    set-points of [2.16], ``theta_d = u_x / g`` and ``phi_d = -u_y / g``.

    Inner loops (evaluated continuously inside the step; only ``u`` is held):

    * altitude hold: LQR on ``m z'' = T - m g`` with the Table 1 weights, ``B = 1/m``;
      ``T = m g - k_z (z - z_ref) - k_vz z'``, saturated to ``[0, T_max]``;
    * yaw hold: LQR on the yaw axis, ``B = 1/I_z`` (``1/J3`` for the Qball; input the
      yaw torque),
      ``U = -k_psi wrap(psi - psi_ref) - k_r psi'``;
    * attitude: roll and pitch follow their set-points through a PD loop placed at
      natural frequency ``attitude_wn`` and damping ``attitude_zeta`` (the source does not
      give one; it treats the angles as inputs in its proof of [2.20]). It must be fast
      against the planar loop: with planar stiffness ``kp = k1 M`` and damping ``kd = k2``
      the cascade is stable iff ``kp < (2 zeta wn kd - kd^2)/(4 zeta^2)`` (Routh);
      the default 30 rad/s, 0.7 admits ``kp`` up to about 21 at ``kd = 1`` (continuous
      time; the zero-order hold of ``u`` over ``dt`` and the saturations reduce it).
    * speed limit: the planar command is governed: its component along the velocity is
      capped at ``(v_max - |v|)/tau_g`` with ``tau_g = 0.2 s`` (a first-order speed loop
      near the bound that brakes above it; far below the bound the cap is inactive and
      the crosswise component is never touched), applied after clipping ``|u|`` to
      ``u_max`` (and the result clipped again). As a hard
      guard ``|v|`` is also clipped to ``v_max`` after each substep. Tilt set-points are
      thus bounded by ``u_max/g``; the attitude may overshoot them by the loop's few %.
    * ground: with ``ground=True`` the altitude cannot go below 0.

    Integration: classical RK4 on the 12 states with substeps ``<= max_substep``
    (default 5 ms; the fastest inner pole is about ``attitude_wn``).
    """

    m: float
    lqr_q: tuple[float, float]
    lqr_r: float
    v_max: float
    u_max: float
    drag: float
    attitude_wn: float
    attitude_zeta: float
    altitude_ref: float
    yaw_ref: float
    ground: bool
    max_substep: float

    command: ClassVar[CommandKind] = "acceleration"
    airborne: ClassVar[bool] = True
    state_type = RotorcraftState
    _bounds: ClassVar[tuple[str, ...]] = ("v_max", "u_max")
    _positive: ClassVar[tuple[str, ...]] = ("m", "attitude_wn", "attitude_zeta", "max_substep")

    _GOVERNOR_TAU: ClassVar[float] = 0.2  # s

    @abstractmethod
    def _inertias(self) -> tuple[float, float, float]:
        """Inertias about the roll, pitch and yaw axes, kg m^2."""

    @abstractmethod
    def _actuate(self, T: FloatArray, tau_phi: FloatArray, tau_theta: FloatArray,
                 tau_psi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The thrust (N) and torques (N m) the actuators deliver for the demanded ones."""

    def __post_init__(self) -> None:
        super().__post_init__()  # the positive parameters first: thrust_max needs them
        _check_lqr(self.lqr_q, self.lqr_r)
        _check_nonneg("drag", self.drag)
        if not self.thrust_max > self.m * G:
            raise ValueError(
                f"{type(self).__name__}: the largest thrust {self.thrust_max:.3g} N must exceed "
                f"the weight {self.m * G:.3g} N (the vehicle must be able to hover)")
        _check_nonneg("altitude_ref", self.altitude_ref)
        if not math.isfinite(float(self.yaw_ref)):
            raise ValueError("yaw_ref must be finite")
        if not isinstance(self.ground, bool):
            raise ValueError(f"ground must be a bool, got {self.ground!r}")

    @cached_property
    def altitude_gains(self) -> tuple[float, float]:
        """LQR gains ``(k_z N/m, k_vz N s/m)`` of the altitude hold (Table 1 Q, R)."""
        return lqr_double_integrator(1.0 / self.m, self.lqr_q, self.lqr_r)

    @cached_property
    def yaw_gains(self) -> tuple[float, float]:
        """LQR gains ``(k_psi N m/rad, k_r N m s/rad)`` of the yaw hold (Table 1 Q, R)."""
        return lqr_double_integrator(1.0 / self._inertias()[2], self.lqr_q, self.lqr_r)

    @property
    @abstractmethod
    def thrust_max(self) -> float:
        """Largest total thrust, N."""

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None, v: npt.ArrayLike | None = None,
                      *, z_ref: npt.ArrayLike | None = None,
                      yaw_ref: npt.ArrayLike | None = None) -> RotorcraftState:
        """Level, non-rotating vehicles at ``p (n, 2)`` m.

        Parameters
        ----------
        p : array_like, shape (n, 2)
            Planar positions, m.
        z : float or array_like, shape (n,), optional
            Initial altitudes, m (default: ``z_ref``, i.e. hovering).
        yaw : float or array_like, shape (n,), optional
            Initial yaw, rad (default 0, as in section 2.6).
        v : array_like, shape (n, 2), optional
            Initial planar velocity, m/s (default 0).
        z_ref : float or array_like, shape (n,), optional
            Altitude set-points, m (default: ``z`` if given, else ``altitude_ref``).
            Distinct values keep the UAVs at distinct levels (section 2.6).
        yaw_ref : float or array_like, shape (n,), optional
            Yaw set-points, rad (default: the model's ``yaw_ref``).

        Returns
        -------
        RotorcraftState
        """
        pp = points(p)
        n = len(pp)
        vv = start_velocity(v, pp)
        if z_ref is not None:
            zr = per_agent(z_ref, n, 0.0, "z_ref")
        elif z is not None:
            zr = per_agent(z, n, 0.0, "z")
        else:
            zr = np.full(n, float(self.altitude_ref))
        zz = zr.copy() if z is None else per_agent(z, n, 0.0, "z")
        zeros = np.zeros(n)
        return RotorcraftState(
            p=pp, v=vv, z=zz, vz=zeros, roll=zeros, pitch=zeros,
            yaw=per_agent(yaw, n, 0.0, "yaw"), roll_rate=zeros, pitch_rate=zeros,
            yaw_rate=zeros, z_ref=zr,
            yaw_ref=per_agent(yaw_ref, n, float(self.yaw_ref), "yaw_ref"))

    def _govern(self, v: FloatArray, u: FloatArray) -> FloatArray:
        u = clip_norm(u, self.u_max)
        if not math.isfinite(self.v_max):
            return u
        speed = np.linalg.norm(v, axis=1)
        vh = np.where(speed[:, None] > EPS_SPEED, v / np.maximum(speed, EPS_SPEED)[:, None],
                      0.0)
        along = np.einsum("ij,ij->i", u, vh)
        cap = (self.v_max - speed) / self._GOVERNOR_TAU
        ug = u + (np.minimum(along, cap) - along)[:, None] * vh
        return clip_norm(ug, self.u_max)

    def _rhs(self, x: FloatArray, u: FloatArray, z_ref: FloatArray,
             yaw_ref: FloatArray) -> FloatArray:
        Ix, Iy, Iz = self._inertias()
        kz, kvz = self.altitude_gains
        kpsi, kr = self.yaw_gains
        wn, zeta = self.attitude_wn, self.attitude_zeta
        a = self._govern(x[:, _VX:_VY + 1], u)
        theta_d = a[:, 0] / G  # [2.16]
        phi_d = -a[:, 1] / G
        T = self.m * G - kz * (x[:, _Z] - z_ref) - kvz * x[:, _VZ]
        tau_phi = Ix * (wn * wn * (phi_d - x[:, _PHI]) - 2.0 * zeta * wn * x[:, _P])
        tau_theta = Iy * (wn * wn * (theta_d - x[:, _THE]) - 2.0 * zeta * wn * x[:, _Q])
        tau_psi = -kpsi * wrap_angle(x[:, _PSI] - yaw_ref) - kr * x[:, _R]
        T, tau_phi, tau_theta, tau_psi = self._actuate(T, tau_phi, tau_theta, tau_psi)
        dx = np.empty_like(x)
        dx[:, _X] = x[:, _VX]
        dx[:, _Y] = x[:, _VY]
        dx[:, _VX] = G * x[:, _THE] - self.drag / self.m * x[:, _VX]  # [2.12], [3.16]
        dx[:, _VY] = -G * x[:, _PHI] - self.drag / self.m * x[:, _VY]
        dx[:, _Z] = x[:, _VZ]
        dx[:, _VZ] = T / self.m - G - self.drag / self.m * x[:, _VZ]
        dx[:, _PHI] = x[:, _P]
        dx[:, _THE] = x[:, _Q]
        dx[:, _PSI] = x[:, _R]
        dx[:, _P] = tau_phi / Ix  # [2.13], [3.16]
        dx[:, _Q] = tau_theta / Iy
        dx[:, _R] = tau_psi / Iz
        return dx

    def step(self, state: RotorcraftState, u: npt.ArrayLike, dt: float) -> RotorcraftState:
        """Advance by ``dt`` (s) with the planar acceleration command ``u (n, 2)`` held.

        Parameters
        ----------
        state : RotorcraftState
            Current state.
        u : array_like, shape (n, 2)
            Desired planar acceleration, m/s^2 (the law [2.16] multiplied by ``g``:
            ``u = k1 M (C - p) - k2 p'``); governed and clipped to ``u_max``.
        dt : float
            Time step, s.

        Returns
        -------
        RotorcraftState
        """
        s = self._state(state)
        h = check_dt(dt)
        a = command_array(u, s.n)
        x = np.column_stack([s.p, s.v, s.z, s.vz, s.roll, s.pitch, s.yaw, s.roll_rate,
                             s.pitch_rate, s.yaw_rate])
        zr, yr = s.z_ref, s.yaw_ref
        k, hs = substeps(h, self.max_substep)
        for _ in range(k):
            x = rk4(lambda y: self._rhs(y, a, zr, yr), x, hs)
            if math.isfinite(self.v_max):
                x[:, _VX:_VY + 1] = clip_norm(x[:, _VX:_VY + 1], self.v_max)
            if self.ground:
                low = x[:, _Z] < 0.0
                x[low, _Z] = 0.0
                x[low, _VZ] = np.maximum(x[low, _VZ], 0.0)
        if not np.all(np.isfinite(x)):  # pragma: no cover - defensive
            raise ValueError("rotorcraft integration diverged; reduce max_substep")
        return replace(s, p=x[:, _X:_Y + 1], v=x[:, _VX:_VY + 1], z=x[:, _Z], vz=x[:, _VZ],
                       roll=x[:, _PHI], pitch=x[:, _THE], yaw=x[:, _PSI],
                       roll_rate=x[:, _P], pitch_rate=x[:, _Q], yaw_rate=x[:, _R])

    def planar_acceleration(self, state: RotorcraftState) -> FloatArray:
        """Planar acceleration ``g (theta, -phi)`` ``(n, 2)``, m/s^2 [2.12] (drag excluded)."""
        s = self._state(state)
        return G * np.column_stack([s.pitch, -s.roll])

    def velocity(self, state: RotorcraftState) -> FloatArray:
        """Planar velocity ``(n, 2)``, m/s."""
        return np.array(self._state(state).v)

    def heading(self, state: RotorcraftState) -> FloatArray:
        """Yaw ``psi`` wrapped to ``(-pi, pi]`` ``(n,)``, rad."""
        return wrap_angle(self._state(state).yaw)

    def kinetic_energy(self, state: RotorcraftState) -> FloatArray:
        """Translational plus rotational kinetic energy per agent ``(n,)``, J.

        ``1/2 m (|v|^2 + z'^2) + 1/2 (I_x phi'^2 + I_y theta'^2 + I_z psi'^2)``
        (Euler rates taken as body rates, small-angle model).
        """
        s = self._state(state)
        Ix, Iy, Iz = self._inertias()
        trans = 0.5 * self.m * (np.einsum("ij,ij->i", s.v, s.v) + s.vz**2)
        rot = 0.5 * (Ix * s.roll_rate**2 + Iy * s.pitch_rate**2 + Iz * s.yaw_rate**2)
        return trans + rot


@dataclass(frozen=True)
class Quadrotor(_Rotorcraft):
    """Quadrotor UAV of chapter 2: decoupled small-angle model [2.12, 2.13], law [2.16].

    Parameters
    ----------
    m : float
        Mass, kg (Table 1: 1.4).
    l : float
        Lever arm, m (Table 1: 0.2); ``phi'' = l/I_x U1``, ``theta'' = l/I_y U2`` [2.13].
    I_x, I_y, I_z : float
        Moments of inertia, kg m^2 (Table 1: 0.03 each); ``psi'' = U3/I_z`` [2.13].
    lqr_q : tuple of float
        Diagonal of the LQR state weight of the altitude and yaw holds (Table 1: (1, 0.001)).
    lqr_r : float
        LQR input weight (Table 1: 0.1).
    v_max : float
        Planar speed limit, m/s (default ``inf``), see the governor in the class notes.
    u_max : float
        Norm bound of the planar acceleration command, m/s^2 (default ``g/2``: tilt
        set-points of at most ``u_max/g`` = 0.5 rad).
    drag : float
        Linear drag ``K_1 = K_2 = K_3`` of [2.11], kg/s (default 0: negligible at low speed).
    thrust_to_weight : float
        ``T_max / (m g)`` (default 2).
    diff_thrust_max : float
        Bound on the attitude inputs ``|U1|, |U2|``, N (default 5).
    yaw_torque_max : float
        Bound on ``|U3|``, N m (default 1).
    attitude_wn, attitude_zeta : float
        Natural frequency (rad/s, default 30) and damping (default 0.7) of the roll and
        pitch loops.
    altitude_ref : float
        Default altitude set-point, m (default 1).
    yaw_ref : float
        Default yaw set-point, rad (section 2.6: 20 deg).
    ground : bool
        Keep ``z >= 0`` (default ``True``).
    max_substep : float
        Largest RK4 substep, s (default 0.005).

    Notes
    -----
    See the class notes of the shared rotorcraft machinery (inner loops, governor,
    integration). The LQR gains are :attr:`altitude_gains` and :attr:`yaw_gains`,
    computed in the physical inputs (thrust in N, yaw torque in N m).
    """

    m: float = 1.4
    l: float = 0.2
    I_x: float = 0.03
    I_y: float = 0.03
    I_z: float = 0.03
    lqr_q: tuple[float, float] = (1.0, 0.001)
    lqr_r: float = 0.1
    v_max: float = math.inf
    u_max: float = 0.5 * G
    drag: float = 0.0
    thrust_to_weight: float = 2.0
    diff_thrust_max: float = 5.0
    yaw_torque_max: float = 1.0
    attitude_wn: float = 30.0
    attitude_zeta: float = 0.7
    altitude_ref: float = 1.0
    yaw_ref: float = math.radians(20.0)
    ground: bool = True
    max_substep: float = 0.005

    name: ClassVar[ModelName] = "quadrotor"
    _bounds = (*_Rotorcraft._bounds, "diff_thrust_max", "yaw_torque_max")
    _positive = (*_Rotorcraft._positive, "l", "I_x", "I_y", "I_z")

    @property
    def thrust_max(self) -> float:
        """Largest total thrust, N (``thrust_to_weight * m g``)."""
        return self.thrust_to_weight * self.m * G

    def _inertias(self) -> tuple[float, float, float]:
        return self.I_x, self.I_y, self.I_z

    def _actuate(self, T: FloatArray, tau_phi: FloatArray, tau_theta: FloatArray,
                 tau_psi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        # torques -> [2.13] inputs U1 = tau/l (N), saturated, back to torques
        U1 = np.clip(tau_phi / self.l, -self.diff_thrust_max, self.diff_thrust_max)
        U2 = np.clip(tau_theta / self.l, -self.diff_thrust_max, self.diff_thrust_max)
        U3 = np.clip(tau_psi, -self.yaw_torque_max, self.yaw_torque_max)
        return np.clip(T, 0.0, self.thrust_max), self.l * U1, self.l * U2, U3


@dataclass(frozen=True)
class QballX4(_Rotorcraft):
    """Quanser Qball-X4 lab quadrotor of section 3.5.1 [3.16, 3.17].

    Model [3.16]: ``x'' = theta g``, ``y'' = -phi g``, ``z'' = u_z/m - g``,
    ``J1 theta'' = u_theta``, ``J2 phi'' = u_phi``, ``J3 psi'' = u_psi``. The lift and
    torques demanded by the inner loops are mapped to the four PWM inputs by inverting
    [3.17] (``u_z = K sum u_i``, ``u_theta = K L (u1 - u2)``, ``u_phi = K L (u3 - u4)``,
    ``u_psi = K K_psi (u1 + u2 - u3 - u4)``) and kept in ``[0, pwm_max]`` with thrust
    priority: the collective part ``u_z/(4K)`` is clipped to the range, the torque part
    is scaled down uniformly (keeping the torque direction) until every motor is in the
    range, and [3.17] gives the lift and torques actually applied. This is the model's
    actuator saturation; lift is never given up for attitude, so the altitude hold
    survives aggressive planar commands.

    Parameters
    ----------
    m : float
        Mass, kg.
    J1, J2, J3 : float
        Moments of inertia about the y (pitch), x (roll) and z (yaw) axes, kg m^2.
    K : float
        Thrust gain of [3.17], N per unit PWM.
    L : float
        Motor-to-centre distance, m.
    K_psi : float
        Yaw-torque factor of [3.17], m.
    pwm_max : float
        Upper bound of each PWM input (lower bound 0).
    lqr_q, lqr_r, v_max, u_max, drag, attitude_wn, attitude_zeta, altitude_ref, yaw_ref,
    ground, max_substep :
        As for :class:`Quadrotor`; ``yaw_ref`` defaults to 0 (the source linearises the
        Qball about ``psi = 0``).

    Notes
    -----
    The source gives no numbers for the Qball-X4. The defaults (m 1.4 kg,
    J1 = J2 = 0.03, J3 = 0.04 kg m^2, K = 120 N, L = 0.2 m, K_psi = 4, pwm_max 0.05,
    i.e. a thrust-to-weight ratio of about 1.75) are assumed values of the order of
    the vehicle's published ones; override them for a specific airframe.
    """

    m: float = 1.4
    J1: float = 0.03
    J2: float = 0.03
    J3: float = 0.04
    K: float = 120.0
    L: float = 0.2
    K_psi: float = 4.0
    pwm_max: float = 0.05
    lqr_q: tuple[float, float] = (1.0, 0.001)
    lqr_r: float = 0.1
    v_max: float = math.inf
    u_max: float = 0.5 * G
    drag: float = 0.0
    attitude_wn: float = 30.0
    attitude_zeta: float = 0.7
    altitude_ref: float = 1.0
    yaw_ref: float = 0.0
    ground: bool = True
    max_substep: float = 0.005

    name: ClassVar[ModelName] = "qball"
    _positive = (*_Rotorcraft._positive, "J1", "J2", "J3", "K", "L", "K_psi", "pwm_max")

    @property
    def thrust_max(self) -> float:
        """Largest lift, N: ``4 K pwm_max`` [3.17]."""
        return 4.0 * self.K * self.pwm_max

    def _inertias(self) -> tuple[float, float, float]:
        return self.J2, self.J1, self.J3

    def pwm(self, u_z: FloatArray, u_theta: FloatArray, u_phi: FloatArray,
            u_psi: FloatArray) -> FloatArray:
        """Invert [3.17]: PWM inputs ``(n, 4)`` for lift (N) and torques (N m), unclipped."""
        total = u_z / self.K
        diff = u_psi / (self.K * self.K_psi)
        s12, s34 = 0.5 * (total + diff), 0.5 * (total - diff)
        d12, d34 = u_theta / (self.K * self.L), u_phi / (self.K * self.L)
        return np.stack([0.5 * (s12 + d12), 0.5 * (s12 - d12),
                         0.5 * (s34 + d34), 0.5 * (s34 - d34)], axis=-1)

    def _actuate(self, T: FloatArray, tau_phi: FloatArray, tau_theta: FloatArray,
                 tau_psi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        base = np.clip(T / (4.0 * self.K), 0.0, self.pwm_max)
        diff = self.pwm(np.zeros_like(T), tau_theta, tau_phi, tau_psi)  # torque part
        room_up = (self.pwm_max - base)[:, None]
        room_dn = base[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            lim = np.where(diff > 0, room_up / diff, np.where(diff < 0, -room_dn / diff, np.inf))
        scale = np.clip(np.min(lim, axis=1, initial=1.0), 0.0, 1.0)
        w = np.clip(base[:, None] + scale[:, None] * diff, 0.0, self.pwm_max)
        u_z = self.K * w.sum(axis=-1)  # [3.17]
        u_theta = self.K * self.L * (w[:, 0] - w[:, 1])
        u_phi = self.K * self.L * (w[:, 2] - w[:, 3])
        u_psi = self.K * self.K_psi * (w[:, 0] + w[:, 1] - w[:, 2] - w[:, 3])
        return u_z, u_phi, u_theta, u_psi


