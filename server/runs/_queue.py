"""One run's command queue: commands are queued from any thread (REST handlers, the event
loop, the 3D view, the Zenoh bridge) and served by the run's worker between its steps.

A command the worker has not taken within ``COMMAND_TIMEOUT`` is cancelled, never executed
late (:class:`Busy`, HTTP 503). A *quick* command (one that does not need the engine: pause,
stop, start, speed) is also served while the engine computes a batch, ahead of the others;
the others wait for the batch (which a queued command ends after its step in flight). Once
the worker has left (the run ended), commands run on their caller's thread, one at a time.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import CancelledError, Future
from concurrent.futures import TimeoutError as FutureTimeout
from contextlib import contextmanager
from typing import Any

from ._errors import Busy

__all__ = ["COMMAND_TIMEOUT", "CommandQueue"]

COMMAND_TIMEOUT = 5.0  #: s a command may wait for the worker before it is cancelled


class CommandQueue:
    """The commands of run ``name`` (its id, for messages)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._q: deque[tuple[Callable[[], Any], Future, bool]] = deque()  # (fn, fut, quick)
        self._lock = threading.Condition()  # the queue, and "worker ended"
        self._inline_lock = threading.Lock()  # commands of an ended run, one at a time
        self._ended = False
        #: called when a command is queued (the worker ends its engine's batch early)
        self.on_queue: Callable[[], None] | None = None

    # --- callers (any thread) ------------------------------------------------------------
    def submit(self, fn: Callable[[], Any], timeout: float | None = None,
               quick: bool = False) -> Any:
        """Run ``fn`` on the worker between steps (``quick``: also while the engine
        computes) and return its result (or raise).

        :class:`Busy` when the worker has not taken it within ``timeout`` s (default: the
        module's ``COMMAND_TIMEOUT``, read at each call so a test can shorten it): it is then
        cancelled and never runs. With no worker (an ended run) it runs on this thread."""
        timeout = COMMAND_TIMEOUT if timeout is None else timeout
        fut = self._enqueue(fn, quick)
        if fut is None:
            return self._inline(fn)
        try:
            return fut.result(timeout=timeout)
        except FutureTimeout:
            self._give_up(fut, timeout)
            return fut.result()  # taken at the last moment: it is running, never half-done
        except CancelledError:
            raise Busy(f"run {self.name} closed before the command ran") from None

    async def submit_async(self, fn: Callable[[], Any], timeout: float | None = None,
                           quick: bool = False) -> Any:
        """:meth:`submit` for the event loop: waiting holds no thread."""
        timeout = COMMAND_TIMEOUT if timeout is None else timeout
        fut = self._enqueue(fn, quick)
        if fut is None:
            return await asyncio.to_thread(self._inline, fn)
        waiting = asyncio.wrap_future(fut)
        try:
            return await asyncio.wait_for(asyncio.shield(waiting), timeout)
        except TimeoutError:
            self._give_up(fut, timeout)
            return await waiting
        except asyncio.CancelledError:
            fut.cancel()  # the request went away: never run it late
            raise

    def post(self, fn: Callable[[], Any]) -> None:
        """Queue ``fn`` behind the commands queued now, waiting for nothing: work a command
        already answered for (a hold's engine edit); dropped if the worker has ended."""
        self._enqueue(fn)

    def _enqueue(self, fn: Callable[[], Any], quick: bool = False) -> Future | None:
        """Queue ``fn`` for the worker; None when there is no worker."""
        with self._lock:
            if self._ended:
                return None
            fut: Future = Future()
            self._q.append((fn, fut, quick))
            self._lock.notify()
        if self.on_queue is not None:
            self.on_queue()
        return fut

    def _inline(self, fn: Callable[[], Any]) -> Any:
        with self._inline_lock:
            return fn()

    def _give_up(self, fut: Future, timeout: float) -> None:
        if fut.cancel():
            raise Busy(f"run {self.name} did not take the command within {timeout:g} s; "
                       f"it was cancelled") from None

    # --- the worker ----------------------------------------------------------------------
    def empty(self) -> bool:
        return not self._q

    def head_needs_engine(self) -> bool:
        """The next command to serve is one that needs the engine (not a quick one)."""
        with self._lock:
            return bool(self._q) and not self._q[0][2]

    def serve(self, until: float | None = None, stop: Callable[[], bool] = lambda: False,
              quick_only: bool = False, once: bool = False) -> None:
        """Run every queued command (``quick_only``: only the quick ones, the engine being
        busy; ``once``: only the next one); with ``until`` (monotonic s), first wait for one
        until then (returning after it, so the loop acts on what it changed at once).
        Returns early once ``stop()`` is true after a command."""
        while True:
            item = self._next(until, quick_only)
            if item is None:
                return
            fn, fut, _ = item
            if fut.set_running_or_notify_cancel():  # False: its caller gave up (503)
                try:
                    fut.set_result(fn())
                except BaseException as exc:  # the caller gets the error; the run goes on
                    fut.set_exception(exc)
            if once or stop():
                return
            if until is not None and not self._q:
                return

    def _next(self, until: float | None, quick_only: bool
              ) -> tuple[Callable[[], Any], Future, bool] | None:
        with self._lock:
            while True:
                for k, item in enumerate(self._q):
                    if item[2] or not quick_only:
                        del self._q[k]
                        return item
                wait = 0.0 if until is None else until - time.monotonic()
                if wait <= 0:
                    return None
                self._lock.wait(wait)

    @contextmanager
    def ending(self) -> Iterator[None]:
        """The worker leaves: later commands run on their caller's thread; inside the block
        (which should serve what is queued) none of them runs yet."""
        with self._lock:
            self._ended = True
        with self._inline_lock:
            yield

    @property
    def ended(self) -> bool:
        return self._ended

    def reopen(self) -> None:
        """A new worker serves the queue again (a reset of an ended run)."""
        with self._lock:
            self._ended = False
