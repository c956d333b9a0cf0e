"""Stitching against the simulator's truth (small 320x240 renders to stay fast)."""

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.homography import apply_homography, image_from_ground
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.mapping.evaluate import flat_ground_points, registration_errors
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.register import RegistrationConfig, prior_ground_from_image, refine_placements, register_frames
from heteronav.mapping.stitch import stitch

SIZE = {"camera.width_px": 320, "camera.height_px": 240}
CONFIG = RegistrationConfig(max_features=1000)


def _survey(texture="grass", **noise):
    from heteronav.sim import load_scene
    from heteronav.sim.survey import noisy_telemetry, plan_survey, render_shots, scene_camera

    s = load_scene("lab", texture=texture, **SIZE, **{f"noise.{k}": v for k, v in noise.items()})
    cam = scene_camera(s)
    gen = np.random.default_rng(3)
    shots = plan_survey(s, cam, s.config.survey, rng=gen)
    tel = noisy_telemetry(shots, s.config.noise, rng=gen)
    frames = [Frame(f.view.image, cam, f.telemetry.world_from_camera(), f.shot.name)
              for f in render_shots(s, cam, shots, tel, rng=gen)]
    t = s.truth
    pts = flat_ground_points(s.surface_m, t.terrain.elevation, t.terrain.hazard, s.grid, 0.05)
    n = s.config.noise
    return dict(frames=frames, truth=[sh.world_from_camera() for sh in shots], pts=pts, cam=cam, scene=s,
                sigma=TelemetrySigma(n.gps_sigma_m, n.altitude_sigma_m, n.attitude_sigma_deg),
                gsd=s.config.survey.altitude_m / cam.fx)


@pytest.fixture(scope="module")
def textured():
    return _survey()


@pytest.fixture(scope="module")
def uniform():
    return _survey("uniform")


def _eval(sv, method, tol=0.02):
    reg = register_frames(sv["frames"], method, config=CONFIG, sigma=sv["sigma"], rng=0)
    return reg, registration_errors(reg.placements, sv["truth"], [sv["cam"]] * len(sv["frames"]), sv["pts"],
                                    sv["gsd"], tol)


def test_pose_homography_matches_projection():
    # the pose method's homography must map pixels to where the camera's rays meet the ground plane
    K = np.array([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]])
    cam = Camera(320, 240, K, np.zeros(5))
    pose = world_from_nadir_camera([1.0, 2.0, 1.8], 0.05, -0.08, 1.2)
    G = prior_ground_from_image(Frame(np.zeros((240, 320, 3), np.uint8), cam, pose), 0.1)
    xyz = np.array([[1.2, 2.1, 0.1], [0.7, 1.6, 0.1], [1.5, 2.4, 0.1]])
    uv, _ = cam.project(pose, xyz)
    assert np.allclose(apply_homography(G, uv), xyz[:, :2], atol=1e-9)
    assert np.allclose(np.linalg.inv(G) / np.linalg.inv(G)[2, 2],
                       image_from_ground(K, pose, 0.1) / image_from_ground(K, pose, 0.1)[2, 2])


def test_pose_with_exact_telemetry_is_exact(textured):
    frames = [Frame(f.image, f.camera, t, f.name) for f, t in zip(textured["frames"], textured["truth"])]
    reg = register_frames(frames, "pose")
    e = registration_errors(reg.placements, textured["truth"], [textured["cam"]] * len(frames), textured["pts"],
                            textured["gsd"], 0.02)
    # only parallax remains: the +-1 cm undulation and the flanks of hills off the plane z = 0
    assert e.placed == len(frames) and e.rms_m < 0.006 and e.success_rate == 1.0


def test_features_and_hybrid_on_texture(textured):
    _, pose = _eval(textured, "pose")
    reg_f, feat = _eval(textured, "features")
    reg_h, hyb = _eval(textured, "hybrid")
    assert pose.placed == feat.placed == hyb.placed == 12
    assert feat.rms_m < 0.015 and feat.success_rate >= 0.9
    assert hyb.rms_m <= min(pose.rms_m, feat.rms_m) * 1.1 + 1e-4
    assert all(p.source == "features" for p in reg_f.placements)
    assert sum(p.source == "refined" for p in reg_h.placements) >= 10


def test_features_fail_loudly_on_uniform(uniform):
    reg, e = _eval(uniform, "features")
    assert e.placed < 12
    for p in reg.placements:
        if not p.placed:
            assert p.reason and p.ground_from_image is None
    _, hyb = _eval(uniform, "hybrid")
    assert hyb.placed == 12  # hybrid falls back to the telemetry prior


