import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from covcon import sim
from covcon.sim import Field

pytestmark = pytest.mark.usefixtures("one_numba_thread")


def test_rectangle_basic_geometry():
    f = Field.rectangle(0, 0, 4, 2)
    assert f.area == pytest.approx(8.0)
    assert f.bounds == (0.0, 0.0, 4.0, 2.0)
    assert f.diameter == pytest.approx(np.hypot(4, 2))
    assert f.contains(np.array([[1, 1], [5, 1]])).tolist() == [True, False]


def test_orientation_is_normalised_and_value_is_hashable():
    cw = Field(polygon=[(0, 0), (0, 1), (1, 1), (1, 0)])
    ccw = Field(polygon=[(0, 0), (1, 0), (1, 1), (0, 1)])
    assert cw == ccw and hash(cw) == hash(ccw)
    assert {cw: 1}[ccw] == 1


def test_obstacles_are_removed_from_the_free_area():
    f = Field.rectangle(0, 0, 10, 10, obstacles=[[(2, 2), (4, 2), (4, 4), (2, 4)]])
    assert f.area == pytest.approx(96.0)
    assert f.in_obstacle(np.array([[3, 3], [5, 5]])).tolist() == [0, -1]
    assert f.contains(np.array([[3, 3]])).tolist() == [False]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"polygon": [(0, 0), (1, 0)]}, "at least 3"),
        ({"polygon": [(0, 0), (1, 0), (2, 0)]}, "zero area"),
        ({"polygon": [(0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)]}, "convex"),
        ({"polygon": [(0, 0), (1, 1), (1, 0), (0, 1)]}, "self-intersecting"),
        ({"polygon": [(0, 0), (np.nan, 0), (1, 1)]}, "NaN"),
        ({"polygon": [(0, 0), (np.inf, 0), (1, 1)]}, "NaN or infinity"),
        ({"polygon": [(0, 0), (1, 0), (1, 1), (0, 1)],
          "obstacles": [[(0.5, 0.5), (2, 0.5), (2, 0.8)]]}, "inside the field"),
        ({"polygon": [(0, 0), (4, 0), (4, 4), (0, 4)],
          "obstacles": [[(1, 1), (2, 1), (2, 2), (1, 2)], [(1.5, 1.5), (3, 1.5), (3, 3)]]},
         "overlaps"),
    ],
)
def test_bad_fields_raise_a_clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Field(**kwargs)


def test_rectangle_rejects_bad_bounds():
    with pytest.raises(ValueError, match="x1 > x0"):
        Field.rectangle(1, 0, 0, 1)
    with pytest.raises(ValueError, match="NaN"):
        Field.rectangle(0, 0, float("nan"), 1)


def test_validate_positions_names_the_agent():
    f = Field.rectangle(0, 0, 10, 10, obstacles=[[(2, 2), (4, 2), (4, 4), (2, 4)]])
    f.validate_positions(np.array([[1, 1], [10, 10]]))  # boundary is inside
    with pytest.raises(ValueError, match=r"positions\[1\].*outside the field"):
        f.validate_positions(np.array([[1, 1], [11, 1]]))
    with pytest.raises(ValueError, match=r"positions\[0\].*inside obstacle 0"):
        f.validate_positions(np.array([[3, 3]]))


# --- bodies and configuration space (docs/model.md A12) -----------------------------------------

SQUARE = [(4, 4), (6, 4), (6, 6), (4, 6)]


def test_obstacle_distances_and_nearest_points():
    f = Field.rectangle(0, 0, 10, 10, obstacles=[SQUARE])
    dist, nearest = f.obstacle_distances(np.array([[3.0, 5.0], [5.0, 5.0], [7.0, 7.0]]))
    np.testing.assert_allclose(dist, [[1.0, 0.0, np.sqrt(2)]])
    np.testing.assert_allclose(nearest[0], [[4, 5], [5, 5], [6, 6]])
    empty = Field.rectangle(0, 0, 1, 1).obstacle_distances(np.zeros((2, 2)))
    assert empty[0].shape == (0, 2) and empty[1].shape == (0, 2, 2)


def test_free_points_keep_the_clearance_from_obstacles():
    f = Field.rectangle(0, 0, 10, 10, obstacles=[SQUARE])
    pts = np.array([[3.9, 5.0], [5.0, 5.5], [7.0, 7.0], [6.1, 6.1]])
    out = f.free_points(pts, np.full(4, 0.3))
    np.testing.assert_allclose(out[0], [3.7, 5.0], atol=1e-9)  # pushed straight out
    np.testing.assert_allclose(out[1], [5.0, 6.3], atol=1e-9)  # from inside: nearest side
    np.testing.assert_array_equal(out[2], pts[2])  # already clear: unchanged
    dist, _ = f.obstacle_distances(out)
    assert dist.min() >= 0.3 * (1 - 3.1e-4)  # the rounded corner's chords, 0.03 %
    assert np.all(f.outer_shape.covers(shapely.points(out)))
    # the configuration space is the free area shrunk around the obstacles
    assert f.free_space(0.0).equals(f.shape)
    grown = f.free_space(0.5)
    assert grown.area == pytest.approx(100 - (4 + 4 * 2 * 0.5 + np.pi * 0.25), rel=1e-3)


def test_free_points_stay_inside_the_field():
    # an obstacle 0.2 m from the edge: its inflated copy reaches past the edge
    f = Field.rectangle(0, 0, 10, 10, obstacles=[[(0.2, 4), (2, 4), (2, 6), (0.2, 6)]])
    out = f.free_points(np.array([[0.1, 5.0]]), np.array([0.5]))
    assert f.outer_shape.covers(shapely.Point(out[0]))
    assert f.obstacle_distances(out)[0].min() >= 0.5 * (1 - 3.1e-4)


