"""Ray-casting renderer of a height-field scene: an RGB image and exact per-pixel depth.

Each pixel's ray (through OpenCV's distortion model when the camera has one) is marched over the
height field and the first crossing is refined by false position, so occlusion is exact to the
bilinear surface. A max-filtered copy of the surface lets the march take long, safe steps above the
terrain. Depth is the camera-frame z of the hit [m]; pixels that see no terrain get NaN depth and a
black colour. Lighting is ambient only (no shading): relief is invisible in one image by design.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy import ndimage

from heteronav.checks import positive
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera, normalized_rays
from heteronav.geometry.pose import Pose
from heteronav.sim.scene import Scene, UGVState
from heteronav.sim.texture import UGV_ROOF_RGB

#: Cells of the max filter used for safe long steps over the terrain.
SKIP_WINDOW_CELLS = 33
#: False-position refinement iterations after a crossing is bracketed.
REFINE_ITERS = 40
#: ... or until the ray is this close to the surface, vertically [m].
REFINE_TOL_M = 1e-7
#: Colour outside the scene's extent (the renderer treats it as flat ground at the edge height).
OUTSIDE_RGB = (30, 30, 30)
#: Cameras whose rays :func:`camera_rays` keeps (least recently used dropped first).
RAY_CACHE_SIZE = 4

_ray_cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
_ray_lock = threading.Lock()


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


@nb.njit(cache=True, inline="always")
def _box_hit(bp, cx, cy, cz, dx, dy, dz):
    """Entry distance of a ray into the oriented UGV box (inf if none) and whether it enters the top."""
    if bp[0] == 0.0:
        return np.inf, False
    c, s = bp[3], bp[4]
    ox, oy = cx - bp[1], cy - bp[2]
    lx, ly = ox * c + oy * s, -ox * s + oy * c
    ldx, ldy = dx * c + dy * s, -dx * s + dy * c
    t0, t1 = -np.inf, np.inf
    top = False
    for k in range(3):
        if k == 0:
            o, d, lo, hi = lx, ldx, -bp[5], bp[5]
        elif k == 1:
            o, d, lo, hi = ly, ldy, -bp[6], bp[6]
        else:
            o, d, lo, hi = cz, dz, bp[7], bp[8]
        if abs(d) < 1e-15:
            if o < lo or o > hi:
                return np.inf, False
            continue
        ta, tb = (lo - o) / d, (hi - o) / d
        if ta > tb:
            ta, tb = tb, ta
        if ta > t0:
            t0 = ta
            top = k == 2
        t1 = min(t1, tb)
    if t0 > t1 or t1 <= 0.0 or t0 <= 0.0:
        return np.inf, False
    return t0, top


@nb.njit(cache=True, inline="always")
def _decal_value(decal, dp, x, y):
    """Marker grey level at world (x, y), or -1 outside the marker square."""
    ddx = x - dp[0]
    ddy = y - dp[1]
    fwd = ddx * dp[2] + ddy * dp[3]
    left = -ddx * dp[3] + ddy * dp[2]
    n = dp[6]
    cc = int(np.floor(-left / dp[4] + n / 2.0))
    rr = int(np.floor(-fwd / dp[4] + n / 2.0))
    if rr >= 0 and rr < n and cc >= 0 and cc < n:
        return int(decal[rr, cc])
    return -1


@nb.njit(cache=True, parallel=True)
def _raycast(surface, hmax, sx0, sy0, sres, skip_m, zmin, zmax, albedo, ax0, ay0, ares, extent,
             decal, dp, bp, box_rgb, cam_c, rot, rays, out_rgb, out_depth):
    H, W = out_depth.shape
    ah, aw = albedo.shape[0], albedo.shape[1]
    for i in nb.prange(H):
        for j in range(W):
            # the pixel's camera-frame ray (x/z, y/z, 1) turned into the world: rot @ ray
            q = i * W + j
            rx, ry, rz = rays[q, 0], rays[q, 1], rays[q, 2]
            dx = rot[0, 0] * rx + rot[0, 1] * ry + rot[0, 2] * rz
            dy = rot[1, 0] * rx + rot[1, 1] * ry + rot[1, 2] * rz
            dz = rot[2, 0] * rx + rot[2, 1] * ry + rot[2, 2] * rz
            out_depth[i, j] = np.nan
            out_rgb[i, j, 0] = 0
            out_rgb[i, j, 1] = 0
            out_rgb[i, j, 2] = 0
            if dz >= -1e-9:
                continue
            t_box, box_top = _box_hit(bp, cam_c[0], cam_c[1], cam_c[2], dx, dy, dz)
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
                    # bracketed in [t_prev, t]: refine by false position (Illinois variant,
                    # which cannot stall on the steep faces of boxes and walls)
                    a, fa, b, fb = t_prev, f_prev, t, f
                    side = 0
                    for _ in range(REFINE_ITERS):
                        if b - a < 1e-9:
                            break
                        m = (a * fb - b * fa) / (fb - fa) if fa != fb else 0.5 * (a + b)
                        xm = cam_c[0] + m * dx
                        ym = cam_c[1] + m * dy
                        fm = cam_c[2] + m * dz - _bilinear_height(surface, sx0, sy0, sres, xm, ym)
                        if abs(fm) < REFINE_TOL_M:
                            a = m
                            b = m
                            break
                        if fm > 0.0:
                            a, fa = m, fm
                            if side == 1:
                                fb *= 0.5
                            side = 1
                        elif fm < 0.0:
                            b, fb = m, fm
                            if side == -1:
                                fa *= 0.5
                            side = -1
                        else:
                            a = m
                            b = m
                            break
                    t = (a * fb - b * fa) / (fb - fa) if fa != fb else 0.5 * (a + b)
                    hit = True
                    break
                t_prev = t
                f_prev = f
            if not hit:
                t = np.inf
            if t_box < t:
                out_depth[i, j] = t_box
                v = -1
                if box_top:
                    v = _decal_value(decal, bp[9:16], cam_c[0] + t_box * dx, cam_c[1] + t_box * dy)
                if v >= 0:
                    out_rgb[i, j, 0] = v
                    out_rgb[i, j, 1] = v
                    out_rgb[i, j, 2] = v
                else:
                    shade = 1.0 if box_top else 0.6
                    for k in range(3):
                        out_rgb[i, j, k] = np.uint8(box_rgb[k] * shade)
                continue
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
                v = _decal_value(decal, dp, x, y)
                if v >= 0:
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


def skip_map(scene: Scene, ground_only: bool = False) -> np.ndarray:
    """Max-filtered surface used by the renderer for safe long steps. Compute once per scene.

    ``ground_only`` gives the map of the ground without the UGV, for ``render(..., ugv=...)``.
    """
    return ndimage.maximum_filter(_surface(scene, ground_only), size=SKIP_WINDOW_CELLS, mode="nearest")


#: The last scenes' surfaces and height ranges: {(id(scene), ground_only): (weakref to the scene, surface, zmin, zmax)}.
_surface_cache: OrderedDict[tuple, tuple] = OrderedDict()


def _surface_and_range(scene: Scene, ground_only: bool) -> tuple[np.ndarray, float, float]:
    """The height field the renderer marches (with or without the UGV) and its min and max [m].

    Kept for the last two scenes (a landing renders hundreds of views of one scene, and the
    ground-only surface is a full-grid copy), keyed on the scene object itself (a weak reference:
    a new scene at a reused address is not confused with the old one).
    """
    import weakref

    key = (id(scene), bool(ground_only))
    with _ray_lock:
        hit = _surface_cache.get(key)
        if hit is not None and hit[0]() is scene:
            _surface_cache.move_to_end(key)
            return hit[1], hit[2], hit[3]
    surface = _surface(scene, ground_only)
    entry = (weakref.ref(scene), surface, float(surface.min()), float(surface.max()))
    with _ray_lock:
        _surface_cache[key] = entry
        while len(_surface_cache) > 4:
            _surface_cache.popitem(last=False)
    return entry[1], entry[2], entry[3]


def _surface(scene: Scene, ground_only: bool) -> np.ndarray:
    if not ground_only:
        return scene.surface_m
    z = scene.truth.terrain.elevation
    out = np.where(np.isfinite(z), z, 0.0).astype(np.float32)
    out.setflags(write=False)
    return out


def _ray_key(camera: Camera) -> tuple:
    return (camera.width, camera.height, camera.K.tobytes(), camera.dist.tobytes())


def camera_rays(camera: Camera, *, cache: bool = True) -> np.ndarray:
    """(H*W, 3) camera-frame rays ``(x/z, y/z, 1)`` of every pixel centre, row-major.

    The rays depend only on the camera (K, distortion, size), yet undistorting every pixel is a
    large part of a frame's cost; with ``cache`` they are computed once per camera and kept (the
    last :data:`RAY_CACHE_SIZE` cameras, read-only arrays, about 16.6 MB each at 960x720).
    """
    if not cache:
        return normalized_rays(camera.K, camera.dist, camera.pixel_grid())
    key = _ray_key(camera)
    with _ray_lock:
        rays = _ray_cache.get(key)
        if rays is not None:
            _ray_cache.move_to_end(key)
            return rays
    rays = normalized_rays(camera.K, camera.dist, camera.pixel_grid())
    rays.setflags(write=False)
    with _ray_lock:
        _ray_cache[key] = rays
        while len(_ray_cache) > RAY_CACHE_SIZE:
            _ray_cache.popitem(last=False)
    return rays


def clear_ray_cache() -> None:
    """Forget every cached camera's rays."""
    with _ray_lock:
        _ray_cache.clear()


