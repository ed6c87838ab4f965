"""The pure step: information vectors, shared views, operator edits, external agents."""

from dataclasses import replace

import numpy as np
import pytest

from covcon import sim
from covcon.sim import AgentParams, Gains, Inputs, Params, Pose, initial_state, observe, step

FIELD = sim.Field.rectangle(0, 0, 10, 10)
MIX = sim.GaussianMixture([(2, 2), (8, 8)], sigma=1.0)


def make(n=6, model="double", kind="voronoi", faulty=(), delay=0.3, seed=0, **kw):
    rng = np.random.default_rng(seed)
    m = sim.make_model(model, v_max=2.0)
    agents = tuple(AgentParams(id=f"a{i}", model=m, faulty=i in faulty,
                               delay=delay if i in faulty else 0.0, gains=Gains(k1=3, k2=2))
                   for i in range(n))
    params = Params(field=FIELD, density=MIX, agents=agents, dt=0.1, kind=kind, **kw)
    return params, initial_state(params, rng.uniform(1, 9, (n, 2)))


def run(params, state, k):
    for _ in range(k):
        state = step(state, None, params)
    return state


def test_step_is_pure_and_deterministic():
    params, s0 = make()
    p0 = s0.positions.copy()
    a = run(params, s0, 20)
    b = run(params, s0, 20)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(s0.positions, p0)  # the input state is untouched
    assert a.t == pytest.approx(2.0) and a.k == 20


def test_coverage_moves_agents_towards_their_centroids_and_lowers_h():
    params, s = make(n=8)
    params = replace(params, density=sim.Uniform(0.05))
    h0 = observe(s, params).metrics["H"]
    s = run(params, s, 150)
    obs = observe(s, params)
    assert obs.metrics["H"] < 0.8 * h0
    assert obs.metrics["max_centroid_error"] < 0.3


def test_views_match_a_per_agent_brute_force():
    """Each agent's cell equals the gv partition of its own information vector D^i."""
    params, s = make(n=7, kind="gv", faulty=(2, 5), delay=0.3)
    s = run(params, s, 6)  # history deep enough for the delays (3 steps)
    obs = s.last
    hist = s.history  # the history the last step used
    d = params.delay_steps
    assert d is not None and d[0, 2] == 3 and d[2, 0] == 3 and d[0, 1] == 0
    p = obs.positions
    for i in range(7):
        view = hist[d[i], np.arange(7)]
        view[i] = p[i]
        r = d[i] * params.dt * 2.0
        r[i] = 0.0
        ref = sim.partition(view, FIELD, MIX, kind="gv", radii=r)
        assert obs.mass[i] == pytest.approx(ref.mass[i], rel=1e-9)
        np.testing.assert_allclose(obs.centroid[i], ref.centroid[i], atol=1e-9)
    assert obs.radius[0, 2] == pytest.approx(0.6) and obs.radius[2, 0] == pytest.approx(0.6)


def test_conventional_baseline_ignores_the_uncertainty():
    params, s = make(n=5, kind="gv", faulty=(1,), uncertainty=False)
    s = run(params, s, 5)
    assert s.last.metrics["neutral_mass"] < 1e-9  # plain Voronoi of stale positions


def test_operator_edits_between_steps_take_effect_at_once():
    params, s = make(n=5)
    s = run(params, s, 3)
    before = observe(s, params)
    moved = replace(params, density=sim.GaussianMixture([(5, 5)], sigma=0.5))
    after = observe(s, moved)
    assert not np.allclose(before.centroid, after.centroid)
    held = params.with_agent("a1", mode="hold")
    s2 = run(held, s, 10)
    assert np.linalg.norm(s2.velocities[1]) < np.linalg.norm(s.velocities[1]) + 1e-12
    assert s2.last.mass[1] == 0.0  # out of the partition
    sick = params.with_agent("a2", health=0.0)
    assert observe(s, sick).mass[2] == 0.0
    faulty = params.with_link("a0", "a3", 0.5)
    assert faulty.delay_steps[3, 0] == 5 and faulty.delay_steps[0, 3] == 0
    assert faulty.with_link("a0", "a3", None).delay_steps is None


def test_add_and_remove_agents():
    params, s = make(n=4)
    s = run(params, s, 3)
    new = AgentParams(id="late", model=sim.make_model("single", v_max=1.0))
    s2, p2 = sim.add_agent(s, params, new, (5.0, 5.0))
    assert s2.ids[-1] == "late" and len(s2.positions) == 5
    s2 = run(p2, s2, 3)
    s3, p3 = sim.remove_agent(s2, p2, "a1")
    assert s3.ids == ("a0", "a2", "a3", "late")
    np.testing.assert_array_equal(s3.positions, s2.positions[[0, 2, 3, 4]])
    run(p3, s3, 2)
    with pytest.raises(ValueError, match="already exists"):
        sim.add_agent(s3, p3, new, (1.0, 1.0))
    with pytest.raises(ValueError, match="outside"):
        sim.add_agent(s3, p3, replace(new, id="x"), (11.0, 1.0))
    with pytest.raises(ValueError, match="disagree"):
        step(s3, None, params)


