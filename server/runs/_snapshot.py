"""The wire state of a live run: what REST ``GET /state``, the WebSocket stream, the store
and the Zenoh bridge publish, as the one typed model :class:`server._schemas.StateOut`.

Built once per published version from the run's params, state and observation; NaN and
infinity become null here (metrics such as the minimum distance of a lone agent) and
nowhere else for the state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from covcon import sim

from .. import _schemas as S
from ._links import links_out

if TYPE_CHECKING:
    from ._live import LiveRun

__all__ = ["encoded", "finite", "mode_mark", "publish", "search_out", "snapshot_bytes",
           "snapshot_dict", "snapshot_of", "snapshot_text", "state_out"]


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
              modes: Mapping[str, str] | None = None) -> S.StateOut:
    """The state of a run observed as ``obs`` (positions ``(N, 2)`` m, centroids ``(N, 2)``
    m, masses ``(N,)``, commands ``(N, 2)``) under ``params``; ``peaks``: list the density's
    Gaussian peaks (not for a mission, whose priority comes from its maps); ``modes``: the
    mode asked of agents whose engine edit is still to come (shown instead of the engine's)."""
    modes = modes or {}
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
            "mode": modes.get(a.id, a.mode),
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


# --- a live run's published state (bound as LiveRun methods, ``_live.py``) -----------------
def snapshot_text(run: LiveRun) -> tuple[int, str]:
    """``(version, JSON text)`` of the newest state, encoded once per version."""
    version, text, _ = run._encoded()
    return version, text


def snapshot_bytes(run: LiveRun) -> bytes:
    """The newest state's JSON as UTF-8 (what ``GET /state`` sends)."""
    return run._encoded()[2]


def encoded(run: LiveRun) -> tuple[int, str, bytes]:
    """``(version, text, bytes)`` of the newest state's JSON, cached per version."""
    cached, version, out = run._text, run.version, run.state_out
    if cached is None or cached[0] != version:
        text = out.model_dump_json()
        cached = run._text = (version, text, text.encode())
    return cached


def snapshot_dict(run: LiveRun) -> dict:
    """The newest state as JSON-ready data (built once per version; ``LiveRun.snapshot``)."""
    cached, version, out = run._dict, run.version, run.state_out
    if cached is None or cached[0] != version:
        cached = run._dict = (version, out.model_dump(mode="json"))
    return cached[1]


def publish(run: LiveRun, out: S.StateOut) -> None:
    # the state first, then its version: a reader never caches an old state as new
    run.state_out = out.model_copy(update={"revision": run.version + 1})
    run.version += 1


def snapshot_of(run: LiveRun, obs: sim.Observation) -> S.StateOut:
    """The run's wire state now, observed as ``obs``."""
    ended = run.engine is None
    key, dens = run._priority_now or (None, None)
    density_version = run.priority.track(key, None if ended else dens)
    return state_out(run_id=run.id, status=run.status, params=run.params,
                     density_version=density_version,
                     state=run.state, obs=obs, metrics=run.metrics,
                     last_seen=run.last_seen, peaks=not run.is_mission,
                     links=links_out(run.params, run.ros2, run.link_stats), frame=run.frame,
                     search=None if ended else search_out(run._search),
                     pace=run._pace_fields(), modes=run.modes)


def mode_mark(run: LiveRun, agent_id: str, mode: str | None) -> None:
    """Count a mode asked (``mode``) or a mode edit applied by the engine (None), on the
    worker: the newest mode asked shows until the engine has applied every one asked."""
    asked, n = run._mode_n.get(agent_id, ("", 0))
    n += 1 if mode is not None else -1
    if n > 0:
        run._mode_n[agent_id] = (mode or asked, n)
    else:
        run._mode_n.pop(agent_id, None)
    run.modes = {aid: m for aid, (m, _) in run._mode_n.items()}
    run.held = frozenset(aid for aid, m in run.modes.items() if m == "hold")
