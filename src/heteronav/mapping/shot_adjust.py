"""Bundle adjustment of one moving camera's shots: feature tracks + telemetry priors -> poses.

Motion stereo (:mod:`heteronav.mapping.motion_stereo`) places each pair by its reference shot's
telemetry. Each shot's GPS error (2 cm in the lab) then moves that pair's whole patch of ground
sideways, and each pair's telemetry baseline sets its depth scale (a few per cent). Overlapping
pairs see the same hazards at different places: the map's hazard rims smear, one side missed, the
other a false alarm. This module adjusts all shots at once so that they agree with the images:

- **tracks**: every pair's essential-matrix inliers are joined into tracks over the shots
  (:class:`heteronav.mapping.graph.UnionFind` over (shot, keypoint)); a track that lands twice in
  one shot is dropped;
- **unknowns**: per shot a world-frame rotation correction ``d`` (``R = exp([d]) R_telemetry``) and
  the camera centre ``c`` [m]; per track its world point ``X`` [m];
- **residuals**: reprojection errors in normalised (undistorted) image coordinates times the focal
  length, over ``sigma_px``; the telemetry as priors, ``(c - c_tel) / (gps, gps, altitude sigma)``
  and ``d / attitude sigma``. Soft-L1 loss at 3 sigmas (a track joined across a wrong match must
  not bend the block).

The features fix the shots relative to each other (a rigid block: tracks seen from three or more
shots tie the baselines' lengths to each other); the block's position, rotation and scale stay
the telemetry's mean, which averages the GPS error over all shots instead of taking one shot's.
What the telemetry's mean leaves, an absolute reference fixes: :func:`level_block` (a stated level
ground: the common tilt), :func:`marker_scale` (a marker of known size: the scale) and
:func:`control_block` (ground control points: shift, rotation and scale).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.pose import Pose
from heteronav.mapping.frames import TelemetrySigma
from heteronav.mapping.graph import UnionFind


@dataclass(frozen=True)
class ShotAdjustment:
    """Result of :func:`adjust_shots`.

    Attributes
    ----------
    poses : list of Pose
        Adjusted ``world_from_camera`` of every shot (the telemetry's for shots in no track).
    tracks, observations : int
        Tracks and observations used.
    rms_before_px, rms_after_px : float
        RMS reprojection error of the observations with the telemetry poses (points triangulated
        from them) and after the adjustment [px].
    centre_shift_m : (S,) ndarray
        How far each shot's centre moved from its telemetry [m].
    seconds : float
        Wall time of the adjustment (set by the caller that times it, else NaN).
    parts : int
        Connected parts of the block (shots joined by shared tracks); each part's scale comes from
        its own shots' telemetry, so with more than one the parts do not share one scale error.
    points : (T, 3) ndarray
        The adjusted tracks' world points (ENU) [m], in the same frame as ``poses`` (what
        :func:`level_block` fits the ground plane to); empty when nothing was adjusted.
    """

    poses: list
    tracks: int
    observations: int
    rms_before_px: float
    rms_after_px: float
    centre_shift_m: np.ndarray
    seconds: float = float("nan")
    parts: int = 0
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False, compare=False)

    def to_dict(self) -> dict:
        return {"seconds": None if not np.isfinite(self.seconds) else round(float(self.seconds), 3),
                "tracks": self.tracks, "observations": self.observations,
                "rms_before_px": round(float(self.rms_before_px), 4), "rms_after_px": round(float(self.rms_after_px), 4),
                "centre_shift_m_max": round(float(np.max(self.centre_shift_m, initial=0.0)), 5),
                "centre_shift_m_mean": round(float(np.mean(self.centre_shift_m)) if len(self.centre_shift_m) else 0.0, 5),
                "parts": int(self.parts)}


def build_tracks(n_keypoints: list[int], matches: list[tuple[int, int, np.ndarray, np.ndarray]]):
    """Tracks from pairwise keypoint matches.

    Parameters
    ----------
    n_keypoints : list of int
        Keypoints per shot.
    matches : list of (i, j, idx_i, idx_j)
        Shots ``i``, ``j`` and the indices of their matched keypoints (equal lengths).

    Returns
    -------
    track : (O,) int ndarray
        Track id of each observation (0 .. T-1).
    shot : (O,) int ndarray
    keypoint : (O,) int ndarray
        Index of the keypoint in its shot.

    Tracks that would hold two keypoints of one shot (a wrong match somewhere) are left out.
    """
    offs = np.r_[0, np.cumsum(n_keypoints)].astype(int)
    uf = UnionFind(int(offs[-1]))
    used = np.zeros(int(offs[-1]), bool)
    for i, j, a, b in matches:
        a, b = np.asarray(a, int), np.asarray(b, int)
        if len(a) != len(b):
            raise InputError("matches: expected equal numbers of keypoint indices in both shots")
        for ga, gb in zip(offs[i] + a, offs[j] + b):
            uf.union(int(ga), int(gb))
        used[offs[i] + a] = True
        used[offs[j] + b] = True
    g = np.flatnonzero(used)
    if len(g) == 0:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0, int)
    root = np.array([uf.find(int(k)) for k in g])
    shot = np.searchsorted(offs, g, side="right") - 1
    _, tid = np.unique(root, return_inverse=True)
    # drop tracks with two keypoints in one shot
    key = tid * (len(n_keypoints) + 1) + shot
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    bad_tracks = np.unique(tid[first[counts > 1]])
    ok = ~np.isin(tid, bad_tracks)
    tid, shot, g = tid[ok], shot[ok], g[ok]
    _, tid = np.unique(tid, return_inverse=True)
    return tid.astype(int), shot.astype(int), (g - offs[shot]).astype(int)


def _triangulate(C: np.ndarray, D: np.ndarray, track: np.ndarray, n_tracks: int) -> np.ndarray:
    """Least-squares intersection of each track's rays ``C + s D`` (unit D): (T, 3) points."""
    A = np.zeros((n_tracks, 3, 3))
    b = np.zeros((n_tracks, 3))
    P = np.eye(3)[None] - D[:, :, None] * D[:, None, :]
    np.add.at(A, track, P)
    np.add.at(b, track, np.einsum("oij,oj->oi", P, C))
    A += 1e-9 * np.eye(3)[None]
    return np.linalg.solve(A, b[..., None])[..., 0]


