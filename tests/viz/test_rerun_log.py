"""The mission's Rerun recording (heteronav.viz.rerun_log), read back with rerun.dataframe."""

import types

import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.grid import GridSpec
from heteronav.io.atomic import write_image, write_json, write_text
from heteronav.io.telemetry import Telemetry, telemetry_csv
from heteronav.mapping.terrain import terrain_map_from_elevation

rr = pytest.importorskip("rerun", reason="the viz extra (rerun-sdk) is not installed")
dataframe = pytest.importorskip("rerun.dataframe", reason="this rerun-sdk has no rerun.dataframe (viz pins <0.28)")

from heteronav.viz.rerun_log import TIMELINE, check_recording_path, record_mission  # noqa: E402

W, H = 64, 48


def seconds(column) -> list:
    """A duration timeline column (nanoseconds) as float seconds."""
    return [None if v is None else v / 1e9 for v in column.cast("int64").to_pylist()]


def tiny_survey(root, rng):
    rng = np.random.default_rng(rng)
    cam = Camera.from_fov(W, H, np.radians(60.0))
    recs = []
    for i in range(3):
        name = f"shot_{i:04d}.png"
        write_image(root / "images" / name, rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
        recs.append(Telemetry(0.5 * i, 1.0 + 0.4 * i, 2.0, 3.0, 0.01 * i, -0.02, np.pi / 2, name))
    write_text(root / "telemetry.csv", telemetry_csv(recs))
    write_json(root / "camera.json", cam.to_dict())
    return recs, cam


def fake_outputs():
    """A MissionOutputs-shaped object with every part the recorder logs (real types where cheap)."""
    from heteronav.mission.landing.loop import COL, LOG_COLUMNS
    from heteronav.mission.pipeline import MissionOutputs
    from heteronav.mission.steps import DriveRecord, PlanRow

    grid = GridSpec.covering(2.0, 1.5, 0.05)
    yy, xx = np.mgrid[0:grid.rows, 0:grid.cols]
    z = 0.1 * np.exp(-((xx - 20) ** 2 + (yy - 15) ** 2) / 30.0)
    z[0, :5] = np.nan
    tm = terrain_map_from_elevation(z, grid, variance_m2=np.full(grid.shape, 1e-4))
    mosaic = types.SimpleNamespace(image=np.full((30, 40, 3), 90, np.uint8))
    plans = (PlanRow("astar", True, 0.01, 2.0, xy_m=np.array([[0.2, 0.2], [1.0, 0.8], [1.8, 1.2]])),
             PlanRow("thetastar", True, 0.01, 1.9, xy_m=np.array([[0.2, 0.2], [1.8, 1.2]])),
             PlanRow("dp", False, 0.01, reason="not_found"))
    t = np.linspace(0.0, 4.0, 41)
    pose = np.column_stack([0.2 + 0.4 * t, 0.2 + 0.25 * t, np.full_like(t, 0.56)])
    drive = DriveRecord(t, pose, np.zeros((len(t), 2)), 5, "ok", 3, 0, None)  # 5 periods turning in place
    log = np.zeros((20, len(LOG_COLUMNS)))
    log[:, COL["t_s"]] = np.linspace(0.0, 2.0, 20)
    log[:, COL["uav_z_m"]] = np.linspace(1.5, 0.2, 20)
    log[:, COL["uav_x_m"]], log[:, COL["ugv_x_m"]] = 1.8, 1.8
    landing = types.SimpleNamespace(log=log, status=types.SimpleNamespace(value="landed"))
    from heteronav.mission.stages import StageRecord

    records = (StageRecord("stitch", "ok", 1.0), StageRecord("land", "failed", 0.5, "missed"))
    return MissionOutputs(records=records, mosaic=mosaic, terrain=tm, disparity_preview=np.ones((10, 12), np.float32),
                          plans=plans, drive=drive, landing=landing), pose, log


def test_recording_reads_back_with_every_entity_and_the_camera_poses(tmp_path):
    recs, _ = tiny_survey(tmp_path / "survey", rng=0)
    outputs, pose, log = fake_outputs()
    path = tmp_path / "mission.rrd"
    summary = record_mission(outputs, tmp_path / "survey", path)
    rec = dataframe.load_recording(path)
    entities = {c.entity_path for c in rec.schema().component_columns()}
    want = {"/world/shots/shot_0000", "/world/shots/shot_0002/image", "/map/mosaic", "/map/disparity", "/map/elevation",
            "/map/hazard", "/map/elevation_sigma", "/map/paths/astar", "/map/paths/thetastar", "/world/terrain", "/world/paths/astar",
            "/world/paths/thetastar", "/world/ugv", "/world/ugv/track", "/world/uav", "/world/uav/trajectory"}
    assert want <= entities, want - entities
    assert "/world/paths/dp" not in entities  # no path found, nothing drawn
    for entity, want_text in (("/log/plans/dp", "dp: no path (not_found)"), ("/log/plans/astar", "astar: 2.000 m"),
                              ("/log/stages/land", "land: failed in 0.50 s missed")):
        texts = rec.view(index=TIMELINE, contents=entity).select().read_all()
        said = [t for t in texts.column(f"{entity}:TextLog:text").to_pylist() if t is not None]
        assert len(said) == 1 and want_text in str(said[0]), said
    assert {f"/{e}" for e in summary["entities"]} <= entities and summary["bytes"] == path.stat().st_size
    assert [c.name for c in rec.schema().index_columns()].count(TIMELINE) == 1
    # The camera pose of shot 1 in the world frame: the telemetry's position at the telemetry's time.
    table = rec.view(index=TIMELINE, contents="/world/shots/shot_0001").select().read_all()
    t_col = seconds(table.column(TIMELINE))
    tr = table.column("/world/shots/shot_0001:Transform3D:translation").to_pylist()
    row = next(i for i, v in enumerate(tr) if v is not None)
    np.testing.assert_allclose(np.ravel(tr[row]), [recs[1].x_m, recs[1].y_m, recs[1].z_m], atol=1e-6)
    assert t_col[row] == pytest.approx(recs[1].t_s)
    R = np.asarray(table.column("/world/shots/shot_0001:Transform3D:mat3x3").to_pylist()[row], float).reshape(3, 3)
    # Rerun stores a Mat3x3 column-major: the flat list read row by row is R transposed.
    np.testing.assert_allclose(R.T, recs[1].world_from_camera().rotation, atol=1e-6)
    # The UGV: one position per control period, after the map products, ending with the track.
    ugv = rec.view(index=TIMELINE, contents="/world/ugv").select().read_all()
    pos = [p for p in ugv.column("/world/ugv:Points3D:positions").to_pylist() if p is not None]
    assert len(pos) == len(pose)
    np.testing.assert_allclose(np.asarray(pos[-1]).ravel()[:2], pose[-1, :2], atol=1e-6)
    uav = rec.view(index=TIMELINE, contents="/world/uav").select().read_all()
    rows = [(tt, p) for tt, p in zip(seconds(uav.column(TIMELINE)), uav.column("/world/uav:Points3D:positions")
                                     .to_pylist()) if p is not None]
    np.testing.assert_allclose([np.ravel(p)[2] for _, p in rows], log[:, 3], atol=1e-6)
    # The landing starts when the UGV starts tracking: t_map (last shot + 1 s) + the 5 turning periods.
    t_map = recs[-1].t_s + 1.0
    assert rows[0][0] == pytest.approx(t_map + 0.5)


def test_bad_recording_paths_fail_before_any_work(tmp_path):
    with pytest.raises(InputError, match="^--rerun: expected a file name ending in .rrd"):
        check_recording_path(tmp_path / "m.txt")
    r = CliRunner().invoke(app, ["mission", "--out", str(tmp_path / "m"), "--rerun", str(tmp_path / "m.json")])
    assert r.exit_code == 2 and "--rerun: expected a file name ending in .rrd" in r.output
    assert not (tmp_path / "m").exists()


def test_demo_style_direct_call_leaves_rerun_off(tmp_path, capsys):
    """`demo` calls the mission command's function directly, so --rerun stays typer's OptionInfo: it must
    read as "not given" (here the unknown scene is the first error, not a TypeError about the .rrd path)."""
    import typer

    from heteronav.cli.mission_commands import mission

    with pytest.raises(typer.Exit) as exc:
        mission(scene="nowhere", survey=None, out=tmp_path / "m", config=None, print_config=False, camera=None,
                start_m=None, start_latlon=None, goal_m=None, goal_latlon=None, planner=None, seed=None, stitch=None,
                land=None, force=False)
    assert exc.value.exit_code == 2
    assert "--scene: unknown scene 'nowhere'" in capsys.readouterr().err
