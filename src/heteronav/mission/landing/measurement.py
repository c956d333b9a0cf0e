"""The UAV's downward camera during the landing: region of interest, marker measurement.

The rendering of the view itself is the simulated world's (:mod:`heteronav.mission.landing.world`).

Frames (see ``docs/landing.md``): the world and the UAV's navigation frame are ENU; the camera
frame is OpenCV's (x right, y down, z along the optical axis), mounted nadir on the FLU body
(image up = body forward, :func:`heteronav.geometry.world_from_nadir_camera`). Pixels are
``(u, v) = (column, row)``.

Eq. 4.33's image-space error is ``e = c_marker - c_image`` [px], the detected marker centre minus
the principal point. With the marker's depth ``Z`` from ``solvePnP(IPPE_SQUARE)`` it becomes the
marker position in the camera frame, ``Z [e_u / f_x, e_v / f_y, 1]``, and through the UAV's
estimated pose the position in the navigation frame that the filter measures.

Region of interest: when the marker's image position can be predicted, only a window around it
is rendered and searched (as a camera's ROI readout). The ray-caster renders each pixel
independently, so the window's pixels are identical to the full frame's (tested); the detector
sees less of the scene, never something else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from heteronav.checks import in_range, positive
from heteronav.geometry import Camera, Pose, project_points

if TYPE_CHECKING:
    from heteronav.sim.config import UGVSpec

#: Cells of the rendered marker decal (6 marker cells and one quiet-zone cell each side).
DECAL_CELLS = 8
MARKER_CELLS = 6
#: Relative depth error of the IPPE pose (1-sigma), and floors of the measurement model.
DEPTH_REL_SIGMA = 0.01
PIXEL_SIGMA_PX = 0.5
MIN_POSITION_SIGMA_M = 0.002
YAW_SIGMA_RAD = np.radians(3.0)
#: Largest marker side [px] handed to the detector. OpenCV's ArUco detector (its default adaptive
#: threshold windows, 3-23 px) often misses a marker whose cells are far larger than its windows
#: (measured: a 115 px marker at 0.4 m is missed at most rotations); a close marker's view is
#: therefore downscaled by an integer factor before detection, and the corners scaled back.
DETECT_MAX_MARKER_PX = 48
#: A downscaled view must keep at least this side [px].
MIN_DETECT_SIDE_PX = 32


@dataclass(frozen=True)
class LandingCameraConfig:
    """The landing camera.

    Parameters
    ----------
    width_px, height_px : int
        Full frame size [px].
    hfov_deg : float
        Horizontal field of view [deg].
    frame_rate_hz : float
        Frames per second.
    latency_s : float
        From exposure to the detection being available to the filter [s]; may exceed the frame
        period (several detections are then in flight at once).
    noise_sigma : float
        Sensor noise [grey levels].
    dropout_prob : float
        Chance that a frame is lost (Wi-Fi link, motion blur), per frame.
    roi : bool
        Render and search only a window around the predicted marker when one is available.
    roi_scale : float
        Window side as a multiple of the predicted marker decal's image side (2 leaves room for
        the decal at any rotation, whose diagonal is 1.41 sides).
    roi_min_px : int
        Smallest window side [px].
    roi_max_age_s : float
        Use a window only while the latest detection is at most this old [s].
    min_render_height_m : float
        Below this camera height above the roof no frame is rendered (the camera would be at the
        roof; the marker is far too large to detect there) [m].
    """

    width_px: int = 320
    height_px: int = 240
    hfov_deg: float = 70.0
    frame_rate_hz: float = 30.0
    latency_s: float = 0.03
    noise_sigma: float = 2.0
    dropout_prob: float = 0.05
    roi: bool = True
    roi_scale: float = 2.0
    roi_min_px: int = 64
    roi_max_age_s: float = 0.3
    min_render_height_m: float = 0.12

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px", "frame_rate_hz", "roi_scale", "roi_min_px", "roi_max_age_s",
                     "min_render_height_m"):
            positive(name, getattr(self, name))
        in_range("hfov_deg", self.hfov_deg, 0.0, 170.0, low_open=True)
        # Any latency, also longer than a frame period: the simulation keeps detections in flight in a
        # FIFO (``pending`` in ``simulate_landing``) and applies each at its capture time.
        in_range("latency_s", self.latency_s, 0.0)
        in_range("noise_sigma", self.noise_sigma, 0.0)
        in_range("dropout_prob", self.dropout_prob, 0.0, 1.0, high_open=True)

    def camera(self) -> Camera:
        """The full-frame pinhole camera."""
        return Camera.from_fov(self.width_px, self.height_px, self.hfov_deg)


def marker_visible_height_m(camera: Camera, spec: UGVSpec) -> float:
    """Lowest camera height above the roof at which the whole marker decal fits in the image [m].

    The decal (marker and quiet zone) of side ``8/6 marker_size_m`` must fit in the narrower field
    of view when centred: ``h = (side / 2) / tan(fov_min / 2)``.
    """
    half = 0.5 * spec.marker_size_m * DECAL_CELLS / MARKER_CELLS
    tan_half = min((camera.width / 2) / camera.fx, (camera.height / 2) / camera.fy)
    return float(half / tan_half)


def crop_camera(camera: Camera, u0: int, v0: int, width: int, height: int) -> Camera:
    """The camera of the window with top-left pixel ``(u0, v0)``: same rays, shifted principal point."""
    K = np.array(camera.K, float)
    K[0, 2] -= u0
    K[1, 2] -= v0
    return Camera(width, height, K, camera.dist)


def scaled_camera(camera: Camera, factor: int) -> Camera:
    """The camera of the image shrunk by an integer ``factor`` (pixel centres mapped exactly)."""
    K = np.array(camera.K, float)
    K[0, 0] /= factor
    K[1, 1] /= factor
    K[0, 2] = (K[0, 2] - (factor - 1) / 2.0) / factor
    K[1, 2] = (K[1, 2] - (factor - 1) / 2.0) / factor
    return Camera(camera.width // factor, camera.height // factor, K, camera.dist)


def predict_roi(camera: Camera, world_from_camera: Pose, marker_xyz_m, sigma_m: float, spec: UGVSpec,
                config: LandingCameraConfig) -> tuple[int, int, int, int] | None:
    """Window ``(u0, v0, width, height)`` around the predicted marker, or None (use the full frame).

    The side is ``roi_scale`` times the decal's image size plus six standard deviations of the
    predicted position, at least ``roi_min_px``; None when the marker is predicted outside the image.
    """
    uv, depth = project_points(camera.K, camera.dist, world_from_camera.inverse(), np.asarray(marker_xyz_m, float)[None])
    if not np.all(np.isfinite(uv)) or depth[0] <= 0:
        return None
    u, v = uv[0]
    if not (0 <= u < camera.width and 0 <= v < camera.height):
        return None
    decal_px = camera.fx * spec.marker_size_m * DECAL_CELLS / MARKER_CELLS / depth[0]
    side = max(config.roi_scale * decal_px + 6.0 * camera.fx * sigma_m / depth[0], config.roi_min_px)
    w = int(min(np.ceil(side), camera.width))
    h = int(min(np.ceil(side), camera.height))
    u0 = int(np.clip(round(u - w / 2), 0, camera.width - w))
    v0 = int(np.clip(round(v - h / 2), 0, camera.height - h))
    return u0, v0, w, h


@dataclass(frozen=True)
class MarkerObservation:
    """A detection in full-frame pixels.

    Attributes
    ----------
    centre_uv : (2,) ndarray
        Marker centre [px], full frame.
    error_uv : (2,) ndarray
        Eq. 4.33: ``centre_uv - (c_x, c_y)`` [px].
    depth_m : float
        Marker centre's camera-frame z from the IPPE pose [m].
    camera_from_marker : Pose
    pixels_rendered : int
        Pixels rendered for this frame (the window's or the full frame's).
    """

    centre_uv: np.ndarray
    error_uv: np.ndarray
    depth_m: float
    camera_from_marker: Pose
    pixels_rendered: int


def detection_downscale(camera: Camera, spec: UGVSpec, depth_m: float) -> int:
    """Integer factor that brings the marker's expected image side to at most ``DETECT_MAX_MARKER_PX``."""
    if not np.isfinite(depth_m) or depth_m <= 0:
        return 1
    side_px = camera.fx * spec.marker_size_m / depth_m
    return max(int(np.ceil(side_px / DETECT_MAX_MARKER_PX)), 1)


