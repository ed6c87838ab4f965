"""``covcon agent``'s command rules (:class:`server._agent.CmdGate`), with fabricated cmds and
clock values: no Zenoh, no sleeping."""

from __future__ import annotations

import json

import pytest

from covcon.server.vehicle import CmdGate

DT = 0.05  # cmd period, s


def cmd(seq: int, step: int = 0, mode: str = "track", epoch: int = 0, **over) -> bytes:
    body = {"seq": seq, "t": 1.7e9 + seq * DT, "step": step, "run_t": step * 0.05,
            "epoch": epoch, "mode": mode, "target": [1.0, 2.0, 0.0], "u": [0.5, 0.0],
            "u_kind": "velocity", "v_max": 1.0, **over}
    return json.dumps(body).encode()


@pytest.mark.parametrize("raw", [
    b"not json", b"{}", cmd(1)[:-1],
    json.dumps({k: v for k, v in json.loads(cmd(1)).items() if k != "step"}).encode(),
    cmd(1, mode="fly"), cmd(-1),
    cmd(1).replace(b'"v_max": 1.0', b'"v_max": NaN'),
    cmd(1).replace(b'"run_t": 0.0', b'"run_t": Infinity'),
    cmd(1).replace(b'[0.5, 0.0]', b'[0.5, -Infinity]'),
    cmd(1).replace(b'"t": 1700000000.05', b'"t": 1e400'),
], ids=["not-json", "empty", "truncated", "no-step", "bad-mode", "negative-seq", "nan",
        "inf-run-t", "inf-u", "overflow-t"])
def test_malformed_and_non_finite_cmds_are_dropped_and_counted(raw):
    g = CmdGate()
    assert g.offer(cmd(0), now=0.0)
    assert not g.offer(raw, now=0.05)
    assert g.rejected_cmds == 1 and g.accepted == 1 and g.cmd.seq == 0
    assert g.current(0.06)[0] == "track"


def test_an_old_or_repeated_seq_is_dropped_unless_the_stream_restarted():
    g = CmdGate(watchdog=1.0)
    assert g.offer(cmd(10, step=10), now=0.0)
    assert not g.offer(cmd(10, step=11), now=0.05)
    assert not g.offer(cmd(3, step=12, mode="hold"), now=0.1)  # a replay does not hold us
    assert g.stale_cmds == 2 and g.cmd.seq == 10 and g.current(0.1)[0] == "track"
    assert g.offer(cmd(11, step=11), now=0.15)
    # a restarted console counts from 0 again: taken once nothing came for the watchdog
    assert not g.offer(cmd(0, step=0), now=1.1)
    assert g.current(1.2)[0] == "hold"  # no accepted cmd for over 1 s: held on its own
    assert g.offer(cmd(0, step=0), now=1.2)
    assert g.cmd.seq == 0 and g.current(1.25)[0] == "track"
    assert not g.offer(cmd(0, step=1), now=1.25) and g.stale_cmds == 4


def test_a_frozen_run_behind_fresh_stamps_is_held_after_the_watchdog():
    """Fresh seq and wall-clock t at 20 Hz, but (epoch, step, run_t) stuck at step 7."""
    g = CmdGate(watchdog=1.0)
    modes = []
    for k in range(40):  # 2 s
        assert g.offer(cmd(k, step=min(k, 7)), now=k * DT)
        modes.append(g.current(k * DT + 0.01)[0])
    frozen_at = 7 * DT
    for k, mode in enumerate(modes):
        assert mode == ("track" if k * DT + 0.01 - frozen_at <= 1.0 else "hold"), k
    # the run moves on: obeyed again at once
    assert g.offer(cmd(40, step=8), now=40 * DT)
    assert g.current(40 * DT)[0] == "track"


