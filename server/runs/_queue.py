"""One run's command queue: commands are queued from any thread (REST handlers, the event
loop, the 3D view, the Zenoh bridge) and served by the run's worker between its steps.

A command the worker has not taken within ``COMMAND_TIMEOUT`` is cancelled, never executed
late (:class:`Busy`, HTTP 503). Once the worker has left (the run ended), commands run on
their caller's thread, one at a time.
"""

from __future__ import annotations

import asyncio
import queue
import threading
import time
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
        self._q: queue.Queue[tuple[Callable[[], Any], Future]] = queue.Queue()
        self._lock = threading.Lock()  # orders "queue a command" against "worker ended"
        self._inline_lock = threading.Lock()  # commands of an ended run, one at a time
        self._ended = False

    # --- callers (any thread) ------------------------------------------------------------
    def submit(self, fn: Callable[[], Any], timeout: float | None = None) -> Any:
        """Run ``fn`` on the worker between steps and return its result (or raise).

        :class:`Busy` when the worker has not taken it within ``timeout`` s (default: the
        module's ``COMMAND_TIMEOUT``, read at each call so a test can shorten it): it is then
        cancelled and never runs. With no worker (an ended run) it runs on this thread."""
        timeout = COMMAND_TIMEOUT if timeout is None else timeout
        fut = self._enqueue(fn)
        if fut is None:
            return self._inline(fn)
        try:
            return fut.result(timeout=timeout)
        except FutureTimeout:
            self._give_up(fut, timeout)
            return fut.result()  # taken at the last moment: it is running, never half-done
        except CancelledError:
            raise Busy(f"run {self.name} closed before the command ran") from None

    async def submit_async(self, fn: Callable[[], Any], timeout: float | None = None) -> Any:
        """:meth:`submit` for the event loop: waiting holds no thread."""
        timeout = COMMAND_TIMEOUT if timeout is None else timeout
        fut = self._enqueue(fn)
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

    def _enqueue(self, fn: Callable[[], Any]) -> Future | None:
        """Queue ``fn`` for the worker; None when there is no worker."""
        with self._lock:
            if self._ended:
                return None
            fut: Future = Future()
            self._q.put((fn, fut))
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
        return self._q.empty()

    def serve(self, until: float | None = None,
              stop: Callable[[], bool] = lambda: False) -> None:
        """Run every queued command; with ``until`` (monotonic s), first wait for one until
        then (returning after it, so the loop acts on what it changed at once). Returns
        early once ``stop()`` is true after a command."""
        while True:
            wait = 0.0 if until is None else until - time.monotonic()
            try:
                fn, fut = self._q.get(timeout=wait) if wait > 0 else self._q.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():  # False: its caller gave up (503)
                try:
                    fut.set_result(fn())
                except BaseException as exc:  # the caller gets the error; the run goes on
                    fut.set_exception(exc)
            if stop():
                return
            if until is not None and self._q.empty():
                return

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
