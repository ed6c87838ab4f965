"""Vehicle models and low-level control laws, vectorised over the agents of one model.

Every model is a frozen dataclass of its parameters and works on a frozen *state*
dataclass that holds a batch of ``n`` agents of that model in named arrays (rows are
agents). All models share the small interface :class:`VehicleModel`:

==============  ==============  =========================================================
``name``        ``command``     dynamics (source equations)
==============  ==============  =========================================================
``single``      velocity        ``p' = u`` [4.10]
``double``      acceleration    ``p'' = u`` [3.10, 6.8]
``unicycle``    unicycle        ``p' = v (cos th, sin th)``, ``th' = w`` [2.14];
                                optional ``m v' = F``, ``j w' = T`` [2.15]
``quadrotor``   acceleration    small-angle decoupled quadrotor [2.12, 2.13], planar
                                command turned into pitch/roll set-points as in [2.16]
``qball``       acceleration    Quanser Qball-X4 [3.16] with its PWM mixer [3.17]
``ugv_fbl``     acceleration    unicycle [2.14] under the dynamic feedback
                                linearisation [6.10] (sign corrected, docs/model.md A6)
==============  ==============  =========================================================

The coverage laws of the engine produce the planar command (``u (n, 2)``): a velocity in
m/s for ``single``, an acceleration in m/s^2 for the ``acceleration`` models and the pair
``(v, w)`` (m/s, rad/s) from :func:`unicycle_law` [2.21, 2.22] for ``unicycle``.
``step(state, u, dt)`` holds ``u`` constant over ``dt`` (zero-order hold) and integrates
the model, its own inner loops included, and returns a new state; inputs are never
modified and nothing is random.

Planar speed limits ``v_max`` and command saturations ``u_max`` are documented per model;
the source gives no figures, so they default to ``inf`` except for the rotorcraft, whose
tilt set-points are kept within the small-angle model (``u_max = g/2``). No model ever
returns NaN: non-finite commands, states or parameters raise ``ValueError``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any, ClassVar, Protocol, TypeVar, runtime_checkable

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_continuous_are

from ._vocab import CommandKind, ModelName

__all__ = [
    "G",
    "CommandKind",
    "VehicleModel",
    "AgentBatch",
    "IntegratorState",
    "UnicycleState",
    "RotorcraftState",
    "FBLUGVState",
    "SingleIntegrator",
    "DoubleIntegrator",
    "Unicycle",
    "Quadrotor",
    "QballX4",
    "FBLUGV",
    "MODEL_TYPES",
    "make_model",
    "with_agents",
    "concat_states",
    "unicycle_law",
    "fbl_ugv",
    "lqr_double_integrator",
    "clip_norm",
    "wrap_angle",
]

G: float = 9.81
"""Gravitational acceleration, m/s^2."""

FloatArray = npt.NDArray[np.float64]
Index = int | slice | Sequence[int] | npt.NDArray[np.integer[Any]] | npt.NDArray[np.bool_]

_EPS_SPEED = 1e-12  # m/s: below this the direction of a velocity is undefined


# ---------------------------------------------------------------------------------------
# small numerical helpers
# ---------------------------------------------------------------------------------------
def wrap_angle(a: npt.ArrayLike) -> FloatArray:
    """Wrap angles to ``(-pi, pi]``.

    Parameters
    ----------
    a : array_like, any shape
        Angles, rad.

    Returns
    -------
    ndarray, same shape
        Equivalent angles in ``(-pi, pi]``, rad.
    """
    x = np.asarray(a, dtype=np.float64)
    w = np.mod(x + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def clip_norm(x: npt.ArrayLike, limit: float | npt.ArrayLike) -> FloatArray:
    """Scale the rows of ``x`` so that their Euclidean norm does not exceed ``limit``.

    Parameters
    ----------
    x : array_like, shape (n, 2)
        Planar vectors (any unit).
    limit : float or array_like, shape (n,)
        Norm bound, same unit, ``>= 0``; ``inf`` leaves ``x`` unchanged.

    Returns
    -------
    ndarray, shape (n, 2)
        A new array; rows with norm above the bound keep their direction.
    """
    v = np.array(x, dtype=np.float64)
    lim = np.broadcast_to(np.asarray(limit, dtype=np.float64), v.shape[:-1])
    nrm = np.linalg.norm(v, axis=-1)
    over = nrm > lim
    if np.any(over):
        scale = np.ones_like(nrm)
        scale[over] = lim[over] / nrm[over]
        v *= scale[..., None]
    return v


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


def _check_positive(name: str, value: float, *, allow_inf: bool = False) -> None:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if math.isnan(x) or x <= 0.0 or (math.isinf(x) and not allow_inf):
        kind = "positive (inf allowed)" if allow_inf else "positive and finite"
        raise ValueError(f"{name} must be {kind}, got {value!r}")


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
    _check_positive("lqr_r", r)


def _check_dt(dt: float) -> float:
    try:
        h = float(dt)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"dt must be a number, got {dt!r}") from exc
    if not math.isfinite(h) or h < 0.0:
        raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    return h


def _command(u: npt.ArrayLike, n: int) -> FloatArray:
    """Validate a planar command ``(n, 2)`` and return a float copy."""
    a = np.array(u, dtype=np.float64)
    if a.shape != (n, 2):
        raise ValueError(f"command must have shape ({n}, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(a), axis=1))[0])
        raise ValueError(f"command for agent {bad} is not finite: {a[bad].tolist()}")
    return a


def _points(p: npt.ArrayLike, what: str = "p") -> FloatArray:
    a = np.array(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{what} must have shape (n, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinity")
    return a


def _per_agent(x: npt.ArrayLike | None, n: int, default: float, what: str) -> FloatArray:
    if x is None:
        return np.full(n, float(default))
    a = np.asarray(x, dtype=np.float64)
    try:
        out = np.array(np.broadcast_to(a, (n,)), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{what} must be a scalar or have shape ({n},), got {a.shape}") from exc
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{what} contains NaN or infinity")
    return out


def _heading_vectors(theta: FloatArray) -> FloatArray:
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def _rk4(f: Callable[[FloatArray], FloatArray], x: FloatArray, h: float) -> FloatArray:
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _substeps(dt: float, max_substep: float) -> tuple[int, float]:
    if dt == 0.0:
        return 0, 0.0
    k = max(1, math.ceil(dt / max_substep - 1e-9))
    return k, dt / k


# ---------------------------------------------------------------------------------------
# state batches
# ---------------------------------------------------------------------------------------
def _vec(doc: str) -> Any:
    """A per-agent planar field ``(n, 2)``."""
    return field(metadata={"trailing": (2,), "doc": doc})


def _col(doc: str) -> Any:
    """A per-agent scalar field ``(n,)``."""
    return field(metadata={"trailing": (), "doc": doc})


@dataclass(frozen=True, eq=False)
class AgentBatch:
    """Base of the state dataclasses: every field is an array whose rows are agents.

    On construction every field is copied to a read-only ``float64`` array, shapes are
    checked against each other (``(n, 2)`` or ``(n,)``) and non-finite values are rejected,
    so a state can be shared freely and is never changed in place.
    """

    def __post_init__(self) -> None:
        n: int | None = None
        for f in fields(self):
            trailing = f.metadata["trailing"]
            arr = np.array(getattr(self, f.name), dtype=np.float64)
            if arr.ndim != 1 + len(trailing) or arr.shape[1:] != trailing:
                want = "(n, 2)" if trailing else "(n,)"
                raise ValueError(
                    f"{type(self).__name__}.{f.name} must have shape {want}, got {arr.shape}")
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ValueError(
                    f"{type(self).__name__}.{f.name} has {arr.shape[0]} rows, expected {n}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{type(self).__name__}.{f.name} contains NaN or infinity")
            arr.flags.writeable = False
            object.__setattr__(self, f.name, arr)

    @property
    def n(self) -> int:
        """Number of agents in the batch."""
        return int(getattr(self, fields(self)[0].name).shape[0])

    def __len__(self) -> int:
        return self.n


@dataclass(frozen=True, eq=False)
class IntegratorState(AgentBatch):
    """State of ``n`` single or double integrators.

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Planar position, m.
    v : ndarray, shape (n, 2)
        Planar velocity, m/s (for the single integrator: the velocity applied over the
        last step).
    z : ndarray, shape (n,)
        Altitude, m (constant; only carried for display and 3-D bookkeeping).
    yaw : ndarray, shape (n,)
        Heading, rad: the direction of the velocity, held when the agent is at rest.
    """

    p: FloatArray = _vec("position, m")
    v: FloatArray = _vec("velocity, m/s")
    z: FloatArray = _col("altitude, m")
    yaw: FloatArray = _col("heading, rad")


@dataclass(frozen=True, eq=False)
class UnicycleState(AgentBatch):
    """State of ``n`` unicycle UGVs [2.14, 2.15].

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Position of the mid-axis point of the rear wheels, m.
    theta : ndarray, shape (n,)
        Orientation from the x axis, rad (not wrapped; see ``heading``).
    v : ndarray, shape (n,)
        Forward speed, m/s (signed).
    w : ndarray, shape (n,)
        Turn rate, rad/s.
    z : ndarray, shape (n,)
        Altitude, m (constant, normally 0).
    """

    p: FloatArray = _vec("position, m")
    theta: FloatArray = _col("orientation, rad")
    v: FloatArray = _col("forward speed, m/s")
    w: FloatArray = _col("turn rate, rad/s")
    z: FloatArray = _col("altitude, m")


@dataclass(frozen=True, eq=False)
class FBLUGVState(AgentBatch):
    """State of ``n`` unicycle UGVs under dynamic feedback linearisation [6.10].

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Position of the mid-axis point of the rear wheels, m.
    theta : ndarray, shape (n,)
        Orientation, rad (not wrapped; see ``heading``).
    xi : ndarray, shape (n,)
        Compensator state = forward speed ``v``, m/s (signed) [6.10].
    w : ndarray, shape (n,)
        Turn rate applied at the end of the last step, rad/s (output, for energy/display).
    z : ndarray, shape (n,)
        Altitude, m (constant, normally 0).
    """

    p: FloatArray = _vec("position, m")
    theta: FloatArray = _col("orientation, rad")
    xi: FloatArray = _col("forward speed, m/s")
    w: FloatArray = _col("turn rate, rad/s")
    z: FloatArray = _col("altitude, m")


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

    p: FloatArray = _vec("position, m")
    v: FloatArray = _vec("velocity, m/s")
    z: FloatArray = _col("altitude, m")
    vz: FloatArray = _col("climb rate, m/s")
    roll: FloatArray = _col("roll phi, rad")
    pitch: FloatArray = _col("pitch theta, rad")
    yaw: FloatArray = _col("yaw psi, rad")
    roll_rate: FloatArray = _col("roll rate, rad/s")
    pitch_rate: FloatArray = _col("pitch rate, rad/s")
    yaw_rate: FloatArray = _col("yaw rate, rad/s")
    z_ref: FloatArray = _col("altitude set-point, m")
    yaw_ref: FloatArray = _col("yaw set-point, rad")


S = TypeVar("S", bound=AgentBatch)


def with_agents(state: S, index: Index) -> S:
    """Select agents (rows) of a state: remove agents, reorder or duplicate them.

    Parameters
    ----------
    state : AgentBatch
        Any model's state with ``n`` agents.
    index : int, slice, sequence of int, int array or bool mask of shape (n,)
        Rows to keep, in the order given (an int keeps one agent as a batch of 1).

    Returns
    -------
    AgentBatch
        A new state of the same type with the selected rows.
    """
    idx: Any
    if isinstance(index, slice):
        idx = index
    else:
        idx = np.asarray(index)
        if idx.dtype == np.bool_:
            if idx.shape != (state.n,):
                raise ValueError(f"boolean index must have shape ({state.n},), got {idx.shape}")
        elif np.issubdtype(idx.dtype, np.integer):
            idx = np.atleast_1d(idx)
            if idx.ndim != 1:
                raise ValueError("integer index must be one-dimensional")
        elif idx.size == 0:
            idx = idx.astype(np.intp).reshape(0)
        else:
            raise ValueError(f"index must be integers or a boolean mask, got {idx.dtype}")
    return replace(state, **{f.name: getattr(state, f.name)[idx] for f in fields(state)})


def concat_states(*states: S) -> S:
    """Concatenate states of the same type (agents of the same model) along the rows.

    Parameters
    ----------
    *states : AgentBatch
        One or more states of one type with ``n_1, n_2, ...`` agents.

    Returns
    -------
    AgentBatch
        A new state with ``sum n_k`` agents, in the order given.
    """
    if not states:
        raise ValueError("concat_states needs at least one state")
    kind = type(states[0])
    for s in states[1:]:
        if type(s) is not kind:
            raise ValueError(
                f"cannot concatenate {kind.__name__} with {type(s).__name__}")
    return replace(states[0], **{
        f.name: np.concatenate([getattr(s, f.name) for s in states], axis=0)
        for f in fields(states[0])
    })


# ---------------------------------------------------------------------------------------
# the common interface
# ---------------------------------------------------------------------------------------
@runtime_checkable
class VehicleModel(Protocol[S]):
    """What every vehicle model offers (structural interface).

    ``name`` identifies the model; ``command`` says which planar command the coverage
    law has to produce for it (``"velocity"``: ``u (n, 2)`` in m/s; ``"acceleration"``:
    ``u (n, 2)`` in m/s^2; ``"unicycle"``: columns ``(v, w)`` in m/s and rad/s).
    ``v_max`` is the planar speed bound (m/s) and ``u_max`` the bound on the norm of the
    command in the command's unit (for the unicycle: the turn-rate bound, rad/s).
    """

    @property
    def name(self) -> ModelName: ...

    @property
    def command(self) -> CommandKind: ...

    @property
    def v_max(self) -> float: ...

    @property
    def u_max(self) -> float: ...

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> S: ...

    def step(self, state: S, u: npt.ArrayLike, dt: float) -> S: ...

    def position(self, state: S) -> FloatArray: ...

    def velocity(self, state: S) -> FloatArray: ...

    def altitude(self, state: S) -> FloatArray: ...

    def heading(self, state: S) -> FloatArray: ...

    def kinetic_energy(self, state: S) -> FloatArray: ...


def _expect(state: object, kind: type[S]) -> S:
    if not isinstance(state, kind):
        raise TypeError(f"expected a {kind.__name__}, got {type(state).__name__}")
    return state


# ---------------------------------------------------------------------------------------
# integrators
# ---------------------------------------------------------------------------------------
def _integrator_initial(p: npt.ArrayLike, z: npt.ArrayLike | None, yaw: npt.ArrayLike | None,
                        v: npt.ArrayLike | None) -> IntegratorState:
    pp = _points(p)
    n = len(pp)
    vv = np.zeros((n, 2)) if v is None else _points(v, "v")
    if vv.shape != pp.shape:
        raise ValueError(f"v must have shape {pp.shape}, got {vv.shape}")
    if yaw is None:
        moving = np.linalg.norm(vv, axis=1) > _EPS_SPEED
        yy = np.where(moving, np.arctan2(vv[:, 1], vv[:, 0]), 0.0)
    else:
        yy = _per_agent(yaw, n, 0.0, "yaw")
    return IntegratorState(p=pp, v=vv, z=_per_agent(z, n, 0.0, "z"), yaw=yy)


def _velocity_heading(v: FloatArray, old: FloatArray) -> FloatArray:
    moving = np.linalg.norm(v, axis=1) > _EPS_SPEED
    return np.where(moving, np.arctan2(v[:, 1], v[:, 0]), old)


class _IntegratorViews:
    """Shared read-outs of the integrator models."""

    m: float

    def position(self, state: IntegratorState) -> FloatArray:
        """Planar position ``(n, 2)``, m (a copy)."""
        return np.array(_expect(state, IntegratorState).p)

    def velocity(self, state: IntegratorState) -> FloatArray:
        """Planar velocity ``(n, 2)``, m/s (a copy)."""
        return np.array(_expect(state, IntegratorState).v)

    def altitude(self, state: IntegratorState) -> FloatArray:
        """Altitude ``(n,)``, m (constant for integrators)."""
        return np.array(_expect(state, IntegratorState).z)

    def heading(self, state: IntegratorState) -> FloatArray:
        """Direction of the velocity ``(n,)``, rad in ``(-pi, pi]``; held while at rest."""
        return wrap_angle(_expect(state, IntegratorState).yaw)

    def kinetic_energy(self, state: IntegratorState) -> FloatArray:
        """``1/2 m |v|^2`` per agent ``(n,)``, J."""
        v = _expect(state, IntegratorState).v
        return 0.5 * self.m * np.einsum("ij,ij->i", v, v)


@dataclass(frozen=True)
class SingleIntegrator(_IntegratorViews):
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

    NAME: ClassVar[ModelName] = "single"

    def __post_init__(self) -> None:
        _check_positive("v_max", self.v_max, allow_inf=True)
        _check_positive("m", self.m)

    @property
    def name(self) -> ModelName:
        return self.NAME

    @property
    def command(self) -> CommandKind:
        return "velocity"

    @property
    def u_max(self) -> float:
        """Norm bound of the velocity command, m/s (= ``v_max``)."""
        return self.v_max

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
            Initial velocity, m/s (only reported until the first step).

        Returns
        -------
        IntegratorState
        """
        return _integrator_initial(p, z, yaw, v)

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
        s = _expect(state, IntegratorState)
        h = _check_dt(dt)
        v = clip_norm(_command(u, s.n), self.v_max)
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
class DoubleIntegrator(_IntegratorViews):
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

    NAME: ClassVar[ModelName] = "double"

    def __post_init__(self) -> None:
        _check_positive("v_max", self.v_max, allow_inf=True)
        _check_positive("u_max", self.u_max, allow_inf=True)
        _check_positive("m", self.m)

    @property
    def name(self) -> ModelName:
        return self.NAME

    @property
    def command(self) -> CommandKind:
        return "acceleration"

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> IntegratorState:
        """Agents at ``p (n, 2)`` m with velocity ``v (n, 2)`` m/s (default 0).

        ``z`` (m, default 0) and ``yaw`` (rad, default the direction of ``v`` or 0) are
        as in :meth:`SingleIntegrator.initial_state`.
        """
        return _integrator_initial(p, z, yaw, v)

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
        s = _expect(state, IntegratorState)
        h = _check_dt(dt)
        a = clip_norm(_command(u, s.n), self.u_max)
        v0 = clip_norm(s.v, self.v_max)
        p1, v1 = _speed_limited_double_integrator(s.p, v0, a, h, self.v_max)
        v1 = clip_norm(v1, self.v_max)  # round-off guard only
        return replace(s, p=p1, v=v1, yaw=_velocity_heading(v1, s.yaw))


