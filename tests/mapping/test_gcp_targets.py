"""Ground control targets in the simulator: laid out on flat ground, painted into the albedo only, found in
the rendered shots where they project; ``write_survey(gcp=N)`` writes gcp_list.txt and leaves the rest alone."""

import json

import numpy as np
import pytest
from scipy import ndimage

from heteronav.errors import InputError
from heteronav.sim import load_config, load_scene
from heteronav.sim.gcp import detect_targets, paint_targets, place_targets
from heteronav.sim.render import render
from heteronav.sim.survey import plan_survey, scene_camera

from .test_motion_stereo import SMALL


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("gcp")
    (d / "small.yaml").write_text(SMALL)
    # the covering lines these tests were drawn on (max_shots=4 keeps the first line's shots)
    scene = load_scene(load_config(d / "small.yaml").replace(**{"survey.stereo": "none", "survey.cross_track": "cover"}))
    cam = scene_camera(scene)
    shots = plan_survey(scene, cam, scene.config.survey, rng=0)
    return d, scene, cam, shots


def test_targets_lie_on_flat_ground_away_from_hazards_and_change_only_the_albedo(small):
    _, scene, cam, shots = small
    t = place_targets(scene, cam, [s.world_from_camera() for s in shots], 4)
    assert len(t.ids) == 4 and scene.config.ugv.marker_id not in t.ids and len(set(t.ids)) == 4
    g = scene.grid
    # independent check: distance from each centre to the nearest true hazard / UGV / goal cell
    bad = scene.truth.terrain.hazard.astype(bool) | (scene.truth.labels >= 5)
    dist_m = ndimage.distance_transform_edt(~bad) * g.resolution_m
    rc = g.world_to_index(t.xyz_m[:, :2])
    half = t.side_m * 8 / 6 / 2
    assert np.all(dist_m[rc[:, 0], rc[:, 1]] >= half * np.sqrt(2))
    # well spread: pairwise at least a target apart, and not on one line
    d = np.linalg.norm(t.xyz_m[:, None, :2] - t.xyz_m[None, :, :2], axis=2)
    assert d[np.triu_indices(4, 1)].min() > 2 * half
    painted = paint_targets(scene, t)
    for name in ("elevation", "hazard", "slope_rad", "step_m", "cost"):
        assert np.array_equal(getattr(painted.truth.terrain, name), getattr(scene.truth.terrain, name)), name
    assert np.array_equal(painted.truth.labels, scene.truth.labels)
    assert np.array_equal(painted.surface_m, scene.surface_m)
    changed = np.any(painted.albedo != scene.albedo, axis=2)
    assert changed.any()
    ag = scene.albedo_grid
    w = ag.cell_to_world(np.argwhere(changed))
    near = np.min(np.max(np.abs(w[:, None, :] - t.xyz_m[None, :, :2]), axis=2), axis=1)
    assert near.max() <= half + ag.resolution_m  # only inside the targets' squares


def test_the_detector_finds_each_target_where_its_centre_projects(small):
    _, scene, cam, shots = small
    poses = [s.world_from_camera() for s in shots]
    t = place_targets(scene, cam, poses, 3)
    painted = paint_targets(scene, t)
    errs = []
    for p in poses:
        img = render(painted, cam, p).image
        found = detect_targets(img, cam, t.ids)
        for k, mid in enumerate(t.ids):
            uv, depth = cam.project(p, t.xyz_m[k][None])
            inside = (8 < uv[0, 0] < cam.width - 8) and (8 < uv[0, 1] < cam.height - 8)
            if int(mid) in found:
                errs.append(np.linalg.norm(found[int(mid)] - uv[0]))
            elif inside:
                # a target whose centre is well inside may still be cut by the image edge; it must then be
                # close to it
                corners = t.xyz_m[k][None] + np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]) * t.side_m * 4 / 6
                cuv, _ = cam.project(p, corners)
                assert (cuv.min() < 4) or (cuv[:, 0].max() > cam.width - 4) or (cuv[:, 1].max() > cam.height - 4)
    assert len(errs) >= 6
    assert max(errs) < 0.8 and float(np.median(errs)) < 0.35  # px at 5 mm/px: the detector's error, lens distortion on


def test_too_many_targets_is_a_named_error(small):
    _, scene, cam, shots = small
    with pytest.raises(InputError, match="^gcp: expected 1 to 20"):
        place_targets(scene, cam, [s.world_from_camera() for s in shots], 0)
    with pytest.raises(InputError, match="^gcp: "):
        place_targets(scene, cam, [s.world_from_camera() for s in shots], 20)


@pytest.mark.slow
def test_a_survey_with_targets_writes_gcp_list_and_keeps_the_telemetry(small):
    from heteronav.io.gcp import read_gcp_list
    from heteronav.sim.stage import write_survey

    d, scene, _, _ = small
    write_survey(scene, d / "plain", max_shots=4)
    res = write_survey(scene, d / "gcp", max_shots=4, gcp=2, gcp_sigma_m=0.003)
    assert res.files["gcp"] == "gcp_list.txt"
    # the targets are drawn after the telemetry: the same noise as the survey without them
    assert (d / "plain" / "telemetry.csv").read_text() == (d / "gcp" / "telemetry.csv").read_text()
    assert np.array_equal(np.load(d / "plain" / "truth" / "elevation.npy"), np.load(d / "gcp" / "truth" / "elevation.npy"))
    team = json.loads((d / "gcp" / "team.json").read_text())
    assert team["gcp_sigma_m"] == 0.003 and "gcp_sigma_m" not in json.loads((d / "plain" / "team.json").read_text())
    names = [ln.split(",")[0] for ln in (d / "gcp" / "telemetry.csv").read_text().splitlines()[1:]]
    gc = read_gcp_list(d / "gcp" / "gcp_list.txt", images=names)
    truth = json.loads((d / "gcp" / "truth" / "gcp.json").read_text())
    true = {g["name"]: g["true_xyz_m"] for g in truth["gcps"]}
    assert len(gc) >= 1 and len(gc.observations) >= 2
    err = gc.xyz_m - np.array([true[n] for n in gc.names])
    assert np.all(np.abs(err) < 5 * 0.003) and np.any(err != 0)  # surveyed, not the truth
    for o in truth["observations"]:
        assert np.linalg.norm(np.subtract(o["detected_uv_px"], o["true_uv_px"])) < 0.6


