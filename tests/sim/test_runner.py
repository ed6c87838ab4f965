"""The run abstraction: one runner steps coverage runs and missions for headless and live
loops alike."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from covcon import sim

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _lab(**extra) -> sim.Scenario:
    return sim.load_preset("ch6-lab").with_overrides({"search.start_delay": 1.0, **extra})


def test_make_runner_picks_the_kind_of_run():
    cov = sim.make_runner(sim.load_preset("ch3-s1"), seed=4, t_final=1.0)
    mis = sim.make_runner(_lab(), seed=2)
    assert isinstance(cov, sim.CoverageRunner) and not cov.is_mission
    assert isinstance(mis, sim.MissionRunner) and mis.is_mission
    assert cov.seed == 4 and cov.t_final == 1.0 and cov.n_steps == 20
    assert cov.metric_names == sim.METRICS
    assert set(sim.METRICS) < set(mis.metric_names) and "H_exact" in mis.metric_names
    assert cov.map_layer() is None and cov.search_view() is None
    with pytest.raises(sim.ScenarioError, match="t_final"):
        sim.make_runner(sim.load_preset("ch3-s1"), t_final=0.0)


def test_a_live_loop_through_the_runner_is_the_headless_run():
    """advance, then observe the new state (reused by the next step): the states and
    metrics of `sim.simulate`, every step."""
    sc = sim.load_preset("ch4-s1")
    ref = sim.simulate(sc, seed=1, t_final=1.0)
    run = sim.make_runner(sc, seed=1, t_final=1.0)
    seen = [run.observe()]
    while not run.done:
        frame = run.advance()
        assert frame.observation is seen[-1]  # the step reused the cached observation
        seen.append(run.observe())
    assert run.step == ref.steps == 20
    np.testing.assert_array_equal([o.positions for o in seen], ref.positions)
    np.testing.assert_array_equal([o.metrics["H"] for o in seen], ref.metrics["H"])
    assert run.metrics["H"] == ref.metrics["H"][-1]


def test_a_mission_live_loop_ends_where_the_headless_run_does():
    sc = _lab()
    ref = sim.simulate(sc, seed=3, t_final=3.0)
    run = sim.make_runner(sc, seed=3, t_final=3.0)
    while not run.done:
        run.advance()
        run.observe()
    np.testing.assert_array_equal(run.state.positions, ref.positions[-1])
    for key in ("H_exact", "H_believed", "detected_targets", "map_entropy"):
        assert run.metrics[key] == ref.metrics[key][-1], key
    assert run.engine_params.densities is not None  # the maps' priorities
    np.testing.assert_array_equal(run.search_view().positions, ref.search["positions"][-1])


def test_frames_carry_the_scheduled_events_applied_before_their_step():
    sc = sim.load_preset("ch3-s1")
    n = len(sc.agents)
    sc = sc.with_overrides({"events": [{"t": 0.1, "health": [0.5] * n, "label": "half"}]})
    run = sim.make_runner(sc, t_final=0.5)
    frames = [run.advance() for _ in range(3)]
    assert [len(f.events) for f in frames] == [0, 0, 1]
    assert frames[2].events[0].label == "half" and frames[2].t == pytest.approx(0.1)
    assert all(a.health == 0.5 for a in run.params.agents)


def test_observations_are_cached_until_state_params_or_inputs_change():
    sc = sim.load_preset("ch3-s1").with_overrides({"agents.0.source": "external"})
    run = sim.make_runner(sc, t_final=1.0)
    obs = run.observe()
    assert run.observe() is obs and run.frame().observation is obs
    moved = sim.Inputs(poses={run.params.agents[0].id: sim.Pose(p=(1.0, 1.0))})
    assert run.observe(moved) is not obs
    run.advance()
    assert run.observe() is not obs and run.frame().step == 1


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning",
                            "ignore:invalid value:RuntimeWarning")
def test_an_edit_is_observed_before_it_is_swapped_in():
    run = sim.make_runner(sim.load_preset("ch3-s1"), t_final=1.0)
    before = run.params
    first = run.params.agents[0].id
    obs = run.edit(before.with_agent(first, health=0.5))
    assert run.params.agents[0].health == 0.5 and run.observe() is obs
    # the mw law divides by health: alpha this large gives a non-finite command
    with pytest.raises(ValueError, match="non-finite"):
        run.edit(run.params.with_agent(first, alpha=6.6e306))
    assert run.params.agents[0].alpha == before.agents[0].alpha
    fewer = replace(run.params, agents=run.params.agents[1:])
    with pytest.raises(ValueError, match="agents"):
        run.edit(fewer)
    assert len(run.params.agents) == len(before.agents)


def test_a_mission_edit_changes_the_service_vehicles_params():
    run = sim.make_runner(_lab(), seed=0)
    first = run.params.agents[0].id
    run.edit(run.params.with_agent(first, health=0.5))
    assert run.params.agents[0].health == 0.5
    assert run.engine_params.agents[0].health == 0.5
    assert run.engine_params.density is run.mission_params.exact
    assert run.metrics["H"] == run.metrics["H_exact"]


def test_the_search_side_shows_plans_once_the_search_runs():
    sc = _lab()
    run = sim.make_runner(sc, seed=1, t_final=2.0)
    view = run.search_view()
    v = sc.search.vehicles.count
    assert view.plans is None and not view.started and view.version == 0
    layer, bounds = run.map_layer()
    assert layer.shape == (sc.search.ny, sc.search.nx) and bounds == run.params.field.bounds
    while not run.done:
        run.advance()
    view = run.search_view()
    assert view.started and view.version > 0
    assert view.plans.shape == (v, sc.search.horizon + 1, 2)
    np.testing.assert_array_equal(view.plans[:, 0], view.positions)
    assert run.search_view().plans is view.plans  # one DP per search version
    assert view.targets.shape == (sc.search.targets.count, 2)
    assert view.versions.shape == (len(sc.agents),)


def test_a_runner_standing_at_its_own_recorded_poses_observes_what_it_observed():
    """`with_poses` of a state's own poses, then `stand`: the same observation to the bit
    (no delays), the scheduled events that the steps to it applied (the step from t >= the
    event's t), and refusals (backwards, another team, NaN)."""
    sc = sim.load_preset("ch3-s1").with_overrides(
        {"events": [{"t": 0.3, "alpha": [2.0] * 10, "label": "worn"}]})
    live = sim.make_runner(sc, seed=3, t_final=2.0)
    seen = {}
    while live.step < 12:
        live.advance()
        seen[live.step] = (live.state, live.observe(), live.params)
    posed = sim.make_runner(sc, seed=3, t_final=2.0)
    for k in (4, 6, 7, 12):
        st, obs, params = seen[k]
        posed.stand(sim.with_poses(posed.state, st.positions, z=st.altitudes,
                                   yaw=st.headings, v=st.velocities, t=st.t, k=k))
        assert posed.params.agents == params.agents, k  # (alpha 2 from step 7 on)
        got = posed.observe()
        for name in ("positions", "centroid", "mass", "command"):
            assert np.array_equal(getattr(got, name), getattr(obs, name)), (k, name)
        assert got.metrics == obs.metrics
    assert posed.params.agents[0].alpha == 2.0 and seen[6][2].agents[0].alpha != 2.0
    st = seen[4][0]
    with pytest.raises(ValueError, match="forward"):
        posed.stand(sim.with_poses(posed.state, st.positions, t=st.t, k=4))
    other = sim.make_runner(sim.load_preset("ch4-s1"), seed=3)
    with pytest.raises(ValueError, match="team"):
        posed.stand(other.state)
    bad = st.positions.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        sim.with_poses(st, bad, t=1.0, k=20)
