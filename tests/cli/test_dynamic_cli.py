"""``heteronav bench dynamic`` and ``mission --movers``: the issue's JSON schema and one-line errors."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError

runner = CliRunner()


def _one_line_error(res, name):
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and name in lines[0], res.output


@pytest.mark.parametrize("args,name", [
    (["--trials", "0"], "--trials"),
    (["--trials", "1", "--movers", "-1"], "--movers"),
    (["--trials", "1", "--unseen-boxes", "-2"], "--unseen-boxes"),
    (["--trials", "1", "--scene", "moon"], "scene"),
    (["--trials", "1", "--mover-speed", "run"], "--mover-speed"),
])
def test_bad_input_is_one_line(tmp_path, args, name):
    res = runner.invoke(app, ["bench", "dynamic", *args, "--json", str(tmp_path / "d.json")])
    _one_line_error(res, name)
    assert not (tmp_path / "d.json").exists()


@pytest.mark.slow
def test_bench_dynamic_writes_the_issue_schema(tmp_path):
    out = tmp_path / "d.json"
    res = runner.invoke(app, ["bench", "dynamic", "--scene", "lab", "--trials", "1", "--movers", "0",
                              "--json", str(out), "--md", str(tmp_path / "d.md")])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    fields = {"movers", "trials", "collision_free_rate", "static_collisions", "reached_rate"}
    (row,) = doc["settings"]
    assert fields <= set(row) and fields <= set(row["baseline"])
    assert row["movers"] == 0 and row["trials"] == 1
    assert {"speedup", "incremental_median_s", "astar_median_s"} <= set(doc["replanning"])
    # With no movers and the unseen boxes on the path, the reactive drive reaches the goal unharmed.
    assert row["static_collisions"] == 0 and row["reached_rate"] == 1.0
    assert doc["replanning"]["cost_mismatches"] == 0


def test_mission_config_takes_movers():
    from heteronav.mission.config import MissionConfig

    cfg = MissionConfig().merged({"drive": {"movers": 3}})
    assert cfg.drive.movers == 3 and cfg.drive.unseen_boxes == 2
    with pytest.raises(InputError, match="drive.movers"):
        MissionConfig().merged({"drive": {"movers": -1}})


@pytest.mark.slow
def test_sim_world_dynamic_drive_on_the_true_map():
    from heteronav.mission.config import MissionConfig
    from heteronav.mission.dynamic_report import dynamic_section
    from heteronav.mission.world import SimWorld
    from heteronav.sim import load_scene

    settings = MissionConfig().merged({"drive": {"movers": 0, "unseen_boxes": 1}}).drive
    res, world = SimWorld(load_scene("lab"), rng=1).dynamic_drive(None, settings, 0.3)
    assert res.status.value == "reached" and len(world.unseen_boxes) == 1
    assert np.isfinite(res.t_s[-1])
    html = dynamic_section(res, world)
    assert "reached" in html and "data:image/png;base64," in html


@pytest.mark.slow
def test_sim_world_dynamic_drive_steers_on_the_estimated_pose():
    """With the mission's estimator the controller sees odometry + marker fixes, not the plant;
    the goal and collisions are still judged on the true pose."""
    from heteronav.estimation.ugv_pose import OdometryNoise, UgvPoseEstimator
    from heteronav.mission.config import MissionConfig
    from heteronav.mission.world import SimWorld
    from heteronav.sim import load_scene

    scene = load_scene("lab")
    u = scene.truth.ugv
    d = MissionConfig().merged({"drive": {"movers": 0, "unseen_boxes": 1}}).drive
    est = UgvPoseEstimator([u.x_m + 0.01, u.y_m - 0.01, u.yaw_rad], [0.03, 0.03, np.deg2rad(5)],
                           OdometryNoise(d.odometry_speed_noise_m_s, np.deg2rad(d.odometry_yaw_rate_noise_deg_s),
                                         d.odometry_scale_sigma, d.odometry_yaw_scale_sigma))
    res, world = SimWorld(scene, rng=1).dynamic_drive(None, d, 0.3, estimator=est)
    err = np.hypot(*(res.seen_pose[:, :2] - res.pose[:, :2]).T)
    assert err[0] == pytest.approx(np.hypot(0.01, 0.01))
    assert err.max() > 0 and err.max() < 0.1  # an estimate, not the truth, and a sane one
    assert np.allclose(res.seen_pose[-1], est.pose)  # what the controller saw is the estimator's
    if res.status.value == "reached":
        assert np.hypot(*(res.pose[-1, :2] - world.goal_xy)) <= world.goal_radius_m
    assert res.status.value != "collision"
