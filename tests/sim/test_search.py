"""Tests of the chapter-6 search module ``sim._search``: maps, Bayes updates, DP, cooperation,
the presence look-up table and the priority from the maps [6.2]-[6.4], [6.7]."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import dblquad

import covcon.sim._search as search
from covcon.sim import GridDensity
from covcon.sim._search import (
    MapGrid,
    ProbabilityMaps,
    SearchParams,
    apply_observations,
    bayes_update,
    decide,
    entropy,
    footprint_cells,
    initial_search_state,
    localised,
    map_priority,
    move,
    observe_targets,
    path_scores,
    presence_maps,
    presence_table,
    search_step,
    targets_found,
)

GAMMA, EPS = 0.9, 0.1


def small_maps() -> ProbabilityMaps:
    """Two hand-made 3 x 4 maps (a real target and a virtual one)."""
    g = MapGrid((0.0, 0.0, 4.0, 3.0), nx=4, ny=3)
    a = np.array([[0.1, 0.2, 0.0, 0.1],
                  [0.0, 0.3, 0.1, 0.0],
                  [0.05, 0.05, 0.0, 0.1]])
    b = np.full((3, 4), 1.0 / 12)
    return ProbabilityMaps(grid=g, p=np.stack([a, b]), n_targets=1)


# --------------------------------------------------------------------------------------------
# Grid, priors, footprints
# --------------------------------------------------------------------------------------------
def test_grid_cells_follow_the_grid_density_layout():
    g = MapGrid((-2.0, 1.0, 8.0, 6.0), nx=10, ny=5)
    assert (g.dx, g.dy, g.cell_area) == (1.0, 1.0, 1.0)
    xc, yc = g.centers()
    pts = np.array([[xc[3], yc[0]], [xc[9], yc[4]], [8.0, 6.0], [-2.0, 1.0], [8.01, 3.0]])
    iy, ix = g.cell_index(pts)
    assert iy.tolist() == [0, 4, 4, 0, -1] and ix.tolist() == [3, 9, 9, 0, -1]
    assert g.flat_index(pts).tolist() == [3, 49, 49, 0, -1]
    # the same cell as GridDensity's evaluation
    vals = np.arange(50.0).reshape(5, 10)
    gd = GridDensity(values=vals, bounds=g.bounds)
    inside = g.flat_index(pts) >= 0
    assert np.array_equal(gd(pts[inside]), vals.reshape(-1)[g.flat_index(pts[inside])])
    assert np.allclose(g.cell_center(np.array([3, 49])), [[xc[3], yc[0]], [xc[9], yc[4]]])


def test_prior_is_uniform_over_each_region_plus_a_virtual_map():
    g = MapGrid((0.0, 0.0, 10.0, 10.0), nx=10, ny=10)
    m = ProbabilityMaps.prior(g, [(2.0, 3.0, 4.0, 5.0), (6.5, 6.0, 8.0, 7.0)])
    assert m.p.shape == (3, 10, 10) and m.n_targets == 2
    assert m.is_virtual.tolist() == [False, False, True]
    assert np.allclose(m.p.sum(axis=(1, 2)), 1.0)
    assert np.allclose(m.p[0, 3:5, 2:4], 0.25) and m.p[0].sum() == pytest.approx(1.0)
    assert np.count_nonzero(m.p[0]) == 4
    # a partial cell gets its area share: cells x in [6.5, 7] (half) and [7, 8] (full)
    assert m.p[1, 6, 6] == pytest.approx(1 / 3) and m.p[1, 6, 7] == pytest.approx(2 / 3)
    assert np.allclose(m.p[2], 0.01)
    with pytest.raises(ValueError):
        ProbabilityMaps.prior(g, [(20.0, 20.0, 30.0, 30.0)])
    with pytest.raises(ValueError):
        ProbabilityMaps(grid=g, p=np.full((1, 10, 10), 0.02), n_targets=1)
    with pytest.raises(ValueError):
        m.p[0, 0, 0] = 1.0  # frozen


def test_footprint_is_the_cells_under_the_segment():
    g = MapGrid((0.0, 0.0, 10.0, 10.0), nx=10, ny=10)
    # along row 2 from x = 1.5 to x = 5.5: start cell excluded? no, it is swept after 1.5
    fp = footprint_cells(g, np.array([1.5, 2.5]), np.array([5.5, 2.5]))
    assert fp.tolist() == [21, 22, 23, 24, 25]
    # a diagonal crosses the cells it passes through, each once, sorted
    fp = footprint_cells(g, np.array([0.5, 0.5]), np.array([3.5, 3.5]))
    assert fp.tolist() == sorted(set(fp.tolist()))
    assert {0 * 10 + 0, 1 * 10 + 1, 2 * 10 + 2, 3 * 10 + 3} <= set(fp.tolist())
    # leaving the grid drops the outside cells
    fp = footprint_cells(g, np.array([8.5, 0.5]), np.array([12.5, 0.5]))
    assert fp.tolist() == [8, 9]


# --------------------------------------------------------------------------------------------
# Bayes updates (6.3.1)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("detected", [False, True])
def test_bayes_update_matches_the_formulas(detected):
    m = small_maps()
    omega = np.array([1, 5, 6])  # cells (0, 1), (1, 1), (1, 2)
    out = bayes_update(m, omega, detected, GAMMA, EPS)
    for l in range(2):
        p = m.p[l].reshape(-1)
        n = p[omega].sum()
        if detected:
            d = GAMMA * n + EPS * (1 - n)
            inside, outside = p * GAMMA / d, p * EPS / d
        else:
            d = (1 - GAMMA) * n + (1 - EPS) * (1 - n)
            inside, outside = p * (1 - GAMMA) / d, p * (1 - EPS) / d
        expect = outside.copy()
        expect[omega] = inside[omega]
        assert np.allclose(out.p[l].reshape(-1), expect, rtol=1e-14, atol=0)
        assert out.p[l].sum() == pytest.approx(1.0, abs=1e-15)
    # a boolean mask is the same footprint
    mask = np.zeros((3, 4), dtype=bool)
    mask.reshape(-1)[omega] = True
    assert np.array_equal(bayes_update(m, mask, detected, GAMMA, EPS).p, out.p)
    # per-map detections: map 0 detected, map 1 not
    mixed = bayes_update(m, omega, np.array([True, False]), GAMMA, EPS)
    assert np.array_equal(mixed.p[0], bayes_update(m, omega, True).p[0])
    assert np.array_equal(mixed.p[1], bayes_update(m, omega, False).p[1])


def test_not_detected_moves_mass_out_of_the_footprint_and_detected_into_it():
    m = small_maps()
    omega = np.array([1, 5, 6])
    outside = np.setdiff1d(np.arange(12), omega)
    nd = bayes_update(m, omega, False, GAMMA, EPS)
    de = bayes_update(m, omega, True, GAMMA, EPS)
    for l in range(2):
        p, q, r = m.p[l].reshape(-1), nd.p[l].reshape(-1), de.p[l].reshape(-1)
        pos_in = omega[p[omega] > 0]
        pos_out = outside[p[outside] > 0]
        assert np.all(q[pos_in] < p[pos_in]) and np.all(q[pos_out] > p[pos_out])
        assert np.all(r[pos_in] > p[pos_in]) and np.all(r[pos_out] < p[pos_out])
        assert np.all(q[p == 0] == 0) and np.all(r[p == 0] == 0)  # support never grows


def test_many_updates_keep_distributions_and_leave_inputs_alone():
    rng = np.random.default_rng(3)
    m0 = small_maps()
    before = m0.p.copy()
    m = m0
    for _ in range(2000):
        omega = rng.choice(12, size=rng.integers(1, 12), replace=False)
        keep = omega.copy()
        m = bayes_update(m, omega, rng.random(2) < 0.5, gamma=0.999, eps=0.001)
        assert np.array_equal(omega, keep)
    assert np.all(np.isfinite(m.p)) and np.all(m.p >= 0)
    assert np.allclose(m.p.sum(axis=(1, 2)), 1.0, atol=1e-12)
    assert np.array_equal(m0.p, before)
    # all the mass inside the footprint, not detected: the map cannot lose its mass
    one = ProbabilityMaps(grid=m0.grid, p=np.eye(12)[4].reshape(1, 3, 4), n_targets=1)
    for _ in range(50):
        one = bayes_update(one, np.array([4]), False, gamma=0.999, eps=0.5)
    assert one.p.reshape(-1)[4] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        bayes_update(m0, np.array([1]), False, gamma=1.0, eps=0.1)


def test_apply_observations_is_sequential_and_virtual_maps_are_never_detected():
    m = small_maps()
    fps = [np.array([1, 5]), np.array([6, 7])]
    det = np.array([[True], [False]])  # real targets only
    out = apply_observations(m, fps, det, GAMMA, EPS)
    ref = bayes_update(bayes_update(m, fps[0], [True, False]), fps[1], [False, False])
    assert np.array_equal(out.p, ref.p)


def test_observations_follow_the_sensor_model():
    rng = np.random.default_rng(0)
    fps = [np.array([3, 4, 5])] * 20000 + [np.zeros(0, dtype=np.int64)]
    det = observe_targets(fps, np.array([4, 40, -1]), GAMMA, EPS, rng)
    assert det.shape == (20001, 3)
    assert det[:-1, 0].mean() == pytest.approx(GAMMA, abs=0.01)   # true positives
    assert det[:-1, 1].mean() == pytest.approx(EPS, abs=0.01)     # false alarms
    assert det[:-1, 2].mean() == pytest.approx(EPS, abs=0.01)     # target off the grid
    assert not det[-1].any()                                      # empty footprint


def test_entropy_and_the_found_and_localised_rules():
    g = MapGrid((0.0, 0.0, 4.0, 3.0), nx=4, ny=3)
    uniform = ProbabilityMaps(grid=g, p=np.full((1, 3, 4), 1 / 12), n_targets=0)
    assert entropy(uniform)[0] == pytest.approx(math.log(12))
    peaked = ProbabilityMaps(grid=g, p=np.eye(12)[[7, 2]].reshape(2, 3, 4), n_targets=1)
    assert np.allclose(entropy(peaked), 0.0)
    assert localised(peaked).tolist() == [True, False]   # virtual maps never localised
    assert targets_found(peaked, np.array([[3.5, 1.5]])).tolist() == [True]   # cell 7
    assert targets_found(peaked, np.array([[0.5, 0.5]])).tolist() == [False]


# --------------------------------------------------------------------------------------------
# DP (6.3.2)
# --------------------------------------------------------------------------------------------
def toy(cells_probs: dict[int, float], **kw) -> tuple[search.SearchState, SearchParams]:
    """A 100 m x 100 m grid of 1 m cells, one map holding ``cells_probs``; a vehicle at the
    centre heading east, 4 m steps, horizon 2."""
    g = MapGrid((0.0, 0.0, 100.0, 100.0), nx=100, ny=100)
    p = np.zeros(g.n_cells)
    for c, v in cells_probs.items():
        p[c] = v
    maps = ProbabilityMaps(grid=g, p=p.reshape(1, 100, 100), n_targets=1)
    prm = SearchParams(speed=4.0, dt=1.0, horizon=2, cooperation=False,
                       ignore_localised=False, **kw)
    return initial_search_state(maps, np.array([[50.5, 50.5]]), 0.0), prm


def path_cells(grid: MapGrid, pos, heading: float, turns_deg, step: float) -> list[np.ndarray]:
    out = []
    p, h = np.asarray(pos, dtype=float), heading
    for a in turns_deg:
        h += math.radians(a)
        q = p + step * np.array([math.cos(h), math.sin(h)])
        out.append(footprint_cells(grid, p, q))
        p = q
    return out


def test_dp_turns_left_twice_for_a_cell_only_that_path_reaches():
    g = MapGrid((0.0, 0.0, 100.0, 100.0), nx=100, ny=100)
    # end of the left-left path: (50.5, 50.5) + 4 (cos 15, sin 15) + 4 (cos 30, sin 30)
    end = np.array([50.5 + 4 * (math.cos(math.radians(15)) + math.cos(math.radians(30))),
                    50.5 + 4 * (math.sin(math.radians(15)) + math.sin(math.radians(30)))])
    target = int(g.flat_index(end)[0])
    assert target == 53 * 100 + 57
    for a1, a2 in itertools.product((0.0, 15.0, -15.0), repeat=2):
        swept = np.concatenate(path_cells(g, (50.5, 50.5), 0.0, (a1, a2), 4.0))
        assert (target in swept) == (a1 == a2 == 15.0)
    state, prm = toy({target: 1.0}, discount=0.9)
    scores = path_scores(state, prm)
    assert scores.shape == (1, 9)
    # path (left, left) = 1 * 3 + 1; found at look-ahead step 2: lambda^2 * 1
    assert scores[0, 4] == pytest.approx(0.81)
    assert np.all(np.delete(scores[0], 4) == 0.0)
    assert decide(state, prm).tolist() == [1]
    # the mirror image cell needs two right turns
    mirror = 47 * 100 + 57
    state, prm = toy({mirror: 1.0})
    assert decide(state, prm).tolist() == [2]


def test_lookahead_path_is_the_dp_best_path_in_the_world_frame():
    g = MapGrid((0.0, 0.0, 100.0, 100.0), nx=100, ny=100)
    end = np.array([50.5 + 4 * (math.cos(math.radians(15)) + math.cos(math.radians(30))),
                    50.5 + 4 * (math.sin(math.radians(15)) + math.sin(math.radians(30)))])
    state, prm = toy({int(g.flat_index(end)[0]): 1.0})
    path = search.lookahead_paths(state, prm)
    assert path.shape == (1, 3, 2)
    np.testing.assert_allclose(path[0, 0], [50.5, 50.5])
    np.testing.assert_allclose(path[0, 2], end, atol=1e-12)
    # rotating the vehicle (and nothing in reach) rotates the path about it
    turned = search.initial_search_state(state.maps, state.positions, math.pi / 2)
    p2 = search.lookahead_paths(turned, prm)
    np.testing.assert_allclose(np.linalg.norm(np.diff(p2[0], axis=0), axis=1), 4.0)
    # the first step is where the vehicle goes next
    nxt, _, _ = search.move(state, prm, decide(state, prm))
    np.testing.assert_allclose(path[:, 1], nxt, atol=1e-12)


def test_dp_discount_trades_a_near_cell_against_a_richer_far_one():
    near = 50 * 100 + 54      # straight ahead, swept at step 1 by (straight, *)
    far = 53 * 100 + 57       # swept at step 2 by (left, left) only
    state, prm = toy({near: 0.45, far: 0.55}, discount=1.0)
    assert decide(state, prm).tolist() == [1]                 # 0.55 > 0.45
    state, prm = toy({near: 0.45, far: 0.55}, discount=0.8)
    assert decide(state, prm).tolist() == [0]                 # 0.8 * 0.45 > 0.64 * 0.55
    state, prm = toy({near: 0.45, far: 0.55}, discount=1.0, survival=0.8)
    assert decide(state, prm).tolist() == [0]                 # delta_k = 0.8^k acts alike
    sc = path_scores(state, prm)[0]
    assert sc[0] == pytest.approx(0.8 * 0.45) and sc[4] == pytest.approx(0.64 * 0.55)


def brute_scores(state, prm: SearchParams, table) -> np.ndarray:
    """[6.2]-[6.4] by explicit loops over paths, footprints and cells."""
    maps, grid = state.maps, state.maps.grid
    w = np.where(localised(maps, prm.found_threshold) & prm.ignore_localised, 0.0, 1.0)
    psum = np.tensordot(w, maps.p, axes=1).reshape(-1)
    V, T = len(state.positions), prm.horizon
    if prm.cooperation:
        pres = np.cumsum(presence_maps(grid, table, state.positions, state.headings),
                         axis=1).reshape(V, T, -1)
    out = np.zeros((V, len(prm.turn_angles_deg) ** T))
    for v in range(V):
        for p, acts in enumerate(itertools.product(prm.turn_angles_deg, repeat=T)):
            segs = path_cells(grid, state.positions[v], float(state.headings[v]), acts,
                              prm.step_length)
            seen: set[int] = set()
            total = 0.0
            for k, cells in enumerate(segs):
                new = [c for c in cells.tolist() if c not in seen]
                seen.update(new)
                rho = np.ones(len(new))
                if prm.cooperation:
                    others = sum(pres[j, k, new] for j in range(V) if j != v)
                    rho = np.exp(-np.asarray(others))
                total += (prm.discount * prm.survival) ** (k + 1) * float(
                    np.sum(rho * psum[new]))
            out[v, p] = total
    return out


@pytest.mark.parametrize("coop", [False, True])
def test_vectorised_scores_match_brute_force(coop, tmp_path):
    rng = np.random.default_rng(11)
    g = MapGrid((0.0, 0.0, 300.0, 200.0), nx=30, ny=20)
    raw = rng.random((3, 20, 30)) ** 4
    maps = ProbabilityMaps(grid=g, p=raw / raw.sum(axis=(1, 2), keepdims=True), n_targets=2)
    prm = SearchParams(speed=13.7, dt=1.0, horizon=3, discount=0.93, survival=0.97,
                       cooperation=coop, lut_rollouts=2000)
    pos = np.array([[141.3, 97.1], [150.9, 92.4], [133.2, 105.6]])
    state = initial_search_state(maps, pos, np.array([0.3, 2.1, -1.2]))
    table = presence_table(g, prm, tmp_path)
    ref = brute_scores(state, prm, table)
    free = SearchParams(**{**prm.__dict__, "terminal_orbit": False})
    got = path_scores(state, free, table)
    assert np.all(got >= 0)   # no sample leaves the grid: the scores are the gains
    assert np.allclose(got, ref, rtol=1e-12, atol=1e-15)
    # with the terminal-orbit check, feasible paths keep their gain, the others rank below
    orbit = path_scores(state, prm, table)
    ok = orbit >= 0
    assert 0 < ok.sum() < ok.size
    assert np.allclose(orbit[ok], ref[ok], rtol=1e-12) and np.all(orbit[~ok] < -3.0)


def test_paths_leaving_the_terrain_are_avoided_and_vehicles_come_back():
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    maps = ProbabilityMaps.prior(g, [(100.0, 100.0, 200.0, 200.0)])
    prm = SearchParams(speed=10.0, dt=1.0, cooperation=False)
    # heading straight at the east wall, 40 m away: every feasible path turns now
    state = initial_search_state(maps, np.array([[260.0, 150.0]]), 0.0)
    sc = path_scores(state, prm)[0]
    assert sc.max() >= 0 and sc[0] < 0           # straight all the way is infeasible
    assert decide(state, prm)[0] != 0
    # three vehicles from the south-west corner never leave the terrain
    rng = np.random.default_rng(5)
    state = initial_search_state(maps, np.array([[5.0, 5.0], [8.0, 4.0], [4.0, 8.0]]),
                                 math.radians(45))
    for _ in range(250):
        state, _rec = search_step(state, prm, np.array([[150.0, 120.0]]), rng)
        assert np.all((state.positions >= 0) & (state.positions <= 300))
    # a vehicle outside and flying away turns back in
    state = initial_search_state(maps, np.array([[150.0, 320.0]]), math.pi / 2)
    for _ in range(60):
        state, _rec = search_step(state, prm, np.array([[150.0, 120.0]]), rng)
    assert np.all((state.positions >= 0) & (state.positions <= 300))


# --------------------------------------------------------------------------------------------
# Cooperation (6.3.3) and the presence look-up table
# --------------------------------------------------------------------------------------------
def overlap(coop: bool, seed: int, cache: Path) -> tuple[int, int]:
    """Cells swept by both of two vehicles started side by side in one cell, and by either."""
    g = MapGrid((0.0, 0.0, 1000.0, 1000.0), nx=100, ny=100)
    maps = ProbabilityMaps.prior(g, [(400.0, 400.0, 600.0, 600.0)])
    prm = SearchParams(speed=10.0, dt=1.0, cooperation=coop)
    state = initial_search_state(maps, np.array([[305.0, 503.0], [305.0, 507.0]]), 0.0)
    rng = np.random.default_rng(seed)
    swept: list[set[int]] = [set(), set()]
    for _ in range(60):
        state, rec = search_step(state, prm, np.array([[530.0, 470.0]]), rng, cache_dir=cache)
        for i in range(2):
            swept[i].update(rec.footprints[i].tolist())
    return len(swept[0] & swept[1]), len(swept[0] | swept[1])


def test_cooperation_reduces_overlapping_search(tmp_path):
    with_coop = [overlap(True, s, tmp_path) for s in range(3)]
    without = [overlap(False, s, tmp_path) for s in range(3)]
    both_c, both_n = sum(o for o, _ in with_coop), sum(o for o, _ in without)
    assert both_c < both_n
    assert sum(u for _, u in with_coop) > sum(u for _, u in without)   # more ground covered


def test_presence_table_is_a_distribution_pointing_along_the_heading(tmp_path):
    g = MapGrid((0.0, 0.0, 1000.0, 1000.0), nx=100, ny=100)
    prm = SearchParams(speed=20.0, dt=1.0, lut_rollouts=4000)
    tab = presence_table(g, prm, tmp_path)
    T, R = prm.horizon, tab.radius
    assert tab.table.shape == (24, T, 2 * R + 1, 2 * R + 1)
    assert np.all(tab.table >= 0)
    assert np.allclose(tab.table.sum(axis=(2, 3)), 1.0, atol=1e-12)
    oy, ox = np.indices(tab.table.shape[2:]) - R
    for b in range(24):
        t = tab.table[b, T - 1]
        mx, my = (t * ox).sum(), (t * oy).sum()
        ang = math.atan2(my, mx)
        assert abs((ang - b * math.pi / 12 + math.pi) % (2 * math.pi) - math.pi) < 0.02
        # mean offset at a random instant of step 5: about 4.5 steps of 2 cells, less the
        # spread of the turns, plus the start cell's half
        assert 6.0 < math.hypot(mx, my) < 9.5
    # presence on the grid: the table at the vehicle's cell, clipped at the borders
    pm = presence_maps(g, tab, np.array([[505.0, 505.0], [5.0, 5.0]]), np.array([0.0, 0.0]))
    assert pm.shape == (2, T, 100, 100)
    assert np.allclose(pm[0].sum(axis=(1, 2)), 1.0)
    assert np.all(pm[1].sum(axis=(1, 2)) < 1.0)


def test_presence_table_is_cached_reloaded_and_deterministic(tmp_path, monkeypatch):
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    prm = SearchParams(speed=10.0, dt=1.0, lut_rollouts=3000, lut_seed=7)
    tab = presence_table(g, prm, tmp_path)
    files = list(tmp_path.glob("presence-*.npz"))
    assert [f.name for f in files] == [f"presence-{tab.key}.npz"]
    assert not list(tmp_path.glob(".presence-*"))     # no temporary left behind
    search._TABLE_MEMO.clear()

    def no_build(tp):
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(search, "_build_table", no_build)
    again = presence_table(g, prm, tmp_path)
    assert np.array_equal(again.table, tab.table) and again.key == tab.key
    monkeypatch.undo()
    fresh = presence_table(g, prm, use_cache=False)
    assert np.array_equal(fresh.table, tab.table)                 # deterministic for a seed
    other = presence_table(g, SearchParams(speed=10.0, dt=1.0, lut_rollouts=3000, lut_seed=8),
                           use_cache=False)
    assert other.key != tab.key and not np.array_equal(other.table, tab.table)
    # a corrupt file is rebuilt
    search._TABLE_MEMO.clear()
    files[0].write_bytes(b"not a table")
    assert np.array_equal(presence_table(g, prm, tmp_path).table, tab.table)


def test_rectangular_cells_use_the_direct_build():
    g = MapGrid((0.0, 0.0, 300.0, 150.0), nx=30, ny=30)     # cells 10 m x 5 m
    prm = SearchParams(speed=10.0, dt=1.0, lut_rollouts=2000)
    tab = presence_table(g, prm, use_cache=False)
    assert np.allclose(tab.table.sum(axis=(2, 3)), 1.0)
    R = tab.radius
    oy, ox = np.indices(tab.table.shape[2:]) - R
    t = tab.table[6, -1]                                         # heading north
    assert (t * oy).sum() > 5 * abs((t * ox).sum()) and (t * oy).sum() > 5.0


# --------------------------------------------------------------------------------------------
# Priority from the maps [6.7]
# --------------------------------------------------------------------------------------------
def test_priority_integrates_to_the_expected_targets_and_peaks_at_the_mass():
    g = MapGrid((0.0, 0.0, 400.0, 400.0), nx=40, ny=40)
    maps = ProbabilityMaps.prior(g, [(150.0, 180.0, 200.0, 230.0), (220.0, 190.0, 230.0, 200.0)])
    sigma = 20.0
    pdf = map_priority(maps, sigma, normalisation="pdf")
    assert isinstance(pdf, GridDensity) and pdf.values.shape == (40, 40)
    assert pdf.bounds == g.bounds
    assert pdf.values.sum() * g.cell_area == pytest.approx(2.0, rel=1e-9)   # 2 real targets
    src = map_priority(maps, sigma)
    assert src.values.sum() * g.cell_area == pytest.approx(2 * sigma * math.sqrt(2 * math.pi),
                                                           rel=1e-9)
    with_virtual = map_priority(maps, sigma, normalisation="pdf", include_virtual=True)
    assert with_virtual.values.sum() * g.cell_area < 3.0          # the virtual map is cut off
    assert with_virtual.values.sum() * g.cell_area > 2.5
    # the second map's whole mass sits in cell (19, 22): the priority peaks there
    one = ProbabilityMaps(grid=g, p=maps.p[1:2], n_targets=1)
    phi = map_priority(one, sigma, normalisation="pdf").values
    assert np.unravel_index(np.argmax(phi), phi.shape) == (19, 22)
    assert np.allclose(phi[19, 22 + 5], phi[19, 22 - 5]) and np.allclose(phi[19 + 3, 22],
                                                                          phi[19 - 3, 22])
    assert np.all(np.isfinite(phi)) and np.all(phi >= 0)


def test_priority_matches_the_cell_integrals_of_the_kernel():
    g = MapGrid((0.0, 0.0, 50.0, 30.0), nx=10, ny=6)      # 5 m cells
    rng = np.random.default_rng(2)
    raw = rng.random((1, 6, 10))
    maps = ProbabilityMaps(grid=g, p=raw / raw.sum(), n_targets=1)
    sigma = 4.0
    phi = map_priority(maps, sigma).values
    xc, yc = g.centers()
    c = 1.0 / (sigma * math.sqrt(2 * math.pi))                  # the source's kernel [6.9]
    for iy, ix in [(0, 0), (2, 7), (5, 9)]:
        q = np.array([xc[ix], yc[iy]])
        ref = 0.0
        for cy, cx in itertools.product(range(6), range(10)):
            def kernel(y: float, x: float, q: np.ndarray = q) -> float:
                return c * math.exp(-((x - q[0]) ** 2 + (y - q[1]) ** 2) / (2 * sigma**2))

            val, _ = dblquad(kernel, 5.0 * cx, 5.0 * cx + 5, 5.0 * cy, 5.0 * cy + 5,
                             epsabs=1e-13)
            ref += maps.p[0, cy, cx] / g.cell_area * val
        assert phi[iy, ix] == pytest.approx(ref, rel=1e-7)


# --------------------------------------------------------------------------------------------
# The mission
# --------------------------------------------------------------------------------------------
REGIONS = [(100.0, 600.0, 300.0, 800.0), (600.0, 600.0, 800.0, 800.0),
           (400.0, 100.0, 600.0, 300.0)]


def mission(seed: int, steps: int, cache: Path) -> search.SearchState:
    """Section 6.5's layout: 1 km square, 3 targets + the virtual one, 3 vehicles from the
    south-west corner (10 m steps, with the cost-to-go extension)."""
    g = MapGrid((0.0, 0.0, 1000.0, 1000.0), nx=100, ny=100)
    maps = ProbabilityMaps.prior(g, REGIONS)
    prm = SearchParams(speed=10.0, dt=1.0, terminal_weight=2.0)
    state = initial_search_state(maps, np.array([[20.0, 20.0], [40.0, 20.0], [20.0, 40.0]]),
                                 math.radians(45))
    targets = np.array([[150.0, 700.0], [700.0, 650.0], [500.0, 200.0]])
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        state, _rec = search_step(state, prm, targets, rng, cache_dir=cache)
    return state


def test_search_lowers_entropy_finds_targets_and_is_deterministic(tmp_path):
    g = MapGrid((0.0, 0.0, 1000.0, 1000.0), nx=100, ny=100)
    h0 = entropy(ProbabilityMaps.prior(g, REGIONS))
    truth = np.array([[150.0, 700.0], [700.0, 650.0], [500.0, 200.0]])
    runs = [mission(seed, 200, tmp_path) for seed in range(4)]
    for a in runs:
        h = entropy(a.maps)
        assert np.all(h <= h0 + 1e-12) and h[:3].sum() < h0[:3].sum() - 0.3
        assert np.all((a.found_step > 0) == a.found) and np.all(a.found_step <= 200)
        assert np.all(a.found[targets_found(a.maps, truth)])      # found is latched
        assert np.all(np.isfinite(a.maps.p)) and np.allclose(a.maps.p.sum(axis=(1, 2)), 1.0)
    assert sum(int(a.found.sum()) for a in runs) >= 1
    a, b = runs[0], mission(0, 200, tmp_path)
    assert np.array_equal(a.maps.p, b.maps.p) and np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.found_step, b.found_step)
    assert not np.array_equal(a.maps.p, runs[1].maps.p)


def test_entropy_falls_as_search_proceeds_on_a_target_map(tmp_path):
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    maps = ProbabilityMaps.prior(g, [(100.0, 100.0, 200.0, 200.0)], virtual=False)
    prm = SearchParams(speed=10.0, dt=1.0)
    state = initial_search_state(maps, np.array([[150.0, 20.0], [170.0, 20.0]]), math.pi / 2)
    rng = np.random.default_rng(4)
    hs = [entropy(state.maps)[0]]
    for _ in range(4):
        for _ in range(15):
            state, _rec = search_step(state, prm, np.array([[135.0, 160.0]]), rng,
                                      cache_dir=tmp_path)
        hs.append(entropy(state.maps)[0])
    assert hs[0] == pytest.approx(math.log(100))
    assert hs[-1] < hs[0] - 0.5
    assert sum(b < a for a, b in itertools.pairwise(hs)) >= 3


def small_region_found(weight: float, seed: int, cache: Path) -> int:
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    maps = ProbabilityMaps.prior(g, [(120.0, 120.0, 180.0, 180.0)])
    prm = SearchParams(speed=10.0, dt=1.0, terminal_weight=weight)
    state = initial_search_state(maps, np.array([[150.0, 30.0], [170.0, 30.0]]), math.pi / 2)
    rng = np.random.default_rng(seed)
    for _ in range(100):
        state, _rec = search_step(state, prm, np.array([[135.0, 162.0]]), rng, cache_dir=cache)
    return int(state.found.sum())


def test_cost_to_go_extension_is_off_by_default_and_brings_vehicles_back(tmp_path):
    assert SearchParams(speed=1.0, dt=1.0).terminal_weight == 0.0
    # a 60 m region, 38 m turning radius: without a cost-to-go the rolling horizon drifts off
    with_ctg = sum(small_region_found(2.0, s, tmp_path) for s in range(3))
    without = sum(small_region_found(0.0, s, tmp_path) for s in range(3))
    assert with_ctg > without and with_ctg >= 2


def test_step_pieces_are_pure():
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    maps = ProbabilityMaps.prior(g, [(100.0, 100.0, 200.0, 200.0)])
    pos = np.array([[150.0, 150.0], [100.0, 120.0]])
    hd = np.array([0.5, -2.0])
    state = initial_search_state(maps, pos, hd)
    pos[0, 0] = 0.0
    assert state.positions[0, 0] == 150.0
    prm = SearchParams(speed=10.0, dt=1.0, cooperation=False)
    acts = np.array([1, 2])
    new_pos, new_hd, fps = move(state, prm, acts)
    assert np.allclose(new_pos[0], [150 + 10 * math.cos(0.5 + math.radians(15)),
                                    150 + 10 * math.sin(0.5 + math.radians(15))])
    assert new_hd[1] == pytest.approx(-2.0 - math.radians(15))
    assert fps[0].tolist() == footprint_cells(g, state.positions[0], new_pos[0]).tolist()
    assert acts.tolist() == [1, 2] and state.positions[0, 0] == 150.0
    with pytest.raises(ValueError):
        state.positions[0, 0] = 1.0


def test_bad_inputs_are_refused_and_far_off_vehicles_stay_finite(tmp_path):
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    maps = ProbabilityMaps.prior(g, [(100.0, 100.0, 200.0, 200.0)])
    for bad in ({"speed": 0.0}, {"dt": math.nan}, {"horizon": 0}, {"discount": 1.5},
                {"gamma": 1.0}, {"eps": 0.0}, {"found_threshold": 0.0},
                {"terminal_weight": -1.0}, {"turn_angles_deg": ()}):
        with pytest.raises(ValueError):
            SearchParams(**{"speed": 10.0, "dt": 1.0, **bad})
    with pytest.raises(ValueError):
        MapGrid((0.0, 0.0, -1.0, 1.0))
    with pytest.raises(ValueError):
        initial_search_state(maps, np.array([[np.nan, 0.0]]), 0.0)
    prm = SearchParams(speed=10.0, dt=1.0, lut_rollouts=500, terminal_weight=1.0)
    table = presence_table(g, prm, tmp_path)
    other = presence_table(g, SearchParams(speed=20.0, dt=1.0, lut_rollouts=500), tmp_path)
    far = initial_search_state(maps, np.array([[1e7, -3e6], [150.0, 150.0]]),
                               np.array([1.0, math.pi]))
    sc = path_scores(far, prm, table)
    assert np.all(np.isfinite(sc)) and np.all(sc[0] < 0)
    with pytest.raises(ValueError):
        path_scores(far, prm, other)                # a table for other vehicles
    assert table.heading_bin(np.array([math.pi, -math.pi, 0.01])).tolist() == [12, 12, 0]


def test_an_unwritable_cache_only_warns(tmp_path):
    g = MapGrid((0.0, 0.0, 300.0, 300.0), nx=30, ny=30)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    prm = SearchParams(speed=10.0, dt=1.0, lut_rollouts=500, lut_seed=99)
    with pytest.warns(RuntimeWarning, match="not cached"):
        tab = presence_table(g, prm, blocker / "sub")
    assert np.allclose(tab.table.sum(axis=(2, 3)), 1.0)
