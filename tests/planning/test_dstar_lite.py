"""D* Lite against A* from scratch: same optimal costs after arbitrary changes and start moves."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.planning._gridsearch import SQRT2, grid_search
from heteronav.planning.dstar_lite import ST_COMPACT, DStarLite, _extract
from heteronav.planning.validate import Validator


def _astar(free, cost, start, goal):
    has_cost = cost is not None
    c = cost if has_cost else np.empty((1, 1))
    h = 1.0  # every cost in these tests is >= 1
    path, g, _ = grid_search(free, c, has_cost, start[0], start[1], goal[0], goal[1], True, False, 1.0, h, SQRT2)
    return path, g


def _check_path(path, free, start, goal):
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert free[path[:, 0], path[:, 1]].all()
    steps = np.diff(path, axis=0)
    assert np.abs(steps).max() <= 1 and (np.abs(steps).sum(axis=1) > 0).all()
    for a, d in zip(path[:-1], steps):
        if abs(d[0]) + abs(d[1]) == 2:  # no corner cutting
            assert free[a[0] + d[0], a[1]] and free[a[0], a[1] + d[1]]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.floats(0.0, 0.4), use_cost=st.booleans(),
       rows=st.integers(2, 30), cols=st.integers(2, 30))
def test_dstar_matches_astar_after_changes(seed, density, use_cost, rows, cols):
    rng = np.random.default_rng(seed)
    free = rng.random((rows, cols)) >= density
    start, goal = (0, 0), (rows - 1, cols - 1)
    free[start] = free[goal] = True
    cost = 1.0 + 2.0 * rng.random((rows, cols)) if use_cost else None
    d = DStarLite(free, start, goal, cost, h_scale=1.0 if use_cost else None)
    for _ in range(6):
        path, c = d.plan()
        ref_path, ref_c = _astar(d.passable, d.cost, d.start, goal)
        if len(ref_path) == 0:
            assert len(path) == 0 and c == np.inf
        else:
            assert c == pytest.approx(ref_c, rel=1e-9)
            assert d.path_cost(path) == pytest.approx(ref_c, rel=1e-9)
            _check_path(path, d.passable, d.start, goal)
        # Move a few steps along the path, then change random cells (never the start or goal).
        if len(path) > 2:
            d.move_start(tuple(path[int(rng.integers(1, len(path) - 1))]))
        cells = rng.integers(0, [rows, cols], (int(rng.integers(1, 8)), 2))
        keep = ~((cells == d.start).all(axis=1) | (cells == goal).all(axis=1))
        new_cost = 1.0 + 2.0 * rng.random(keep.sum()) if use_cost else None
        d.update_cells(cells[keep], rng.random(keep.sum()) < 0.5, new_cost)


def test_validator_accepts_the_path_on_a_maze():
    rng = np.random.default_rng(3)
    free = rng.random((40, 40)) > 0.3
    free[0, 0] = free[39, 39] = True
    d = DStarLite(free, (0, 0), (39, 39))
    path, c = d.plan()
    ref, ref_c = _astar(free, None, (0, 0), (39, 39))
    if len(ref):
        assert c == pytest.approx(ref_c, rel=1e-12)
        v = Validator(~free, 1.0, 0.0)
        assert v.check(path.astype(float)).valid


def test_repair_expands_fewer_vertices_than_the_first_search():
    free = np.ones((120, 120), bool)
    free[20:100, 60] = False
    d = DStarLite(free, (60, 5), (60, 115))
    d.plan()
    first = d.expanded
    d.move_start((60, 8))
    d.update_cells([[60 + k, 20] for k in range(-3, 4)], [False] * 7)
    path, c = d.plan()
    assert d.expanded < first / 3
    assert c == pytest.approx(_astar(d.passable, None, (60, 8), (60, 115))[1], rel=1e-12)


def test_unreachable_then_reopened():
    free = np.ones((10, 10), bool)
    d = DStarLite(free, (0, 0), (9, 9))
    wall = [[5, c] for c in range(10)]
    d.update_cells(wall, [False] * 10)
    path, c = d.plan()
    assert len(path) == 0 and c == np.inf
    d.update_cells([[5, 4]], [True])
    path, c = d.plan()
    assert len(path) > 0 and c == pytest.approx(_astar(d.passable, None, (0, 0), (9, 9))[1])


def test_bad_input_names_the_argument():
    with pytest.raises(InputError, match="^goal"):
        DStarLite(np.ones((4, 4), bool), (0, 0), (4, 0))
    with pytest.raises(InputError, match="^passable"):
        DStarLite(np.ones(4, bool), (0, 0), (1, 1))
    d = DStarLite(np.ones((4, 4), bool), (0, 0), (3, 3))
    with pytest.raises(InputError, match="^cells"):
        d.update_cells([[9, 9]], [False])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.floats(0.0, 0.4), use_cost=st.booleans(),
       rows=st.integers(2, 40), cols=st.integers(2, 40))
def test_one_call_repair_equals_update_then_plan_and_astar(seed, density, use_cost, rows, cols):
    """repair() (the drive's hot path, one compiled call) gives what update + plan give, and A*'s
    cost; its heap compaction on long runs changes nothing; its reuse of the kept path gives the
    full greedy descent's path cell for cell, also from a start off that path."""
    rng = np.random.default_rng(seed)
    free = rng.random((rows, cols)) >= density
    start, goal = (0, 0), (rows - 1, cols - 1)
    free[start] = free[goal] = True
    cost = 1.0 + 2.0 * rng.random((rows, cols)) if use_cost else None
    a = DStarLite(free, start, goal, cost, h_scale=1.0 if use_cost else None)
    b = DStarLite(free, start, goal, cost, h_scale=1.0 if use_cost else None)
    a.plan()
    b.plan()
    for _ in range(12):
        cells = rng.integers(0, [rows, cols], (int(rng.integers(1, 12)), 2))
        cells = np.unique(cells, axis=0)
        cells = cells[~((cells == a.start).all(axis=1) | (cells == goal).all(axis=1))]
        want = rng.random(len(cells)) < 0.6
        cells, want = cells[a.passable[cells[:, 0], cells[:, 1]] != want], want[a.passable[cells[:, 0], cells[:, 1]] != want]
        a.update_passable_fast(cells.astype(np.int64), want)
        a._forget_path()  # a: the full greedy descent every time; b: the kept path reused where it can be
        pa, ca = a.plan()
        b._st[ST_COMPACT] = 0  # compact the heap before every search
        pb, cb = b.repair(cells.astype(np.int64), want)
        assert np.array_equal(pa, pb) and (ca == cb or ca == pytest.approx(cb, rel=1e-12))
        # ... and what the separate greedy descent (_extract) reads off b's own g values.
        out = np.zeros((rows * cols + 1, 2), np.int64)
        n = _extract(b._free, b._cp, b._has_cost, b._wp, b._g, b._start, b._goal, out)
        assert np.array_equal(out[:n], pb)
        ref_path, ref_c = _astar(b.passable, b.cost, b.start, goal)
        if len(ref_path) == 0:
            assert len(pb) == 0 and cb == np.inf
        else:
            assert cb == pytest.approx(ref_c, rel=1e-9)
            _check_path(pb, b.passable, b.start, goal)
            if len(pb) > 2:
                nxt = tuple(pb[1])
                # Half the time the robot strays to a free neighbour off the path (the descent
                # from there joins the kept path).
                off = [(nxt[0] + dr, nxt[1] + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)
                       if 0 <= nxt[0] + dr < rows and 0 <= nxt[1] + dc < cols and b.passable[nxt[0] + dr, nxt[1] + dc]
                       and not any((pb == (nxt[0] + dr, nxt[1] + dc)).all(axis=1))]
                if off and rng.random() < 0.5:
                    nxt = off[int(rng.integers(len(off)))]
                a.move_start(nxt)
                b.move_start(nxt)


def test_heap_growth_during_the_search_and_for_a_large_change():
    """A search that outgrows the heap (it resumes where it stopped) and a repair whose changes
    alone need more room than the heap has (nothing applied until it grew): A*'s costs."""
    rng = np.random.default_rng(5)
    free = np.ones((80, 80), bool)
    cost = 1.0 + 3.0 * rng.random((80, 80))
    d = DStarLite(free, (0, 0), (79, 79), cost, h_scale=1.0)
    d._H, d._hn = d._H[:, :32].copy(), d._hn[:32].copy()  # a small heap (the goal queued in it)
    _, c = d.plan()
    assert d._H.shape[1] > 32
    assert c == pytest.approx(_astar(free, cost, (0, 0), (79, 79))[1], rel=1e-9)
    block = np.argwhere(np.ones((40, 40), bool)) + 20  # 1600 cells: 9 heap entries each
    assert 9 * len(block) + 20 > d._H.shape[1] - int(d._st[4])
    path, c = d.repair(block.astype(np.int64), np.zeros(len(block), bool))
    free[20:60, 20:60] = False
    assert c == pytest.approx(_astar(free, cost, (0, 0), (79, 79))[1], rel=1e-9)
    _check_path(path, free, (0, 0), (79, 79))
