import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry import Camera, Pose, rotation_from_rpy, world_from_nadir_camera

DIST = np.array([-0.12, 0.03, 0.001, -0.0015, 0.002])


def _random_setup(seed):
    rng = np.random.default_rng(seed)
    pose = world_from_nadir_camera(rng.uniform(-1, 1, 3) + [0, 0, 5], *rng.uniform(-0.2, 0.2, 2), rng.uniform(-3, 3))
    pts = np.c_[rng.uniform(-2, 2, (50, 2)), rng.uniform(-0.5, 0.5, 50)]
    return pose, pts


@pytest.mark.parametrize("dist", [np.zeros(5), DIST])
def test_projection_matches_opencv(dist):
    cam = Camera.from_fov(960, 720, 60.0, dist)
    pose, pts = _random_setup(3)
    uv, depth = cam.project(pose, pts)
    cfw = pose.inverse()
    rvec, _ = cv2.Rodrigues(cfw.rotation)
    ref, _ = cv2.projectPoints(pts, rvec, cfw.translation, cam.K, cam.dist)
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-6)
    assert np.allclose(depth, cfw.apply(pts)[:, 2])


@given(st.integers(0, 10_000), st.booleans())
@settings(max_examples=40, deadline=None)
def test_unproject_round_trip(seed, distorted):
    cam = Camera.from_fov(640, 480, 70.0, DIST if distorted else None)
    pose, pts = _random_setup(seed)
    uv, depth = cam.project(pose, pts)
    back = cam.unproject(pose, uv, depth)
    assert np.allclose(back, pts, atol=1e-6)


def test_fov_and_principal_point():
    cam = Camera.from_fov(960, 720, 60.0)
    assert np.isclose(np.rad2deg(cam.hfov_rad), 60.0)
    assert cam.K[0, 2] == pytest.approx(479.5) and cam.K[1, 2] == pytest.approx(359.5)
    # the optical axis projects to the principal point
    uv, z = cam.project(Pose(np.eye(3), np.zeros(3), "world", "camera"), [[0.0, 0.0, 3.0]])
    assert np.allclose(uv, [[479.5, 359.5]]) and z[0] == 3.0


def test_points_behind_camera_are_nan():
    cam = Camera.from_fov(100, 100, 60.0)
    uv, z = cam.project(Pose(np.eye(3), np.zeros(3), "world", "camera"), [[0.0, 0.0, -1.0]])
    assert np.isnan(uv).all() and z[0] == -1.0


def test_calibration_constructor_and_dict_round_trip():
    K = np.array([[800.0, 0, 320], [0, 790.0, 240], [0, 0, 1]])
    cam = Camera.from_calibration(K, [0.1, -0.01], (640, 480))
    assert cam.dist.shape == (5,) and cam.dist[0] == 0.1
    again = Camera.from_dict(cam.to_dict())
    assert np.allclose(again.K, K) and again.width == 640


def test_resize_keeps_field_of_view():
    cam = Camera.from_fov(960, 720, 60.0)
    half = cam.with_size(480, 360)
    assert np.isclose(half.hfov_rad, cam.hfov_rad, atol=1e-3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(width=0, height=10, K=np.eye(3), dist=np.zeros(5)), "size"),
    (dict(width=10, height=10, K=-np.eye(3), dist=np.zeros(5)), "K: expected fx > 0"),
    (dict(width=10, height=10, K=np.eye(3), dist=np.zeros(6)), "dist: expected up to 5"),
])
def test_rejects_bad_parameters(kwargs, match):
    with pytest.raises(InputError, match=match):
        Camera(**kwargs)


def test_rejects_bad_points():
    cam = Camera.from_fov(100, 100, 60.0)
    with pytest.raises(InputError, match=r"points_world: expected shape \(N, 3\)"):
        cam.project(Pose(rotation_from_rpy(0, 0, 0), np.zeros(3), "world", "camera"), np.zeros((4, 2)))