def test_hold_needs_no_progress_and_a_reset_counts_as_progress():
    g = CmdGate(watchdog=1.0)
    for k in range(60):  # a paused run: hold, step frozen, for 3 s
        g.offer(cmd(k, step=300, mode="hold"), now=k * DT)
        assert g.current(k * DT)[0] == "hold"
    # reset: epoch 1 starts again at step 0, then runs
    assert g.offer(cmd(60, step=0, epoch=1), now=3.0)
    assert g.current(3.0)[0] == "track"
    g.offer(cmd(61, step=1, epoch=1), now=3.05)
    assert g.current(3.05)[0] == "track"


def test_no_cmd_for_the_watchdog_holds():
    g = CmdGate(watchdog=1.0)
    assert g.current(0.0) == ("hold", None)
    g.offer(cmd(0), now=0.0)
    assert g.current(1.0)[0] == "track" and g.current(1.01)[0] == "hold"


@pytest.mark.parametrize("law", ["source", "normalised"])
@pytest.mark.parametrize("kind", ["voronoi", "mw"])  # cost auto: half, then weighted
def test_the_agents_law_is_the_engines_command(kind, law):
    """A vehicle's own law (distributed mode, or steering to a target) gives the command
    the engine gives the same agent: same law per model, same gradient scale 2 alpha / h
    under the weighted cost (both call sim.coverage_command), and the same hold rule."""
    import numpy as np

    from covcon import sim
    from covcon.server.vehicle import VirtualAgent

    sc = sim.parse_scenario({
        "field": {"rectangle": [0, 0, 10, 10]},
        "density": {"peaks": [{"mean": [3, 3], "sigma": 1.5}, {"mean": [7, 6], "sigma": 2}]},
        "agents": [{"id": "d", "model": "double", "p": [1, 1], "alpha": 2.0, "health": 0.5},
                   {"id": "s", "model": "single", "p": [8, 2]},
                   {"id": "u", "model": "unicycle", "p": [5, 8], "yaw": 0.4},
                   {"id": "q", "model": "quadrotor", "p": [2, 7], "alpha": 0.7}],
        "gains": {"k1": 2.0, "k2": 0.5}, "partition": {"kind": kind},
        "controller": {"law": law}})
    params, state, _ = sim.build(sc, 0)
    assert params.cost == ("weighted" if kind == "mw" else "half")
    obs = sim.observe(state, params)
    for i, a in enumerate(params.agents):
        agent = object.__new__(VirtualAgent)  # no Zenoh session: only the law is used
        agent.params, agent.index, agent.model, agent.gains = params, i, a.model, a.gains
        agent.batch = a.model.initial_state(obs.positions[i:i + 1],
                                            yaw=np.array([sc.agents[i].yaw]))
        u = agent._law(obs.centroid[i], float(obs.mass[i]))
        np.testing.assert_array_equal(u[0], obs.command[i], err_msg=a.id)
        held = sim.hold_command(a.model, agent.batch, np.array([a.gains.k2]))
        np.testing.assert_array_equal(
            held, -a.model.velocity(agent.batch) if a.model.command == "acceleration" else 0)


def test_without_a_scenario_the_agent_steers_with_the_source_law_and_cost_one_half():
    """A vehicle started without a console's run (``--p0``): Gains() and g = 1."""
    import numpy as np

    from covcon import sim
    from covcon.server.vehicle import AGENT_MODELS, VirtualAgent

    target, one = np.array([3.0, -1.0]), np.ones(1)
    for name in AGENT_MODELS:
        agent = object.__new__(VirtualAgent)
        agent.params, agent.gains = None, sim.Gains()
        agent.model = sim.make_model(name, v_max=2.0)
        agent.batch = agent.model.initial_state(np.array([[1.0, 1.0]]), yaw=0.3)
        g = agent.gains
        expect = sim.coverage_command(agent.model, agent.batch, target[None], one,
                                      k1=g.k1 * one, k2=g.k2 * one, kv=g.kv * one,
                                      kw=g.kw * one, cost_coefficient=0.5 * one)
        np.testing.assert_array_equal(agent._law(target, 1.0), expect, err_msg=name)
        assert np.abs(expect).max() > 0
