import cv2
import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry import Camera, Pose, world_from_nadir_camera
from heteronav.sim import SceneConfig, flat_scene
from heteronav.sim.render import render, render_stereo, skip_map

CAM = Camera.from_fov(320, 240, 60.0)


@pytest.fixture(scope="module")
def flat():
    return flat_scene(SceneConfig(name="flat", width_m=6.0, height_m=6.0, resolution_m=0.01), ground_z_m=0.2)


def _analytic_depth(camera, pose, ground_z):
    from heteronav.geometry import normalized_rays

    rays = normalized_rays(camera.K, camera.dist, camera.pixel_grid()) @ pose.rotation.T
    t = (ground_z - pose.translation[2]) / rays[:, 2]
    return t.reshape(camera.height, camera.width)


@pytest.mark.parametrize("altitude", [1.5, 2.0, 3.5])
def test_flat_plane_renders_constant_depth(flat, altitude):
    pose = world_from_nadir_camera([3.0, 3.0, altitude], 0.0, 0.0, np.pi / 2)
    r = render(flat, CAM, pose)
    assert np.isfinite(r.depth_m).all()
    assert np.allclose(r.depth_m, altitude - 0.2, atol=1e-4)


def test_tilted_view_of_plane_matches_ray_plane_intersection(flat):
    pose = world_from_nadir_camera([3.0, 3.0, 2.0], 0.15, -0.1, 0.7)
    r = render(flat, CAM, pose)
    assert np.allclose(r.depth_m, _analytic_depth(CAM, pose, 0.2), rtol=1e-4)


def test_flat_plane_disparity_is_fB_over_h(flat):
    st = render_stereo(flat, CAM, world_from_nadir_camera([3.0, 3.0, 2.2], 0, 0, np.pi / 2), 0.1)
    assert np.allclose(st.disparity_px, CAM.fx * 0.1 / 2.0, rtol=1e-4)


def test_distorted_render_puts_a_ground_dot_where_opencv_projects_it():
    cfg = SceneConfig(name="dot", width_m=4.0, height_m=4.0, resolution_m=0.005)
    albedo = np.full((800, 800, 3), 40, np.uint8)
    dot_xy = np.array([2.6, 1.7])
    albedo = cv2.circle(albedo, (int(dot_xy[0] / 0.005), int((4.0 - dot_xy[1]) / 0.005)), 4, (255, 255, 255), -1)
    scene = flat_scene(cfg, 0.0, albedo)
    cam = Camera.from_fov(480, 360, 70.0, [-0.2, 0.05, 0.0, 0.0, 0.0])
    pose = world_from_nadir_camera([2.0, 2.0, 2.5], 0.05, 0.03, np.pi / 2)
    img = render(scene, cam, pose).image[..., 0].astype(float)
    v, u = np.nonzero(img > 150)
    w = img[v, u]
    found = np.array([np.sum(u * w) / w.sum(), np.sum(v * w) / w.sum()])
    cfw = pose.inverse()
    ref, _ = cv2.projectPoints(np.array([[dot_xy[0], dot_xy[1], 0.0]]), cv2.Rodrigues(cfw.rotation)[0],
                               cfw.translation, cam.K, cam.dist)
    assert np.linalg.norm(found - ref.ravel()) < 0.5


def test_every_hit_is_the_first_surface_crossing(lab_scene):
    """Hits lie on the surface, and the ray from the camera to each hit stays above the surface."""
    from heteronav.sim.render import _bilinear_height

    s = lab_scene
    u = s.truth.ugv
    box = next(o for o in s.truth.obstacles if o.kind == "box")
    # oblique view from beside a box, so the box occludes the ground behind it
    pose = world_from_nadir_camera([box.x_m - 0.5, box.y_m, 1.2], 0.0, -0.45, 0.0)
    r = render(s, CAM, pose)
    ok = np.isfinite(r.depth_m)
    assert ok.mean() > 0.95
    uv = CAM.pixel_grid()[ok.ravel()]
    pts = CAM.unproject(pose, uv, r.depth_m[ok])
    g = s.grid
    heights = np.array([_bilinear_height(s.surface_m, g.origin_xy[0], g.origin_xy[1], g.resolution_m, x, y)
                        for x, y in pts[:, :2]])
    assert np.abs(pts[:, 2] - heights).max() < 2e-3
    rng = np.random.default_rng(0)
    idx = rng.choice(len(pts), 300, replace=False)
    c = pose.translation
    for i in idx:
        for f in np.linspace(0.05, 0.97, 40):
            p = c + f * (pts[i] - c)
            h = _bilinear_height(s.surface_m, g.origin_xy[0], g.origin_xy[1], g.resolution_m, p[0], p[1])
            assert p[2] >= h - 2e-3
    assert (r.depth_m[ok] < 1.6).any(), "the box top should be nearer than the ground"
    del u


