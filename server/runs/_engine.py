"""A live run's engine in a process of its own.

The run's worker thread (in the server) keeps the command queue, the pace, the store and
what it publishes; the engine (``sim.Runner``: stepping, observing, edits) runs in a worker
process, so that its work never holds the server's interpreter (REST, the WebSocket, Zenoh
and the 3D view answer whatever the engine does), several live runs use several cores, and
an engine that crashes, hangs or runs out of memory takes only its own run down.

One request at a time goes over a pipe, each answered by one reply: a batch of steps (at
most ``chunk_s`` of engine work and ``limit`` steps, ended early when the server sets the
``interrupt`` event because a command is queued), an observation, an edit, a new epoch. A
batch's reply carries each step's metrics and trajectory rows and, once, the newest state
and observation: a frame crosses the pipe once per batch, not once per step. Engine
processes fork from multiprocessing's fork server, which imports the engine once (a run
starts in milliseconds, not in the seconds an interpreter takes to import numpy and numba);
numba's kernels load from its disk cache, which the server's start (``sim.warm_up``) fills.

An engine process dies with its server: its pipe closes (EOF ends its loop) and, on Linux,
the kernel sends it SIGKILL when its parent (the fork server, which exits with the server)
dies.
"""

from __future__ import annotations

import multiprocessing as mp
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

__all__ = ["WATCHDOG_S", "Engine", "EngineDied", "EngineView", "StepRecord"]

WATCHDOG_S = 10.0  #: s a request may take before its engine process is killed


class EngineDied(RuntimeError):
    """The engine process is gone (crashed, killed, out of memory) or was killed by the
    watchdog; ``cause`` says which, for the run's event."""

    def __init__(self, cause: str) -> None:
        super().__init__(cause)
        self.cause = cause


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


# --- the server's side --------------------------------------------------------------------
def _context() -> Any:
    ctx = mp.get_context("forkserver")
    # the fork server imports the engine once; each engine process forks from it
    ctx.set_forkserver_preload(["covcon.sim", "covcon.server.runs._engine"])
    return ctx


class Engine:
    """The server's handle on one run's engine process (used by the run's worker thread
    only; ``interrupt`` may be set from any thread). Raises what the engine raised
    (``ValueError`` for a rejected edit, :class:`RemoteError` otherwise) or
    :class:`EngineDied`."""

    def __init__(self, scenario: sim.Scenario, seed: int, threads: int | None = None,
                 watchdog: float | None = None) -> None:
        ctx = _context()
        self.watchdog = WATCHDOG_S if watchdog is None else watchdog
        self.interrupt = ctx.Event()
        #: numba compilations in progress in the engine (written there, read here)
        self.compiling = ctx.Value("i", 0, lock=False)
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_serve, name="covcon-engine", daemon=True,
            args=(child, self.interrupt, scenario.model_dump(mode="json", by_alias=True),
                  seed, threads, self.compiling))
        self.process.start()
        child.close()
        self._pending, self._sent = True, time.monotonic()  # (its first view comes)
        self._stashed: Any = None  # a reply taken early by call(), for take()
        self.view: EngineView = self._reply()

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def send(self, *msg: Any) -> None:
        """Send a request without waiting for its reply (:meth:`ready`, :meth:`take`)."""
        if not self.process.is_alive():
            raise self._died()
        assert not self._pending, "one request at a time"
        try:
            self._conn.send(msg)
        except (BrokenPipeError, OSError):
            raise self._died() from None
        self._pending, self._sent = True, time.monotonic()

    def ready(self, timeout: float) -> bool:
        """The reply to the request sent has come (or was taken by a :meth:`call`), waiting
        up to ``timeout`` s; :class:`EngineDied` when the process is gone or the request
        took longer than the watchdog allows (the process is then killed)."""
        return self._stashed is not None or self._wait(timeout)

    def _wait(self, timeout: float) -> bool:
        try:
            if self._conn.poll(timeout):
                return True
        except (EOFError, OSError):
            raise self._died() from None
        if not self.process.is_alive() and not self._conn.poll(0):
            raise self._died()
        if self.compiling.value > 0:  # compiling is not hanging: the watchdog starts again
            self._sent = time.monotonic()
        elif time.monotonic() - self._sent > self.watchdog:
            self.kill()
            raise EngineDied(f"engine process killed by the watchdog: a request took over "
                             f"{self.watchdog:g} s")
        return False

    def take(self) -> Any:
        """The reply to the request sent (waiting for it)."""
        if self._stashed is not None:
            out, self._stashed = self._stashed, None
            return out
        return self._reply()

    def call(self, *msg: Any) -> Any:
        """A request and its reply. A request still in flight (a batch, while its worker
        serves a command that needs the engine) is answered first; its reply is kept for
        :meth:`take`."""
        if self._pending:
            self._stashed = self._reply()
        self.send(*msg)
        return self._reply()

    def _reply(self) -> Any:
        while not self._wait(0.05):
            pass
        try:
            status, out = self._conn.recv()
        except (EOFError, OSError):
            raise self._died() from None
        self._pending = False
        if status == "error":
            kind, msg, tb = out
            raise (ValueError(msg) if kind in ("ValueError", "ValidationError")
                   else RemoteError(f"{kind}: {msg}", tb))
        if isinstance(out, EngineView):
            self.view = out
        elif isinstance(out, tuple) and out and isinstance(out[-1], EngineView):
            self.view = out[-1]
        return out

    @property
    def pending(self) -> bool:
        return self._pending

    def _died(self) -> EngineDied:
        self.process.join(timeout=2.0)
        code = self.process.exitcode
        if code is None:
            self.kill()
            return EngineDied("engine process stopped answering")
        if code < 0:
            name = signal.Signals(-code).name
            why = " (out of memory?)" if -code == signal.SIGKILL else ""
            return EngineDied(f"engine process ended by {name}{why}")
        return EngineDied(f"engine process exited with code {code}")

    def check(self) -> None:
        """:class:`EngineDied` if the process is gone (an idle run notices it so)."""
        if not self.process.is_alive():
            raise self._died()

    def inject_fault(self, kind: str, arg: float = 0.0) -> None:
        """Tests only (call it on the run's worker, ``run.submit``): ``"hang"`` makes the
        next step never end, ``"sleep"`` the next step ``arg`` s longer, ``"slow"`` every
        step and edit, ``"raise"`` the next step raise, ``"crash"`` kills the process at once (as a
        segfault or the kernel's OOM killer would)."""
        if kind == "crash":
            self.send("fault", kind, arg)
            self.process.join(timeout=10.0)
            return
        self.call("fault", kind, arg)

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout=5.0)

    def close(self) -> None:
        """End the process (politely, then for sure)."""
        if self.process.is_alive() and not self._pending:
            try:
                self._conn.send(("close",))
            except OSError:
                pass
            self.process.join(timeout=2.0)
        self.kill()
        self._conn.close()


class RemoteError(RuntimeError):
    """An error the engine raised (its traceback in ``remote_traceback``)."""

    def __init__(self, msg: str, tb: str) -> None:
        super().__init__(msg)
        self.remote_traceback = tb
