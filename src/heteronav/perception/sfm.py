"""Two-view structure from motion (thesis 3.1.3 b): features, five-point essential matrix in
RANSAC, relative pose, triangulation and bundle adjustment.

Frames: camera ``k`` has ``x_cam = R_k X + t_k`` (``camera_from_world``); the first camera is the
world (``R_0 = I``, ``t_0 = 0``) and the baseline has unit length (two views fix no scale).
Bundle adjustment refines the second camera (rotation vector and translation, the translation
kept on the unit sphere by the parametrisation) and every point, minimising the pixel
reprojection error with :func:`scipy.optimize.least_squares` on a sparse Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from heteronav.checks import as_array
from heteronav.errors import InputError
from heteronav.perception.features import detect, ratio_matches

#: Fewest inlier correspondences of a usable pair.
MIN_PAIR_INLIERS = 30


@dataclass(frozen=True)
class TwoViewResult:
    """A reconstructed pair.

    Attributes
    ----------
    R, t : (3, 3), (3,) ndarray
        ``camera1_from_camera0`` rotation and unit translation.
    points : (N, 3) ndarray
        Triangulated points in camera 0's frame (baseline = 1).
    uv0, uv1 : (N, 2) ndarray
        Their pixels in each image.
    colours : (N, 3) uint8 ndarray
        RGB of each point in image 0.
    n_matches, n_inliers : int
    reproj_before_px, reproj_after_px : float
        Mean reprojection error before and after bundle adjustment [px].
    """

    R: np.ndarray
    t: np.ndarray
    points: np.ndarray
    uv0: np.ndarray
    uv1: np.ndarray
    colours: np.ndarray
    n_matches: int
    n_inliers: int
    reproj_before_px: float
    reproj_after_px: float


def match_features(img0: np.ndarray, img1: np.ndarray, ratio: float = 0.8, max_features: int = 8000):
    """SIFT keypoints + ratio test (:mod:`heteronav.perception.features`): (M, 2) matched pixels in each image."""
    f0 = detect(img0, detector="sift", max_features=max_features)
    f1 = detect(img1, detector="sift", max_features=max_features)
    m = ratio_matches(f0, f1, ratio)
    return f0.uv[m[:, 0]].reshape(-1, 2), f1.uv[m[:, 1]].reshape(-1, 2)


def triangulate(K0, K1, R, t, uv0, uv1) -> np.ndarray:
    """(N, 3) points in camera 0's frame from pixels in two views (linear, OpenCV)."""
    P0 = K0 @ np.c_[np.eye(3), np.zeros(3)]
    P1 = K1 @ np.c_[R, t]
    X = cv2.triangulatePoints(P0, P1, uv0.T.astype(float), uv1.T.astype(float))
    return (X[:3] / X[3]).T


def _project(K, R, t, X):
    p = (X @ R.T + t) @ K.T
    return p[:, :2] / p[:, 2:3]


def _unit_t(params: np.ndarray) -> np.ndarray:
    """Unit translation from spherical angles (theta, phi)."""
    th, ph = params
    return np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])


def bundle_adjust(K0, K1, R, t, X, uv0, uv1, max_nfev: int = 50):
    """Refine camera 1 (rotation vector, unit translation) and the points; sparse-Jacobian least squares.

    Returns
    -------
    R, t, X, per-observation errors [px] (2N,)
    """
    n = len(X)
    t = t / np.linalg.norm(t)
    th, ph = np.arccos(np.clip(t[2], -1, 1)), np.arctan2(t[1], t[0])
    x0 = np.r_[Rotation.from_matrix(R).as_rotvec(), th, ph, X.ravel()]

    def residuals(x):
        Rk = Rotation.from_rotvec(x[:3]).as_matrix()
        tk = _unit_t(x[3:5])
        P = x[5:].reshape(n, 3)
        r0 = _project(K0, np.eye(3), np.zeros(3), P) - uv0
        r1 = _project(K1, Rk, tk, P) - uv1
        return np.concatenate([r0.ravel(), r1.ravel()])

    S = lil_matrix((4 * n, 5 + 3 * n), dtype=np.uint8)
    idx = np.arange(n)
    for c in range(3):
        S[2 * idx, 5 + 3 * idx + c] = 1
        S[2 * idx + 1, 5 + 3 * idx + c] = 1
        S[2 * n + 2 * idx, 5 + 3 * idx + c] = 1
        S[2 * n + 2 * idx + 1, 5 + 3 * idx + c] = 1
    S[2 * n:, :5] = 1
    res = least_squares(residuals, x0, jac_sparsity=S, method="trf", loss="huber", f_scale=2.0, x_scale="jac",
                        max_nfev=max_nfev)
    x = res.x
    r = residuals(x).reshape(-1, 2)
    return (Rotation.from_rotvec(x[:3]).as_matrix(), _unit_t(x[3:5]), x[5:].reshape(n, 3),
            np.linalg.norm(r, axis=1))


