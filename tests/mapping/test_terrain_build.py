"""Terrain from stereo, validated with the simulator's exact disparity and with SGBM."""

import json

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.mapping.terrain import HazardRules
from heteronav.mapping.terrain_build import build_terrain_map, fuse_elevation, points_from_disparity
from heteronav.mapping.terrain_stage import run_terrain


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    from heteronav.sim import load_scene
    from heteronav.sim.stage import write_survey

    out = tmp_path_factory.mktemp("survey")
    write_survey(load_scene("lab", **{"camera.width_px": 480, "camera.height_px": 360}), out)
    return out


def test_points_from_disparity_match_rendered_depth():
    from heteronav.sim import load_scene
    from heteronav.sim.render import render_stereo
    from heteronav.sim.survey import scene_camera

    s = load_scene("lab", **{"camera.width_px": 160, "camera.height_px": 120})
    cam = scene_camera(s)
    pose = world_from_nadir_camera([1.2, 1.3, 1.75], 0.02, -0.03, 1.5)
    st = render_stereo(s, cam, pose, 0.06)
    pts = points_from_disparity(st.disparity_px, cam.K, 0.06, pose)
    # independent: unproject the renderer's exact depth
    ok = np.isfinite(st.disparity_px.ravel())
    ref = cam.unproject(pose, cam.pixel_grid()[ok], st.left.depth_m.ravel()[ok])
    assert np.allclose(pts, ref, atol=1e-5)
    # and every point lies on the scene's surface (the surface grid at those x, y)
    rc = s.grid.world_to_index(pts[:, :2])
    inside = s.grid.contains(rc)
    z = s.surface_m[rc[inside, 0], rc[inside, 1]]
    assert np.median(np.abs(pts[inside, 2] - z)) < 0.003


def test_fuse_is_a_median():
    g = GridSpec((2, 2), 1.0, (0.5, 1.5))
    pts = np.array([[0.5, 1.5, 1.0], [0.5, 1.5, 2.0], [0.5, 1.5, 100.0], [1.5, 0.5, 3.0]])
    elev, count = fuse_elevation([pts], g, min_points=1)
    assert elev[0, 0] == 2.0 and elev[1, 1] == 3.0 and np.isnan(elev[0, 1])
    assert count.tolist() == [[3, 0], [0, 1]]
    elev2, _ = fuse_elevation([pts], g, min_points=2)
    assert np.isnan(elev2[1, 1])  # too few points: unknown


def test_terrain_from_exact_disparity(survey, tmp_path):
    res = run_terrain(survey, tmp_path / "t", evaluate=True, disparity="truth", poses="truth")
    e = res.evaluation
    assert e["rmse_flat_m"] < 0.006
    assert e["hazard_recall"] > 0.7 and e["hazard_precision"] > 0.6
    assert e["pits_detected"] >= 1 and e["hills_detected"] >= 1
    assert (tmp_path / "t" / "terrain.npz").is_file() and (tmp_path / "t" / "hazard.png").is_file()
    assert json.loads((tmp_path / "t" / "eval.json").read_text())["hazard_recall"] == pytest.approx(e["hazard_recall"])
    from heteronav.mapping.terrain import TerrainMap

    tm = TerrainMap.load_npz(tmp_path / "t" / "terrain.npz")
    assert tm.grid == res.terrain.grid and np.array_equal(tm.hazard, res.terrain.hazard)
    assert np.all(np.isinf(tm.cost[tm.unknown]))


def test_terrain_with_stereo(survey, tmp_path):
    e = run_terrain(survey, tmp_path / "s", evaluate=True, disparity="stereo").evaluation
    assert e["rmse_flat_m"] < 0.03 and e["hazard_recall"] > 0.6


def test_bad_input(survey, tmp_path):
    with pytest.raises(InputError, match="survey_dir"):
        run_terrain(tmp_path, tmp_path / "x")
    with pytest.raises(InputError, match="disparity"):
        run_terrain(survey, tmp_path / "x", disparity="magic")
    with pytest.raises(InputError, match="disparities"):
        build_terrain_map([], [], [], [], GridSpec((2, 2), 1.0), HazardRules())
    with pytest.raises(InputError, match="baseline_m"):
        points_from_disparity(np.ones((2, 2)), np.eye(3), -1.0, world_from_nadir_camera([0, 0, 1], 0, 0, 0))
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


def test_geotiff_needs_the_geo_extra(survey, tmp_path):
    try:
        import rasterio  # noqa: F401
    except ImportError:
        from heteronav.errors import MissingExtraError

        with pytest.raises(MissingExtraError, match=r"heteronav\[geo\]"):
            run_terrain(survey, tmp_path / "g", disparity="truth", geotiff=True)
        assert not (tmp_path / "g").exists() or not any((tmp_path / "g").iterdir())
    else:
        run_terrain(survey, tmp_path / "g", disparity="truth", geotiff=True)
        assert (tmp_path / "g" / "terrain.tif").is_file()
