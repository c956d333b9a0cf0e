"""UGV motions for the landing evaluation: straight and curved paths at a constant speed.

Both start at a random pose inside the scene, drawn until the part of the path inside the scene
keeps the UGV's half-diagonal (plus a margin) clear of every true hazard cell (boxes, walls, steep
hills and pits). Beyond the scene's edge the renderer continues the ground as flat floor, so a fast
UGV may leave the mapped lab during a long landing; the marker on its roof is drawn the same.

* ``straight``: a line at a random heading.
* ``curved``: a weave whose heading swings as ``theta0 + A sin(2 pi s / wavelength)``, so the yaw
  rate changes sign along the path (harder for the filter's constant-turn model than an arc).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.mission.landing import UgvMotion
from heteronav.sim.scene import LABELS, Scene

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
