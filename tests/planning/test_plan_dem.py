"""``heteronav plan --dem`` and ``heteronav terrain --dem`` on a real DEM and on synthetic ones.

The real DEM is the Jacksboro fault elevation model (Tennessee, a 3-arc-second grid in WGS84) that
matplotlib ships as sample data; it is read from the installed package, never committed.
"""

import json
import math

import numpy as np
import pytest
from scipy import ndimage
from typer.testing import CliRunner

from heteronav.cli import app

rasterio = pytest.importorskip("rasterio", reason="the geo extra (rasterio) is not installed")
from rasterio.transform import from_origin  # noqa: E402

runner = CliRunner()
GRID_PLANNERS = ("dijkstra", "astar", "thetastar", "visibility", "prm", "rrtstar", "dp")


def run(args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def jacksboro(tmp_path_factory):
    """The matplotlib DEM as a GeoTIFF in EPSG:4326, and a start and goal far apart in free space."""
    cbook = pytest.importorskip("matplotlib.cbook")
    try:
        src = cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False)
    except (OSError, ValueError):
        pytest.skip("matplotlib's sample data (jacksboro_fault_dem.npz) is not installed")
    d = np.load(src)
    z = d["elevation"].astype(np.float32)
    # The npz gives the cell-edge bounds; its "ymin" is the north edge (row 0 is north).
    tf = from_origin(float(d["xmin"]), float(d["ymin"]), float(d["dx"]), float(d["dy"]))
    f = tmp_path_factory.mktemp("dem") / "jacksboro.tif"
    with rasterio.open(f, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1, dtype="float32",
                       crs="EPSG:4326", transform=tf) as ds:
        ds.write(z, 1)
    from heteronav.io.dem import read_dem
    from heteronav.mapping.dem_stage import dem_hazard_rules, terrain_from_dem

    dem = read_dem(f)
    tm = terrain_from_dem(dem, dem_hazard_rules(dem.grid.resolution_m))
    free = ~tm.blocked
    lab, _ = ndimage.label(free)
    big = lab == np.argmax(np.bincount(lab.ravel())[1:]) + 1
    # Endpoints whose aligned 10-cell block is all free, so the DP planner's blocks apply too.
    b = 10
    h, w = (s // b * b for s in big.shape)
    blocks = big[:h, :w].reshape(h // b, b, w // b, b).all(axis=(1, 3))
    br, bc = np.nonzero(blocks)
    i, j = np.argmin(br + bc), np.argmax(br + bc)
    start = (int(br[i] * b + b // 2), int(bc[i] * b + b // 2))
    goal = (int(br[j] * b + b // 2), int(bc[j] * b + b // 2))
    return {"file": f, "start": start, "goal": goal, "terrain": tm, "dem": dem}


@pytest.mark.slow
@pytest.mark.parametrize("planner", GRID_PLANNERS)
def test_every_grid_planner_plans_a_valid_path_on_the_real_dem(tmp_path, jacksboro, planner):
    s, g = jacksboro["start"], jacksboro["goal"]
    out = tmp_path / planner
    args = ["plan", "--dem", jacksboro["file"], "--start", f"{s[0]},{s[1]}", "--goal", f"{g[0]},{g[1]}",
            "--planner", planner, "--out", out]
    if planner in ("prm", "rrtstar"):
        args += ["--option", "rng=0"]
    if planner == "dp":  # 10-cell blocks of 75 m cells do not chain across this relief; 2-cell blocks do
        args += ["--option", "block_cells=2"]
    r = run(args)
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "path.json").read_text())
    assert doc["found"] and doc["validation"]["valid"], doc.get("detail")
    # Independent of the validator: every waypoint's cell is known and not a hazard on the DEM's own layer.
    tm = jacksboro["terrain"]
    cells = np.rint(np.asarray(doc["waypoints_cells"])).astype(int)
    assert not tm.blocked[cells[:, 0], cells[:, 1]].any()
    assert np.allclose(cells[0], s) and np.allclose(cells[-1], g)
    # WGS84 GeoJSON: [lon, lat] inside the DEM's bounds; the CRS file is in metres of UTM zone 16N.
    geo = json.loads((out / "path.geojson").read_text())
    lonlat = np.asarray(geo["features"][0]["geometry"]["coordinates"])
    assert (-84.42 < lonlat[:, 0]).all() and (lonlat[:, 0] < -84.07).all()
    assert (36.44 < lonlat[:, 1]).all() and (lonlat[:, 1] < 36.74).all()
    crs_doc = json.loads((out / "path_crs.geojson").read_text())
    assert crs_doc["crs"]["properties"]["name"].endswith("EPSG::32616")
    np.testing.assert_allclose(crs_doc["features"][0]["geometry"]["coordinates"], doc["waypoints_xy_m"])


def test_start_and_goal_in_metres_and_latlon_agree_with_cells(tmp_path, jacksboro):
    from heteronav.io.dem import transform_points

    dem, s, g = jacksboro["dem"], jacksboro["start"], jacksboro["goal"]
    xy = dem.grid.cell_to_world(np.array([s, g], float))
    lonlat = transform_points(xy, dem.crs, "EPSG:4326")
    r = run(["plan", "--dem", jacksboro["file"], "--start-latlon", f"{lonlat[0, 1]:.9f},{lonlat[0, 0]:.9f}",
             "--goal-m", f"{xy[1, 0]},{xy[1, 1]}", "--planner", "astar", "--out", tmp_path / "o"])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "o" / "path.json").read_text())
    np.testing.assert_allclose(doc["waypoints_cells"][0], s)
    np.testing.assert_allclose(doc["waypoints_cells"][-1], g)


def test_fallback_is_said_on_the_command_line(tmp_path, jacksboro):
    s, g = jacksboro["start"], jacksboro["goal"]
    r = run(["plan", "--dem", jacksboro["file"], "--start", f"{s[0]},{s[1]}", "--goal", f"{g[0]},{g[1]}",
             "--planner", "visibility", "--option", "max_vertices=8", "--out", tmp_path / "o"])
    assert r.exit_code == 0, r.output
    assert "note: visibility fell back to thetastar" in r.output
    doc = json.loads((tmp_path / "o" / "path.json").read_text())
    assert doc["parameters"]["fallback"].startswith("thetastar")


def test_npy_dem_with_rules_from_the_command_line(tmp_path):
    """A ridge of 40 deg slopes across a flat 1 m grid: blocked at --max-slope-deg 30, crossed at 45."""
    z = np.zeros((40, 60))
    cols = np.arange(60)
    z[:, :] = np.clip(10 - np.abs(cols - 30), 0, None) * math.tan(math.radians(40.0))
    f = tmp_path / "ridge.npy"
    np.save(f, z)
    base = ["plan", "--dem", f, "--resolution", "1", "--start", "20,5", "--goal", "20,55", "--planner", "astar"]
    r = run(base + ["--max-slope-deg", "30", "--out", tmp_path / "a"])
    assert r.exit_code == 1 and "unreachable" in r.output
    r = run(base + ["--max-slope-deg", "45", "--max-step-m", "5", "--out", tmp_path / "b"])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "b" / "path.json").read_text())
    assert doc["rules"]["max_slope_deg"] == 45.0 and doc["dem"]["crs"] is None
    assert not (tmp_path / "b" / "path.geojson").exists() and (tmp_path / "b" / "path_crs.geojson").exists()


