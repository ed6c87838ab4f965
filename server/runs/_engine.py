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

This module is the server's side (:class:`Engine`); the engine process's loop is
``_child.py``. An engine process dies with its server: its pipe closes (EOF ends its loop)
and, on Linux, the kernel sends it SIGKILL when its parent (the fork server, which exits
with the server) dies.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from multiprocessing.connection import wait as wait_any
from typing import Any

from covcon import sim

from ._child import EngineView as EngineView
from ._child import StepRecord as StepRecord
from ._child import _serve
from ._child import traj_rows as traj_rows

__all__ = ["WATCHDOG_S", "Engine", "EngineDied", "EngineView", "StepRecord", "traj_rows"]

WATCHDOG_S = 10.0  #: s a request may take before its engine process is killed


class EngineDied(RuntimeError):
    """The engine process is gone (crashed, killed, out of memory) or was killed by the
    watchdog; ``cause`` says which, for the run's event."""

    def __init__(self, cause: str) -> None:
        super().__init__(cause)
        self.cause = cause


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
        # a byte here wakes the worker's wait for a reply (a command queued: served at once,
        # not at the next look); the write end is any thread's (:meth:`wake`)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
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

    def wake(self) -> None:
        """End the worker's wait for a reply now (any thread): :meth:`ready` returns."""
        try:
            os.write(self._wake_w, b"w")
        except (BlockingIOError, OSError):  # (full: a wake is pending; closed: ended)
            pass

    def _wait(self, timeout: float) -> bool:
        try:
            ready = wait_any([self._conn, self._wake_r], timeout)
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)
            if self._conn in ready:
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
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass


class RemoteError(RuntimeError):
    """An error the engine raised (its traceback in ``remote_traceback``)."""

    def __init__(self, msg: str, tb: str) -> None:
        super().__init__(msg)
        self.remote_traceback = tb