# ---------------------------------------------------------------------------------------
# unicycle and its law
# ---------------------------------------------------------------------------------------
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
class Unicycle:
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

    NAME: ClassVar[ModelName] = "unicycle"

    def __post_init__(self) -> None:
        for nm in ("v_max", "w_max", "force_max", "torque_max"):
            _check_positive(nm, getattr(self, nm), allow_inf=True)
        for nm in ("m", "j", "tau_v", "tau_w", "max_substep"):
            _check_positive(nm, getattr(self, nm))
        if not isinstance(self.dynamics, bool):
            raise ValueError(f"dynamics must be a bool, got {self.dynamics!r}")

    @property
    def name(self) -> ModelName:
        return self.NAME

    @property
    def command(self) -> CommandKind:
        return "unicycle"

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
        pp, th, speed, zz = _ugv_initial(p, z, yaw, v)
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
        s = _expect(state, UnicycleState)
        h = _check_dt(dt)
        cmd = _command(u, s.n)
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
        k, hs = _substeps(h, self.max_substep)
        for _ in range(k):
            x = _rk4(rhs, x, hs)
            x[:, 3] = np.clip(x[:, 3], -self.v_max, self.v_max)
            x[:, 4] = np.clip(x[:, 4], -self.w_max, self.w_max)
        return replace(s, p=x[:, :2], theta=x[:, 2], v=x[:, 3], w=x[:, 4])

    def position(self, state: UnicycleState) -> FloatArray:
        """Planar position ``(n, 2)``, m."""
        return np.array(_expect(state, UnicycleState).p)

    def velocity(self, state: UnicycleState) -> FloatArray:
        """Planar velocity ``v (cos theta, sin theta)`` ``(n, 2)``, m/s."""
        s = _expect(state, UnicycleState)
        return s.v[:, None] * _heading_vectors(s.theta)

    def altitude(self, state: UnicycleState) -> FloatArray:
        """Altitude ``(n,)``, m."""
        return np.array(_expect(state, UnicycleState).z)

    def heading(self, state: UnicycleState) -> FloatArray:
        """Orientation ``theta`` wrapped to ``(-pi, pi]`` ``(n,)``, rad."""
        return wrap_angle(_expect(state, UnicycleState).theta)

    def kinetic_energy(self, state: UnicycleState) -> FloatArray:
        """``1/2 m v^2 + 1/2 j w^2`` per agent ``(n,)``, J [2.15]."""
        s = _expect(state, UnicycleState)
        return 0.5 * self.m * s.v**2 + 0.5 * self.j * s.w**2


