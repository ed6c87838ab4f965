"""A live run's pace: when its next step is due at the speed asked for (simulated seconds
per wall second, or "max"), and the speed it achieves and how far behind it is."""

from __future__ import annotations

import time
from collections import deque

from ._snapshot import finite

__all__ = ["PACE_WINDOW_S", "Pace"]

PACE_WINDOW_S = 2.0  #: s of running over which the achieved speed is measured


class Pace:
    """The schedule of one run (its worker's only): ``next_tick`` is the monotonic s the
    next paced step is due."""

    def __init__(self, t: float) -> None:
        self.restart(t)

    def restart(self, t: float) -> None:
        """(Re)start the schedule at run time ``t``: at start, resume, reset and speed
        change."""
        now = time.monotonic()
        self.next_tick = now
        self._ref = (now, t)
        self._hist: deque[tuple[float, float]] = deque()

    def no_burst(self, now: float) -> None:
        """Far behind (the next step due over 1 s ago), the schedule restarts from ``now``
        instead of catching up in a burst (``lag_s`` still says how far)."""
        if self.next_tick < now - 1.0:
            self.next_tick = now

    def fields(self, running: bool, speed: float | str, t: float, stepping: int) -> dict:
        """The snapshot's pace at run time ``t``: asked and achieved speed, lag, steps a
        POST /step still has to take."""
        achieved, lag = self._measure(t, speed) if running else (None, 0.0)
        return {"speed": speed,
                "achieved_speed": None if achieved is None else finite(achieved),
                "lag_s": finite(lag) or 0.0, "stepping": stepping}

    def _measure(self, t: float, speed: float | str) -> tuple[float | None, float]:
        """``(achieved speed over PACE_WINDOW_S, lag_s)``."""
        now = time.monotonic()
        hist = self._hist
        hist.append((now, t))
        while len(hist) > 2 and now - hist[1][0] >= PACE_WINDOW_S:
            hist.popleft()
        w0, t0 = hist[0]
        achieved = (t - t0) / (now - w0) if now - w0 > 1e-3 else None
        if speed == "max":
            return achieved, 0.0
        ref_wall, ref_t = self._ref
        lag = (now - ref_wall) - (t - ref_t) / float(speed)
        return achieved, max(0.0, lag)
