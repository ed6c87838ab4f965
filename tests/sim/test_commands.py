"""The public coverage command (:func:`sim.coverage_command`, :func:`sim.hold_command`) is
what the engine applies: for every vehicle model (each command kind), both laws and both
costs, in one step."""

from __future__ import annotations

import numpy as np
import pytest

from covcon import sim

pytestmark = pytest.mark.usefixtures("one_numba_thread")

STARTS = [[2.0, 2.0], [7.0, 3.0], [5.0, 8.0]]


def one_model_team(model: str, kind: str, law: str) -> tuple[sim.Params, sim.SimState]:
    """Three agents of ``model`` on a 10 m square, the third one held."""
    sc = sim.parse_scenario({
        "field": {"rectangle": [0, 0, 10, 10]},
        "density": {"peaks": [{"mean": [3, 3], "sigma": 1.5}, {"mean": [7, 6], "sigma": 2}]},
        "agents": [{"id": f"a{i}", "model": model, "p": p, "yaw": 0.4 - i, "alpha": a,
                    "health": h}
                   for i, (p, a, h) in enumerate(zip(STARTS, (2.0, 1.0, 0.7), (0.5, 1.0, 1.0),
                                                     strict=True))],
        "gains": {"k1": 2.0, "k2": 0.5}, "partition": {"kind": kind},
        "controller": {"law": law}})
    params, state, _ = sim.build(sc, 0)
    return params.with_agent("a2", mode="hold"), state


def gains(params: sim.Params, name: str) -> np.ndarray:
    return np.array([getattr(a.gains, name) for a in params.agents])


@pytest.mark.parametrize("law", sim.LAW_KINDS)
@pytest.mark.parametrize("kind", ["voronoi", "mw"])  # cost auto: half, then weighted
@pytest.mark.parametrize("model", sim.MODEL_NAMES)
def test_the_public_command_is_what_the_engine_applies(model, kind, law):
    params, state = one_model_team(model, kind, law)
    assert params.cost == ("weighted" if kind == "mw" else "half")
    (g,) = state.groups
    obs = sim.observe(state, params)
    u = sim.coverage_command(g.model, g.state, obs.centroid, obs.mass, k1=gains(params, "k1"),
                             k2=gains(params, "k2"), kv=gains(params, "kv"),
                             kw=gains(params, "kw"), cost_coefficient=params.cost_coefficient,
                             law=law)
    u[2] = sim.hold_command(g.model, g.state, gains(params, "k2"))[2]
    np.testing.assert_array_equal(obs.command, u)
    assert np.abs(u[:2]).max() > 0.0
    after = sim.step(state, None, params, observation=obs)
    np.testing.assert_array_equal(after.positions,
                                  g.model.position(g.model.step(g.state, u, params.dt)))


def test_the_laws_follow_the_command_trait():
    p = np.array(STARTS[:2])
    c = p + [[1.0, -2.0], [0.5, 0.5]]
    one = np.ones(2)
    for name in sim.MODEL_NAMES:
        model = sim.make_model(name)
        batch = model.initial_state(p, v=[[0.3, 0.0], [0.0, 0.0]] if name != "single" else None)
        u = sim.coverage_command(model, batch, c, 2 * one, k1=3 * one, k2=0.5 * one,
                                 kv=one, kw=6 * one, cost_coefficient=0.5 * one)
        if model.command == "velocity":
            np.testing.assert_array_equal(u, 3 * (c - p))
        elif model.command == "acceleration":
            np.testing.assert_array_equal(
                u, sim.acceleration_law(p, model.velocity(batch), c, 2 * one, 3 * one,
                                        0.5 * one, one))
        else:
            v, w = sim.unicycle_law(p, model.heading(batch), c, one, 6 * one)
            np.testing.assert_array_equal(u, np.stack([v, w], axis=1))
        brake = sim.hold_command(model, batch, 0.5 * one)
        expect = -model.velocity(batch) if model.command == "acceleration" else 0 * p
        np.testing.assert_array_equal(brake, expect)