def _ugv_initial(p: npt.ArrayLike, z: npt.ArrayLike | None, yaw: npt.ArrayLike | None,
                 v: npt.ArrayLike | None) -> tuple[FloatArray, FloatArray, FloatArray,
                                                   FloatArray]:
    pp = _points(p)
    n = len(pp)
    vv = np.zeros((n, 2)) if v is None else _points(v, "v")
    if vv.shape != pp.shape:
        raise ValueError(f"v must have shape {pp.shape}, got {vv.shape}")
    speed_norm = np.linalg.norm(vv, axis=1)
    if yaw is None:
        th = np.where(speed_norm > _EPS_SPEED, np.arctan2(vv[:, 1], vv[:, 0]), 0.0)
    else:
        th = _per_agent(yaw, n, 0.0, "yaw")
    hv = _heading_vectors(th)
    fwd = np.einsum("ij,ij->i", vv, hv)
    lateral = vv[:, 1] * hv[:, 0] - vv[:, 0] * hv[:, 1]
    if np.any(np.abs(lateral) > 1e-9 * (1.0 + speed_norm)):
        raise ValueError("a UGV's initial velocity must point along its heading (nonholonomic)")
    return pp, th, fwd, _per_agent(z, n, 0.0, "z")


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
    _check_positive("turn_time", turn_time)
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
class FBLUGV:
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

    NAME: ClassVar[ModelName] = "ugv_fbl"

    def __post_init__(self) -> None:
        for nm in ("v_max", "u_max", "w_max"):
            _check_positive(nm, getattr(self, nm), allow_inf=True)
        for nm in ("turn_time", "m", "j", "max_substep"):
            _check_positive(nm, getattr(self, nm))

    @property
    def name(self) -> ModelName:
        return self.NAME

    @property
    def command(self) -> CommandKind:
        return "acceleration"

    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> FBLUGVState:
        """UGVs at ``p (n, 2)`` m, orientation ``yaw`` (rad), speed from ``v`` (m/s).

        See :meth:`Unicycle.initial_state`; ``xi`` starts at the forward speed.
        """
        pp, th, speed, zz = _ugv_initial(p, z, yaw, v)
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
        s = _expect(state, FBLUGVState)
        h = _check_dt(dt)
        a = clip_norm(_command(u, s.n), self.u_max)

        def rhs(x: FloatArray) -> FloatArray:
            th, xi = x[:, 2], x[:, 3]
            w, xi_dot = self._turn(th, xi, a)
            return np.stack([xi * np.cos(th), xi * np.sin(th), w, xi_dot], axis=1)

        x = np.column_stack([s.p, s.theta, np.clip(s.xi, -self.v_max, self.v_max)])
        k, hs = _substeps(h, self.max_substep)
        for _ in range(k):
            x = _rk4(rhs, x, hs)
            x[:, 3] = np.clip(x[:, 3], -self.v_max, self.v_max)
        w_end, _ = self._turn(x[:, 2], x[:, 3], a)
        return replace(s, p=x[:, :2], theta=x[:, 2], xi=x[:, 3], w=w_end if k else s.w)

    def position(self, state: FBLUGVState) -> FloatArray:
        """Planar position ``(n, 2)``, m."""
        return np.array(_expect(state, FBLUGVState).p)

    def velocity(self, state: FBLUGVState) -> FloatArray:
        """Planar velocity ``xi (cos theta, sin theta)`` ``(n, 2)``, m/s."""
        s = _expect(state, FBLUGVState)
        return s.xi[:, None] * _heading_vectors(s.theta)

    def altitude(self, state: FBLUGVState) -> FloatArray:
        """Altitude ``(n,)``, m."""
        return np.array(_expect(state, FBLUGVState).z)

    def heading(self, state: FBLUGVState) -> FloatArray:
        """Orientation ``theta`` wrapped to ``(-pi, pi]`` ``(n,)``, rad."""
        return wrap_angle(_expect(state, FBLUGVState).theta)

    def kinetic_energy(self, state: FBLUGVState) -> FloatArray:
        """``1/2 m xi^2 + 1/2 j w^2`` per agent ``(n,)``, J."""
        s = _expect(state, FBLUGVState)
        return 0.5 * self.m * s.xi**2 + 0.5 * self.j * s.w**2


