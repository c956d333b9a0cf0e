"""The UGV's forward depth camera (a Kinect-like structured-light sensor), rendered from its pose.

Model
-----
* **Geometry.** A pinhole camera on the UGV's front edge at ``mount_height_m``, looking forward
  (pitched down by ``pitch_deg``), OpenCV axes (x right, y down, z forward). The field of view is
  ``hfov_deg`` x ``vfov_deg`` (Kinect v1: 58 x 45 deg) on a ``width_px`` x ``height_px`` image; we
  render a modest 32 x 24 (the Kinect's 640 x 480 subsampled 20 times), enough for a costmap
  whose cells are a few centimetres.
* **Depth** is the camera-frame z of the first surface a pixel's ray meets (docs/conventions.md),
  found by marching the ray in steps of half a map cell over the static height field (nearest
  cell; beyond the grid's edge the edge cell's height goes on) and the movers' cylinders.
* **Range.** Returns closer than ``min_range_m`` or farther than ``max_range_m`` are invalid (NaN),
  as a Kinect reports no depth there (0.5-4.5 m).
* **Noise.** Gaussian along the depth with ``sigma = noise_coeff_per_m * z^2``: the structured
  light's disparity error grows the depth error with the square of the range (Khoshelham & Elberink,
  Sensors 2012: about 1.5 mm at 1 m and 4 cm at 5 m, so ``1.5e-3 / m``).
* **Rate.** ``rate_hz`` (30 Hz); a drive loop that runs slower uses the latest frame.
* **Lab scale.** :meth:`DepthSensorSpec.scaled` multiplies the ranges and the mount by the
  scene's scale ``s`` and divides the noise coefficient by ``s``, so the relative noise at a
  scaled range is the full-scale one (``sigma' = s sigma(z'/s)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec


@dataclass(frozen=True)
class DepthSensorSpec:
    """A forward depth camera on the UGV (see the module docstring for the model).

    Parameters
    ----------
    hfov_deg, vfov_deg : float
        Field of view [deg].
    width_px, height_px : int
        Image size [px].
    min_range_m, max_range_m : float
        Valid depth range [m].
    noise_coeff_per_m : float
        ``sigma(z) = noise_coeff_per_m * z^2`` [m].
    rate_hz : float
        Frame rate [Hz].
    mount_height_m : float
        Height of the optical centre above the ground under the UGV [m].
    forward_offset_m : float
        Distance of the optical centre ahead of the UGV's centre [m].
    pitch_deg : float
        Downward tilt of the optical axis [deg].
    """

    hfov_deg: float = 58.0
    vfov_deg: float = 45.0
    width_px: int = 32
    height_px: int = 24
    min_range_m: float = 0.5
    max_range_m: float = 4.5
    noise_coeff_per_m: float = 1.5e-3
    rate_hz: float = 30.0
    mount_height_m: float = 0.25
    forward_offset_m: float = 0.25
    pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        in_range("hfov_deg", self.hfov_deg, 0.0, 180.0, low_open=True, high_open=True)
        in_range("vfov_deg", self.vfov_deg, 0.0, 180.0, low_open=True, high_open=True)
        for name in ("width_px", "height_px"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")
        positive("max_range_m", self.max_range_m)
        in_range("min_range_m", self.min_range_m, 0.0, self.max_range_m, high_open=True)
        in_range("noise_coeff_per_m", self.noise_coeff_per_m, 0.0)
        positive("rate_hz", self.rate_hz)
        in_range("mount_height_m", self.mount_height_m, 0.0)

    def scaled(self, scale: float) -> "DepthSensorSpec":
        """The equivalent sensor in a world scaled by ``scale`` (ranges and mount times ``scale``,
        noise coefficient divided by it)."""
        s = positive("scale", scale)
        return replace(self, min_range_m=self.min_range_m * s, max_range_m=self.max_range_m * s,
                       noise_coeff_per_m=self.noise_coeff_per_m / s, mount_height_m=self.mount_height_m * s,
                       forward_offset_m=self.forward_offset_m * s)

    def intrinsics(self) -> np.ndarray:
        """(3, 3) K with the principal point at the image centre."""
        w, h = int(self.width_px), int(self.height_px)
        fx = (w / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        fy = (h / 2) / math.tan(math.radians(self.vfov_deg) / 2)
        return np.array([[fx, 0.0, (w - 1) / 2], [0.0, fy, (h - 1) / 2], [0.0, 0.0, 1.0]])


def sensor_for_ugv(ugv_spec, scale: float) -> DepthSensorSpec:
    """The Kinect-like sensor at the scene's scale, mounted on the UGV's front edge, on its roof."""
    base = DepthSensorSpec().scaled(scale)
    return replace(base, mount_height_m=float(ugv_spec.height_m), forward_offset_m=float(ugv_spec.length_m) / 2)


@dataclass(frozen=True)
class DepthFrame:
    """One depth image and where it was taken.

    Attributes
    ----------
    depth_m : (H, W) float32 ndarray
        Camera-frame z [m]; NaN where there is no valid return.
    origin_m : (3,) ndarray
        Optical centre in the world (ENU) [m].
    world_from_camera : (3, 3) ndarray
        Rotation of the camera axes into the world.
    t_s : float
        Time stamp [s].
    """

    depth_m: np.ndarray
    origin_m: np.ndarray
    world_from_camera: np.ndarray
    t_s: float = 0.0

    def valid_fraction(self) -> float:
        return float(np.isfinite(self.depth_m).mean())


def camera_pose(spec: DepthSensorSpec, pose, ground_z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Optical centre (3,) and rotation world_from_camera (3, 3) for a UGV pose (x, y, yaw)."""
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    f = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    th = math.radians(spec.pitch_deg)
    zc = math.cos(th) * f - math.sin(th) * up
    xc = -left
    yc = -math.cos(th) * up - math.sin(th) * f
    origin = np.array([x, y, ground_z_m + spec.mount_height_m]) + spec.forward_offset_m * f
    return origin, np.column_stack([xc, yc, zc])


