"""The landing's simulated world: the only module of :mod:`heteronav.mission.landing` that imports
the simulator.

* :class:`SimLandingWorld` gives the landing loop (:func:`~heteronav.mission.landing.loop.fly_landing`)
  the ground height, the UGV's spec and the rendered, detected camera frames;
* :func:`simulate_landing` flies the loop in a scene;
* :func:`random_ugv_motion` draws the UGV motions of the evaluation: straight and curved paths at a
  constant speed.

UGV motions start at a random pose inside the scene, drawn until the part of the path inside the
scene keeps the UGV's half-diagonal (plus a margin) clear of every true hazard cell (boxes, walls,
steep hills and pits). Beyond the scene's edge the renderer continues the ground as flat floor, so a
fast UGV may leave the mapped lab during a long landing; the marker on its roof is drawn the same.

* ``straight``: a line at a random heading.
* ``curved``: a weave whose heading swings as ``theta0 + A sin(2 pi s / wavelength)``, so the yaw
  rate changes sign along the path (harder for the filter's constant-turn model than an arc).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy import ndimage

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.geometry import Camera, Pose
from heteronav.mission.landing.loop import LandingConfig, LandingResult, UgvMotion, fly_landing
from heteronav.mission.landing.measurement import (
    MIN_DETECT_SIDE_PX, LandingCameraConfig, MarkerObservation, crop_camera, scaled_camera,
)
from heteronav.perception.markers import DetectionError, detect_marker
from heteronav.progress import ProgressHook
from heteronav.sim.render import render, skip_map
from heteronav.sim.scene import LABELS, Scene, UGVState
from heteronav.sim.scenes import load_scene  # noqa: F401  (re-exported for the trials and the land stage)

#: Path kinds.
PATH_KINDS = ("straight", "curved")
#: Heading swing of the curved path [rad] and its wavelength along the path [m]: the tightest
#: radius is ``wavelength / (2 pi A)`` = 0.53 m (yaw rate 0.94 rad/s at 0.5 m/s).
WEAVE_AMPLITUDE_RAD = 0.6
WEAVE_WAVELENGTH_M = 2.0
#: Sample spacing of the generated motion [s].
MOTION_STEP_S = 0.02
#: Extra clearance beyond the UGV's half-diagonal [m].
CLEARANCE_MARGIN_M = 0.03
#: Start poses are drawn this far inside the scene's edge [m].
START_MARGIN_M = 0.3
#: Draws before giving up on a clear path.
MAX_DRAWS = 500


class SimLandingWorld:
    """The simulator as the landing loop's world: true ground, the scene's UGV, rendered frames.

    Parameters
    ----------
    scene : Scene
    skip : ndarray, optional
        ``skip_map(scene, ground_only=True)``, to share between runs on one scene.
    """

    def __init__(self, scene: Scene, skip: np.ndarray | None = None) -> None:
        self.scene = scene
        self.ugv_spec = scene.truth.ugv.spec
        self.ground = _Ground(scene)
        self.skip = skip_map(scene, ground_only=True) if skip is None else skip

    def observe(self, camera: Camera, world_from_camera: Pose, ugv_pose: np.ndarray, roi, rng, downscale: int,
                camera_config: LandingCameraConfig):
        """Render the true view with the UGV at ``ugv_pose`` (x, y, yaw) and detect its marker."""
        ugv = UGVState(float(ugv_pose[0]), float(ugv_pose[1]), float(ugv_pose[2]), self.ugv_spec)
        return observe(self.scene, camera, world_from_camera, ugv, self.skip, camera_config, roi, rng, downscale)


def simulate_landing(scene: Scene, ugv_motion, uav_start_xyz, rng=None, config: LandingConfig = LandingConfig(),
                     uav_start_yaw_rad: float = 0.0, skip: np.ndarray | None = None,
                     progress: ProgressHook | None = None) -> LandingResult:
    """Fly one vision-based landing on the UGV in a simulated scene (see
    :func:`~heteronav.mission.landing.loop.fly_landing` for the parameters; ``skip`` is
    ``skip_map(scene, ground_only=True)``, to share between runs on one scene)."""
    if not isinstance(config, LandingConfig):
        raise InputError(f"config: expected a LandingConfig, got {type(config).__name__}")
    return fly_landing(SimLandingWorld(scene, skip), ugv_motion, uav_start_xyz, rng=rng, config=config,
                       uav_start_yaw_rad=uav_start_yaw_rad, progress=progress)




class _Ground:
    """Ground height under a point, as the renderer places the UGV (nearest cell, no UGV).

    The scalar twin of :meth:`GridSpec.clamped_index` (called every simulation step, where NumPy's
    per-call overhead would dominate).
    """

    def __init__(self, scene: Scene) -> None:
        z = scene.truth.terrain.elevation
        self.z = np.where(np.isfinite(z), z, 0.0)
        g = scene.grid
        self.x0, self.y0, self.res = g.origin_xy[0], g.origin_xy[1], g.resolution_m
        self.rows, self.cols = g.rows, g.cols

    def __call__(self, x: float, y: float) -> float:
        r = min(max(math.floor((self.y0 - y) / self.res + 0.5), 0), self.rows - 1)
        c = min(max(math.floor((x - self.x0) / self.res + 0.5), 0), self.cols - 1)
        return float(self.z[r, c])


def observe(scene: Scene, camera: Camera, world_from_camera: Pose, ugv: UGVState, skip: np.ndarray,
            config: LandingCameraConfig, roi: tuple[int, int, int, int] | None,
            rng: np.random.Generator, downscale: int = 1) -> tuple[MarkerObservation | None, int]:
    """Render the true view (or its window) and detect the UGV's marker.

    ``downscale`` (see :func:`detection_downscale`) shrinks the view by that integer factor before
    detection (area averaging); the pose is solved with the equally scaled camera.

    Returns
    -------
    observation : MarkerObservation or None
        None when the marker is absent, ambiguous or cut by the window's edge.
    pixels : int
        Pixels rendered.
    """
    cam = camera if roi is None else crop_camera(camera, *roi)
    u0, v0 = (0, 0) if roi is None else roi[:2]
    view = render(scene, cam, world_from_camera, noise_sigma=config.noise_sigma, rng=rng, skip=skip, ugv=ugv)
    pixels = cam.width * cam.height
    image, det_cam, f = view.image, cam, int(downscale)
    if f > 1 and min(cam.width, cam.height) // f >= MIN_DETECT_SIDE_PX:
        image = cv2.resize(image, (cam.width // f, cam.height // f), interpolation=cv2.INTER_AREA)
        det_cam = scaled_camera(cam, f)
    else:
        f = 1
    try:
        det = detect_marker(image, ugv.spec.marker_id, camera=det_cam, marker_size_m=ugv.spec.marker_size_m)
    except DetectionError:
        return None, pixels
    # Pixel centres: a downscaled pixel j covers full pixels f j .. f j + f - 1, centre f j + (f - 1) / 2.
    centre = det.centre_uv * f + (f - 1) / 2.0 + np.array([u0, v0], float)
    error = centre - camera.K[:2, 2]
    depth = float(det.camera_from_marker.translation[2])
    if not np.isfinite(depth) or depth <= 0:
        return None, pixels
    return MarkerObservation(centre, error, depth, det.camera_from_marker, pixels), pixels


def hazard_clearance_m(scene: Scene) -> np.ndarray:
    """Distance from every cell to the nearest true hazard or box/wall/pit cell [m], (H, W)."""
    t = scene.truth
    bad = t.terrain.hazard | np.isin(t.labels, [LABELS["box"], LABELS["wall"], LABELS["pit"]])
    return ndimage.distance_transform_edt(~bad) * scene.grid.resolution_m


def path_poses(kind: str, start_xy, heading_rad: float, length_m: float, step_m: float) -> np.ndarray:
    """Poses ``(x_m, y_m, heading_rad)`` every ``step_m`` along a path from a start pose, (N, 3)."""
    if kind not in PATH_KINDS:
        raise InputError(f"path: expected one of {', '.join(PATH_KINDS)}, got {kind!r}")
    n = max(int(np.ceil(length_m / step_m)), 1) + 1
    s = np.arange(n) * step_m
    if kind == "straight":
        theta = np.full(n, heading_rad)
    else:
        theta = heading_rad + WEAVE_AMPLITUDE_RAD * np.sin(2 * np.pi * s / WEAVE_WAVELENGTH_M)
    # Integrate the heading with the trapezoid rule on the unit tangent.
    mid = 0.5 * (theta[1:] + theta[:-1])
    xy = np.zeros((n, 2))
    xy[1:] = np.cumsum(step_m * np.column_stack([np.cos(mid), np.sin(mid)]), axis=0)
    return np.column_stack([xy + np.asarray(start_xy, float), theta])


def _clear(poses: np.ndarray, scene: Scene, clearance: np.ndarray, need_m: float) -> bool:
    x0, x1, y0, y1 = scene.grid.extent_xy
    inside = (poses[:, 0] > x0) & (poses[:, 0] < x1) & (poses[:, 1] > y0) & (poses[:, 1] < y1)
    if not inside.any():
        return True
    r, c = scene.grid.clamped_index(poses[inside, :2])
    return bool(np.all(clearance[r, c] >= need_m))


def random_ugv_motion(scene: Scene, kind: str, speed_m_s: float, duration_s: float, rng,
                      clearance: np.ndarray | None = None) -> UgvMotion:
    """A constant-speed UGV motion on a random hazard-clear path.

    Parameters
    ----------
    scene : Scene
    kind : {"straight", "curved"}
    speed_m_s : float
        Constant forward speed, from ``t = 0`` [m/s]; 0 parks the UGV at the start pose.
    duration_s : float
        Length of the motion [s] (the UGV stops at its end).
    rng : numpy.random.Generator or int
    clearance : ndarray, optional
        :func:`hazard_clearance_m` of the scene, to share between draws.

    Returns
    -------
    UgvMotion

    Raises
    ------
    InputError
        For a bad kind, speed or duration, or when no clear path is found in ``MAX_DRAWS`` draws.
    """
    if kind not in PATH_KINDS:
        raise InputError(f"path: expected one of {', '.join(PATH_KINDS)}, got {kind!r}")
    v = in_range("speed_m_s", speed_m_s, 0.0, 5.0)
    T = positive("duration_s", duration_s)
    rng = np.random.default_rng(rng)
    clr = hazard_clearance_m(scene) if clearance is None else clearance
    spec = scene.truth.ugv.spec
    need = 0.5 * float(np.hypot(spec.length_m, spec.width_m)) + CLEARANCE_MARGIN_M
    x0, x1, y0, y1 = scene.grid.extent_xy
    step = max(v * MOTION_STEP_S, 1e-3)
    for _ in range(MAX_DRAWS):
        start = np.array([rng.uniform(x0 + START_MARGIN_M, x1 - START_MARGIN_M),
                          rng.uniform(y0 + START_MARGIN_M, y1 - START_MARGIN_M)])
        heading = rng.uniform(-np.pi, np.pi)
        if v == 0.0:
            poses = np.array([[*start, heading]])
        else:
            poses = path_poses(kind, start, heading, v * T, step)
        if _clear(poses, scene, clr, need):
            if v == 0.0:
                return UgvMotion.stationary(poses[0], T)
            return UgvMotion(np.arange(len(poses)) * (step / v), poses)
    raise InputError(f"path: no hazard-clear {kind} path found in {MAX_DRAWS} draws on scene {scene.name!r}")
