"""Issue 12, field: the UGV's own blob in the estimated map is freed wherever the detected start's
telemetry error put the start; larger hazards near it are kept."""

import numpy as np

from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import HazardRules, terrain_map_from_elevation
from heteronav.mission.steps import clear_footprint, clear_own_body

RULES = HazardRules(max_slope_deg=20.0, max_step_m=0.15, step_window_m=0.3, slope_window_m=0.15, pit_depth_m=0.15)


def _map():
    g = GridSpec((100, 140), 0.05, (0.025, 4.975))
    X, Y = g.xy_mesh()
    z = np.zeros(g.shape)
    ugv = (np.abs(X - 2.0) <= 0.45) & (np.abs(Y - 2.5) <= 0.325)
    wall = (np.abs(X - 4.2) <= 0.2) & (np.abs(Y - 2.5) <= 1.5)
    z[ugv] = 0.4
    z[wall] = 2.0
    return terrain_map_from_elevation(z, g, RULES), ugv, wall


def test_the_ugv_blob_is_freed_where_the_map_has_it_and_the_wall_is_kept():
    tm, ugv, wall = _map()
    start = np.array([2.6, 2.9])  # the detected start, 0.72 m from the UGV's centre in the map
    radius = 0.5 * np.hypot(0.9, 0.65)
    # the disc around the detected start alone leaves part of the UGV's blob as hazard
    assert clear_footprint(tm, start, radius + 0.05).hazard[ugv].any()
    out = clear_own_body(tm, start, radius + RULES.step_window_m + 2 * tm.grid.resolution_m, radius + 0.05 + 1.5)
    assert not out.hazard[ugv].any() and np.isfinite(out.cost[ugv]).all()
    assert out.hazard[wall].all()  # 3 m long: not the robot
    freed = tm.hazard & ~out.hazard  # only the UGV's box and its step edges
    X, Y = tm.grid.xy_mesh()
    assert np.hypot(X[freed] - 2.0, Y[freed] - 2.5).max() <= radius + RULES.step_window_m + 0.1
    # out of reach of the search: nothing freed
    far = clear_own_body(tm, np.array([0.3, 0.3]), radius + 0.4, 0.5)
    assert np.array_equal(far.hazard, tm.hazard)
