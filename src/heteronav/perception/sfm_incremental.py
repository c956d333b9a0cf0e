"""Incremental multi-view structure from motion (thesis 3.1.3 b, extended from two views to many).

The loop: pairwise matching (SIFT, ratio test, five-point essential matrix in RANSAC with the known
intrinsics), feature tracks by union-find, initialisation from the best-conditioned pair, then one
view at a time: PnP RANSAC on the 2D-3D track correspondences, triangulation of new tracks (parallax,
cheirality and reprojection filters) and a global bundle adjustment with a sparse Jacobian.

Frames: view ``k`` has ``x_cam = R_k X + t_k`` (``camera_from_world``, OpenCV camera frame: x right,
y down, z forward). The world is the first camera of the initial pair, and the initial baseline has
unit length: the model is defined up to a similarity, which :func:`umeyama` removes before any
comparison with a calibration. The intrinsics are kept fixed.

Randomness: the OpenCV RANSAC calls draw from OpenCV's global generator; each call is preceded by
``cv2.setRNGSeed`` with a seed drawn from ``rng``, so a run is reproducible from ``rng`` alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from heteronav.checks import as_array
from heteronav.errors import InputError
from heteronav.progress import ProgressHook
from heteronav.perception.sfm import rotation_error_deg

#: Largest seed handed to ``cv2.setRNGSeed``.
_SEED_MAX = 2 ** 31 - 1


@dataclass(frozen=True)
class IncrementalConfig:
    """Thresholds of the incremental loop (pixels are image pixels, angles degrees)."""

    ratio: float = 0.8                  # Lowe ratio test
    max_features: int = 8000            # SIFT keypoints per image
    contrast_threshold: float = 0.01    # SIFT contrast threshold (OpenCV's default 0.04 finds too few on dark scenes)
    essential_px: float = 1.0           # essential-matrix RANSAC threshold [px]
    min_pair_inliers: int = 20          # verified matches for a pair to count
    init_min_angle_deg: float = 16.0    # median triangulation angle of the initial pair [deg] (COLMAP's default);
    #                                     halved up to twice when no pair reaches it
    min_track_angle_deg: float = 1.5    # parallax of a newly triangulated track [deg]
    pnp_px: float = 2.0                 # PnP RANSAC threshold [px]
    min_pnp_inliers: int = 12           # 2D-3D inliers to register a view
    min_pnp_inlier_ratio: float = 0.3   # share of the view's 2D-3D candidates that must be inliers
    min_scale_tracks: int = 5           # tracks that fix the scale of a relative-pose registration
    max_scale_spread: float = 0.1       # their median absolute deviation / median scale
    triangulate_px: float = 8.0         # reprojection bound of a new track before BA (loose, so loop closures enter) [px]
    max_reproj_px: float = 2.0          # observations above this (after BA) are dropped [px]
    max_view_reproj_px: float = 1.5     # a registered view whose mean error ends above this is rejected [px]
    ba_every: int = 1                   # global BA after every this many registrations
    ba_max_nfev: int = 30               # least-squares evaluations per intermediate BA
    final_ba_max_nfev: int = 200        # ... and for the final BA
    huber_px: float = 1.0               # Huber loss scale of the BA [px]


@dataclass(frozen=True)
class ViewStatus:
    """Whether a view was registered, and why not.

    Attributes
    ----------
    registered : bool
    reason : str
        ``"initial pair"``, ``"PnP"`` or, when not registered, why.
    n_inliers : int
        Verified matches (initial pair) or PnP inliers; 0 when none.
    reproj_px : float
        Mean reprojection error of the view's observations after the final BA [px] (NaN if unregistered).
    """

    registered: bool
    reason: str
    n_inliers: int = 0
    reproj_px: float = float("nan")


@dataclass(frozen=True)
class IncrementalResult:
    """A multi-view reconstruction, up to a similarity.

    Attributes
    ----------
    R : (V, 3, 3) ndarray
        ``camera_from_world`` rotations; NaN for unregistered views.
    t : (V, 3) ndarray
        ``camera_from_world`` translations (world units: initial baseline = 1); NaN when unregistered.
    status : tuple of ViewStatus, length V
    points : (P, 3) ndarray
        Triangulated track points, world frame.
    colours : (P, 3) uint8 ndarray
        RGB of each point (grey 128 without images).
    obs_view, obs_point : (O,) int ndarray
        Observation ``o`` sees point ``obs_point[o]`` in view ``obs_view[o]`` ...
    obs_uv : (O, 2) ndarray
        ... at this pixel (x, y).
    reproj_px : float
        Mean reprojection error over all observations [px].
    order : tuple of int
        Views in registration order.
    n_verified_pairs : int
        Pairs that passed the essential-matrix check.
    """

    R: np.ndarray
    t: np.ndarray
    status: tuple
    points: np.ndarray
    colours: np.ndarray
    obs_view: np.ndarray
    obs_point: np.ndarray
    obs_uv: np.ndarray
    reproj_px: float
    order: tuple
    n_verified_pairs: int

    @property
    def registered(self) -> np.ndarray:
        """(V,) bool: which views are registered."""
        return np.array([s.registered for s in self.status])

    def centres(self) -> np.ndarray:
        """(V, 3) camera centres in the world, ``C = -R^T t`` (NaN when unregistered)."""
        return -np.einsum("vji,vj->vi", self.R, self.t)


# --------------------------------------------------------------------------- features and matching


def detect_features(image: np.ndarray, max_features: int = 8000, contrast_threshold: float = 0.01):
    """SIFT keypoints and descriptors of one image.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB or (H, W) uint8 ndarray

    Returns
    -------
    uv : (N, 2) ndarray
        Keypoint pixels (x, y).
    descriptors : (N, 128) float32 ndarray
    """
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    kp, desc = cv2.SIFT_create(nfeatures=max_features, contrastThreshold=contrast_threshold).detectAndCompute(grey, None)
    if desc is None:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    return np.array([k.pt for k in kp], float).reshape(-1, 2), desc


def ratio_matches(desc_a: np.ndarray, desc_b: np.ndarray, ratio: float = 0.8) -> np.ndarray:
    """Nearest-neighbour matches (not checked for mutuality) passing Lowe's ratio test.

    Returns
    -------
    (M, 2) int ndarray
        Index in ``desc_a``, index in ``desc_b``.
    """
    if len(desc_a) < 2 or len(desc_b) < 2:
        return np.zeros((0, 2), int)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(desc_a, desc_b, k=2)
    good = [(m[0].queryIdx, m[0].trainIdx) for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    return np.array(good, int).reshape(-1, 2)


def _normalise(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, 2) normalised image coordinates of pixels."""
    h = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K).T
    return h[:, :2] / h[:, 2:3]