def test_stereo_pair_warped_by_true_disparity_matches_left(lab_scene):
    s = lab_scene
    u = s.truth.ugv
    cam = Camera.from_fov(480, 360, 60.0)
    st = render_stereo(s, cam, world_from_nadir_camera([u.x_m, u.y_m - 0.3, 1.75], 0, 0, np.pi / 2), 0.06)
    left = cv2.cvtColor(st.left.image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    right = cv2.cvtColor(st.right.image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    d = st.disparity_px
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float32)
    warped = cv2.remap(right, uu - d, vv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
    valid = (warped >= 0) & np.isfinite(d)
    err = np.abs(warped - left)[valid]
    naive = np.abs(right - left)[valid]
    assert np.median(err) < 1.5
    assert np.mean(err) < 3.0
    assert np.mean(err) < 0.3 * np.mean(naive)


def test_sensor_noise_has_the_requested_sigma(flat):
    pose = world_from_nadir_camera([3.0, 3.0, 2.0], 0, 0, np.pi / 2)
    clean = render(flat, CAM, pose).image.astype(float)
    noisy = render(flat, CAM, pose, noise_sigma=4.0, rng=1).image.astype(float)
    diff = (noisy - clean)[(clean > 20) & (clean < 235)]
    assert abs(diff.std() - 4.0) < 0.2
    again = render(flat, CAM, pose, noise_sigma=4.0, rng=1).image
    assert np.array_equal(again, noisy.astype(np.uint8))


def test_camera_below_terrain_is_an_error(flat):
    with pytest.raises(InputError, match="below the terrain"):
        render(flat, CAM, world_from_nadir_camera([3.0, 3.0, 0.1], 0, 0, 0))


def test_pose_must_be_a_camera_pose(flat):
    with pytest.raises(InputError, match="world_from_camera"):
        render(flat, CAM, Pose(np.eye(3), np.array([3.0, 3.0, 2.0]), "world", "body"))


def test_skip_map_bounds_the_surface(lab_scene):
    sk = skip_map(lab_scene)
    assert np.all(sk >= lab_scene.surface_m)


def test_moving_ugv_is_drawn_where_it_is_and_its_marker_is_found_there(lab_scene):
    from heteronav.perception.markers import detect_marker
    from heteronav.sim import UGVState

    s, u = lab_scene, lab_scene.truth.ugv
    cam = Camera.from_fov(640, 480, 60.0)
    moved = UGVState(u.x_m - 0.3, u.y_m - 0.2, u.yaw_rad + 0.5, u.spec)
    pose = world_from_nadir_camera([moved.x_m + 0.1, moved.y_m, 1.2], 0.0, 0.0, 1.0)
    view = render(s, cam, pose, ugv=moved)
    det = detect_marker(view.image, u.spec.marker_id, camera=cam, marker_size_m=u.spec.marker_size_m)
    found = pose.apply(det.camera_from_marker.translation)
    assert np.linalg.norm(found[:2] - moved.xy) < 0.005
    # the roof's depth is the camera height above the roof
    rc = np.round(cam.project(pose, [[moved.x_m, moved.y_m, 0.0]])[0][0]).astype(int)
    z0 = s.truth.terrain.elevation[tuple(s.grid.world_to_index(moved.xy[None])[0])]
    assert view.depth_m[rc[1], rc[0]] == pytest.approx(1.2 - z0 - u.spec.height_m, abs=2e-3)
    # the UGV is no longer at its old place: the ground there has the ground's depth
    old = render(s, cam, world_from_nadir_camera([u.x_m, u.y_m, 1.2], 0.0, 0.0, 1.0), ugv=moved)
    assert np.nanmin(old.depth_m[200:280, 280:360]) > 1.2 - u.spec.height_m / 2


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_camera_position_is_an_error(flat, bad):
    with pytest.raises(InputError, match="world_from_camera: the camera position must be finite"):
        render(flat, CAM, world_from_nadir_camera([bad, 3.0, 2.0], 0, 0, 0))


def test_cached_rays_render_pixel_identical_to_uncached(flat):
    from heteronav.sim.render import _ray_cache, camera_rays, clear_ray_cache

    clear_ray_cache()
    cam = Camera.from_fov(200, 150, 65.0, [-0.15, 0.03, 0.001, -0.001, 0.0])  # distortion: undistortPoints path
    poses = [world_from_nadir_camera([2.0 + 0.3 * k, 3.0, 2.0], 0.04 * k, -0.03, 1.2 + 0.2 * k) for k in range(3)]
    for pose in poses:
        a = render(flat, cam, pose, cache_rays=True)
        b = render(flat, cam, pose, cache_rays=False)
        assert np.array_equal(a.image, b.image)
        assert np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    # one entry for that camera, reused (the same array object), never writable
    assert camera_rays(cam) is camera_rays(cam)
    assert not camera_rays(cam).flags.writeable
    # a different camera (other K) gets its own rays, not the cached ones
    other = Camera.from_fov(200, 150, 50.0)
    assert not np.allclose(camera_rays(other), camera_rays(cam))
    assert len(_ray_cache) == 2
