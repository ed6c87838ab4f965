"""A live run's priority as drawn (the heat map's ``density_version``): a coverage run's
density, or a chapter 6 mission's priority of its newest probability maps [6.7]."""

from __future__ import annotations

from typing import Any

from covcon import sim

__all__ = ["Priority"]


class Priority:
    """The priority's key, version and source; ``version`` counts its changes over the run's
    life (resets included). Tracked on the run's worker, read from any thread."""

    def __init__(self) -> None:
        self._seen: tuple[Any, int, Any] | None = None  # (key, version, source)

    def track(self, key: Any, source: sim.Density | None) -> int:
        """The version now: a new ``key`` is a new version (a coverage run's density, a new
        object: edited peaks, a scheduled density, a reset; a mission's ``(epoch,
        search.k)``) with its density ``source``; None (an ended run): it stays."""
        seen = self._seen
        if source is None:
            return 0 if seen is None else seen[1]
        if seen is None or not (seen[0] is key or seen[0] == key):
            seen = self._seen = (key, 1 if seen is None else seen[1] + 1, source)
        return seen[1]

    def density(self, fallback: sim.Density) -> tuple[int, sim.Density]:
        """``(version, density)`` as last tracked (``fallback``, version 0, before)."""
        got = self._seen
        return (0, fallback) if got is None else (got[1], got[2])