def verify_pair(uv_a, uv_b, K_a, K_b, threshold_px: float, seed: int):
    """Five-point essential matrix in RANSAC on matched pixels.

    Returns
    -------
    inliers : (M,) bool ndarray
    R, t : (3, 3), (3,) ndarray or None
        ``camera_b_from_camera_a`` from ``recoverPose`` (unit t); None when the solver fails.
    """
    n = len(uv_a)
    if n < 5:
        return np.zeros(n, bool), None, None
    na, nb = _normalise(K_a, uv_a), _normalise(K_b, uv_b)
    f = 0.25 * (K_a[0, 0] + K_a[1, 1] + K_b[0, 0] + K_b[1, 1])
    cv2.setRNGSeed(int(seed))
    try:
        E, mask = cv2.findEssentialMat(na, nb, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=threshold_px / f)
        if E is None or mask is None:
            return np.zeros(n, bool), None, None
        _, R, t, mask2 = cv2.recoverPose(E[:3], na, nb, np.eye(3), mask=mask.copy())
    except cv2.error:
        return np.zeros(n, bool), None, None
    return mask2.ravel() > 0, R, t.ravel() / max(np.linalg.norm(t), 1e-12)


# --------------------------------------------------------------------------- tracks


def build_tracks(n_keypoints, matches: dict) -> list[dict[int, int]]:
    """Union-find of pairwise matches into tracks.

    Parameters
    ----------
    n_keypoints : sequence of int, length V
    matches : dict {(i, j): (M, 2) int ndarray}
        Verified matches, keypoint index in view i and in view j.

    Returns
    -------
    list of dict {view: keypoint index}
        Tracks seen in at least two views; a track that holds two keypoints of one view is dropped.
    """
    offset = np.r_[0, np.cumsum(n_keypoints)].astype(int)
    parent = np.arange(offset[-1])

    def find(a):
        root = a
        while parent[root] != root:
            root = parent[root]
        while parent[a] != root:
            parent[a], a = root, parent[a]
        return root

    for (i, j), m in matches.items():
        for a, b in m:
            ra, rb = find(offset[i] + a), find(offset[j] + b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    members: dict[int, list[int]] = {}
    for (i, j), m in matches.items():
        for node in np.r_[offset[i] + m[:, 0], offset[j] + m[:, 1]]:
            members.setdefault(find(node), []).append(int(node))
    tracks = []
    for nodes in members.values():
        nodes = sorted(set(nodes))
        views = np.searchsorted(offset, nodes, side="right") - 1
        if len(set(views.tolist())) != len(views) or len(views) < 2:
            continue
        tracks.append({int(v): int(n - offset[v]) for v, n in zip(views, nodes)})
    return tracks


# --------------------------------------------------------------------------- geometry


def _project(K, R, t, X):
    p = (X @ R.T + t) @ K.T
    return p[:, :2] / p[:, 2:3]


def triangulate_multiview(Ps: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of one point from several views.

    Parameters
    ----------
    Ps : (n, 3, 4) ndarray
        Projection matrices ``K [R | t]``.
    uv : (n, 2) ndarray
        The point's pixel in each view.

    Returns
    -------
    (3,) ndarray
        World point.
    """
    A = np.concatenate([uv[:, :1] * Ps[:, 2] - Ps[:, 0], uv[:, 1:] * Ps[:, 2] - Ps[:, 1]])
    X = np.linalg.svd(A)[2][-1]
    return X[:3] / X[3] if abs(X[3]) > 1e-12 else np.full(3, np.nan)


def umeyama(src: np.ndarray, dst: np.ndarray):
    """Similarity ``dst ≈ s R src + t`` by least squares (Umeyama 1991).

    Parameters
    ----------
    src, dst : (N, 3) ndarray, N >= 3

    Returns
    -------
    s : float, R : (3, 3) ndarray, t : (3,) ndarray

    Examples
    --------
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> s, R, t = umeyama(a, 2 * a + [1, 2, 3])
    >>> round(s, 6), np.allclose(R, np.eye(3)), np.allclose(t, [1, 2, 3])
    (2.0, True, True)
    """
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, D, Vt = np.linalg.svd(b.T @ a / len(src))
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / (a ** 2).sum(1).mean())
    return s, R, mu_d - s * R @ mu_s


def evaluate_against(result: IncrementalResult, R_true: np.ndarray, t_true: np.ndarray) -> dict:
    """Errors of the registered cameras against a calibration, after a similarity alignment of the centres.

    Parameters
    ----------
    result : IncrementalResult
    R_true, t_true : (V, 3, 3), (V, 3) ndarray
        ``camera_from_world`` of each view in the calibration's world frame and units.

    Returns
    -------
    dict
        ``registered``, ``centre_err`` (per registered view, calibration units), ``centre_err_mean``,
        ``centre_err_max``, ``rot_err_deg`` (per view), ``rot_err_deg_mean``, ``rot_err_deg_max``,
        ``scale`` (calibration units per model unit); NaN errors when fewer than 3 views are registered.
    """
    reg = np.flatnonzero(result.registered)
    out = {"registered": int(len(reg)), "views": [int(v) for v in reg]}
    if len(reg) < 3:
        return out | {"centre_err_mean": float("nan"), "centre_err_max": float("nan"),
                      "rot_err_deg_mean": float("nan"), "rot_err_deg_max": float("nan")}
    C_est = result.centres()[reg]
    C_true = -np.einsum("vji,vj->vi", R_true[reg], t_true[reg])
    s, Ra, ta = umeyama(C_est, C_true)
    ce = np.linalg.norm((s * C_est @ Ra.T + ta) - C_true, axis=1)
    # rotations: the world rotation that best maps the model's orientations onto the calibration's
    # (chordal L2 mean of R_true^T R_est), so the figure measures the cameras, not the centre fit
    U, _, Vt = np.linalg.svd(sum(R_true[v].T @ result.R[v] for v in reg))
    Rw = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    re = np.array([rotation_error_deg(result.R[v] @ Rw.T, R_true[v]) for v in reg])
    return out | {"scale": s, "centre_err": ce.tolist(), "centre_err_mean": float(ce.mean()),
                  "centre_err_max": float(ce.max()), "rot_err_deg": re.tolist(),
                  "rot_err_deg_mean": float(re.mean()), "rot_err_deg_max": float(re.max())}


# --------------------------------------------------------------------------- bundle adjustment


def bundle_adjust_views(Ks, R, t, X, obs_view, obs_point, obs_uv, fixed_view: int, *, huber_px: float = 1.0,
                        max_nfev: int = 30):
    """Refine camera poses and points over all observations; sparse-Jacobian least squares.

    Parameters
    ----------
    Ks : (V, 3, 3) ndarray
        Intrinsics, kept fixed.
    R, t : (V, 3, 3), (V, 3) ndarray
        ``camera_from_world`` of the views (only the observed ones are refined).
    X : (P, 3) ndarray
        World points.
    obs_view, obs_point : (O,) int ndarray
    obs_uv : (O, 2) ndarray
    fixed_view : int
        This view's pose is held (it fixes the gauge's rotation and translation).

    Returns
    -------
    R, t, X : refined copies
    errors : (O,) ndarray
        Per-observation reprojection error [px].
    """
    views = np.unique(obs_view)
    free = [v for v in views if v != fixed_view]
    slot = {v: k for k, v in enumerate(free)}
    n_c, n_p, n_o = len(free), len(X), len(obs_view)
    cam_slot = np.array([slot.get(v, -1) for v in obs_view])
    rv0 = np.array([Rotation.from_matrix(R[v]).as_rotvec() for v in free]).reshape(-1, 3)
    x0 = np.r_[np.c_[rv0, t[free]].ravel() if n_c else np.zeros(0), X.ravel()]
    Kobs = Ks[obs_view]
    R_fixed, t_fixed = R[fixed_view], t[fixed_view]
    is_free = cam_slot >= 0

    def unpack(x):
        cams = x[:6 * n_c].reshape(n_c, 6)
        return cams, x[6 * n_c:].reshape(n_p, 3)

    def residuals(x):
        cams, P = unpack(x)
        Xo = P[obs_point]
        Xc = np.empty_like(Xo)
        if is_free.any():
            c = cams[cam_slot[is_free]]
            Xc[is_free] = Rotation.from_rotvec(c[:, :3]).apply(Xo[is_free]) + c[:, 3:]
        Xc[~is_free] = Xo[~is_free] @ R_fixed.T + t_fixed
        p = np.einsum("oij,oj->oi", Kobs, Xc)
        return (p[:, :2] / p[:, 2:3] - obs_uv).ravel()

    S = lil_matrix((2 * n_o, 6 * n_c + 3 * n_p), dtype=np.uint8)
    rows = np.arange(n_o)
    for r in (0, 1):
        for c in range(3):
            S[2 * rows + r, 6 * n_c + 3 * obs_point + c] = 1
        fr = rows[is_free]
        for c in range(6):
            S[2 * fr + r, 6 * cam_slot[is_free] + c] = 1
    res = least_squares(residuals, x0, jac_sparsity=S, method="trf", loss="huber", f_scale=huber_px,
                        x_scale="jac", max_nfev=max_nfev)
    cams, P = unpack(res.x)
    R2, t2 = R.copy(), t.copy()
    for v, k in slot.items():
        R2[v] = Rotation.from_rotvec(cams[k, :3]).as_matrix()
        t2[v] = cams[k, 3:]
    err = np.linalg.norm(residuals(res.x).reshape(-1, 2), axis=1)
    return R2, t2, P, err


# --------------------------------------------------------------------------- the loop


@dataclass
class _State:
    """Mutable working state of one run (private to :func:`reconstruct`)."""

    R: np.ndarray
    t: np.ndarray
    registered: list = field(default_factory=list)
    point_of_track: dict = field(default_factory=dict)   # track index -> point index
    points: list = field(default_factory=list)           # (3,) arrays
    point_track: list = field(default_factory=list)      # point index -> track index


def reconstruct(keypoints, matches: dict, Ks, *, config: IncrementalConfig = IncrementalConfig(), colours=None,
                rng=None, progress: ProgressHook | None = None) -> IncrementalResult:
    """Incremental SfM from keypoints and putative pairwise matches.

    Parameters
    ----------
    keypoints : sequence of (N_i, 2) ndarray, length V
        Keypoint pixels (x, y) of each view.
    matches : dict {(i, j): (M, 2) int ndarray}, i < j
        Putative matches (keypoint index in i, in j); each pair is verified here by the essential matrix.
    Ks : (V, 3, 3) array_like
        Intrinsics (fixed).
    config : IncrementalConfig
    colours : sequence of (N_i, 3) uint8 ndarray, optional
        RGB of each keypoint.
    rng : Generator or int, optional
        Seeds OpenCV's RANSAC (see the module docstring).
    progress : ProgressHook, optional
        Called as ``progress(registered, V, "sfm")``.

    Returns
    -------
    IncrementalResult
        Every view has a :class:`ViewStatus`; a view that cannot be placed reliably is unregistered with a
        reason, never placed at a guessed pose.

    Raises
    ------
    InputError
        If fewer than two views are given, shapes disagree, or no pair can initialise the model.
    """
    V = len(keypoints)
    if V < 2:
        raise InputError(f"keypoints: need at least two views, got {V}")
    Ks = as_array("Ks", Ks, (V, 3, 3))
    gen = np.random.default_rng(rng)
    cfg = config
    uv = [as_array(f"keypoints[{i}]", k, (None, 2)) for i, k in enumerate(keypoints)]

    # 1. verify pairs
    verified, rel_pose = {}, {}
    for (i, j), m in sorted(matches.items()):
        if not (0 <= i < j < V):
            raise InputError(f"matches: key {(i, j)} is not a pair i < j of views 0..{V - 1}")
        m = np.asarray(m, int).reshape(-1, 2)
        seed = int(gen.integers(0, _SEED_MAX))
        if len(m) < cfg.min_pair_inliers:
            continue
        inl, R, t = verify_pair(uv[i][m[:, 0]], uv[j][m[:, 1]], Ks[i], Ks[j], cfg.essential_px, seed)
        if R is not None and inl.sum() >= cfg.min_pair_inliers:
            verified[(i, j)] = m[inl]
            rel_pose[(i, j)] = (R, t)
    status: dict[int, ViewStatus] = {}
    linked = {v for p in verified for v in p}
    for v in range(V):
        if v not in linked:
            status[v] = ViewStatus(False, f"no verified matches with any other view (need {cfg.min_pair_inliers} "
                                          "essential-matrix inliers)")
    if not verified:
        raise InputError("images: no pair of views shares enough verified matches to start a reconstruction")
    tracks = build_tracks([len(k) for k in uv], verified)
    tracks_of_view: list[list[int]] = [[] for _ in range(V)]
    for ti, tr in enumerate(tracks):
        for v in tr:
            tracks_of_view[v].append(ti)

    st = _State(R=np.full((V, 3, 3), np.nan), t=np.full((V, 3), np.nan))

    def add_point(ti, X):
        st.point_of_track[ti] = len(st.points)
        st.points.append(X)
        st.point_track.append(ti)

    def triangulate_track(ti, views):
        """Triangulate track ``ti`` from its registered ``views``; None when a filter fails."""
        tr = tracks[ti]
        Ps = np.array([Ks[v] @ np.c_[st.R[v], st.t[v]] for v in views])
        obs = np.array([uv[v][tr[v]] for v in views])
        X = triangulate_multiview(Ps, obs)
        if not np.all(np.isfinite(X)):
            return None
        depth = np.array([(st.R[v] @ X + st.t[v])[2] for v in views])
        if np.any(depth <= 0):
            return None
        err = np.array([np.linalg.norm(_project(Ks[v], st.R[v], st.t[v], X[None])[0] - uv[v][tr[v]]) for v in views])
        if np.any(err > cfg.triangulate_px):
            return None
        rays = np.array([X + st.R[v].T @ st.t[v] for v in views])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        cos = rays @ rays.T
        if np.rad2deg(np.arccos(np.clip(cos.min(), -1, 1))) < cfg.min_track_angle_deg:
            return None
        return X

    # 2. initial pair: most inliers among those with enough parallax
    init = None
    by_inliers = sorted(verified, key=lambda p: -len(verified[p]))
    for min_angle in cfg.init_min_angle_deg / np.array([1, 2, 4]):
        for (i, j) in by_inliers:
            R, t = rel_pose[(i, j)]
            st.R[i], st.t[i], st.R[j], st.t[j] = np.eye(3), np.zeros(3), R, t
            cand = [(ti, triangulate_track(ti, [i, j])) for ti in tracks_of_view[i] if j in tracks[ti]]
            good = [(ti, X) for ti, X in cand if X is not None]
            st.R[[i, j]], st.t[[i, j]] = np.nan, np.nan
            if len(good) >= cfg.min_pair_inliers:
                rays_i = np.array([X for _, X in good])
                rays_j = rays_i + R.T @ t
                c = np.sum(rays_i * rays_j, 1) / (np.linalg.norm(rays_i, axis=1) * np.linalg.norm(rays_j, axis=1))
                if np.median(np.rad2deg(np.arccos(np.clip(c, -1, 1)))) >= min_angle:
                    init = (i, j, good)
                    st.R[i], st.t[i], st.R[j], st.t[j] = np.eye(3), np.zeros(3), R, t
                    break
        if init is not None:
            break
    if init is None:
        raise InputError(f"images: no verified pair has {cfg.min_pair_inliers} triangulable tracks with a median "
                         f"parallax of {cfg.init_min_angle_deg / 4:g} deg to start the reconstruction")
    i0, j0, good = init
    for ti, X in good:
        add_point(ti, X)
    st.registered = [i0, j0]
    status[i0] = ViewStatus(True, "initial pair", len(verified[(i0, j0)]))
    status[j0] = ViewStatus(True, "initial pair", len(verified[(i0, j0)]))
    if progress is not None:
        progress(2, V, "sfm")

    def observations():
        ov, op, ou = [], [], []
        for pi, ti in enumerate(st.point_track):
            for v, k in tracks[ti].items():
                if v in st.registered:
                    ov.append(v)
                    op.append(pi)
                    ou.append(uv[v][k])
        return np.array(ov, int), np.array(op, int), np.array(ou, float).reshape(-1, 2)

    def run_ba(max_nfev=cfg.ba_max_nfev):
        ov, op, ou = observations()
        P = np.array(st.points)
        R2, t2, P2, err = bundle_adjust_views(Ks, st.R, st.t, P, ov, op, ou, i0, huber_px=cfg.huber_px,
                                              max_nfev=max_nfev)
        st.R, st.t = R2, t2
        # drop points with any bad observation, or now behind a camera
        bad = np.zeros(len(P2), bool)
        np.logical_or.at(bad, op, err > cfg.max_reproj_px)
        depth = np.einsum("oij,oj->oi", st.R[ov], P2[op])[:, 2] + st.t[ov, 2]
        np.logical_or.at(bad, op, depth <= 0)
        keep = np.flatnonzero(~bad)
        for pi in np.flatnonzero(bad):
            del st.point_of_track[st.point_track[pi]]
        st.points = [P2[k] for k in keep]
        st.point_track = [st.point_track[k] for k in keep]
        st.point_of_track = {ti: n for n, ti in enumerate(st.point_track)}

    def triangulate_new(v):
        for ti in tracks_of_view[v]:
            if ti in st.point_of_track:
                continue
            views = [w for w in tracks[ti] if w in st.registered]
            if len(views) >= 2:
                X = triangulate_track(ti, views)
                if X is not None:
                    add_point(ti, X)

    def register_pnp(v, known):
        """PnP RANSAC + LM refinement on the view's 2D-3D correspondences; None when it fails."""
        if len(known) < cfg.min_pnp_inliers:
            return None
        obj = np.array([st.points[st.point_of_track[ti]] for ti in known])
        img = np.array([uv[v][tracks[ti][v]] for ti in known])
        cv2.setRNGSeed(int(gen.integers(0, _SEED_MAX)))
        try:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, Ks[v], None, iterationsCount=1000,
                                                     reprojectionError=cfg.pnp_px, confidence=0.999,
                                                     flags=cv2.SOLVEPNP_EPNP)
        except cv2.error:
            return None
        n_in = 0 if inl is None else len(inl)
        if not ok or n_in < cfg.min_pnp_inliers or n_in < cfg.min_pnp_inlier_ratio * len(known):
            return None
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], Ks[v], None, rvec, tvec)
        return cv2.Rodrigues(rvec)[0], tvec.ravel(), "PnP", n_in

    def register_relative(v):
        """Pose from a verified pair with a registered view, the scale from the tracks both share with
        the model (few are needed, unlike PnP); None when no pair gives a consistent scale."""
        best = None
        for (a, b), m in verified.items():
            if v not in (a, b) or (b if a == v else a) not in st.registered:
                continue
            u = b if a == v else a
            R_rel, t_rel = rel_pose[(a, b)]
            if a == v:  # stored as camera_b_from_camera_a: invert to camera_v_from_camera_u
                R_rel, t_rel = R_rel.T, -R_rel.T @ t_rel
            ratios = []
            for ti in tracks_of_view[v]:
                if u not in tracks[ti] or ti not in st.point_of_track:
                    continue
                X = st.points[st.point_of_track[ti]]
                d_model = (st.R[u] @ X + st.t[u])[2]
                Xu = triangulate_multiview(np.array([Ks[u] @ np.c_[np.eye(3), np.zeros(3)], Ks[v] @ np.c_[R_rel, t_rel]]),
                                           np.array([uv[u][tracks[ti][u]], uv[v][tracks[ti][v]]]))
                if np.all(np.isfinite(Xu)) and Xu[2] > 0 and d_model > 0:
                    ratios.append(d_model / Xu[2])
            if len(ratios) < cfg.min_scale_tracks:
                continue
            ratios = np.array(ratios)
            scale = float(np.median(ratios))
            spread = float(np.median(np.abs(ratios - scale)) / scale)
            if spread > cfg.max_scale_spread:
                continue
            if best is None or len(m) > best[0]:
                best = (len(m), R_rel @ st.R[u], R_rel @ st.t[u] + scale * t_rel)
        if best is None:
            return None
        return best[1], best[2], "relative pose + scale", best[0]

    run_ba()
    # 3. register views one at a time
    since_ba = 0
    while True:
        cands = []
        for v in range(V):
            if v in st.registered or v in status:
                continue
            known = [ti for ti in tracks_of_view[v] if ti in st.point_of_track]
            cands.append((len(known), v, known))
        cands.sort(reverse=True)
        placed = False
        for n, v, known in cands:
            pose = register_pnp(v, known)
            if pose is None:
                pose = register_relative(v)
            if pose is None:
                continue
            st.R[v], st.t[v], how, n_in = pose
            st.registered.append(v)
            status[v] = ViewStatus(True, how, n_in)
            triangulate_new(v)
            since_ba += 1
            if since_ba >= cfg.ba_every:
                run_ba()
                since_ba = 0
            placed = True
            if progress is not None:
                progress(len(st.registered), V, "sfm")
            break
        if not placed:
            break
    for v in st.registered:  # tracks that became triangulable late (loop closures)
        triangulate_new(v)
    run_ba(cfg.final_ba_max_nfev)
    for v in range(V):
        if v in status:
            continue
        known = [ti for ti in tracks_of_view[v] if ti in st.point_of_track]
        status[v] = ViewStatus(False, f"PnP failed: {len(known)} 2D-3D correspondences, need {cfg.min_pnp_inliers} "
                                      f"inliers within {cfg.pnp_px} px and {100 * cfg.min_pnp_inlier_ratio:.0f} % of "
                                      f"them; no verified pair with a registered view shares {cfg.min_scale_tracks} "
                                      "tracks with a consistent scale")

    # 4. final checks: a view whose observations no longer fit is rejected, not reported as placed
    ov, op, ou = observations()
    P = np.array(st.points).reshape(-1, 3)
    err = np.array([np.linalg.norm(_project(Ks[v], st.R[v], st.t[v], P[p][None])[0] - u) for v, p, u in
                    zip(ov, op, ou)]).reshape(-1)
    for v in list(st.registered):
        e = err[ov == v]
        if len(e) < cfg.min_pnp_inliers or e.mean() > cfg.max_view_reproj_px:
            status[v] = ViewStatus(False, f"rejected after BA: {len(e)} observations, mean error "
                                          f"{e.mean() if len(e) else float('nan'):.2f} px", status[v].n_inliers)
            st.registered.remove(v)
            st.R[v], st.t[v] = np.nan, np.nan
        else:
            s = status[v]
            status[v] = ViewStatus(True, s.reason, s.n_inliers, float(e.mean()))
    keep = np.isin(ov, st.registered)
    ov, op, ou, err = ov[keep], op[keep], ou[keep], err[keep]
    if colours is None:
        col = np.full((len(P), 3), 128, np.uint8)
    else:
        col = np.zeros((len(P), 3), np.uint8)
        for pi, ti in enumerate(st.point_track):
            v, k = next(iter(tracks[ti].items()))
            col[pi] = colours[v][k]
    return IncrementalResult(st.R, st.t, tuple(status[v] for v in range(V)), P, col, ov, op, ou,
                             float(err.mean()) if len(err) else float("nan"), tuple(st.registered), len(verified))


