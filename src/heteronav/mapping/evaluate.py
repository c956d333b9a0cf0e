"""Evaluation of stitching and terrain maps against the simulator's exact truth.

Registration error (stitching): true ground points are projected into each frame with the frame's
**true** pose, giving the pixels that show them; those pixels go through the frame's **estimated**
``ground_from_image`` and land at an estimated ground position. The error is the distance from the
point's true (x, y), in metres and in mosaic pixels. A frame succeeds when it is placed and the RMS
error of its points is within the tolerance (2 cm lab, 1 m field); an unplaced frame fails.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.geometry.camera import Camera
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.homography import apply_homography
from heteronav.geometry.pose import Pose

#: Success tolerances of the issue [m].
LAB_TOLERANCE_M = 0.02
FIELD_TOLERANCE_M = 1.0


def flat_ground_points(surface_m: np.ndarray, elevation_m: np.ndarray, hazard: np.ndarray, grid: GridSpec,
                       step_m: float) -> np.ndarray:
    """(N, 3) world points [m] on open ground (no box, wall or hazard) on a lattice of spacing ``step_m``."""
    step = max(int(round(step_m / grid.resolution_m)), 1)
    r, c = np.mgrid[step // 2:grid.rows:step, step // 2:grid.cols:step]
    r, c = r.ravel(), c.ravel()
    ok = (np.abs(surface_m[r, c] - elevation_m[r, c]) < 1e-6) & ~hazard[r, c] & np.isfinite(surface_m[r, c])
    xy = grid.cell_to_world(np.stack([r[ok], c[ok]], axis=1).astype(float))
    return np.c_[xy, surface_m[r[ok], c[ok]]]


@dataclass(frozen=True)
class RegistrationEval:
    """Registration errors of one stitching run.

    Attributes
    ----------
    frames, placed : int
    success_rate : float
        Share of all frames placed with per-frame RMS error <= ``tolerance_m``.
    rms_m, max_m : float
        Over every evaluated point of every placed frame [m]; NaN when none was placed.
    rms_px : float
        ``rms_m`` in mosaic pixels.
    per_frame_rms_m : tuple of float
        NaN for unplaced frames.
    tolerance_m : float
    seconds_per_frame : float
    """

    frames: int
    placed: int
    success_rate: float
    rms_m: float
    max_m: float
    rms_px: float
    per_frame_rms_m: tuple[float, ...]
    tolerance_m: float
    seconds_per_frame: float = float("nan")

    def to_dict(self) -> dict:
        f = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        return {"frames": self.frames, "placed": self.placed, "success_rate": self.success_rate,
                "rms_m": f(self.rms_m), "max_m": f(self.max_m), "rms_px": f(self.rms_px),
                "rms_cm": f(100 * self.rms_m), "max_cm": f(100 * self.max_m),
                "per_frame_rms_m": [f(v) for v in self.per_frame_rms_m], "tolerance_m": self.tolerance_m,
                "seconds_per_frame": f(self.seconds_per_frame)}


def registration_errors(placements, true_world_from_camera: list[Pose], cameras: list[Camera],
                        ground_points: np.ndarray, resolution_m: float, tolerance_m: float,
                        seconds: float = float("nan")) -> RegistrationEval:
    """Registration error of each placement against the true poses.

    Parameters
    ----------
    placements : sequence of Placement
    true_world_from_camera : list of Pose
        True camera poses, one per frame.
    cameras : list of Camera
        Each frame's (undistorted) camera.
    ground_points : (N, 3) ndarray
        True world points on the ground [m] (e.g. :func:`flat_ground_points`).
    resolution_m : float
        Mosaic resolution, for the pixel errors [m/px].
    tolerance_m : float
        Per-frame RMS error that counts as a success [m].
    seconds : float, optional
        Total registration time, reported per frame.
    """
    per_frame, errs = [], []
    ok = 0
    for p, pose, cam in zip(placements, true_world_from_camera, cameras):
        if not p.placed:
            per_frame.append(float("nan"))
            continue
        uv, depth = cam.project(pose, ground_points)
        vis = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height - 1)
        if not vis.any():
            per_frame.append(float("nan"))
            continue
        est = apply_homography(p.ground_from_image, uv[vis])
        e = np.linalg.norm(est - ground_points[vis, :2], axis=1)
        rms = float(np.sqrt(np.mean(e ** 2)))
        per_frame.append(rms)
        errs.append(e)
        ok += rms <= tolerance_m
    n = len(per_frame)
    placed = sum(bool(p.placed) for p in placements)
    if errs:
        e = np.concatenate(errs)
        rms, mx = float(np.sqrt(np.mean(e ** 2))), float(e.max())
    else:
        rms = mx = float("nan")
    return RegistrationEval(n, placed, ok / n if n else 0.0, rms, mx, rms / resolution_m, tuple(per_frame),
                            tolerance_m, seconds / n if n else float("nan"))


__all__ = ["FIELD_TOLERANCE_M", "LAB_TOLERANCE_M", "RegistrationEval", "flat_ground_points", "registration_errors"]