def adjust_shots(poses: list[Pose], track: np.ndarray, shot: np.ndarray, xy_norm: np.ndarray, focal_px: float,
                 sigma: TelemetrySigma, *, sigma_px: float = 0.5, max_tracks: int = 4000, rng=None,
                 trim_px: float = 2.0, fit_rotation: bool = False) -> ShotAdjustment:
    """Adjust every shot's centre to its feature tracks, its rotation held, the telemetry as priors.

    The rotations come in already made consistent by the features
    (:func:`heteronav.mapping.motion_stereo.average_rotations`). With them held, every observation
    ``x`` of track point ``X`` from shot centre ``c`` says that ``X - c`` is parallel to the ray
    ``r = R [x, y, 1]``: ``r_hat x (X - c) = 0``, linear in the unknowns. Weighted by
    ``f / |X0 - c0|`` (distances from a first triangulation) each residual is the reprojection
    error in pixels to first order. With the priors ``(c - c_tel) / (gps, gps, altitude sigma)``
    this is one sparse linear least-squares problem (normal equations, a direct solve); then
    observations beyond ``trim_px`` are dropped and it is solved once more.

    Parameters
    ----------
    poses : list of Pose, length S
        ``world_from_camera`` of each shot (OpenCV camera axes, ENU world) [m]: telemetry centres,
        rotations as they are to be used.
    track, shot : (O,) int ndarray
        Track id and shot of each observation (:func:`build_tracks`).
    xy_norm : (O, 2) ndarray
        Each observation in normalised, undistorted image coordinates (``x / z``, ``y / z``).
    focal_px : float
        Focal length [px] (turns normalised residuals into pixels).
    sigma : TelemetrySigma
        The telemetry's stated errors (the priors on the centres).
    sigma_px : float
        Error of a tracked feature [px].
    max_tracks : int
        Most tracks used (those seen in the most shots first, random among equals).
    rng : Generator or int, optional
        For the subsample.
    trim_px : float
        Observations whose reprojection error exceeds this after the first solve are dropped [px].
    fit_rotation : bool
        Also fit a small rotation of the whole block to the telemetry centres (with the prior
        ``attitude sigma / sqrt(S)``, the uncertainty of the rotations' common part), from the
        altitudes of the adjusted centres (default False: on six lab layouts it helped on one and
        hurt on three, hazard recall 0.913 -> 0.951 on layout 0 but 0.973 -> 0.931 on layout 2;
        with 1 cm altitude noise over a 1 m block the tilt it sees is mostly noise).

    Returns
    -------
    ShotAdjustment
        The poses unchanged (NaN errors) when fewer than 10 tracks are usable.
    """
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    S = len(poses)
    track, shot = np.asarray(track, int), np.asarray(shot, int)
    xy = np.asarray(xy_norm, float).reshape(-1, 2)
    if not (len(track) == len(shot) == len(xy)):
        raise InputError("track: expected one track id, shot and point per observation")
    nothing = ShotAdjustment(list(poses), 0, 0, float("nan"), float("nan"), np.zeros(S))
    if len(track) == 0 or S < 2:
        return nothing
    gen = np.random.default_rng(rng)
    T0 = int(track.max()) + 1
    length = np.bincount(track, minlength=T0)
    order = np.lexsort((gen.random(T0), -length))
    keep_t = order[length[order] >= 2][: int(max_tracks)]
    if len(keep_t) < 10:
        return nothing
    remap = np.full(T0, -1)
    remap[keep_t] = np.arange(len(keep_t))
    m = remap[track] >= 0
    track, shot, xy = remap[track[m]], shot[m], xy[m]
    T = len(keep_t)
    R = np.array([p.rotation for p in poses], float)
    c0 = np.array([p.translation for p in poses], float)
    ray = np.einsum("oij,oj->oi", R[shot], np.c_[xy, np.ones(len(xy))])
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    X0 = _triangulate(c0[shot], ray, track, T)
    sig_c = np.array([max(sigma.gps_sigma_m, 1e-4), max(sigma.gps_sigma_m, 1e-4), max(sigma.altitude_sigma_m, 1e-4)])
    f = float(focal_px)

    def reproj_px(c, X, tr, sh, q):
        v = np.einsum("oji,oj->oi", R[sh], X[tr] - c[sh])
        z = np.where(np.abs(v[:, 2]) > 1e-9, v[:, 2], 1e-9)
        return f * np.linalg.norm(v[:, :2] / z[:, None] - q, axis=1)

    def solve(tr, sh, rr, dist):
        O = len(tr)
        w = f / (np.maximum(dist, 1e-6) * sigma_px)
        # r x (X - c) = [r]_x X - [r]_x c ; rows 3 o + a
        skew = np.zeros((O, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2] = -rr[:, 2], rr[:, 1]
        skew[:, 1, 0], skew[:, 1, 2] = rr[:, 2], -rr[:, 0]
        skew[:, 2, 0], skew[:, 2, 1] = -rr[:, 1], rr[:, 0]
        skew *= w[:, None, None]
        rows = np.repeat(3 * np.arange(O)[:, None] + np.arange(3)[None], 3, axis=1).reshape(O, 3, 3)
        colsX = 3 * S + 3 * tr[:, None, None] + np.arange(3)[None, None]
        colsC = 3 * sh[:, None, None] + np.arange(3)[None, None]
        colsX = np.broadcast_to(colsX, (O, 3, 3))
        colsC = np.broadcast_to(colsC, (O, 3, 3))
        n_par = 3 * S + 3 * T
        A = sparse.csr_matrix((np.r_[skew.ravel(), -skew.ravel(), 1.0 / np.tile(sig_c, S)],
                               (np.r_[rows.ravel(), rows.ravel(), 3 * O + np.arange(3 * S)],
                                np.r_[colsX.ravel(), colsC.ravel(), np.arange(3 * S)])),
                              shape=(3 * O + 3 * S, n_par))
        b = np.r_[np.zeros(3 * O), (c0 / sig_c).ravel()]
        N = (A.T @ A).tocsc()
        N = N + sparse.identity(n_par, format="csc") * (1e-9 * float(N.diagonal().mean()))
        x = spsolve(N, A.T @ b)
        return x[: 3 * S].reshape(S, 3), x[3 * S:].reshape(T, 3)

    dist = np.linalg.norm(X0[track] - c0[shot], axis=1)
    before = float(np.sqrt(np.mean(reproj_px(c0, X0, track, shot, xy) ** 2)))
    c, X = solve(track, shot, ray, dist)
    e = reproj_px(c, X, track, shot, xy)
    keep = e <= max(float(trim_px), 1e-3)
    keep &= np.bincount(track[keep], minlength=T)[track] >= 2  # a track needs two rays left
    if keep.sum() < len(keep) and keep.sum() >= 20:
        dist = dist[keep]  # the first triangulation's distances: the solution's are biased short
        track, shot, xy, ray = track[keep], shot[keep], xy[keep], ray[keep]
        live, track = np.unique(track, return_inverse=True)
        T = len(live)
        c, X = solve(track, shot, ray, dist)
        e = reproj_px(c, X, track, shot, xy)
    seen = np.zeros(S, bool)
    seen[shot] = True
    # the linear residual shrinks with the block (X = c solves it), which biases the solution toward a
    # smaller block: its scale and position are refitted to the telemetry centres (weighted least squares),
    # for each connected part of the block on its own: parts that share no track have independent scales
    # (a part of two shots has only its telemetry baseline to take a scale from; one refit for all the
    # parts halved the cross-line baselines of a field crop whose pairs were disjoint, 3.8 m off)
    c, X = c.copy(), X.copy()
    parts = _connected_parts(S, track, shot)
    for part in parts:
        idx = np.asarray(part)
        tr_in = np.unique(track[np.isin(shot, idx)])
        c[idx], X[tr_in] = _rescale_to_priors(c[idx], X[tr_in], c0[idx], sig_c, np.ones(len(idx), bool))
    if fit_rotation:
        sig_rot = np.deg2rad(max(sigma.attitude_sigma_deg, 1e-3)) / np.sqrt(max(int(seen.sum()), 1))
        c, X, Q = _similarity_to_priors(c, X, c0, sig_c, seen, sig_rot)
        R = np.einsum("ij,sjk->sik", Q, R)
    after = float(np.sqrt(np.mean(reproj_px(c, X, track, shot, xy) ** 2)))
    out = [Pose(R[k], c[k], p.to_frame, p.from_frame) if seen[k] else p for k, p in enumerate(poses)]
    shift = np.where(seen, np.linalg.norm(c - c0, axis=1), 0.0)
    return ShotAdjustment(out, T, len(track), before, after, shift, parts=len(parts), points=X)


def _similarity_to_priors(c, X, c0, sig_c, seen, sig_rot):
    """A small similarity ``(1 + ds) Q (c - m) + m + t``, ``Q = exp([w])``, of the block nearest the priors
    ``c0`` (per-axis sigmas ``sig_c``) with the prior ``w ~ N(0, sig_rot^2)``; linearised in ``ds, w, t``
    about the block's mean ``m``. Returns the moved centres, points and ``Q``."""
    from scipy.spatial.transform import Rotation

    m = c[seen].mean(0)
    d = c[seen] - m
    n = len(d)
    # residual (per shot, per axis): ds d + w x d + t - (c0 - c)  ; w x d = -[d]_x w
    A = np.zeros((3 * n + 3, 7))
    for k in range(n):
        dx, dy, dz = d[k]
        rows = slice(3 * k, 3 * k + 3)
        A[rows, 0] = d[k]
        A[rows, 1:4] = -np.array([[0, -dz, dy], [dz, 0, -dx], [-dy, dx, 0]])
        A[rows, 4:7] = np.eye(3)
    b = np.r_[(c0[seen] - c[seen]).ravel(), np.zeros(3)]
    sw = np.r_[np.tile(1.0 / sig_c, n), np.full(3, 1.0 / sig_rot)]
    A[3 * n:, 1:4] = np.eye(3)
    sol = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)[0]
    ds, w, t = float(sol[0]), sol[1:4], sol[4:7]
    if not np.all(np.isfinite(sol)) or abs(ds) > 0.5:
        return c, X, np.eye(3)
    Q = Rotation.from_rotvec(w).as_matrix()
    move = lambda p: (1.0 + ds) * (p - m) @ Q.T + m + t  # noqa: E731
    return move(c), move(X), Q


