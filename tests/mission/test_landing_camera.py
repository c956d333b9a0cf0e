"""Landing camera: window rendering is pixel-exact, the eq. 4.33 measurement matches the truth."""

import numpy as np
import pytest

from heteronav.geometry import Camera, project_points, world_from_nadir_camera
from heteronav.mission.landing.measurement import (
    LandingCameraConfig, crop_camera, detection_downscale, marker_measurement, marker_visible_height_m,
    predict_roi, scaled_camera,
)
from heteronav.errors import InputError
from heteronav.mission.landing.world import observe
from heteronav.sim.render import render, skip_map
from heteronav.sim.scene import UGVState

CFG = LandingCameraConfig(noise_sigma=0.0)


@pytest.fixture(scope="module")
def skip(lab_scene):
    return skip_map(lab_scene, ground_only=True)


def test_window_render_equals_the_full_frame_crop(lab_scene, skip):
    cam = CFG.camera()
    ugv = UGVState(1.0, 1.2, 0.7, lab_scene.truth.ugv.spec)
    pose = world_from_nadir_camera([1.03, 1.18, 1.0], 0.03, -0.02, 0.4)
    full = render(lab_scene, cam, pose, ugv=ugv, skip=skip).image
    u0, v0, w, h = 101, 57, 90, 70
    win = render(lab_scene, crop_camera(cam, u0, v0, w, h), pose, ugv=ugv, skip=skip).image
    assert np.array_equal(win, full[v0:v0 + h, u0:u0 + w])


def test_scaled_camera_maps_pixel_centres():
    cam = Camera.from_fov(320, 240, 70)
    s = scaled_camera(cam, 4)
    pose = world_from_nadir_camera([0, 0, 1], 0, 0, 0).inverse()
    pts = np.array([[0.1, -0.2, 0.0], [-0.3, 0.05, 0.0]])
    uv_full, _ = project_points(cam.K, cam.dist, pose, pts)
    uv_small, _ = project_points(s.K, s.dist, pose, pts)
    assert np.allclose(uv_small, (uv_full - 1.5) / 4)


@pytest.mark.parametrize("height_m", [0.45, 0.9, 1.3])
def test_measurement_matches_the_true_marker(lab_scene, skip, height_m):
    """Over a sweep of UGV headings, most frames detect (the landing copes with the rest: the
    detector misses some large or rotated markers), and every detection is accurate."""
    spec = lab_scene.truth.ugv.spec
    cam = CFG.camera()
    ground = lab_scene.truth.terrain.elevation
    rc = lab_scene.grid.world_to_index(np.array([[1.2, 0.9]]))[0]
    roof = float(ground[rc[0], rc[1]]) + spec.height_m
    yaws = np.linspace(-np.pi, np.pi, 9)[:-1]
    found = 0
    for yaw in yaws:
        ugv = UGVState(1.2, 0.9, yaw, spec)
        pose = world_from_nadir_camera([1.23, 0.87, roof + height_m], 0.04, -0.03, 0.5)
        roi = predict_roi(cam, pose, [1.2, 0.9, roof], 0.01, spec, CFG)
        obs, pixels = observe(lab_scene, cam, pose, ugv, skip, CFG, roi, np.random.default_rng(0),
                              detection_downscale(cam, spec, height_m))
        assert pixels < cam.width * cam.height  # the window, not the full frame
        if obs is None:
            continue
        found += 1
        z, R = marker_measurement(obs, cam, pose)
        assert np.hypot(z[0] - 1.2, z[1] - 0.9) < 0.008
        assert abs(z[2] - roof) < 0.03
        assert abs(np.angle(np.exp(1j * (z[3] - yaw)))) < np.radians(3.0)
        assert R.shape == (4, 4) and np.all(np.linalg.eigvalsh(R) > 0)
    assert found >= 6


def test_visible_height_is_where_the_decal_fills_the_short_side():
    cam = Camera.from_fov(320, 240, 70)

    class Spec:
        marker_size_m = 0.16
    h = marker_visible_height_m(cam, Spec)
    half_short = h * (cam.height / 2) / cam.fy
    assert half_short == pytest.approx(0.16 * 8 / 6 / 2)


def test_config_errors_name_the_field():
    with pytest.raises(InputError, match="dropout_prob"):
        LandingCameraConfig(dropout_prob=1.0)
    with pytest.raises(InputError, match="latency_s"):
        LandingCameraConfig(latency_s=-0.01)


def test_latency_may_exceed_the_frame_period():
    # 30 ms latency at 60 frames/s: two detections are in flight at once (landing.py's FIFO).
    assert LandingCameraConfig(frame_rate_hz=60.0).latency_s == pytest.approx(0.03)
    assert LandingCameraConfig(frame_rate_hz=15.0, latency_s=0.2).latency_s == pytest.approx(0.2)
