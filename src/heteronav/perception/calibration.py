"""Camera calibration by the Direct Linear Transform (thesis 3.1.3 a).

From N >= 6 known 3-D points ``X`` (world) and their pixels ``uv``, each point gives two rows of
the (2N, 12) matrix ``Q`` (thesis eq. after 3.13)::

    [X Y Z 1 0 0 0 0 -uX -uY -uZ -u]
    [0 0 0 0 X Y Z 1 -vX -vY -vZ -v]

and ``Q m = 0`` is solved in the least-squares sense as the right singular vector of ``Q`` with the
smallest singular value (``m`` = the 12 entries of the 3x4 projection ``M``). Points and pixels are
first normalised (Hartley: centroid to the origin, mean distance sqrt(3) / sqrt(2)), which the thesis
does not do but which makes the SVD well conditioned. ``M = K [R | t]`` is then split by an RQ
decomposition of its left 3x3 block, with the signs fixed so that ``fx, fy > 0`` and ``det R = +1``
(the thesis mentions "SVD then QR"; RQ is the QR of the reversed, transposed matrix).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import rq

from heteronav.checks import as_array, finite
from heteronav.errors import InputError

#: Fewest points of the DLT (11 unknowns, 2 equations per point).
DLT_MIN_POINTS = 6
#: Largest coordinate magnitudes accepted: beyond them the normal equations overflow.
MAX_ABS_WORLD = 1e12
MAX_ABS_PX = 1e7


def _normaliser(p: np.ndarray) -> np.ndarray:
    d = p.shape[1]
    c = p.mean(0)
    s = np.sqrt(d) / max(np.mean(np.linalg.norm(p - c, axis=1)), 1e-300)
    T = np.eye(d + 1)
    T[:d, :d] *= s
    T[:d, d] = -s * c
    return T


def dlt_matrix(points_world, uv) -> np.ndarray:
    """The (2N, 12) matrix Q of the DLT (unnormalised, exactly as in the thesis)."""
    X = np.asarray(points_world, float)
    x = np.asarray(uv, float)
    n = len(X)
    Q = np.zeros((2 * n, 12))
    Xh = np.c_[X, np.ones(n)]
    Q[0::2, 0:4] = Xh
    Q[0::2, 8:12] = -x[:, :1] * Xh
    Q[1::2, 4:8] = Xh
    Q[1::2, 8:12] = -x[:, 1:2] * Xh
    return Q


def dlt_projection(points_world, uv, normalise: bool = True) -> np.ndarray:
    """Estimate the (3, 4) projection matrix M (scaled so that ``||M[2, :3]|| = 1``) by the DLT.

    Parameters
    ----------
    points_world : (N, 3) array_like
        Known world points [any length unit], N >= 6, not all coplanar.
    uv : (N, 2) array_like
        Their pixels (u, v) = (col, row).
    normalise : bool
        Hartley normalisation of both point sets (recommended).

    Returns
    -------
    (3, 4) ndarray

    Raises
    ------
    InputError
        For fewer than 6 points, mismatched lengths, NaN, or a degenerate (e.g. planar) set.

    Examples
    --------
    >>> K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    >>> X = np.array([[0, 0, 5], [1, 0, 6], [0, 1, 5.5], [1, 1, 7], [-1, 0.5, 6], [0.3, -1, 5.2]])
    >>> p = X @ K.T
    >>> M = dlt_projection(X, p[:, :2] / p[:, 2:])
    >>> np.allclose(M, np.c_[K, np.zeros(3)], atol=1e-6)   # camera at the origin: M = K [I | 0]
    True
    """
    X = as_array("points_world", points_world, (None, 3))
    x = as_array("uv", uv, (None, 2))
    finite("points_world", X)
    finite("uv", x)
    for name, arr, limit in (("points_world", X, MAX_ABS_WORLD), ("uv", x, MAX_ABS_PX)):
        if arr.size and np.abs(arr).max() > limit:
            raise InputError(f"{name}: a coordinate of magnitude {np.abs(arr).max():.3g} exceeds {limit:g}; "
                             f"rescale the units")
    if len(X) != len(x):
        raise InputError(f"uv: expected {len(X)} pixels (one per world point), got {len(x)}")
    if len(X) < DLT_MIN_POINTS:
        raise InputError(f"points_world: the DLT needs at least {DLT_MIN_POINTS} points, got {len(X)}")
    if np.linalg.matrix_rank(X - X.mean(0), tol=1e-9 * max(np.abs(X).max(), 1.0)) < 3:
        raise InputError("points_world: the points are coplanar (or collinear); the DLT needs a 3-D set")
    if normalise:
        T3, T2 = _normaliser(X), _normaliser(x)
        Xn = (np.c_[X, np.ones(len(X))] @ T3.T)[:, :3]
        xn = (np.c_[x, np.ones(len(x))] @ T2.T)[:, :2]
    else:
        T3, T2, Xn, xn = np.eye(4), np.eye(3), X, x
    try:
        _, s, Vt = np.linalg.svd(dlt_matrix(Xn, xn))
        M = Vt[-1].reshape(3, 4)
        M = np.linalg.inv(T2) @ M @ T3
    except np.linalg.LinAlgError:
        raise InputError("points_world: degenerate point set; the DLT has no solution") from None
    scale = np.linalg.norm(M[2, :3])
    if not np.all(np.isfinite(M)) or not np.isfinite(scale) or scale == 0:
        raise InputError("points_world: degenerate point set; the DLT has no solution")
    M = M / scale
    # points in front of the camera: positive depth for the majority
    depth = np.c_[X, np.ones(len(X))] @ M[2]
    if np.median(depth) < 0:
        M = -M
    return M


def decompose_projection(M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``M = s K [R | t]`` into K (fx, fy > 0, K[2, 2] = 1), a proper rotation R and t.

    Returns
    -------
    K : (3, 3) ndarray
    R : (3, 3) ndarray
        ``camera_from_world`` rotation, det +1.
    t : (3,) ndarray
        ``camera_from_world`` translation (same unit as the world points).
    """
    M = as_array("M", M, (3, 4))
    A = M[:, :3]
    if np.linalg.det(A) < 0:  # M is only defined up to sign: pick the one with a proper rotation
        M = -M
        A = -A
    K, R = rq(A)
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R  # make the diagonal of K positive (D D = I)
    if np.linalg.det(R) < 0:
        R = -R
        K = -K
    t = np.linalg.solve(K, M[:, 3])
    scale = K[2, 2]
    return K / scale, R, t