def test_external_agents_take_their_pose_from_inputs():
    params, s = make(n=4)
    params = params.with_agent("a0", external=True)
    s = step(s, Inputs(poses={"a0": Pose(p=(3.0, 4.0), v=(0.1, 0.0))}), params)
    np.testing.assert_allclose(s.positions[0], [3.0, 4.0])  # not integrated
    assert np.any(s.last.command[0] != 0)  # the command for the vehicle is computed
    with pytest.raises(ValueError, match="NaN"):
        step(s, Inputs(poses={"a0": Pose(p=(float("nan"), 4.0))}), params)
    with pytest.raises(ValueError, match="outside"):
        step(s, Inputs(poses={"a0": Pose(p=(30.0, 4.0))}), params)
    with pytest.raises(ValueError, match="not external"):
        step(s, Inputs(poses={"a1": Pose(p=(3.0, 4.0))}), params)
    with pytest.raises(KeyError):
        step(s, Inputs(poses={"nobody": Pose(p=(3.0, 4.0))}), params)


@pytest.mark.parametrize("model", ["single", "double", "unicycle", "quadrotor", "ugv_fbl"])
def test_every_model_covers(model):
    params, s = make(n=4, model=model)
    h0 = observe(s, params).metrics["H"]
    s = run(params, s, 100)
    assert np.all(np.isfinite(s.positions))
    assert observe(s, params).metrics["H"] < h0


def test_navigation_law_keeps_agents_apart_around_an_obstacle():
    field = sim.Field.rectangle(0, 0, 10, 10, obstacles=[[(4, 4), (6, 4), (6, 6), (4, 6)]])
    m = sim.make_model("single", v_max=1.0)
    agents = tuple(AgentParams(id=str(i), model=m, body_radius=0.1, gains=Gains(nav=2.0))
                   for i in range(4))
    params = Params(field=field, density=sim.GaussianMixture([(5, 7)], sigma=0.8),
                    agents=agents, dt=0.05, controller="navigation", r_col=0.8)
    s = initial_state(params, np.array([[1, 1], [1.7, 1], [1, 1.7], [8, 2]]))
    h0 = observe(s, params).metrics["H"]
    dmin = np.inf
    for _ in range(300):
        s = step(s, None, params)
        dmin = min(dmin, s.last.metrics["min_pairwise_distance"])
        assert s.last.metrics["obstacle_intrusions"] == 0
    assert dmin > 0.4
    assert s.last.metrics["H"] < 0.9 * h0


def test_metrics_are_finite_and_count_collisions():
    m = sim.make_model("single")
    agents = tuple(AgentParams(id=str(i), model=m, body_radius=0.3) for i in range(3))
    params = Params(field=FIELD, density=MIX, agents=agents, dt=0.1)
    s = initial_state(params, np.array([[1.0, 1.0], [1.5, 1.0], [8.0, 8.0]]))
    met = observe(s, params).metrics
    assert met["collisions"] == 1 and met["min_pairwise_distance"] == pytest.approx(0.5)
    assert all(np.isfinite(v) for v in met.values())
    assert set(met) == set(sim.METRICS)


def test_bad_params_are_rejected():
    m = sim.make_model("single")
    with pytest.raises(ValueError, match="health"):
        AgentParams(id="x", model=m, health=1.5)
    with pytest.raises(ValueError, match="alpha"):
        AgentParams(id="x", model=m, alpha=0.0)
    with pytest.raises(ValueError, match="unique"):
        Params(field=FIELD, density=MIX, agents=(AgentParams(id="x", model=m),) * 2, dt=0.1)
    with pytest.raises(ValueError, match="k1"):
        Gains(k1=float("nan"))
    with pytest.raises(ValueError, match="unicycle"):
        Params(field=FIELD, density=MIX, controller="navigation", dt=0.1,
               agents=(AgentParams(id="u", model=sim.make_model("unicycle")),))


def test_run_stops_when_h_settles_below_the_threshold():
    """Algorithm 1's termination: stop once |H(t_k) - H(t_k-1)| < threshold."""
    sc = {"field": {"rectangle": [0, 0, 4, 4]}, "density": {"kind": "uniform"},
          "agents": [{"model": "single", "p": [0.5 + i, 0.5]} for i in range(3)],
          "gains": {"k1": 2.0}, "dt": 0.1, "t_final": 100.0}
    full = sim.simulate(sc, t_final=30.0)
    stopped = sim.simulate({**sc, "stop_threshold": 1e-4})
    assert stopped.stopped == "threshold" and full.stopped == "t_final"
    h = stopped.metrics["H"]
    assert abs(h[-2] - h[-3]) < 1e-4 <= abs(h[-3] - h[-4])  # the first step below it
    assert stopped.t[-1] < 30.0


