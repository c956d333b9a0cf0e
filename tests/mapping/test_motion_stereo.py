"""Motion stereo: pair selection, fusion weights, the pair tie, and the single-camera terrain stage."""

import json

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.mapping.motion_stereo import REASONS, MotionStereoConfig, footprint, select_pairs
from heteronav.mapping.terrain_build import fuse_weighted, tie_pairs

CAM = Camera.from_fov(320, 240, 70.0)

#: A small single-camera scene: 2 m x 2 m at 5 mm cells, 320x240 shots with distortion.
SMALL = """
name: small
seed: 5
width_m: 2.0
height_m: 2.0
resolution_m: 0.005
n_hills: 1
hill_height_m: [0.08, 0.10]
hill_radius_m: [0.12, 0.14]
n_pits: 1
pit_depth_m: [0.08, 0.10]
pit_radius_m: [0.12, 0.14]
n_boxes: 1
box_size_m: [0.10, 0.14]
n_walls: 0
min_start_goal_m: 1.2
clearance_m: 0.2
camera: {width_px: 320, height_px: 240, hfov_deg: 70.0, dist: [-0.1, 0.05, 0, 0, 0]}
survey: {altitude_m: 1.2, overlap: 0.75, side_overlap: 0.45, attitude_jitter_deg: 1.0}
noise: {gps_sigma_m: 0.005, altitude_sigma_m: 0.003, attitude_sigma_deg: 0.3}
"""


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 3), st.floats(0, 3), st.floats(1.5, 2.0), st.floats(-0.05, 0.05)),
                min_size=2, max_size=9),
       st.integers(1, 3))
@example([(0.0, 0.0, 2.0, 0.0), (0.0, 0.0, 2.0, 5.960464477539063e-08)], 1)  # coincident footprints
def test_selected_pairs_meet_the_thresholds_and_every_rejection_is_named(shots, partners):
    cfg = MotionStereoConfig(max_partners=partners)
    poses = [world_from_nadir_camera(np.array([x, y, z]), 0.0, t, np.pi / 2 + t) for x, y, z, t in shots]
    cands = select_pairs(CAM, poses, 0.0, cfg)
    degree = np.zeros(len(poses), int)
    for c in cands:
        assert 0 <= c.i < c.j < len(poses)
        assert c.baseline_m == pytest.approx(np.linalg.norm(poses[c.j].translation - poses[c.i].translation))
        if c.reason is None:
            assert c.overlap >= cfg.min_overlap and cfg.min_b_over_h <= c.b_over_h <= cfg.max_b_over_h
            degree[[c.i, c.j]] += 1
        else:
            assert c.reason in REASONS and c.detail
            assert {"too_little_overlap": c.overlap < cfg.min_overlap,
                    "baseline_too_short": c.b_over_h < cfg.min_b_over_h,
                    "baseline_too_long": c.b_over_h > cfg.max_b_over_h}[c.reason]
    assert degree.max(initial=0) <= partners
    # symmetric in the order of the shots: the same unordered pairs come out reversed
    rev = select_pairs(CAM, poses[::-1], 0.0, cfg)
    n = len(poses) - 1
    assert {(c.i, c.j, c.reason) for c in cands if c.reason} == {(n - c.j, n - c.i, c.reason) for c in rev if c.reason}


def test_footprint_of_a_nadir_camera_matches_the_field_of_view():
    fp = footprint(CAM, world_from_nadir_camera(np.array([1.0, 2.0, 2.0]), 0, 0, np.pi / 2), 0.0)
    w = 2 * 2.0 * (CAM.width - 1) / 2 / CAM.fx
    assert np.ptp(fp[:, 0]) == pytest.approx(w, rel=1e-9)
    assert fp[:, 0].mean() == pytest.approx(1.0) and fp[:, 1].mean() == pytest.approx(2.0)


def test_fusion_weights_are_inverse_variance_and_the_gate_drops_outliers():
    grid = GridSpec((2, 2), 0.1, (0.05, 0.15))  # cells centred at x 0.05, 0.15 and y 0.15, 0.05
    a = np.array([[0.05, 0.15, 0.100], [0.05, 0.15, 0.104], [0.05, 0.15, 0.50]])  # last: an outlier
    va = np.array([1e-6, 4e-6, 1e-6])
    elev, var, count = fuse_weighted([a[:2], a[2:]], [va[:2], va[2:]], grid, min_points=2, gate_sigma=3,
                                     floor_sigma_m=0.003)
    w = np.array([1e6, 0.25e6])
    assert elev[0, 0] == pytest.approx((0.100 * w[0] + 0.104 * w[1]) / w.sum(), abs=1e-7)
    assert var[0, 0] == pytest.approx(1 / w.sum(), rel=1e-6)
    assert count[0, 0] == 2 and np.isnan(elev[1, 1])
    with pytest.raises(InputError, match="^variances_list"):
        fuse_weighted([a], [va[:2]], grid)