def reprojection_errors(M, points_world, uv) -> np.ndarray:
    """(N,) pixel distances between ``uv`` and the projections of ``points_world`` by M."""
    p = np.c_[np.asarray(points_world, float), np.ones(len(points_world))] @ np.asarray(M, float).T
    return np.linalg.norm(p[:, :2] / p[:, 2:3] - np.asarray(uv, float), axis=1)


@dataclass(frozen=True)
class DLTResult:
    """A DLT calibration: M, its factors, and the reprojection error [px]."""

    M: np.ndarray
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    rms_px: float
    max_px: float
    n_points: int

    @property
    def camera_centre(self) -> np.ndarray:
        """Camera centre in the world frame, ``-R^T t``."""
        return -self.R.T @ self.t

    def to_dict(self) -> dict:
        return {"M": self.M.tolist(), "K": self.K.tolist(), "R_camera_world": self.R.tolist(),
                "t_camera_world": self.t.tolist(), "camera_centre_world": self.camera_centre.tolist(),
                "fx": float(self.K[0, 0]), "fy": float(self.K[1, 1]), "skew": float(self.K[0, 1]),
                "cx": float(self.K[0, 2]), "cy": float(self.K[1, 2]),
                "rms_px": self.rms_px, "max_px": self.max_px, "n_points": self.n_points}


def calibrate_dlt(points_world, uv, normalise: bool = True) -> DLTResult:
    """DLT calibration from known 3-D / 2-D correspondences (see :func:`dlt_projection`)."""
    M = dlt_projection(points_world, uv, normalise)
    K, R, t = decompose_projection(M)
    e = reprojection_errors(M, points_world, uv)
    return DLTResult(M, K, R, t, float(np.sqrt(np.mean(e ** 2))), float(e.max()), len(e))


