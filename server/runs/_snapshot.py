"""The wire state of a live run: what REST ``GET /state``, the WebSocket stream, the store
and the Zenoh bridge publish, as the one typed model :class:`server._schemas.StateOut`.

Built once per published version from the run's params, state and observation; NaN and
infinity become null here (metrics such as the minimum distance of a lone agent) and
nowhere else for the state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from covcon import sim

from .. import _schemas as S

__all__ = ["finite", "search_out", "state_out"]


def finite(x: float) -> float | None:
    """``x`` as a float, or None when it is NaN or infinite (JSON has neither)."""
    return float(x) if math.isfinite(x) else None


def search_out(view: sim.SearchView | None) -> S.SearchOut | None:
    """A mission's search side (vehicles ``u1..uV`` with their look-ahead paths once the
    search has started, the targets and what has been found); None for coverage runs."""
    if view is None:
        return None
    plans = view.plans
    return S.SearchOut(
        vehicles=[S.SearchVehicleOut(id=f"u{v + 1}", p=view.positions[v].tolist(),
                                     yaw=float(view.headings[v]),
                                     plan=[] if plans is None else plans[v].tolist())
                  for v in range(len(view.positions))],
        detected=view.found.tolist(), targets=view.targets.tolist(),
        regions=view.regions.tolist(), version=view.version,
        versions=view.versions.tolist(), started=view.started)


def state_out(*, run_id: str, status: str, params: sim.Params, state: sim.SimState,
              obs: sim.Observation, metrics: Mapping[str, float], last_seen: Mapping[str, float],
              peaks: bool, search: S.SearchOut | None, pace: Mapping[str, Any],
              links: Mapping[str, Mapping[str, Any]] | None = None,
              frame: sim.FrameSpec | None = None, density_version: int = 0,
              held: frozenset[str] = frozenset()) -> S.StateOut:
    """The state of a run observed as ``obs`` (positions ``(N, 2)`` m, centroids ``(N, 2)``
    m, masses ``(N,)``, commands ``(N, 2)``) under ``params``; ``peaks``: list the density's
    Gaussian peaks (not for a mission, whose priority comes from its maps); ``held``: agents
    held by the server whose engine edit is still to come (shown in mode ``hold``)."""
    n = len(params.agents)
    z, yaw, v = state.altitudes, state.headings, state.velocities
    # the radius most agents hold for each agent (0 for fresh ones, v_max * age for stale)
    unc = np.zeros(n) if obs.radius is None else np.median(obs.radius, axis=0)
    agents = []
    for i, a in enumerate(params.agents):
        g = a.gains
        agents.append({
            "id": a.id, "model": a.model.name, "p": obs.positions[i].tolist(),
            "z": float(z[i]), "yaw": float(yaw[i]), "v": v[i].tolist(),
            "centroid": obs.centroid[i].tolist(), "mass": float(obs.mass[i]),
            "alpha": a.alpha, "health": a.health, "delay": a.delay, "faulty": a.faulty,
            "source": "external" if a.external else "simulated",
            "mode": "hold" if a.id in held else a.mode,
            "last_seen": last_seen.get(a.id), "body_radius": a.body_radius,
            "uncertainty": float(unc[i]), "command": obs.command[i].tolist(),
            "gains": {"k1": g.k1, "k2": g.k2, "kv": g.kv, "kw": g.kw, "nav": g.nav},
            "link": None if links is None else links.get(a.id)})
    dens = params.density
    peak_list = []
    if peaks and isinstance(dens, sim.GaussianMixture):
        peak_list = [{"mean": list(m), "sigma": float(s), "weight": float(w)}
                     for m, s, w in zip(dens.means, dens.sigma_k, dens.weight_k, strict=True)]
    m = {k: finite(val) for k, val in metrics.items()}
    return S.StateOut.model_validate({
        "run_id": run_id, "status": status, "t": float(obs.t), "step": int(state.k),
        "H": m.get("H"), "neutral_mass": m.get("neutral_mass"), "metrics": m,
        "agents": agents, "peaks": peak_list,
        "links": [{"source": s, "target": t, "delay": d} for (s, t), d in params.links],
        "partition": {"kind": params.kind, "comm_range": params.comm_range,
                      "limited": params.limited, "uncertainty": params.uncertainty},
        "controller": {"kind": params.controller, "law": params.law},
        "field": {"polygon": [list(p) for p in params.field.polygon],
                  "obstacles": [[list(p) for p in ob] for ob in params.field.obstacles]},
        "search": search, "frame": frame, "density_version": density_version, **pace})
