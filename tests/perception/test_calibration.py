import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.rotations import rotation_from_rpy
from heteronav.perception.calibration import (calibrate_dlt, decompose_projection, dlt_matrix, dlt_projection,
                                              read_points_csv)

# thesis fig. 3.16: the six checkerboard corners (world units: mm)
THESIS_POINTS = np.array([[25, 25, 0], [25, 200, 0], [25, 200, -175], [250, 25, 0], [250, 200, 0],
                          [250, 200, -175]], float)


def _camera(rng=None, skew=0.0):
    K = np.array([[820.0, skew, 330.0], [0, 790.0, 250.0], [0, 0, 1]])
    R = rotation_from_rpy(0.2, -0.3, 0.5)
    t = np.array([-100.0, 50.0, 900.0])
    return K, R, t


def _project(K, R, t, X):
    p = (X @ R.T + t) @ K.T
    return p[:, :2] / p[:, 2:3]


def test_thesis_six_points_recover_the_camera():
    K, R, t = _camera()
    uv = _project(K, R, t, THESIS_POINTS)
    res = calibrate_dlt(THESIS_POINTS, uv)
    assert res.rms_px < 1e-6
    assert np.allclose(res.K, K, rtol=1e-6, atol=1e-4)
    assert np.allclose(res.R, R, atol=1e-8) and np.allclose(res.t, t, rtol=1e-6)
    assert np.linalg.det(res.R) == pytest.approx(1.0)


def test_q_matrix_rows_match_the_thesis():
    Q = dlt_matrix([[1, 2, 3]], [[10, 20]])
    assert Q[0].tolist() == [1, 2, 3, 1, 0, 0, 0, 0, -10, -20, -30, -10]
    assert Q[1].tolist() == [0, 0, 0, 0, 1, 2, 3, 1, -20, -40, -60, -20]


def test_noisy_points_match_opencv_calibration():
    import cv2

    rng = np.random.default_rng(0)
    K, R, t = _camera()
    X = rng.uniform([-300, -300, -300], [300, 300, 300], (60, 3))
    uv = _project(K, R, t, X) + rng.normal(0, 0.5, (60, 2))
    res = calibrate_dlt(X, uv)
    assert res.rms_px < 0.8  # the noise is 0.5 px per axis (0.71 px per point)
    assert abs(res.K[0, 0] - 820) / 820 < 0.01 and abs(res.K[1, 1] - 790) / 790 < 0.01
    ang = np.rad2deg(np.arccos(np.clip((np.trace(res.R.T @ R) - 1) / 2, -1, 1)))
    assert ang < 0.5
    # an independent check: OpenCV's decomposition of the same M
    Kc, Rc, tc = cv2.decomposeProjectionMatrix(res.M)[:3]
    assert np.allclose(Kc / Kc[2, 2], res.K, rtol=1e-6, atol=1e-6)
    assert np.allclose(Rc, res.R, atol=1e-8)
    assert np.allclose((tc[:3] / tc[3]).ravel(), res.camera_centre, rtol=1e-6, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-np.pi, np.pi), st.floats(400, 2000),
       st.floats(0.8, 1.25), st.floats(-5, 5))
def test_dlt_recovers_k_r_t(roll, pitch, yaw, f, aspect, skew):
    rng = np.random.default_rng(1)
    K = np.array([[f, skew, 320.0], [0, f * aspect, 240.0], [0, 0, 1]])
    R = rotation_from_rpy(roll, pitch, yaw)
    t = np.array([0.1, -0.2, 4.0])
    X = rng.uniform(-1, 1, (20, 3))
    uv = _project(K, R, t, X)
    M = dlt_projection(X, uv)
    K2, R2, t2 = decompose_projection(M)
    assert K2[0, 0] > 0 and K2[1, 1] > 0 and np.linalg.det(R2) == pytest.approx(1.0)
    assert np.allclose(K2, K, rtol=1e-5, atol=1e-3)
    assert np.allclose(R2, R, atol=1e-6) and np.allclose(t2, t, atol=1e-5)


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="at least 6"):
        dlt_projection(THESIS_POINTS[:5], np.zeros((5, 2)))
    with pytest.raises(InputError, match="coplanar"):
        dlt_projection(np.c_[np.random.default_rng(0).uniform(size=(8, 2)), np.zeros(8)], np.zeros((8, 2)))
    with pytest.raises(InputError, match="uv"):
        dlt_projection(THESIS_POINTS, np.zeros((5, 2)))
    p = tmp_path / "pts.csv"
    p.write_text("X,Y,Z,u,v\n1,2,3,4,nan\n")
    with pytest.raises(InputError, match="line 2, column v"):
        read_points_csv(p)
    p.write_text("X,Y,u,v\n")
    with pytest.raises(InputError, match="lacks column"):
        read_points_csv(p)


def _board_views(n_views=10, seed=0):
    from heteronav.geometry.camera import Camera
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.sim import flat_scene
    from heteronav.sim.config import SceneConfig
    from heteronav.sim.render import render

    res, sq, nx, ny = 0.002, 0.08, 8, 6
    cfg = SceneConfig(name="board", width_m=1.2, height_m=1.0, resolution_m=res)
    rows, cols = cfg.grid_shape
    img = np.full((rows, cols, 3), 255, np.uint8)
    x0, y0 = (cols - nx * sq / res) / 2, (rows - ny * sq / res) / 2
    r, c = np.mgrid[0:rows, 0:cols]
    i = np.floor((c - x0) / (sq / res)).astype(int)
    j = np.floor((r - y0) / (sq / res)).astype(int)
    img[(i >= 0) & (i < nx) & (j >= 0) & (j < ny) & ((i + j) % 2 == 0)] = 0
    scene = flat_scene(cfg, 0.0, albedo=img)
    cam = Camera.from_fov(640, 480, 60.0)
    rng = np.random.default_rng(seed)
    views = []
    for _ in range(n_views):
        roll, pitch = rng.uniform(-0.35, 0.35, 2)
        xyz = [0.6 + rng.uniform(-0.1, 0.1), 0.5 + rng.uniform(-0.1, 0.1), rng.uniform(0.8, 1.1)]
        views.append(render(scene, cam, world_from_nadir_camera(xyz, roll, pitch, np.pi / 2 + rng.uniform(-0.5, 0.5))).image)
    return views, cam, (nx - 1, ny - 1), sq


def test_checkerboard_recovers_the_renderer_camera():
    from heteronav.perception.calibration import calibrate_checkerboard

    views, cam, pattern, sq = _board_views()
    r = calibrate_checkerboard(views, pattern, sq, fix_distortion=True)
    assert len(r.used) >= 4 and r.rms_px < 0.2
    assert r.K[0, 0] == pytest.approx(cam.fx, rel=5e-3) and r.K[1, 1] == pytest.approx(cam.fy, rel=5e-3)
    assert r.K[0, 2] == pytest.approx(cam.K[0, 2], abs=2.0) and r.K[1, 2] == pytest.approx(cam.K[1, 2], abs=2.0)
    with pytest.raises(InputError, match="at least 3"):
        calibrate_checkerboard([np.zeros((480, 640, 3), np.uint8)] * 3, pattern, sq)