def _connected_parts(S: int, track: np.ndarray, shot: np.ndarray) -> list[list[int]]:
    """The shots joined by shared tracks, as lists of shot indices (parts of two or more shots)."""
    from heteronav.mapping.graph import components

    order = np.lexsort((shot, track))
    t, sh = track[order], shot[order]
    same = t[1:] == t[:-1]
    edges = zip(sh[:-1][same].tolist(), sh[1:][same].tolist())
    return [p for p in components(S, edges) if len(p) >= 2]


def _rescale_to_priors(c, X, c0, sig_c, seen):
    """``s c + t`` nearest the priors ``c0`` (per-axis sigmas ``sig_c``) over the shots ``seen``; the same
    similarity applied to the points ``X``."""
    cs, ps = c[seen], c0[seen]
    w = 1.0 / sig_c ** 2
    # unknowns s, tx, ty, tz: residual_k = (s c_k + t - c0_k) * sqrt(w)
    A = np.zeros((3 * len(cs), 4))
    A[:, 0] = cs.ravel()
    A[:, 1:] = np.tile(np.eye(3), (len(cs), 1))
    sw = np.tile(np.sqrt(w), len(cs))
    sol = np.linalg.lstsq(A * sw[:, None], ps.ravel() * sw, rcond=None)[0]
    s, t = float(sol[0]), sol[1:]
    if not np.isfinite(s) or s <= 0:
        return c, X
    return s * c + t, s * X + t



