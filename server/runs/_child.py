"""A live run's engine process: the loop that answers the server's requests (a batch of
steps, an observation, an edit, a new epoch, a fork's re-simulation) with the run's
``sim.Runner``, and the records its replies carry (``server/runs/_engine.py`` is the
server's side).
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import time
import traceback
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from numba.core.event import Listener

from covcon import sim

from .._heap import settle

__all__ = ["EngineView", "StepRecord", "traj_rows"]


@dataclass(frozen=True)
class StepRecord:
    """One step of a batch, as the run stores it: step ``k`` at ``t`` s, whether the run is
    done, trajectory rows ``(N, 7)`` (x, y, z, yaw, vx, vy, vz... as ``_traj_rows``), the
    metrics and the scheduled events applied before it (label, t)."""

    k: int
    t: float
    done: bool
    rows: np.ndarray
    metrics: dict[str, float]
    events: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class EngineView:
    """What the server keeps of the engine after a request: its params (None: unchanged
    since the last view), state (without its cached observation), the observation, the
    metrics; a mission's search view, its map layer (None: unchanged)
    and the priority ``(key, density)`` (None: unchanged; the key is a mission's search
    step, or counts a coverage run's changes of density)."""

    params: sim.Params | None
    state: sim.SimState
    obs: sim.Observation
    metrics: dict[str, float]
    search: sim.SearchView | None
    map_layer: tuple[np.ndarray, tuple[float, float, float, float]] | None
    priority: tuple[Any, sim.Density] | None


def traj_rows(state: sim.SimState, obs: sim.Observation) -> np.ndarray:
    """The trajectory rows the store keeps per agent: position, altitude, heading, velocity."""
    return np.column_stack([obs.positions, state.altitudes, state.headings, state.velocities])


# --- the engine process -----------------------------------------------------------------
class _Child:
    """The engine side (in the worker process)."""

    def __init__(self, scenario: sim.Scenario, seed: int, fit: sim.ThreadFit) -> None:
        self.fit = fit
        self.build(scenario, seed)

    def build(self, scenario: sim.Scenario, seed: int) -> None:
        self.runner = sim.make_runner(scenario, seed)
        self._params_sent: Any = None
        self._layer_key: Any = None
        self._priority_key: Any = None
        self._density: Any = None  # (a coverage run's, as last sent)
        self._density_key = 0
        self.fault: tuple[str, float] | None = None  # (a test's: Engine.inject_fault)
        self._resim: Any = None  # a fork's re-simulation on its way (``replay``)

    def replay(self, edits: Any, poses: Any, k: int, chunk_s: float) -> Any:
        """A fork's engine re-simulates its parent to step ``k`` (``server.replay``),
        ``chunk_s`` of it per request: the step reached, or once at ``k`` the view (the
        re-simulated runner is then this engine's)."""
        from covcon.server.replay import Resim

        r = self.runner
        if self._resim is None:
            self._resim = Resim(r.scenario, r.seed, edits, poses, self.fit)
        rs, end = self._resim, time.monotonic() + chunk_s
        while rs.step < k and not rs.done and time.monotonic() < end:
            rs.advance()
        if rs.step < k and not rs.done:
            return rs.step
        self.runner, self._resim = rs.runner, None
        return self.view(rs.inputs())

    def view(self, inputs: sim.Inputs | None) -> EngineView:
        r = self.runner
        obs = r.observe(inputs)
        params = None if r.params is self._params_sent else r.params
        self._params_sent = r.params
        search = r.search_view()
        layer = priority = None
        if not isinstance(r, sim.MissionRunner):
            dens = r.params.density
            # an edit's params come pickled from the server: a new object, maybe the same
            # density (only a new one is a new version of the heat map)
            if dens is not self._density and (self._density is None or pickle.dumps(dens)
                                               != pickle.dumps(self._density)):
                self._density_key += 1
                priority = (self._density_key, dens)
            self._density = dens
        else:
            k = int(r.mission.search.k)
            if k != self._layer_key:
                self._layer_key = k
                layer = r.map_layer()
            if k != self._priority_key:
                self._priority_key = k
                m, mparams = r.mission, r.mission_params
                held = m.priority.get(k)
                if held is None:  # built only for the maps a service vehicle holds
                    from covcon.sim.search import map_priority

                    held = map_priority(m.search.maps, mparams.sigma, mparams.normalisation)
                priority = (k, held)
        return EngineView(params=params, state=replace(r.state, last=None), obs=obs,
                          metrics=dict(r.metrics), search=search,
                          map_layer=layer, priority=priority)

    def batch(self, inputs: sim.Inputs | None, limit: int, chunk_s: float,
              interrupt: Any) -> tuple[list[StepRecord], EngineView]:
        r = self.runner
        end = time.monotonic() + chunk_s
        steps: list[StepRecord] = []
        while True:
            if self.fault is not None:
                self._fault()
            self.fit.apply()  # (a clock compare; the load read once a second)
            frame = r.advance(inputs)
            obs = r.observe(inputs)
            steps.append(StepRecord(
                k=int(r.state.k), t=float(obs.t), done=r.done, rows=traj_rows(r.state, obs),
                metrics=dict(r.metrics),
                events=tuple((ev.label, float(ev.t)) for ev in frame.events)))
            if (r.done or len(steps) >= limit or time.monotonic() >= end
                    or interrupt.is_set()):
                break
        return steps, self.view(inputs)

    def _fault(self) -> None:
        assert self.fault is not None
        kind, arg = self.fault
        if kind == "hang":  # a step that never ends
            while True:
                time.sleep(3600)
        if kind == "slow":  # every step takes ``arg`` s longer
            time.sleep(arg)
            return
        self.fault = None
        if kind == "sleep":  # the next step takes ``arg`` s longer
            time.sleep(arg)
        elif kind == "raise":
            raise RuntimeError("boom (an injected engine fault)")


class _Compiling(Listener):
    """Counts the numba compilations in progress in this process into a shared integer
    (the server's watchdog does not count compiling as a hung step: on a cold cache the
    first step to reach a kernel compiles it, for seconds, while the warm-up is still on
    its way)."""

    def __init__(self, depth: Any) -> None:
        self.depth = depth

    def on_start(self, event: Any) -> None:
        self.depth.value += 1

    def on_end(self, event: Any) -> None:
        self.depth.value -= 1


def _serve(conn: Connection, interrupt: Any, scenario_json: dict, seed: int,
           threads: int | None, compiling: Any = None) -> None:
    """The engine process's loop: one reply per request until the pipe closes."""
    if compiling is not None:
        from numba.core import event

        event.register("numba:compile", _Compiling(compiling))
    if sys.platform == "linux":  # die with the parent (the fork server, which dies with
        try:                     # the server) even if the pipe stays open somewhere
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PDEATHSIG
        except OSError:
            pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server handles Ctrl-C and closes us
    # numba threads: ``threads``, or fitted to the cores the other processes (the other
    # runs' engines among them) leave this one, now and then as they change
    fit = sim.ThreadFit(threads, first_window=0.02)
    fit.apply(force=True)
    try:
        child = _Child(sim.Scenario.model_validate(scenario_json), seed, fit)
        conn.send(("ok", child.view(None)))
    except Exception as exc:
        conn.send(("error", _error(exc)))
        return
    settle()
    settled = False  # (again after the first batch, which loads the step's kernels)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return  # the server went away
        op, args = msg[0], msg[1:]
        try:
            if op == "close":
                return
            if op == "batch":
                inputs, limit, chunk_s = args
                out: Any = child.batch(inputs, limit, chunk_s, interrupt)
            elif op == "observe":
                out = child.view(*args)
            elif op == "edit":
                params, inputs = args
                if child.fault is not None and child.fault[0] == "slow":
                    time.sleep(child.fault[1])  # (a test's: an edit that takes long)
                child.runner.edit(params, inputs)
                out = child.view(inputs)
            elif op == "replay":  # a fork's way to its step (server.replay)
                out = child.replay(*args)
            elif op == "build":
                child.build(sim.Scenario.model_validate(args[0]), args[1])
                out = child.view(None)
            elif op == "fault":  # tests only (Engine.inject_fault)
                if args[0] == "crash":
                    os.kill(os.getpid(), signal.SIGKILL)
                child.fault = (args[0], float(args[1]))
                out = None
            else:
                raise ValueError(f"unknown engine request {op!r}")
            conn.send(("ok", out))
            if op == "batch" and not settled:
                settle()
                settled = True
        except Exception as exc:  # the server raises it in the run's worker
            conn.send(("error", _error(exc)))


def _error(exc: Exception) -> tuple[str, str, str]:
    return type(exc).__name__, str(exc), traceback.format_exc(limit=8)


