"""Hybrid stitching's joint refinement of camera poses over a ground plane.

Each frame's placement is the homography of a full camera pose (rotation and centre), not a free
8-parameter homography: ``ground_from_image = (K [r1 r2 z r3 + t])^-1`` with ``camera_from_world =
(R^T, -R^T C)``. The unknowns are 6 per frame, a rotation vector applied in the world frame
(``R = exp(w) R_telemetry``) and a shift of the centre, and the residuals are

* for every inlier match of a pair, the symmetric transfer error: each end carried through the
  two frames' ground homographies into the other image, minus the matched pixel, divided by
  ``sqrt(2) feature_sigma_px`` [px];
* the telemetry prior of every frame: rotation vector / attitude sigma, horizontal shift / GPS
  sigma, vertical shift / altitude sigma;
* the mean tilt correction over the group (the x and y of ``w``), held at zero with a weight of
  ``MEAN_TILT_WEIGHT`` frames' priors.

This is the model the telemetry error really has: 6 degrees of freedom a frame, where a free
homography has 8. Two frames that see one ground point at different obliquities disagree about it
unless their tilts are right, so the matches fix each frame's tilt *relative* to the others. The
tilt of the whole group is different: on the lab survey (1.75 m up, 6-8 cm hills and pits, boxes)
the matches pull it 0.75 deg away from the truth even when the centres are exact, because relief
parallax looks like a common tilt. So the group's mean tilt is left to the telemetry (the mean of
N priors), and the group is then tied to the ground by one similarity fitted to the prior
footprints, as ``features`` is.

Robustness comes from trimming (matches beyond a threshold that shrinks from 3 robust sigmas of the
residuals to ``OUTLIER_SIGMAS`` are dropped after each solve and
the problem solved again), not from a robust loss: a Huber loss crawls here. Ground-metre residuals
were tried too and are biased (shrinking the footprints shrinks every residual). Both are recorded
in ``docs/mapping.md``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix
from scipy.spatial.transform import Rotation
from numba import njit

from heteronav.errors import InputError
from heteronav.geometry.pose import Pose
from heteronav.mapping.frames import TelemetrySigma

#: Smallest prior sigmas used, so that a stated error of zero still leaves a well-posed problem.
MIN_POSITION_SIGMA_M = 1e-3
MIN_ATTITUDE_SIGMA_RAD = np.deg2rad(0.01)
#: Problems with at most this many unknowns (12 frames: the lab survey) use a dense Jacobian and an exact
#: trust-region solve; larger ones Levenberg-Marquardt on the sparse normal equations
#: (:func:`sparse_levenberg_marquardt`). The exact solve's SVD costs O(residuals x unknowns^2),
#: cubic in the frames: it was 600 unknowns (100 frames) until the field surveys of issue 15, where it
#: took most of the stitch; beyond 600, ``least_squares``' LSMR needed thousands of products with
#: the badly conditioned Jacobian per step (most of the 288-shot field mission's stitch).
DENSE_MAX_PARAMS = 72
#: Central-difference step of the 3x3 pose homographies' derivatives [rad, m].
_FD_STEP = 1e-6
#: Matches whose transfer error exceeds this many sigmas after a solve are dropped.
OUTLIER_SIGMAS = 3.0
#: Most trim-and-solve rounds after the first solve.
TRIM_ROUNDS = 5
#: Weight of the held mean tilt, relative to one frame's attitude prior.
MEAN_TILT_WEIGHT = 100.0


def ground_from_pose(K: np.ndarray, R: np.ndarray, C: np.ndarray, ground_z_m: float) -> np.ndarray:
    """(3, 3) homography image pixel -> ground (x, y) [m] of a camera ``R`` (world_from_camera), centre ``C``.

    Parameters
    ----------
    K : (3, 3) ndarray
        Camera matrix [px].
    R : (3, 3) ndarray
        Rotation world <- camera (OpenCV camera axes).
    C : (3,) ndarray
        Camera centre in the world frame (ENU) [m].
    ground_z_m : float
        Height of the ground plane [m].
    """
    Rc = R.T
    t = -Rc @ C
    M = np.column_stack([Rc[:, 0], Rc[:, 1], ground_z_m * Rc[:, 2] + t])
    G = np.linalg.inv(K @ M)
    return G / G[2, 2]


def sparse_levenberg_marquardt(fun, jac, x0: np.ndarray, max_iter: int, ftol: float = 1e-8,
                               xtol: float = 1e-8, normal=None) -> np.ndarray:
    """Minimise ``0.5 |fun(x)|^2`` by Levenberg-Marquardt steps solved exactly on the sparse normal equations.

    Each step solves ``(J^T J + lam diag(J^T J)) dx = -J^T r`` with SuperLU
    (``scipy.sparse.linalg.spsolve``): for a survey's pose graph ``J^T J`` is a banded block matrix
    of 6 x 6 blocks, so a step costs about O(frames), where LSMR (``least_squares``' sparse
    trust-region solver) needed thousands of products with the badly conditioned Jacobian (the
    group's mean tilt is held only by a prior). ``lam`` shrinks 3x after an accepted step and grows
    4x after a rejected one (Marquardt's scaling by the diagonal).

    Parameters
    ----------
    fun : callable
        x (P,) -> residuals (M,).
    jac : callable or None
        x (P,) -> (M, P) sparse Jacobian (unused when ``normal`` is given).
    x0 : (P,) ndarray
    max_iter : int
        Most accepted steps (each one Jacobian, one or more residual evaluations).
    ftol, xtol : float
        Stop when the cost falls by less than ``ftol`` of itself, or the step is shorter than
        ``xtol (xtol + |x|)``.
    normal : callable, optional
        x (P,) -> ``(S, U, g)``: the normal equations ``J^T J = S + U U^T`` (``S`` sparse (P, P),
        ``U`` (P, k) dense or None: a few dense rows of ``J``, kept out of ``S`` so that its
        factorisation stays sparse, and solved through the Woodbury identity) and ``g = J^T r``,
        assembled without forming ``J``. Default: from ``jac``.

    Returns
    -------
    (P,) ndarray
    """
    from scipy import sparse
    from scipy.sparse.linalg import splu

    x = np.array(x0, float, copy=True)
    r = fun(x)
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    for _ in range(max(int(max_iter), 1)):
        if normal is not None:
            S, U, g = normal(x)
        else:
            J = sparse.csr_matrix(jac(x))
            S, U, g = (J.T @ J).tocsc(), None, J.T @ r
        diag = S.diagonal() + (0.0 if U is None else (U * U).sum(axis=1))
        diag = np.maximum(diag, 1e-12)
        while True:
            lu = splu((S + sparse.diags(lam * diag)).tocsc())
            dx = lu.solve(-g)
            if U is not None:  # (A + U U^T)^-1 b = z - Y (I + U^T Y)^-1 U^T z, z = A^-1 b, Y = A^-1 U
                Y = lu.solve(np.asfortranarray(U))
                dx = dx - Y @ np.linalg.solve(np.eye(U.shape[1]) + U.T @ Y, U.T @ dx)
            xn = x + dx
            rn = fun(xn)
            cn = 0.5 * float(rn @ rn)
            if np.isfinite(cn) and cn <= cost:
                break
            lam *= 4.0
            if lam > 1e12:
                return x
        gain = cost - cn
        x, r, cost = xn, rn, cn
        lam = max(lam / 3.0, 1e-12)
        if gain <= ftol * max(cost, 1e-300) or np.linalg.norm(dx) <= xtol * (xtol + np.linalg.norm(x)):
            break
    return x


def _apply(G: np.ndarray, uv: np.ndarray) -> np.ndarray:
    p = uv @ G[:, :2].T + G[:, 2]
    return p[:, :2] / p[:, 2:3]


def ground_from_poses(K: np.ndarray, R: np.ndarray, C: np.ndarray, ground_z_m: float) -> np.ndarray:
    """:func:`ground_from_pose` of a stack of cameras at once.

    Parameters
    ----------
    K, R : (N, 3, 3) ndarray
        Camera matrices [px] and rotations world <- camera.
    C : (N, 3) ndarray
        Camera centres (ENU) [m].
    ground_z_m : float

    Returns
    -------
    (N, 3, 3) ndarray
        Each camera's image pixel -> ground (x, y) homography, scaled so that ``G[2, 2] = 1``.
    """
    Rc = np.swapaxes(R, 1, 2)
    t = -np.einsum("nab,nb->na", Rc, C)
    M = np.stack([Rc[:, :, 0], Rc[:, :, 1], ground_z_m * Rc[:, :, 2] + t], axis=2)
    G = np.linalg.inv(K @ M)
    return G / G[:, 2:3, 2:3]


@njit(cache=True, nogil=True)
def _match_residual_kernel(blk, uhi, uhj, w, H1, H2):  # pragma: no cover (numba)
    """(M, 4) weighted transfer residuals: image i carried to j minus u_j, then j to i minus u_i."""
    M = blk.shape[0]
    r = np.zeros((M, 4))
    for m in range(M):
        b = blk[m]
        for d in range(2):
            H = H1[b] if d == 0 else H2[b]
            if d == 0:
                u0, u1, u2, t0, t1 = uhi[m, 0], uhi[m, 1], uhi[m, 2], uhj[m, 0], uhj[m, 1]
            else:
                u0, u1, u2, t0, t1 = uhj[m, 0], uhj[m, 1], uhj[m, 2], uhi[m, 0], uhi[m, 1]
            q0 = H[0, 0] * u0 + H[0, 1] * u1 + H[0, 2] * u2
            q1 = H[1, 0] * u0 + H[1, 1] * u1 + H[1, 2] * u2
            q2 = H[2, 0] * u0 + H[2, 1] * u1 + H[2, 2] * u2
            r[m, 2 * d] = (q0 / q2 - t0) * w[m]
            r[m, 2 * d + 1] = (q1 / q2 - t1) * w[m]
    return r


@njit(cache=True, nogil=True)
def _match_normal_kernel(blk, uhi, uhj, w, H1, H2, Gia, Gib, dG, pf, want_v):  # pragma: no cover (numba)
    """Per match: the 4 weighted transfer residuals and their 4 x 12 Jacobian rows (frame i's 6
    parameters, then frame j's); per pair, the sums of ``V^T V`` (12 x 12) and ``V^T r`` (12,).

    ``H1`` / ``H2`` (B, 3, 3): image i -> j and j -> i; ``Gia`` / ``Gib``: the inverse ground
    homographies of each pair's frames i and j; ``dG`` (F, 6, 3, 3) the ground homographies'
    derivatives. Direction i -> j: q = H1 u_i; d q / d theta_i = Gj^-1 dG_i u_i and
    d q / d theta_j = -Gj^-1 dG_j q; then the projective division.
    """
    M = blk.shape[0]
    B = pf.shape[0]
    r = np.zeros((M, 4))
    V = np.zeros((M if want_v else 1, 4, 12))
    JtJ = np.zeros((B, 12, 12))
    g = np.zeros((B, 12))
    Vm = np.zeros((4, 12))
    t = np.zeros(3)
    dq = np.zeros(3)
    for m in range(M):
        b = blk[m]
        fa, fb = pf[b, 0], pf[b, 1]
        for d in range(2):
            if d == 0:
                u0, u1, u2 = uhi[m, 0], uhi[m, 1], uhi[m, 2]
                t0, t1 = uhj[m, 0], uhj[m, 1]
                H = H1[b]
                Gin = Gib[b]
                own, other, oc, xc = fa, fb, 0, 6
            else:
                u0, u1, u2 = uhj[m, 0], uhj[m, 1], uhj[m, 2]
                t0, t1 = uhi[m, 0], uhi[m, 1]
                H = H2[b]
                Gin = Gia[b]
                own, other, oc, xc = fb, fa, 6, 0
            q0 = H[0, 0] * u0 + H[0, 1] * u1 + H[0, 2] * u2
            q1 = H[1, 0] * u0 + H[1, 1] * u1 + H[1, 2] * u2
            q2 = H[2, 0] * u0 + H[2, 1] * u1 + H[2, 2] * u2
            p0, p1 = q0 / q2, q1 / q2
            wm = w[m]
            r[m, 2 * d] = (p0 - t0) * wm
            r[m, 2 * d + 1] = (p1 - t1) * wm
            for side in range(2):
                f = own if side == 0 else other
                c0 = oc if side == 0 else xc
                sgn = 1.0 if side == 0 else -1.0
                v0, v1, v2 = (u0, u1, u2) if side == 0 else (q0, q1, q2)
                for p in range(6):
                    D = dG[f, p]
                    for a in range(3):
                        t[a] = D[a, 0] * v0 + D[a, 1] * v1 + D[a, 2] * v2
                    for a in range(3):
                        dq[a] = sgn * (Gin[a, 0] * t[0] + Gin[a, 1] * t[1] + Gin[a, 2] * t[2])
                    Vm[2 * d, c0 + p] = (dq[0] - p0 * dq[2]) / q2 * wm
                    Vm[2 * d + 1, c0 + p] = (dq[1] - p1 * dq[2]) / q2 * wm
        for a in range(12):
            for c in range(12):
                s_ = 0.0
                for k in range(4):
                    s_ += Vm[k, a] * Vm[k, c]
                JtJ[b, a, c] += s_
            s_ = 0.0
            for k in range(4):
                s_ += Vm[k, a] * r[m, k]
            g[b, a] += s_
        if want_v:
            V[m] = Vm
    return r, V, JtJ, g


class _Problem:
    """The refinement's residuals and sparse Jacobian, vectorised over every frame and match.

    Frames are numbered ``0..F-1`` (the sorted keys); the unknowns ``x`` (6 F,) are, per frame, a
    world-frame rotation vector [rad] and a centre shift [m]. The matches of every pair are held
    concatenated (pair by pair, in the pairs' order): ``fi``, ``fj`` (M,) the frames, ``uhi``,
    ``uhj`` (M, 3) homogeneous pixels, ``w`` (M,) the weight [1/px], ``blk`` (M,) the pair.
    """

    def __init__(self, K, R0, C0, ground_z_m, pair_frames, w_prior, w_mean):
        self.K, self.R0, self.C0, self.z = K, R0, C0, float(ground_z_m)
        self.F = len(K)
        self.pair_frames = pair_frames  # (B, 2) frame numbers of each pair
        self.w_prior, self.w_mean = w_prior, w_mean
        eye = np.eye(6) * _FD_STEP
        self._steps = np.concatenate([eye, -eye])  # (12, 6): +e_p then -e_p
        self.set_matches(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    def set_matches(self, blk, ui, uj, w) -> None:
        self.blk = np.asarray(blk, int)
        self.ui, self.uj, self.w = ui, uj, w
        self.uhi = np.c_[ui, np.ones(len(ui))]
        self.uhj = np.c_[uj, np.ones(len(uj))]
        self.fi = self.pair_frames[self.blk, 0]
        self.fj = self.pair_frames[self.blk, 1]
        self.indices = None  # the CSR pattern of jacobian(), built when first needed

    def homographies(self, x: np.ndarray) -> np.ndarray:
        """(F, 3, 3) ground_from_image of every frame at ``x``."""
        X = x.reshape(-1, 6)
        R = Rotation.from_rotvec(X[:, :3]).as_matrix() @ self.R0
        return ground_from_poses(self.K, R, self.C0 + X[:, 3:], self.z)

    def _transfers(self, G):
        Gi = np.linalg.inv(G)
        a, b = self.pair_frames[:, 0], self.pair_frames[:, 1]
        return Gi, Gi[b] @ G[a], Gi[a] @ G[b]  # image i -> j and j -> i, per pair

    def match_residuals(self, x: np.ndarray) -> np.ndarray:
        """(M, 4) symmetric transfer errors in sigmas: (i -> j) - uj, then (j -> i) - ui."""
        _, H1, H2 = self._transfers(self.homographies(x))
        return _match_residual_kernel(self.blk, self.uhi, self.uhj, self.w, np.ascontiguousarray(H1),
                                      np.ascontiguousarray(H2))

    def residuals(self, x: np.ndarray) -> np.ndarray:
        X = x.reshape(-1, 6)
        return np.concatenate([self.match_residuals(x).ravel(), (X * self.w_prior).ravel(),
                               X[:, :2].mean(0) * self.w_mean])

    def _pattern(self) -> None:
        """The Jacobian's CSR structure: each match row has frame i's 6 columns, then frame j's."""
        M, F = len(self.blk), self.F
        n_par = 6 * F
        six = np.arange(6)
        cols_m = np.concatenate([6 * self.fi[:, None] + six, 6 * self.fj[:, None] + six], axis=1)  # (M, 12)
        match_idx = np.broadcast_to(cols_m[:, None, :], (M, 4, 12)).ravel()
        prior_idx = np.arange(n_par)
        tilt_idx = np.concatenate([6 * np.arange(F), 6 * np.arange(F) + 1])
        self.indices = np.concatenate([match_idx, prior_idx, tilt_idx])
        counts = np.concatenate([np.full(4 * M, 12), np.ones(n_par, int), np.full(2, F)])
        self.indptr = np.concatenate([[0], np.cumsum(counts)])
        self.shape = (4 * M + n_par + 2, n_par)
        self._tail = np.concatenate([np.tile(self.w_prior, F), np.full(2 * F, self.w_mean / F)])

    def _derivatives(self, x: np.ndarray):
        """The kernel's inputs at ``x``: the 3x3 homographies' derivatives by central differences
        (all frames and parameters in one batch), the transfers and inverses per pair."""
        F = self.F
        X = x.reshape(-1, 6)
        Xp = (X[:, None, :] + self._steps[None]).reshape(-1, 6)
        rep = np.repeat(np.arange(F), 12)
        R = Rotation.from_rotvec(Xp[:, :3]).as_matrix() @ self.R0[rep]
        Gp = ground_from_poses(self.K[rep], R, self.C0[rep] + Xp[:, 3:], self.z).reshape(F, 12, 3, 3)
        dG = (Gp[:, :6] - Gp[:, 6:]) / (2 * _FD_STEP)  # (F, 6, 3, 3)
        Gi, H1, H2 = self._transfers(self.homographies(x))
        a, b = self.pair_frames[:, 0], self.pair_frames[:, 1]
        return (self.blk, self.uhi, self.uhj, self.w, np.ascontiguousarray(H1), np.ascontiguousarray(H2),
                np.ascontiguousarray(Gi[a]), np.ascontiguousarray(Gi[b]), np.ascontiguousarray(dG), self.pair_frames)

    def jacobian(self, x: np.ndarray):
        """The (4 M + 6 F + 2, 6 F) CSR Jacobian of :meth:`residuals` (chain rule, :func:`_match_normal_kernel`)."""
        if self.indices is None:
            self._pattern()
        if len(self.blk) == 0:
            V = np.zeros(0)
        else:
            V = _match_normal_kernel(*self._derivatives(x), True)[1]
        data = np.concatenate([V.ravel(), self._tail])
        return csr_matrix((data, self.indices, self.indptr), shape=self.shape)

    def normal(self, x: np.ndarray):
        """``(S, U, g)`` with ``J^T J = S + U U^T`` and ``g = J^T r`` at ``x``, without forming ``J``:
        the pairs' 12 x 12 blocks and the priors' diagonal in the sparse ``S``; the two mean-tilt rows
        (dense: every frame) as ``U`` (6 F, 2)."""
        F, n_par = self.F, 6 * self.F
        X = x.reshape(-1, 6)
        B = len(self.pair_frames)
        if len(self.blk):
            _, _, JtJ, gb = _match_normal_kernel(*self._derivatives(x), False)
        else:
            JtJ, gb = np.zeros((B, 12, 12)), np.zeros((B, 12))
        six = np.arange(6)
        idx = np.concatenate([6 * self.pair_frames[:, :1] + six, 6 * self.pair_frames[:, 1:] + six], axis=1)  # (B, 12)
        rows = np.concatenate([np.broadcast_to(idx[:, :, None], (B, 12, 12)).ravel(), np.arange(n_par)])
        cols = np.concatenate([np.broadcast_to(idx[:, None, :], (B, 12, 12)).ravel(), np.arange(n_par)])
        wp2 = np.tile(self.w_prior ** 2, F)
        S = coo_matrix((np.concatenate([JtJ.ravel(), wp2]), (rows, cols)), shape=(n_par, n_par)).tocsc()
        g = np.bincount(idx.ravel(), gb.ravel(), minlength=n_par) + wp2 * x
        U = np.zeros((n_par, 2))
        c = self.w_mean / F
        for a in range(2):
            U[a::6, a] = c
            g[a::6] += c * X[:, a].mean() * self.w_mean
        return S, U, g


def refine_poses(Ks: dict[int, np.ndarray], poses: dict[int, Pose], pairs, sigma: TelemetrySigma,
                 feature_sigma_px: float = 1.0, ground_z_m: float = 0.0, max_per_pair: int = 80,
                 rng=None, jacobian: str = "analytic") -> dict[int, np.ndarray]:
    """Refine every frame's camera pose jointly from its telemetry prior and the pairs' matches.

    Parameters
    ----------
    Ks : dict of int to (3, 3) ndarray
        Camera matrix of each frame [px].
    poses : dict of int to Pose
        Telemetry ``world_from_camera`` of each frame (the prior and the starting point).
    pairs : list of PairMatch
        Accepted pairs with inlier pixels ``uv_i``, ``uv_j`` (N, 2) [px]; pairs with a frame not in
        ``poses`` are ignored.
    sigma : TelemetrySigma
        The telemetry's stated 1-sigma errors (floored at 1 mm and 0.01 deg).
    feature_sigma_px : float
        1-sigma error of a matched keypoint [px].
    ground_z_m : float
        Height of the ground plane [m].
    max_per_pair : int
        At most this many matches of a pair are used (a seeded random subset).
    rng : Generator or int, optional
    jacobian : {"analytic", "numeric"}
        The chain-rule Jacobian (default), or scipy's finite differences (slow; a check).

    Returns
    -------
    dict of int to (3, 3) ndarray
        Refined ``ground_from_image`` homography of every frame in ``poses``; the group's mean tilt
        is the telemetry's (see the module notes).

    Notes
    -----
    The residuals and the Jacobian are computed for all frames and matches at once
    (:class:`_Problem`: the matches concatenated, the Jacobian's sparsity pattern built once per
    set of matches); per frame and per pair in Python loops they took 8 s of a 24-frame field
    group on a loaded machine, most of the stitch's serial part.
    """
    if jacobian not in ("analytic", "numeric"):
        raise InputError(f"jacobian: expected 'analytic' or 'numeric', got {jacobian!r}")
    keys = sorted(poses)
    num = {k: n for n, k in enumerate(keys)}
    gen = np.random.default_rng(rng)
    w_att = 1.0 / max(np.deg2rad(sigma.attitude_sigma_deg), MIN_ATTITUDE_SIGMA_RAD)
    w_xy = 1.0 / max(sigma.gps_sigma_m, MIN_POSITION_SIGMA_M)
    w_z = 1.0 / max(sigma.altitude_sigma_m, MIN_POSITION_SIGMA_M)
    w_prior = np.array([w_att, w_att, w_att, w_xy, w_xy, w_z])
    n_par = 6 * len(keys)
    w_mean = w_att * MEAN_TILT_WEIGHT * np.sqrt(len(keys))
    pair_frames, blk, ui, uj, wts = [], [], [], [], []
    for p in pairs:
        if p.i not in num or p.j not in num:
            continue
        idx = np.arange(len(p.uv_i))
        if len(idx) > max_per_pair:
            idx = gen.choice(idx, max_per_pair, replace=False)
        blk.append(np.full(len(idx), len(pair_frames)))
        pair_frames.append((num[p.i], num[p.j]))
        ui.append(np.asarray(p.uv_i, float)[idx])
        uj.append(np.asarray(p.uv_j, float)[idx])
        wts.append(np.full(len(idx), 1.0 / (np.sqrt(2.0) * feature_sigma_px)))
    prob = _Problem(np.stack([np.asarray(Ks[k], float) for k in keys]),
                    np.stack([poses[k].rotation for k in keys]), np.stack([poses[k].translation for k in keys]),
                    ground_z_m, np.array(pair_frames, int).reshape(-1, 2), w_prior, w_mean)
    cat = (lambda a, shape: np.concatenate(a) if a else np.zeros(shape))
    prob.set_matches(cat(blk, (0,)).astype(int), cat(ui, (0, 2)), cat(uj, (0, 2)), cat(wts, (0,)))

    dense = n_par <= DENSE_MAX_PARAMS
    analytic = jacobian == "analytic"

    def solve(x0, max_nfev):
        if analytic and not dense:
            return sparse_levenberg_marquardt(prob.residuals, None, x0, max_nfev, normal=prob.normal)
        jac = (lambda x: prob.jacobian(x).toarray()) if analytic else "2-point"
        return least_squares(prob.residuals, x0, jac=jac, method="trf", max_nfev=max_nfev, tr_solver="exact").x

    # Plain least squares, then rounds that drop the matches beyond a threshold and solve again from
    # there. The threshold starts at 3 robust sigmas of the current residuals (median absolute
    # deviation), so gross outliers cannot drag the first solution far enough to condemn good matches,
    # and shrinks to OUTLIER_SIGMAS. (A Huber loss from the start crawls: tens of sigmas off, every
    # residual sits in its linear tail; even from the converged start it used all of 50 evaluations.)
    x = solve(np.zeros(n_par), 100)
    for _ in range(TRIM_ROUNDS):
        worst = np.abs(prob.match_residuals(x)).max(axis=1)
        spread = 1.4826 * float(np.median(worst)) if len(worst) else 0.0
        limit = max(OUTLIER_SIGMAS, 3.0 * spread)
        keep = worst <= limit
        if keep.all():
            break
        prob.set_matches(prob.blk[keep], prob.ui[keep], prob.uj[keep], prob.w[keep])
        x = solve(x, 50)
    G = prob.homographies(x)
    return {k: G[n] for n, k in enumerate(keys)}


__all__ = ["ground_from_pose", "ground_from_poses", "refine_poses", "sparse_levenberg_marquardt"]
