"""The level-ground prior: the block's common tilt fitted on its ground points and removed."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from heteronav.errors import InputError
from heteronav.geometry.pose import Pose, world_from_nadir_camera
from heteronav.io.survey_folder import stated_level_ground
from heteronav.mapping.shot_adjust import fit_ground_plane, level_block

from .test_motion_stereo import SMALL as _SMALL_MS


def _level_block(rng, n_points=1500, hazard_share=0.15):
    """Nine nadir shots at 1.75 m over a level floor (3 mm scatter) with raised boxes and sunk pits
    (``hazard_share`` of the points, 6-12 cm off the floor): poses and points."""
    poses = [world_from_nadir_camera(np.array([0.6 + 0.45 * i, 0.6 + 0.35 * j, 1.75]),
                                     rng.normal(0, 0.01), rng.normal(0, 0.01), np.pi / 2 + rng.normal(0, 0.05))
             for j in range(3) for i in range(3)]
    X = np.c_[rng.uniform(0.0, 2.0, n_points), rng.uniform(0.0, 1.6, n_points), rng.normal(0, 0.003, n_points)]
    bad = rng.random(n_points) < hazard_share
    X[bad, 2] += rng.choice([-1, 1], bad.sum()) * rng.uniform(0.06, 0.12, bad.sum())
    return poses, X


@settings(max_examples=20, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.integers(0, 2 ** 31 - 1))
def test_a_block_tilted_by_a_known_rotation_comes_back_level(roll_deg, pitch_deg, px, py, seed):
    rng = np.random.default_rng(seed)
    poses, X = _level_block(rng)
    # tilt the whole block (poses and points) by a known rotation about a horizontal axis through a pivot
    T = Rotation.from_rotvec(np.deg2rad([roll_deg, pitch_deg, 0.0])).as_matrix()
    centroid = np.mean([p.translation for p in poses], 0)
    pivot = centroid + [px, py, 0.0]
    tilted = [Pose(T @ p.rotation, pivot + T @ (p.translation - pivot), p.to_frame, p.from_frame) for p in poses]
    Xt = pivot + (X - pivot) @ T.T
    c_tilted = np.mean([p.translation for p in tilted], 0)
    out, Xl, lv = level_block(tilted, Xt, c_tilted, max_tilt_deg=3.0)
    assert lv.applied and lv.reason == "used"
    # the fitted tilt is the applied one, within a few of its stated sigmas
    true_tilt = float(np.rad2deg(np.arccos(T[2, 2])))
    assert abs(lv.tilt_deg - true_tilt) < 0.01 + 5 * lv.tilt_sigma_deg
    # the cameras' centroid did not move, the rotation has no yaw, and the block is level again
    assert np.allclose(np.mean([p.translation for p in out], 0), c_tilted, atol=1e-12)
    assert abs(Rotation.from_matrix(lv.rotation).as_rotvec()[2]) < 1e-12
    coef, *_ = fit_ground_plane(Xl)
    assert np.rad2deg(np.hypot(*coef[:2])) < 0.01
    # the cameras' attitudes are the untilted ones again (the block is rigid, so rotations differ by the
    # residual tilt only) and the shape of the block is unchanged
    for a, b in zip(out, poses):
        assert np.rad2deg(Rotation.from_matrix(a.rotation @ b.rotation.T).magnitude()) < 0.005 + 5 * lv.tilt_sigma_deg
    d_before = np.linalg.norm(Xt[:, None] - np.array([p.translation for p in tilted])[None], axis=2)
    d_after = np.linalg.norm(Xl[:, None] - np.array([p.translation for p in out])[None], axis=2)
    assert np.allclose(d_before, d_after, atol=1e-9)


def test_a_tilt_beyond_the_gate_is_not_removed():
    rng = np.random.default_rng(3)
    poses, X = _level_block(rng)
    T = Rotation.from_rotvec(np.deg2rad([2.0, 0.0, 0.0])).as_matrix()
    Xt = X @ T.T
    out, Xl, lv = level_block(poses, Xt, np.zeros(3), max_tilt_deg=1.0)
    assert not lv.applied and "not applied" in lv.reason
    assert lv.tilt_deg == pytest.approx(2.0, abs=0.05)
    assert out == poses and np.array_equal(Xl, Xt)
    _, _, few = level_block(poses, Xt[:10], np.zeros(3), max_tilt_deg=5.0)
    assert not few.applied and "points" in few.reason


def test_the_plane_fit_ignores_hazards_that_ordinary_least_squares_follows():
    rng = np.random.default_rng(8)
    X = np.c_[rng.uniform(0, 2, 4000), rng.uniform(0, 2, 4000), rng.normal(0, 0.003, 4000)]
    X[X[:, 0] > 1.6, 2] += 0.10  # a row of boxes along one side: a least-squares plane tilts toward it
    coef, cov, inl, scatter, _ = fit_ground_plane(X)
    ls = np.linalg.lstsq(np.c_[X[:, :2], np.ones(len(X))], X[:, 2], rcond=None)[0]
    assert abs(ls[0]) > 0.02                             # the naive fit is pulled ...
    assert abs(coef[0]) < 3e-4 and abs(coef[1]) < 3e-4   # ... the robust one is not
    assert not inl[X[:, 0] > 1.65].any() and inl[X[:, 0] < 1.5].mean() > 0.98
    assert scatter == pytest.approx(0.003, rel=0.15)
    # the slope's sigma is the textbook one: scatter / (sqrt(n) std(x)) over the inliers
    assert np.sqrt(cov[0, 0]) == pytest.approx(0.003 / (np.sqrt(inl.sum()) * X[inl, 0].std()), rel=0.1)


def test_the_team_files_key_is_read_strictly():
    assert stated_level_ground({}) is False and stated_level_ground({"ground_level": True}) is True
    with pytest.raises(InputError, match="^team.json: ground_level"):
        stated_level_ground({"ground_level": "yes"})


def test_the_lab_states_a_level_ground_and_the_field_does_not():
    from heteronav.sim import scene_config
    from heteronav.sim.stage import LEVEL_UNDULATION_M

    # team_file states the key from the scene's undulation; the built-in scenes' configs decide it
    assert scene_config("lab").undulation_m <= LEVEL_UNDULATION_M
    assert scene_config("field").undulation_m > LEVEL_UNDULATION_M
    assert scene_config("scene1").undulation_m > LEVEL_UNDULATION_M


#: A small lab-like single-camera scene (320x240 shots with distortion at 1.2 m) on a level floor (no
#: undulation: the prior's assumption holds exactly; the lab's 1 cm undulation tilts its best plane by up to
#: 0.45 deg, see docs/mapping.md), its telemetry's attitude error large against its GPS error so that the
#: block's common tilt dominates its shift.
# test_motion_stereo's small single-camera scene, on a level floor and with a 1 deg attitude noise
SMALL = (_SMALL_MS.replace("resolution_m: 0.005\n", "resolution_m: 0.005\nundulation_m: 0.0\n")
         .replace("noise: {gps_sigma_m: 0.005, altitude_sigma_m: 0.003, attitude_sigma_deg: 0.3}",
                  "noise: {gps_sigma_m: 0.002, altitude_sigma_m: 0.003, attitude_sigma_deg: 1.0}"))
assert "undulation_m: 0.0" in SMALL and "attitude_sigma_deg: 1.0" in SMALL


def _shift(survey, poses_by_name):
    """Mean ground displacement (plane z = 0) of the image centres placed with ``poses_by_name`` against the
    true poses [m] (x, y)."""
    from heteronav.io.telemetry import read_telemetry_csv

    truth = {t.image: t.world_from_camera() for t in read_telemetry_csv(survey / "truth" / "poses.csv")}

    def ground(p):
        r = p.rotation @ np.array([0.0, 0.0, 1.0])
        return p.translation[:2] - r[:2] * p.translation[2] / r[2]

    return np.mean([ground(p) - ground(truth[n]) for n, p in poses_by_name.items()], 0)


@pytest.fixture(scope="module")
def tilted_survey(tmp_path_factory):
    from heteronav.sim import load_config, load_scene
    from heteronav.sim.stage import write_survey

    d = tmp_path_factory.mktemp("level")
    (d / "small.yaml").write_text(SMALL)
    # the covering lines this test was drawn on (the prior's test, not the flight plan's)
    write_survey(load_scene(load_config(d / "small.yaml").replace(**{"survey.stereo": "none",
                                                                     "survey.cross_track": "cover"})), d / "survey")
    return d / "survey"


class _Runs:
    """Motion stereo on the tilted survey as the terrain stage runs it, one run per config (cached)."""

    def __init__(self, survey):
        from heteronav.io.telemetry import read_telemetry_csv
        from heteronav.mapping import terrain_stage as ts
        from heteronav.mapping.stitch_stage import read_camera_json

        self.survey, self.ts = survey, ts
        self.info = ts._team_info(survey)
        self.cam = read_camera_json(survey)
        recs = read_telemetry_csv(survey / "telemetry.csv")
        self.poses = [r.world_from_camera() for r in recs]
        self.names = [r.image for r in recs]
        self.cache = {}

    def __call__(self, key, cfg):
        from heteronav.io.atomic import read_image
        from heteronav.mapping.motion_stereo import terrain_from_shots

        if key not in self.cache:
            ts, info = self.ts, self.info
            self.cache[key] = terrain_from_shots(
                lambda i: read_image(self.survey / "images" / self.names[i]), self.cam, self.poses,
                ts._terrain_grid(info, self.poses, self.cam, None), ts._rules(info, None),
                sigma=ts._telemetry_sigma(info), names=self.names,
                build=ts._build_config(info, ts._ground_window(info)), config=cfg,
                rng=info.get("config", {}).get("seed", 0), marker=info.get("ugv"))
        return self.cache[key]


@pytest.fixture(scope="module")
def runs(tilted_survey):
    return _Runs(tilted_survey)


def _poses(rep):
    return {e["shot"]: Pose(np.asarray(e["world_from_camera"])[:3, :3], np.asarray(e["world_from_camera"])[:3, 3],
                            "world", "camera") for e in rep["poses"]}


@pytest.mark.slow
def test_on_a_single_camera_survey_the_prior_removes_the_tilts_shift(tilted_survey, runs):
    from heteronav.io.telemetry import read_telemetry_csv
    from heteronav.mapping.terrain_stage import evaluate_terrain
    from heteronav.mapping.motion_stereo import MotionStereoConfig

    team = json.loads((tilted_survey / "team.json").read_text())
    assert team["ground_level"] is True  # the small scene's level floor: stated level
    assert runs.info["ground_level"] is True
    res = {}
    for level in (False, True):
        tm, rep = runs(level, MotionStereoConfig(level_ground=level))
        res[level] = (tm, rep, _shift(tilted_survey, _poses(rep)))
    # what the telemetry's mean GPS error alone would shift the block by (read from the truth)
    tel = {t.image: t for t in read_telemetry_csv(tilted_survey / "telemetry.csv")}
    tru = {t.image: t for t in read_telemetry_csv(tilted_survey / "truth" / "poses.csv")}
    gps = np.mean([tel[n].world_from_camera().translation[:2] - tru[n].world_from_camera().translation[:2]
                   for n in tel], 0)
    off, on = res[False][2], res[True][2]
    lv = res[True][1]["level_ground"]
    assert res[False][1]["level_ground"] is None and lv["applied"]
    # the survey starts with a real tilt shift (several mm beyond the GPS part) ...
    assert np.linalg.norm(off - gps) > 0.004
    # ... and the prior removes most of it: what is left is near the GPS mean's shift
    assert np.linalg.norm(on - gps) < 0.35 * np.linalg.norm(off - gps)
    assert np.linalg.norm(on) < np.linalg.norm(off)
    # the map is no worse for it
    ev = {k: evaluate_terrain(res[k][0], tilted_survey / "truth") for k in res}
    assert ev[True]["rmse_flat_m"] <= ev[False]["rmse_flat_m"] + 0.002


@pytest.mark.slow
def test_with_the_prior_off_nothing_changes(runs):
    """Off (the default for a team file without the key), and on but refused by its gate, give bit-identical
    maps: the prior's only effect is the one rotation."""
    from heteronav.mapping.motion_stereo import MotionStereoConfig

    base, rep0 = runs(False, MotionStereoConfig(level_ground=False))
    refused, rep1 = runs("refused", MotionStereoConfig(level_ground=True, level_gate_sigma=0.0, level_floor_deg=0.0))
    assert rep0["level_ground"] is None and rep1["level_ground"]["applied"] is False
    assert rep1["level_ground"]["tilt_deg"] > 0
    for layer in ("elevation", "variance_m2"):
        assert np.array_equal(getattr(base, layer), getattr(refused, layer), equal_nan=True), layer
    for layer in ("hazard", "unknown"):
        assert np.array_equal(getattr(base, layer), getattr(refused, layer)), layer
    assert rep0["poses"] == rep1["poses"]


@pytest.mark.slow
def test_the_missions_motion_stereo_step_reads_the_team_files_statement(tilted_survey, monkeypatch):
    """The mission's terrain step on a single-camera survey passes team.json's ground_level on."""
    from heteronav.mapping import motion_stereo
    from heteronav.mission.inputs import read_mission_inputs
    from heteronav.mission.steps import motion_terrain_step

    seen = []
    real = motion_stereo.terrain_from_shots

    def spy(*a, **k):
        tm, rep = real(*a, **k)
        seen.append((k["config"].level_ground, rep["level_ground"]))
        return tm, rep

    monkeypatch.setattr(motion_stereo, "terrain_from_shots", spy)
    terrain, _ = motion_terrain_step(read_mission_inputs(tilted_survey)[0])
    assert seen and seen[0][0] is True and seen[0][1]["applied"]
    assert np.isfinite(terrain.elevation[~terrain.unknown]).all()