def test_plan_dem_errors_are_one_line(tmp_path):
    np.save(tmp_path / "z.npy", np.zeros((8, 8)))
    cases = [
        (["--dem", tmp_path / "z.npy", "--start", "1,1", "--goal", "6,6"], "--resolution"),
        (["--dem", tmp_path / "z.npy", "--resolution", "1", "--start-latlon", "36,-84", "--goal", "6,6"],
         "--start-latlon: the DEM has no CRS"),
        (["--dem", tmp_path / "z.npy", "--resolution", "1", "--start", "1,1", "--start-m", "1,1", "--goal", "6,6"],
         "--start: give exactly one"),
        (["--dem", tmp_path / "nope.tif", "--start", "1,1", "--goal", "6,6"], "--dem: no such file"),
        (["--start", "1,1", "--goal", "6,6"], "--map: give a map file"),
        (["--dem", tmp_path / "z.npy", "--resolution", "1", "--terrain", "--start", "1,1", "--goal", "6,6"],
         "--dem: a DEM is its own map kind"),
    ]
    for extra, msg in cases:
        r = run(["plan", *extra, "--out", tmp_path / "o"])
        assert r.exit_code == 2, r.output
        assert msg in r.output and "Traceback" not in r.output


def test_terrain_dem_errors_are_one_line(tmp_path):
    np.save(tmp_path / "z.npy", np.zeros((8, 8)))
    r = run(["terrain", str(tmp_path), "--dem", tmp_path / "z.npy", "--resolution", "1", "--out", tmp_path / "t"])
    assert r.exit_code == 2 and "--dem: give either a survey folder or --dem" in r.output
    r = run(["terrain", "--dem", tmp_path / "z.npy", "--resolution", "1", "--max-slope-deg", "95", "--out", tmp_path / "t"])
    assert r.exit_code == 2 and "max_slope_deg" in r.output and "Traceback" not in r.output


