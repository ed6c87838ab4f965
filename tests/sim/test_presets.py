"""Built-in presets: every one loads, builds and runs headless; runs are deterministic;
bad scenarios are rejected with a ScenarioError that names the field."""

from __future__ import annotations

import copy
import math
import typing

import numpy as np
import pytest

from covcon import sim
from covcon.sim import ScenarioError, parse_scenario

pytestmark = pytest.mark.usefixtures("one_numba_thread")

#: One preset per scenario of docs/model.md section 7, chapters 2-5 (plus baselines / variants).
EXPECTED = {
    "ch2-uav-ugv", "ch3-s1", "ch3-s2", "ch3-mc50", "lab3-1", "lab3-2", "lab3-3", "lab3-4",
    "lab3-all", "ch4-s1", "ch4-s1-conventional", "ch4-s2", "ch4-s2-conventional",
    "ch5-s1", "ch5-s2", "ch5-s2-plain",
}
PRESETS = sim.list_presets()
SHORT = 2.0  # s of simulated time per smoke run (covers the largest delay ramp, 0.8 s)


def test_every_scenario_of_the_source_has_a_preset():
    assert EXPECTED <= set(PRESETS), sorted(EXPECTED - set(PRESETS))


@pytest.mark.parametrize("name", PRESETS)
def test_preset_documents_itself(name):
    sc = sim.load_preset(name)
    assert sc.name == name
    assert sc.description.strip() and sc.source.strip() and sc.choices.strip()


@pytest.mark.parametrize("name", PRESETS)
def test_preset_builds_and_runs_headless(name):
    sc = sim.load_preset(name)
    params, state, _ = sim.build(sc)
    n = len(sc.agents)
    assert len(params.agents) == n and state.positions.shape == (n, 2)
    assert params.field.contains(state.positions).all()

    r = sim.simulate(sc, t_final=min(SHORT, sc.t_final))
    k = len(r.t)
    assert k == int(round(min(SHORT, sc.t_final) / sc.dt)) + 1
    for arr in (r.positions, r.velocities, r.centroids):
        assert arr.shape == (k, n, 2) and np.isfinite(arr).all()
    for arr in (r.altitudes, r.headings, r.masses):
        assert arr.shape == (k, n) and np.isfinite(arr).all()
    for key, values in r.metrics.items():
        assert values.shape == (k,), key
        assert not np.isnan(values).any(), key
        if key != "min_pairwise_distance":  # inf for a lone agent only
            assert np.isfinite(values).all(), key
    assert r.metrics["H"][0] > 0
    summary = r.summary()
    assert summary["preset"] == name and summary["agents"] == n


def test_extends_starts_from_the_base_preset():
    base, mc = sim.load_preset("ch3-s1"), sim.load_preset("ch3-mc50")
    assert mc.monte_carlo == 50 and base.monte_carlo is None
    assert mc.agents == base.agents and mc.density == base.density
    assert mc.gains == base.gains and mc.placement == base.placement
    conv = sim.load_preset("ch4-s1-conventional")
    assert conv.partition.uncertainty is False and sim.load_preset("ch4-s1").partition.uncertainty
    assert conv.agents == sim.load_preset("ch4-s1").agents


def test_faulty_agents_follow_the_source_numbering():
    # source agents 3 and 5 (ch4-s1), 3 and 7 (ch4-s2) are 0-based indices 2, 4 and 2, 6
    s1 = sim.load_preset("ch4-s1")
    assert [(i, a.id, a.delay) for i, a in enumerate(s1.agents) if a.faulty] == [
        (2, "a3", 0.5), (4, "a5", 0.8)]
    s2 = sim.load_preset("ch4-s2")
    assert [(i, a.id, a.delay) for i, a in enumerate(s2.agents) if a.faulty] == [
        (2, "a3", 0.5), (6, "a7", 0.25)]
    assert [a.health for a in s2.agents] == [1, 0.25, 0.2, 0.66, 0.33, 0.1, 1, 0.66]
    alphas = [a.alpha for a in sim.load_preset("ch3-s1").agents]
    assert np.allclose(alphas, [25 / 9] * 3 + [25 / 16] * 2 + [1] * 4 + [25 / 49])


