"""The source's claims, reproduced on the built-in presets (full runs).

Tolerances are stated per test. Convergence to a mass-centre configuration is measured as
the largest ||p_i - C_i|| at the end of the run, against 0.5 % of the field's side.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from covcon import sim

from .test_field import body_contacts

# the source's figures reproduced by full-length runs: over a minute (not in --quick)
pytestmark = [pytest.mark.usefixtures("one_numba_thread"), pytest.mark.slow]


@functools.cache
def run(name: str) -> sim.Result:
    """The preset's full run (cached: several claims read the same run)."""
    return sim.simulate(sim.load_preset(name))


def field_side(r: sim.Result) -> float:
    x0, y0, x1, y1 = r.scenario.field.rectangle
    return max(x1 - x0, y1 - y0)


def centroid_error(r: sim.Result) -> np.ndarray:
    """||p_i - C_i|| per recorded step and agent ``(K, N)``."""
    return np.linalg.norm(r.positions - r.centroids, axis=2)


def at(r: sim.Result, t: float) -> int:
    """Index of the last recorded step with time <= t."""
    return int(np.searchsorted(r.t, t + 1e-9) - 1)


def pairwise(r: sim.Result) -> np.ndarray:
    """Distances ``(K, N, N)`` with inf on the diagonal."""
    p = r.positions
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
    n = d.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


# --- chapter 3: CMWV convergence -----------------------------------------------------------

@pytest.mark.parametrize("name", ["ch3-s1", "ch3-s2", "lab3-1", "lab3-2", "lab3-3", "lab3-4"])
def test_mw_deployment_converges_to_the_cmwv(name):
    """Theorem 3.1 / Figs. 3.3-3.5, 3.10-3.14: p_i -> C_{W_i} and the velocities -> 0."""
    r = run(name)
    assert r.scenario.partition.kind == "mw" and r.scenario.cost == "weighted"
    tol = 0.005 * field_side(r)  # 5 cm on the 10 m field, 1 cm on the 2 m lab floor
    err = centroid_error(r)
    assert err[-1].max() < tol, err[-1]
    assert err[0].max() > 10 * tol  # it started away from the CMWV
    speed = np.linalg.norm(r.velocities[-1], axis=1)
    assert speed.max() < 0.01, speed  # m/s: at rest (Fig. 3.14)
    h = r.metrics["H"]
    assert h[-1] < 0.5 * h[0]  # "the cost function decreases by time significantly"


def test_uniform_lab_field_is_divided_symmetrically():
    """Lab scenario 1: equal costs, uniform phi -> four equal squares of the 2 m field."""
    r = run("lab3-1")
    np.testing.assert_allclose(r.masses[-1], 1.0, atol=0.01)  # m^2 each
    ends = np.sort(np.round(r.positions[-1], 2), axis=0)
    np.testing.assert_allclose(ends, [[0.5, 0.5], [0.5, 0.5], [1.5, 1.5], [1.5, 1.5]],
                               atol=0.01)
    assert r.metrics["H"][-1] == pytest.approx(4 / 6, rel=1e-3)  # 4 * int ||q - c||^2


def test_smaller_coefficients_get_larger_regions():
    """Lab scenario 3: "vehicles with higher operating costs (i.e., those with smaller
    coefficients) are assigned to regions with larger area"."""
    r = run("lab3-3")
    alpha = np.array([a.alpha for a in r.final_params.agents])
    area = r.masses[-1]  # uniform phi: mass = area
    order = np.argsort(alpha)
    assert area[order[0]] > area[order[1]] and area[order[0]] > area[order[2]]
    assert min(area[order[1]], area[order[2]]) > area[order[3]]
    assert area[order[1]] == pytest.approx(area[order[2]], rel=0.05)  # equal alphas
    assert area.sum() == pytest.approx(4.0, rel=1e-3)


def test_mw_agents_gather_at_both_peaks():
    """Scenario 2 (Fig. 3.4): the agents aggregate around the two important areas."""
    r = run("ch3-s2")
    p = r.positions[-1]
    peaks = np.array([[8.0, 2.0], [2.0, 8.0]])
    near = np.linalg.norm(p[:, None] - peaks[None], axis=2).min(axis=1)
    assert near.max() < 2.0, near  # every agent within 2 m (3.3 sigma) of a peak
    side = np.argmin(np.linalg.norm(p[:, None] - peaks[None], axis=2), axis=1)
    assert set(side) == {0, 1}


