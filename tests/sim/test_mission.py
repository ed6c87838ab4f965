"""Chapter 6 missions: search vehicles, map pushes (A8), per-agent priorities, presets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from covcon import sim
from covcon.sim import GaussianMixture, mission
from covcon.sim.mission import build_mission, exchange_maps, mission_step, relay_positions
from covcon.sim.table2 import table2

pytestmark = pytest.mark.usefixtures("one_numba_thread")

CH6 = ["ch6-sim", "ch6-sim-range200", "ch6-sim-range100", "ch6-sim-range75",
       "ch6-sim-rangehet", "ch6-sim-nosearch", "ch6-lab", "ch6-lab-ugv"]


def _early(name: str, **extra):
    """The preset with search from t = 0 (short runs still search)."""
    return sim.load_preset(name).with_overrides({"search.start_delay": 0.0, **extra})


def test_every_ch6_preset_exists():
    assert set(CH6) <= set(sim.list_presets())


def test_the_lab_ugv_preset_hands_its_three_ugvs_to_real_vehicles():
    params, _, _ = sim.build(sim.load_preset("ch6-lab-ugv"))
    assert [a.id for a in params.agents if a.external] == ["ugv1", "ugv2", "ugv3"]
    assert all(a.model.name == "ugv_fbl" for a in params.agents if a.external)


@pytest.mark.parametrize("name", CH6)
def test_ch6_preset_runs_headless(name):
    sc = _early(name)
    r = sim.simulate(sc, t_final=3.0)
    k = len(r.t)
    assert k == int(round(3.0 / sc.dt)) + 1
    for key in ("H", "H_exact", "H_believed", "detected_targets", "map_entropy"):
        assert r.metrics[key].shape == (k,) and np.isfinite(r.metrics[key]).all(), key
    np.testing.assert_array_equal(r.metrics["H"], r.metrics["H_exact"])
    assert r.search["positions"].shape == (k, sc.search.vehicles.count, 2)
    s = r.summary()
    assert "detected_targets" in s and "0" in s["H_at_times"]
    moved = np.abs(r.search["positions"][-1] - r.search["positions"][0]).max()
    assert (moved > 0) == sc.search.enabled


def test_mission_is_deterministic_for_a_seed():
    # search vehicles start inside a target's region, so the sensor draws matter at once
    sc = _early("ch6-sim", **{"search.vehicles.positions": [[600.0, 200.0], [650.0, 200.0],
                                                             [700.0, 200.0]]})
    a = sim.simulate(sc, seed=5, t_final=10.0)
    b = sim.simulate(sc, seed=5, t_final=10.0)
    c = sim.simulate(sc, seed=6, t_final=10.0)
    for key in a.metrics:
        np.testing.assert_array_equal(a.metrics[key], b.metrics[key])
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.search["positions"], b.search["positions"])
    # the sensor draws depend on the seed: another seed gives other maps
    assert not np.array_equal(a.metrics["map_entropy"], c.metrics["map_entropy"])


def test_random_targets_are_drawn_from_the_seed():
    sc = sim.load_preset("ch6-sim").with_overrides(
        {"search.targets.positions": None, "search.targets.regions": None})
    m1, _, _ = build_mission(sc, 1)
    m1b, _, _ = build_mission(sc, 1)
    m2, _, _ = build_mission(sc, 2)
    np.testing.assert_array_equal(m1.targets, m1b.targets)
    assert not np.allclose(m1.targets, m2.targets)
    r = m1.regions
    assert np.all((r[:, 0] <= m1.targets[:, 0]) & (m1.targets[:, 0] <= r[:, 2]))
    np.testing.assert_allclose(r[:, 2] - r[:, 0], 200.0)


def test_maps_stay_distributions():
    mp, st, rng = build_mission(_early("ch6-sim"), 0)
    for _ in range(30):
        st = mission_step(st, mp, rng)
        p = st.search.maps.p
        assert np.all(p >= 0)
        np.testing.assert_allclose(p.sum(axis=(1, 2)), 1.0, atol=1e-9)
    assert st.search.k == 60  # two decisions per engine step
    assert st.versions.max() > 0  # the service vehicles heard something


def test_exchange_keeps_old_maps_without_a_source_in_range():
    service = np.array([[0.0, 0.0], [100.0, 0.0], [190.0, 0.0], [900.0, 900.0]])
    searchers = np.array([[0.0, 50.0]])
    old = np.array([3, 1, 2, 4])
    new = exchange_maps(old, service, searchers, 7, receive_radius=60.0, comm_range=100.0)
    # 0 hears the search vehicle, 1 relays to 2 (chain within 100 m); 3 is alone: keeps 4
    np.testing.assert_array_equal(new, [7, 7, 7, 4])
    # nobody in range of anything: everyone keeps its own version
    far = exchange_maps(old, service, np.array([[500.0, 500.0]]), 9, 60.0, 50.0)
    np.testing.assert_array_equal(far, old)
    # versions never go down, per-agent ranges: a link needs both ends in range
    # (0 reaches 1 at 100 m, but 1's 95 m does not reach back; 0-2 at 190 m > 150 m)
    het = exchange_maps(np.array([5, 0, 0]), service[:3], np.zeros((0, 2)), 9, 60.0,
                        np.array([200.0, 95.0, 150.0]))
    np.testing.assert_array_equal(het, [5, 0, 0])
    het = exchange_maps(np.array([5, 0, 0]), service[:3], np.zeros((0, 2)), 9, 60.0,
                        np.array([200.0, 100.0, 150.0]))
    np.testing.assert_array_equal(het, [5, 5, 5])
    assert (exchange_maps(old, service, searchers, 0, 60.0, None) == 4).all()


def test_search_team_carries_positions_with_the_maps():
    """'heard': a service vehicle near a search vehicle tells the team what it knows and
    hears what the team knows, newest entry first; the others keep their tables; nothing
    gets older."""
    p = np.array([[0.0, 0.0], [500.0, 0.0], [900.0, 900.0]])
    heard = np.repeat(p[None], 3, axis=0)
    stamp = np.zeros((3, 3), dtype=np.int64)
    heard[0, 1], stamp[0, 1] = [480.0, 10.0], 5  # vehicle 0 heard of 1 at step 5
    h, hk, c, ck = relay_positions(heard, stamp, None, None, p, np.array([[0.0, 40.0]]),
                                   50.0, 8)
    np.testing.assert_array_equal(ck, [8, 5, 0])  # 0 itself now, 1 from 0's table
    np.testing.assert_array_equal(c[:2], [[0.0, 0.0], [480.0, 10.0]])
    np.testing.assert_array_equal(hk[1:], stamp[1:])  # out of reach: unchanged
    np.testing.assert_array_equal(h[1:], heard[1:])
    # later the team flies past vehicle 2, which learns where 0 and 1 were
    h2, hk2, c2, ck2 = relay_positions(h, hk, c, ck, p, np.array([[880.0, 900.0]]), 50.0, 20)
    np.testing.assert_array_equal(hk2[2], [8, 5, 20])
    np.testing.assert_array_equal(h2[2, :2], [[0.0, 0.0], [480.0, 10.0]])
    np.testing.assert_array_equal(ck2, [8, 5, 20])
    assert (hk2 >= hk).all() and (ck2 >= ck).all()
    # nobody near: nothing changes
    h3, hk3, _, ck3 = relay_positions(h2, hk2, c2, ck2, p, np.array([[300.0, 600.0]]), 50.0,
                                      30)
    np.testing.assert_array_equal(hk3, hk2)
    np.testing.assert_array_equal(ck3, ck2)


def test_heard_mission_relays_positions_over_the_search_team():
    """In a mission under 'heard', positions travel with the maps: a vehicle learns of
    one it was never in range of from the search team."""
    sc = _early("ch6-sim-range75", **{"partition.limited": "heard",
                                      "search.receive_radius": 400.0})
    mp, st, rng = build_mission(sc, 0)
    for _ in range(int(round(mp.push_steps)) + 1):
        st = mission_step(st, mp, rng)
    p = st.coverage.positions
    apart = np.linalg.norm(p[:, None] - p[None], axis=-1) > 75.0
    assert st.carried is not None and st.carried_k is not None
    assert (st.carried_k > 0).any()
    # someone holds a newer entry of a vehicle out of its range than the start
    hk = st.coverage.heard_k
    assert (apart & (hk > 0)).any()
    # without 'heard' the search team carries no positions
    mp2, st2, rng2 = build_mission(_early("ch6-sim-range75", **{"partition.limited": "clip"}), 0)
    assert mission_step(st2, mp2, rng2).carried is None


def test_mission_vehicle_out_of_range_keeps_its_map():
    sc = _early("ch6-sim-range75", **{"search.receive_radius": 1.0})
    mp, st, rng = build_mission(sc, 0)
    prior = st.priority[0]
    for _ in range(12):
        st = mission_step(st, mp, rng)
    assert st.search.k > 0
    assert (st.versions == 0).all()
    params = replace(mp.coverage, densities=tuple(st.priority[int(v)] for v in st.versions))
    assert all(d is prior for d in params.densities)


def test_engine_groups_agents_by_density():
    field = sim.Field.rectangle(0, 0, 10, 10)
    agents = tuple(sim.AgentParams(id=str(i), model=sim.make_model("double"))
                   for i in range(4))
    ga = GaussianMixture([(2.0, 2.0)], sigma=1.0)
    gb = GaussianMixture([(8.0, 8.0)], sigma=1.0)
    p = np.array([[2.0, 3.0], [7.0, 2.0], [3.0, 8.0], [8.0, 7.0]])
    base = sim.Params(field=field, density=ga, agents=agents, dt=0.05, resolution=128)
    mixed = replace(base, densities=(ga, ga, gb, gb))
    st = sim.initial_state(base, p)
    oa = sim.observe(st, base)
    ob = sim.observe(st, replace(base, density=gb))
    om = sim.observe(st, mixed)
    np.testing.assert_allclose(om.centroid[:2], oa.centroid[:2])
    np.testing.assert_allclose(om.centroid[2:], ob.centroid[2:])
    np.testing.assert_allclose(om.mass[2:], ob.mass[2:])
    assert not np.allclose(oa.centroid[2:], ob.centroid[2:])
    # H stays measured with the reference density
    assert om.metrics["H"] == pytest.approx(oa.metrics["H"], rel=1e-9)
    with pytest.raises(ValueError, match="densities"):
        replace(base, densities=(ga,))
    # the same object for everyone = the plain run
    same = sim.observe(st, replace(base, densities=(ga,) * 4))
    np.testing.assert_allclose(same.centroid, oa.centroid)
    # adding / removing agents keeps the tuple aligned
    st2, p2 = sim.add_agent(st, mixed, sim.AgentParams(id="x", model=sim.make_model("double")),
                            (5.0, 5.0))
    assert len(p2.densities) == 5
    _, p3 = sim.remove_agent(st2, p2, "0")
    assert p3.densities == (ga, gb, gb, ga)


@pytest.mark.slow  # a long mission run (not in scripts/test --quick)
def test_search_lowers_exact_H_against_nosearch_low_false_alarms():
    """Search beats the a-priori maps. With the source's eps = 0.1 it does on average (25
    seeds: H(240 s) 1.463e6 vs 1.872e6, -22 %) but single seeds can lose (false alarms pull
    an undetected target's map onto wrong cells), so this short check over seeds 0-2 uses
    eps = 0.02, and search from t = 0 (the preset's 100 s would leave 20 s of it)."""
    t_end = 120.0
    with_s, without = [], []
    for seed in range(3):
        a = sim.simulate(_early("ch6-sim", **{"search.eps": 0.02}), seed=seed, t_final=t_end)
        b = sim.simulate("ch6-sim-nosearch", seed=seed, t_final=t_end)
        with_s.append(a.metrics["H_exact"][-1])
        without.append(b.metrics["H_exact"][-1])
        assert a.metrics["detected_targets"][-1] >= 1
    assert np.mean(with_s) < 0.97 * np.mean(without)


def test_table2_formats_rows_and_gain():
    t = np.array([0.0, 120.0, 160.0, 200.0, 240.0])

    class R:
        def __init__(self, h):
            self.t, self.metrics = t, {"H": np.asarray(h, dtype=float)}

    txt = table2({"no limit": [R([4, 2, 1.5, 1.2, 0.75]), R([4, 2, 1.5, 1.2, 0.75])],
                  "nosearch": [{"H_at_times": {"0": 4, "120": 2, "160": 1.5, "200": 1.2,
                                               "240": 1.0}}]})
    assert "no limit" in txt and "0.5443" in txt and "nosearch" in txt
    assert "25.0 %" in txt
    # a range row also gets H / H(no limit) per time, beside the source's ratio
    txt = table2({"no limit": [R([4, 2, 1.5, 1.2, 0.75])], "75 m": [R([4, 4, 2.25, 1.8, 0.75])]})
    ratios = txt.split("H / H(no limit)")[1].splitlines()[1].split()
    assert ratios[:2] == ["75", "m"]
    assert ratios[2:] == ["1.00", "(1.00)", "2.00", "(2.07)", "1.50", "(1.43)", "1.50",
                          "(1.20)", "1.00", "(1.08)"]


# --- communication range: cells and relay (docs/model.md A5, A9) and the timeline (A10) ----------

def test_search_starts_after_the_a_priori_spreading():
    mp, _, _ = build_mission(sim.load_preset("ch6-sim"), 0)
    assert mp.start_step * mp.coverage.dt == pytest.approx(100.0)  # Fig. 6.4(a): t = 100 s
    assert sim.load_preset("ch6-lab").search.start_delay == 30.0  # the lab's own figure


@pytest.mark.parametrize(("name", "r"), [("ch6-sim-range75", 75.0), ("ch6-sim-range200", 200.0)])
def test_the_range_limits_the_service_vehicles_cells(name, r):
    """Under 'clip' (one override from the presets' 'heard', A13) each service vehicle's cell
    is the r-limited Voronoi cell V_i cap B(p_i, r / 2) (A5): the engine's masses are those
    of that partition, and less than the unlimited ones."""
    mp, st, _ = build_mission(sim.load_preset(name).with_overrides(
        {"partition.limited": "clip"}), 0)
    assert mp.coverage.comm_range == r and mp.coverage.limited == "clip"
    params = mission.engine_params(st, mp)
    obs = sim.observe(st.coverage, params)
    p, prior = st.coverage.positions, st.priority[0]
    limited = sim.partition(p, params.field, prior, comm_range=r, resolution=128)
    full = sim.partition(p, params.field, prior, resolution=128)
    np.testing.assert_allclose(obs.mass, limited.mass, rtol=1e-12)
    np.testing.assert_allclose(obs.centroid, limited.centroid, rtol=1e-12)
    assert obs.mass.sum() < 0.5 * full.mass.sum()  # bases 300-400 m apart: discs are small
    assert np.all(np.linalg.norm(obs.centroid - p, axis=1) <= r / 2)


def test_heterogeneous_ranges_clip_each_cell_to_its_own_disc():
    mp, st, _ = build_mission(sim.load_preset("ch6-sim-rangehet").with_overrides(
        {"partition.limited": "clip"}), 0)
    ranges = mission.comm_ranges(mp.coverage)
    np.testing.assert_allclose(ranges, sim.load_preset("ch6-sim-rangehet").search.comm_range)
    assert mp.coverage.comm_range is None
    params = mission.engine_params(st, mp)
    obs = sim.observe(st.coverage, params)
    p, prior = st.coverage.positions, st.priority[0]
    for i in (0, 9):  # 75 m and 200 m; the bases are farther apart than both
        own = sim.partition(p, params.field, prior, comm_range=ranges[i], resolution=128)
        assert obs.mass[i] == pytest.approx(own.mass[i], rel=1e-12)
    assert obs.mass[0] < obs.mass[9]
    # the other reading of A5: the Voronoi cell of the vehicles in range, unclipped; at the
    # bases nobody hears anybody, so each cell is the whole field
    alone = sim.observe(st.coverage, replace(params, limited="neighbours"))
    total = sim.partition(p[:1], params.field, prior, resolution=128).mass[0]
    np.testing.assert_allclose(alone.mass, total, rtol=1e-9)


def test_one_range_limits_cells_and_relay():
    """The relay reads the same range as the cells, so an operator's edit changes both; a
    mission may set it as partition.comm_range too, but not two different ones."""
    sc = _early("ch6-sim", **{"search.receive_radius": 1.0})
    mp, st, rng = build_mission(sc, 0)
    assert mission.comm_ranges(mp.coverage) is None
    # s1 at (100, 10) holds a newer map; s10 at (10, 300) is 303 m away, the rest >= 400 m
    seen = replace(st, versions=np.array([5] + [0] * 9), maps={**st.maps, 5: st.maps[0]},
                   priority={**st.priority, 5: st.priority[0]})
    st2 = mission_step(seen, mp, rng, coverage=replace(mp.coverage, comm_range=350.0))
    np.testing.assert_array_equal(st2.versions, [5] + [0] * 8 + [5])
    st3 = mission_step(seen, mp, rng, coverage=replace(mp.coverage, comm_range=250.0))
    np.testing.assert_array_equal(st3.versions, seen.versions)
    alone = sim.load_preset("ch6-sim").with_overrides({"partition.comm_range": 75.0})
    assert mission.comm_ranges(build_mission(alone, 0)[0].coverage).tolist() == [75.0] * 10
    both = alone.with_overrides({"search.comm_range": 100.0})
    with pytest.raises(sim.ScenarioError, match="set it once"):
        build_mission(both, 0)
