"""Rectification of two shots of one camera (with lens distortion) against a rendered ground truth."""

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import Pose, world_from_nadir_camera
from heteronav.perception.rectify import order_pair, rectify_pair
from heteronav.sim.render import render

CAM = Camera.from_fov(320, 240, 70.0, np.array([-0.10, 0.05, 0.0, 0.0, 0.0]))


def _poses(offset_xy, rpy2=(0.01, -0.012, np.pi / 2 + 0.02)):
    a = world_from_nadir_camera(np.array([1.2, 1.2, 1.75]), 0.005, 0.008, np.pi / 2)
    b = world_from_nadir_camera(np.array([1.2 + offset_xy[0], 1.2 + offset_xy[1], 1.76]), *rpy2)
    return a, b


@pytest.mark.parametrize("offset", [(0.35, 0.0), (-0.35, 0.0), (0.0, 0.3), (0.0, -0.3)])
def test_true_points_land_on_the_same_row_at_the_predicted_disparity(lab_scene, offset):
    """Pixels of view 1 with their rendered depth, moved to 3-D and projected through both
    rectified cameras: same row (column if vertical) to 0.01 px, disparity f B / Z."""
    a, b = _poses(offset)
    rect = rectify_pair(CAM, CAM, b.inverse() @ a)
    view = render(lab_scene, CAM, a)
    rng = np.random.default_rng(0)
    uv = np.c_[rng.uniform(40, 280, 200), rng.uniform(40, 200, 200)]
    depth = view.depth_m[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
    X = CAM.unproject(a, uv, depth)
    ref, other = (a, b) if rect.reference == 0 else (b, a)

    def proj(pose, R):
        p = pose.inverse().apply(X) @ R.T
        return rect.focal_px * p[:, :2] / p[:, 2:] + [rect.cx, rect.cy], p[:, 2]

    p1, z1 = proj(ref, rect.R1)
    p2, _ = proj(other, rect.R2)
    along, across = (1, 0) if rect.vertical else (0, 1)
    assert rect.vertical == (offset[0] == 0)
    np.testing.assert_allclose(p1[:, across], p2[:, across], atol=0.01)
    np.testing.assert_allclose(p1[:, along] - p2[:, along], rect.focal_px * rect.baseline_m / z1, rtol=1e-6)
    # points_from_disparity inverts it: a disparity d at a rectified pixel gives the point that both
    # rectified cameras see at (u, v) and (u - d, v) (rows and columns swapped when vertical)
    d = np.full((CAM.height, CAM.width), np.nan)
    d[100, 150], d[60, 200] = 90.0, 120.0
    pts, disp = rect.points_from_disparity(d)
    X = ref.apply(pts)
    q1, _ = proj(ref, rect.R1)
    q2, _ = proj(other, rect.R2)
    np.testing.assert_allclose(np.sort(disp), [90.0, 120.0])
    np.testing.assert_allclose(q1[np.argsort(disp)], [[150, 100], [200, 60]], atol=1e-6)
    np.testing.assert_allclose(q1[:, along] - q2[:, along], disp, atol=1e-6)
    np.testing.assert_allclose(q1[:, across], q2[:, across], atol=1e-6)


def test_maps_undistort_with_the_lens_model(lab_scene):
    """The remap table sends a rectified reference pixel to where the distorted camera sees that ray."""
    a, b = _poses((0.35, 0.0))
    rect = rectify_pair(CAM, CAM, b.inverse() @ a)
    x1, y1, _, _ = rect.maps
    v, u = 120, 160
    ray_rect = np.array([(u - rect.cx) / rect.focal_px, (v - rect.cy) / rect.focal_px, 1.0])
    ray_cam = rect.R1.T @ ray_rect
    uv, _ = CAM.project(Pose(np.eye(3), np.zeros(3), "world", "camera"), (ray_cam * 2.0)[None])
    assert np.hypot(x1[v, u] - uv[0, 0], y1[v, u] - uv[0, 1]) < 0.05


def test_ordering_puts_the_second_camera_toward_plus_x_or_plus_y():
    for c, swap, vert in [((0.3, 0.01, 0), False, False), ((-0.3, 0.0, 0), True, False),
                          ((0.0, 0.3, 0), False, True), ((0.02, -0.3, 0), True, True)]:
        pose = Pose(np.eye(3), -np.array(c, float), "camera2", "camera1")  # centre of camera 2 at c
        assert order_pair(pose) == (swap, vert)


def test_zero_baseline_and_size_mismatch_are_named():
    with pytest.raises(InputError, match="^baseline_m"):
        rectify_pair(CAM, CAM, Pose(np.eye(3), np.zeros(3), "camera2", "camera1"))
    with pytest.raises(InputError, match="^camera2"):
        rectify_pair(CAM, CAM.with_size(160, 120), Pose(np.eye(3), np.array([-0.3, 0, 0]), "camera2", "camera1"))
