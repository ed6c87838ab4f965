"""Vehicle models and low-level control laws, vectorised over the agents of one model.

Every model is a frozen dataclass of its parameters over the shared base
:class:`VehicleModel` (``_base``), whose class-level traits say what it is, and works on a
frozen *state* dataclass that holds a batch of ``n`` agents of that model in named arrays
(rows are agents). The families: the integrators (``_integrators``), the ground vehicles
(``_ground``) and the rotorcraft (``_rotorcraft``).

==============  ==============  ========  ===============================================
``name``        ``command``     airborne  dynamics (source equations)
==============  ==============  ========  ===============================================
``single``      velocity        no        ``p' = u`` [4.10]
``double``      acceleration    no        ``p'' = u`` [3.10, 6.8]
``unicycle``    unicycle        no        ``p' = v (cos th, sin th)``, ``th' = w`` [2.14];
                                          optional ``m v' = F``, ``j w' = T`` [2.15]
``quadrotor``   acceleration    yes       small-angle decoupled quadrotor [2.12, 2.13],
                                          planar command turned into pitch/roll
                                          set-points as in [2.16]
``qball``       acceleration    yes       Quanser Qball-X4 [3.16] with its PWM mixer [3.17]
``ugv_fbl``     acceleration    no        unicycle [2.14] under the dynamic feedback
                                          linearisation [6.10] (sign corrected,
                                          docs/model.md A6)
==============  ==============  ========  ===============================================

The coverage laws (:func:`sim.coverage_command`) produce the planar command
(``u (n, 2)``): a velocity in m/s for ``single``, an acceleration in m/s^2 for the
``acceleration`` models and the pair ``(v, w)`` (m/s, rad/s) from :func:`unicycle_law`
[2.21, 2.22] for ``unicycle``.

Planar speed limits ``v_max`` and command saturations ``u_max`` are documented per model;
the source gives no figures, so they default to ``inf`` except for the rotorcraft, whose
tilt set-points are kept within the small-angle model (``u_max = g/2``). No model ever
returns NaN: non-finite commands, states or parameters raise ``ValueError``.
"""

from __future__ import annotations

from typing import Any

from .._vocab import CommandKind, ModelName
from ._base import (
    AgentBatch,
    G,
    VehicleModel,
    clip_norm,
    concat_states,
    with_agents,
    wrap_angle,
)
from ._ground import FBLUGV, FBLUGVState, Unicycle, UnicycleState, fbl_ugv, unicycle_law
from ._integrators import DoubleIntegrator, IntegratorState, SingleIntegrator
from ._rotorcraft import QballX4, Quadrotor, RotorcraftState, lqr_double_integrator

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

MODEL_TYPES: dict[ModelName, type[VehicleModel[Any]]] = {
    cls.name: cls
    for cls in (SingleIntegrator, DoubleIntegrator, Unicycle, Quadrotor, QballX4, FBLUGV)
}
"""Model classes by their ``name`` trait, in :data:`sim.MODEL_NAMES` order."""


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
