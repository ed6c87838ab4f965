import numpy as np
import pytest

from sim import Field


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