def world_rays(camera: Camera, world_from_camera: Pose, *, cache: bool = True) -> np.ndarray:
    """(H, W, 3) ray directions in the world frame, scaled so that their camera-frame z is 1.

    ``cache``: take the camera-frame rays from :func:`camera_rays`' cache (the same numbers).
    """
    rays_cam = camera_rays(camera, cache=cache)
    return (rays_cam @ world_from_camera.rotation.T).reshape(camera.height, camera.width, 3)


def render(scene: Scene, camera: Camera, world_from_camera: Pose, *, noise_sigma: float = 0.0,
           rng: np.random.Generator | int | None = None, skip: np.ndarray | None = None,
           ugv: UGVState | None = None, cache_rays: bool = True) -> Rendered:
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
        A precomputed :func:`skip_map` (saves its cost when rendering many views of one scene); with
        ``ugv``, it must be ``skip_map(scene, ground_only=True)``.
    ugv : UGVState, optional
        Draw the UGV at this pose instead of where the scene placed it (a moving UGV): the ground
        without the UGV is rendered, and the UGV as a box with its marker on the roof, its bottom at
        the ground height under its centre.
    cache_rays : bool
        Reuse the camera's pixel rays across frames (:func:`camera_rays`); False recomputes them
        (the same image, pixel for pixel; kept for the benchmark and the test that checks it).

    Returns
    -------
    Rendered

    Raises
    ------
    InputError
        If the camera position is not finite or is below the terrain directly beneath it.
    """
    if world_from_camera.from_frame != "camera":
        raise InputError(f"world_from_camera: expected a pose of frame 'camera', got {world_from_camera.name}")
    if not np.all(np.isfinite(world_from_camera.translation)):
        raise InputError("world_from_camera: the camera position must be finite, got "
                         f"{world_from_camera.translation.tolist()}")
    g, ag = scene.grid, scene.albedo_grid
    c = world_from_camera.translation
    moving = ugv is not None
    surface, zmin, zmax = _surface_and_range(scene, moving)
    ground_below = _height_at(scene.grid, surface, c[0], c[1])
    if c[2] <= ground_below:
        raise InputError(f"pose: camera height z = {c[2]:.3f} m is at or below the terrain ({ground_below:.3f} m) under it")
    if skip is None:
        skip = skip_map(scene, moving)
    if skip.shape != surface.shape:
        raise InputError(f"skip: expected shape {surface.shape}, got {skip.shape}")
    dp = scene.decal_params()
    bp = np.zeros(16)
    if moving:
        dp = dp.copy()
        dp[5] = np.inf  # the scene's own UGV is not drawn
        z0 = _height_at(scene.grid, surface, ugv.x_m, ugv.y_m)
        if c[2] <= z0 + ugv.spec.height_m and abs(c[0] - ugv.x_m) < ugv.spec.length_m and abs(c[1] - ugv.y_m) < ugv.spec.length_m:
            raise InputError(f"pose: camera height z = {c[2]:.3f} m is inside the UGV")
        cy, sy = np.cos(ugv.yaw_rad), np.sin(ugv.yaw_rad)
        bp[:9] = [1.0, ugv.x_m, ugv.y_m, cy, sy, ugv.spec.length_m / 2, ugv.spec.width_m / 2, z0 - 0.05,
                  z0 + ugv.spec.height_m]
        n = float(scene.decal.shape[0]) if scene.decal.size else 0.0
        bp[9:16] = [ugv.x_m, ugv.y_m, cy, sy, ugv.spec.marker_size_m / 6.0, z0 + ugv.spec.height_m, n]
    # the camera-frame rays (cached per camera); the kernel turns each into the world itself, so no
    # (H, W, 3) array of world rays is made per frame (nor a BLAS product, slow on a loaded machine)
    rays = camera_rays(camera, cache=cache_rays)
    rot = np.ascontiguousarray(world_from_camera.rotation, np.float64)
    out_rgb = np.empty((camera.height, camera.width, 3), np.uint8)
    out_depth = np.empty((camera.height, camera.width), np.float32)
    x_min, x_max, y_min, y_max = g.extent_xy
    extent = np.array([x_min, x_max, y_min, y_max])
    albedo = scene.ground_albedo if moving else scene.albedo
    decal = scene.decal if scene.decal.size else np.zeros((1, 1), np.uint8)
    _raycast(surface, skip, g.origin_xy[0], g.origin_xy[1], g.resolution_m,
             0.5 * (SKIP_WINDOW_CELLS - 1) * g.resolution_m, zmin, zmax + 1e-6,
             albedo, ag.origin_xy[0], ag.origin_xy[1], ag.resolution_m, extent,
             decal, dp, bp, UGV_ROOF_RGB.astype(np.float64), np.asarray(c, np.float64), rot, rays, out_rgb, out_depth)
    if noise_sigma:
        positive("noise_sigma", noise_sigma)
        gen = np.random.default_rng(rng)
        noisy = out_rgb.astype(np.float32) + gen.normal(0.0, noise_sigma, out_rgb.shape).astype(np.float32)
        out_rgb = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
    return Rendered(out_rgb, out_depth, camera, world_from_camera)


def _height_at(grid, surface: np.ndarray, x: float, y: float) -> float:
    rc = grid.world_to_cell(np.array([[x, y]]))[0]
    r = int(np.clip(np.round(rc[0]), 0, grid.rows - 1))
    c = int(np.clip(np.round(rc[1]), 0, grid.cols - 1))
    return float(surface[r, c])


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
                  noise_sigma: float = 0.0, rng=None, skip: np.ndarray | None = None,
                  left: Rendered | None = None) -> StereoRendered:
    """Render a rectified pair (no lens distortion) and the exact left disparity ``f B / Z``.

    ``left``, if given, is an existing render of this camera at ``world_from_left`` (e.g. the survey
    shot itself), used as the left view instead of rendering it again.
    """
    positive("baseline_m", baseline_m)
    if np.any(camera.dist):
        raise InputError("camera: stereo pairs are rendered rectified; pass a camera without distortion")
    if skip is None:
        skip = skip_map(scene)
    gen = np.random.default_rng(rng)
    if left is None:
        left = render(scene, camera, world_from_left, noise_sigma=noise_sigma, rng=gen, skip=skip)
    elif left.depth_m.shape != (camera.height, camera.width):
        raise InputError(f"left: a {left.depth_m.shape[1]}x{left.depth_m.shape[0]} render does not fit the "
                         f"{camera.width}x{camera.height} camera")
    right = render(scene, camera, right_camera_pose(world_from_left, baseline_m), noise_sigma=noise_sigma,
                   rng=gen, skip=skip)
    disp = (camera.fx * baseline_m / left.depth_m).astype(np.float32)
    return StereoRendered(left, right, disp, camera.fx, float(baseline_m))
