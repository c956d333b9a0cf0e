"""The terrain map's rim rule (issue 12, lab hazard recall): a known cell beside a hazard whose step is
beyond anything the map's open ground shows is part of that hazard's edge."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import HazardRules, terrain_map_from_elevation
from heteronav.mapping.terrain_build import TerrainBuildConfig, rim_mask, terrain_from_fused

GRID = GridSpec((80, 100), 0.01, (0.005, 0.795))
RULES = HazardRules()  # 3 cm step over 5 cm, 20 deg


def _soft_box(rng, floor_mm: float = 1.5, soft_cells: float = 1.5, shift_cells: int = 1):
    """A map from images of a 10 cm box on a floor: its sides softened over about ``soft_cells``
    cells (tanh), the whole map ``shift_cells`` cells east of the truth (a common horizontal
    error), ``floor_mm`` of noise; and the truth's hazard, the step rule on the sharp box."""
    r, c = np.mgrid[0:GRID.rows, 0:GRID.cols]

    def outside(shift):  # Chebyshev distance outside the box's outline [cells]
        return np.maximum(np.abs(r - 40) - 10, np.abs(c - 50 - shift) - 10)

    z = 0.05 * (1 - np.tanh(outside(shift_cells) / soft_cells)) + rng.normal(0, floor_mm / 1000, GRID.shape)
    truth = terrain_map_from_elevation(0.10 * (outside(0) <= 0), GRID, RULES).hazard
    return z, truth


def test_rim_rule_adds_the_soft_edges_foot_and_nothing_in_open_ground():
    """A map shifted two cells east of the truth misses the box's western rim; the rule takes back
    part of it (and adds as much again on the eastern side: it trades precision for recall)."""
    rng = np.random.default_rng(3)
    z, truth = _soft_box(rng, soft_cells=2.0, shift_cells=2)
    tm = terrain_map_from_elevation(z, GRID, RULES)
    missed = truth & ~tm.hazard
    assert missed.sum() > 20  # the step rule alone leaves the trailing side's rim
    rim = rim_mask(tm.hazard, tm.step_m, tm.unknown, GRID, RULES, 99.9)
    assert rim.any() and not (rim & tm.hazard).any()
    grown = tm.hazard | rim
    assert (truth & ~grown).sum() < 0.8 * missed.sum()  # the trailing rim partly regained ...
    assert (rim & truth).sum() >= 0.2 * rim.sum()  # ... at the price of false alarms on the far side
    # every added cell is known, beside a hazard, and steeper than the open floor ever is
    from scipy import ndimage

    assert np.all(ndimage.binary_dilation(tm.hazard)[rim]) and not tm.unknown[rim].any()
    far = ~ndimage.binary_dilation(tm.hazard, iterations=10)
    assert tm.step_m[rim].min() > np.percentile(tm.step_m[far], 99.0)


def test_rim_rule_on_a_floor_without_hazards_adds_nothing_and_never_exceeds_the_limit():
    rng = np.random.default_rng(4)
    z = rng.normal(0, 0.002, GRID.shape)
    tm = terrain_map_from_elevation(z, GRID, RULES)
    assert not tm.hazard.any()
    assert not rim_mask(tm.hazard, tm.step_m, tm.unknown, GRID, RULES).any()
    # a hazard with no open ground around it (the whole grid within its reach): nothing added
    hz = np.zeros(GRID.shape, bool)
    hz[::6, ::6] = True
    assert not rim_mask(hz, tm.step_m, tm.unknown, GRID, RULES).any()


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 3.0), st.floats(0.5, 4.0), st.integers(-2, 2))
def test_rim_rule_only_grows_hazards_by_one_ring_of_known_cells(seed, floor_mm, soft, shift):
    rng = np.random.default_rng(seed)
    z, _ = _soft_box(rng, floor_mm, soft, shift)
    z[rng.random(GRID.shape) < 0.05] = np.nan  # unknown cells
    cfg_off = TerrainBuildConfig(median_cells=1, raised=False, shadow=False)
    off = terrain_from_fused(z.astype(np.float32), np.full(GRID.shape, 1e-6, np.float32), GRID, RULES, cfg_off)
    on = terrain_from_fused(z.astype(np.float32), np.full(GRID.shape, 1e-6, np.float32), GRID, RULES,
                            TerrainBuildConfig(median_cells=1, raised=False, shadow=False, rim_percentile=99.9))
    from scipy import ndimage

    assert np.all(on.hazard >= off.hazard)  # the rule only adds
    added = on.hazard & ~off.hazard
    assert not (added & on.unknown).any()
    assert np.all(ndimage.binary_dilation(off.hazard)[added])
    np.testing.assert_array_equal(on.elevation, off.elevation)
    assert np.all(np.isinf(on.cost[added]))


def test_rim_percentile_is_checked():
    from heteronav.mapping.motion_stereo import MotionStereoConfig

    for bad in (-1.0, 100.5, float("nan")):
        with pytest.raises(InputError, match="^rim_percentile"):
            TerrainBuildConfig(rim_percentile=bad)
        with pytest.raises(InputError, match="^rim_percentile"):
            MotionStereoConfig(rim_percentile=bad)
    assert TerrainBuildConfig().rim_percentile is None and MotionStereoConfig().rim_percentile == 99.9