@dataclass(frozen=True)
class GroundLevelling:
    """Result of :func:`level_block`: the ground plane fitted to the block's points and the tilt removed.

    Attributes
    ----------
    applied : bool
        Whether the block was rotated.
    reason : str
        ``"used"`` or why the block was left as it was.
    slope : (2,) ndarray
        The fitted plane's slopes ``dz/dx``, ``dz/dy`` (east, north) before levelling [m/m].
    slope_sigma : (2,) ndarray
        Their one-sigma uncertainties from the inliers' scatter [m/m] (statistical only: the
        ground's own gentle relief about a level plane is an error the fit cannot see).
    tilt_deg : float
        Angle between the fitted plane's normal and the vertical [deg] (the rotation applied).
    points, inliers : int
        Points given and points within the trim of the final fit.
    scatter_m : float
        Robust standard deviation of the inliers' heights about the plane (1.4826 MAD) [m].
    pivot_m : (3,) ndarray
        The point the block was rotated about (ENU) [m].
    rotation : (3, 3) ndarray
        The world-frame rotation applied (identity when not applied); its axis is horizontal.
    """

    applied: bool
    reason: str
    slope: np.ndarray
    slope_sigma: np.ndarray
    tilt_deg: float
    points: int
    inliers: int
    scatter_m: float
    pivot_m: np.ndarray
    rotation: np.ndarray

    @property
    def tilt_sigma_deg(self) -> float:
        """One-sigma uncertainty of the tilt's size [deg] (the slopes' sigmas combined)."""
        return float(np.rad2deg(np.hypot(*self.slope_sigma)))

    def to_dict(self) -> dict:
        r = lambda v, n=6: None if not np.isfinite(v) else round(float(v), n)  # noqa: E731
        return {"applied": bool(self.applied), "reason": self.reason,
                "slope_east": r(self.slope[0], 7), "slope_north": r(self.slope[1], 7),
                "slope_sigma": [r(v, 7) for v in self.slope_sigma],
                "tilt_deg": r(self.tilt_deg, 5), "tilt_sigma_deg": r(self.tilt_sigma_deg, 5),
                "points": int(self.points), "inliers": int(self.inliers), "scatter_m": r(self.scatter_m, 6),
                "pivot_m": [round(float(v), 6) for v in self.pivot_m]}