def two_view(img0: np.ndarray, img1: np.ndarray, K0, K1=None, *, ransac_px: float = 1.0, rng=None,
             refine: bool = True) -> TwoViewResult:
    """Reconstruct a calibrated image pair.

    Parameters
    ----------
    img0, img1 : (H, W, 3) uint8 ndarray
        RGB images (undistorted).
    K0, K1 : (3, 3) array_like
        Intrinsics (K1 defaults to K0).
    ransac_px : float
        RANSAC threshold of the essential matrix [px].
    rng : Generator or int, optional
        Seeds OpenCV's RANSAC.
    refine : bool
        Run bundle adjustment.

    Raises
    ------
    InputError
        If the pair has fewer than :data:`MIN_PAIR_INLIERS` inliers.
    """
    K0 = as_array("K0", K0, (3, 3))
    K1 = K0 if K1 is None else as_array("K1", K1, (3, 3))
    uv0, uv1 = match_features(img0, img1)
    if len(uv0) < MIN_PAIR_INLIERS:
        raise InputError(f"images: only {len(uv0)} feature matches (need {MIN_PAIR_INLIERS})")
    cv2.setRNGSeed(int(np.random.default_rng(rng).integers(0, 2 ** 31 - 1)))
    # one camera matrix for the five-point solver: normalise both images' pixels by their own K
    n0 = cv2.undistortPoints(uv0.reshape(-1, 1, 2), K0, None).reshape(-1, 2)
    n1 = cv2.undistortPoints(uv1.reshape(-1, 1, 2), K1, None).reshape(-1, 2)
    f = 0.5 * (K0[0, 0] + K1[1, 1])
    try:
        E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=ransac_px / f)
    except cv2.error:
        raise InputError("images: the five-point solver failed on these matches (degenerate pair)") from None
    if E is None:
        raise InputError("images: no essential matrix found")
    E = E[:3]
    n_in, R, t, mask2 = cv2.recoverPose(E, n0, n1, np.eye(3), mask=mask)
    inl = mask2.ravel() > 0
    if inl.sum() < MIN_PAIR_INLIERS:
        raise InputError(f"images: only {int(inl.sum())} inliers after recoverPose (need {MIN_PAIR_INLIERS})")
    t = t.ravel() / np.linalg.norm(t)
    u0, u1 = uv0[inl], uv1[inl]
    X = triangulate(K0, K1, R, t, u0, u1)
    front = (X[:, 2] > 0) & ((X @ R.T + t)[:, 2] > 0)
    X, u0, u1 = X[front], u0[front], u1[front]
    e0 = np.r_[np.linalg.norm(_project(K0, np.eye(3), np.zeros(3), X) - u0, axis=1),
               np.linalg.norm(_project(K1, R, t, X) - u1, axis=1)]
    before = float(e0.mean())
    after = before
    if refine and len(X) >= MIN_PAIR_INLIERS:
        R, t, X, e1 = bundle_adjust(K0, K1, R, t, X, u0, u1)
        after = float(e1.mean())
    px = np.clip(np.round(u0).astype(int), 0, [img0.shape[1] - 1, img0.shape[0] - 1])
    colours = img0[px[:, 1], px[:, 0]] if img0.ndim == 3 else np.repeat(img0[px[:, 1], px[:, 0], None], 3, 1)
    return TwoViewResult(R, t, X, u0, u1, colours.astype(np.uint8), len(uv0), int(inl.sum()), before, after)


def rotation_error_deg(R_est, R_true) -> float:
    """Angle of ``R_est R_true^T`` [deg]."""
    c = (np.trace(np.asarray(R_est) @ np.asarray(R_true).T) - 1) / 2
    return float(np.rad2deg(np.arccos(np.clip(c, -1, 1))))


def direction_error_deg(t_est, t_true) -> float:
    """Angle between two translation directions [deg]."""
    a, b = np.asarray(t_est, float), np.asarray(t_true, float)
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.rad2deg(np.arccos(np.clip(c, -1, 1))))


def relative_pose(R0, t0, R1, t1):
    """``camera1_from_camera0`` of two ``camera_from_world`` poses."""
    R = R1 @ R0.T
    return R, t1 - R @ t0


def ply_text(points: np.ndarray, colours: np.ndarray) -> str:
    """ASCII PLY of (N, 3) points with (N, 3) uint8 RGB colours."""
    head = ["ply", "format ascii 1.0", f"element vertex {len(points)}", "property float x", "property float y",
            "property float z", "property uchar red", "property uchar green", "property uchar blue", "end_header"]
    body = [f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {c[0]} {c[1]} {c[2]}" for p, c in zip(points, colours)]
    return "\n".join(head + body) + "\n"


def read_temple_par(path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Middlebury ``*_par.txt``: ``name k11..k33 r11..r33 t1 t2 t3`` -> {name: (K, R, t)}."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise InputError(f"calib: no such file {str(p)!r}")
    try:
        lines = p.read_text(encoding="utf-8").split("\n")
    except UnicodeDecodeError:
        raise InputError(f"calib: {p.name} is not UTF-8 text") from None
    out = {}
    for k, line in enumerate(lines[1:], start=2):
        f = line.split()
        if not f:
            continue
        if len(f) != 22:
            raise InputError(f"calib: line {k}: expected 22 fields (name, K, R, t), got {len(f)}")
        try:
            v = np.array([float(x) for x in f[1:]])
        except ValueError:
            raise InputError(f"calib: line {k}: not a number") from None
        out[f[0]] = (v[:9].reshape(3, 3), v[9:18].reshape(3, 3), v[18:21])
    return out


__all__ = ["MIN_PAIR_INLIERS", "TwoViewResult", "bundle_adjust", "direction_error_deg", "match_features", "ply_text",
           "read_temple_par", "relative_pose", "rotation_error_deg", "triangulate", "two_view"]