# ---------------------------------------------------------------------------------------
# rotorcraft: quadrotor [2.9-2.13, 2.16] and Qball-X4 [3.16, 3.17]
# ---------------------------------------------------------------------------------------
# internal column layout of the stacked rotorcraft state
_X, _Y, _VX, _VY, _Z, _VZ, _PHI, _THE, _PSI, _P, _Q, _R = range(12)


class _Rotorcraft:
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

    _GOVERNOR_TAU: ClassVar[float] = 0.2  # s

    @property
    def command(self) -> CommandKind:
        return "acceleration"

    # model-specific: inertias about the roll, pitch and yaw axes, kg m^2
    def _inertias(self) -> tuple[float, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _actuate(self, T: FloatArray, tau_phi: FloatArray, tau_theta: FloatArray,
                 tau_psi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray,
                                               FloatArray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _validate_common(self) -> None:
        _check_positive("m", self.m)
        _check_lqr(self.lqr_q, self.lqr_r)
        _check_positive("v_max", self.v_max, allow_inf=True)
        _check_positive("u_max", self.u_max, allow_inf=True)
        _check_nonneg("drag", self.drag)
        if not self.thrust_max > self.m * G:
            raise ValueError(
                f"{type(self).__name__}: the largest thrust {self.thrust_max:.3g} N must exceed "
                f"the weight {self.m * G:.3g} N (the vehicle must be able to hover)")
        _check_positive("attitude_wn", self.attitude_wn)
        _check_positive("attitude_zeta", self.attitude_zeta)
        _check_nonneg("altitude_ref", self.altitude_ref)
        if not math.isfinite(float(self.yaw_ref)):
            raise ValueError("yaw_ref must be finite")
        _check_positive("max_substep", self.max_substep)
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
    def thrust_max(self) -> float:  # pragma: no cover - abstract
        """Largest total thrust, N."""
        raise NotImplementedError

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
        pp = _points(p)
        n = len(pp)
        vv = np.zeros((n, 2)) if v is None else _points(v, "v")
        if vv.shape != pp.shape:
            raise ValueError(f"v must have shape {pp.shape}, got {vv.shape}")
        if z_ref is not None:
            zr = _per_agent(z_ref, n, 0.0, "z_ref")
        elif z is not None:
            zr = _per_agent(z, n, 0.0, "z")
        else:
            zr = np.full(n, float(self.altitude_ref))
        zz = zr.copy() if z is None else _per_agent(z, n, 0.0, "z")
        zeros = np.zeros(n)
        return RotorcraftState(
            p=pp, v=vv, z=zz, vz=zeros, roll=zeros, pitch=zeros,
            yaw=_per_agent(yaw, n, 0.0, "yaw"), roll_rate=zeros, pitch_rate=zeros,
            yaw_rate=zeros, z_ref=zr,
            yaw_ref=_per_agent(yaw_ref, n, float(self.yaw_ref), "yaw_ref"))

    def _govern(self, v: FloatArray, u: FloatArray) -> FloatArray:
        u = clip_norm(u, self.u_max)
        if not math.isfinite(self.v_max):
            return u
        speed = np.linalg.norm(v, axis=1)
        vh = np.where(speed[:, None] > _EPS_SPEED, v / np.maximum(speed, _EPS_SPEED)[:, None],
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
        s = _expect(state, RotorcraftState)
        h = _check_dt(dt)
        a = _command(u, s.n)
        x = np.column_stack([s.p, s.v, s.z, s.vz, s.roll, s.pitch, s.yaw, s.roll_rate,
                             s.pitch_rate, s.yaw_rate])
        zr, yr = s.z_ref, s.yaw_ref
        k, hs = _substeps(h, self.max_substep)
        for _ in range(k):
            x = _rk4(lambda y: self._rhs(y, a, zr, yr), x, hs)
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
        s = _expect(state, RotorcraftState)
        return G * np.column_stack([s.pitch, -s.roll])

    def position(self, state: RotorcraftState) -> FloatArray:
        """Planar position ``(n, 2)``, m."""
        return np.array(_expect(state, RotorcraftState).p)

    def velocity(self, state: RotorcraftState) -> FloatArray:
        """Planar velocity ``(n, 2)``, m/s."""
        return np.array(_expect(state, RotorcraftState).v)

    def altitude(self, state: RotorcraftState) -> FloatArray:
        """Altitude ``z`` ``(n,)``, m."""
        return np.array(_expect(state, RotorcraftState).z)

    def heading(self, state: RotorcraftState) -> FloatArray:
        """Yaw ``psi`` wrapped to ``(-pi, pi]`` ``(n,)``, rad."""
        return wrap_angle(_expect(state, RotorcraftState).yaw)

    def kinetic_energy(self, state: RotorcraftState) -> FloatArray:
        """Translational plus rotational kinetic energy per agent ``(n,)``, J.

        ``1/2 m (|v|^2 + z'^2) + 1/2 (I_x phi'^2 + I_y theta'^2 + I_z psi'^2)``
        (Euler rates taken as body rates, small-angle model).
        """
        s = _expect(state, RotorcraftState)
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

    NAME: ClassVar[ModelName] = "quadrotor"

    def __post_init__(self) -> None:
        self._validate_common()
        for nm in ("l", "I_x", "I_y", "I_z"):
            _check_positive(nm, getattr(self, nm))
        _check_positive("diff_thrust_max", self.diff_thrust_max, allow_inf=True)
        _check_positive("yaw_torque_max", self.yaw_torque_max, allow_inf=True)

    @property
    def name(self) -> ModelName:
        return self.NAME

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

    NAME: ClassVar[ModelName] = "qball"

    def __post_init__(self) -> None:
        for nm in ("J1", "J2", "J3", "K", "L", "K_psi", "pwm_max"):
            _check_positive(nm, getattr(self, nm))
        self._validate_common()

    @property
    def name(self) -> ModelName:
        return self.NAME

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


MODEL_TYPES: dict[ModelName, type] = {
    "single": SingleIntegrator,
    "double": DoubleIntegrator,
    "unicycle": Unicycle,
    "quadrotor": Quadrotor,
    "qball": QballX4,
    "ugv_fbl": FBLUGV,
}
"""Model classes by their ``name``."""


def make_model(name: str, **params: Any) -> Any:
    """Build a vehicle model by name (a key of :data:`MODEL_TYPES`) with its parameters.

    Parameters
    ----------
    name : str
        ``"single"``, ``"double"``, ``"unicycle"``, ``"quadrotor"``, ``"qball"`` or
        ``"ugv_fbl"``.
    **params
        Dataclass fields of that model (units as documented there).

    Returns
    -------
    VehicleModel
    """
    if name not in MODEL_TYPES:  # (narrows ``name`` to ModelName)
        raise ValueError(f"unknown vehicle model {name!r}; choose from {sorted(MODEL_TYPES)}")
    cls = MODEL_TYPES[name]
    try:
        return cls(**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for {name!r}: {exc}") from exc