def fit_ground_plane(points: np.ndarray, *, scale_m: float = 0.02, trim_sigmas: float = 3.0, rounds: int = 3):
    """A robust plane ``z = a (x - x0) + b (y - y0) + c`` through points of which most lie on the ground.

    A Cauchy-loss fit (:func:`scipy.optimize.least_squares`, ``f_scale = scale_m``, started level
    at the median height: the outliers, tops of boxes and floors of pits, pull on it little), then
    ``rounds`` of trimmed least squares: points within ``trim_sigmas`` robust standard deviations
    (1.4826 MAD) of the plane are kept and the plane refitted on them by ordinary least squares, so
    a hazard beyond the trim has no pull at all.

    Parameters
    ----------
    points : (N, 3) ndarray
        World points (ENU) [m].
    scale_m : float
        The Cauchy loss's scale [m]: about the ground's scatter plus its relief.
    trim_sigmas : float
    rounds : int

    Returns
    -------
    coef : (3,) ndarray
        ``a, b`` [m/m] and ``c`` [m], about ``centre``.
    cov : (3, 3) ndarray
        Covariance of ``coef`` from the inliers' scatter.
    inliers : (N,) bool ndarray
    scatter : float
        Robust standard deviation of the inliers' residuals [m].
    centre : (2,) ndarray
        ``x0, y0``: the points' mean position [m].
    """
    from scipy.optimize import least_squares

    P = np.asarray(points, float).reshape(-1, 3)
    P = P[np.isfinite(P).all(1)]
    if len(P) < 3:
        raise InputError(f"points: expected at least 3 finite points, got {len(P)}")
    centre = P[:, :2].mean(0)
    A = np.c_[P[:, :2] - centre, np.ones(len(P))]
    z = P[:, 2]
    fit = least_squares(lambda q: A @ q - z, np.array([0.0, 0.0, float(np.median(z))]), loss="cauchy",
                        f_scale=max(float(scale_m), 1e-6))
    coef = fit.x
    inl = np.ones(len(P), bool)
    for _ in range(max(int(rounds), 1)):
        r = A @ coef - z
        s = 1.4826 * float(np.median(np.abs(r - np.median(r[inl])))) + 1e-9
        new = np.abs(r) <= trim_sigmas * s
        if new.sum() < 3:
            break
        inl = new
        coef = np.linalg.lstsq(A[inl], z[inl], rcond=None)[0]
    r = A[inl] @ coef - z[inl]
    scatter = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    dof = max(int(inl.sum()) - 3, 1)
    cov = float(r @ r) / dof * np.linalg.inv(A[inl].T @ A[inl])
    full = np.zeros(len(np.asarray(points).reshape(-1, 3)), bool)
    full[np.flatnonzero(np.isfinite(np.asarray(points, float).reshape(-1, 3)).all(1))[inl]] = True
    return coef, cov, full, scatter, centre


def level_block(poses: list[Pose], points: np.ndarray, pivot_m: np.ndarray, *, max_tilt_deg: float,
                min_points: int = 50, scale_m: float = 0.02) -> tuple[list[Pose], np.ndarray, GroundLevelling]:
    """Rotate the whole block so that the ground its points show is level (a stated prior).

    The block's common tilt (its roll and pitch about the cameras' centroid) is nearly a gauge
    freedom of the adjustment: the images cannot see it and the GPS heights of shots a fraction of a
    metre apart barely do, so it keeps the mean attitude error of the telemetry, which moves the whole
    map sideways by flying height x that error. Where the team states the ground is level on the
    whole, the plane fitted to the block's points (:func:`fit_ground_plane`; the ground dominates,
    hazards are outliers) gives that tilt, and one rotation about a horizontal axis through
    ``pivot_m`` levels it: every pose (``R' = Q R``, ``c' = p + Q (c - p)``) and every point. Never
    the yaw, never per shot.

    Parameters
    ----------
    poses : list of Pose
        The block's ``world_from_camera`` (ENU, OpenCV camera axes) [m].
    points : (N, 3) ndarray
        The block's world points [m] (the adjusted tracks: :attr:`ShotAdjustment.points`).
    pivot_m : (3,) ndarray
        What the rotation keeps fixed: the cameras' GPS centroid [m].
    max_tilt_deg : float
        A fitted tilt beyond this is not removed (the ground is not level, or the fit failed) [deg].
    min_points : int
        Fewest points (and inliers) to fit.
    scale_m : float
        :func:`fit_ground_plane`'s loss scale [m].

    Returns
    -------
    poses : list of Pose
        Levelled (the input when not applied).
    points : (N, 3) ndarray
        Levelled points.
    levelling : GroundLevelling
        The fit and whether it was applied.
    """
    from scipy.spatial.transform import Rotation

    pivot = np.asarray(pivot_m, float).reshape(3)
    P = np.asarray(points, float).reshape(-1, 3)
    nan2 = np.full(2, np.nan)
    if len(P) < max(int(min_points), 3):
        return list(poses), P, GroundLevelling(False, f"{len(P)} points < {int(min_points)}", nan2, nan2, float("nan"),
                                               len(P), 0, float("nan"), pivot, np.eye(3))
    coef, cov, inl, scatter, _ = fit_ground_plane(P, scale_m=scale_m)
    slope, slope_sig = coef[:2].copy(), np.sqrt(np.maximum(np.diag(cov)[:2], 0.0))
    n = np.array([-slope[0], -slope[1], 1.0])
    n /= np.linalg.norm(n)
    tilt = float(np.arccos(np.clip(n[2], -1.0, 1.0)))
    tilt_deg = float(np.rad2deg(tilt))

    def result(applied, reason, Q):
        return GroundLevelling(applied, reason, slope, slope_sig, tilt_deg, len(P), int(inl.sum()), scatter, pivot, Q)

    if int(inl.sum()) < int(min_points):
        return list(poses), P, result(False, f"{int(inl.sum())} ground inliers < {int(min_points)}", np.eye(3))
    if not np.isfinite(tilt_deg) or tilt_deg > float(max_tilt_deg):
        return list(poses), P, result(False, f"fitted ground tilt {tilt_deg:.3f} deg > {float(max_tilt_deg):.3f} deg: "
                                             "the ground may not be level; not applied", np.eye(3))
    axis = np.array([n[1], -n[0], 0.0])  # n x e_z: horizontal, so the rotation has no yaw
    norm = float(np.linalg.norm(axis))
    Q = Rotation.from_rotvec(axis / norm * tilt).as_matrix() if norm > 1e-15 else np.eye(3)
    out = [Pose(Q @ p.rotation, pivot + Q @ (p.translation - pivot), p.to_frame, p.from_frame) for p in poses]
    return out, pivot + (P - pivot) @ Q.T, result(True, "used", Q)


