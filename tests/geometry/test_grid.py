import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry import GridSpec


def test_covering_grid_is_north_up():
    g = GridSpec.covering(2.0, 1.0, 0.1)
    assert g.shape == (10, 20)
    x0, x1, y0, y1 = g.extent_xy
    assert np.allclose([x0, x1, y0, y1], [0, 2, 0, 1])
    # row 0 is the north (top) edge, column 0 the west edge
    assert np.allclose(g.cell_to_world([[0, 0]]), [[0.05, 0.95]])
    assert np.allclose(g.cell_to_world([[9, 19]]), [[1.95, 0.05]])


@given(st.floats(-100, 100), st.floats(-100, 100), st.floats(0.001, 5))
@settings(max_examples=100, deadline=None)
def test_world_cell_round_trip(x, y, res):
    g = GridSpec((50, 60), res, (3.0, -2.0))
    rc = g.world_to_cell([[x, y]])
    assert np.allclose(g.cell_to_world(rc), [[x, y]], atol=1e-9 * max(1, abs(x) + abs(y)))


def test_index_and_contains():
    g = GridSpec((4, 5), 1.0, (0.0, 3.0))
    idx = g.world_to_index([[0.4, 3.4], [4.0, 0.0], [10, 10]])
    assert idx.tolist() == [[0, 0], [3, 4], [-7, 10]]
    assert g.contains(idx).tolist() == [True, True, False]


def test_rejects_bad_grid():
    with pytest.raises(InputError, match="resolution_m"):
        GridSpec((3, 3), 0.0)
    with pytest.raises(InputError, match="shape"):
        GridSpec((0, 3), 1.0)


def test_clamped_index_agrees_with_the_landing_ground_lookup():
    """The vectorised and the scalar (landing) nearest-cell lookups pick the same cell."""
    from heteronav.mission.landing.world import _Ground
    from heteronav.sim import load_scene

    scene = load_scene("lab")
    ground = _Ground(scene)
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = scene.grid.extent_xy
    xy = rng.uniform([x0 - 0.2, y0 - 0.2], [x1 + 0.2, y1 + 0.2], (500, 2))
    r, c = scene.grid.clamped_index(xy)
    z = np.where(np.isfinite(scene.truth.terrain.elevation), scene.truth.terrain.elevation, 0.0)
    assert np.array_equal(z[r, c], [ground(x, y) for x, y in xy])