def _block_shift(survey, report):
    """Mean ground displacement (plane z = 0) of the image centres placed with the poses motion stereo used
    against the true poses [m] (x, y)."""
    from heteronav.io.telemetry import read_telemetry_csv

    truth = {t.image: t.world_from_camera() for t in read_telemetry_csv(survey / "truth" / "poses.csv")}

    def ground(R, c):
        r = R @ np.array([0.0, 0.0, 1.0])
        return c[:2] - r[:2] * c[2] / r[2]

    d = [ground(np.asarray(e["world_from_camera"])[:3, :3], np.asarray(e["world_from_camera"])[:3, 3])
         - ground(truth[e["shot"]].rotation, truth[e["shot"]].translation) for e in report["poses"]]
    return np.mean(d, 0)


@pytest.mark.slow
def test_ground_control_removes_the_blocks_common_shift_and_a_misclick_is_flagged(small):
    """End to end on a small single-camera survey: the targets rendered, detected, surveyed with 3 mm error;
    the terrain stage with and without them, and with one observation clicked 25 px off."""
    from heteronav.mapping.terrain_stage import run_terrain
    from heteronav.sim.stage import write_survey

    d, scene, _, _ = small
    survey = d / "survey4"
    write_survey(scene, survey, gcp=4)
    runs = {}
    for key, gcp in (("off", False), ("on", None)):
        res = run_terrain(survey, d / f"t_{key}", evaluate=True, gcp=gcp)
        runs[key] = (res, json.loads((d / f"t_{key}" / "pairs.json").read_text()))
    lines = (survey / "gcp_list.txt").read_text().splitlines()
    cols = lines[1].split()
    cols[3] = f"{float(cols[3]) + 25.0:.3f}"  # one observation mis-clicked by 25 px
    (d / "clicked.txt").write_text("\n".join([lines[0], " ".join(cols)] + lines[2:]) + "\n")
    res = run_terrain(survey, d / "t_click", evaluate=True, gcp=d / "clicked.txt")
    runs["click"] = (res, json.loads((d / "t_click" / "pairs.json").read_text()))
    off, on, click = (np.linalg.norm(_block_shift(survey, runs[k][1])) for k in ("off", "on", "click"))
    gc = runs["on"][1]["ground_control"]
    assert runs["off"][1]["ground_control"] is None and gc["applied"] and gc["flagged"] == 0
    assert on < 0.5 * off and on < 0.004  # m: the telemetry's mean error gone, the survey's 3 mm left
    assert all(g["residual_px"] < 1.0 and g["residual_ground_m"] < 0.01 for g in gc["gcps"])
    ev = json.loads((d / "t_on" / "eval.json").read_text())
    assert ev["ground_control"]["gcps"] and ev["rmse_flat_m"] <= runs["off"][0].evaluation["rmse_flat_m"] + 0.002
    gk = runs["click"][1]["ground_control"]
    bad = [g for g in gk["gcps"] if g["flagged"]]
    assert len(bad) == 1 and bad[0]["name"] == cols[6] and bad[0]["flags"][0]["image"] == cols[5]
    assert abs(click - on) < 0.002  # the robust loss: the click does not bend the block


@pytest.mark.slow
def test_cli_survey_gcp_and_terrain_gcp_errors(small, tmp_path):
    """``survey --gcp N`` writes gcp_list.txt; ``terrain --gcp FILE`` with a bad file exits non-zero with one
    line naming the option and the line, before any motion-stereo work."""
    from typer.testing import CliRunner

    from heteronav.cli import app

    d = small[0]
    out = tmp_path / "s"
    res = CliRunner().invoke(app, ["survey", "--config", str(d / "small.yaml"), "--stereo", "none", "--camera", "scene",
                                   "--gcp", "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "gcp_list.txt").read_text().startswith("LOCAL_ENU\n") and "targets found" in res.output
    bad = tmp_path / "bad.txt"
    bad.write_text("LOCAL_ENU\n1 2 3 4 5 shot_0000.png g\n1 2 3 4 x shot_0001.png g\n")
    res = CliRunner().invoke(app, ["terrain", str(out), "--gcp", str(bad), "--out", str(tmp_path / "t")])
    assert res.exit_code != 0
    msg = res.output.strip()
    assert msg.startswith(f"error: --gcp {bad} line 3: 'x' is not a number") and "\n" not in msg and "Traceback" not in msg
    res = CliRunner().invoke(app, ["survey", "--config", str(d / "small.yaml"), "--gcp", "99", "--out", str(tmp_path / "u")])
    assert res.exit_code != 0 and res.output.strip().startswith("error: --gcp: expected 0 to 20")
