"""Tests of the vehicle models and low-level laws in the ``sim._vehicles`` package."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from covcon.sim import MODEL_NAMES
from covcon.sim._vehicles import (
    FBLUGV,
    MODEL_TYPES,
    DoubleIntegrator,
    FBLUGVState,
    G,
    IntegratorState,
    QballX4,
    Quadrotor,
    RotorcraftState,
    SingleIntegrator,
    Unicycle,
    VehicleModel,
    clip_norm,
    concat_states,
    fbl_ugv,
    lqr_double_integrator,
    make_model,
    unicycle_law,
    with_agents,
    wrap_angle,
)

SETTINGS = settings(max_examples=40, deadline=None)

def planar(n: int, lo: float = -5.0, hi: float = 5.0) -> Any:
    return hnp.arrays(np.float64, (n, 2), elements=st.floats(lo, hi, allow_nan=False))


def all_models() -> list[Any]:
    return [
        SingleIntegrator(v_max=2.0),
        DoubleIntegrator(v_max=2.0, u_max=3.0),
        Unicycle(),
        Unicycle(dynamics=True),
        Quadrotor(),
        QballX4(),
        FBLUGV(),
    ]


def some_state(model: Any, n: int = 4) -> Any:
    rng = np.random.default_rng(7)
    p = rng.uniform(-1.0, 1.0, (n, 2))
    return model.initial_state(p, yaw=rng.uniform(-np.pi, np.pi, n))


def some_command(model: Any, n: int = 4, seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 2))


def run_pd(model: Any, state: Any, C: np.ndarray, k1: float, k2: float, dt: float,
           steps: int) -> Any:
    for _ in range(steps):
        u = k1 * (C - model.position(state)) - k2 * model.velocity(state)
        state = model.step(state, u, dt)
    return state


# ---------------------------------------------------------------------------------------
# interface
# ---------------------------------------------------------------------------------------
def test_every_model_has_its_traits_on_the_class() -> None:
    command = {
        "single": "velocity", "double": "acceleration", "unicycle": "unicycle",
        "quadrotor": "acceleration", "qball": "acceleration", "ugv_fbl": "acceleration",
    }
    assert tuple(MODEL_TYPES) == MODEL_NAMES  # the registry is built from the name traits
    assert {name: cls.command for name, cls in MODEL_TYPES.items()} == command
    assert {name for name, cls in MODEL_TYPES.items() if cls.airborne} == {"quadrotor", "qball"}
    for name, cls in MODEL_TYPES.items():
        model = make_model(name)
        assert type(model) is cls and issubclass(cls, VehicleModel)
        assert (model.name, model.command, model.airborne) == (name, command[name],
                                                               cls.airborne)
        assert {"name", "command", "airborne"}.isdisjoint(vars(model))  # not per instance
        assert isinstance(model.initial_state(np.zeros((1, 2))), cls.state_type)


def test_every_model_meets_the_interface() -> None:
    for name, cls in MODEL_TYPES.items():
        model = cls()
        assert isinstance(model, VehicleModel)
        assert model.name == name
        s = model.initial_state(np.zeros((3, 2)))
        assert model.position(s).shape == (3, 2)
        assert model.velocity(s).shape == (3, 2)
        assert model.altitude(s).shape == (3,)
        assert model.heading(s).shape == (3,)
        assert model.kinetic_energy(s).shape == (3,)
        s1 = model.step(s, np.zeros((3, 2)), 0.1)
        assert type(s1) is type(s)
    assert isinstance(make_model("double", v_max=2.0), DoubleIntegrator)
    with pytest.raises(ValueError, match="unknown vehicle model"):
        make_model("hovercraft")
    with pytest.raises(ValueError, match="bad parameters"):
        make_model("single", nonsense=1.0)


@pytest.mark.parametrize("bad", [
    lambda: SingleIntegrator(v_max=-1.0),
    lambda: SingleIntegrator(v_max=float("nan")),
    lambda: DoubleIntegrator(u_max=0.0),
    lambda: Unicycle(m=-1.0),
    lambda: Unicycle(j=float("inf")),
    lambda: Quadrotor(l=0.0),
    lambda: Quadrotor(lqr_r=0.0),
    lambda: Quadrotor(lqr_q=(0.0, 1.0)),
    lambda: Quadrotor(thrust_to_weight=0.9),
    lambda: QballX4(pwm_max=0.01),  # cannot lift its weight
    lambda: QballX4(J3=-0.1),
    lambda: FBLUGV(turn_time=0.0),
])
def test_invalid_parameters_raise(bad: Any) -> None:
    with pytest.raises(ValueError):
        bad()


def test_states_are_read_only_copies_and_validated() -> None:
    p = np.array([[0.0, 1.0], [2.0, 3.0]])
    s = DoubleIntegrator().initial_state(p)
    p[0, 0] = 99.0
    assert s.p[0, 0] == 0.0
    with pytest.raises(ValueError):
        s.p[0, 0] = 1.0
    with pytest.raises(ValueError, match="rows"):
        IntegratorState(p=np.zeros((2, 2)), v=np.zeros((3, 2)), z=np.zeros(2), yaw=np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        IntegratorState(p=np.zeros((2, 3)), v=np.zeros((2, 2)), z=np.zeros(2), yaw=np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        DoubleIntegrator().initial_state([[0.0, float("nan")]])
    with pytest.raises(TypeError):
        DoubleIntegrator().step(Unicycle().initial_state(p), np.zeros((2, 2)), 0.1)


@pytest.mark.parametrize("model", all_models(), ids=lambda m: m.name)
def test_non_finite_commands_and_bad_dt_raise(model: Any) -> None:
    s = some_state(model)
    for bad in (np.nan, np.inf, -np.inf):
        u = some_command(model)
        u[2, 1] = bad
        with pytest.raises(ValueError, match="agent 2"):
            model.step(s, u, 0.05)
    with pytest.raises(ValueError, match="shape"):
        model.step(s, np.zeros((3, 2)), 0.05)
    for dt in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt"):
            model.step(s, some_command(model), dt)


@pytest.mark.parametrize("model", all_models(), ids=lambda m: m.name)
def test_inputs_not_modified_and_deterministic(model: Any) -> None:
    p = np.random.default_rng(1).uniform(-1, 1, (4, 2))
    p_copy = p.copy()
    s0 = model.initial_state(p)
    assert np.array_equal(p, p_copy)
    u = some_command(model)
    u_copy = u.copy()
    runs = []
    for _ in range(2):
        s = s0
        for _ in range(20):
            s = model.step(s, u, 0.05)
        runs.append(s)
    assert np.array_equal(u, u_copy)
    assert np.array_equal(s0.p, p_copy)
    a, b = runs
    assert np.array_equal(model.position(a), model.position(b))
    assert np.array_equal(model.velocity(a), model.velocity(b))
    assert np.all(np.isfinite(model.position(a)))
    assert not np.array_equal(model.position(a), p_copy)  # something moved


@pytest.mark.parametrize("model", all_models(), ids=lambda m: m.name)
def test_agents_are_independent_select_and_concat(model: Any) -> None:
    s = some_state(model, 5)
    u = some_command(model, 5)
    whole = model.step(s, u, 0.1)
    left, right = with_agents(s, [0, 1]), with_agents(s, np.array([2, 3, 4]))
    assert left.n == 2 and right.n == 3
    parts = concat_states(model.step(left, u[:2], 0.1), model.step(right, u[2:], 0.1))
    assert np.allclose(model.position(parts), model.position(whole), rtol=0, atol=1e-12)
    assert np.allclose(model.velocity(parts), model.velocity(whole), rtol=0, atol=1e-12)
    back = concat_states(left, right)
    assert np.array_equal(model.position(back), model.position(s))
    mask = np.array([True, False, True, False, False])
    assert np.array_equal(model.position(with_agents(s, mask)), model.position(s)[mask])
    assert with_agents(s, 3).n == 1
    assert with_agents(s, []).n == 0
    assert model.step(with_agents(s, []), np.zeros((0, 2)), 0.1).n == 0
    with pytest.raises(ValueError):
        concat_states(s, DoubleIntegrator().initial_state(np.zeros((1, 2)))
                      if not isinstance(s, IntegratorState)
                      else Unicycle().initial_state(np.zeros((1, 2))))


# ---------------------------------------------------------------------------------------
# integrators
# ---------------------------------------------------------------------------------------
@SETTINGS
@given(p=planar(6), u=planar(6), dt=st.floats(0.0, 2.0))
def test_single_integrator_exact_step(p: np.ndarray, u: np.ndarray, dt: float) -> None:
    model = SingleIntegrator()
    s1 = model.step(model.initial_state(p), u, dt)
    assert np.allclose(s1.p, p + u * dt, rtol=0, atol=1e-12)
    assert np.array_equal(model.velocity(s1), u)


@SETTINGS
@given(u=planar(6, -10, 10), v_max=st.floats(0.1, 3.0))
def test_single_integrator_speed_limit(u: np.ndarray, v_max: float) -> None:
    model = SingleIntegrator(v_max=v_max)
    s1 = model.step(model.initial_state(np.zeros((6, 2))), u, 0.5)
    speed = np.linalg.norm(s1.v, axis=1)
    assert np.all(speed <= v_max * (1 + 1e-12))
    fast = np.linalg.norm(u, axis=1) > v_max
    assert np.allclose(speed[fast], v_max)
    assert np.allclose(s1.v[~fast], u[~fast])
    # direction kept
    cross = s1.v[:, 0] * u[:, 1] - s1.v[:, 1] * u[:, 0]
    assert np.allclose(cross, 0.0, atol=1e-9)
    assert np.allclose(s1.p, 0.5 * s1.v)


@SETTINGS
@given(p=planar(5), v=planar(5, -2, 2), u=planar(5), dt=st.floats(0.0, 2.0))
def test_double_integrator_exact_step(p: np.ndarray, v: np.ndarray, u: np.ndarray,
                                      dt: float) -> None:
    model = DoubleIntegrator()
    s1 = model.step(model.initial_state(p, v=v), u, dt)
    assert np.allclose(s1.p, p + v * dt + 0.5 * u * dt**2, rtol=1e-12, atol=1e-12)
    assert np.allclose(s1.v, v + u * dt, rtol=1e-12, atol=1e-12)


@SETTINGS
@given(p=planar(5), v=planar(5, -1, 1), u=planar(5, -4, 4), dt=st.floats(0.01, 2.0))
def test_double_integrator_speed_limit_is_exact_and_respected(
        p: np.ndarray, v: np.ndarray, u: np.ndarray, dt: float) -> None:
    v_max, u_max = 1.0, 3.0
    model = DoubleIntegrator(v_max=v_max, u_max=u_max)
    s0 = model.initial_state(p, v=clip_norm(v, v_max))
    one = model.step(s0, u, dt)
    two = model.step(model.step(s0, u, dt / 2), u, dt / 2)
    # exact flow: two half steps equal one step
    assert np.allclose(one.p, two.p, rtol=0, atol=1e-9)
    assert np.allclose(one.v, two.v, rtol=0, atol=1e-9)
    assert np.all(np.linalg.norm(one.v, axis=1) <= v_max * (1 + 1e-12))
    # average speed over the step is bounded too
    assert np.all(np.linalg.norm(one.p - s0.p, axis=1) <= v_max * dt * (1 + 1e-9))
    # acceleration saturation
    assert np.all(np.linalg.norm(one.v - s0.v, axis=1) <= u_max * dt * (1 + 1e-9))
    # rows that never reach the bound follow the free solution
    a = clip_norm(u, u_max)
    free_v = s0.v + a * dt
    free = np.linalg.norm(free_v, axis=1) < v_max * (1 - 1e-9)
    assert np.allclose(one.v[free], free_v[free])
    assert np.allclose(one.p[free], (s0.p + s0.v * dt + 0.5 * a * dt**2)[free])


def test_double_integrator_speed_limit_matches_fine_projected_dynamics() -> None:
    rng = np.random.default_rng(0)
    v_max = 1.0
    v = clip_norm(rng.normal(size=(20, 2)), v_max)
    u = 2.0 * rng.normal(size=(20, 2))
    model = DoubleIntegrator(v_max=v_max)
    exact = model.step(model.initial_state(np.zeros((20, 2)), v=v), u, 0.8)
    # explicit Euler of v' = u - max(u.v^, 0) v^ on the bound, with tiny steps
    h, pv, vv = 2e-5, np.zeros((20, 2)), v.copy()
    for _ in range(int(round(0.8 / h))):
        sp = np.linalg.norm(vv, axis=1)
        vh = vv / np.maximum(sp, 1e-12)[:, None]
        along = np.einsum("ij,ij->i", u, vh)
        on = (sp >= v_max * (1 - 1e-9)) & (along > 0)
        a = u - np.where(on, along, 0.0)[:, None] * vh
        v_next = clip_norm(vv + a * h, v_max)
        pv = pv + 0.5 * (vv + v_next) * h
        vv = v_next
    assert np.allclose(exact.v, vv, atol=1e-4)
    assert np.allclose(exact.p, pv, atol=1e-4)
    assert np.any(np.isclose(np.linalg.norm(exact.v, axis=1), v_max))  # the limit was hit


def test_integrator_heading_follows_velocity_and_is_held_at_rest() -> None:
    model = DoubleIntegrator()
    s = model.initial_state(np.zeros((2, 2)), yaw=[0.3, -1.0])
    assert np.allclose(model.heading(s), [0.3, -1.0])
    s = model.step(s, np.array([[0.0, 1.0], [-1.0, 0.0]]), 1.0)
    assert np.allclose(model.heading(s), [np.pi / 2, np.pi])
    s = model.step(s, np.array([[0.0, -1.0], [1.0, 0.0]]), 1.0)  # back to rest
    assert np.allclose(model.velocity(s), 0.0)
    assert np.allclose(model.heading(s), [np.pi / 2, np.pi])
    assert np.allclose(DoubleIntegrator(m=2.0).kinetic_energy(
        DoubleIntegrator().initial_state(np.zeros((1, 2)), v=[[3.0, 4.0]])), 25.0)


# ---------------------------------------------------------------------------------------
# unicycle [2.14, 2.15, 2.21, 2.22]
# ---------------------------------------------------------------------------------------
def test_unicycle_law_signs_and_no_nan() -> None:
    C = np.zeros((5, 2))
    # heading +x; target ahead-left, behind, exactly to the side, at the target, ahead
    p = np.array([[-1.0, -0.5], [1.0, 0.0], [0.0, -1.0], [0.0, 0.0], [-2.0, 0.0]])
    v, w = unicycle_law(p, np.zeros(5), C, 3.0, 6.0)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(w))
    assert v[0] > 0 and w[0] > 0  # drive forward, turn left towards the target
    assert v[1] < 0 and w[1] == 0  # target straight behind: reverse, no turn
    # target exactly to the left (e_x = 0, e_y = -1): the limit e_x -> 0+ turns the rear
    # axis towards it (w = k_w atan(-inf) = -k_w pi/2); finite, no NaN
    assert v[2] == 0 and np.isclose(w[2], -6.0 * np.pi / 2)
    assert v[3] == 0 and w[3] == 0
    assert np.isclose(v[4], 6.0) and w[4] == 0
    # [2.22]: e = R(theta) (p - C); e_x = (p - C) . (cos, sin)
    rng = np.random.default_rng(2)
    p, C, th = rng.normal(size=(50, 2)), rng.normal(size=(50, 2)), rng.uniform(-4, 4, 50)
    v, w = unicycle_law(p, th, C, 3.0, 6.0)
    d = p - C
    e_x = d[:, 0] * np.cos(th) + d[:, 1] * np.sin(th)
    e_y = -d[:, 0] * np.sin(th) + d[:, 1] * np.cos(th)
    assert np.allclose(v, -3.0 * e_x)
    assert np.allclose(w, 6.0 * np.arctan(e_y / e_x))


def test_unicycle_kinematic_step_is_an_exact_arc() -> None:
    model = Unicycle()
    s = model.initial_state(np.array([[1.0, 0.0], [0.0, 0.0]]), yaw=[np.pi / 2, 0.3])
    u = np.array([[1.0, 1.0], [2.0, 0.0]])  # circle of radius 1 about the origin; a line
    s1 = model.step(s, u, np.pi / 2)
    assert np.allclose(s1.p[0], [0.0, 1.0], atol=1e-12)
    assert np.allclose(s1.theta[0], np.pi)
    assert np.allclose(s1.p[1], 2.0 * np.pi / 2 * np.array([np.cos(0.3), np.sin(0.3)]))
    assert np.allclose(model.velocity(s1), [[-1.0, 0.0], [2 * np.cos(0.3), 2 * np.sin(0.3)]],
                       atol=1e-12)


@pytest.mark.parametrize("dynamics", [False, True])
def test_unicycle_law_converges_from_several_headings(dynamics: bool) -> None:
    """[2.24]: under (2.21) the UGV reaches a fixed target from any heading."""
    model = Unicycle(dynamics=dynamics)
    headings = np.linspace(-np.pi, np.pi, 12, endpoint=False)
    p0 = np.tile([[1.0, 0.5]], (12, 1))
    C = np.tile([[0.3, -0.2]], (12, 1))
    s = model.initial_state(p0, yaw=headings)
    dist = [np.linalg.norm(s.p - C, axis=1)]
    for _ in range(600):
        v, w = unicycle_law(s.p, s.theta, C, 3.0, 6.0)
        s = model.step(s, np.column_stack([v, w]), 0.01)
        dist.append(np.linalg.norm(s.p - C, axis=1))
    d = np.array(dist)
    assert np.all(d[-1] < 1e-5), d[-1]
    if not dynamics:
        # d/dt |p - C|^2 = -2 k_v e_x^2 <= 0 along (2.14)
        assert np.all(np.diff(d, axis=0) <= 1e-12)
    else:
        assert np.all(np.abs(s.v) < 1e-4)


def test_unicycle_limits_and_dynamics_lag() -> None:
    model = Unicycle(v_max=0.5, w_max=1.0, dynamics=True, tau_v=0.1)
    s = model.initial_state(np.zeros((1, 2)))
    s = model.step(s, np.array([[5.0, -5.0]]), 0.1)  # one time constant
    assert np.isclose(s.v[0], 0.5 * (1 - np.exp(-1.0)), rtol=1e-6)
    for _ in range(30):
        s = model.step(s, np.array([[5.0, -5.0]]), 0.1)
        assert abs(s.v[0]) <= 0.5 and abs(s.w[0]) <= 1.0
    assert np.isclose(s.v[0], 0.5, rtol=1e-6) and np.isclose(s.w[0], -1.0, rtol=1e-6)
    kin = Unicycle(v_max=0.5, w_max=1.0)
    s = kin.step(kin.initial_state(np.zeros((1, 2))), np.array([[-5.0, 5.0]]), 0.1)
    assert s.v[0] == -0.5 and s.w[0] == 1.0
    with pytest.raises(ValueError, match="nonholonomic"):
        kin.initial_state(np.zeros((1, 2)), yaw=0.0, v=[[0.0, 1.0]])


# ---------------------------------------------------------------------------------------
# UGV by dynamic feedback linearisation [6.10] (docs/model.md A6)
# ---------------------------------------------------------------------------------------
@SETTINGS
@given(
    th=hnp.arrays(np.float64, 8, elements=st.floats(-np.pi, np.pi)),
    speed=hnp.arrays(np.float64, 8, elements=st.floats(0.5, 2.0)),
    sign=hnp.arrays(np.float64, 8, elements=st.sampled_from([-1.0, 1.0])),
    u=planar(8, -2.0, 2.0),
)
def test_fbl_linearises_to_double_integrator(th: np.ndarray, speed: np.ndarray,
                                             sign: np.ndarray, u: np.ndarray) -> None:
    model = FBLUGV()
    xi = sign * speed
    s0 = model.initial_state(np.zeros((8, 2)), yaw=th,
                             v=(xi[:, None] * np.column_stack([np.cos(th), np.sin(th)])))
    v0 = model.velocity(s0)
    h = 1e-3
    s1 = model.step(s0, u, h)
    s2 = model.step(s1, u, h)
    acc = (s2.p - 2.0 * s1.p + s0.p) / h**2
    assert np.allclose(acc, u, rtol=0, atol=1e-5)
    # over a longer step the trajectory is the double integrator's parabola (up to the
    # RK4 error, ~1e-9 here)
    dt = 0.05
    sl = model.step(s0, u, dt)
    assert np.allclose(sl.p, v0 * dt + 0.5 * u * dt**2, rtol=0, atol=1e-7)
    assert np.allclose(model.velocity(sl), v0 + u * dt, rtol=0, atol=1e-7)


def test_fbl_compensator_formula_and_printed_sign_fails() -> None:
    rng = np.random.default_rng(5)
    th, xi, u = rng.uniform(-3, 3, 50), rng.uniform(0.5, 2, 50), rng.normal(size=(50, 2))
    v, w, xi_dot = fbl_ugv(th, xi, u)
    h = np.column_stack([np.cos(th), np.sin(th)])
    hp = np.column_stack([-np.sin(th), np.cos(th)])
    # p'' = xi' h + xi w h_perp must equal u with the derived law
    assert np.allclose(xi_dot[:, None] * h + (xi * w)[:, None] * hp, u)
    assert np.array_equal(v, xi)
    w_printed = (u[:, 0] * np.cos(th) - u[:, 1] * np.sin(th)) / xi  # [6.10] as printed
    assert not np.allclose(xi_dot[:, None] * h + (xi * w_printed)[:, None] * hp, u)
    # at rest the regularised turn rate is bounded and turns towards u
    _, w0, _ = fbl_ugv(np.zeros(3), np.zeros(3), np.array([[0.0, 1e-6], [0.0, -5.0], [0, 0]]))
    assert np.all(np.isfinite(w0)) and np.all(np.abs(w0) <= 10.0 + 1e-9)
    assert w0[0] > 0 and w0[1] < 0 and w0[2] == 0


def test_fbl_pd_loop_converges_to_target() -> None:
    model = FBLUGV(v_max=1.0)
    headings = np.r_[np.linspace(-np.pi, np.pi, 8, endpoint=False), 0.0]
    p0 = np.r_[np.tile([[1.0, 0.5]], (8, 1)), [[0.0, 0.0]]]
    C = np.r_[np.tile([[0.3, -0.2]], (8, 1)), [[0.0, 1.0]]]  # last: target to the side
    s = model.initial_state(p0, yaw=headings)
    for _ in range(400):
        u = 2.0 * (C - model.position(s)) - 2.0 * model.velocity(s)
        s = model.step(s, u, 0.05)
        assert np.all(np.abs(s.xi) <= 1.0)
    assert np.all(np.linalg.norm(s.p - C, axis=1) < 1e-6)
    assert np.all(np.abs(s.xi) < 1e-6)


# ---------------------------------------------------------------------------------------
# rotorcraft [2.12, 2.13, 2.16], [3.16, 3.17]
# ---------------------------------------------------------------------------------------
def test_lqr_gains_match_closed_form() -> None:
    for b in (1 / 1.4, 1 / 0.03, 2.0):
        k1, k2 = lqr_double_integrator(b, (1.0, 0.001), 0.1)
        assert np.isclose(k1, math.sqrt(1.0 / 0.1))
        assert np.isclose(k2, math.sqrt(0.001 / 0.1 + 2.0 * math.sqrt(1.0 / 0.1) / b))
    q = Quadrotor()
    assert q.altitude_gains == pytest.approx(lqr_double_integrator(1 / 1.4, (1, 0.001), 0.1))
    assert q.yaw_gains == pytest.approx(lqr_double_integrator(1 / 0.03, (1, 0.001), 0.1))


@pytest.mark.parametrize("model", [Quadrotor(), QballX4(yaw_ref=math.radians(20))],
                         ids=["quadrotor", "qball"])
def test_rotorcraft_constant_acceleration_command_is_tracked(model: Any) -> None:
    u = np.array([[0.5, -0.3], [-1.0, 0.8], [0.0, 0.0]])
    s = model.initial_state(np.zeros((3, 2)), z_ref=[1.0, 1.5, 2.0])
    for _ in range(40):  # 2 s
        v_prev = model.velocity(s)
        s = model.step(s, u, 0.05)
    acc = (model.velocity(s) - v_prev) / 0.05
    assert np.allclose(acc, u, atol=1e-3)
    assert np.allclose(model.planar_acceleration(s), u, atol=1e-3)
    # [2.16]: pitch/roll settle on theta_d = u_x/g, phi_d = -u_y/g
    assert np.allclose(s.pitch, u[:, 0] / G, atol=1e-4)
    assert np.allclose(s.roll, -u[:, 1] / G, atol=1e-4)


@pytest.mark.parametrize("model", [Quadrotor(), QballX4(yaw_ref=math.radians(20))],
                         ids=["quadrotor", "qball"])
def test_rotorcraft_pd_converges_with_altitude_and_yaw_hold(model: Any) -> None:
    p0 = np.array([[0.0, 0.0], [1.0, -1.0], [-1.5, 0.5]])
    C = np.array([[1.0, 0.5], [-0.5, 0.3], [0.5, -1.0]])
    z_ref = np.array([1.0, 1.5, 2.0])  # distinct levels, taking off from the ground
    s = model.initial_state(p0, z=0.0, z_ref=z_ref, yaw=0.0)
    assert np.allclose(model.altitude(s), 0.0)
    max_z = np.zeros(3)
    for _ in range(12):  # 12 x 1 s
        s = run_pd(model, s, C, k1=2.0, k2=2.0, dt=0.05, steps=20)
        max_z = np.maximum(max_z, model.altitude(s))
        assert np.all(model.altitude(s) >= 0.0)
    assert np.all(np.linalg.norm(model.position(s) - C, axis=1) < 1e-3)
    assert np.all(np.linalg.norm(model.velocity(s), axis=1) < 1e-3)
    assert np.allclose(model.altitude(s), z_ref, atol=1e-3)
    assert np.all(max_z < z_ref * 1.2)  # no large overshoot of the altitude hold
    assert np.allclose(np.degrees(model.heading(s)), 20.0, atol=0.01)
    assert np.all(np.abs(s.roll) < 1e-3) and np.all(np.abs(s.pitch) < 1e-3)
    assert np.all(model.kinetic_energy(s) < 1e-5)


def test_quadrotor_attitude_loop_stability_margin() -> None:
    """k1 M = 10, k2 = 1 (Table 1 with M = 1) is stable with the default attitude loop
    (Routh bound on k1 M ~ 21) and unstable with a slow one (``wn = 5``: bound ~ 3).

    The loop is lightly damped (the attitude lag and the zero-order hold eat into k2), so
    the check is on the error envelope, not on a fixed tolerance."""
    C = np.array([[0.5, -0.3]])
    fast = Quadrotor(u_max=math.inf, diff_thrust_max=math.inf)
    s = fast.initial_state(np.zeros((1, 2)))
    err = []
    for _ in range(30):  # 30 x 1 s
        s = run_pd(fast, s, C, 10.0, 1.0, 0.02, 50)
        err.append(np.linalg.norm(fast.position(s) - C))
    assert max(err[-5:]) < 0.05 * max(err[:5])
    assert max(err[-5:]) < 5e-3
    slow = Quadrotor(u_max=math.inf, diff_thrust_max=math.inf, attitude_wn=5.0)
    s = run_pd(slow, slow.initial_state(np.zeros((1, 2))), C, 10.0, 1.0, 0.05, 200)
    assert np.linalg.norm(slow.position(s) - C) > 1.0


@pytest.mark.parametrize("model", [Quadrotor(v_max=0.8), QballX4(v_max=0.8)],
                         ids=["quadrotor", "qball"])
def test_rotorcraft_saturation_and_speed_limit(model: Any) -> None:
    s = model.initial_state(np.zeros((2, 2)))
    u = np.array([[50.0, 0.0], [-30.0, 40.0]])
    speeds = []
    for _ in range(60):
        s = model.step(s, u, 0.05)
        speeds.append(np.linalg.norm(model.velocity(s), axis=1))
        tilt = np.hypot(s.roll, s.pitch)
        assert np.all(tilt <= model.u_max / G * 1.06)  # set-point bound + PD overshoot
    sp = np.array(speeds)
    assert np.all(sp <= 0.8 + 1e-12)
    assert np.all(sp[-1] > 0.75)  # it does go at (nearly) the limit
    assert np.allclose(model.altitude(s), 1.0, atol=0.05)


def test_qball_mixer_round_trip_and_pwm_bounds() -> None:
    model = QballX4()
    T = np.array([model.m * G, 12.0])
    tau = np.array([0.1, -0.05])
    w = model.pwm(T, tau, -tau, 0.5 * tau)
    assert np.all((w >= 0) & (w <= model.pwm_max))
    # forward (3.17)
    K, L, Kp = model.K, model.L, model.K_psi
    assert np.allclose(K * w.sum(axis=1), T)
    assert np.allclose(K * L * (w[:, 0] - w[:, 1]), tau)
    assert np.allclose(K * L * (w[:, 2] - w[:, 3]), -tau)
    assert np.allclose(K * Kp * (w[:, 0] + w[:, 1] - w[:, 2] - w[:, 3]), 0.5 * tau)
    assert model.thrust_max == pytest.approx(4 * K * model.pwm_max)


def test_rotorcraft_state_setpoints_and_defaults() -> None:
    q = Quadrotor()
    s = q.initial_state(np.zeros((2, 2)))
    assert isinstance(s, RotorcraftState)
    assert np.allclose(s.z, 1.0) and np.allclose(s.z_ref, 1.0)
    assert np.allclose(s.yaw_ref, math.radians(20.0))
    hover = q.step(s, np.zeros((2, 2)), 1.0)
    assert np.allclose(hover.z, 1.0, atol=1e-9) and np.allclose(hover.p, 0.0, atol=1e-12)
    s = q.initial_state(np.zeros((2, 2)), z=[0.5, 2.0])
    assert np.allclose(s.z_ref, [0.5, 2.0])
    assert np.allclose(QballX4().initial_state(np.zeros((1, 2))).yaw_ref, 0.0)


def test_wrap_angle_and_clip_norm() -> None:
    a = np.array([np.pi, -np.pi, 3 * np.pi, 0.1, -7.0])
    w = wrap_angle(a)
    assert np.all((w > -np.pi) & (w <= np.pi))
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    x = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    y = clip_norm(x, 1.0)
    assert np.allclose(y, [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]])
    assert x[0, 0] == 3.0
    assert isinstance(FBLUGV().initial_state(np.zeros((1, 2))), FBLUGVState)
