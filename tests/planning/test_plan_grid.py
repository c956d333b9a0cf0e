import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from heteronav.planning import GridMap, NoPath, NoPathReason, Path, WorldXY, plan, validate


def reference_length(passable, start, goal, diagonal=True, cut=False, cost=None):
    """Optimal path cost by scipy's Dijkstra on an explicitly built grid graph (independent)."""
    h, w = passable.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    moves = [(0, 1), (1, 0)] + ([(1, 1), (1, -1)] if diagonal else [])
    for r in range(h):
        for c in range(w):
            if not passable[r, c]:
                continue
            for dr, dc in moves:
                nr, nc = r + dr, c + dc
                if not (0 <= nr < h and 0 <= nc < w) or not passable[nr, nc]:
                    continue
                if dr and dc and not cut and not (passable[nr, c] and passable[r, nc]):
                    continue
                step = math.hypot(dr, dc)
                if cost is not None:
                    step *= 0.5 * (cost[r, c] + cost[nr, nc])
                rows += [idx[r, c], idx[nr, nc]]
                cols += [idx[nr, nc], idx[r, c]]
                wts += [step, step]
    m = coo_matrix((wts, (rows, cols)), shape=(h * w, h * w)).tocsr()
    return dijkstra(m, indices=idx[start])[idx[goal]]


def test_open_map_octile_length_and_path_fields():
    m = GridMap.from_blocked(np.zeros((20, 30), bool), 0.1, (0.0, 1.9))
    p = plan(m, (2, 3), (15, 25), planner="astar")
    assert isinstance(p, Path) and p
    assert p.length_cells == pytest.approx(9 + 13 * math.sqrt(2))
    assert p.length_m == pytest.approx(0.1 * (9 + 13 * math.sqrt(2)))
    assert p.cost == pytest.approx(p.length_m)
    assert p.cells.shape[1] == 2 and p.xy_m.shape == p.cells.shape
    np.testing.assert_allclose(p.cells[0], (2, 3))
    np.testing.assert_allclose(p.cells[-1], (15, 25))
    np.testing.assert_allclose(p.xy_m[0], m.grid.cell_to_world([[2, 3]])[0])
    assert p.nodes_expanded > 0 and p.time_s >= 0
    assert p.parameters == {"connectivity": 8, "cut_corners": False, "use_cost": False}
    steps = np.abs(np.diff(p.cells, axis=0))
    assert np.all(steps.max(axis=1) == 1)


@pytest.mark.parametrize("planner", ["astar", "dijkstra"])
@pytest.mark.parametrize("diagonal,cut", [(True, False), (True, True), (False, False)])
def test_matches_reference_on_random_maps(planner, diagonal, cut):
    rng = np.random.default_rng(7)
    for trial in range(4):
        b = rng.random((18, 22)) < 0.3
        b[0, 0] = b[-1, -1] = False
        m = GridMap.from_blocked(b)
        ref = reference_length(m.passable, (0, 0), (17, 21), diagonal, cut)
        p = plan(m, (0, 0), (17, 21), planner=planner, connectivity=8 if diagonal else 4, cut_corners=cut)
        if np.isinf(ref):
            assert not p and p.reason is NoPathReason.UNREACHABLE
        else:
            assert p.length_cells == pytest.approx(ref, abs=1e-9)
            assert validate(p, m).valid


def test_no_corner_cutting_by_default():
    b = np.zeros((3, 3), bool)
    b[0, 1] = True  # blocks the corner between (0, 0) and (1, 1)
    m = GridMap.from_blocked(b)
    p = plan(m, (0, 0), (1, 1))
    assert p.length_cells == pytest.approx(2.0)
    pc = plan(m, (0, 0), (1, 1), cut_corners=True)
    assert pc.length_cells == pytest.approx(math.sqrt(2))
    # the strict validator sees the cut corner; the lenient one accepts it
    assert not validate(pc.cells, m).valid
    assert validate(pc, m).valid


def test_cost_layer_matches_reference_and_detours():
    h, w = 15, 15
    cost = np.ones((h, w))
    cost[:, 5:10] = 5.0
    cost[0, 5:10] = 1.0  # a cheap corridor along the top row
    m = GridMap(GridMap.from_blocked(np.zeros((h, w), bool)).grid, np.ones((h, w), bool),
                np.zeros((h, w), bool), cost)
    p = plan(m, (7, 0), (7, 14), planner="astar")
    ref = reference_length(m.passable, (7, 0), (7, 14), cost=cost)
    assert p.cost == pytest.approx(ref)
    assert p.cells[:, 0].min() == 0  # it took the corridor
    flat = plan(m, (7, 0), (7, 14), planner="astar", use_cost=False)
    assert flat.length_cells == pytest.approx(14.0) and flat.length_cells < p.length_cells


