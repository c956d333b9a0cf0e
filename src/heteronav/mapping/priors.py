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


def _sides(frame: Frame, G_i: np.ndarray, centres_xy: np.ndarray) -> np.ndarray:
    """Which side of frame i's image each ground point lies on: 0 right (+u), 1 left, 2 down (+v), 3 up.

    The offset from the image centre is measured in image widths and heights, so a survey's
    neighbours along its flight lines and across them fall on different sides whichever image axis
    the lines run along.
    """
    uv = apply_homography(np.linalg.inv(G_i), centres_xy)
    du = (uv[:, 0] - (frame.camera.width - 1) / 2) / frame.camera.width
    dv = (uv[:, 1] - (frame.camera.height - 1) / 2) / frame.camera.height
    horizontal = np.abs(du) >= np.abs(dv)
    return np.where(horizontal, np.where(du >= 0, 0, 1), np.where(dv >= 0, 2, 3))


def footprint_overlaps(frames: list[Frame], priors: dict[int, np.ndarray]) -> dict[tuple[int, int], float]:
    """Overlap of every two telemetry footprints that intersect, as a share of the smaller one.

    Parameters
    ----------
    frames : list of Frame
    priors : dict of int -> (3, 3) ndarray
        Ground-from-image homographies (:func:`prior_ground_from_image`) of the frames with telemetry.

    Returns
    -------
    dict
        ``(i, j) -> overlap`` in (0, 1] for ``i < j``; pairs that do not overlap are absent. Only
        footprints whose bounding boxes overlap are intersected: a survey's frames have a few
        neighbours each, so this is O(n) intersections (and an O(n^2) test of boxes, vectorised).
    """
    polys = {k: apply_homography(G, control_points(frames[k])[:4]).astype(np.float32) for k, G in priors.items()}
    keys = sorted(polys)
    out: dict[tuple[int, int], float] = {}
    if not keys:
        return out
    area = {k: abs(cv2.contourArea(polys[k])) for k in keys}
    box = np.array([[polys[k][:, 0].min(), polys[k][:, 0].max(), polys[k][:, 1].min(), polys[k][:, 1].max()]
                    for k in keys])
    for a, i in enumerate(keys):
        near = np.flatnonzero((box[a + 1:, 0] <= box[a, 1]) & (box[a + 1:, 1] >= box[a, 0])
                              & (box[a + 1:, 2] <= box[a, 3]) & (box[a + 1:, 3] >= box[a, 2])) + a + 1
        for b in near:
            j = keys[b]
            inter, _ = cv2.intersectConvexConvex(polys[i], polys[j])
            small = min(area[i], area[j])
            if inter > 0 and small > 0:
                out[(i, j)] = float(min(inter / small, 1.0))
    return out


def candidate_pairs(frames: list[Frame], priors: dict[int, np.ndarray], method: str,
                    config: RegistrationConfig) -> list[tuple[int, int]]:
    """The pairs (i < j) to match, sorted.

    ``features``: every pair up to 30 frames, else neighbours in sequence (``max_pairs_window``).
    Otherwise (``hybrid``) the telemetry footprints choose them, as they are (not grown by their
    stated error): two frames are candidates when their footprints overlap by at least
    ``config.min_overlap`` of the smaller one, and one of the two counts the other among its
    ``config.neighbours_per_side`` best-overlapping neighbours on that side of its image (right,
    left, below, above: :func:`_sides`). A survey's frame so keeps its best neighbours along its
    flight line and across it, at most ``4 * neighbours_per_side`` (0: no limit), O(n) pairs.
    """
    n = len(frames)
    if method == "features":
        if n <= 30:
            return [(i, j) for i in range(n) for j in range(i + 1, n)]
        return [(i, j) for i in range(n) for j in range(i + 1, min(n, i + 1 + config.max_pairs_window))]
    overlaps = {ij: v for ij, v in footprint_overlaps(frames, priors).items() if v >= config.min_overlap}
    k = int(config.neighbours_per_side)
    if k <= 0:
        return sorted(overlaps)
    centre = {f: apply_homography(G, control_points(frames[f])[4:])[0] for f, G in priors.items()}
    near: dict[int, list[tuple[int, float]]] = {}
    for (i, j), v in overlaps.items():
        near.setdefault(i, []).append((j, v))
        near.setdefault(j, []).append((i, v))
    keep: set[tuple[int, int]] = set()
    for i, nb in near.items():
        others = np.array([o for o, _ in nb])
        side = _sides(frames[i], priors[i], np.array([centre[o] for o in others]))
        for s in range(4):
            mine = sorted((-v, o) for (o, v), sd in zip(nb, side) if sd == s)[:k]
            keep.update((min(i, o), max(i, o)) for _, o in mine)
    return sorted(keep)


__all__ = ["candidate_pairs", "control_points", "footprint_overlaps", "frame_gsd_m", "prior_ground_from_image", "shift_m", "stated_sigma_m"]