@njit(cache=True, nogil=True)
def _march(height, x0, y0, res, origin, dirs, t_max, step, mxy, mr, mz0, mz1, out):
    rows, cols = height.shape
    n = dirs.shape[0]
    for i in range(n):
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        out[i] = np.nan
        t = step
        while t <= t_max:
            px = origin[0] + t * dx
            py = origin[1] + t * dy
            pz = origin[2] + t * dz
            c = int(math.floor((px - x0) / res + 0.5))
            r = int(math.floor((y0 - py) / res + 0.5))
            # Beyond the grid the ground goes on at the height of the nearest edge cell.
            r = min(max(r, 0), rows - 1)
            c = min(max(c, 0), cols - 1)
            hit = pz <= height[r, c]
            if not hit:
                for k in range(mxy.shape[0]):
                    ex = px - mxy[k, 0]
                    ey = py - mxy[k, 1]
                    if ex * ex + ey * ey <= mr[k] * mr[k] and mz0[k] <= pz <= mz1[k]:
                        hit = True
                        break
            if hit:
                out[i] = t
                break
            t += step


def render_depth(spec: DepthSensorSpec, pose, grid: GridSpec, height_m, movers_xy=None, movers_radius=None,
                 movers_height=None, rng=None, t_s: float = 0.0) -> DepthFrame:
    """Render one depth frame.

    Parameters
    ----------
    spec : DepthSensorSpec
    pose : (3,) array_like
        UGV pose ``(x_m, y_m, yaw_rad)``.
    grid : GridSpec
        Grid of ``height_m``.
    height_m : (H, W) float array_like
        Static surface height [m] (terrain plus every box, seen or not), world z.
    movers_xy : (M, 2) array_like, optional
        Mover centres [m] at this instant.
    movers_radius, movers_height : (M,) array_like, optional
        Their radii and heights [m]; each stands on the static surface under its centre.
    rng : numpy.random.Generator or int, optional
        Source of the depth noise.
    t_s : float
        Time stamp [s].

    Returns
    -------
    DepthFrame
    """
    h = np.asarray(height_m, np.float64)
    if h.shape != grid.shape:
        raise InputError(f"height_m: expected shape {grid.shape} (the grid's), got {h.shape}")
    gen = np.random.default_rng(rng)
    rc = grid.world_to_index(np.asarray(pose, float)[None, :2])[0]
    rr = int(np.clip(rc[0], 0, grid.rows - 1))
    cc = int(np.clip(rc[1], 0, grid.cols - 1))
    origin, R = camera_pose(spec, pose, float(h[rr, cc]))
    K = spec.intrinsics()
    u, v = np.meshgrid(np.arange(spec.width_px, dtype=float), np.arange(spec.height_px, dtype=float))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    dirs = np.ascontiguousarray(rays @ R.T)
    if movers_xy is None or len(movers_xy) == 0:
        mxy, mr, mz0, mz1 = np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0)
    else:
        mxy = np.asarray(movers_xy, np.float64).reshape(-1, 2)
        mr = np.asarray(movers_radius, np.float64).reshape(-1)
        mrc = grid.world_to_index(mxy)
        mrc[:, 0] = np.clip(mrc[:, 0], 0, grid.rows - 1)
        mrc[:, 1] = np.clip(mrc[:, 1], 0, grid.cols - 1)
        mz0 = h[mrc[:, 0], mrc[:, 1]] - 1e-3
        mz1 = mz0 + np.asarray(movers_height, np.float64).reshape(-1)
    out = np.empty(len(dirs))
    step = 0.5 * grid.resolution_m
    _march(h, grid.origin_xy[0], grid.origin_xy[1], grid.resolution_m, origin, dirs,
           spec.max_range_m * 1.0001, step, mxy, mr, mz0, mz1, out)
    z = out.reshape(spec.height_px, spec.width_px)
    z = np.where((z >= spec.min_range_m) & (z <= spec.max_range_m), z, np.nan)
    if spec.noise_coeff_per_m > 0:
        z = z + gen.normal(0.0, 1.0, z.shape) * spec.noise_coeff_per_m * z ** 2
    return DepthFrame(z.astype(np.float32), origin, R, float(t_s))


def frame_points(spec: DepthSensorSpec, frame: DepthFrame) -> tuple[np.ndarray, np.ndarray]:
    """World points of a frame's pixels: (H*W, 3) [m] (NaN where invalid) and a (H*W,) valid mask."""
    K = spec.intrinsics()
    h, w = frame.depth_m.shape
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    z = frame.depth_m.astype(np.float64).reshape(-1)
    rays = np.stack([(u.reshape(-1) - K[0, 2]) / K[0, 0], (v.reshape(-1) - K[1, 2]) / K[1, 1], np.ones(h * w)], -1)
    pts = frame.origin_m[None, :] + (rays * z[:, None]) @ frame.world_from_camera.T
    return pts, np.isfinite(z)
