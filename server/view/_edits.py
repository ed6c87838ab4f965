"""The view's one edit path: operator edits made in the view (controls, peak drags) applied
as run commands, in order, on one thread of their own.

An edit runs ``run.submit(lambda: fn(run))`` (the command on the run's worker), so it is
recorded as an event that every other operator, REST or view, sees; a rejected one is
reported through ``say`` and changes nothing. What the view writes into its own controls
while syncing them from the run is written ``quiet()``: no edit is sent back for it.

A ``read_only`` view applies no edit at all: when a token guards the REST edits (or the
server listens beyond loopback) the view, whose Viser server has no authentication, must
not be a way around it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

from ..runs import LiveRun

__all__ = ["Edit", "Edits"]

Edit = Callable[[LiveRun], Any]


class Edits:
    """Operator edits of live runs, applied one at a time off the caller's thread."""

    def __init__(self, say: Callable[[str], None], read_only: bool = False) -> None:
        self._say = say  # the outcome of each edit: "" or why it was rejected
        self.read_only = read_only
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="view-edit")
        self._local = threading.local()  # .quiet: this thread is writing, not the operator
        self._latest: tuple[LiveRun, Edit] | None = None
        self._latest_lock = threading.Lock()

    @contextmanager
    def quiet(self) -> Iterator[None]:
        """What this thread changes in here is the view's own doing: no edits come of it."""
        prev = self.is_quiet
        self._local.quiet = True
        try:
            yield
        finally:
            self._local.quiet = prev

    @property
    def is_quiet(self) -> bool:
        return getattr(self._local, "quiet", False)

    def submit(self, run: LiveRun | None, fn: Edit, quick: bool = False) -> None:
        """Queue ``fn(run)`` (``quick``: it needs no engine, see ``LiveRun.submit``; not for
        no run, nor from inside ``quiet()``, nor ever when read-only)."""
        if run is None or self.is_quiet or self.read_only:
            return
        self._pool.submit(self._apply, run, fn, quick)

    def submit_latest(self, run: LiveRun, fn: Edit) -> None:
        """Queue ``fn(run)`` in place of the one this queued that has not started yet (a
        drag sends many: the newest wins); nothing when read-only."""
        if self.read_only:
            return
        with self._latest_lock:
            queued = self._latest is not None
            self._latest = (run, fn)
        if not queued:
            self._pool.submit(self._apply_latest)

    def wait(self, timeout: float = 30.0) -> None:
        """Block until every edit queued so far has been applied."""
        self._pool.submit(lambda: None).result(timeout=timeout)

    def close(self) -> None:
        """Finish the edit running now; drop the rest."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    def _apply(self, run: LiveRun, fn: Edit, quick: bool = False) -> None:
        try:
            run.submit(lambda: fn(run), quick=quick)
            self._say("")
        except Exception as exc:  # the operator sees why; the view goes on
            self._say(f"{type(exc).__name__}: {exc}")

    def _apply_latest(self) -> None:
        with self._latest_lock:
            latest, self._latest = self._latest, None
        if latest is not None:
            self._apply(*latest)
