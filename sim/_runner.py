"""One run of a scenario, one step at a time: the loop that headless runs (:func:`sim.simulate`,
and so sweeps) and the live server share.

A runner is built from ``(scenario, seed)`` (:func:`make_runner`: a :class:`MissionRunner`
for a scenario with a ``search`` section, else a :class:`CoverageRunner`) and owns the
run's params, state and random generator. :meth:`Runner.advance` takes one step of dt:

1. the scenario's scheduled events due at t_k (``event.t <= t_k``) replace the
   operator-editable params (:func:`sim.apply_event`);
2. coverage: one engine step (:func:`sim.step`, Algorithms 1 and 2: each agent builds its
   cell from what it has heard [2.1, 3.3, 4.3, 4.9], applies its law [2.16, 2.21, 3.11,
   4.5, 4.11, 5.7] and its model integrates to t_k+1); a mission first searches (DP
   [6.2]-[6.4], Bayes update 6.3.1) and pushes maps (A8), then covers with each service
   vehicle's priority [6.7] under law [6.8] (:func:`sim.mission.mission_step`);
3. it returns the :class:`Frame` of t_k: the observation that step acted on and its
   metrics (a headless run records exactly these).

Between steps a caller may observe the state now (:meth:`Runner.observe`, cached: the next
coverage step reuses that observation when neither state nor params changed, so a live loop
that publishes every state still computes one partition per step) and replace the params
(:meth:`Runner.edit`, validated by observing under them first).

A live loop, per step: ``runner.advance(inputs)``, then take the newest external poses,
``runner.observe(inputs)`` and ``runner.metrics``. A headless run: ``advance()`` until
``done``, then ``apply_events()`` (those due at t_final) and ``frame()``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ._build import apply_event, build, build_mission, horizon
from ._engine import METRICS, Inputs, Observation, Params, SimState, StepCache, observe, step
from ._mission import (
    MISSION_METRICS,
    MissionParams,
    MissionState,
    engine_params,
    mission_metrics,
    mission_step,
)
from ._scenario import EventSpec, Scenario
from ._search import SearchState, lookahead_paths

__all__ = ["CoverageRunner", "Frame", "MissionRunner", "Runner", "SearchView", "make_runner"]

_EVENT_SLACK_S = 1e-9  # an event is due at the first step with t_k >= event.t - slack

MapLayer = tuple[np.ndarray, tuple[float, float, float, float]]


@dataclass(frozen=True, eq=False)
class Frame:
    """What a run saw at one instant t_k.

    state: the (service vehicles') coverage state at t_k. observation: its observation,
    :class:`sim.Observation` (positions ``(N, 2)`` m, centroids ``(N, 2)`` m, masses
    ``(N,)``, commands ``(N, 2)``): the one a step acted on, or the current one. metrics:
    name -> value, :data:`sim.METRICS` and for a mission :data:`sim.mission.MISSION_METRICS`.
    events: the scheduled events applied at t_k just before the step (empty otherwise).
    search, versions: a mission's search state (after that step's search phase) and the
    map version ``(N,)`` each service vehicle held; None for a coverage run.
    """

    state: SimState
    observation: Observation
    metrics: Mapping[str, float]
    events: tuple[EventSpec, ...] = ()
    search: SearchState | None = None
    versions: np.ndarray | None = None

    @property
    def t(self) -> float:
        """t_k, s."""
        return self.state.t

    @property
    def step(self) -> int:
        """k."""
        return self.state.k


@dataclass(frozen=True, eq=False)
class SearchView:
    """A mission's search side now (for display).

    positions ``(V, 2)`` m and headings ``(V,)`` rad of the search vehicles; plans
    ``(V, T + 1, 2)`` m: each vehicle's best look-ahead path [6.2] from where it is (None
    while the search has not started or is disabled); found ``(n,)`` bool: the real targets
    detected (latched); targets ``(n, 2)`` m and regions ``(n, 4)`` m ``(x0, y0, x1, y1)``:
    the truth and the a-priori rectangles; version: the search team's map version (search
    steps taken); versions ``(N,)``: the version each service vehicle holds; started:
    ``t >= search.start_delay``.
    """

    positions: np.ndarray
    headings: np.ndarray
    plans: np.ndarray | None
    found: np.ndarray
    targets: np.ndarray
    regions: np.ndarray
    version: int
    versions: np.ndarray
    started: bool


@dataclass(frozen=True, eq=False)
class _Seen:
    """An observation of ``state`` under ``engine`` params with ``inputs``, and its metrics."""

    state: SimState
    engine: Params
    inputs: Inputs | None
    observation: Observation
    metrics: Mapping[str, float]


class Runner(ABC):
    """One run of a scenario: params, state, generator, and the loop that steps them.

    Read access: ``scenario``; ``seed`` (the run's); ``rng``; ``params`` (operator-editable:
    for a mission the service vehicles' coverage params); ``engine_params`` (what the engine
    steps with: for a mission ``params`` with the exact priority as ``density`` and the
    maps' priorities as ``densities``); ``state``; ``t`` (s) and ``step`` (k);
    ``t_final`` (s) and ``n_steps`` (whole steps of dt to reach it); ``done``;
    ``metrics``; ``metric_names``; ``is_mission``.
    """

    is_mission: ClassVar[bool]
    metric_names: ClassVar[tuple[str, ...]]

    def __init__(self, scenario: Scenario, seed: int, params: Params,
                 rng: np.random.Generator, t_final: float | None) -> None:
        self.scenario = scenario
        self.seed = seed
        self.rng = rng
        self._params = params
        self.t_final, self.n_steps = horizon(scenario, t_final, params.dt)
        self._events = sorted(scenario.events, key=lambda e: e.t)
        self._next_event = 0
        self._seen: _Seen | None = None
        # what the engine reuses between steps; it serves only the params it was filled
        # under, so events and edits (new params objects) need nothing here
        self._cache = StepCache()

    # --- read access ------------------------------------------------------------------------
    @property
    @abstractmethod
    def state(self) -> SimState:
        """The (service vehicles') coverage state now."""

    @property
    def params(self) -> Params:
        return self._params

    @property
    @abstractmethod
    def engine_params(self) -> Params:
        """The params the engine steps and observes with now."""

    @property
    def t(self) -> float:
        return self.state.t

    @property
    def step(self) -> int:
        return self.state.k

    @property
    def done(self) -> bool:
        """The run has taken its ``n_steps`` steps (t = t_final, or the last whole step of
        dt before it)."""
        return self.step >= self.n_steps

    @property
    def metrics(self) -> Mapping[str, float]:
        """The metrics of the latest observation of the state now (observed without inputs
        if there is none)."""
        seen = self._seen
        if seen is not None and seen.state is self.state and seen.engine is self.engine_params:
            return seen.metrics
        return self._observed(None).metrics

    def map_layer(self) -> MapLayer | None:
        """A mission's probability maps summed over the real targets ``(ny, nx)`` with their
        extent ``(x0, y0, x1, y1)`` m; None for a coverage run."""
        return None

    def search_view(self) -> SearchView | None:
        """A mission's search side now; None for a coverage run."""
        return None

    # --- the loop -------------------------------------------------------------------------
    def observe(self, inputs: Inputs | None = None) -> Observation:
        """The state now observed under the current params (:func:`sim.observe`), with
        ``inputs`` (external poses); cached until state, params or inputs change."""
        return self._observed(inputs).observation

    def frame(self, inputs: Inputs | None = None) -> Frame:
        """The instant now as a :class:`Frame` (the observation of :meth:`observe`)."""
        seen = self._observed(inputs)
        return self._frame(seen.observation, seen.metrics)

    def apply_events(self) -> tuple[EventSpec, ...]:
        """Apply the scheduled events due now (``event.t <= t``) to the params, in time
        order; returns them. :meth:`advance` does this first."""
        due = []
        while (self._next_event < len(self._events)
               and self._events[self._next_event].t <= self.t + _EVENT_SLACK_S):
            due.append(self._events[self._next_event])
            self._next_event += 1
        params = self._params
        for ev in due:
            params = apply_event(params, ev)
        if due:
            self._set_params(params)
        return tuple(due)

    def advance(self, inputs: Inputs | None = None) -> Frame:
        """Apply the events due at t_k, take one step of dt with ``inputs`` (poses of the
        external agents), return the :class:`Frame` of t_k that the step acted on."""
        return self._advance(inputs, self.apply_events())

    def edit(self, params: Params, inputs: Inputs | None = None) -> Observation:
        """Replace the operator-editable params (for a mission: the service vehicles'
        coverage params) once the engine accepts them: the state is observed under them
        first, and ValueError (nothing changed) when the engine rejects them. Returns that
        observation (now the cached one)."""
        engine = self._engine_for(params)
        try:
            obs = observe(self.state, engine, inputs, self._cache)
            metrics = self._metrics(obs, engine)
        except KeyError as exc:  # an agent the state or the maps do not know
            raise ValueError(str(exc)) from exc
        self._set_params(params, engine)
        self._seen = _Seen(self.state, engine, inputs, obs, metrics)
        return obs

    def adopt(self, params: Params) -> None:
        """Swap in params that the engine accepted before (a recorded edit, replayed),
        without observing under them first as :meth:`edit` does; the next
        :meth:`observe` is under them."""
        self._set_params(params, self._engine_for(params))
        self._seen = None

    # --- what the two kinds of run do differently --------------------------------------------
    @abstractmethod
    def _engine_for(self, params: Params) -> Params:
        """The engine params for operator params ``params`` in the state now."""

    @abstractmethod
    def _set_params(self, params: Params, engine: Params | None = None) -> None:
        """Swap in ``params`` (``engine``: their engine params, if already built)."""

    @abstractmethod
    def _metrics(self, obs: Observation, engine: Params) -> dict[str, float]:
        """All metrics of the state now observed as ``obs`` under ``engine``."""

    @abstractmethod
    def _advance(self, inputs: Inputs | None, events: tuple[EventSpec, ...]) -> Frame:
        """One step from the state now; the Frame of the instant it left."""

    @abstractmethod
    def _frame(self, obs: Observation, metrics: Mapping[str, float]) -> Frame:
        """The instant now observed as ``obs``."""

    def _observed(self, inputs: Inputs | None) -> _Seen:
        engine = self.engine_params
        seen = self._seen
        if (seen is None or seen.state is not self.state or seen.engine is not engine
                or seen.inputs != inputs):
            obs = observe(self.state, engine, inputs, self._cache)
            seen = self._seen = _Seen(self.state, engine, inputs, obs,
                                      self._metrics(obs, engine))
        return seen


class CoverageRunner(Runner):
    """A coverage run (no ``search`` section): the engine alone on the scenario's params."""

    is_mission = False
    metric_names = METRICS

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 t_final: float | None = None) -> None:
        run_seed = scenario.seed if seed is None else int(seed)
        params, self._state, rng = build(scenario, run_seed)
        super().__init__(scenario, run_seed, params, rng, t_final)

    @property
    def state(self) -> SimState:
        return self._state

    @property
    def engine_params(self) -> Params:
        return self._params

    def _engine_for(self, params: Params) -> Params:
        return params

    def stand(self, state: SimState) -> None:
        """Stand at ``state`` (this run's team at a later instant, a recorded one:
        :func:`sim.with_poses`) without stepping: the scheduled events that the steps to it
        applied (those due by the start of its step) are applied now. The operator's edits
        are the caller's (:meth:`edit`)."""
        if state.ids != self._state.ids:
            raise ValueError("stand needs the run's own team")
        if state.k < self._state.k:
            raise ValueError(f"stand goes forward only (at step {self._state.k}, asked "
                             f"{state.k})")
        self._state = state
        if state.k == 0:
            return
        last = state.t - self._params.dt  # when the step to it began
        params = self._params
        while (self._next_event < len(self._events)
               and self._events[self._next_event].t <= last + _EVENT_SLACK_S):
            params = apply_event(params, self._events[self._next_event])
            self._next_event += 1
        if params is not self._params:
            self._set_params(params)

    def _set_params(self, params: Params, engine: Params | None = None) -> None:
        self._params = params

    def _metrics(self, obs: Observation, engine: Params) -> dict[str, float]:
        return dict(obs.metrics)

    def _advance(self, inputs: Inputs | None, events: tuple[EventSpec, ...]) -> Frame:
        seen, prev = self._seen, self._state
        # the observation of this very state and params, if one was taken (sim.step checks
        # that it is of this instant and these positions)
        reuse = (seen.observation if seen is not None and seen.state is prev
                 and seen.engine is self._params else None)
        self._state = step(prev, inputs, self._params, self.rng, observation=reuse,
                           cache=self._cache)
        obs = self._state.last
        assert obs is not None  # a step always records what it acted on
        return Frame(state=prev, observation=obs, metrics=dict(obs.metrics), events=events)

    def _frame(self, obs: Observation, metrics: Mapping[str, float]) -> Frame:
        return Frame(state=self._state, observation=obs, metrics=metrics)


class MissionRunner(Runner):
    """A chapter 6 mission (a ``search`` section): search vehicles, map pushes and the
    service vehicles' coverage (:mod:`sim.mission`).

    ``mission``: the :class:`sim.mission.MissionState` now; ``mission_params``: the
    :class:`sim.mission.MissionParams` (fixed for the run; the operator edits ``params``).
    Frames carry the search state and map versions; metrics add
    :data:`sim.mission.MISSION_METRICS` (the engine's ``H`` is ``H_exact``).
    """

    is_mission = True
    metric_names = (*METRICS, *MISSION_METRICS)

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 t_final: float | None = None) -> None:
        run_seed = scenario.seed if seed is None else int(seed)
        self._mp, self._mission, rng = build_mission(scenario, run_seed)
        # engine params per (mission state, params) pair: built once, so caches hold
        self._engine: tuple[MissionState, Params, Params] | None = None
        self._plans: tuple[int, np.ndarray] | None = None  # one DP per search version
        super().__init__(scenario, run_seed, self._mp.coverage, rng, t_final)

    @property
    def mission(self) -> MissionState:
        return self._mission

    @property
    def mission_params(self) -> MissionParams:
        return self._mp

    @property
    def state(self) -> SimState:
        return self._mission.coverage

    @property
    def engine_params(self) -> Params:
        e = self._engine
        if e is None or e[0] is not self._mission or e[1] is not self._params:
            e = self._engine = (self._mission, self._params, self._engine_for(self._params))
        return e[2]

    def map_layer(self) -> MapLayer | None:
        maps = self._mission.search.maps
        return maps.p[:maps.n_targets].sum(axis=0), maps.grid.bounds  # (a tuple already)

    def search_view(self) -> SearchView:
        s, mp = self._mission.search, self._mp
        started = self.step >= mp.start_step
        plans = None
        if mp.enabled and started:
            if self._plans is None or self._plans[0] != s.k:
                self._plans = (s.k, lookahead_paths(s, mp.search, mp.table))
            plans = self._plans[1]
        return SearchView(positions=s.positions, headings=s.headings, plans=plans,
                          found=s.found, targets=mp.targets, regions=mp.regions,
                          version=int(s.k), versions=self._mission.versions, started=started)

    def _engine_for(self, params: Params) -> Params:
        return engine_params(self._mission, self._mp, params)

    def _set_params(self, params: Params, engine: Params | None = None) -> None:
        self._params = params
        self._engine = None if engine is None else (self._mission, params, engine)

    def _metrics(self, obs: Observation, engine: Params) -> dict[str, float]:
        return {**obs.metrics, **mission_metrics(self._mission, self._mp, engine, obs)}

    def _advance(self, inputs: Inputs | None, events: tuple[EventSpec, ...]) -> Frame:
        prev = self._mission
        new = self._mission = mission_step(prev, self._mp, self.rng, self._params, inputs,
                                           self._cache)
        obs = new.coverage.last
        assert obs is not None  # a step always records what it acted on
        # t_k as the step used it: the search and maps after its search and push phases
        return Frame(state=prev.coverage, observation=obs,
                     metrics={**obs.metrics, **new.last_metrics}, events=events,
                     search=new.search, versions=new.versions)

    def _frame(self, obs: Observation, metrics: Mapping[str, float]) -> Frame:
        m = self._mission
        return Frame(state=m.coverage, observation=obs, metrics=metrics, search=m.search,
                     versions=m.versions)


def make_runner(scenario: Scenario, seed: int | None = None,
                t_final: float | None = None) -> Runner:
    """A runner of ``scenario`` (a :class:`MissionRunner` when it has a ``search`` section,
    else a :class:`CoverageRunner`). ``seed`` overrides the scenario's; ``t_final`` s its
    horizon (ScenarioError when the scenario does not build or t_final is not > 0)."""
    cls = MissionRunner if scenario.search is not None else CoverageRunner
    return cls(scenario, seed, t_final)