def test_lyapunov_function_does_not_increase_for_double_integrators():
    """(3.12): theta = sum k1 H_i + 1/2 |v_i|^2 is non-increasing under (3.11).

    The only increases come from holding the command over dt (zero-order hold): at dt =
    0.05 s they stay below 1e-3 of theta(0) per step, and halving dt shrinks them more
    than four-fold (a discretisation effect, not a property of the law).
    """
    r = run("ch3-s1")
    lyap = r.metrics["lyapunov"]
    inc = np.diff(lyap)
    assert inc.max() <= 1e-3 * lyap[0], inc.max() / lyap[0]
    assert inc[inc > 0].sum() <= 2e-3 * lyap[0]
    assert lyap[-1] < 0.5 * lyap[0]
    sc = sim.load_preset("ch3-s1")
    coarse = sim.simulate(sc, t_final=2.0).metrics["lyapunov"]
    fine = sim.simulate(sc.model_copy(update={"dt": sc.dt / 2}), t_final=2.0).metrics["lyapunov"]
    worst_coarse = max(np.diff(coarse).max(), 1e-12 * coarse[0])
    assert np.diff(fine).max() <= worst_coarse / 4
    assert fine[-1] == pytest.approx(coarse[-1], rel=0.02)


def _whole_field(sc: sim.Scenario) -> sim.Scenario:
    """Starts uniform over the whole field (0.3 m from the edge) instead of [3, 7]^2."""
    return sc.model_copy(update={"placement": sc.placement.model_copy(
        update={"region": None, "margin": 0.3})})


@pytest.mark.parametrize("starts", ["[3, 7]^2", "whole field"])
def test_monte_carlo_average_cost_decreases(starts):
    """Fig. 3.6: the average H of 50 runs from random starts decreases significantly, with
    the source's law (3.11), from the preset's [3, 7]^2 and from the whole field (where the
    agents in the Gaussian's tail barely move, see the strict xfail below, but H still
    falls). Short runs (2 s) on a coarse raster (64 pixels) to keep 100 runs cheap; the
    full preset falls further (25 s)."""
    sc = sim.load_preset("ch3-mc50").with_overrides({"partition.resolution": 64})
    sc = _whole_field(sc) if starts == "whole field" else sc
    assert sc.monte_carlo == 50 and sc.controller.law == "source"
    curves = np.array([sim.simulate(sc, seed=s, t_final=2.0).metrics["H"] for s in range(50)])
    mean = curves.mean(axis=0)
    assert mean[-1] < 0.5 * mean[0], mean[-1] / mean[0]  # measured 0.31 and 0.11
    assert np.diff(mean).max() <= 1e-6 * mean[0]
    assert np.all(curves[:, -1] < curves[:, 0])  # every one of the 50 runs: a sign test


# --- chapter 2: UAV-UGV team ----------------------------------------------------------------

def test_quadrotors_track_centroids_at_their_levels_with_yaw_20_deg():
    """Section 2.6, Figs. 2.7-2.10: planar positions -> Voronoi centroids, each UAV holds
    its altitude set-point (distinct levels) and the desired yaw of 20 deg."""
    r = run("ch2-uav-ugv")
    uav = np.array([m == "quadrotor" for m in r.models])
    assert uav.sum() == 4
    err = centroid_error(r)
    assert err[-1, uav].max() < 0.01  # m, 0.33 % of the 3 m field
    assert err[0, uav].max() > 0.1
    z_ref = np.array([a.z for a, q in zip(r.scenario.agents, uav, strict=True) if q])
    assert len(set(z_ref)) == 4  # distinct levels
    np.testing.assert_allclose(r.altitudes[0, uav], 0.0)  # take-off from the ground
    k5 = at(r, 5.0)
    assert np.abs(r.altitudes[k5:, uav] - z_ref).max() < 0.01  # m, after take-off
    assert np.diff(np.sort(r.altitudes[k5:, uav], axis=1), axis=1).min() > 0.45
    yaw = np.degrees(r.headings[k5:, uav])
    assert np.abs(yaw - 20.0).max() < 0.1  # deg
    h = r.metrics["H"]
    assert h[-1] < 0.3 * h[0]


def test_unicycle_law_converges():
    """Theorem 2.2 / (2.24): the UGVs under (2.21) reach their centroids, in the chapter 2
    team and at the end of each of the four lab scenarios run back to back."""
    r = run("ch2-uav-ugv")
    ugv = np.array([m == "unicycle" for m in r.models])
    err = centroid_error(r)
    assert err[-1, ugv].max() < 0.005  # m
    assert err[0, ugv].max() > 0.1

    lab = run("lab3-all")
    ugv = np.array([m == "unicycle" for m in lab.models])
    err = centroid_error(lab)
    phase_ends = [e.t for e in lab.scenario.events] + [lab.scenario.t_final]
    assert len(phase_ends) == 4
    for t_end in phase_ends:
        k = at(lab, t_end - 0.01)  # just before the next event
        assert err[k, ugv].max() < 0.005, (t_end, err[k])
        assert np.abs(lab.velocities[k, ugv]).max() < 0.01
    # the back-to-back run also ends each phase with the Qball at its centroid
    for t_end in phase_ends:
        assert err[at(lab, t_end - 0.01)].max() < 0.01


