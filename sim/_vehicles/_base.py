"""What every vehicle model shares: the state batches, the base class with the class-level
traits, and the numerical helpers the model families use.

A model is a frozen dataclass of its parameters that subclasses :class:`VehicleModel`; its
traits (``name``, ``command``, ``airborne``) are class attributes, so callers ask the model
instead of comparing names or types. Its state is a frozen :class:`AgentBatch` of ``n``
agents in named arrays (rows are agents).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, Generic, TypeVar, cast

import numpy as np
import numpy.typing as npt

from .._vocab import CommandKind, ModelName

G: float = 9.81
"""Gravitational acceleration, m/s^2."""

FloatArray = npt.NDArray[np.float64]
Index = int | slice | Sequence[int] | npt.NDArray[np.integer[Any]] | npt.NDArray[np.bool_]

EPS_SPEED = 1e-12  # m/s: below this the direction of a velocity is undefined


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


def check_positive(name: str, value: float, *, allow_inf: bool = False) -> None:
    """ValueError unless ``value`` is a number > 0 (finite unless ``allow_inf``)."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if math.isnan(x) or x <= 0.0 or (math.isinf(x) and not allow_inf):
        kind = "positive (inf allowed)" if allow_inf else "positive and finite"
        raise ValueError(f"{name} must be {kind}, got {value!r}")


def check_dt(dt: float) -> float:
    """The time step as a float; ValueError unless finite and >= 0."""
    try:
        h = float(dt)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"dt must be a number, got {dt!r}") from exc
    if not math.isfinite(h) or h < 0.0:
        raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    return h


