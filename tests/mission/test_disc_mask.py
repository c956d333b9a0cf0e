"""The planning map's discs (the UGV's footprint, its own body's search disc, the goal) computed in
their window: the same cells as the distance on the whole grid's coordinate meshes."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.geometry.grid import GridSpec
from heteronav.mission.steps import disc_mask


@settings(max_examples=200, deadline=None)
@given(rows=st.integers(1, 40), cols=st.integers(1, 40), res=st.floats(0.01, 2.0),
       ox=st.floats(-50, 50), oy=st.floats(-50, 50), fx=st.floats(-0.5, 1.5), fy=st.floats(-0.5, 1.5),
       rad=st.floats(0.0, 30.0))
def test_disc_mask_is_the_whole_grid_distance_test(rows, cols, res, ox, oy, fx, fy, rad):
    g = GridSpec((rows, cols), res, (ox, oy))
    cx, cy = ox + fx * cols * res, oy - fy * rows * res  # inside, on the edge of, or beside the grid
    r = rad * res
    X, Y = g.xy_mesh()
    want = np.hypot(X - cx, Y - cy) <= r
    np.testing.assert_array_equal(disc_mask(g, cx, cy, r), want)


def test_disc_mask_of_a_bad_disc_is_empty():
    g = GridSpec((5, 6), 0.1, (0.0, 0.0))
    assert not disc_mask(g, np.nan, 0.0, 1.0).any() and not disc_mask(g, 0.0, 0.0, -1.0).any()


def _clear_own_body_on_meshes(terrain, start_xy, body_radius_m, search_m):
    """clear_own_body's freed cells computed on the whole grid's meshes (the reference)."""
    from scipy import ndimage

    lab, n = ndimage.label(terrain.hazard | terrain.unknown, np.ones((3, 3), bool))
    X, Y = terrain.grid.xy_mesh()
    near = np.hypot(X - start_xy[0], Y - start_xy[1]) <= search_m
    free = np.zeros(terrain.grid.shape, bool)
    for k in np.unique(lab[near & (lab > 0)]):
        m = lab == k
        cx, cy = X[m].mean(), Y[m].mean()
        if np.hypot(X[m] - cx, Y[m] - cy).max() <= body_radius_m:
            free |= m
    return free


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.floats(0.02, 0.3), body=st.floats(0.02, 0.4),
       search=st.floats(0.05, 1.0))
def test_clear_own_body_frees_the_cells_the_mesh_formula_frees(seed, density, body, search):
    from heteronav.mapping.terrain import terrain_map_from_elevation
    from heteronav.mission.steps import clear_own_body

    rng = np.random.default_rng(seed)
    g = GridSpec((60, 70), 0.02, (0.01, 1.19))
    z = np.where(rng.random(g.shape) < density, 0.3, 0.0).astype(np.float32)
    z[rng.random(g.shape) < density / 3] = np.nan
    tm = terrain_map_from_elevation(z, g)
    start = np.array([rng.uniform(0, 1.4), rng.uniform(0, 1.2)])
    free = _clear_own_body_on_meshes(tm, start, body, search)
    out = clear_own_body(tm, start, body, search)
    np.testing.assert_array_equal(out.hazard, tm.hazard & ~free)
    np.testing.assert_array_equal(out.unknown, tm.unknown & ~free)
