"""Property tests on random maps: no path collides, none is shorter than the straight line,
A* and Dijkstra agree, and the any-angle planners are never longer than the octile optimum."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heteronav.planning import GridMap, NoPathReason, plan, validate

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def random_problem(draw):
    h = draw(st.integers(6, 24))
    w = draw(st.integers(6, 24))
    density = draw(st.floats(0.0, 0.45))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    # a few rectangles make corners and walls
    for _ in range(draw(st.integers(0, 3))):
        r0, c0 = rng.integers(0, h), rng.integers(0, w)
        blocked[r0:r0 + rng.integers(1, 6), c0:c0 + rng.integers(1, 6)] = True
    free = np.argwhere(~blocked)
    if len(free) < 2:
        blocked[0, 0] = blocked[-1, -1] = False
        free = np.argwhere(~blocked)
    i, j = draw(st.integers(0, len(free) - 1)), draw(st.integers(0, len(free) - 1))
    radius = draw(st.sampled_from([0.0, 0.0, 1.0, 1.5]))
    return blocked, tuple(free[i]), tuple(free[j]), radius, seed


def straight(s, g):
    return math.hypot(g[0] - s[0], g[1] - s[1])


@SETTINGS
@given(random_problem())
def test_exact_planners_agree_and_never_collide(problem):
    blocked, s, g, radius, _ = problem
    m = GridMap.from_blocked(blocked).inflate(radius)
    a = plan(m, s, g, planner="astar")
    d = plan(m, s, g, planner="dijkstra")
    assert bool(a) == bool(d)
    if not a:
        assert a.reason in (NoPathReason.UNREACHABLE, NoPathReason.START_BLOCKED, NoPathReason.GOAL_BLOCKED)
        return
    assert a.length_cells == pytest.approx(d.length_cells, abs=1e-9)
    for p in (a, d):
        assert validate(p, m).valid
        assert p.length_cells >= straight(s, g) - 1e-9


@SETTINGS
@given(random_problem())
def test_any_angle_and_sampling_planners_never_collide(problem):
    blocked, s, g, radius, seed = problem
    m = GridMap.from_blocked(blocked).inflate(radius)
    a = plan(m, s, g, planner="astar")
    for planner, opts in (("thetastar", {}), ("visibility", {}), ("prm", {"rng": seed, "n_samples": 150}),
                          ("rrtstar", {"rng": seed, "n_iterations": 300, "step_cells": 4.0}), ("dp", {"block_cells": 3})):
        p = plan(m, s, g, planner=planner, **opts)
        if not a:
            assert not p
            continue
        if planner in ("thetastar", "visibility"):
            assert p, planner  # complete: they find a path whenever A* does
            assert p.length_cells <= a.length_cells + 1e-9
        if p:
            v = validate(p, m)
            assert v.valid, (planner, v)
            assert p.length_cells >= straight(s, g) - 1e-9
            np.testing.assert_allclose(p.cells[0], s)
            np.testing.assert_allclose(p.cells[-1], g)