def command_array(u: npt.ArrayLike, n: int) -> FloatArray:
    """Validate a planar command ``(n, 2)`` and return a float copy."""
    a = np.array(u, dtype=np.float64)
    if a.shape != (n, 2):
        raise ValueError(f"command must have shape ({n}, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(a), axis=1))[0])
        raise ValueError(f"command for agent {bad} is not finite: {a[bad].tolist()}")
    return a


def points(p: npt.ArrayLike, what: str = "p") -> FloatArray:
    """Finite planar points ``(n, 2)`` as a float copy."""
    a = np.array(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{what} must have shape (n, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinity")
    return a


def start_velocity(v: npt.ArrayLike | None, p: FloatArray) -> FloatArray:
    """An initial planar velocity ``(n, 2)`` for the agents at ``p (n, 2)`` (default rest)."""
    vv = np.zeros(p.shape) if v is None else points(v, "v")
    if vv.shape != p.shape:
        raise ValueError(f"v must have shape {p.shape}, got {vv.shape}")
    return vv


def per_agent(x: npt.ArrayLike | None, n: int, default: float, what: str) -> FloatArray:
    """A per-agent value ``(n,)`` from a scalar or an array (``default`` when None)."""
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


def rk4(f: Callable[[FloatArray], FloatArray], x: FloatArray, h: float) -> FloatArray:
    """One classical Runge-Kutta step of ``x' = f(x)`` over ``h``."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def substeps(dt: float, max_substep: float) -> tuple[int, float]:
    """How many equal substeps of at most ``max_substep`` make ``dt``, and their length."""
    if dt == 0.0:
        return 0, 0.0
    k = max(1, math.ceil(dt / max_substep - 1e-9))
    return k, dt / k


# ---------------------------------------------------------------------------------------
# state batches
# ---------------------------------------------------------------------------------------
def vec(doc: str) -> Any:
    """A per-agent planar field ``(n, 2)``."""
    return field(metadata={"trailing": (2,), "doc": doc})


def col(doc: str) -> Any:
    """A per-agent scalar field ``(n,)``."""
    return field(metadata={"trailing": (), "doc": doc})


@dataclass(frozen=True, eq=False)
class AgentBatch:
    """Base of the state dataclasses: every field is an array whose rows are agents.

    Every model's batch has a planar position and an altitude; the subclasses add the
    rest of their model's state. On construction every field is copied to a read-only
    ``float64`` array, shapes are checked against each other (``(n, 2)`` or ``(n,)``) and
    non-finite values are rejected, so a state can be shared freely and is never changed
    in place.

    Attributes
    ----------
    p : ndarray, shape (n, 2)
        Planar position, m.
    z : ndarray, shape (n,)
        Altitude, m.
    """

    p: FloatArray = vec("position, m")
    z: FloatArray = col("altitude, m")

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
        return int(self.p.shape[0])

    def __len__(self) -> int:
        return self.n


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
# the base class
# ---------------------------------------------------------------------------------------
class VehicleModel(ABC, Generic[S]):
    """The base of every vehicle model: its traits, read-outs and parameter checks.

    Traits, set once per class (the one place that says them):

    * ``name``: the model's key in :func:`sim.make_model` (:data:`sim.MODEL_NAMES`);
    * ``command``: the planar command the coverage law produces for it (``"velocity"``:
      ``u (n, 2)`` in m/s; ``"acceleration"``: ``u (n, 2)`` in m/s^2; ``"unicycle"``:
      columns ``(v, w)`` in m/s and rad/s), see :func:`sim.coverage_command`;
    * ``airborne``: a UAV, which holds an altitude set-point: its ``initial_state`` takes
      ``z_ref`` (m), and the console draws it in the air.

    ``v_max`` is the planar speed bound (m/s) and ``u_max`` the bound on the norm of the
    command in the command's unit (for the unicycle: the turn-rate bound, rad/s).
    ``step(state, u, dt)`` holds ``u`` constant over ``dt`` (zero-order hold), integrates
    the model, its own inner loops included, and returns a new state; inputs are never
    modified and nothing is random.
    """

    name: ClassVar[ModelName]
    command: ClassVar[CommandKind]
    airborne: ClassVar[bool]
    #: the model's state batch
    state_type: ClassVar[type[AgentBatch]]
    #: parameters that must be positive and finite, checked on construction
    _positive: ClassVar[tuple[str, ...]] = ()
    #: bounds that must be positive (``inf``: none), checked on construction
    _bounds: ClassVar[tuple[str, ...]] = ()

    @property
    @abstractmethod
    def v_max(self) -> float:
        """Planar speed bound, m/s."""

    @property
    @abstractmethod
    def u_max(self) -> float:
        """Norm bound of the command, in the command's unit."""

    def __post_init__(self) -> None:
        for nm in self._bounds:
            check_positive(nm, getattr(self, nm), allow_inf=True)
        for nm in self._positive:
            check_positive(nm, getattr(self, nm))

    def _state(self, state: object) -> S:
        """``state`` if it is this model's batch; TypeError otherwise."""
        if not isinstance(state, self.state_type):
            raise TypeError(f"expected a {self.state_type.__name__}, got {type(state).__name__}")
        return cast(S, state)

    @abstractmethod
    def initial_state(self, p: npt.ArrayLike, z: npt.ArrayLike | None = None,
                      yaw: npt.ArrayLike | None = None,
                      v: npt.ArrayLike | None = None) -> S:
        """Agents at ``p (n, 2)`` m, altitude ``z`` (m), heading ``yaw`` (rad), velocity
        ``v (n, 2)`` (m/s)."""

    @abstractmethod
    def step(self, state: S, u: npt.ArrayLike, dt: float) -> S:
        """The state after ``dt`` (s) with the command ``u (n, 2)`` held."""

    def position(self, state: S) -> FloatArray:
        """Planar position ``(n, 2)``, m (a copy)."""
        return np.array(self._state(state).p)

    def altitude(self, state: S) -> FloatArray:
        """Altitude ``(n,)``, m (a copy)."""
        return np.array(self._state(state).z)

    @abstractmethod
    def velocity(self, state: S) -> FloatArray:
        """Planar velocity ``(n, 2)``, m/s."""

    @abstractmethod
    def heading(self, state: S) -> FloatArray:
        """Heading ``(n,)``, rad in ``(-pi, pi]``."""

    @abstractmethod
    def kinetic_energy(self, state: S) -> FloatArray:
        """Kinetic energy per agent ``(n,)``, J."""
