"""Ray-casting renderer of a height-field scene: an RGB image and exact per-pixel depth.

Each pixel's ray (through OpenCV's distortion model when the camera has one) is marched over the
height field and the first crossing is refined by false position, so occlusion is exact to the
bilinear surface. A max-filtered copy of the surface lets the march take long, safe steps above the
terrain. Depth is the camera-frame z of the hit [m]; pixels that see no terrain get NaN depth and a
black colour. Lighting is ambient only (no shading): relief is invisible in one image by design.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy import ndimage

from heteronav.checks import positive
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera, normalized_rays
from heteronav.geometry.pose import Pose
from heteronav.sim.scene import Scene

#: Cells of the max filter used for safe long steps over the terrain.
SKIP_WINDOW_CELLS = 33
#: False-position refinement iterations after a crossing is bracketed.
REFINE_ITERS = 12
#: Colour outside the scene's extent (the renderer treats it as flat ground at the edge height).
OUTSIDE_RGB = (30, 30, 30)


@dataclass(frozen=True)
class Rendered:
    """One rendered view.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray
        RGB.
    depth_m : (H, W) float32 ndarray
        Camera-frame z of the visible surface [m]; NaN where no terrain is seen.
    camera : Camera
    world_from_camera : Pose
    """

    image: np.ndarray
    depth_m: np.ndarray
    camera: Camera
    world_from_camera: Pose


@nb.njit(cache=True, inline="always")
def _bilinear_height(h, x0, y0, res, x, y):
    rows, cols = h.shape
    r = (y0 - y) / res
    c = (x - x0) / res
    if r < 0.0:
        r = 0.0
    elif r > rows - 1.0:
        r = rows - 1.0
    if c < 0.0:
        c = 0.0
    elif c > cols - 1.0:
        c = cols - 1.0
    r0 = min(int(r), rows - 2) if rows > 1 else 0
    c0 = min(int(c), cols - 2) if cols > 1 else 0
    fr = r - r0
    fc = c - c0
    a = h[r0, c0] * (1.0 - fc) + h[r0, c0 + 1] * fc
    b = h[r0 + 1, c0] * (1.0 - fc) + h[r0 + 1, c0 + 1] * fc
    return a * (1.0 - fr) + b * fr


@nb.njit(cache=True, inline="always")
def _nearest(h, x0, y0, res, x, y):
    rows, cols = h.shape
    r = int(np.floor((y0 - y) / res + 0.5))
    c = int(np.floor((x - x0) / res + 0.5))
    r = min(max(r, 0), rows - 1)
    c = min(max(c, 0), cols - 1)
    return h[r, c]


@nb.njit(cache=True, parallel=True)
def _raycast(surface, hmax, sx0, sy0, sres, skip_m, zmin, zmax, albedo, ax0, ay0, ares, extent,
             decal, dp, cam_c, rays, out_rgb, out_depth):
    H, W = out_depth.shape
    ah, aw = albedo.shape[0], albedo.shape[1]
    for i in nb.prange(H):
        for j in range(W):
            dx = rays[i, j, 0]
            dy = rays[i, j, 1]
            dz = rays[i, j, 2]
            out_depth[i, j] = np.nan
            out_rgb[i, j, 0] = 0
            out_rgb[i, j, 1] = 0
            out_rgb[i, j, 2] = 0
            if dz >= -1e-9:
                continue
            t = 0.0
            if cam_c[2] > zmax:
                t = (cam_c[2] - zmax) / (-dz)
            t_end = (cam_c[2] - zmin) / (-dz) + 1e-6
            s = np.sqrt(dx * dx + dy * dy)
            fine = t_end - t
            if s > 1e-12:
                fine = min(fine, 0.5 * sres / s)
            fine = max(fine, 1e-9)
            x = cam_c[0] + t * dx
            y = cam_c[1] + t * dy
            z = cam_c[2] + t * dz
            f_prev = z - _bilinear_height(surface, sx0, sy0, sres, x, y)
            t_prev = t
            hit = False
            if f_prev <= 0.0:
                hit = True  # camera inside the terrain: depth at the start of the ray
            while not hit and t < t_end:
                zm = _nearest(hmax, sx0, sy0, sres, x, y)
                step = fine
                if z > zm:
                    big = (z - zm) / (-dz)
                    if s > 1e-12:
                        big = min(big, skip_m / s)
                    step = max(step, big)
                t = min(t + step, t_end)
                x = cam_c[0] + t * dx
                y = cam_c[1] + t * dy
                z = cam_c[2] + t * dz
                f = z - _bilinear_height(surface, sx0, sy0, sres, x, y)
                if f <= 0.0:
                    # bracketed in [t_prev, t]: refine by false position
                    a, fa, b, fb = t_prev, f_prev, t, f
                    for _ in range(12):
                        m = a + (b - a) * fa / (fa - fb) if fa != fb else 0.5 * (a + b)
                        xm = cam_c[0] + m * dx
                        ym = cam_c[1] + m * dy
                        fm = cam_c[2] + m * dz - _bilinear_height(surface, sx0, sy0, sres, xm, ym)
                        if abs(fm) < 1e-9:
                            a = m
                            b = m
                            break
                        if fm > 0.0:
                            a, fa = m, fm
                        else:
                            b, fb = m, fm
                    t = a + (b - a) * fa / (fa - fb) if fa != fb else 0.5 * (a + b)
                    hit = True
                    break
                t_prev = t
                f_prev = f
            if not hit:
                continue
            x = cam_c[0] + t * dx
            y = cam_c[1] + t * dy
            z = cam_c[2] + t * dz
            out_depth[i, j] = t  # rays have camera-frame z component 1
            if x < extent[0] or x > extent[1] or y < extent[2] or y > extent[3]:
                out_rgb[i, j, 0] = 30
                out_rgb[i, j, 1] = 30
                out_rgb[i, j, 2] = 30
                continue
            # marker decal on the UGV roof, drawn exactly (nearest cell)
            if z > dp[5] - 2e-3:
                ddx = x - dp[0]
                ddy = y - dp[1]
                fwd = ddx * dp[2] + ddy * dp[3]
                left = -ddx * dp[3] + ddy * dp[2]
                n = dp[6]
                cc = int(np.floor(-left / dp[4] + n / 2.0))
                rr = int(np.floor(-fwd / dp[4] + n / 2.0))
                if rr >= 0 and rr < n and cc >= 0 and cc < n:
                    v = decal[rr, cc]
                    out_rgb[i, j, 0] = v
                    out_rgb[i, j, 1] = v
                    out_rgb[i, j, 2] = v
                    continue
            r = (ay0 - y) / ares
            c = (x - ax0) / ares
            r = min(max(r, 0.0), ah - 1.0)
            c = min(max(c, 0.0), aw - 1.0)
            r0 = min(int(r), ah - 2)
            c0 = min(int(c), aw - 2)
            fr = r - r0
            fc = c - c0
            for k in range(3):
                top = albedo[r0, c0, k] * (1.0 - fc) + albedo[r0, c0 + 1, k] * fc
                bot = albedo[r0 + 1, c0, k] * (1.0 - fc) + albedo[r0 + 1, c0 + 1, k] * fc
                val = top * (1.0 - fr) + bot * fr
                out_rgb[i, j, k] = np.uint8(min(max(val + 0.5, 0.0), 255.0))


def skip_map(scene: Scene) -> np.ndarray:
    """Max-filtered surface used by the renderer for safe long steps. Compute once per scene."""
    return ndimage.maximum_filter(scene.surface_m, size=SKIP_WINDOW_CELLS, mode="nearest")


def world_rays(camera: Camera, world_from_camera: Pose) -> np.ndarray:
    """(H, W, 3) ray directions in the world frame, scaled so that their camera-frame z is 1."""
    rays_cam = normalized_rays(camera.K, camera.dist, camera.pixel_grid())
    return (rays_cam @ world_from_camera.rotation.T).reshape(camera.height, camera.width, 3)


def render(scene: Scene, camera: Camera, world_from_camera: Pose, *, noise_sigma: float = 0.0,
           rng: np.random.Generator | int | None = None, skip: np.ndarray | None = None) -> Rendered:
    """Render the scene from a camera pose.

    Parameters
    ----------
    scene : Scene
    camera : Camera
        Intrinsics and distortion; image size is the camera's.
    world_from_camera : Pose
        Camera pose in the world frame (ENU) with OpenCV camera axes.
    noise_sigma : float
        Standard deviation of additive Gaussian sensor noise [grey levels]; 0 for none.
    rng : numpy.random.Generator or int, optional
        Source of the sensor noise.
    skip : (H, W) ndarray, optional
        A precomputed :func:`skip_map` (saves its cost when rendering many views of one scene).

    Returns
    -------
    Rendered

    Raises
    ------
    InputError
        If the camera is below the terrain directly beneath it.
    """
    if world_from_camera.from_frame != "camera":
        raise InputError(f"world_from_camera: expected a pose of frame 'camera', got {world_from_camera.name}")
    g, ag = scene.grid, scene.albedo_grid
    c = world_from_camera.translation
    ground_below = _surface_at(scene, c[0], c[1])
    if c[2] <= ground_below:
        raise InputError(f"pose: camera height z = {c[2]:.3f} m is at or below the terrain ({ground_below:.3f} m) under it")
    if skip is None:
        skip = skip_map(scene)
    rays = world_rays(camera, world_from_camera)
    out_rgb = np.empty((camera.height, camera.width, 3), np.uint8)
    out_depth = np.empty((camera.height, camera.width), np.float32)
    x_min, x_max, y_min, y_max = g.extent_xy
    extent = np.array([x_min, x_max, y_min, y_max])
    zmin, zmax = float(scene.surface_m.min()), float(scene.surface_m.max())
    _raycast(scene.surface_m, skip, g.origin_xy[0], g.origin_xy[1], g.resolution_m,
             0.5 * (SKIP_WINDOW_CELLS - 1) * g.resolution_m, zmin, zmax + 1e-6,
             scene.albedo, ag.origin_xy[0], ag.origin_xy[1], ag.resolution_m, extent,
             scene.decal, scene.decal_params(), np.asarray(c, np.float64), rays, out_rgb, out_depth)
    if noise_sigma:
        positive("noise_sigma", noise_sigma)
        gen = np.random.default_rng(rng)
        noisy = out_rgb.astype(np.float32) + gen.normal(0.0, noise_sigma, out_rgb.shape).astype(np.float32)
        out_rgb = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
    return Rendered(out_rgb, out_depth, camera, world_from_camera)


def _surface_at(scene: Scene, x: float, y: float) -> float:
    rc = scene.grid.world_to_cell(np.array([[x, y]]))[0]
    r = int(np.clip(np.round(rc[0]), 0, scene.grid.rows - 1))
    c = int(np.clip(np.round(rc[1]), 0, scene.grid.cols - 1))
    return float(scene.surface_m[r, c])


@dataclass(frozen=True)
class StereoRendered:
    """A rectified stereo pair and the exact left disparity.

    Attributes
    ----------
    left, right : Rendered
    disparity_px : (H, W) float32 ndarray
        ``f B / Z`` of the left view; NaN where the left view sees no terrain. Left pixel (u, v)
        matches right pixel (u - d, v).
    focal_px : float
    baseline_m : float
    """

    left: Rendered
    right: Rendered
    disparity_px: np.ndarray
    focal_px: float
    baseline_m: float


def right_camera_pose(world_from_left: Pose, baseline_m: float) -> Pose:
    """The right camera of a rectified rig: the left pose moved ``baseline_m`` along its own +x."""
    t = world_from_left.translation + baseline_m * world_from_left.rotation[:, 0]
    return Pose(world_from_left.rotation, t, "world", "camera")


def render_stereo(scene: Scene, camera: Camera, world_from_left: Pose, baseline_m: float, *,
                  noise_sigma: float = 0.0, rng=None, skip: np.ndarray | None = None) -> StereoRendered:
    """Render a rectified pair (no lens distortion) and the exact left disparity ``f B / Z``."""
    positive("baseline_m", baseline_m)
    if np.any(camera.dist):
        raise InputError("camera: stereo pairs are rendered rectified; pass a camera without distortion")
    if skip is None:
        skip = skip_map(scene)
    gen = np.random.default_rng(rng)
    left = render(scene, camera, world_from_left, noise_sigma=noise_sigma, rng=gen, skip=skip)
    right = render(scene, camera, right_camera_pose(world_from_left, baseline_m), noise_sigma=noise_sigma,
                   rng=gen, skip=skip)
    disp = (camera.fx * baseline_m / left.depth_m).astype(np.float32)
    return StereoRendered(left, right, disp, camera.fx, float(baseline_m))
