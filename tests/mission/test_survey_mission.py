"""The mission on a survey folder: the pipeline never sees the truth, bad folders are named errors."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.io.survey_folder import read_survey_folder
from heteronav.mission.inputs import read_mission_inputs

SENECA = Path(__file__).resolve().parents[3] / "shared" / "data" / "aerial" / "seneca" / "images"


@pytest.fixture(scope="module")
def lab_survey(tmp_path_factory):
    from heteronav.mission.world import team_of
    from heteronav.sim import load_scene
    from heteronav.sim.stage import write_survey

    scene = load_scene("lab")
    out = tmp_path_factory.mktemp("survey") / "lab"
    write_survey(scene, out, team=team_of(scene))
    return out


class Poison:
    """Stands for the truth: any attribute access raises."""

    def __getattr__(self, name):
        raise AssertionError(f"the pipeline touched the truth ({name})")


def _products(outputs):
    d = outputs.detections
    return (outputs.chosen.xy_m, d.start_xy_m, d.goal_xy_m, outputs.terrain.elevation, outputs.terrain.hazard)


@pytest.mark.slow
def test_truth_cannot_leak_into_the_pipeline(lab_survey, tmp_path, monkeypatch):
    from heteronav.mission.pipeline import run_pipeline

    inputs, truth_dir = read_mission_inputs(lab_survey, options={"landing": {"enabled": False}})
    assert truth_dir is not None and inputs.survey.truth_dir is None
    normal = run_pipeline(inputs)
    # the same folder copied without its truth/
    bare = tmp_path / "bare"
    shutil.copytree(lab_survey, bare, ignore=shutil.ignore_patterns("truth"))
    inputs_bare, none = read_mission_inputs(bare, options={"landing": {"enabled": False}})
    assert none is None
    # and with every way to the truth or the simulator booby-trapped, and robots that are poison
    import heteronav.mapping.stitch_stage as ss
    import heteronav.sim.terrain as terrain

    def trap(*a, **k):
        raise AssertionError("the pipeline read the truth or ran the simulator")

    for mod, name in ((ss, "load_truth"), (ss, "read_scene_json"), (terrain, "generate_scene")):
        monkeypatch.setattr(mod, name, trap)
    poisoned = run_pipeline(inputs_bare, world=Poison())
    for a, b in zip(_products(normal), _products(poisoned)):
        np.testing.assert_array_equal(a, b)
    assert poisoned.stage_status("drive") == "failed" and normal.stage_status("drive") == "skipped"


@pytest.mark.slow
def test_survey_with_and_without_truth_gives_the_same_path_csv(lab_survey, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(lab_survey, bare, ignore=shutil.ignore_patterns("truth"))
    r = CliRunner()
    a = r.invoke(app, ["mission", "--survey", str(lab_survey), "--out", str(tmp_path / "a"), "--no-land"])
    b = r.invoke(app, ["mission", "--survey", str(bare), "--out", str(tmp_path / "b"), "--no-land"])
    assert a.exit_code == 0 and b.exit_code == 0, a.output + b.output
    assert (tmp_path / "a" / "path.csv").read_text() == (tmp_path / "b" / "path.csv").read_text()
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert ma["scored"] and ma["path"]["valid"] and ma["path"]["hazard_cells_crossed"] == 0
    assert ma["ugv"]["reached_goal"] and ma["ugv"]["rms_cross_track_m"] < 0.03
    assert not mb["scored"] and "valid" not in mb["path"] and "truth" in mb["not_scored"]
    assert mb["ugv"] is None  # no robots behind a bare folder: the drive is skipped with its reason
    drive = next(s for s in mb["stage_status"] if s["name"] == "drive")
    assert drive["status"] == "skipped" and "no UGV" in drive["message"]
    for f in ("path.geojson", "path.plan", "report.html"):
        assert (tmp_path / "b" / f).is_file()


def _copy(src, dst):
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("truth", "stereo"))
    return dst


def _edit_csv(folder, fn):
    p = folder / "telemetry.csv"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(fn(lines)) + "\n")


@pytest.mark.parametrize("case, needle", [
    ("row_without_image", "telemetry.csv line 3"),
    ("image_without_row", "no telemetry row"),
    ("camera_size", "camera.json"),
    ("no_overlap", "overlaps no other"),
    ("escape", "inside the folder"),
    ("nan", "line 2, column x_m"),
    ("below_ground", "must fly above"),
])
def test_broken_survey_folders_are_named_before_any_work(lab_survey, tmp_path, case, needle):
    f = _copy(lab_survey, tmp_path / "s")
    if case == "row_without_image":
        (f / "images" / "shot_0001.png").unlink()
    elif case == "image_without_row":
        shutil.copy(f / "images" / "shot_0000.png", f / "images" / "extra.png")
    elif case == "camera_size":
        cam = json.loads((f / "camera.json").read_text())
        cam["width"] = 640
        (f / "camera.json").write_text(json.dumps(cam))
    elif case == "no_overlap":
        _edit_csv(f, lambda ls: ls[:2] + [ls[2].replace(ls[2].split(",")[2], "500.0", 1)] + ls[3:])
    elif case == "escape":
        _edit_csv(f, lambda ls: ls[:1] + ["../../etc/passwd" + ls[1][ls[1].index(","):]] + ls[2:])
    elif case == "below_ground":
        _edit_csv(f, lambda ls: ls[:1] + [",".join(v if k != 4 else "-1.0" for k, v in enumerate(ls[1].split(",")))]
                  + ls[2:])
    elif case == "nan":
        _edit_csv(f, lambda ls: ls[:1] + [ls[1].replace(ls[1].split(",")[2], "nan", 1)] + ls[2:])
    with pytest.raises(InputError, match=needle):
        read_survey_folder(f)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["mission", "--survey", str(f), "--out", str(out)])
    assert res.exit_code != 0 and needle.split()[0] in res.output and "Traceback" not in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not out.exists()


def test_print_config_round_trips_and_unknown_keys_are_errors(tmp_path):
    from heteronav.mission.config import MissionConfig, load_mission_config

    res = CliRunner().invoke(app, ["mission", "--print-config"])
    assert res.exit_code == 0
    p = tmp_path / "c.toml"
    p.write_text(res.output)
    assert load_mission_config(p) == MissionConfig()
    p.write_text("[planning]\nplanner = 'astar'\nmargin_cells = 2\n")
    c = load_mission_config(p)
    assert c.planning.planner == "astar" and c.planning.margin_cells == 2.0 and c.stitch == MissionConfig().stitch
    p.write_text("[planning]\nplaner = 'astar'\n")
    with pytest.raises(InputError, match=r"^planning\.planer: unknown key"):
        load_mission_config(p)
    y = tmp_path / "c.yaml"
    y.write_text("drive:\n  speed_m_s: 9\n")
    with pytest.raises(InputError, match="drive.speed_m_s"):
        load_mission_config(y)


def test_team_json_is_read_under_the_config_file(lab_survey):
    from heteronav.mission.inputs import resolve_config

    sf = read_survey_folder(lab_survey)
    assert sf.team["ugv"]["marker_id"] == 7
    cfg = resolve_config(sf, {"ugv": {"marker_size_m": 0.2}})
    assert cfg.ugv.marker_size_m == 0.2 and cfg.ugv.marker_id == 7
    assert cfg.sensors.gps_sigma_m == sf.team["sensors"]["gps_sigma_m"]


def test_geotagged_jpegs_give_a_local_frame_and_lat_lon_points():
    if not SENECA.is_dir():
        pytest.skip("../shared/data/aerial/seneca is not there")
    from heteronav.geometry.geodesy import geodetic_from_enu
    from heteronav.mission.config import MissionConfig
    from heteronav.mission.inputs import mission_inputs

    sf = read_survey_folder(SENECA)
    assert sf.kind == "jpeg" and len(sf) == 5 and sf.home_llh is not None
    inp = mission_inputs(sf, MissionConfig(), start_latlon=(41.03480, -83.30535))
    back = geodetic_from_enu(np.array([[*inp.start_xy_m, inp.home.height_m - inp.home.height_m]]), inp.home.llh())
    assert abs(back[0, 0] - 41.03480) < 1e-7 and abs(back[0, 1] + 83.30535) < 1e-7


@pytest.mark.slow
def test_mission_on_real_jpegs_with_lat_lon_start_and_goal(tmp_path):
    if not SENECA.is_dir():
        pytest.skip("../shared/data/aerial/seneca is not there")
    out = tmp_path / "seneca"
    res = CliRunner().invoke(app, ["mission", "--survey", str(SENECA), "--start-latlon", "41.03478,-83.30540",
                                   "--goal-latlon", "41.03525,-83.30460", "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    status = {s["name"]: s for s in m["stage_status"]}
    assert status["stitch"]["status"] == "ok" and status["plan"]["status"] == "ok"
    assert status["terrain"]["status"] == "skipped" and "no depth source" in status["terrain"]["message"]
    assert m["path"]["map"].startswith("mosaic coverage") and not m["scored"]
    assert m["detection"]["start_source"] == "option" and m["detection"]["goal_source"] == "option"
    gj = json.loads((out / "path.geojson").read_text())
    lon, lat = gj["features"][0]["geometry"]["coordinates"][0]
    assert abs(lat - 41.03478) < 2e-5 and abs(lon + 83.30540) < 2e-5
    for f in ("path.csv", "path.plan", "report.html", "mosaic.png"):
        assert (out / f).is_file()
    assert "Not scored" in (out / "report.html").read_text()


def test_scene_mission_checks_a_bad_start_before_simulating(tmp_path, monkeypatch):
    """A start outside the globe is named before the (long) survey simulation starts."""
    import heteronav.mission.world as world_mod
    from heteronav.errors import InputError
    from heteronav.mission.run import run_mission

    def no_flight(*a, **k):
        raise AssertionError("the survey was simulated before the start was checked")

    monkeypatch.setattr(world_mod, "simulate_survey", no_flight)
    with pytest.raises(InputError, match="--start-latlon"):
        run_mission("lab", tmp_path / "out", start_latlon=(95.0, 10.0))
    assert not (tmp_path / "out").exists()


def test_the_world_behind_a_survey_is_mapped_from_its_truth_folder_or_generated_when_first_needed(
        lab_survey, monkeypatch, tmp_path):
    """The processing stages run without the simulator's scene in memory. A survey written with its
    world (truth/world/) maps it: nothing is generated, and it is the scene the survey was flown
    over, array for array. An older folder without it generates the scene once, from
    truth/scene.json, when the drive or the landing first needs it."""
    import shutil

    import heteronav.sim as sim
    from heteronav.mission.world import SimWorld

    calls = []
    real = sim.load_scene
    monkeypatch.setattr(sim, "load_scene", lambda cfg: calls.append(cfg) or real(cfg))
    mapped = SimWorld.from_truth_dir(lab_survey / "truth", rng=3).scene
    assert calls == [] and isinstance(mapped.albedo.base, np.memmap)
    old = tmp_path / "truth"
    shutil.copytree(lab_survey / "truth", old)
    shutil.rmtree(old / "world")
    world = SimWorld.from_truth_dir(old, rng=3)
    assert calls == []
    scene = world.scene
    assert world.scene is scene and len(calls) == 1
    truth = json.loads((lab_survey / "truth" / "scene.json").read_text())
    assert scene.config.name == "lab" and scene.grid.shape == tuple(truth["grid"]["shape"])
    assert np.allclose(scene.truth.ugv.xy, [truth["ugv"]["x_m"], truth["ugv"]["y_m"]])
    for name in ("surface_m", "albedo", "ground_albedo"):
        assert np.array_equal(getattr(mapped, name), getattr(scene, name)), name
    assert np.array_equal(mapped.truth.terrain.hazard, scene.truth.terrain.hazard)
    assert mapped.truth.ugv == scene.truth.ugv and mapped.truth.obstacles == scene.truth.obstacles


def test_the_missions_mosaic_grid_keeps_the_side_limit_of_heteronav_stitch(lab_survey):
    """A mosaic over the side limit gets coarser cells (as the stitch command's automatic resolution
    does) instead of a refusal; under the limit the grid is the one of mosaic_cell_gsd."""
    from heteronav.mission.steps import grid_of_gsd

    inputs, _ = read_mission_inputs(lab_survey)
    full = grid_of_gsd(inputs, inputs.config.stitch.mosaic_cell_gsd)
    assert grid_of_gsd(inputs, inputs.config.stitch.mosaic_cell_gsd, 10 * max(full.shape)) == full
    small = grid_of_gsd(inputs, inputs.config.stitch.mosaic_cell_gsd, max(full.shape) // 4)
    assert max(small.shape) <= max(full.shape) // 4 + 1 and small.resolution_m > 3.9 * full.resolution_m
    # the same ground: the grids' extents agree within a cell of the coarse one
    ext = lambda g: np.array([g.origin_xy[0], g.origin_xy[1], g.cols * g.resolution_m, g.rows * g.resolution_m])  # noqa: E731
    assert np.all(np.abs(ext(small) - ext(full)) <= small.resolution_m)
