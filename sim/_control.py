"""Coverage control laws (pure functions, vectorised over agents).

Each law maps positions, velocities and the agents' own cells to the planar command of
the vehicle model (velocity, acceleration or unicycle (v, w)); the models integrate it.

Two coverage laws for acceleration-commanded models (double integrators, quadrotors, the
feedback-linearised UGV): the source's, whose gain on (C_i - p_i) is proportional to the
cell mass M_i [3.11, 4.5, 6.8], and the mass-normalised one of Cortes et al. (2004) (docs/model.md
A11). The single-integrator [4.11] and unicycle [2.21] laws of the source are already
centroid-proportional, so both laws are the same there. :func:`coverage_command` picks
the law by the model's ``command`` trait and :func:`hold_command` stops held agents: the
engine's step and ``covcon agent`` both call them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._vehicles import AgentBatch, VehicleModel, unicycle_law
from ._vocab import LawKind

__all__ = [
    "acceleration_law",
    "coverage_command",
    "hold_command",
    "navigation_gradient",
    "navigation_value",
    "normalised_acceleration_law",
    "velocity_law",
]


def velocity_law(p: np.ndarray, C: np.ndarray, k1: np.ndarray) -> np.ndarray:
    """Single integrator towards the centroid, u = k1 (C - p) [4.10, 4.11].

    p, C: ``(N, 2)`` m; k1: ``(N,)`` 1/s. Returns ``(N, 2)`` m/s.
    """
    return k1[:, None] * (C - p)


def acceleration_law(p: np.ndarray, v: np.ndarray, C: np.ndarray, M: np.ndarray,
                     k1: np.ndarray, k2: np.ndarray, grad_scale: np.ndarray) -> np.ndarray:
    """Double-integrator coverage law u = k1 g M (C - p) - k2 p'.

    ``g = grad_scale`` is the factor of dH_i/dp_i = g M_i (p_i - C_i): 1 for f = 1/2||.||^2
    ([2.16] planar part, [4.5], [6.8]) and 2 alpha_i for f = alpha_i ||.||^2 [3.11, 3.13].
    p, v, C: ``(N, 2)``; M, k1, k2, grad_scale: ``(N,)``. Returns ``(N, 2)`` m/s^2.
    """
    return (k1 * grad_scale * M)[:, None] * (C - p) - k2[:, None] * v


def normalised_acceleration_law(p: np.ndarray, v: np.ndarray, C: np.ndarray, k1: np.ndarray,
                                k2: np.ndarray, grad_scale: np.ndarray) -> np.ndarray:
    """Mass-normalised double-integrator law u = k1 g (C - p) - k2 p'.

    The centroid-proportional law of Cortes, Martinez, Karatas and Bullo, "Coverage control
    for mobile sensing networks", IEEE T-RA 20(2), 2004, u_i = -k dH/dp_i / M_i, with a
    damping term for double integrators: :func:`acceleration_law` divided by M_i, so agents
    whose cells hold almost no mass (a Gaussian's tail) still move to their centroids at
    the same rate as the others. ``g = grad_scale`` as there (2 alpha_i for the MW cost
    [3.13]); C is the centroid of the cell the partition gives (the guaranteed centroid
    C_G for gv / gmw [4.5]). An empty cell has C = p, so it only brakes.
    p, v, C: ``(N, 2)``; k1, k2, grad_scale: ``(N,)``. Returns ``(N, 2)`` m/s^2.
    """
    return (k1 * grad_scale)[:, None] * (C - p) - k2[:, None] * v


def coverage_command(model: VehicleModel[Any], batch: AgentBatch, centroid: np.ndarray,
                     mass: np.ndarray, *, k1: np.ndarray, k2: np.ndarray, kv: np.ndarray,
                     kw: np.ndarray, cost_coefficient: np.ndarray, law: LawKind = "source"
                     ) -> np.ndarray:
    """The coverage law's command for ``n`` agents of one model, by its ``command`` trait.

    The one dispatch the engine's step and ``covcon agent`` both apply:

    * ``"velocity"``: u = k1 (C - p) [4.10, 4.11] (:func:`velocity_law`);
    * ``"acceleration"``: u = k1 g M (C - p) - k2 p' [3.10, 3.11, 4.4, 4.5, 6.8]
      (:func:`acceleration_law`), or for ``law="normalised"`` u = k1 g (C - p) - k2 p'
      (:func:`normalised_acceleration_law`, docs/model.md A11);
    * ``"unicycle"``: (v, w) of [2.21, 2.22] (:func:`sim.unicycle_law`).

    model, batch: the vehicle model and its state of the ``n`` agents; centroid ``(n, 2)``
    m and mass ``(n,)`` of their cells; k1, k2, kv, kw ``(n,)``: their gains (:class:`Gains`);
    cost_coefficient ``(n,)``: a_i of f_i = a_i ||q - p_i||^2 (``Params.cost_coefficient``),
    so dH_i/dp_i = 2 a_i M_i (p_i - C_i) and g = 2 a_i (1 for f = 1/2 ||.||^2 [2.3]).
    Returns ``(n, 2)`` in the command's unit.
    """
    p = model.position(batch)
    if model.command == "velocity":
        return velocity_law(p, centroid, k1)
    if model.command == "acceleration":
        v = model.velocity(batch)
        grad_scale = 2.0 * cost_coefficient
        if law == "normalised":
            return normalised_acceleration_law(p, v, centroid, k1, k2, grad_scale)
        return acceleration_law(p, v, centroid, mass, k1, k2, grad_scale)
    vv, ww = unicycle_law(p, model.heading(batch), centroid, kv, kw)
    return np.stack([vv, ww], axis=1)


def hold_command(model: VehicleModel[Any], batch: AgentBatch, k2: np.ndarray) -> np.ndarray:
    """The command that stops ``n`` held agents (mode hold, health 0, a vehicle whose link
    to the console is lost): no velocity, no unicycle motion, and acceleration-commanded
    ones brake with u = -max(k2, 1) p'. k2 ``(n,)`` 1/s; returns ``(n, 2)``."""
    if model.command == "acceleration":
        return -np.maximum(k2, 1.0)[:, None] * model.velocity(batch)
    return np.zeros((batch.n, 2))


def _sigmoid_terms(d: np.ndarray, r_col: float) -> tuple[np.ndarray, np.ndarray]:
    """beta_il [5.6] and d ln(beta_il) / d d for distances d."""
    s = (d - r_col / 2.0) * (12.0 / r_col)
    beta = 1.0 / (1.0 + np.exp(-s))
    return beta, (1.0 - beta) * (12.0 / r_col)


def navigation_value(gamma: np.ndarray, beta: np.ndarray, k: float) -> np.ndarray:
    """phi_i = gamma_i / (gamma_i^k + beta_i)^(1/k) [5.3]."""
    return gamma / (gamma**k + beta) ** (1.0 / k)


def navigation_gradient(p: np.ndarray, C: np.ndarray, owner: np.ndarray, points: np.ndarray,
                        r_col: float, k: float, offset: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gradient of the navigation function [5.3-5.9] for each agent.

    Parameters
    ----------
    p, C: ``(N, 2)`` positions and goals (centroids; gamma_i = ||p_i - C_i||^2 [5.4]).
    owner, points: the collision sets [5.1] as pairs: ``points (P, 2)`` is in the set of
        agent ``owner (P,)``: other agents and the nearest points of obstacles within R_col.
    r_col: collision-set radius R_col, m. k: the exponent of [5.3].
    offset: ``(P,)`` m subtracted from each distance ||p_owner - point|| before [5.6]: body
        radii, so beta measures the gap between bodies (docs/model.md A12). Default 0 (points).

    Returns ``grad (N, 2)``, ``phi (N,)`` and ``beta (N,)``; the law is u = -alpha grad [5.7].
    The goal C is held fixed while differentiating, as in [5.9].
    """
    n = len(p)
    diff = p[owner] - points
    dist = np.maximum(np.linalg.norm(diff, axis=1), 1e-12)
    b, slope = _sigmoid_terms(dist if offset is None else dist - offset, r_col)
    beta = np.exp(np.bincount(owner, np.log(np.maximum(b, 1e-300)), n))  # [5.5]
    g = (slope / dist)[:, None] * diff  # d(gap)/dp = the unit vector, whatever the offset
    dlogb = np.stack([np.bincount(owner, g[:, 0], n), np.bincount(owner, g[:, 1], n)], axis=1)
    e = p - C
    gamma = np.sum(e * e, axis=1)
    dgamma = 2.0 * e
    dbeta = beta[:, None] * dlogb
    s = gamma**k + beta
    root = s ** (1.0 / k)
    # d/dp [gamma s^(-1/k)] = dgamma s^(-1/k) - gamma/k s^(-1/k-1) (k gamma^(k-1) dgamma + dbeta)
    with np.errstate(divide="ignore", invalid="ignore"):
        gk1 = np.where(gamma > 0, gamma ** (k - 1.0), 0.0)
    grad = dgamma / root[:, None] - (gamma / (k * s * root))[:, None] * (
        k * gk1[:, None] * dgamma + dbeta)
    return grad, gamma / root, beta
