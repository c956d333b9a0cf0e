"""Matching one pair of frames: features (optionally guided by the telemetry prior) and a RANSAC homography.

Detection and the ratio test are :mod:`heteronav.perception.features`; this module adds what
stitching needs on top: the prior-guided candidate search of ``hybrid`` and the checks that accept
a pair's homography (inlier count and share, plausible scale, spread of the inliers).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from heteronav.geometry.homography import apply_homography
from heteronav.mapping.frames import Frame
from heteronav.mapping.register_config import RegistrationConfig
from heteronav.perception.features import Features, descriptor_distance, detect, ratio_matches

#: Guided matching tests all keypoint pairs at once above this share (search disc / image j's extent).
DENSE_GUIDED_AREA_SHARE = 0.25
#: ... but only while the keypoint pairs number at most this (the all-pairs arrays stay ~100 MB).
DENSE_GUIDED_MAX_PAIRS = 9_000_000


@dataclass(frozen=True)
class PairMatch:
    """An accepted pair: ``H_i_from_j`` maps frame j's pixels to frame i's; inlier pixels of each."""

    i: int
    j: int
    H_i_from_j: np.ndarray
    uv_i: np.ndarray
    uv_j: np.ndarray
    n_matches: int


def detect_features(image: np.ndarray, config: RegistrationConfig) -> Features:
    """Keypoints (full-resolution (u, v) pixels), descriptors, orientations [deg] and sizes [px] of one frame."""
    return detect(image, detector=config.detector, max_features=config.max_features,
                  max_side_px=config.feature_max_side_px)


def guided_matches(fi: Features, fj: Features, H_j_from_i: np.ndarray, radius_px: float,
                    config: RegistrationConfig, dense: bool | None = None) -> np.ndarray:
    """Ratio-test matches among candidates that agree with the prior.

    A candidate of i's keypoint lies within ``radius_px`` of its predicted position in j, with an
    orientation within ``angle_tolerance_deg`` of the prior's rotation and a size within
    ``scale_tolerance`` of the prior's scale. The ratio test compares the best and second-best
    candidate (a keypoint with one candidate passes if the radius holds one). Small radii gather
    candidates with a k-d tree; a radius whose disc covers more than ``DENSE_GUIDED_AREA_SHARE`` of
    j's keypoint extent (``dense``, decided automatically when None) tests all pairs at once and runs
    the ratio test in OpenCV's matcher under a mask of the allowed pairs: the same result, faster.
    """
    if fi.desc is None or fj.desc is None or len(fi.uv) == 0 or len(fj.uv) == 0:
        return np.zeros((0, 2), int)
    pred = apply_homography(H_j_from_i, fi.uv)
    if dense is None:
        # the radius reaches past most of image j (a GNSS-sized prior): test every pair at once,
        # unless the all-pairs arrays would be large (huge max_features)
        dense = (np.pi * radius_px ** 2 > DENSE_GUIDED_AREA_SHARE * float(np.prod(np.ptp(fj.uv, axis=0)))
                 and len(fi.uv) * len(fj.uv) <= DENSE_GUIDED_MAX_PAIRS)
    if dense:
        d2 = (pred[:, 0:1] - fj.uv[None, :, 0]) ** 2 + (pred[:, 1:2] - fj.uv[None, :, 1]) ** 2
        qi, tj = np.nonzero(d2 <= radius_px ** 2)
    else:
        # every (i, j) keypoint pair within the radius in one call, in the order of a ball query per
        # keypoint of i (i, then j ascending); flattening query_ball_point's lists in Python took
        # 70 % of a field pair's matching (about 170 candidates a keypoint at a 0.5 m GNSS prior)
        near = cKDTree(pred).sparse_distance_matrix(cKDTree(fj.uv), radius_px, output_type="ndarray")
        order = np.lexsort((near["j"], near["i"]))
        qi = near["i"][order].astype(int)
        tj = near["j"][order].astype(int)
    if len(qi) == 0:
        return np.zeros((0, 2), int)
    eps = 2.0
    step = apply_homography(H_j_from_i, fi.uv + [eps, 0.0]) - pred
    ang = np.rad2deg(np.arctan2(step[:, 1], step[:, 0]))
    scl = np.linalg.norm(step, axis=1) / eps
    # OpenCV keypoint angles grow clockwise on screen (y down), like atan2 in pixel coordinates
    dang = (fj.angle_deg[tj] - fi.angle_deg[qi] - ang[qi] + 180.0) % 360.0 - 180.0
    size_ratio = fj.size_px[tj] / np.maximum(fi.size_px[qi] * scl[qi], 1e-9)
    ok = (np.abs(dang) < config.angle_tolerance_deg) & (size_ratio < config.scale_tolerance) \
        & (size_ratio > 1.0 / config.scale_tolerance)
    qi, tj = qi[ok], tj[ok]
    if len(qi) == 0:
        return np.zeros((0, 2), int)
    if dense:
        return ratio_matches(fi, fj, config.ratio, allowed=(qi, tj))
    dist = descriptor_distance(fi.desc[qi], fj.desc[tj], fi.binary)
    order = np.lexsort((dist, qi))
    qi, tj, dist = qi[order], tj[order], dist[order]
    first = np.r_[True, qi[1:] != qi[:-1]]
    starts = np.flatnonzero(first)
    has_second = np.r_[starts[1:], len(qi)] - starts > 1
    best = dist[starts]
    second = np.where(has_second, dist[np.minimum(starts + 1, len(qi) - 1)], np.inf)
    keep = best < config.ratio * second
    return np.stack([qi[starts[keep]], tj[starts[keep]]], axis=1)


def _hull_share(uv: np.ndarray, frame: Frame) -> float:
    if len(uv) < 3:
        return 0.0
    hull = cv2.convexHull(uv.astype(np.float32))
    return float(cv2.contourArea(hull)) / (frame.camera.width * frame.camera.height)


def match_pair(fi: Features, fj: Features, frame_i: Frame, frame_j: Frame, config: RegistrationConfig,
               H_j_from_i_prior: np.ndarray | None = None, radius_px: float | None = None,
               rng=None) -> tuple[PairMatch | None, str]:
    """Match two frames; return the accepted pair (or None) and the reason for a rejection."""
    if H_j_from_i_prior is not None:
        m = guided_matches(fi, fj, H_j_from_i_prior, radius_px, config)
    else:
        m = ratio_matches(fi, fj, config.ratio)
    if len(m) < config.min_matches:
        return None, f"too few matches ({len(m)} < {config.min_matches})"
    src, dst = fj.uv[m[:, 1]], fi.uv[m[:, 0]]
    seed = int(np.random.default_rng(rng).integers(0, 2 ** 31 - 1))
    cv2.setRNGSeed(seed)
    H, inl = cv2.findHomography(src, dst, cv2.RANSAC, config.ransac_px, maxIters=4000, confidence=0.999)
    if H is None or inl is None:
        return None, "RANSAC found no homography"
    inl = inl.ravel().astype(bool)
    n_in = int(inl.sum())
    if n_in < config.min_inliers:
        return None, f"too few inliers ({n_in} < {config.min_inliers})"
    if n_in < config.min_inlier_ratio * len(m):
        return None, f"inlier share too low ({n_in}/{len(m)} < {config.min_inlier_ratio:g})"
    H = H / H[2, 2]
    det = float(np.linalg.det(H[:2, :2]))
    if not (1.0 / config.max_scale_change ** 2 < det < config.max_scale_change ** 2):
        return None, f"implausible homography (area scale {det:.3g})"
    spread = min(_hull_share(dst[inl], frame_i), _hull_share(src[inl], frame_j))
    if spread < config.min_spread:
        return None, f"inliers too clustered (hull {spread:.3f} of the image < {config.min_spread:g})"
    return PairMatch(-1, -1, H, dst[inl], src[inl], len(m)), ""


__all__ = ["DENSE_GUIDED_AREA_SHARE", "DENSE_GUIDED_MAX_PAIRS", "PairMatch", "detect_features", "guided_matches",
           "match_pair"]