# --- external poses with a real age (a link measured by the Zenoh bridge) ----------------

def _aged_team(kind="gv"):
    field = sim.Field.rectangle(0.0, 0.0, 10.0, 10.0)
    density = sim.GaussianMixture([(3.0, 3.0), (7.0, 7.0)], sigma=1.5)
    agents = tuple(sim.AgentParams(id=f"a{i}", model=sim.make_model("single"), v_max=2.0,
                                   external=(i == 2)) for i in range(3))
    params = sim.Params(field=field, density=density, agents=agents, dt=0.1, kind=kind,
                        resolution=128)
    state = sim.initial_state(params, np.array([[2.0, 2.0], [8.0, 3.0], [5.0, 7.0]]))
    return params, state


def test_a_stale_external_pose_is_a_disc_of_v_max_times_age_for_the_others():
    params, state = _aged_team()
    pose = sim.Pose(p=(5.0, 7.5), age=0.5)
    obs = sim.observe(state, params, sim.Inputs(poses={"a2": pose}))
    assert obs.radius is not None
    np.testing.assert_allclose(obs.radius[:, 2], [1.0, 1.0, 0.0])  # 2 m/s * 0.5 s; own: 0
    np.testing.assert_allclose(obs.radius[:, :2], 0.0)
    p = np.array([[2.0, 2.0], [8.0, 3.0], [5.0, 7.5]])
    others = sim.partition(p, params.field, params.density, kind="gv",
                           radii=[0.0, 0.0, 1.0], resolution=128)
    own = sim.partition(p, params.field, params.density, kind="gv", resolution=128)
    np.testing.assert_allclose(obs.centroid[:2], others.centroid[:2], atol=1e-9)
    np.testing.assert_allclose(obs.centroid[2], own.centroid[2], atol=1e-9)
    assert obs.mass[0] < own.mass[0]  # the disc's neighbourhood is nobody's for sure


def test_a_fresh_pose_is_the_plain_partition_and_the_step_uses_the_age():
    params, state = _aged_team()
    fresh = sim.observe(state, params, sim.Inputs(poses={"a2": sim.Pose(p=(5.0, 7.5))}))
    assert fresh.radius is None
    stale_in = sim.Inputs(poses={"a2": sim.Pose(p=(5.0, 7.5), age=0.5)})
    nxt = sim.step(state, stale_in, params)
    assert nxt.last.radius is not None and nxt.last.radius[0, 2] == pytest.approx(1.0)


def test_pose_age_must_be_finite_and_not_negative():
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="age"):
            sim.Pose(p=(1.0, 1.0), age=bad)


def _overloads():
    """How many compiled specialisations each numba kernel of the engine holds."""
    from numba.core.dispatcher import Dispatcher

    from covcon.sim import _boundaries, _kernels

    return {(m.__name__, name): len(d.overloads) for m in (_kernels, _boundaries)
            for name, d in vars(m).items() if isinstance(d, Dispatcher)}


def test_warm_up_compiles_the_entry_kernels():
    from numba.core.dispatcher import Dispatcher

    from covcon.sim import _kernels

    sim.warm_up()
    entries = ("raster_assign", "raster_cost", "block_moments", "clip_cells",
               "clip_cells_serial", "bucket_index", "gather_views", "view_moves",
               "fill_views", "view_base", "view_cells", "view_cells_parallel")
    for name in entries:
        d = getattr(_kernels, name)
        assert isinstance(d, Dispatcher) and d.overloads, name


@pytest.mark.parametrize("limited", sim.LIMITED_KINDS)
@pytest.mark.parametrize("kind", sim.PARTITION_KINDS)
def test_a_vanishing_range_compiles_nothing_after_warm_up(kind, limited):
    # The schemathesis 503: PUT partition {"limited": "heard", "comm_range": 2.16e-79}. A
    # range below the agents' spacing leaves each on its own view, the first step that does
    # so compiled numba's view kernels (10-20 s on a cold cache) while a command waited.
    # After sim.warm_up no step needs a new specialisation, whatever the range.
    sim.warm_up()
    before = _overloads()
    tiny, small = (make(4, kind=kind, limited=limited, comm_range=r) for r in (2.16e-79, 1e-3))
    a, b = run(*tiny, 4), run(*small, 4)
    assert _overloads() == before
    # the well-defined limit: nobody hears anyone, the same for any range that small
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.isfinite(a.positions).all() and np.isfinite(a.last.centroid).all()
    if limited == "heard":
        off = ~np.eye(4, dtype=bool)
        assert (a.heard_k[off] == 0).all() and (np.diag(a.heard_k) == a.k - 1).all()
        np.testing.assert_array_equal(a.heard[off], np.repeat(tiny[1].positions[None], 4,
                                                              axis=0)[off])
