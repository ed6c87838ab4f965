"""The run's step cache (``sim.StepCache``): steps with one give the states of steps without
one, to the bit, and the frozen ``Params`` hold no cache of their own."""

from dataclasses import fields
from functools import cached_property

import numpy as np

from covcon import sim
from covcon.sim import AgentParams, Gains, Params, initial_state, step

FIELD = sim.Field.rectangle(0, 0, 10, 10)
MIX = sim.GaussianMixture([(2, 2), (8, 8), (3, 8)], sigma=1.2)
#: what Params may keep: pure functions of its frozen fields, never filled by a step
DERIVED = {"index", "delay_steps", "agent_ranges", "arrays"}


def team(n=12, kind="gv", faulty=(), seed=0, **kw):
    rng = np.random.default_rng(seed)
    m = sim.make_model("double", v_max=2.0)
    agents = tuple(AgentParams(id=f"a{i}", model=m, faulty=i in faulty,
                               delay=0.3 if i in faulty else 0.0,
                               alpha=float(rng.uniform(0.5, 2.0)), gains=Gains(k1=3, k2=2))
                   for i in range(n))
    params = Params(field=FIELD, density=MIX, agents=agents, dt=0.1, kind=kind, **kw)
    return params, initial_state(params, rng.uniform(1, 9, (n, 2)))


def faulty_links():
    """30 % faulty agents (lone views, filled from the history) and a delayed link."""
    params, s = team(kind="gmw", faulty=(1, 4, 7, 10), cost="weighted")
    return params.with_link("a0", "a3", 0.5), s


def heard():
    """The 'heard' reading of a comm range: agents hold the others where they heard them."""
    return team(kind="gv", comm_range=4.0, limited="heard", seed=1)


def states(params, s, steps, cache):
    out = []
    for _ in range(steps):
        s = step(s, None, params, cache=cache)
        out.append(s)
    return out


def assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.positions, y.positions)
        assert np.array_equal(x.velocities, y.velocities)
        assert x.last.metrics == y.last.metrics


def test_steps_with_a_cache_equal_steps_without_one():
    for scenario in (faulty_links, heard):
        params, s = scenario()
        assert_same(states(params, s, 30, None), states(params, s, 30, sim.StepCache()))


def test_a_cache_serves_only_the_params_it_was_filled_under():
    params, s = faulty_links()
    cache = sim.StepCache()
    s = states(params, s, 8, cache)[-1]
    # another object with equal fields, then other delays, each stepped with the same cache
    for edited in (params.with_agent("a2", alpha=params.agents[2].alpha),
                   params.with_agent("a2", faulty=True, delay=0.2)):
        assert_same(states(edited, s, 5, None), states(edited, s, 5, cache))


def test_params_hold_no_cache_of_their_own():
    assert {k for k, v in vars(Params).items() if isinstance(v, cached_property)} == DERIVED
    params, s = faulty_links()
    states(params, s, 6, sim.StepCache())
    held = set(vars(params)) - {f.name for f in fields(Params)}
    assert held <= DERIVED
    before = {k: vars(params)[k] for k in held}
    states(params, s, 6, sim.StepCache())
    assert all(vars(params)[k] is v for k, v in before.items())  # nothing re-filled


def test_a_team_at_rest_is_observed_without_a_partition(monkeypatch):
    """The same positions, history and params (a team at rest, a recorded pose seen again)
    get the views the cache holds, to the bit and without a partition; a move of one ulp,
    or other params, partitions again."""
    import covcon.sim._views as views_mod

    calls = []
    real = views_mod._solve_views
    monkeypatch.setattr(views_mod, "_solve_views", lambda *a: calls.append(1) or real(*a))
    for params, s in (faulty_links(), heard(), team(kind="mw", seed=3)):
        cache = sim.StepCache()
        s = states(params, s, 4, cache)[-1]
        calls.clear()
        first = sim.observe(s, params, cache=cache)
        again = sim.observe(s, params, cache=cache)
        assert len(calls) == 1
        fresh = sim.observe(s, params)  # (no cache)
        for a, b in ((first, again), (first, fresh)):
            assert np.array_equal(a.centroid, b.centroid) and np.array_equal(a.mass, b.mass)
            assert a.metrics == b.metrics
        with np.testing.assert_raises(ValueError):  # shared: nobody may change it in place
            again.centroid[0, 0] = 0.0
        p = s.positions.copy()
        p[0, 0] = np.nextafter(p[0, 0], np.inf)
        calls.clear()
        moved = sim.observe(sim.with_poses(s, p, t=s.t, k=s.k), params, cache=cache)
        assert len(calls) == 1
        assert np.array_equal(moved.centroid,
                              sim.observe(sim.with_poses(s, p, t=s.t, k=s.k), params).centroid)
        calls.clear()
        sim.observe(s, params.with_agent("a1", alpha=params.agents[1].alpha), cache=cache)
        assert len(calls) == 1
