"""The operator's edits as pure functions ``f(params, ...) -> params``: what a live command
(``_commands.py``) swaps in, and what a replay (``server.replay``) re-applies at the step
where the run's event says it was applied live, from the event's stored body.

Each builds complete new :class:`sim.Params` (never changes ``params``) or raises
:class:`FieldError` (the reply's 422) for an edit the params cannot take. A new command
that edits the engine's params records its event with a kind listed in
:data:`EDIT_KINDS` and a body :func:`apply_edit` rebuilds the params from; an event kind
not listed here is not replayed.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from covcon import sim

from ._errors import FieldError

__all__ = ["EDIT_KINDS", "agent_params", "apply_edit", "controller_params", "density_params",
           "link_params", "mode_params", "normalisation", "partition_params"]

#: the event kinds that change a run's engine params (the hold / resume modes among them)
EDIT_KINDS: tuple[str, ...] = ("agent", "link", "density", "partition", "controller",
                               *sim.MODES)


def agent_params(params: sim.Params, agent_id: str, patch: dict[str, Any]) -> sim.Params:
    """An agent's patch (``PATCH /agents/{id}``'s body: health, alpha, delay, faulty,
    body_radius, source, gains, ros2): the agent's params changed so (a ROS 2 link makes
    a simulated agent external). ``agent_id`` must be one of ``params``' agents."""
    a = params.agents[params.index[agent_id]]
    changes: dict[str, Any] = {}
    for key in ("health", "alpha", "delay", "faulty", "body_radius"):
        if patch.get(key) is not None:
            changes[key] = patch[key]
    if patch.get("source") is not None:
        changes["external"] = patch["source"] == "external"
    if patch.get("gains"):
        gains = {k: v for k, v in patch["gains"].items() if v is not None}
        try:
            changes["gains"] = replace(a.gains, **gains)
        except ValueError as exc:
            raise FieldError(["body", "gains"], str(exc)) from None
    try:
        out = params.with_agent(agent_id, **changes)
    except ValueError as exc:
        raise FieldError(["body"], str(exc)) from None
    if patch.get("ros2") is not None and not a.external:
        out = out.with_agent(agent_id, external=True)
    return out


def mode_params(params: sim.Params, agent_id: str, mode: str) -> sim.Params:
    """An agent's mode ("hold" or "track", :data:`sim.MODES`)."""
    return params.with_agent(agent_id, mode=mode)


def link_params(params: sim.Params, src: str, dst: str, delay: float | None) -> sim.Params:
    """The link delay from ``src`` to ``dst`` (None: the default)."""
    return params.with_link(src, dst, delay)


def normalisation(params: sim.Params) -> str:
    """The Gaussian factor of the run's density ("source" unless it is a mixture's)."""
    d = params.density
    return d.normalisation if isinstance(d, sim.GaussianMixture) else "source"


def density_params(params: sim.Params, peaks: list[dict[str, Any]]) -> sim.Params:
    """A coverage run's density replaced by Gaussian ``peaks`` (each ``{"mean", "sigma",
    "weight"}``; a peak outside the field is refused)."""
    f = params.field
    for k, pk in enumerate(peaks):
        if not f.outer_shape.covers(_point(pk["mean"])):
            raise FieldError(["body", "peaks", k, "mean"], "peak lies outside the field")
    try:
        spec = sim.DensitySpec(kind="gaussian", peaks=peaks, normalisation=normalisation(params))
        density = sim.build_density(spec)
    except ValueError as exc:  # pydantic's ValidationError is a ValueError too
        raise FieldError(["body", "peaks"], str(exc).splitlines()[-1].strip()) from None
    return replace(params, density=density)


def partition_params(params: sim.Params, body: dict[str, Any]) -> sim.Params:
    """The partition's kind, r-limit, uncertainty and comm range (``PUT /partition``)."""
    changes: dict[str, Any] = {}
    for key in ("kind", "limited", "uncertainty", "comm_range"):
        if body.get(key) is not None:
            changes[key] = body[key]
    if body.get("clear_comm_range"):
        changes["comm_range"] = None
    try:
        return replace(params, **changes)
    except ValueError as exc:
        raise FieldError(["body"], str(exc)) from None


def controller_params(params: sim.Params, law: str) -> sim.Params:
    """The coverage law ("source" or "normalised", :data:`sim.LAW_KINDS`)."""
    if law not in sim.LAW_KINDS:
        raise FieldError(["body", "law"], f"law must be one of {', '.join(sim.LAW_KINDS)}")
    return replace(params, law=law)


def apply_edit(params: sim.Params, kind: str, body: dict[str, Any]) -> sim.Params | None:
    """The params after the edit a run recorded as event ``kind`` with ``body`` (as the
    store keeps it); None for an event that is not an edit of the params."""
    if kind == "agent":
        patch = {k: v for k, v in body.items() if k != "agent"}
        return agent_params(params, body["agent"], patch)
    if kind in sim.MODES:
        return mode_params(params, body["agent"], kind)
    if kind == "link":
        return link_params(params, body["source"], body["target"], body.get("delay"))
    if kind == "density":
        return density_params(params, body["peaks"])
    if kind == "partition":
        return partition_params(params, body)
    if kind == "controller":
        return controller_params(params, body["law"])
    return None


def _point(p: Any) -> Any:
    from shapely.geometry import Point

    return Point(float(p[0]), float(p[1]))