@dataclass(frozen=True)
class MarkerScale:
    """The block's scale from a marker of known size seen in several shots.

    Attributes
    ----------
    scale : float
        Factor to apply to the block about its centres' mean (1 = unchanged).
    views : int
        Shots whose detection was used.
    side_m : float
        The marker's side as triangulated from the adjusted block [m].
    reason : str
        ``"used"`` or why the scale was not applied.
    """

    scale: float
    views: int
    side_m: float
    reason: str

    def to_dict(self) -> dict:
        return {"scale": round(float(self.scale), 6), "views": self.views,
                "side_m": None if not np.isfinite(self.side_m) else round(float(self.side_m), 6),
                "reason": self.reason}


def marker_scale(poses: list[Pose], corners_xy: dict, size_m: float, *, max_change: float = 0.1) -> MarkerScale:
    """The block's scale error from a square marker of known side ``size_m`` [m].

    Each corner of the marker is triangulated from every shot that detected it (``corners_xy``:
    shot index -> (4, 2) normalised, undistorted corner coordinates, in the detector's order) with
    the shots' (adjusted) poses; the mean of the four triangulated sides against ``size_m`` is the
    block's scale error. A marker 16 cm wide seen from 1.6 m is about 70 px wide, so its sides are
    known to a few tenths of a per cent, where the GPS spread of a small block knows the scale to
    one or two per cent.

    Returns
    -------
    MarkerScale
        ``scale = size_m / side`` when at least two shots saw the marker and the change is within
        ``max_change``; else 1 with the reason.
    """
    shots = sorted(corners_xy)
    if len(shots) < 2:
        return MarkerScale(1.0, len(shots), float("nan"), f"marker seen in {len(shots)} shot(s), need 2")
    C = np.array([poses[s].translation for s in shots], float)
    R = np.array([poses[s].rotation for s in shots], float)
    P = []
    for k in range(4):
        xy = np.array([np.asarray(corners_xy[s], float)[k] for s in shots])
        ray = np.einsum("sij,sj->si", R, np.c_[xy, np.ones(len(xy))])
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        P.append(_triangulate(C, ray, np.zeros(len(shots), int), 1)[0])
    P = np.array(P)
    side = float(np.mean([np.linalg.norm(P[k] - P[(k + 1) % 4]) for k in range(4)]))
    if not np.isfinite(side) or side <= 0:
        return MarkerScale(1.0, len(shots), side, "marker corners did not triangulate")
    s = float(size_m) / side
    if abs(s - 1.0) > max_change:
        return MarkerScale(1.0, len(shots), side, f"marker scale {s:.3f} beyond 1 +- {max_change:g}: not applied")
    return MarkerScale(s, len(shots), side, "used")


def scale_block(poses: list[Pose], scale: float) -> list[Pose]:
    """The shots' centres scaled by ``scale`` about their mean (rotations unchanged)."""
    c = np.array([p.translation for p in poses], float)
    m = c.mean(0)
    return [Pose(p.rotation, m + scale * (p.translation - m), p.to_frame, p.from_frame) for p in poses]


def well_spread(xy_m: np.ndarray, *, min_ratio: float = 0.2, min_points: int = 3) -> bool:
    """Whether ground control points fix a block's tilt: at least ``min_points`` of them, not on one line
    (the smaller principal standard deviation of their horizontal positions at least ``min_ratio`` times
    the larger). ``xy_m``: (G, 2) or (G, 3) positions [m]."""
    P = np.asarray(xy_m, float).reshape(len(xy_m), -1)[:, :2]
    if len(P) < int(min_points):
        return False
    ev = np.linalg.eigvalsh(np.cov((P - P.mean(0)).T) + 1e-18 * np.eye(2))
    return bool(ev[1] > 0 and np.sqrt(max(ev[0], 0.0) / ev[1]) >= float(min_ratio))