def test_choices_say_which_values_are_not_in_the_source():
    """The values issue 15 found unrecorded, each stated as a choice where it is set."""
    ch6 = sim.load_preset("ch6-sim")
    assert ch6.search.start_delay == 100.0 and "t = 100 s (docs/model.md A10)" in ch6.choices
    for said in ("lambda = 0.9", "survival 1", "ignore_localised", "terminal_orbit"):
        assert said in ch6.choices, said
    assert (ch6.search.discount, ch6.search.survival) == (0.9, 1.0)
    for name in ("ch4-s1", "ch4-s2"):  # the link between the two faulty agents
        assert "the larger delay" in " ".join(sim.load_preset(name).choices.split()), name
    for name in ("ch6-sim-range200", "ch6-sim-range100", "ch6-sim-range75", "ch6-sim-rangehet"):
        sc = sim.load_preset(name)
        said = " ".join(sc.choices.split())
        assert sc.partition.limited == "heard" and "docs/model.md A5" in said, name
        # issue 26: why heard, and clip still one override away, with its figures
        assert "docs/model.md A13" in said and "partition.limited = clip is still selectable" \
            in said, name
        assert sc.with_overrides({"partition.limited": "clip"}).partition.limited == "clip"
    for name in ("ch5-s1", "ch5-s2"):
        assert "docs/model.md A12" in sim.load_preset(name).choices


def test_random_starts_keep_bodies_clear_of_obstacles():
    """ch5-s2 seeds 3, 9, ...: a start drawn with its body on an obstacle is drawn again;
    a given start whose body overlaps one is an error naming it."""
    sc = sim.load_preset("ch5-s2")
    for seed in (3, 9, 15, 18, 19, 24, 30, 33, 37):
        params, state, _ = sim.build(sc, seed)
        dist, _ = params.field.obstacle_distances(state.positions)
        assert (dist.min(axis=0) > 0.2).all(), seed
    bad = sim.load_preset("ch5-s1").with_overrides({"agents.0.p": [3.7, 5.5]})  # 0.1 m off
    with pytest.raises(ScenarioError, match=r"agents.p\[0\].*radius 0.2 m.*obstacle 0"):
        sim.build(bad)


def test_lab3_all_switches_scenarios_at_the_phase_boundaries():
    sc = sim.load_preset("lab3-all")
    assert [e.t for e in sc.events] == [12.0, 24.0, 36.0]
    assert sc.t_final == 48.0
    assert sc.events[1].alpha == [0.25, 0.25, 1.0, 0.04]
    assert sc.events[1].density.kind == "uniform"
    assert [pk.mean for pk in sc.events[2].density.peaks] == [(0.3, 1.0), (1.6, 0.3)]


# --- determinism ------------------------------------------------------------------------

def _arrays(r: sim.Result) -> list[np.ndarray]:
    return [r.t, r.positions, r.velocities, r.altitudes, r.headings, r.centroids, r.masses,
            *r.metrics.values()]


@pytest.mark.parametrize("name", ["ch3-s1", "ch4-s1", "ch2-uav-ugv"])
def test_same_seed_gives_identical_runs(name):
    a = sim.simulate(name, seed=3, t_final=1.0)
    b = sim.simulate(name, seed=3, t_final=1.0)
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("name", ["ch3-s1", "ch4-s2", "ch5-s2", "ch2-uav-ugv"])
def test_different_seeds_differ_for_random_placements(name):
    sc = sim.load_preset(name)
    assert any(a.p is None for a in sc.agents)
    a = sim.simulate(sc, seed=0, t_final=0.2)
    b = sim.simulate(sc, seed=1, t_final=0.2)
    assert not np.array_equal(a.positions[0], b.positions[0])
    assert a.metrics["H"][0] != b.metrics["H"][0]


def test_fixed_starts_do_not_depend_on_the_seed():
    a = sim.simulate("ch3-s2", seed=0, t_final=0.2)
    b = sim.simulate("ch3-s2", seed=7, t_final=0.2)
    np.testing.assert_array_equal(a.positions, b.positions)


# --- bad scenarios ----------------------------------------------------------------------

GOOD = {
    "field": {"rectangle": [0, 0, 10, 10]},
    "agents": [{"model": "single", "p": [1, 1]}, {"model": "single", "p": [2, 2]}],
}


def _bad(path: str, value) -> dict:
    d = copy.deepcopy(GOOD)
    node = d
    parts = path.split(".")
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    node[parts[-1]] = value
    return d


def test_the_good_scenario_parses():
    assert len(parse_scenario(GOOD).agents) == 2