def _points_rows(p: Path, cols: tuple[str, ...]) -> list[list[float]]:
    with open(p, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in cols if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"points: {p.name} lacks column(s) {', '.join(missing)} (header X,Y,Z,u,v)")
        rows = []
        for line, row in enumerate(reader, start=2):
            vals = []
            for c in cols:
                try:
                    v = float(row[c])
                except (TypeError, ValueError):
                    raise InputError(f"points: line {line}, column {c}: not a number ({row[c]!r})") from None
                if not np.isfinite(v):
                    raise InputError(f"points: line {line}, column {c}: {row[c]} is not finite")
                vals.append(v)
            rows.append(vals)
    return rows


def read_points_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``X,Y,Z,u,v`` rows (a header line with those names) from a CSV file.

    Raises
    ------
    InputError
        Missing file or column, or a non-numeric / non-finite value (naming the line).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"points: no such file {str(p)!r}")
    cols = ("X", "Y", "Z", "u", "v")
    try:
        p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"points: {p.name} is not UTF-8 text") from None
    try:
        rows = _points_rows(p, cols)
    except csv.Error as exc:
        raise InputError(f"points: {p.name} is not a readable CSV ({exc})") from None
    a = np.array(rows, float).reshape(-1, 5)
    return a[:, :3], a[:, 3:]


__all__ = ["DLTResult", "DLT_MIN_POINTS", "calibrate_dlt", "decompose_projection", "dlt_matrix", "dlt_projection",
           "read_points_csv", "reprojection_errors"]


# ------------------------------------------------------------------------------------------------
# checkerboard calibration (OpenCV)


@dataclass(frozen=True)
class CheckerboardResult:
    """OpenCV checkerboard calibration.

    Attributes
    ----------
    K : (3, 3) ndarray
    dist : (5,) ndarray
        (k1, k2, p1, p2, k3).
    rms_px : float
        OpenCV's RMS reprojection error [px].
    used : tuple of int
        Indices of the images whose board was found.
    rejected : tuple of int
        Indices of the images without a detected board.
    """

    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    used: tuple[int, ...]
    rejected: tuple[int, ...]


def checkerboard_object_points(pattern: tuple[int, int], square_m: float) -> np.ndarray:
    """(cols * rows, 3) board-frame corners [m] on z = 0, in OpenCV's detection order (row by row)."""
    cols, rows = pattern
    g = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float64) * square_m
    return np.c_[g, np.zeros(len(g))]


def calibrate_checkerboard(images, pattern: tuple[int, int], square_m: float,
                           fix_distortion: bool = False) -> CheckerboardResult:
    """Calibrate a camera from views of a checkerboard.

    Parameters
    ----------
    images : list of (H, W, 3) or (H, W) uint8 ndarray
    pattern : (int, int)
        Inner corners per row and per column, e.g. (7, 5) for an 8 x 6 board.
    square_m : float
        Side of one square [m].
    fix_distortion : bool
        Estimate no lens distortion (for a known pinhole camera).

    Raises
    ------
    InputError
        If fewer than 3 views show the board, or the images differ in size.
    """
    import cv2

    from heteronav.checks import positive

    positive("square_m", square_m)
    obj = checkerboard_object_points(pattern, square_m).astype(np.float32)
    objs, imgs_pts, used, rejected = [], [], [], []
    size = None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for k, img in enumerate(images):
        g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        if size is None:
            size = g.shape[::-1]
        elif g.shape[::-1] != size:
            raise InputError(f"images: image {k} is {g.shape[1]}x{g.shape[0]}, expected {size[0]}x{size[1]}")
        ok, corners = cv2.findChessboardCorners(g, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            rejected.append(k)
            continue
        corners = cv2.cornerSubPix(g, corners, (5, 5), (-1, -1), crit)
        objs.append(obj)
        imgs_pts.append(corners)
        used.append(k)
    if len(used) < 3:
        raise InputError(f"images: the board was found in {len(used)} view(s); calibration needs at least 3")
    flags = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 if fix_distortion else 0
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs_pts, size, None, None, flags=flags)
    return CheckerboardResult(K, np.asarray(dist, float).ravel()[:5], float(rms), tuple(used), tuple(rejected))


__all__ += ["CheckerboardResult", "calibrate_checkerboard", "checkerboard_object_points"]