@dataclass(frozen=True)
class ControlFit:
    """Result of :func:`control_block`: the block's datum fixed by ground control.

    Attributes
    ----------
    applied : bool
        Whether the poses were moved.
    reason : str
        ``"used"`` or why not.
    shift_m : (3,) ndarray
        How far the block moved at its pivot (ENU) [m].
    rotation_deg : (3,) ndarray
        The world-frame rotation vector applied to the block [deg] (x, y: tilt; z: yaw).
    scale : float
        Factor applied to the block about its pivot.
    gcps : list of dict
        Per GCP: ``name``, ``views``, ``residual_px`` (RMS over its observations) and
        ``residual_px_max`` after the fit, ``residual_px_before`` (the block as it came),
        ``residual_ground_m`` (horizontal distance of the GCP as the fitted block's rays place it
        from its surveyed position) and ``residual_up_m`` (the same, vertical, signed), ``flagged``
        and, when flagged, ``flags`` (its observations beyond the gate: image and px).
    flagged : int
        GCPs flagged (residual over the gate: a mis-clicked or mis-surveyed point; the robust loss
        keeps it from bending the block).
    gate_px : float
    sigma_px, sigma_m : float
        The stated errors the terms were weighted with.
    """

    applied: bool
    reason: str
    shift_m: np.ndarray
    rotation_deg: np.ndarray
    scale: float
    gcps: list
    flagged: int
    gate_px: float
    sigma_px: float
    sigma_m: float

    def to_dict(self) -> dict:
        r = lambda v, n=6: None if v is None or not np.isfinite(v) else round(float(v), n)  # noqa: E731
        return {"applied": bool(self.applied), "reason": self.reason,
                "shift_m": [r(v) for v in self.shift_m], "rotation_deg": [r(v, 5) for v in self.rotation_deg],
                "scale": r(self.scale, 7), "flagged": int(self.flagged), "gate_px": self.gate_px,
                "sigma_px": self.sigma_px, "sigma_m": self.sigma_m, "gcps": self.gcps}


