"""DEM reading (heteronav.io.dem) and DEM terrain maps (heteronav.mapping.dem_stage)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.io.dem import LatLon, latlon_to_map, path_geojson_crs, read_dem, transform_points, utm_epsg
from heteronav.mapping.dem_stage import dem_hazard_rules, read_rules_config, rules_for, terrain_from_dem

rasterio = pytest.importorskip("rasterio", reason="the geo extra (rasterio) is not installed")
from rasterio.transform import from_origin  # noqa: E402


def write_tif(path, z, x_left, y_top, res, crs, nodata=None):
    with rasterio.open(path, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1,
                       dtype=str(z.dtype), crs=crs, transform=from_origin(x_left, y_top, res, res),
                       nodata=nodata) as ds:
        ds.write(z, 1)
    return path


def write_asc(path, z, xll, yll, cell, nodata=-9999):
    """ESRI ASCII grid written by hand from the format's definition (lower-left corner, rows north first)."""
    lines = [f"ncols {z.shape[1]}", f"nrows {z.shape[0]}", f"xllcorner {xll!r}", f"yllcorner {yll!r}",
             f"cellsize {cell!r}", f"NODATA_value {nodata}"]
    for row in z:
        lines.append(" ".join(f"{v:.4f}" if np.isfinite(v) else str(nodata) for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_npy_needs_resolution_and_keeps_nan_as_unknown(tmp_path):
    z = np.arange(30, dtype=np.float64).reshape(5, 6)
    z[2, 3] = np.nan
    f = tmp_path / "z.npy"
    np.save(f, z)
    with pytest.raises(InputError, match="^--resolution"):
        read_dem(f)
    dem = read_dem(f, resolution_m=2.0)
    assert dem.crs is None and dem.grid.shape == (5, 6) and dem.grid.resolution_m == 2.0
    # Cell (0, 0)'s centre half a cell in from the top-left corner of a grid whose lower-left is (0, 0).
    assert dem.grid.origin_xy == (1.0, 9.0)
    tm = terrain_from_dem(dem, dem_hazard_rules(2.0))
    assert tm.unknown[2, 3] and tm.unknown.sum() == 1 and not tm.hazard[2, 3]


def test_geotiff_nodata_crs_resolution_and_slope(tmp_path):
    """A tilted plane rising 0.5 m per metre east: slope atan(0.5) = 26.6 deg everywhere, a hazard at 20 deg."""
    res, x_left, y_top = 5.0, 500000.0, 4100000.0
    cols = np.arange(40)
    z = np.tile((0.5 * res * cols).astype(np.float32), (30, 1))
    z[10:12, 10:12] = -9999
    f = write_tif(tmp_path / "plane.tif", z, x_left, y_top, res, "EPSG:32617", nodata=-9999)
    dem = read_dem(f)
    assert dem.grid.resolution_m == res
    assert dem.grid.origin_xy == (x_left + res / 2, y_top - res / 2)
    assert rasterio.crs.CRS.from_wkt(dem.crs).to_epsg() == 32617 and dem.reprojected_from is None
    assert np.isnan(dem.elevation[10:12, 10:12]).all() and np.isfinite(dem.elevation).sum() == 30 * 40 - 4
    tm = terrain_from_dem(dem, dem_hazard_rules(res))
    away = np.ones(z.shape, bool)
    away[:5], away[-5:], away[:, :5], away[:, -5:], away[5:17, 5:17] = False, False, False, False, False  # 4-sigma reach
    np.testing.assert_allclose(tm.slope_rad[away], math.atan(0.5), atol=1e-4)
    assert tm.hazard[away].all()
    gentle = terrain_from_dem(dem, dem_hazard_rules(res, max_slope_deg=30.0))
    assert not gentle.hazard[3:-3, 3:-3].any()


def test_ascii_grid_geometry_matches_the_format(tmp_path):
    z = np.array([[1.0, 2.0, 3.0], [4.0, np.nan, 6.0]])
    f = write_asc(tmp_path / "g.asc", z, 100.0, 200.0, 10.0)
    dem = read_dem(f)
    assert dem.crs is None and dem.grid.shape == (2, 3)
    # Row 0 is the north row: its centres are half a cell below the top edge yll + nrows * cell.
    assert dem.grid.origin_xy == (105.0, 215.0)
    np.testing.assert_array_equal(dem.elevation[0], [1, 2, 3])
    assert np.isnan(dem.elevation[1, 1])
    with pytest.raises(InputError, match="^--start-latlon"):
        latlon_to_map(dem, 36.0, -84.0)


@settings(max_examples=15, deadline=None)
@given(x0=st.floats(-1e5, 1e6), y0=st.floats(-1e5, 5e6), cell=st.floats(0.05, 500.0),
       rows=st.integers(2, 6), cols=st.integers(2, 6))
def test_cell_centres_follow_the_grid_convention(tmp_path_factory, x0, y0, cell, rows, cols):
    z = np.random.default_rng(0).normal(size=(rows, cols))
    f = write_asc(tmp_path_factory.mktemp("asc") / "g.asc", z, x0, y0, cell)
    dem = read_dem(f)
    # Cell (r, c) centre: x = xll + (c + 0.5) cell, y = yll + (rows - r - 0.5) cell.
    rc = np.array([[0, 0], [rows - 1, cols - 1], [rows // 2, cols // 2]], float)
    want = np.column_stack([x0 + (rc[:, 1] + 0.5) * cell, y0 + (rows - rc[:, 0] - 0.5) * cell])
    np.testing.assert_allclose(dem.grid.cell_to_world(rc), want, rtol=1e-9, atol=1e-6 * max(1.0, cell))


def test_geographic_dem_is_reprojected_to_utm_and_latlon_round_trips(tmp_path):
    deg = 1.0 / 1200.0  # 3 arc-seconds
    z = np.random.default_rng(1).uniform(200, 300, (60, 80)).astype(np.float32)
    f = write_tif(tmp_path / "geo.tif", z, -84.4, 36.7, deg, "EPSG:4326")
    dem = read_dem(f)
    assert dem.reprojected_from is not None
    assert rasterio.crs.CRS.from_wkt(dem.crs).to_epsg() == utm_epsg(-84.4 + 40 * deg, 36.7 - 30 * deg) == 32616
    # 3 arc-seconds of longitude at 36.7 deg N: 92.6 m * cos(36.7 deg) ~ 74 m, the finer side.
    assert dem.grid.resolution_m == pytest.approx(1852.0 / 20 * math.cos(math.radians(36.675)), rel=0.01)
    lat, lon = 36.68, -84.37
    x, y = latlon_to_map(dem, lat, lon)
    back = transform_points([[x, y]], dem.crs, "EPSG:4326")[0]
    np.testing.assert_allclose(back, [lon, lat], atol=1e-9)
    r, c = dem.grid.world_to_index([[x, y]])[0]
    assert 0 <= r < dem.grid.rows and 0 <= c < dem.grid.cols and np.isfinite(dem.elevation[r, c])
    geo = path_geojson_crs([[x, y], [x + 100, y]], dem.crs, to_wgs84=True)
    np.testing.assert_allclose(geo["features"][0]["geometry"]["coordinates"][0], [lon, lat], atol=1e-9)
    assert path_geojson_crs([[x, y]], dem.crs)["crs"]["properties"]["name"].endswith("EPSG::32616")
    assert isinstance(LatLon(1.0, 2.0).lat_deg, float)


def test_bad_inputs_name_the_argument(tmp_path, monkeypatch):
    with pytest.raises(InputError, match="^--dem: no such file"):
        read_dem(tmp_path / "none.tif")
    png = tmp_path / "h.png"
    png.write_bytes(b"\x89PNG")
    with pytest.raises(InputError, match="^--dem: unsupported file type '.png'"):
        read_dem(png)
    f = write_tif(tmp_path / "p.tif", np.zeros((4, 4), np.float32), 0.0, 40.0, 10.0, "EPSG:32617")
    with pytest.raises(InputError, match="^--resolution: only for a .npy"):
        read_dem(f, resolution_m=1.0)
    with pytest.raises(InputError, match="^--crs"):
        read_dem(f, crs="EPSG:32618")
    with rasterio.open(tmp_path / "plain.tif", "w", driver="GTiff", height=4, width=4, count=1, dtype="float32") as ds:
        ds.write(np.zeros((4, 4), np.float32), 1)
    with pytest.raises(InputError, match="^--dem: plain.tif has no georeference"):
        read_dem(tmp_path / "plain.tif")
    import heteronav.io.dem as dem_module

    big = write_tif(tmp_path / "big.tif", np.zeros((30, 40), np.float32), 0.0, 300.0, 10.0, "EPSG:32617")
    monkeypatch.setattr(dem_module, "MAX_DEM_CELLS", 1000)
    with pytest.raises(InputError, match="^--dem: big.tif has 40 x 30 cells, over the limit"):
        read_dem(big)
    monkeypatch.undo()
    np.save(tmp_path / "v.npy", np.zeros(5))
    with pytest.raises(InputError, match="^--dem: expected a 2-D"):
        read_dem(tmp_path / "v.npy", resolution_m=1.0)
    with pytest.raises(InputError, match="^max_slope_degs: not a hazard rule"):
        dem_hazard_rules(1.0, max_slope_degs=3)


def test_rules_defaults_config_and_command_line_precedence(tmp_path):
    r = dem_hazard_rules(10.0)
    assert r.max_slope_deg == 20.0 and r.step_window_m == 20.0 and r.slope_window_m == 10.0
    assert r.max_step_m == pytest.approx(20.0 * math.tan(math.radians(35.0)))
    cfg = tmp_path / "rules.yaml"
    cfg.write_text("hazard:\n  max_slope_deg: 12\n  max_step_m: 3\n")
    assert read_rules_config(cfg) == {"max_slope_deg": 12.0, "max_step_m": 3.0}
    toml = tmp_path / "rules.toml"
    toml.write_text("max_slope_deg = 14\n")
    assert read_rules_config(toml) == {"max_slope_deg": 14.0}
    np.save(tmp_path / "z.npy", np.zeros((4, 4)))
    dem = read_dem(tmp_path / "z.npy", resolution_m=10.0)
    both = rules_for(dem, cfg, max_slope_deg=25.0, max_step_m=None)
    assert both.max_slope_deg == 25.0 and both.max_step_m == 3.0
    bad = tmp_path / "bad.yaml"
    bad.write_text("max_slope_deg: steep\n")
    with pytest.raises(InputError, match="^max_slope_deg: expected a number"):
        read_rules_config(bad)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), planner=st.sampled_from(["astar", "thetastar"]))
def test_dem_paths_never_cross_a_hazard_nor_beat_the_straight_line(tmp_path_factory, seed, planner):
    """Property: on random hilly DEMs, a found path avoids every hazard/unknown cell and is no shorter
    than the straight line between its ends."""
    from scipy import ndimage

    from heteronav.planning.api import plan
    from heteronav.planning.gridmap import GridMap
    from heteronav.planning.validate import validate

    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(0.0, 30.0, (48, 48)), 3.0)
    z[rng.random(z.shape) < 0.02] = np.nan
    f = tmp_path_factory.mktemp("prop") / "z.npy"
    np.save(f, z)
    dem = read_dem(f, resolution_m=5.0)
    tm = terrain_from_dem(dem, dem_hazard_rules(5.0))
    free = np.argwhere(~tm.blocked)
    if len(free) < 2:
        return
    s, g = free[rng.integers(len(free))], free[rng.integers(len(free))]
    res = plan(GridMap.from_terrain(tm), tuple(int(v) for v in s), tuple(int(v) for v in g), planner=planner)
    if not res:
        return
    assert validate(res, GridMap.from_terrain(tm)).valid
    cells = np.rint(res.cells).astype(int)
    assert not tm.blocked[cells[:, 0], cells[:, 1]].any()
    assert res.length_m >= 5.0 * np.hypot(*(g - s)) - 1e-9