def test_tie_recovers_known_pair_offsets_and_tilts():
    rng = np.random.default_rng(3)
    grid = GridSpec((200, 200), 0.01, (0.005, 1.995))
    def ground(x, y):
        return 0.02 * np.sin(3 * x) * np.cos(2 * y)
    K = 6
    centres = np.array([[0.5, 0.5], [1.0, 0.5], [1.5, 0.5], [0.5, 1.2], [1.0, 1.2], [1.5, 1.2]])
    off = rng.normal(0, 0.05, K)
    tilt = rng.normal(0, 0.01, (K, 2))
    pts = []
    for k in range(K):
        xy = centres[k] + rng.uniform(-0.45, 0.45, (20000, 2))
        z = ground(*xy.T) + off[k] + (xy - centres[k]) @ tilt[k] + rng.normal(0, 0.001, len(xy))
        pts.append(np.c_[xy, z])
    tie = tie_pairs(pts, centres, grid, 0.05, 0.01)
    fixed = [tie.apply(k, p, centres[k]) for k, p in enumerate(pts)]
    # the overlaps fix every pair relative to the others; one common plane (the mean offset and tilt,
    # a gauge the priors set) is left: remove it by one least-squares plane over all pairs
    allp = np.concatenate(fixed)
    A = np.c_[np.ones(len(allp)), allp[:, :2]]
    coef, *_ = np.linalg.lstsq(A, allp[:, 2] - ground(*allp[:, :2].T), rcond=None)
    for p in fixed:
        e = p[:, 2] - ground(*p[:, :2].T) - np.c_[np.ones(len(p)), p[:, :2]] @ coef
        assert np.sqrt(np.mean(e ** 2)) < 0.0015
    total_tilt = tilt + tie.slope_xy
    assert np.abs(total_tilt - total_tilt.mean(axis=0)).max() < 1e-3
    # and the common plane is the mean of the errors, as the equal priors ask
    assert np.allclose(total_tilt.mean(axis=0), 0.0, atol=0.01)
    assert tie.residual_after_m < 0.2 * tie.residual_before_m
    before = [np.sqrt(np.mean((p[:, 2] - ground(*p[:, :2].T) - np.mean(off)) ** 2)) for p in pts]
    assert max(before) > 0.02  # the test starts from a real patchwork


@pytest.fixture(scope="module")
def small_survey(tmp_path_factory):
    from heteronav.sim import load_config, load_scene
    from heteronav.sim.stage import write_survey

    d = tmp_path_factory.mktemp("ms")
    (d / "small.yaml").write_text(SMALL)
    scene = load_scene(load_config(d / "small.yaml").replace(**{"survey.stereo": "none"}))
    write_survey(scene, d / "survey")
    return d


