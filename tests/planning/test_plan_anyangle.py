import math

import numpy as np
import pytest

from heteronav.planning import GridMap, plan, validate


def test_open_map_is_a_straight_line():
    m = GridMap.from_blocked(np.zeros((30, 40), bool))
    for planner in ("thetastar", "visibility"):
        p = plan(m, (2, 3), (27, 35), planner=planner)
        assert len(p.cells) == 2
        assert p.length_cells == pytest.approx(math.hypot(25, 32))


def test_square_obstacle_known_length():
    """Around one square the shortest point path hugs a corner: length known in closed form."""
    b = np.zeros((41, 41), bool)
    b[15:26, 15:26] = True
    m = GridMap.from_blocked(b)
    s, g = (20, 2), (20, 38)
    astar = plan(m, s, g, planner="astar")
    # the true shortest path over cell centres passes (14, 14)/(14, 26) or (26, 14)/(26, 26)
    best = 2 * math.hypot(6, 12) + 12
    for planner in ("thetastar", "visibility"):
        p = plan(m, s, g, planner=planner)
        assert validate(p, m).valid
        assert p.length_cells <= astar.length_cells + 1e-9
        assert p.length_cells >= 36.0
        assert p.length_cells == pytest.approx(best, rel=0.01)


def test_visibility_with_radius_is_valid_and_near_thetastar(wall_map):
    m = wall_map.inflate(0.2)
    th = plan(m, (5, 5), (55, 75), planner="thetastar")
    vis = plan(m, (5, 5), (55, 75), planner="visibility")
    assert validate(vis, m).valid and validate(th, m).valid
    assert vis.length_m <= th.length_m * 1.01
    assert vis.parameters["fallback"] is None and vis.parameters["vertices"] > 0


def test_visibility_falls_back_in_a_narrow_passage():
    b = np.ones((21, 21), bool)
    b[10, :] = False  # a one-cell corridor: no room to place offset vertices, but a straight line
    b[5:16, 2] = False
    b[5:16, 18] = False
    m = GridMap.from_blocked(b)
    p = plan(m, (5, 2), (15, 18), planner="visibility")
    assert p and validate(p, m).valid
    assert p.length_cells == pytest.approx(plan(m, (5, 2), (15, 18), planner="astar").length_cells)


def test_cut_corners_option_is_honoured():
    b = np.zeros((3, 3), bool)
    b[0, 1] = b[1, 0] = True
    m = GridMap.from_blocked(b)
    assert not plan(m, (0, 0), (2, 2), planner="thetastar")
    p = plan(m, (0, 0), (2, 2), planner="thetastar", cut_corners=True)
    assert p.length_cells == pytest.approx(math.hypot(2, 2))


def test_visibility_options_validated():
    m = GridMap.from_blocked(np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match="arc_step_deg"):
        plan(m, (0, 0), (4, 4), planner="visibility", arc_step_deg=0)
    with pytest.raises(ValueError, match="simplify_cells"):
        plan(m, (0, 0), (4, 4), planner="visibility", simplify_cells=-1)
