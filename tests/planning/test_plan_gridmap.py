import numpy as np
import pytest

from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import terrain_map_from_elevation
from heteronav.planning import GridMap, WorldXY

from planning_helpers import brute_force_inflate


def test_from_blocked_shapes_and_layers():
    b = np.zeros((4, 6), bool)
    b[1, 2] = True
    m = GridMap.from_blocked(b, 0.5, (1.0, 2.0))
    assert m.shape == (4, 6) and m.resolution_m == 0.5
    assert m.passable.dtype == bool and not m.passable[1, 2] and m.passable.sum() == 23
    assert m.cost is None and m.min_cost == 1.0


@pytest.mark.parametrize("radius_cells", [0.0, 1.0, 1.5, 2.9, 4.0])
def test_inflate_matches_brute_force(radius_cells):
    rng = np.random.default_rng(3)
    b = rng.random((25, 31)) < 0.03
    m = GridMap.from_blocked(b, 0.2).inflate(radius_cells * 0.2)
    expected = brute_force_inflate(b, radius_cells) if radius_cells > 0 else b
    np.testing.assert_array_equal(~m.passable, expected)
    assert m.robot_radius_m == pytest.approx(radius_cells * 0.2)
    # inflating again starts from the base obstacles, it does not compound
    np.testing.assert_array_equal(m.inflate(radius_cells * 0.2).passable, m.passable)


def test_inflate_rejects_negative_radius():
    with pytest.raises(ValueError, match="robot_radius_m"):
        GridMap.from_blocked(np.zeros((3, 3), bool)).inflate(-1.0)


def test_shape_mismatch_is_an_input_error():
    g = GridSpec((3, 3), 1.0)
    with pytest.raises(ValueError, match="passable: expected shape"):
        GridMap(g, np.ones((3, 4), bool), np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="cost: expected finite values > 0"):
        GridMap(g, np.ones((3, 3), bool), np.zeros((3, 3), bool), cost=np.zeros((3, 3)))


def test_from_occupancy_image_threshold():
    img = np.full((5, 5), 255, np.uint8)
    img[2, :] = 100
    img[4, 4] = 127
    m = GridMap.from_occupancy_image(img, 0.05, threshold=127)
    assert (~m.passable).sum() == 6 and not m.passable[4, 4]
    rgb = np.stack([img] * 3, axis=-1)
    np.testing.assert_array_equal(GridMap.from_occupancy_image(rgb).passable, m.passable)
    with pytest.raises(ValueError, match="threshold"):
        GridMap.from_occupancy_image(img, threshold=300)


def test_from_terrain_uses_blocked_and_cost():
    g = GridSpec((40, 40), 0.01)
    z = np.zeros((40, 40))
    z[10:20, 10:20] = 0.2  # a box: steps at its border
    t = terrain_map_from_elevation(z, g)
    m = GridMap.from_terrain(t)
    np.testing.assert_array_equal(m.base_blocked, t.blocked)
    assert m.cost is not None and np.all(np.isinf(m.cost[t.blocked]))
    assert m.min_cost >= 1.0
    assert m.elevation is not None and m.elevation.shape == (40, 40)


def test_cell_of_cells_and_world():
    m = GridMap.from_blocked(np.zeros((10, 10), bool), 0.5, (0.0, 4.5))
    assert m.cell_of((3, 4), "start") == (3, 4)
    # world (x=2.0, y=3.0) -> col 4, row 3
    assert m.cell_of(WorldXY(2.0, 3.0), "start") == (3, 4)
    assert m.cell_of(WorldXY(2.2, 3.2), "goal") == (3, 4)
    with pytest.raises(ValueError, match="start: expected integer"):
        m.cell_of((1.5, 2), "start")
    with pytest.raises(ValueError, match="goal: expected a cell"):
        m.cell_of((1, 2, 3), "goal")
    with pytest.raises(ValueError, match="x_m"):
        WorldXY(float("nan"), 0.0)


def test_planning_docstring_examples_run():
    """The Examples sections of the planning modules are doctests; run them here."""
    import doctest
    import importlib

    for name in ("api", "gridmap", "mapio", "prm", "validate"):
        mod = importlib.import_module(f"heteronav.planning.{name}")
        res = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert res.failed == 0, mod.__name__
        assert res.attempted > 0, mod.__name__