@pytest.mark.slow
def test_survey_stereo_none_cli_writes_shots_only(small_survey, tmp_path):
    from heteronav.cli import app

    res = CliRunner().invoke(app, ["survey", "--config", str(small_survey / "small.yaml"), "--stereo", "none",
                                   "--camera", "scene", "--attitude-sigma", "0.5", "--gps-sigma", "0.01",
                                   "--out", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    out = tmp_path / "s"
    assert not (out / "stereo").exists() and (out / "truth" / "poses.csv").is_file()
    info = json.loads((out / "truth" / "scene.json").read_text())
    assert info["config"]["survey"]["stereo"] == "none" and info["config"]["noise"]["attitude_sigma_deg"] == 0.5
    assert json.loads((out / "camera.json").read_text())["dist"][0] == pytest.approx(-0.1)
    shots = sorted((out / "images").glob("shot_*.png"))
    assert len(shots) >= 6
    # the true poses carry the configured attitude jitter (not a level camera)
    rows = [line.split(",") for line in (out / "truth" / "poses.csv").read_text().splitlines()[1:]]
    roll = np.array([float(r[5]) for r in rows])
    assert np.abs(roll).max() > 0.1


@pytest.mark.slow
def test_single_camera_terrain_writes_eval_and_pair_reasons(small_survey, tmp_path):
    from heteronav.mapping.terrain_stage import run_terrain

    res = run_terrain(small_survey / "survey", tmp_path / "t", evaluate=True)
    ev = json.loads((tmp_path / "t" / "eval.json").read_text())
    for key in ("rmse_flat_m", "pits_missed", "hills_missed", "hazard_recall", "hazard_precision"):
        assert key in ev
    assert ev["source"] == "motion_stereo"
    # 320x240 shots at 1.2 m: 7 mm ground pixels, about 1 cm depth noise per point before fusion
    assert ev["rmse_flat_m"] < 0.03
    assert ev["pits_missed"] == 0 and ev["hills_missed"] == 0
    rep = json.loads((tmp_path / "t" / "pairs.json").read_text())
    assert rep["pairs_used"] == res.pairs >= 3
    assert all(p["reason"] is None or p["reason"] in REASONS for p in rep["pairs"])
    assert np.isfinite(res.terrain.variance_m2[~res.terrain.unknown]).all()


def test_pairs_with_too_short_baselines_are_a_named_error(small_survey, tmp_path):
    from heteronav.cli import app
    from heteronav.mapping.motion_stereo import terrain_from_shots

    cam = Camera.from_fov(320, 240, 70.0)
    poses = [world_from_nadir_camera(np.array([0.8 + 0.01 * k, 0.8, 1.2]), 0, 0, np.pi / 2) for k in range(3)]
    img = np.zeros((240, 320, 3), np.uint8)
    grid = GridSpec((100, 100), 0.016, (0.008, 1.592))
    with pytest.raises(InputError, match=r"^images: no pair of shots gave depth \(3 baseline_too_short\)"):
        terrain_from_shots([img] * 3, cam, poses, grid)
    res = CliRunner().invoke(app, ["terrain", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
    assert res.exit_code != 0 and "Traceback" not in res.output


def test_rotation_averaging_makes_the_cameras_agree_with_the_relative_rotations():
    from scipy.spatial.transform import Rotation

    from heteronav.mapping.motion_stereo import average_rotations

    rng = np.random.default_rng(1)
    true = [Rotation.from_euler("zyx", [90 + rng.normal(0, 2), rng.normal(0, 2), 180 + rng.normal(0, 2)],
                                degrees=True).as_matrix() for _ in range(6)]
    noisy = [Rotation.from_rotvec(rng.normal(0, np.deg2rad(1.0), 3)).as_matrix() @ R for R in true]
    pairs = [(i, j, true[j].T @ true[i]) for i, j in [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (0, 3), (1, 4)]]
    out = average_rotations(noisy, pairs, np.deg2rad(1.0), np.deg2rad(0.01))

    def rel_err(Rs):
        return max(np.rad2deg(Rotation.from_matrix(Rs[j].T @ Rs[i] @ R.T).magnitude()) for i, j, R in pairs)

    assert rel_err(noisy) > 1.0 and rel_err(out) < 0.05
    # what is left is one rotation common to all cameras: the mean of the telemetry's errors
    common = [Rotation.from_matrix(o @ t.T).as_rotvec() for o, t in zip(out, true)]
    assert np.ptp(np.array(common), axis=0).max() < np.deg2rad(0.05)


def _synthetic_matches(rng, a, b, cam):
    pts = np.c_[rng.uniform(0.2, 1.8, 400), rng.uniform(0.3, 1.7, 400), rng.normal(0, 0.05, 400)]
    ua, _ = cam.project(a, pts)
    ub, _ = cam.project(b, pts)
    ok = np.all(np.isfinite(ua), 1) & np.all(np.isfinite(ub), 1)
    ok &= (ua[:, 0] >= 0) & (ua[:, 0] < cam.width) & (ua[:, 1] >= 0) & (ua[:, 1] < cam.height)
    ok &= (ub[:, 0] >= 0) & (ub[:, 0] < cam.width) & (ub[:, 1] >= 0) & (ub[:, 1] < cam.height)
    return ua[ok] + rng.normal(0, 0.2, ua[ok].shape), ub[ok] + rng.normal(0, 0.2, ub[ok].shape)


def test_relative_pose_recovers_the_truth_and_flags_contradicting_telemetry():
    from heteronav.geometry.pose import Pose
    from heteronav.mapping.frames import TelemetrySigma
    from heteronav.mapping.motion_stereo import relative_pose
    from scipy.spatial.transform import Rotation

    cam = Camera.from_fov(640, 480, 70.0, np.array([-0.1, 0.05, 0, 0, 0]))
    rng = np.random.default_rng(2)
    a = world_from_nadir_camera(np.array([0.8, 1.0, 1.75]), 0.01, -0.01, np.pi / 2)
    b = world_from_nadir_camera(np.array([1.25, 1.02, 1.76]), -0.012, 0.008, np.pi / 2 + 0.02)
    ua, ub = _synthetic_matches(rng, a, b, cam)
    truth = b.inverse() @ a
    sigma = TelemetrySigma(0.02, 0.01, 1.0)
    # the telemetry: the truth with 1 deg of rotation error and 2 cm of baseline error
    noisy = Pose(Rotation.from_rotvec([0.0, 0.012, 0.0]).as_matrix() @ truth.rotation,
                 truth.translation + [0.02, 0.0, 0.0], "camera2", "camera1")
    rel = relative_pose(ua, ub, cam, noisy, sigma, rng=0)
    assert rel.reason is None
    err = np.rad2deg(Rotation.from_matrix(rel.second_from_first.rotation @ truth.rotation.T).magnitude())
    assert err < 0.1  # the features fix the rotation far better than the telemetry's 1 deg
    t, tt = rel.second_from_first.translation, truth.translation
    assert np.rad2deg(np.arccos(t @ tt / np.linalg.norm(t) / np.linalg.norm(tt))) < 1.0
    # telemetry whose yaw is 180 deg off (a flipped leg) is refused with its reason
    flipped = Pose(Rotation.from_rotvec([0, 0, np.pi]).as_matrix() @ truth.rotation, truth.translation,
                   "camera2", "camera1")
    bad = relative_pose(ua, ub, cam, flipped, sigma, rng=0)
    assert bad.second_from_first is None and bad.reason == "pose_disagrees_with_telemetry" and "rotation" in bad.detail
    few = relative_pose(ua[:10], ub[:10], cam, noisy, sigma, rng=0)
    assert few.reason == "too_few_matches"


def test_flann_matching_agrees_with_brute_force_and_is_reproducible():
    """match_indices (FLANN k-d trees above FLANN_MIN_KEYPOINTS) against OpenCV's exhaustive matcher
    with the same ratio test and one-match-per-keypoint rule, on a textured image and its rotated copy."""
    import cv2

    from heteronav.mapping.motion_stereo import FLANN_MIN_KEYPOINTS, detect_features, match_indices

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur((rng.random((360, 480)) * 255).astype(np.uint8), (0, 0), 1.5)
    M = cv2.getRotationMatrix2D((240, 180), 7.0, 1.0)
    img2 = cv2.warpAffine(img, M, (480, 360), borderMode=cv2.BORDER_REFLECT)
    fa, fb = detect_features(img, 2000), detect_features(img2, 2000)
    assert len(fb.uv) >= FLANN_MIN_KEYPOINTS
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(fa.descriptors, fb.descriptors, k=2)
    good = sorted((p[0].distance, p[0].queryIdx, p[0].trainIdx) for p in knn
                  if len(p) == 2 and p[0].distance < 0.75 * p[1].distance)
    seen, exact = set(), set()
    for _, qa, tb in good:  # the closest match per keypoint of b
        if tb not in seen:
            seen.add(tb)
            exact.add((qa, tb))
    cv2.setRNGSeed(1)
    ia, ib = match_indices(fa, fb)
    ours = set(zip(ia.tolist(), ib.tolist()))
    assert len(exact) > 300
    assert len(ours & exact) >= 0.95 * len(exact)
    assert len(ours - exact) <= 0.05 * len(ours)
    cv2.setRNGSeed(1)
    ia2, ib2 = match_indices(fa, fb)
    np.testing.assert_array_equal(ia, ia2)
    np.testing.assert_array_equal(ib, ib2)
    # the matched keypoints follow the rotation (the matches are right, not just equal)
    pred = fa.uv[ia] @ M[:, :2].T + M[:, 2]
    assert np.median(np.linalg.norm(pred - fb.uv[ib], axis=1)) < 0.5


@pytest.mark.parametrize("vertical", [False, True])
def test_unmatchable_disparities_are_masked_as_a_pixel_by_pixel_check_says(vertical):
    """_mask_unmatchable against a plain loop: a disparity survives only when its pixel and its match
    (u - d) come from inside both source images; with a stride only [::s, ::s] is kept."""
    from types import SimpleNamespace

    from heteronav.mapping.motion_stereo import _mask_unmatchable

    rng = np.random.default_rng(1)
    H, W = 12, 20
    maps = tuple((rng.random((H, W)) * 26 - 3).astype(np.float32) for _ in range(4))
    rect = SimpleNamespace(maps=maps, size=(W, H), vertical=vertical)
    shape = (W, H) if vertical else (H, W)
    d = (rng.random(shape) * 8).astype(np.float32)
    d[rng.random(shape) < 0.2] = np.nan

    def inside(xm, ym, r, c):
        i, j = (c, r) if vertical else (r, c)
        return 0 <= xm[i, j] <= W - 1 and 0 <= ym[i, j] <= H - 1

    want = np.full(shape, np.nan, np.float32)
    for r in range(shape[0]):
        for c in range(shape[1]):
            if np.isfinite(d[r, c]):
                u = int(np.round(c - d[r, c]))
                if 0 <= u < shape[1] and inside(maps[0], maps[1], r, c) and inside(maps[2], maps[3], r, u):
                    want[r, c] = d[r, c]
    assert 0 < np.isfinite(want).sum() < np.isfinite(d).sum()
    np.testing.assert_array_equal(_mask_unmatchable(d, rect), want)
    got = _mask_unmatchable(d, rect, 3)
    np.testing.assert_array_equal(got[::3, ::3], want[::3, ::3])
    other = np.ones(shape, bool)
    other[::3, ::3] = False
    assert np.isnan(got[other]).all()


def test_pair_gates_allow_for_the_stated_gps_error():
    """At the field a pair of true overlap 0.6 came out of its telemetry at 0.498 (and B/H 0.703):
    with the stated GPS error the gates let it in; a pair too far apart even then stays out."""
    h = 10.0
    w = 2 * h * (CAM.width - 1) / 2 / CAM.fx  # the footprint's width along x [m]

    def pair(overlap):
        return [world_from_nadir_camera(np.array([x, 0.0, h]), 0, 0, np.pi / 2) for x in (0.0, (1 - overlap) * w)]

    cfg = MotionStereoConfig(max_b_over_h=0.8)
    for sigma, want in ((0.0, "too_little_overlap"), (0.5, None)):
        (c,) = select_pairs(CAM, pair(0.48), 0.0, cfg, position_sigma_m=sigma)
        assert c.overlap == pytest.approx(0.48, abs=0.01) and c.reason == want
    (c,) = select_pairs(CAM, pair(0.30), 0.0, cfg, position_sigma_m=0.5)  # 2 sqrt(2) 0.5 m buys < 0.15
    assert c.reason == "too_little_overlap" and "allowing 1.41 m of baseline error" in c.detail
    # the upper baseline/height limit on the baseline shortened by the same allowance
    long = [world_from_nadir_camera(np.array([x, 0.0, h]), 0, 0, np.pi / 2) for x in (0.0, 7.2)]
    cfg = MotionStereoConfig(min_overlap=0.3)
    assert select_pairs(CAM, long, 0.0, cfg)[0].reason == "baseline_too_long"
    assert select_pairs(CAM, long, 0.0, cfg, position_sigma_m=0.5)[0].reason is None
    # a short baseline gets no allowance (it may truly be short)
    short = [world_from_nadir_camera(np.array([x, 0.0, h]), 0, 0, np.pi / 2) for x in (0.0, 0.5)]
    assert select_pairs(CAM, short, 0.0, cfg, position_sigma_m=0.5)[0].reason == "baseline_too_short"
    with pytest.raises(InputError, match="^position_sigma_m"):
        select_pairs(CAM, short, 0.0, cfg, position_sigma_m=-1.0)


@settings(max_examples=200, deadline=None)
@given(fb=st.floats(1.0, 5000.0), z_lo=st.floats(0.2, 100.0), spread=st.floats(1.0, 3.0),
       margin=st.floats(0.0, 0.5), width=st.integers(64, 4000))
def test_disparity_band_covers_the_depths_in_whole_sgbm_steps(fb, z_lo, spread, margin, width):
    # The band searched holds every disparity of the stated depths (widened by the margin), in
    # whole steps of 16 as SGBM searches them, and stays inside the image; or the pair is refused.
    from heteronav.mapping.motion_stereo import disparity_band

    z_hi = z_lo * spread
    band = disparity_band(fb, z_lo, z_hi, margin, width)
    need_hi = fb / (z_lo * (1 - margin)) if margin < 1 else np.inf
    if isinstance(band, str):
        assert "disparity up to" in band and np.ceil(need_hi) + 1 >= width - 16
        return
    d_lo, d_hi = band
    assert d_lo <= fb / (z_hi * (1 + margin)) + 1e-9
    assert d_hi >= need_hi - 1e-9
    assert d_hi <= width - 17
    assert d_hi - d_lo + 1 >= 16
    assert (d_hi - d_lo + 1) % 16 == 0 or d_hi == width - 17
