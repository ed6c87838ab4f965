"""The two coverage laws: the source's (proportional to the cell mass [3.11, 4.5, 6.8]) and
the mass-normalised one of Cortes et al. (2004) (``controller.law: normalised``, docs/model.md A11).

Convergence to the CMWV is measured as in tests/sim/test_claims.py: the largest
||p_i - C_i|| at the end of the run against 0.5 % of the field's side.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from covcon import sim

pytestmark = pytest.mark.usefixtures("one_numba_thread")

NORMALISED = {"controller.law": "normalised"}
WHOLE_FIELD = {"placement.region": None, "placement.margin": 0.3}


def demo_gains() -> dict[str, float]:
    g = sim.load_preset("demo").gains
    return {"gains.k1": g.k1, "gains.k2": g.k2}


def with_starts(name: str, starts: list[tuple[float, float]], **over: object) -> sim.Scenario:
    sc = sim.load_preset(name).with_overrides(dict(over))
    agents = [a.model_copy(update={"p": p}) for a, p in zip(sc.agents, starts, strict=True)]
    return sc.model_copy(update={"agents": agents})


def commands(sc: sim.Scenario, law: str) -> sim.Observation:
    params, state, _ = sim.build(sc)
    return sim.observe(state, replace(params, law=law))


# --- the law itself ------------------------------------------------------------------------

def test_normalised_law_is_the_source_law_divided_by_the_mass():
    rng = np.random.default_rng(0)
    p, v, c = rng.normal(size=(3, 6, 2))
    m = np.array([1.0, 0.2, 1e-3, 1e-9, 1e-20, 3.0])
    k1, k2, g = rng.uniform(0.5, 3.0, (3, 6))
    u = sim.normalised_acceleration_law(p, v, c, k1, k2, g)
    np.testing.assert_allclose(u, (k1 * g)[:, None] * (c - p) - k2[:, None] * v)
    undamped = np.zeros(6)
    np.testing.assert_allclose(sim.normalised_acceleration_law(p, v, c, k1, undamped, g),
                               sim.acceleration_law(p, v, c, m, k1, undamped, g) / m[:, None],
                               rtol=1e-12)


def test_agents_in_the_tail_move_under_the_normalised_law_only():
    """ch3-s1 with one agent 7 m from the peak: its MW cell's mass is ~1e-12, so (3.11)
    commands ~0, while the normalised law pulls it towards its centroid with 2 alpha k1."""
    starts = [(0.5, 0.5), (4.5, 4.5), (5.5, 4.5), (4.5, 5.5), (5.5, 5.5), (5.0, 4.0),
              (5.0, 6.0), (4.0, 5.0), (6.0, 5.0), (5.0, 5.0)]
    sc = with_starts("ch3-s1", starts)
    src, nrm = commands(sc, "source"), commands(sc, "normalised")
    assert src.mass[0] < 1e-6
    np.testing.assert_array_equal(src.centroid, nrm.centroid)
    assert np.linalg.norm(src.command[0]) < 1e-4
    alpha, k1 = sc.agents[0].alpha, sc.gains.k1
    np.testing.assert_allclose(nrm.command[0], 2 * alpha * k1 * (nrm.centroid[0] - starts[0]))
    assert np.linalg.norm(nrm.centroid[0] - starts[0]) > 0.5  # the centroid is off the agent
    # near the peak both laws point the same way, only the gain differs (factor M_i)
    for i in range(1, 10):
        np.testing.assert_allclose(src.command[i], nrm.command[i] * src.mass[i], rtol=1e-9,
                                   atol=1e-12)


def test_single_integrators_and_unicycles_have_one_law():
    """[4.11] and [2.21] do not carry the mass: both settings command the same."""
    for name in ("ch4-s2", "ch2-uav-ugv"):
        sc = sim.load_preset(name)
        params, state, _ = sim.build(sc)
        unit = np.array([a.model.command != "acceleration" for a in params.agents])
        assert unit.any()
        src, nrm = commands(sc, "source"), commands(sc, "normalised")
        np.testing.assert_array_equal(src.command[unit], nrm.command[unit])


def test_an_empty_cell_keeps_its_agent_in_place():
    """Zero mass (the density is 0 on the cell): C_i = p_i, so the command only brakes."""
    values = np.zeros((10, 10))
    values[:, 5:] = 1.0  # phi = 0 for x < 5
    params, state, _ = sim.build(with_starts(
        "ch3-s1", [(1.0, 5.0)] + [(6.0 + 0.3 * k, 1.0 + k) for k in range(9)],
        **NORMALISED))
    params = replace(params, density=sim.GridDensity(values, (0.0, 0.0, 10.0, 10.0)))
    assert params.law == "normalised"
    obs = sim.observe(state, params)
    assert obs.mass[0] == 0.0
    np.testing.assert_array_equal(obs.centroid[0], [1.0, 5.0])
    np.testing.assert_array_equal(obs.command[0], [0.0, 0.0])
    for _ in range(5):
        state = sim.step(state, None, params)
    np.testing.assert_array_equal(state.positions[0], [1.0, 5.0])
    assert np.linalg.norm(state.positions[1:] - obs.positions[1:], axis=1).min() > 0


def test_law_is_a_scenario_choice_with_the_source_as_default():
    assert all(sim.load_preset(n).controller.law == "source" for n in sim.list_presets()
               if n != "demo")
    params, _, _ = sim.build(sim.load_preset("ch3-s1").with_overrides(NORMALISED))
    assert params.law == "normalised"
    assert sim.LAW_KINDS == ("source", "normalised")
    with pytest.raises(sim.ScenarioError, match="controller.law"):
        sim.load_preset("ch3-s1").with_overrides({"controller.law": "cortes"})
    with pytest.raises(ValueError, match="law must be one of source, normalised"):
        replace(params, law="cortes")


def test_demo_is_ch3_s1_with_the_normalised_law_from_whole_field_starts():
    demo, base = sim.load_preset("demo"), sim.load_preset("ch3-s1")
    assert demo.controller.law == "normalised" and demo.placement.region is None
    same = ("field", "density", "agents", "partition", "cost", "v_max", "dt")
    assert all(getattr(demo, k) == getattr(base, k) for k in same)


# --- claims with the normalised law --------------------------------------------------------

def test_cmwv_from_random_starts_over_the_whole_field_with_the_normalised_law():
    """Beside the strict xfail of the source's law (tests/sim/test_claims.py): ch3-s1 from
    whole-field random starts, its seed and t_final, the normalised law with the demo's
    gains, reaches the CMWV and comes to rest; the source's law does not."""
    sc = sim.load_preset("ch3-s1").with_overrides({**WHOLE_FIELD, **NORMALISED,
                                                   **demo_gains()})
    r = sim.simulate(sc)
    err = np.linalg.norm(r.positions - r.centroids, axis=2)
    assert err[-1].max() < 0.005 * 10.0, err[-1]
    assert err[0].max() > 2.0  # it started far off
    assert np.linalg.norm(r.velocities[-1], axis=1).max() < 0.01
    assert r.masses[0].min() < 1e-12  # some cells started deep in the tail
    src = sim.simulate(sc.with_overrides({"controller.law": "source"}), t_final=5.0)
    assert np.linalg.norm(src.positions - src.centroids, axis=2)[-1].max() > 1.0