@pytest.mark.parametrize(("path", "value", "names"), [
    ("bogus", 1, "bogus"),
    ("agents.0.wheels", 4, "agents.0.wheels"),
    ("agents.0.p", [math.nan, 1.0], "agents.0.p"),
    ("dt", math.inf, "dt"),
    ("agents.1.health", 1.5, "agents.1.health"),
    ("agents.0.delay", -0.5, "agents.0.delay"),
    ("links", [{"from": 0, "to": 1, "delay": -1.0}], "links.0.delay"),
    ("links", [{"from": 0, "to": 5, "delay": 0.5}], "links[0]"),
    ("links", [{"from": "nobody", "to": 1, "delay": 0.5}], "links[0]"),
    ("agents.0.model", "hovercraft", "agents.0.model"),
    ("partition", {"kind": "delaunay"}, "partition.kind"),
])
def test_bad_scenario_names_the_field(path, value, names):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(_bad(path, value))
    assert names in str(exc.value)


def test_nan_in_a_json_file_is_rejected(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"field": {"rectangle": [0, 0, 10, 10]}, '
                    '"agents": [{"p": [NaN, 1]}]}')
    with pytest.raises(ScenarioError, match="NaN"):
        sim.load_scenario(path)


def test_unknown_preset_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="unknown preset"):
        sim.load_preset("ch9-nothing")


def test_scenario_text_parses_by_format_or_file_name():
    yaml_text = "field: {rectangle: [0, 0, 10, 10]}\nagents: [{model: single, p: [1, 1]}]\n"
    json_text = '{"field": {"rectangle": [0, 0, 10, 10]}, "agents": [{"p": [1, 1]}]}'
    for text, names in ((yaml_text, ("yaml", "a.yaml", "a.yml")), (json_text, ("json", "a.json"))):
        for name in names:
            assert sim.parse_scenario_text(text, name).field.rectangle == (0, 0, 10, 10)
    with pytest.raises(ScenarioError, match="upload.yaml: not valid YAML"):
        sim.parse_scenario_text("agents: [", "upload.yaml")
    with pytest.raises(ScenarioError, match="json: not valid JSON"):
        sim.parse_scenario_text(yaml_text, "json")
    with pytest.raises(ScenarioError, match="agents"):
        sim.parse_scenario_text("field: {rectangle: [0, 0, 1, 1]}\n", "yaml")


# --- vocabularies ------------------------------------------------------------------------

@pytest.mark.parametrize(("spec", "field", "values"), [
    (sim._scenario.AgentSpec, "model", sim.MODEL_NAMES),
    (sim._scenario.AgentSpec, "source", sim.AGENT_SOURCES),
    (sim._scenario.PartitionSpec, "kind", sim.PARTITION_KINDS),
    (sim._scenario.PartitionSpec, "limited", sim.LIMITED_KINDS),
    (sim._scenario.ControllerSpec, "kind", sim.CONTROLLER_KINDS),
    (sim._scenario.DensitySpec, "kind", sim.DENSITY_KINDS),
    (sim._scenario.DensitySpec, "normalisation", sim.NORMALISATIONS),
    (sim._scenario.SearchSpec, "normalisation", sim.NORMALISATIONS),
    (sim._scenario.PlacementSpec, "kind", sim.PLACEMENT_KINDS),
    (sim._scenario.PlacementSpec, "corner", sim.CORNERS),
    (sim.Scenario, "cost", sim.COST_CHOICES),
])
def test_scenario_specs_use_the_engine_vocabularies(spec, field, values):
    assert typing.get_args(spec.model_fields[field].annotation) == values


def test_each_vocabulary_is_what_the_engine_accepts():
    from covcon.sim._vehicles import MODEL_TYPES

    assert tuple(MODEL_TYPES) == sim.MODEL_NAMES
    assert {sim.make_model(m).name for m in sim.MODEL_NAMES} == set(sim.MODEL_NAMES)
    assert {sim.make_model(m).command for m in sim.MODEL_NAMES} <= set(sim.COMMAND_KINDS)
    assert sim.COST_CHOICES == ("auto", *sim.COST_KINDS)
    hints = typing.get_type_hints(sim.Params)
    assert hints["kind"] is sim.PartitionKind and hints["limited"] is sim.LimitedKind
    assert hints["controller"] is sim.ControllerKind and hints["cost"] is sim.CostKind
    assert typing.get_type_hints(sim.AgentParams)["mode"] is sim.Mode
