import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry import GridSpec
from heteronav.mapping import HazardRules, TerrainMap, terrain_map_from_elevation


def test_ramp_slope_and_hazard():
    g = GridSpec((100, 200), 0.01)
    X, _ = g.xy_mesh()
    gentle = terrain_map_from_elevation(np.tan(np.deg2rad(10)) * X, g)
    steep = terrain_map_from_elevation(np.tan(np.deg2rad(30)) * X, g)
    inner = (slice(10, -10), slice(10, -10))
    assert np.allclose(np.rad2deg(gentle.slope_rad[inner]), 10, atol=0.1)
    assert not gentle.hazard[inner].any()
    # a 30 deg ramp is a hazard by slope (its steps per 5 cm are also 2.9 cm < 3 cm)
    assert steep.hazard[inner].all()
    assert np.isfinite(gentle.cost[inner]).all() and np.isinf(steep.cost[inner]).all()


def test_step_is_max_minus_min_in_the_window():
    g = GridSpec((60, 60), 0.01)
    z = np.zeros(g.shape)
    z[:, 30:] = 0.05
    t = terrain_map_from_elevation(z, g, HazardRules(max_step_m=0.03, step_window_m=0.05))
    assert t.step_m[:, 29].max() == pytest.approx(0.05)
    assert t.hazard[:, 29].all() and not t.hazard[:, :20].any() and not t.hazard[:, 40:].any()


def test_unknown_cells_are_separate_and_blocked(tmp_path):
    g = GridSpec((20, 20), 0.05)
    z = np.zeros(g.shape)
    z[5:8, 5:8] = np.nan
    t = terrain_map_from_elevation(z, g)
    assert t.unknown[6, 6] and not t.hazard[6, 6] and t.blocked[6, 6]
    t.save_npz(tmp_path / "m.npz")
    back = TerrainMap.load_npz(tmp_path / "m.npz")
    assert back.grid == g and np.array_equal(back.unknown, t.unknown) and back.rules == t.rules


def test_errors():
    g = GridSpec((5, 5), 0.1)
    with pytest.raises(InputError, match=r"elevation: expected shape \(5, 5\)"):
        terrain_map_from_elevation(np.zeros((4, 5)), g)
    with pytest.raises(InputError, match="no known cell"):
        terrain_map_from_elevation(np.full((5, 5), np.nan), g)
    with pytest.raises(InputError, match="max_slope_deg"):
        HazardRules(max_slope_deg=95)