def test_lyapunov_value_decreases_under_the_normalised_law():
    """sum k1 H_i + 1/2 M_i |v_i|^2 (see sim.METRICS): finite, and it falls to a few % of
    its start; its increases (the dM_i/dt term and the held command) stay below 1e-6 of it."""
    r = sim.simulate("demo", t_final=10.0)
    lyap = r.metrics["lyapunov"]
    assert np.isfinite(lyap).all()
    assert lyap[-1] < 0.1 * lyap[0]
    assert np.diff(lyap).max() <= 1e-6 * lyap[0]


def test_fifty_run_mean_cost_decreases_with_the_normalised_law():
    """Fig. 3.6 with the normalised law: the mean H(t) over the 50 seeds of ch3-mc50, from
    whole-field starts, decreases throughout and ends at the CMWV's level, about half the
    source law's mean on the same starts (whose tail agents stay put).

    Raster resolution 128 (8 cm pixels) and 3 s (the normalised team settles in 2-3 s)
    keep 50 runs fast; the source's law is run on the first 10 seeds only."""
    sc = sim.load_preset("ch3-mc50").with_overrides({
        **WHOLE_FIELD, **NORMALISED, **demo_gains(), "partition.resolution": 128})
    runs = [sim.simulate(sc, seed=s, t_final=3.0) for s in range(sc.monte_carlo or 0)]
    assert len(runs) == 50
    mean = np.mean([r.metrics["H"] for r in runs], axis=0)
    assert np.diff(mean).max() <= 1e-6 * mean[0]
    assert mean[-1] < 0.06 * mean[0]
    worst = max(float(np.linalg.norm(r.positions[-1] - r.centroids[-1], axis=1).max())
                for r in runs)
    assert worst < 0.1, worst
    src = sc.with_overrides({"controller.law": "source", "gains.k1": 50.0, "gains.k2": 3.0})
    src_mean = np.mean([sim.simulate(src, seed=s, t_final=3.0).metrics["H"][-1]
                        for s in range(10)])
    assert np.mean([r.metrics["H"][-1] for r in runs[:10]]) < 0.7 * src_mean
