"""The integrator agents: single ``p' = u`` [4.10, 4.11] and double ``p'' = u``
[3.10, 4.4, 6.8], both stepped exactly."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from .._vocab import CommandKind, ModelName
from ._base import (
    EPS_SPEED,
    AgentBatch,
    FloatArray,
    VehicleModel,
    check_dt,
    clip_norm,
    col,
    command_array,
    per_agent,
    points,
    start_velocity,
    vec,
    wrap_angle,
)


@dataclass(frozen=True, eq=False)
class IntegratorState(AgentBatch):
    """State of ``n`` single or double integrators.

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Planar position, m.
    z : ndarray, shape (n,)
        Altitude, m (constant; only carried for display and 3-D bookkeeping).
    v : ndarray, shape (n, 2)
        Planar velocity, m/s (for the single integrator: the velocity applied over the
        last step).
    yaw : ndarray, shape (n,)
        Heading, rad: the direction of the velocity, held when the agent is at rest.
    """

    v: FloatArray = vec("velocity, m/s")
    yaw: FloatArray = col("heading, rad")


def _velocity_heading(v: FloatArray, old: FloatArray) -> FloatArray:
    moving = np.linalg.norm(v, axis=1) > EPS_SPEED
    return np.where(moving, np.arctan2(v[:, 1], v[:, 0]), old)


class _Integrator(VehicleModel[IntegratorState]):
    """Shared by the integrator models: the initial state and the read-outs."""

    m: float

    airborne: ClassVar[bool] = False
    state_type = IntegratorState
    _positive = ("m",)

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> IntegratorState:
        """Agents at ``p (n, 2)`` m, altitude ``z`` (m, default 0), at rest unless ``v``.

        Parameters
        ----------
        p : array_like, shape (n, 2)
            Positions, m.
        z : float or array_like, shape (n,), optional
            Altitudes, m (default 0).
        yaw : float or array_like, shape (n,), optional
            Initial headings, rad (default: direction of ``v``, else 0).
        v : array_like, shape (n, 2), optional
            Initial velocity, m/s (default 0; for the single integrator only reported
            until the first step).

        Returns
        -------
        IntegratorState
        """
        pp = points(p)
        n = len(pp)
        vv = start_velocity(v, pp)
        if yaw is None:
            moving = np.linalg.norm(vv, axis=1) > EPS_SPEED
            yy = np.where(moving, np.arctan2(vv[:, 1], vv[:, 0]), 0.0)
        else:
            yy = per_agent(yaw, n, 0.0, "yaw")
        return IntegratorState(p=pp, v=vv, z=per_agent(z, n, 0.0, "z"), yaw=yy)

    def velocity(self, state: IntegratorState) -> FloatArray:
        """Planar velocity ``(n, 2)``, m/s (a copy)."""
        return np.array(self._state(state).v)

    def heading(self, state: IntegratorState) -> FloatArray:
        """Direction of the velocity ``(n,)``, rad in ``(-pi, pi]``; held while at rest."""
        return wrap_angle(self._state(state).yaw)

    def kinetic_energy(self, state: IntegratorState) -> FloatArray:
        """``1/2 m |v|^2`` per agent ``(n,)``, J."""
        v = self._state(state).v
        return 0.5 * self.m * np.einsum("ij,ij->i", v, v)


@dataclass(frozen=True)
class SingleIntegrator(_Integrator):
    """Kinematic agent ``p' = u`` [4.10, 4.11] (law ``u = k1 (C - p)``).

    Parameters
    ----------
    v_max : float
        Speed limit, m/s (A4.3, [4.2]); the velocity command is clipped to this norm.
        ``inf`` by default. ``u_max`` is the same bound (the command is the velocity).
    m : float
        Mass, kg, used only by ``kinetic_energy`` (default 1).

    Notes
    -----
    ``step`` is exact: ``p(t + dt) = p + sat(u) dt``, with ``sat`` the norm clip.
    """

    v_max: float = math.inf
    m: float = 1.0

    name: ClassVar[ModelName] = "single"
    command: ClassVar[CommandKind] = "velocity"
    _bounds = ("v_max",)

    @property
    def u_max(self) -> float:
        """Norm bound of the velocity command, m/s (= ``v_max``)."""
        return self.v_max

    def step(self, state: IntegratorState, u: npt.ArrayLike, dt: float) -> IntegratorState:
        """Exact step of ``p' = u`` with the velocity ``u (n, 2)`` (m/s) held over ``dt`` (s).

        Parameters
        ----------
        state : IntegratorState
            Current state, ``n`` agents.
        u : array_like, shape (n, 2)
            Velocity command, m/s; clipped to norm ``v_max``.
        dt : float
            Time step, s (``>= 0``).

        Returns
        -------
        IntegratorState
            State at ``t + dt``; its ``v`` is the applied (clipped) velocity.
        """
        s = self._state(state)
        h = check_dt(dt)
        v = clip_norm(command_array(u, s.n), self.v_max)
        return replace(s, p=s.p + v * h, v=v, yaw=_velocity_heading(v, s.yaw))


def _speed_limited_double_integrator(p0: FloatArray, v0: FloatArray, u: FloatArray, dt: float,
                                     v_max: float) -> tuple[FloatArray, FloatArray]:
    """Exact flow of ``p'' = u`` with constant ``u`` and the speed constrained to ``v_max``.

    Inside the disc ``|v| < v_max`` the flow is the free one. Once the speed reaches the
    bound (at ``t*``, the positive root of ``|v0 + u t|^2 = v_max^2``) the velocity
    follows the projected dynamics ``v' = u - (u . v^) v^`` on the circle, whose angle
    ``alpha`` from ``u^`` obeys ``alpha' = -(|u|/v_max) sin(alpha)``, i.e.
    ``tan(alpha/2) = tan(alpha0/2) exp(-k t)`` with ``k = |u|/v_max``; the displacement is
    ``(v_max/k) [ln cosh] `` along ``u^`` and ``(v_max/k) gd`` across it, both in closed form.
    """
    p1 = p0 + v0 * dt + 0.5 * u * dt * dt
    v1 = v0 + u * dt
    if not math.isfinite(v_max) or len(p0) == 0:
        return p1, v1
    uu = np.einsum("ij,ij->i", u, u)
    over = (np.linalg.norm(v1, axis=1) > v_max) & (uu > 0.0)
    if not np.any(over):
        return p1, v1
    P, V, U = p0[over], v0[over], u[over]
    a = uu[over]
    b = np.einsum("ij,ij->i", V, U)
    c = np.minimum(np.einsum("ij,ij->i", V, V) - v_max * v_max, 0.0)
    sq = np.sqrt(np.maximum(b * b - a * c, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_pos = np.where(b + sq > 0, -c / (b + sq), 0.0)
        t_neg = (sq - b) / a
    t_star = np.clip(np.where(b >= 0, t_pos, t_neg), 0.0, dt)
    ts = t_star[:, None]
    Vs = V + U * ts
    Ps = P + V * ts + 0.5 * U * ts * ts
    r = dt - t_star
    un = np.sqrt(a)
    uh = U / un[:, None]
    up = np.stack([-uh[:, 1], uh[:, 0]], axis=1)
    along = np.einsum("ij,ij->i", Vs, uh)
    across = np.einsum("ij,ij->i", Vs, up)
    alpha0 = np.clip(np.abs(np.arctan2(across, along)), 0.0, 0.5 * np.pi)
    sgn = np.where(across < 0, -1.0, 1.0)
    k = un / v_max
    T0 = np.tan(0.5 * alpha0)
    kr = k * r
    T1 = T0 * np.exp(-kr)
    alpha1 = 2.0 * np.arctan(T1)
    # (v_max/k) * [k r + ln(1+T1^2) - ln(1+T0^2)], written without cancellation
    d_along = v_max * r + (v_max / k) * np.log1p(T0 * T0 * np.expm1(-2.0 * kr) / (1 + T0 * T0))
    # (v_max/k) * (alpha0 - alpha1)
    d_across = (v_max / k) * 2.0 * np.arctan(T0 * -np.expm1(-kr) / (1.0 + T0 * T1))
    p_out = p1.copy()
    v_out = v1.copy()
    p_out[over] = Ps + d_along[:, None] * uh + (sgn * d_across)[:, None] * up
    v_out[over] = v_max * (np.cos(alpha1)[:, None] * uh + (sgn * np.sin(alpha1))[:, None] * up)
    return p_out, v_out


@dataclass(frozen=True)
class DoubleIntegrator(_Integrator):
    """Agent ``p'' = u`` [3.10, 4.4, 6.8] (law ``u = k1 M (C - p) - k2 p'``).

    Parameters
    ----------
    v_max : float
        Speed limit, m/s (A4.3, [4.2]), default ``inf``.
    u_max : float
        Norm bound of the acceleration command, m/s^2, default ``inf``.
    m : float
        Mass, kg, used only by ``kinetic_energy`` (default 1).

    Notes
    -----
    ``step`` is the exact discretisation with ``u`` held over ``dt``:
    ``p+ = p + v dt + u dt^2/2``, ``v+ = v + u dt`` while ``|v| < v_max``. The speed limit
    is a state constraint: once ``|v|`` reaches ``v_max`` the velocity slides along the
    bound towards the direction of ``u`` (the component of ``u`` that would raise the
    speed is removed); this constrained flow is also integrated in closed form, so two
    steps of ``dt/2`` equal one of ``dt``. A state given with ``|v| > v_max`` is first
    projected onto the bound.
    """

    v_max: float = math.inf
    u_max: float = math.inf
    m: float = 1.0

    name: ClassVar[ModelName] = "double"
    command: ClassVar[CommandKind] = "acceleration"
    _bounds = ("v_max", "u_max")

    def step(self, state: IntegratorState, u: npt.ArrayLike, dt: float) -> IntegratorState:
        """Exact step of ``p'' = u`` with ``u (n, 2)`` (m/s^2) held over ``dt`` (s).

        Parameters
        ----------
        state : IntegratorState
            Current state, ``n`` agents.
        u : array_like, shape (n, 2)
            Acceleration command, m/s^2; clipped to norm ``u_max``.
        dt : float
            Time step, s (``>= 0``).

        Returns
        -------
        IntegratorState
            State at ``t + dt``; ``|v| <= v_max``.
        """
        s = self._state(state)
        h = check_dt(dt)
        a = clip_norm(command_array(u, s.n), self.u_max)
        v0 = clip_norm(s.v, self.v_max)
        p1, v1 = _speed_limited_double_integrator(s.p, v0, a, h, self.v_max)
        v1 = clip_norm(v1, self.v_max)  # round-off guard only
        return replace(s, p=p1, v=v1, yaw=_velocity_heading(v1, s.yaw))