@pytest.mark.parametrize("planner", ["astar", "dijkstra", "thetastar", "visibility", "prm", "rrtstar", "dp"])
def test_nopath_reasons(planner):
    b = np.zeros((12, 12), bool)
    b[:, 6] = True
    b[2, 2] = True
    m = GridMap.from_blocked(b)
    opts = {"rng": 0} if planner in ("prm", "rrtstar") else {}
    cases = [((2, 2), (3, 3), NoPathReason.START_BLOCKED), ((3, 3), (2, 2), NoPathReason.GOAL_BLOCKED),
             ((-1, 3), (3, 3), NoPathReason.START_OFF_MAP), ((3, 3), (3, 12), NoPathReason.GOAL_OFF_MAP),
             ((3, 3), (3, 9), NoPathReason.UNREACHABLE)]
    for s, g, reason in cases:
        res = plan(m, s, g, planner=planner, **opts)
        assert isinstance(res, NoPath) and not res
        assert res.reason is reason, (s, g, res)
        assert res.detail


def test_margin_blocked_start_reason_mentions_radius():
    b = np.zeros((10, 10), bool)
    b[5, 5] = True
    m = GridMap.from_blocked(b).inflate(2.0)
    res = plan(m, (5, 6), (0, 0))
    assert res.reason is NoPathReason.START_BLOCKED and "robot-radius" in res.detail


def test_world_metre_endpoints():
    m = GridMap.from_blocked(np.zeros((10, 10), bool), 0.5, (0.0, 4.5))
    p = plan(m, WorldXY(0.1, 4.4), WorldXY(4.5, 0.0))
    np.testing.assert_allclose(p.cells[0], (0, 0))
    np.testing.assert_allclose(p.cells[-1], (9, 9))


def test_bad_arguments_raise():
    m = GridMap.from_blocked(np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match="planner: expected one of"):
        plan(m, (0, 0), (1, 1), planner="bogus")
    with pytest.raises(ValueError, match="frobnicate: not an option"):
        plan(m, (0, 0), (1, 1), frobnicate=3)
    with pytest.raises(ValueError, match="connectivity"):
        plan(m, (0, 0), (1, 1), connectivity=6)
    with pytest.raises(ValueError, match="map: expected a GridMap"):
        plan(np.zeros((5, 5)), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="cut_corners: expected true or false"):
        plan(m, (0, 0), (1, 1), cut_corners="no")  # a non-empty string is not "true"
    assert plan(m, (0, 0), (1, 1), cut_corners=0).parameters["cut_corners"] is False
    for planner, option, value in (("dp", "block_cells", 0.5), ("prm", "k", 0.5), ("prm", "n_samples", 2.5),
                                   ("rrtstar", "n_iterations", 1e11), ("visibility", "max_vertices", 1)):
        with pytest.raises(ValueError, match=option):
            plan(m, (0, 0), (4, 4), planner=planner, **{option: value})


def test_start_equals_goal():
    m = GridMap.from_blocked(np.zeros((5, 5), bool))
    for planner in ("astar", "thetastar", "visibility", "dp"):
        p = plan(m, (2, 2), (2, 2), planner=planner)
        assert p and p.length_m == pytest.approx(0.0)


def test_diagonal_cost_option_changes_the_rule_not_the_reported_length():
    m = GridMap.from_blocked(np.zeros((10, 10), bool))
    p = plan(m, (0, 0), (6, 9), planner="astar", diagonal_cost=1.0, cut_corners=True)
    assert p.cost == pytest.approx(9.0)  # Chebyshev: 9 moves at cost 1
    assert p.length_cells >= math.hypot(6, 9)  # the polyline is still measured in the plane
    assert p.parameters["diagonal_cost"] == 1.0
    with pytest.raises(ValueError, match="diagonal_cost"):
        plan(m, (0, 0), (6, 9), diagonal_cost=2.5)


@pytest.mark.parametrize("diagonal,cut,diag_cost", [(True, False, math.sqrt(2)), (True, True, 1.0), (False, False, 1.0)])
def test_open_list_growth_does_not_change_the_result(diagonal, cut, diag_cost):
    """The compiled search doubles its heap and tie stack when full; start them tiny to force it."""
    from heteronav.planning._gridsearch import grid_search

    rng = np.random.default_rng(3)
    b = rng.random((90, 110)) < 0.3
    b[0, 0] = b[-1, -1] = False
    free = ~b
    cost = 1.0 + 3.0 * rng.random(b.shape)
    for has_cost, h_weight in ((False, 1.0), (True, 1.0), (True, 0.0)):
        args = (free, cost, has_cost, 0, 0, 89, 109, diagonal, cut, h_weight, 1.0, diag_cost)
        big = grid_search(*args)
        small = grid_search(*args, 16)
        if not big[0].shape[0]:
            assert not small[0].shape[0]
            continue
        assert small[1] == pytest.approx(big[1], abs=1e-9)
        if not has_cost and diag_cost != 1.0:
            assert big[1] == pytest.approx(reference_length(free, (0, 0), (89, 109), diagonal, cut), abs=1e-9)


def test_ties_are_expanded_deepest_first_on_open_maps():
    """With octile ties broken last-in-first-out, A* on an empty map expands little more than its path."""
    m = GridMap.from_blocked(np.zeros((400, 400), bool))
    for goal in ((399, 399), (399, 170), (13, 398)):
        p = plan(m, (0, 0), goal, planner="astar")
        assert p.length_cells == pytest.approx(reference_octile(goal), abs=1e-9)
        assert p.nodes_expanded <= 1.1 * len(p.cells)


def reference_octile(goal):
    lo, hi = sorted(goal)
    return (hi - lo) + math.sqrt(2) * lo