def marker_measurement(obs: MarkerObservation, camera: Camera,
                       world_from_camera_nav: Pose) -> tuple[np.ndarray, np.ndarray]:
    """The filter's measurement from one observation, through the UAV's estimated camera pose.

    Parameters
    ----------
    obs : MarkerObservation
    camera : Camera
        Full-frame camera.
    world_from_camera_nav : Pose
        Camera pose from the UAV's own navigation estimate (not the truth).

    Returns
    -------
    z : (4,) ndarray
        ``[x_m, y_m, z_m, heading_rad]`` of the marker in the navigation frame; the heading is the
        direction of the marker's top edge (the UGV's front).
    R : (4, 4) ndarray
        Measurement covariance: pixel noise and a relative depth error mapped through the ray,
        with a floor, and a fixed yaw sigma.
    """
    Z = obs.depth_m
    ray = np.array([obs.error_uv[0] / camera.fx, obs.error_uv[1] / camera.fy, 1.0])
    p_cam = Z * ray
    Rwc = world_from_camera_nav.rotation
    p_world = Rwc @ p_cam + world_from_camera_nav.translation
    fwd_world = Rwc @ obs.camera_from_marker.rotation[:, 1]  # marker y: toward its top edge
    heading = float(np.arctan2(fwd_world[1], fwd_world[0]))
    lat = max(Z * PIXEL_SIGMA_PX / camera.fx, MIN_POSITION_SIGMA_M)
    cov_cam = np.diag([lat ** 2, lat ** 2, 0.0]) + (DEPTH_REL_SIGMA * Z) ** 2 * np.outer(ray, ray)
    cov_world = Rwc @ cov_cam @ Rwc.T + np.eye(3) * MIN_POSITION_SIGMA_M ** 2
    R = np.zeros((4, 4))
    R[:3, :3] = cov_world
    R[3, 3] = YAW_SIGMA_RAD ** 2
    return np.r_[p_world, heading], R