# --- chapter 4: delays ----------------------------------------------------------------------

def test_guaranteed_voronoi_avoids_the_collision_the_stale_baseline_makes():
    """Remark 4.2, Figs. 4.6-4.7: with faulty links, guaranteed Voronoi cells keep every
    pair apart; conventional cells from the same stale positions let the faulty agent a5
    collide (body radii from the preset)."""
    gv, conv = run("ch4-s1"), run("ch4-s1-conventional")
    radius = np.array([a.body_radius for a in gv.scenario.agents])
    assert radius.min() > 0
    contact = radius[:, None] + radius[None]
    d_gv, d_conv = pairwise(gv), pairwise(conv)
    assert (d_gv - contact[None]).min() > 0  # never in contact
    assert gv.metrics["collisions"].max() == 0
    assert d_gv.min() > d_conv.min() + 0.5  # the baseline comes much closer
    assert conv.metrics["collisions"].max() > 0
    blue = gv.ids.index("a5")
    assert (d_conv[:, blue] - contact[blue][None]).min() < 0  # the faulty agent collides
    assert (d_gv[:, blue] - contact[blue][None]).min() > 0


def test_gmw_deployment_with_faults_converges():
    """Algorithm 2 / Figs. 4.9-4.10: with faulty links and health factors, H (on the MW
    Voronoi of the true positions) decreases and the agents reach their GMW centroids."""
    r = run("ch4-s2")
    h = r.metrics["H"]
    assert h[-1] < 0.1 * h[0]
    assert np.diff(h).max() <= 1e-4 * h[0]  # non-increasing up to raster noise
    err = centroid_error(r)
    assert err[-1].max() < 0.005 * field_side(r)  # 5 cm
    assert r.metrics["collisions"].max() == 0
    assert r.metrics["neutral_mass"][-1] > 0  # guaranteed cells leave neutral regions


# --- chapter 5: navigation function ---------------------------------------------------------

@pytest.mark.parametrize("name", ["ch5-s1", "ch5-s2"])
def test_navigation_law_avoids_agents_and_obstacles_while_covering(name):
    """Section 5.4, Figs. 5.5-5.9: pairwise distances stay above R_col / 2, no body ever
    touches an obstacle or another body, and H drops to a small neighbourhood of its final
    value with every agent at rest on its centroid."""
    r = run(name)
    r_col = r.scenario.controller.r_col
    assert r.scenario.controller.kind == "navigation"
    assert r.metrics["min_pairwise_distance"].min() > r_col / 2
    assert r.metrics["obstacle_intrusions"].max() == 0 and r.metrics["collisions"].max() == 0
    clear, gap = body_contacts(r)
    assert clear > 0 and gap > 0
    h = r.metrics["H"]
    assert h[-1] < 0.1 * h[0]
    assert centroid_error(r)[-1].max() < 0.005 * field_side(r)
    # settled: a command held over dt chattered at the 2 m/s limit (sim._navigation)
    assert np.linalg.norm(r.velocities[-1], axis=1).max() < 0.05


def _corner_starts(seed: int) -> sim.Scenario:
    """ch5-s1 with its five starts drawn in the top-left corner (the source: "from up-left
    corner") instead of the preset's fixed 2-1-2 pattern."""
    sc = sim.load_preset("ch5-s1")
    return sc.model_copy(update={
        "agents": [a.model_copy(update={"p": None}) for a in sc.agents],
        "placement": sc.placement.model_copy(update={
            "kind": "corner", "corner": "nw", "spread": 2.5, "margin": 0.5,
            "min_separation": 0.8}), "seed": seed})


# ch5-s2's seeds whose bodies touched an obstacle before bodies were measured from (docs/model.md
# A12: all at the start, drawn within 0.2 m of an obstacle), and ch5-s1 from corner starts.
# Seeds 0-99 of both, full length: see docs/missions.md's table of claims.
@pytest.mark.parametrize(("name", "seed"), [("ch5-s2", s) for s in (3, 9, 15, 18, 19, 24, 30,
                                                                    33, 37)]
                         + [("ch5-s1-corner", s) for s in (1, 2, 3)])
