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

    def track(self, runner: sim.Runner | None, epoch: int, density: sim.Density) -> int:
        """The version now: a coverage run's ``density`` (a new object: edited peaks, a
        scheduled density, a reset), a mission's newest maps (the search team's, version
        ``search.k``; a reset starts a new ``epoch``); an ended run's (no runner) stays."""
        seen = self._seen
        key: Any
        source: Any
        if isinstance(runner, sim.MissionRunner):
            m = runner.mission
            key, source = (epoch, int(m.search.k)), (m, runner.mission_params)
        elif runner is None:
            return 0 if seen is None else seen[1]
        else:
            key = source = density
        if seen is None or not (seen[0] is key or seen[0] == key):
            seen = self._seen = (key, 1 if seen is None else seen[1] + 1, source)
        return seen[1]

    def density(self, fallback: sim.Density) -> tuple[int, sim.Density]:
        """``(version, density)`` as last tracked (``fallback``, version 0, before)."""
        got = self._seen
        if got is None:
            return 0, fallback
        key, version, source = got
        if not isinstance(source, tuple):
            return version, source
        m, mp = source
        dens = m.priority.get(key[1])
        if dens is None:  # priorities are built only for the maps a service vehicle holds
            from covcon.sim.search import map_priority

            dens = map_priority(m.search.maps, mp.sigma, mp.normalisation)
        return version, dens