def control_block(poses: list[Pose], obs_shot: np.ndarray, obs_gcp: np.ndarray, obs_xy: np.ndarray,
                  gcp_xyz_m: np.ndarray, focal_px: float, *, pivot_m: np.ndarray, prior_shift_m,
                  prior_rotation_rad, prior_scale: float, sigma_px: float = 0.5, sigma_m: float = 0.003,
                  gate_px: float = 3.0, robust_sigmas: float = 3.0, names=None, images=None,
                  ) -> tuple[list[Pose], ControlFit]:
    """Fix the block's common shift, rotation and scale with ground control points (GCPs).

    After the block adjustment the shots agree with each other to a fraction of a pixel; what is
    left is one error common to the whole block (the telemetry's mean: position, tilt, yaw, scale),
    which no image of the shots sees. A GCP does: its surveyed world point, reprojected into every
    image that shows it, must land where the image shows it. The unknowns are the block's similarity
    ``c' = p + s Q (c - p) + t``, ``R' = Q R`` (``Q = exp([w])``, about the pivot ``p``; the shots'
    relative geometry is kept as the adjustment left it) and each GCP's world point ``X``. The terms:

    - each observation: the reprojection of ``X`` into its image with the moved pose, minus the
      observed (undistorted, normalised) point, times the focal length, over ``sigma_px``, under a
      Cauchy loss at ``robust_sigmas`` (a mis-clicked point must not bend the block; first solved
      with the convex soft-L1 loss, then Cauchy from there);
    - each GCP: ``(X - X_surveyed) / sigma_m`` per axis (the stated survey error);
    - the block's datum as it came, with the uncertainty of its common error: ``t / prior_shift_m``,
      ``w / prior_rotation_rad``, ``log s / prior_scale`` (the telemetry's mean errors: GPS sigma over
      sqrt(shots), attitude sigma over sqrt(shots), the GPS spread's or the marker's scale error),
      so one or two GCPs fix what they can see and the telemetry the rest.

    Parameters
    ----------
    poses : list of Pose
        The block's ``world_from_camera`` (ENU, OpenCV camera axes) [m].
    obs_shot, obs_gcp : (O,) int ndarray
        Shot and GCP (row of ``gcp_xyz_m``) of each observation.
    obs_xy : (O, 2) ndarray
        The observations in normalised, undistorted image coordinates.
    gcp_xyz_m : (G, 3) ndarray
        Surveyed GCP positions (ENU) [m].
    focal_px : float
        Focal length [px].
    pivot_m : (3,) ndarray
        The point the block's rotation and scale keep fixed (the cameras' centroid) [m].
    prior_shift_m : float or (3,) array_like
        1-sigma of the block's common position error per axis [m].
    prior_rotation_rad : float or (3,) array_like
        1-sigma of its common rotation per world axis [rad].
    prior_scale : float
        1-sigma of its scale error (relative).
    sigma_px : float
        Error of a GCP's image position [px] (a detector's: 0.3-0.5; a hand click: 1-2).
    sigma_m : float
        Stated error of each surveyed coordinate [m].
    gate_px : float
        Observations whose residual exceeds this after the fit are flagged, and GCPs whose RMS does [px].
    robust_sigmas : float
        The Cauchy loss's scale in ``sigma_px`` units.
    names, images : sequence of str, optional
        GCP and image names for the report.

    Returns
    -------
    poses : list of Pose
        Moved (the input when not applied).
    fit : ControlFit
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    sh = np.asarray(obs_shot, int).ravel()
    gi = np.asarray(obs_gcp, int).ravel()
    q = np.asarray(obs_xy, float).reshape(-1, 2)
    G0 = np.asarray(gcp_xyz_m, float).reshape(-1, 3)
    G = len(G0)
    if not (len(sh) == len(gi) == len(q)):
        raise InputError("obs_shot: expected one shot, GCP and point per observation")
    if len(sh) and (sh.min() < 0 or sh.max() >= len(poses) or gi.min() < 0 or gi.max() >= G):
        raise InputError("obs_shot: shot or GCP index out of range")
    names = list(names) if names is not None else [f"gcp_{k}" for k in range(G)]
    images = list(images) if images is not None else [f"shot_{k}" for k in range(len(poses))]
    pivot = np.asarray(pivot_m, float).reshape(3)
    sig_t = np.broadcast_to(np.asarray(prior_shift_m, float), (3,)).astype(float)
    sig_w = np.broadcast_to(np.asarray(prior_rotation_rad, float), (3,)).astype(float)
    sig_s = float(prior_scale)
    f = float(focal_px)
    R = np.array([p.rotation for p in poses], float)
    C = np.array([p.translation for p in poses], float)
    if len(sh) == 0:
        return list(poses), ControlFit(False, "no GCP observation", np.zeros(3), np.zeros(3), 1.0, [], 0,
                                       float(gate_px), float(sigma_px), float(sigma_m))
    k2 = float(robust_sigmas) ** 2

    def moved(x):
        Q = Rotation.from_rotvec(x[:3]).as_matrix()
        s = float(np.exp(x[6]))
        return Q, pivot + s * (C - pivot) @ Q.T + x[3:6], s

    def obs_err(x):  # (O, 2) pixel residuals over sigma_px
        Q, c, _ = moved(x)
        X = x[7:].reshape(G, 3)
        Rk = np.einsum("ij,ojk->oik", Q, R[sh])
        v = np.einsum("oji,oj->oi", Rk, X[gi] - c[sh])
        z = np.where(np.abs(v[:, 2]) > 1e-9, v[:, 2], 1e-9)
        return f * (v[:, :2] / z[:, None] - q) / float(sigma_px)

    def residuals(x, loss):
        e = obs_err(x)
        n2 = np.sum(e * e, axis=1)
        rho = 2.0 * k2 * (np.sqrt(1.0 + n2 / k2) - 1.0) if loss == "soft_l1" else k2 * np.log1p(n2 / k2)
        scale = np.sqrt(rho / np.maximum(n2, 1e-300))
        scale = np.where(n2 > 1e-24, scale, 1.0)
        X = x[7:].reshape(G, 3)
        return np.r_[(e * scale[:, None]).ravel(), ((X - G0) / float(sigma_m)).ravel(),
                     x[:3] / sig_w, x[3:6] / sig_t, [x[6] / sig_s]]

    x0 = np.r_[np.zeros(7), G0.ravel()]
    before = obs_err(x0) * float(sigma_px)
    x = x0
    for loss in ("soft_l1", "cauchy"):
        sol = least_squares(residuals, x, args=(loss,), method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12,
                            max_nfev=200)
        x = sol.x
    if not np.all(np.isfinite(x)) or abs(x[6]) > 0.2:
        return list(poses), ControlFit(False, "ground control fit failed", np.zeros(3), np.zeros(3), 1.0, [], 0,
                                       float(gate_px), float(sigma_px), float(sigma_m))
    Q, c, s = moved(x)
    out = [Pose(Q @ p.rotation, c[k], p.to_frame, p.from_frame) for k, p in enumerate(poses)]
    after = obs_err(x) * float(sigma_px)
    e_after, e_before = np.linalg.norm(after, axis=1), np.linalg.norm(before, axis=1)
    Rn = np.array([p.rotation for p in out])
    gcps, flagged = [], 0
    for g in range(G):
        m = gi == g
        if not m.any():
            gcps.append({"name": names[g], "views": 0, "residual_px": None, "residual_px_max": None,
                         "residual_px_before": None, "residual_ground_m": None, "residual_up_m": None,
                         "flagged": False})
            continue
        ray = np.einsum("oij,oj->oi", Rn[sh[m]], np.c_[q[m], np.ones(int(m.sum()))])
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        if m.sum() >= 2:
            P = _triangulate(c[sh[m]], ray, np.zeros(int(m.sum()), int), 1)[0]
        else:  # one view: where its ray meets the surveyed height
            t_ = (G0[g, 2] - c[sh[m]][0, 2]) / ray[0, 2] if abs(ray[0, 2]) > 1e-9 else np.nan
            P = c[sh[m]][0] + t_ * ray[0]
        rms = float(np.sqrt(np.mean(e_after[m] ** 2)))
        bad = [{"image": images[int(k)], "residual_px": round(float(v), 3)}
               for k, v in zip(sh[m], e_after[m]) if v > gate_px]
        flag = bool(rms > gate_px or bad)
        flagged += flag
        entry = {"name": names[g], "views": int(m.sum()), "residual_px": round(rms, 4),
                 "residual_px_max": round(float(e_after[m].max()), 4),
                 "residual_px_before": round(float(np.sqrt(np.mean(e_before[m] ** 2))), 4),
                 "residual_ground_m": round(float(np.hypot(*(P[:2] - G0[g, :2]))), 6),
                 "residual_up_m": round(float(P[2] - G0[g, 2]), 6), "flagged": flag}
        if flag:
            entry["flags"] = bad or [{"image": None, "residual_px": round(rms, 3)}]
        gcps.append(entry)
    fit = ControlFit(True, "used", x[3:6].copy(),
                     np.rad2deg(x[:3]), s, gcps, flagged, float(gate_px), float(sigma_px), float(sigma_m))
    return out, fit
__all__ = ["ControlFit", "GroundLevelling", "MarkerScale", "ShotAdjustment", "adjust_shots", "build_tracks",
           "control_block", "fit_ground_plane", "level_block", "marker_scale", "scale_block", "well_spread"]