def test_navigation_keeps_bodies_clear_over_seeds(name, seed):
    """The first 5 s (the approach, where bodies come closest) of other seeds: no body
    touches an obstacle or another body, and H falls."""
    sc = _corner_starts(seed) if name == "ch5-s1-corner" else sim.load_preset(name)
    r = sim.simulate(sc, seed=seed, t_final=5.0)
    clear, gap = body_contacts(r)
    assert clear > 0 and gap > 0, (clear, gap)
    assert r.metrics["obstacle_intrusions"].max() == 0 and r.metrics["collisions"].max() == 0
    h = r.metrics["H"]
    assert h[-1] < 0.9 * h[0]


def test_without_the_avoidance_term_an_agent_runs_into_an_obstacle():
    """The comparison run of ch5-s2 with the plain coverage law (stand-in for [70]) reaches
    a similar H but drives a vehicle into an obstacle: the avoidance is the
    navigation function's doing."""
    nav, plain = run("ch5-s2"), run("ch5-s2-plain")
    assert np.array_equal(nav.positions[0], plain.positions[0])
    assert plain.metrics["obstacle_intrusions"].max() > 0
    assert nav.metrics["obstacle_intrusions"].max() == 0
    assert plain.metrics["H"][-1] == pytest.approx(nav.metrics["H"][-1], rel=0.05)


# --- claims of the source that the engine does not reproduce (kept visible, strict) ----------
# Each would pass if the behaviour changed; the numbers are in the reasons.

@pytest.mark.xfail(strict=True, reason=(
    "Fig. 4.8 claims the guaranteed Voronoi covers better than the stale conventional one; "
    "here H_final is 2.00 (GV) vs 1.49 (conventional), and the conventional H is lower in "
    "all 20 start arrangements tried (GV 13-52 % higher): r = v_max tau = 1.0 / 1.6 m leaves "
    "36 % of the mass (1.70 of 4.79) in neutral regions and keeps neighbours >= 1.6 m from a5"))
def test_guaranteed_voronoi_covers_better_than_the_stale_baseline():
    gv, conv = run("ch4-s1"), run("ch4-s1-conventional")
    assert gv.metrics["H"][-1] < conv.metrics["H"][-1]


@pytest.mark.xfail(strict=True, reason=(
    "Fig. 4.10 claims the GMW partition covers better than the stale conventional MW one; "
    "here H_final is 1.68 (GMW) vs 1.49 (conventional MW): with single integrators the "
    "stale baseline settles on the CMWV itself, GMW on a configuration leaving 22 % of the "
    "mass (0.66 of 3.01) neutral"))
def test_gmw_covers_better_than_the_stale_baseline():
    gmw, conv = run("ch4-s2"), run("ch4-s2-conventional")
    assert gmw.metrics["H"][-1] < conv.metrics["H"][-1]


@pytest.mark.xfail(strict=True, reason=(
    "Section 5.4 says the distances stay above R_col = 0.8 m (Fig. 5.6); not with these "
    "choices (alpha = 10, dt = 0.05 s, the 2-1-2 start 1.17 m apart, distances from the "
    "bodies): ch5-s1 comes to 0.760 m. scripts/ch5_rcol_sweep.py (start spread x1-2, alpha "
    "2-20, dt 0.05 / 0.02 s): in ch5-s1 14 of 24 choices keep every pair beyond R_col, but of "
    "those where H falls below 1 % of H(0) in 40 s only 4, by at most 0.016 m (alpha 20 with "
    "dt 0.02 s; spread x2 with alpha 5); in ch5-s2 none of 48 (0.51-0.64 m: nine cells' "
    "centroids around one peak lie closer than R_col, and phi = 0 at the goal whatever beta)"))
def test_navigation_keeps_agents_beyond_r_col():
    r = run("ch5-s1")
    assert r.metrics["min_pairwise_distance"].min() > r.scenario.controller.r_col


@pytest.mark.xfail(strict=True, reason=(
    "Random starts over the whole 10 m field (the source's 'chosen randomly') do not reach "
    "the CMWV: agents whose MW cells lie in the Gaussian's tail have M_i ~ 1e-7 .. 1e-20 "
    "and the law (3.11) is proportional to M_i (a scan with k1 = 100: 3-7 of the 10 agents "
    "still 1.5-2.9 m off at t = 40 s, in each of 17 seeds); the preset starts in [3, 7]^2"))
def test_cmwv_from_random_starts_over_the_whole_field():
    r = sim.simulate(_whole_field(sim.load_preset("ch3-s1")))
    assert centroid_error(r)[-1].max() < 0.005 * field_side(r)
