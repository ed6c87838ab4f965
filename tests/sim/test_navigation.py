"""sim._navigation: the goals of [5.4] from a k-d tree against the definition on all pairs."""

from __future__ import annotations

import numpy as np
import shapely

from covcon import sim
from covcon.sim._navigation import navigation_goal


def _goal_on_all_pairs(field: sim.Field, centroid: np.ndarray, p: np.ndarray,
                       radius: np.ndarray, r_col: float) -> np.ndarray:
    """[5.4]'s goal as its docstring defines it, every goal against every agent."""
    margin = r_col / 4.0
    goal = field.free_points(centroid, radius + margin)
    reach = radius[:, None] + radius[None, :] + r_col / 12.0
    near = np.linalg.norm(goal[:, None] - p[None], axis=-1) < reach
    np.fill_diagonal(near, False)
    for i in np.flatnonzero(near.any(axis=1)):
        others = shapely.union_all([shapely.Point(p[j]).buffer(reach[i, j], quad_segs=16)
                                    for j in np.flatnonzero(near[i])])
        free = field.free_space(float(radius[i] + margin)).difference(others)
        if not free.is_empty:
            goal[i] = shapely.get_coordinates(
                shapely.shortest_line(free, shapely.Point(goal[i])))[0]
    return goal


def test_goals_are_those_of_the_definition_on_all_pairs():
    moved = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        obstacles = [[(4, 4), (6, 4), (6, 6), (4, 6)]] if seed % 2 else []
        field = sim.Field.rectangle(0, 0, 10, 10, obstacles=obstacles)
        n = int(rng.integers(1, 60))
        lo, hi = (0.5, 3.5) if seed % 3 else (0.5, 9.5)  # mostly crowded
        p = rng.uniform(lo, hi, (n, 2))
        centroid = p + rng.normal(0.0, 0.3, (n, 2))
        radius = rng.uniform(0.0, 0.3, n) if seed % 4 else np.zeros(n)
        r_col = float(rng.uniform(0.2, 1.5))
        got = navigation_goal(field, centroid, p, radius, r_col)
        assert np.array_equal(got, _goal_on_all_pairs(field, centroid, p, radius, r_col)), seed
        moved += not np.array_equal(got, field.free_points(centroid, radius + r_col / 4.0))
    assert moved >= 20  # (most cases move some goal off another body)