def test_gated_hybrid_keeps_prior_when_stated_error_is_zero(textured):
    # with a claimed-perfect telemetry, any feature correction exceeds the gate -> the prior is kept
    cfg = RegistrationConfig(max_features=1000, check_telemetry=False)
    reg = register_frames(textured["frames"], "hybrid", config=cfg, sigma=TelemetrySigma(0, 0, 0), rng=0)
    pose = register_frames(textured["frames"], "pose")
    kept = [p for p in reg.placements if p.source == "telemetry"]
    assert kept and all("gate" in p.reason or "kept" in p.reason for p in kept)
    for a, b in zip(reg.placements, pose.placements):
        if a.source == "telemetry":
            assert np.allclose(a.ground_from_image, b.ground_from_image)
    # with the telemetry check on, the same claim is contradicted by the images: every frame whose
    # placement differs from the raw telemetry says so in its flags (never a silent change)
    reg = register_frames(textured["frames"], "hybrid", config=CONFIG, sigma=TelemetrySigma(0, 0, 0), rng=0)
    assert any(p.flags for p in reg.placements)
    for a, b in zip(reg.placements, pose.placements):
        if a.source == "telemetry" and not a.flags:
            assert np.allclose(a.ground_from_image, b.ground_from_image)
        if a.flags:
            assert any(f.split(":")[0] in ("yaw", "gps", "altitude") for f in a.flags)
            assert "telemetry corrected from the images" in a.flags


def test_refinement_jacobian_and_identity():
    # refining already consistent placements must not move them
    rng = np.random.default_rng(0)
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    cam = Camera(320, 240, K, np.zeros(5))
    img = np.zeros((240, 320, 3), np.uint8)
    poses = [world_from_nadir_camera([x, 0.0, 2.0], 0, 0, np.pi / 2) for x in (0.0, 0.5)]
    frames = [Frame(img, cam, p) for p in poses]
    G = {k: prior_ground_from_image(f) for k, f in enumerate(frames)}
    xy = rng.uniform([-0.3, -0.5], [0.8, 0.5], (40, 2))
    uv = [apply_homography(np.linalg.inv(G[k]), xy) for k in range(2)]
    from heteronav.mapping.register import PairMatch

    pair = PairMatch(0, 1, np.linalg.inv(G[0]) @ G[1], uv[0], uv[1], 40)
    out = refine_placements(frames, G, [pair], {0}, {0: 0.005, 1: 0.005})
    assert np.allclose(out[1] / out[1][2, 2], G[1] / G[1][2, 2], atol=1e-8)


def test_stitch_mosaic_matches_orthophoto_grid(textured):
    m = stitch(textured["frames"][:4], "pose", resolution_m=0.01)
    assert m.image.shape[:2] == m.grid.shape and m.coverage.mean() > 0.3
    assert m.grid.resolution_m == pytest.approx(0.01)
    assert len(m.to_json()["frames"]) == 4 and m.n_placed == 4


def test_bad_input(textured):
    with pytest.raises(InputError, match="method"):
        register_frames(textured["frames"], "magic")
    with pytest.raises(InputError, match="frames"):
        register_frames([], "pose")
    with pytest.raises(InputError, match="blend"):
        stitch(textured["frames"][:2], "pose", blend="smudge")
    with pytest.raises(InputError, match="detector"):
        RegistrationConfig(detector="surf")
    f = textured["frames"][0]
    with pytest.raises(InputError, match="image"):
        Frame(f.image[:10], f.camera, None)


def test_frame_without_telemetry_is_not_placed_by_pose(textured):
    f = textured["frames"][0]
    reg = register_frames([Frame(f.image, f.camera, None, "x")], "pose")
    assert not reg.placements[0].placed and reg.placements[0].reason == "no telemetry"