def incremental_sfm(images, Ks, *, config: IncrementalConfig = IncrementalConfig(), window: int | None = None,
                    rng=None, progress: ProgressHook | None = None) -> IncrementalResult:
    """Incremental SfM of a set of calibrated images.

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8 RGB ndarray, length V >= 2
        Undistorted images.
    Ks : (V, 3, 3) array_like
        Intrinsics, fixed.
    config : IncrementalConfig
    window : int, optional
        Match only views at most this far apart in the given order (cyclically); all pairs when None.
    rng : Generator or int, optional
        Seeds OpenCV's RANSAC.
    progress : ProgressHook, optional

    Returns
    -------
    IncrementalResult

    Raises
    ------
    InputError
        See :func:`reconstruct`.
    """
    V = len(images)
    feats = [detect_features(im, config.max_features, config.contrast_threshold) for im in images]
    if progress is not None:
        progress(0, V, "features")
    pairs = [(i, j) for i, j in combinations(range(V), 2)
             if window is None or min(j - i, V - (j - i)) <= window]
    matches = {(i, j): ratio_matches(feats[i][1], feats[j][1], config.ratio) for i, j in pairs}
    colours = []
    for im, (k, _) in zip(images, feats):
        px = np.clip(np.round(k).astype(int), 0, [im.shape[1] - 1, im.shape[0] - 1]).reshape(-1, 2)
        c = im[px[:, 1], px[:, 0]]
        colours.append(np.repeat(c[:, None], 3, 1) if c.ndim == 1 else c[:, :3])
    return reconstruct([f[0] for f in feats], matches, Ks, config=config, colours=colours, rng=rng,
                       progress=progress)


__all__ = ["IncrementalConfig", "IncrementalResult", "ViewStatus", "build_tracks", "bundle_adjust_views",
           "detect_features", "evaluate_against", "incremental_sfm", "ratio_matches", "reconstruct",
           "triangulate_multiview", "umeyama", "verify_pair"]
