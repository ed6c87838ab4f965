"""Headless runs: a scenario from t = 0 to its horizon through one runner, with history."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# apply_event and build_density: imported from here by server/ until it uses sim.apply_event
# and sim.build_density
from ._engine import Params, SimState
from ._runner import Frame, MissionRunner, Runner, make_runner
from ._scenario import Scenario, load_scenario

__all__ = ["Result", "simulate"]


@dataclass(frozen=True, eq=False)
class Result:
    """A finished run. Arrays are indexed by recorded step (K) and agent (N).

    t ``(K,)`` s; positions, velocities, centroids ``(K, N, 2)``; altitudes, headings,
    masses ``(K, N)``; metrics: name -> ``(K,)`` (see ``sim.METRICS``); the final state and
    params; ``stopped``: "t_final" or "threshold". ``search``: for a scenario with a
    ``search`` section (chapter 6), the search vehicles' positions ``(K, V, 2)`` and
    headings ``(K, V)``, the service vehicles' map versions ``(K, N)``, the true targets,
    their a-priori regions and ``found_step``; metrics then also hold
    ``sim.mission.MISSION_METRICS`` (``H`` is H with the exact priority). None otherwise.
    """

    scenario: Scenario
    seed: int
    ids: tuple[str, ...]
    models: tuple[str, ...]
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    altitudes: np.ndarray
    headings: np.ndarray
    centroids: np.ndarray
    masses: np.ndarray
    metrics: dict[str, np.ndarray]
    final_state: SimState
    final_params: Params
    stopped: str
    search: dict | None = None

    @property
    def steps(self) -> int:
        return len(self.t) - 1

    def summary(self) -> dict:
        """The run's summary (the fields of ``summary.json``)."""
        m = self.metrics
        finite_min = m["min_pairwise_distance"][np.isfinite(m["min_pairwise_distance"])]
        out = {
            "preset": self.scenario.name,
            "seed": self.seed,
            "steps": int(self.steps),
            "t_final": float(self.t[-1]),
            "stopped": self.stopped,
            "H_initial": float(m["H"][0]),
            "H_final": float(m["H"][-1]),
            "mean_centroid_error_final": float(m["mean_centroid_error"][-1]),
            "max_centroid_error_final": float(m["max_centroid_error"][-1]),
            "min_pairwise_distance": float(finite_min.min()) if finite_min.size else None,
            "collisions": int(m["collisions"].max(initial=0)),
            "collision_steps": int(np.count_nonzero(m["collisions"])),
            "obstacle_intrusions": int(m["obstacle_intrusions"].max(initial=0)),
            "neutral_mass_final": float(m["neutral_mass"][-1]),
            "agents": len(self.ids),
        }
        times = self.scenario.report_times
        if times:
            out["H_at_times"] = {f"{t:g}": float(np.interp(t, self.t, m["H"])) for t in times
                                 if t <= self.t[-1] + 1e-9}
        if "H_exact" in m:  # a search mission: H is H with the exact priority
            out["detected_targets"] = int(m["detected_targets"][-1])
            out["H_believed_final"] = float(m["H_believed"][-1])
            if times:
                out["H_at_times"] = {f"{t:g}": float(np.interp(t, self.t, m["H_exact"]))
                                     for t in times if t <= self.t[-1] + 1e-9}
        return out


class _Recorder:
    """Per-step history of a run (its frames), turned into a :class:`Result` at the end."""

    FIELDS = ("t", "p", "v", "z", "yaw", "c", "m")

    def __init__(self, run: Runner) -> None:
        self.rec: dict[str, list] = {k: [] for k in self.FIELDS}
        self.metrics: dict[str, list[float]] = {k: [] for k in run.metric_names}
        # a mission's search vehicles' positions and headings, and the map versions held
        self.tracks: dict[str, list[np.ndarray]] | None = (
            {"sp": [], "sh": [], "ver": []} if run.is_mission else None)

    def add(self, f: Frame) -> None:
        s, obs = f.state, f.observation
        for key, value in zip(self.FIELDS, (s.t, obs.positions, s.velocities, s.altitudes,
                                            s.headings, obs.centroid, obs.mass), strict=True):
            self.rec[key].append(value)
        for key, values in self.metrics.items():
            values.append(f.metrics[key])
        if self.tracks is not None:
            assert f.search is not None and f.versions is not None  # a mission's frame
            self.tracks["sp"].append(f.search.positions)
            self.tracks["sh"].append(f.search.headings)
            self.tracks["ver"].append(f.versions)

    def settled(self, threshold: float | None) -> bool:
        """|H(t_k) - H(t_k-1)| below the scenario's stop threshold (Algorithm 1)."""
        h = self.metrics["H"]
        return threshold is not None and len(h) > 1 and abs(h[-1] - h[-2]) < threshold

    def result(self, run: Runner, stopped: str) -> Result:
        r = self.rec
        state, params = run.state, run.engine_params
        search = None
        if self.tracks is not None and isinstance(run, MissionRunner):
            tr, mp = self.tracks, run.mission_params
            search = {"positions": np.array(tr["sp"]), "headings": np.array(tr["sh"]),
                      "versions": np.array(tr["ver"]), "targets": mp.targets.copy(),
                      "regions": mp.regions.copy(),
                      "found_step": run.mission.search.found_step.copy()}
        return Result(
            scenario=run.scenario, seed=run.seed, ids=state.ids,
            models=tuple(a.model.name for a in params.agents), t=np.array(r["t"]),
            positions=np.array(r["p"]), velocities=np.array(r["v"]),
            altitudes=np.array(r["z"]), headings=np.array(r["yaw"]),
            centroids=np.array(r["c"]), masses=np.array(r["m"]),
            metrics={k: np.array(v) for k, v in self.metrics.items()}, final_state=state,
            final_params=params, stopped=stopped, search=search)


def simulate(scenario: Scenario | str | dict, seed: int | None = None,
             t_final: float | None = None,
             progress: Callable[[float, float], None] | None = None) -> Result:
    """Run a scenario headless from t = 0 to ``t_final`` (or its stop threshold).

    A scenario with a ``search`` section runs as a chapter 6 mission. Deterministic: the
    same scenario and seed give bit-identical results. ``progress(t, t_final)`` is called
    now and then for a progress bar.
    """
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    run = make_runner(sc, seed, t_final)
    rec = _Recorder(run)
    stopped = "t_final"
    while not run.done:
        frame = run.advance()
        rec.add(frame)
        if rec.settled(sc.stop_threshold):
            stopped = "threshold"
            break
        if progress is not None and frame.step % 50 == 0:
            progress(run.t, run.t_final)
    else:
        run.apply_events()  # those due at t_final hold for the last record
    rec.add(run.frame())
    if progress is not None:
        progress(run.t, run.t_final)
    return rec.result(run, stopped)