# --- the navigation law keeps bodies clear (chapter 5, docs/model.md A12) -------------------------

def body_contacts(r) -> tuple[float, float]:
    """The smallest body-obstacle clearance and body-body gap over a run, m (from the
    recorded positions, independently of the engine's metrics)."""
    rad = np.array([a.body_radius for a in r.scenario.agents])
    pts = shapely.points(r.positions.reshape(-1, 2))
    clear = min((shapely.distance(shapely.Polygon(o), pts).reshape(r.positions.shape[:2])
                 - rad[None]).min() for o in r.scenario.field.obstacles)
    d = np.linalg.norm(r.positions[:, :, None] - r.positions[:, None], axis=-1)
    n = d.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return float(clear), float((d - rad[:, None] - rad[None]).min())


@st.composite
def obstacle_layouts(draw):
    """1-3 disjoint rectangles or triangles in [0, 10]^2, at least 0.6 m apart."""
    shapes: list = []
    for _ in range(draw(st.integers(1, 3))):
        cx, cy = draw(st.floats(1.5, 8.5)), draw(st.floats(1.5, 8.5))
        w, h = draw(st.floats(0.3, 1.5)), draw(st.floats(0.3, 1.5))
        ob = ([(cx - w, cy - h), (cx + w, cy - h), (cx + w, cy + h), (cx - w, cy + h)]
              if draw(st.booleans()) else [(cx - w, cy - h), (cx + w, cy - h), (cx, cy + h)])
        poly = shapely.Polygon(ob)
        if all(poly.distance(shapely.Polygon(o)) > 0.6 for o in shapes):
            shapes.append(ob)
    return shapes


@settings(max_examples=12, deadline=None, derandomize=True)
@given(obstacles=obstacle_layouts(), peak=st.tuples(st.floats(2.0, 8.0), st.floats(2.0, 8.0)),
       sigma=st.floats(0.6, 1.5), n=st.integers(4, 7), radius=st.floats(0.1, 0.3),
       seed=st.integers(0, 2**16))
def test_navigation_keeps_bodies_clear_in_random_layouts(obstacles, peak, sigma, n, radius,
                                                         seed):
    """[5.3]-[5.7] with distances from the bodies: over random obstacle layouts, priority
    peaks and team sizes, no body touches an obstacle or another body, and H drops."""
    sc = sim.parse_scenario({
        "field": {"rectangle": [0, 0, 10, 10], "obstacles": obstacles},
        "density": {"kind": "gaussian", "peaks": [{"mean": list(peak), "sigma": sigma}]},
        "agents": [{"model": "single", "body_radius": radius}] * n,
        "placement": {"kind": "random", "margin": 0.3, "min_separation": 1.0},
        "partition": {"kind": "voronoi", "resolution": 96},
        "controller": {"kind": "navigation", "r_col": 0.8, "k": 1.0},
        "cost": "weighted", "gains": {"nav": 10.0}, "v_max": 2.0, "dt": 0.05, "t_final": 6.0})
    r = sim.simulate(sc, seed=seed)
    clear, gap = body_contacts(r)
    assert clear > 0 and gap > 0, (clear, gap)
    assert r.metrics["obstacle_intrusions"].max() == 0 and r.metrics["collisions"].max() == 0
    h = r.metrics["H"]
    assert h[-1] < h[0]


def test_a_goal_inside_an_obstacle_is_moved_out_of_it():
    """The priority peaks inside the obstacle, so the centroid of the free area lies in it:
    the goal [5.4] is the nearest point r + R_col / 4 clear of it, and the body stops
    there instead of pressing into the obstacle (nor short of it: no local minimum)."""
    field = Field.rectangle(0, 0, 10, 10, obstacles=[SQUARE])
    m = sim.make_model("single", v_max=2.0)
    agents = (sim.AgentParams(id="a", model=m, body_radius=0.2, gains=sim.Gains(nav=10.0)),)
    params = sim.Params(field=field, density=sim.GaussianMixture([(5, 5)], sigma=1.0),
                        agents=agents, dt=0.05, controller="navigation", r_col=0.8,
                        resolution=128)
    s = sim.initial_state(params, np.array([[2.0, 5.0]]))
    assert field.in_obstacle(sim.observe(s, params).centroid)[0] == 0
    for _ in range(300):
        s = sim.step(s, None, params)
        assert s.last.metrics["obstacle_intrusions"] == 0
    goal_x = 4.0 - 0.2 - 0.8 / 4
    np.testing.assert_allclose(s.positions[0], [goal_x, 5.0], atol=0.01)
    assert np.linalg.norm(s.velocities[0]) < 1e-3  # at rest: no chatter at a stiff goal


@pytest.mark.parametrize("patch, where", [
    ({"field": {"rectangle": [0, 0, 1e308, 1e308]}}, "field.rectangle"),
    ({"field": {"polygon": [[0, 0], [1e300, 0], [0, 1e300]]}}, "field.polygon"),
    ({"agents": [{"id": "a", "model": "single", "p": [-1e9, 0]}]}, "agents.0.p"),
])
def test_a_coordinate_beyond_the_bound_is_refused_by_name(patch, where):
    """Coordinates past sim.MAX_COORD (10,000 km) would overflow the field's areas: the
    scenario names the field instead (an upload's 422, not a 500)."""
    data = {"name": "far", "field": {"rectangle": [0, 0, 10, 10]},
            "agents": [{"id": "a", "model": "single", "p": [1, 1]}], **patch}
    with pytest.raises(sim.ScenarioError, match=where.replace(".", r"\.")):
        sim.parse_scenario(data)