@pytest.mark.parametrize("blend,exposure", [("feather", False), ("multiband", True), ("none", False)])
def test_mosaic_from_true_poses_matches_the_orthophoto(textured, blend, exposure):
    # stitched with exact poses, the mosaic must look like the true top view where the ground is flat
    s = textured["scene"]
    frames = [Frame(f.image, f.camera, t, f.name) for f, t in zip(textured["frames"], textured["truth"])]
    m = stitch(frames, "pose", resolution_m=0.01, blend=blend, exposure=exposure)
    x, y = m.grid.xy_mesh()
    rc = s.grid.world_to_index(np.stack([x.ravel(), y.ravel()], 1))
    inside = s.grid.contains(rc)
    cov = m.coverage.ravel() & inside
    idx = rc[cov]
    flat = ~s.truth.terrain.hazard[idx[:, 0], idx[:, 1]] & (s.truth.labels[idx[:, 0], idx[:, 1]] == 0)
    ortho = s.truth.orthophoto[idx[flat, 0], idx[flat, 1]].astype(float)
    mos = m.image.reshape(-1, 3)[cov][flat].astype(float)
    # 1 cm mosaic cells vs the 1.7 mm orthophoto sampled at their centres: texture aliasing leaves some error
    assert cov.mean() > 0.5
    err = np.median(np.abs(mos - ortho))
    assert err < 10  # measured 6-7 grey levels
    # and a mosaic shifted by 5 cm is clearly worse (the check can fail)
    shifted = s.truth.orthophoto[np.clip(idx[flat, 0] + 30, 0, s.grid.rows - 1), idx[flat, 1]].astype(float)
    assert np.median(np.abs(mos - shifted)) > 2 * err  # measured 19


@pytest.mark.parametrize("text", ['{"width": 10}', "not json", b"\xff\xfe"])
def test_malformed_camera_json_is_a_one_line_error(tmp_path, text):
    """Both survey readers (stitch and terrain) report a broken camera.json by name."""
    from heteronav.mapping.stitch_stage import load_sim_survey
    from heteronav.mapping.terrain_stage import run_terrain

    from heteronav.io.atomic import write_image

    (tmp_path / "stereo").mkdir()
    (tmp_path / "stereo" / "rig.json").write_text('{"focal_px": 100, "pairs": []}')
    write_image(tmp_path / "images" / "a.png", np.zeros((8, 10, 3), np.uint8))
    (tmp_path / "telemetry.csv").write_text("image,t_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg\na.png,0,0,0,1,0,0,90\n")
    if isinstance(text, bytes):
        (tmp_path / "camera.json").write_bytes(text)
    else:
        (tmp_path / "camera.json").write_text(text)
    for call in (lambda: load_sim_survey(tmp_path), lambda: run_terrain(tmp_path, tmp_path / "out")):
        with pytest.raises(InputError, match=r"camera\.json"):
            call()
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("radius_px", [15.0, 400.0])
def test_dense_guided_matching_equals_the_kd_tree_path(textured, radius_px):
    """The all-pairs path (wide GNSS-sized priors) gives the k-d tree path's matches."""
    from heteronav.mapping.pair_match import detect_features, guided_matches as _guided_matches

    fr = textured["frames"]
    fi, fj = detect_features(fr[0].image, CONFIG), detect_features(fr[1].image, CONFIG)
    H = np.linalg.inv(prior_ground_from_image(fr[1])) @ prior_ground_from_image(fr[0])
    a = {tuple(m) for m in _guided_matches(fi, fj, H, radius_px, CONFIG, dense=False)}
    b = {tuple(m) for m in _guided_matches(fi, fj, H, radius_px, CONFIG, dense=True)}
    assert len(a) > 20
    assert len(a ^ b) <= 0.02 * len(a | b)


@pytest.mark.parametrize("field,value", [("feature_sigma_px", 0.0), ("scale_tolerance", 0.9), ("min_spread", 1.5),
                                         ("gate_sigmas", -1.0), ("search_floor_px", -2.0)])
def test_registration_config_rejects_values_that_would_break_matching(field, value):
    with pytest.raises(InputError, match=field):
        RegistrationConfig(**{field: value})


def test_broken_truth_scene_json_is_a_one_line_error(tmp_path):
    """stitch and terrain name a malformed truth/scene.json instead of raising a KeyError/JSON traceback."""
    from heteronav.mapping.stitch_stage import load_truth, read_scene_json

    (tmp_path / "truth").mkdir()
    for text in ("{not json", '{"config": {}}', '{"grid": {"shape": "x"}}'):
        (tmp_path / "truth" / "scene.json").write_text(text)
        with pytest.raises(InputError, match="truth/scene.json"):
            read_scene_json(tmp_path / "truth")
    with pytest.raises(InputError, match="truth/scene.json"):
        load_truth(tmp_path)


def test_hybrid_says_why_a_frame_without_telemetry_is_not_placed(textured):
    frames = list(textured["frames"][:4])
    f = frames[1]
    frames[1] = Frame(f.image, f.camera, None, f.name)
    reg = register_frames(frames, "hybrid", config=CONFIG, rng=0)
    p = reg.placements[1]
    assert not p.placed and "no telemetry" in p.reason and "features" in p.reason
    assert all(q.placed for k, q in enumerate(reg.placements) if k != 1)
