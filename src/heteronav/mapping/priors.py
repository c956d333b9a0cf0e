"""The telemetry's placement of a frame on the ground, its stated error, and which frames overlap.

``prior_ground_from_image`` is the thesis's pose method (3.2.1): the inverse of ``K [r1 r2 t]``.
"""

from __future__ import annotations

import cv2
import numpy as np

from heteronav.geometry.homography import apply_homography, image_from_ground
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.register_config import RegistrationConfig


def prior_ground_from_image(frame: Frame, ground_z_m: float = 0.0) -> np.ndarray | None:
    """Telemetry homography image pixel -> ground (x, y) [m]: inverse of ``K [r1 r2 t]`` (or None)."""
    if frame.world_from_camera is None:
        return None
    c = frame.world_from_camera.translation
    if c[2] <= ground_z_m or frame.world_from_camera.rotation[2, 2] >= 0:
        return None  # below the ground, or the optical axis points up: the plane is not in view
    H = np.linalg.inv(image_from_ground(frame.camera.K, frame.world_from_camera, ground_z_m))
    return H / H[2, 2]


def control_points(frame: Frame) -> np.ndarray:
    w, h = frame.camera.width - 1.0, frame.camera.height - 1.0
    return np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], float)


def frame_gsd_m(frame: Frame, G: np.ndarray) -> float:
    """Ground sampling distance [m/px] at the image centre of a placement."""
    c = np.array([[frame.camera.width / 2, frame.camera.height / 2]])
    p = apply_homography(G, np.r_[c, c + [1, 0], c + [0, 1]])
    a, b = p[1] - p[0], p[2] - p[0]
    return float(np.sqrt(abs(a[0] * b[1] - a[1] * b[0])))


def stated_sigma_m(frame: Frame, sigma: TelemetrySigma, ground_z_m: float) -> float:
    """Stated 1-sigma ground error at the image corners [m] for a frame with telemetry."""
    h = float(frame.world_from_camera.translation[2] - ground_z_m)
    half_diag = 0.5 * np.hypot(frame.camera.width, frame.camera.height) * h / frame.camera.fx
    return sigma.ground_sigma_m(h, half_diag)


def shift_m(G_a: np.ndarray, G_b: np.ndarray, frame: Frame) -> float:
    """Largest ground distance [m] between two placements of a frame at its corners and centre."""
    p = control_points(frame)
    return float(np.max(np.linalg.norm(apply_homography(G_a, p) - apply_homography(G_b, p), axis=1)))


def candidate_pairs(frames: list[Frame], priors: dict[int, np.ndarray], method: str,
                     config: RegistrationConfig, inflate_m: dict[int, float]) -> list[tuple[int, int]]:
    """The pairs (i < j) to match.

    ``features``: every pair up to 30 frames, else neighbours in sequence (``max_pairs_window``).
    Otherwise the frames whose telemetry footprints, each grown by ``inflate_m[k]`` (its stated
    error times the search sigmas), overlap by more than 5 % of the smaller one: a frame's
    neighbours along and across the flight lines, O(n) pairs for a survey.
    """
    n = len(frames)
    if method == "features":
        if n <= 30:
            return [(i, j) for i in range(n) for j in range(i + 1, n)]
        return [(i, j) for i in range(n) for j in range(i + 1, min(n, i + 1 + config.max_pairs_window))]
    polys = {}
    for k, G in priors.items():
        c = apply_homography(G, control_points(frames[k])[:4]).astype(np.float32)
        centre = c.mean(0)
        d = c - centre
        c = centre + d * (1.0 + inflate_m[k] / max(np.linalg.norm(d, axis=1).min(), 1e-9))
        polys[k] = c
    keys = sorted(polys)
    out: list[tuple[int, int]] = []
    if not keys:
        return out
    # only footprints whose bounding boxes overlap are intersected: a survey's frames have a few
    # neighbours each, so this is O(n) intersections (and an O(n^2) test of boxes, vectorised)
    box = np.array([[polys[k][:, 0].min(), polys[k][:, 0].max(), polys[k][:, 1].min(), polys[k][:, 1].max()]
                    for k in keys])
    for a, i in enumerate(keys):
        near = np.flatnonzero((box[a + 1:, 0] <= box[a, 1]) & (box[a + 1:, 1] >= box[a, 0])
                              & (box[a + 1:, 2] <= box[a, 3]) & (box[a + 1:, 3] >= box[a, 2])) + a + 1
        for b in near:
            j = keys[b]
            area, _ = cv2.intersectConvexConvex(polys[i], polys[j])
            if area > 0.05 * min(cv2.contourArea(polys[i]), cv2.contourArea(polys[j])):
                out.append((i, j))
    return out


__all__ = ["candidate_pairs", "control_points", "frame_gsd_m", "prior_ground_from_image", "shift_m", "stated_sigma_m"]
