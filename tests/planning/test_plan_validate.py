import math

import numpy as np
import pytest

from heteronav.planning import GridMap, Validator, validate
from heteronav.planning.validate import supercover


def brute_supercover(p0, p1, grow):
    """Cells whose closed square (grown by ``grow``) meets the segment: dense sampling + slack."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    lo = np.floor(np.minimum(p0, p1) - 1).astype(int)
    hi = np.ceil(np.maximum(p0, p1) + 1).astype(int)
    out = set()
    t = np.linspace(0, 1, 4001)
    pts = p0 + t[:, None] * (p1 - p0)
    for r in range(lo[0], hi[0] + 1):
        for c in range(lo[1], hi[1] + 1):
            d = np.maximum(np.abs(pts - (r, c)) - 0.5, 0).max(axis=1)  # Chebyshev distance to square
            if d.min() <= grow:
                out.add((r, c))
    return out


@pytest.mark.parametrize("seg", [((0, 0), (0, 5)), ((0, 0), (3, 3)), ((0.2, 0.1), (4.7, 2.3)),
                                 ((5, 1), (1, 4)), ((2, 2), (2, 2)), ((0.5, 0), (0.5, 3))])
def test_supercover_matches_dense_sampling(seg):
    got = {tuple(c) for c in supercover(*seg)}
    # every cell the segment enters is found; nothing farther than the sampling step is added
    assert brute_supercover(*seg, -1e-6) <= got <= brute_supercover(*seg, 2e-3)


def test_supercover_order_and_touch_rule():
    cells = supercover((0, 0), (2, 5))
    assert tuple(cells[0]) == (0, 0) and tuple(cells[-1]) == (2, 5)
    assert len(supercover((0, 0), (2, 2))) == 7
    assert len(supercover((0, 0), (2, 2), count_touches=False)) == 3


def test_collisions_clearance_length_exact():
    b = np.zeros((11, 11), bool)
    b[5, 8] = True
    m = GridMap.from_blocked(b, 0.1)
    v = validate(np.array([[5.0, 0.0], [5.0, 5.0]]), m, robot_radius_m=0.25)
    assert v.valid and v.collisions == 0
    assert v.min_clearance_m == pytest.approx(0.3)
    assert v.length_m == pytest.approx(0.5)
    v2 = validate(np.array([[5.0, 0.0], [5.0, 6.0]]), m, robot_radius_m=0.25)
    assert not v2.valid and v2.collisions == 1 and v2.hazard_cells_crossed == 0
    assert v2.min_clearance_m == pytest.approx(0.2)
    v3 = validate(np.array([[5.0, 0.0], [5.0, 10.0]]), m)
    assert not v3.valid and v3.hazard_cells_crossed == 1 and v3.min_clearance_m == 0.0


def test_radius_boundary_matches_inflation():
    """A cell exactly at the robot radius is blocked by inflate() and flagged by the validator."""
    b = np.zeros((9, 9), bool)
    b[4, 4] = True
    m = GridMap.from_blocked(b, 1.0).inflate(2.0)
    assert not m.passable[4, 6] and m.passable[4, 7]
    assert not validate(np.array([[0.0, 6.0], [8.0, 6.0]]), m).valid
    assert validate(np.array([[0.0, 7.0], [8.0, 7.0]]), m).valid


def test_off_map_and_slope_step_stats():
    g = GridMap.from_blocked(np.zeros((5, 5), bool), 1.0, elevation=np.tile(np.arange(5.0), (5, 1)) * 0.1,
                             slope_rad=np.full((5, 5), math.radians(10)))
    v = validate(np.array([[2.0, 0.0], [2.0, 4.0]]), g)
    assert v.max_step_m == pytest.approx(0.1) and v.max_slope_deg == pytest.approx(10.0, abs=1e-4)
    off = validate(np.array([[2.0, 3.0], [2.0, 6.0]]), g)
    assert not off.valid and off.off_map_cells == 2


def test_errors():
    m = GridMap.from_blocked(np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match="hazard: expected shape"):
        validate(np.zeros((2, 2)), m, hazard=np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match="path: expected finite"):
        validate(np.zeros((2, 3)), m)
    with pytest.raises(ValueError, match="robot_radius_m"):
        Validator(np.zeros((3, 3), bool), 1.0, -1.0)
    assert not validate(np.zeros((0, 2)), m).valid