def test_terrain_dem_writes_layers_in_the_dem_crs(tmp_path, jacksboro):
    out = tmp_path / "t"
    r = run(["terrain", "--dem", jacksboro["file"], "--out", out, "--max-slope-deg", "15", "--geotiff"])
    assert r.exit_code == 0, r.output
    meta = json.loads((out / "terrain.json").read_text())
    assert meta["rules"]["max_slope_deg"] == 15.0
    with rasterio.open(out / "terrain.tif") as ds:
        assert ds.crs.to_epsg() == 32616 and ds.count == 3
        hazard = ds.read(2)
    from heteronav.mapping.terrain import TerrainMap

    tm = TerrainMap.load_npz(out / "terrain.npz")
    np.testing.assert_array_equal(hazard.astype(bool), tm.hazard)
    # Steeper limit -> more hazard than the default 20 deg map of the same DEM.
    assert tm.hazard.sum() > jacksboro["terrain"].hazard.sum()


def test_grid_map_height_map_as_a_npy_dem(tmp_path, shared_data):
    """ANYbotics grid_map's demo terrain: grey 0..255 is -0.5..1.0 m at 0.02 m per pixel (its README)."""
    import cv2

    png = shared_data / "terrain" / "grid_map_terrain.png"
    if not png.is_file():
        pytest.skip(f"{png} is missing")
    grey = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    z = -0.5 + 1.5 * grey / 255.0
    f = tmp_path / "grid_map.npy"
    np.save(f, z)
    from heteronav.io.dem import read_dem
    from heteronav.mapping.dem_stage import dem_hazard_rules, terrain_from_dem

    tm = terrain_from_dem(read_dem(f, resolution_m=0.02), dem_hazard_rules(0.02))
    lab, _ = ndimage.label(~tm.blocked)
    big = lab == np.argmax(np.bincount(lab.ravel())[1:]) + 1
    r, c = np.nonzero(big)
    s, g = (int(r[np.argmin(r + c)]), int(c[np.argmin(r + c)])), (int(r[np.argmax(r + c)]), int(c[np.argmax(r + c)]))
    out = tmp_path / "o"
    res = run(["plan", "--dem", f, "--resolution", "0.02", "--start", f"{s[0]},{s[1]}", "--goal", f"{g[0]},{g[1]}",
               "--planner", "thetastar", "--out", out])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "path.json").read_text())
    assert doc["found"] and doc["validation"]["valid"]
    cells = np.rint(np.asarray(doc["waypoints_cells"])).astype(int)
    assert not tm.blocked[cells[:, 0], cells[:, 1]].any() and 0 < tm.hazard.mean() < 0.9


def test_elevation_files_given_as_other_map_kinds_point_to_dem(tmp_path):
    import cv2

    np.save(tmp_path / "z.npy", np.zeros((10, 10)))
    cv2.imwrite(str(tmp_path / "z16.png"), (np.arange(100).reshape(10, 10) * 600).astype(np.uint16))
    for args in (["--map", tmp_path / "z.npy", "--terrain"], ["--map", tmp_path / "z.npy", "--occupancy"],
                 ["--map", tmp_path / "z16.png", "--occupancy"]):
        r = run(["plan", *args, "--start", "1,1", "--goal", "5,5", "--out", tmp_path / "o"])
        assert r.exit_code == 2 and "--dem" in r.output and "Traceback" not in r.output, r.output


def test_fallback_note_on_a_map_too(tmp_path):
    import cv2

    img = np.full((60, 60), 255, np.uint8)
    img[10:50:4, 10:50:4] = 0  # many small obstacles
    cv2.imwrite(str(tmp_path / "occ.png"), img)
    r = run(["plan", "--map", tmp_path / "occ.png", "--occupancy", "--start", "1,1", "--goal", "58,58",
             "--planner", "visibility", "--option", "max_vertices=8", "--out", tmp_path / "o"])
    assert r.exit_code == 0, r.output
    assert "note: visibility fell back to thetastar" in r.output
