"""The 'heard' reading of a communication range (``Params.limited = "heard"``, docs/model.md A5):
every agent keeps the last position it heard of every other; agents in range of each other
(directly or over a chain) share what they know, newest first."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from covcon import sim
from covcon.sim import AgentParams, Gains, Params, initial_state, observe, step

FIELD = sim.Field.rectangle(0, 0, 20, 10)
MIX = sim.GaussianMixture([(4, 5), (16, 5)], sigma=2.0)


def team(p, kind="voronoi", comm_range=None, limited="heard", ranges=None, v_max=2.0):
    m = sim.make_model("single", v_max=v_max)
    agents = tuple(AgentParams(id=f"a{i}", model=m, gains=Gains(k1=1.0, k2=1.0),
                               comm_range=None if ranges is None else ranges[i])
                   for i in range(len(p)))
    params = Params(field=FIELD, density=MIX, agents=agents, dt=0.1, kind=kind,
                    comm_range=comm_range, limited=limited, resolution=128)
    return params, initial_state(params, np.asarray(p, dtype=float))


def moved(state, params, p):
    """``state`` with the agents put at ``p`` (as external poses would)."""
    poses = {a.id: sim.Pose(p=tuple(q)) for a, q in zip(params.agents, p, strict=True)}
    ext = replace(params, agents=tuple(replace(a, external=True) for a in params.agents))
    return step(state, sim.Inputs(poses=poses), ext)


def test_a_range_beyond_the_field_is_no_limit():
    rng = np.random.default_rng(4)
    p = rng.uniform(1, 9, (7, 2))
    free, s_free = team(p, comm_range=None, limited="clip")
    heard, s_heard = team(p, comm_range=50.0)
    for _ in range(15):
        s_free, s_heard = step(s_free, None, free), step(s_heard, None, heard)
    np.testing.assert_array_equal(s_free.positions, s_heard.positions)
    # H to rounding: with a range set it is summed without the cells (sim.coverage_cost)
    assert s_heard.last.metrics["H"] == pytest.approx(s_free.last.metrics["H"], rel=1e-12)
    np.testing.assert_array_equal(s_heard.heard_k, s_heard.k - 1)  # everyone fresh


def test_out_of_range_agents_are_held_where_they_were_last_heard():
    params, s = team([[2, 5], [18, 5], [10, 9]], comm_range=3.0)
    s = step(s, None, params)  # everyone starts knowing every start position
    s = moved(s, params, [[3, 5], [17, 5], [10, 8]])
    s = moved(s, params, [[4, 5], [16, 5], [10, 7]])
    obs = observe(s, params)
    np.testing.assert_array_equal(obs.heard[0, 0], [4, 5])       # itself: exact
    np.testing.assert_array_equal(obs.heard[0, 1], [18, 5])      # never heard since t = 0
    assert obs.heard_k[0, 1] == 0 and obs.heard_k[0, 0] == s.k
    # agent 0's cell is built from that stale view, not from the truth
    stale = sim.partition(np.array([[4, 5], [18, 5], [10, 9]]), FIELD, MIX, resolution=128)
    np.testing.assert_allclose(obs.centroid[0], stale.centroid[0], rtol=1e-12)
    truth = sim.partition(obs.positions, FIELD, MIX, resolution=128)
    assert not np.allclose(obs.centroid[0], truth.centroid[0])


def test_news_travels_over_chains_and_the_newest_wins():
    # 0 - 1 - 2 a chain within range 6; 3 far away
    params, s = team([[2, 5], [7, 5], [12, 5], [19, 1]], comm_range=6.0)
    obs = observe(step(s, None, params), params)
    np.testing.assert_array_equal(obs.heard[0, 2], obs.positions[2])  # over agent 1
    # agent 2 meets agent 3 (its news of 3 is newest), then 2 rejoins 0 through 1
    s = step(s, None, params)
    s = moved(s, params, [[2, 5], [7, 5], [17, 2], [19, 1]])  # 2 leaves 1, meets 3
    s = moved(s, params, [[2, 5], [7, 5], [17, 2], [19.5, 1]])
    s = moved(s, params, [[2, 5], [7, 5], [12, 5], [19.5, 1.5]])  # 2 back; 3 moved since
    obs = observe(s, params)
    np.testing.assert_array_equal(obs.heard[0, 3], [19.5, 1])  # what 2 heard last of 3
    assert obs.heard_k[0, 3] == 2  # the step 2 heard it at
    np.testing.assert_array_equal(obs.heard[3, 0], [2, 5])


def test_guaranteed_cells_hold_stale_agents_as_growing_discs():
    params, s = team([[2, 5], [18, 5]], kind="gv", comm_range=3.0, v_max=2.0)
    for _ in range(4):
        s = step(s, None, params)
    obs = observe(s, params)
    age = s.k - obs.heard_k
    np.testing.assert_allclose(obs.radius, age * params.dt * 2.0)
    assert obs.radius[0, 1] == pytest.approx(0.8) and obs.radius[0, 0] == 0.0


def test_agents_with_ranges_of_their_own_link_within_the_smaller():
    params, s = team([[2, 5], [7, 5]], comm_range=None, ranges=[6.0, 4.0])
    s = step(s, None, params)
    s = moved(s, params, [[2, 5], [7, 5]])
    assert observe(s, params).heard_k[0, 1] == 0      # 5 m apart: 4 m is the link's range
    s = moved(s, params, [[2, 5], [5.5, 5]])
    assert observe(s, params).heard_k[0, 1] == s.k     # 3.5 m: in range


def test_runs_are_deterministic_and_a_scenario_can_ask_for_it():
    sc = sim.load_preset("ch6-sim-range75").with_overrides({"partition.limited": "heard"})
    a = sim.simulate(sc, seed=3, t_final=20.0)
    b = sim.simulate(sc, seed=3, t_final=20.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    clip = sim.simulate(sim.load_preset("ch6-sim-range75").with_overrides(
        {"partition.limited": "clip"}), seed=3, t_final=20.0)
    assert not np.array_equal(a.positions, clip.positions)
    with pytest.raises(sim.ScenarioError, match="limited"):
        sim.load_preset("ch6-sim-range75").with_overrides({"partition.limited": "gossip"})
