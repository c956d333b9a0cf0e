"""Local image features: detection (SIFT, ORB, AKAZE) and matching with Lowe's ratio test.

The one place the package detects keypoints and matches descriptors; stitching
(:mod:`heteronav.mapping.pair_match`) and two-view SfM (:mod:`heteronav.perception.sfm`) use it.

Pixels are OpenCV's ``(u, v)``, (0, 0) at the centre of the top-left pixel, always in the
**full-resolution** image even when detection ran on a downscaled copy.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from heteronav.errors import InputError

DETECTORS = ("sift", "orb", "akaze")


@dataclass(frozen=True)
class Features:
    """Keypoints and descriptors of one image.

    Attributes
    ----------
    uv : (N, 2) ndarray
        Keypoint pixels (u, v) in the full-resolution image.
    desc : (N, D) ndarray or None
        Descriptors (float32 for SIFT, uint8 bit strings for ORB / AKAZE); None when none found.
    angle_deg : (N,) ndarray
        Keypoint orientations [deg], OpenCV's (growing clockwise on screen, like atan2 in pixels).
    size_px : (N,) ndarray
        Keypoint diameters [px, full resolution].
    binary : bool
        Whether the descriptors compare by Hamming distance.
    """

    uv: np.ndarray
    desc: np.ndarray | None
    angle_deg: np.ndarray
    size_px: np.ndarray
    binary: bool

    def __len__(self) -> int:
        return len(self.uv)


def detect(image: np.ndarray, *, detector: str = "sift", max_features: int = 2000, max_side_px: int | None = None,
           contrast_threshold: float | None = None) -> Features:
    """Detect keypoints and compute their descriptors.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB or (H, W) uint8 ndarray
    detector : {"sift", "orb", "akaze"}
    max_features : int
        Keypoints kept (the strongest, for AKAZE).
    max_side_px : int, optional
        Detect on a copy downscaled so that its longer side is at most this [px]; keypoints are
        mapped back to full-resolution pixels.
    contrast_threshold : float, optional
        SIFT's contrast threshold (OpenCV's default 0.04 when None; dark scenes want ~0.01).

    Returns
    -------
    Features
    """
    if detector not in DETECTORS:
        raise InputError(f"detector: expected one of {', '.join(DETECTORS)}, got {detector!r}")
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    s = 1.0 if max_side_px is None else min(1.0, max_side_px / max(grey.shape))
    small = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else grey
    if detector == "sift":
        kw = {} if contrast_threshold is None else {"contrastThreshold": float(contrast_threshold)}
        det = cv2.SIFT_create(nfeatures=int(max_features), **kw)
    elif detector == "orb":
        det = cv2.ORB_create(nfeatures=int(max_features))
    else:
        det = cv2.AKAZE_create()
    kps, desc = det.detectAndCompute(small, None)
    if detector == "akaze" and len(kps) > max_features:
        order = np.argsort([-k.response for k in kps])[: int(max_features)]
        kps, desc = [kps[i] for i in order], desc[order]
    uv = np.array([k.pt for k in kps], float).reshape(-1, 2)
    uv = (uv + 0.5) / s - 0.5
    return Features(uv, desc, np.array([k.angle for k in kps], float), np.array([k.size for k in kps], float) / s,
                    detector != "sift")


def descriptor_distance(da: np.ndarray, db: np.ndarray, binary: bool) -> np.ndarray:
    """Row-wise distance between two (M, D) descriptor arrays: Hamming for binary, L2 otherwise."""
    if binary:
        return np.unpackbits(np.bitwise_xor(da, db), axis=1).sum(1).astype(float)
    return np.linalg.norm(da.astype(np.float32) - db.astype(np.float32), axis=1)


def ratio_matches(fa: Features, fb: Features, ratio: float = 0.75, allowed: tuple | None = None) -> np.ndarray:
    """Nearest-neighbour matches of a's keypoints in b passing Lowe's ratio test.

    Parameters
    ----------
    fa, fb : Features
    ratio : float
        A match is kept when its distance is below ``ratio`` times the second-best distance.
    allowed : (qa, tb) pair of int arrays, optional
        Only these keypoint pairs may match (OpenCV's matcher under a mask). A keypoint with a
        single allowed candidate passes the test.

    Returns
    -------
    (M, 2) int ndarray
        Index in ``fa``, index in ``fb``; not checked for mutuality.
    """
    if not 0 < ratio < 1:
        raise InputError(f"ratio: expected a value in (0, 1), got {ratio}")
    if fa.desc is None or fb.desc is None or len(fa) == 0 or len(fb) == 0:
        return np.zeros((0, 2), int)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING if fa.binary else cv2.NORM_L2)
    if allowed is None:
        if len(fa) < 2 or len(fb) < 2:
            return np.zeros((0, 2), int)
        knn = matcher.knnMatch(fa.desc, fb.desc, k=2)
        out = [(m[0].queryIdx, m[0].trainIdx) for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    else:
        mask = np.zeros((len(fa), len(fb)), np.uint8)
        mask[allowed[0], allowed[1]] = 1
        out = [(m[0].queryIdx, m[0].trainIdx) for m in matcher.knnMatch(fa.desc, fb.desc, k=2, mask=mask)
               if len(m) == 1 or (len(m) == 2 and m[0].distance < ratio * m[1].distance)]
    return np.array(out, int).reshape(-1, 2)


__all__ = ["DETECTORS", "Features", "descriptor_distance", "detect", "ratio_matches"]
