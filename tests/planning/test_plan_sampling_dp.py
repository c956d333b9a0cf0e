import math

import numpy as np
import pytest

from heteronav.planning import GridMap, plan, validate
from heteronav.planning.prm import prm_radius_cells


@pytest.mark.parametrize("planner", ["prm", "rrtstar"])
def test_seeded_and_valid(planner, wall_map):
    m = wall_map.inflate(0.15)
    a = plan(m, (5, 5), (55, 75), planner=planner, rng=4)
    b = plan(m, (5, 5), (55, 75), planner=planner, rng=np.random.default_rng(4))
    assert a and validate(a, m).valid
    np.testing.assert_array_equal(a.cells, b.cells)
    straight = math.hypot(50, 70)
    assert a.length_cells >= straight
    # no better than the any-angle optimum (Theta* is near it)
    assert a.length_cells >= plan(m, (5, 5), (55, 75), planner="visibility").length_cells * 0.99


def test_prm_radius_mode_and_eq_2_1():
    assert prm_radius_cells(1000, 1e4) < prm_radius_cells(100, 1e4)
    m = GridMap.from_blocked(np.zeros((40, 40), bool))
    p = plan(m, (0, 0), (39, 39), planner="prm", connection="radius", n_samples=200, rng=1)
    assert p and p.parameters["radius_cells"] == pytest.approx(prm_radius_cells(202, 1600.0))


def test_sampling_option_errors():
    m = GridMap.from_blocked(np.zeros((10, 10), bool))
    with pytest.raises(ValueError, match="rng"):
        plan(m, (0, 0), (9, 9), planner="prm", rng="seed")
    with pytest.raises(ValueError, match="connection"):
        plan(m, (0, 0), (9, 9), planner="prm", connection="all")
    with pytest.raises(ValueError, match="goal_bias"):
        plan(m, (0, 0), (9, 9), planner="rrtstar", goal_bias=1.0)


def test_prm_too_few_samples_is_not_found_not_unreachable():
    b = np.zeros((40, 40), bool)
    b[0:39, 20] = True
    m = GridMap.from_blocked(b)
    p = plan(m, (0, 0), (0, 39), planner="prm", n_samples=3, k=1, rng=0)
    assert not p and p.reason.value == "not_found" and "samples" in p.detail


def test_dp_trades_elevation_against_distance():
    """A broad hill in the middle: with a large value weight DP walks around it."""
    h, w = 60, 60
    rr, cc = np.indices((h, w))
    z = 0.5 * np.exp(-((rr - 30) ** 2 + (cc - 30) ** 2) / (2 * 10.0 ** 2))
    m = GridMap.from_blocked(np.zeros((h, w), bool), 0.1, elevation=z)
    flat = plan(m, (30, 2), (30, 57), planner="dp", value_weight=0.0, block_cells=5)
    around = plan(m, (30, 2), (30, 57), planner="dp", value_weight=50.0, block_cells=5)
    zmax = lambda p: max(z[int(round(r)), int(round(c))] for r, c in p.cells)
    assert flat and around
    assert around.length_m > flat.length_m
    assert zmax(around) < zmax(flat) - 0.1
    assert validate(around, m).valid and validate(flat, m).valid


def test_dp_blocks_with_obstacles_are_not_traversed(wall_map):
    m = wall_map.inflate(0.1)
    p = plan(m, (5, 5), (55, 75), planner="dp", block_cells=4)
    assert p and validate(p, m).valid
    coarse = plan(m, (5, 5), (55, 75), planner="dp", block_cells=30)
    assert not coarse and "block" in coarse.detail
