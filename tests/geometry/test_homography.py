import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.geometry import Camera, GridSpec, apply_homography, image_from_ground, image_from_map, world_from_nadir_camera


@given(st.integers(0, 10_000), st.floats(-0.5, 0.5))
@settings(max_examples=50, deadline=None)
def test_ground_homography_equals_projection(seed, ground_z):
    rng = np.random.default_rng(seed)
    cam = Camera.from_fov(800, 600, 65.0)
    pose = world_from_nadir_camera(rng.uniform(-3, 3, 3) + [0, 0, 8], *rng.uniform(-0.3, 0.3, 2), rng.uniform(-3, 3))
    xy = rng.uniform(-4, 4, (30, 2))
    pts = np.c_[xy, np.full(30, ground_z)]
    uv_ref, _ = cam.project(pose, pts)
    uv = apply_homography(image_from_ground(cam.K, pose, ground_z), xy)
    assert np.allclose(uv, uv_ref, atol=1e-6)


def test_map_homography_goes_through_the_grid():
    cam = Camera.from_fov(800, 600, 65.0)
    pose = world_from_nadir_camera([2.0, 1.0, 6.0], 0.05, -0.04, 1.2)
    grid = GridSpec((300, 400), 0.02, (0.01, 5.99))
    rc = np.array([[10.0, 20.0], [150.5, 200.25], [299.0, 0.0]])
    xy = grid.cell_to_world(rc)
    uv_ref, _ = cam.project(pose, np.c_[xy, np.zeros(3)])
    uv = apply_homography(image_from_map(cam.K, pose, grid), rc[:, ::-1])
    assert np.allclose(uv, uv_ref, atol=1e-6)
