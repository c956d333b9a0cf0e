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
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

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
                               xtol: float = 1e-8) -> np.ndarray:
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
    jac : callable
        x (P,) -> (M, P) sparse Jacobian.
    x0 : (P,) ndarray
    max_iter : int
        Most accepted steps (each one Jacobian, one or more residual evaluations).
    ftol, xtol : float
        Stop when the cost falls by less than ``ftol`` of itself, or the step is shorter than
        ``xtol (xtol + |x|)``.

    Returns
    -------
    (P,) ndarray
    """
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    x = np.array(x0, float, copy=True)
    r = fun(x)
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    for _ in range(max(int(max_iter), 1)):
        J = sparse.csr_matrix(jac(x))
        JtJ = (J.T @ J).tocsc()
        g = J.T @ r
        diag = np.maximum(JtJ.diagonal(), 1e-12)
        while True:
            dx = spsolve((JtJ + sparse.diags(lam * diag)).tocsc(), -g)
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
    """
    if jacobian not in ("analytic", "numeric"):
        raise InputError(f"jacobian: expected 'analytic' or 'numeric', got {jacobian!r}")
    keys = sorted(poses)
    col = {k: 6 * n for n, k in enumerate(keys)}
    gen = np.random.default_rng(rng)
    R0 = {k: poses[k].rotation for k in keys}
    C0 = {k: poses[k].translation for k in keys}
    blocks = []
    for p in pairs:
        if p.i not in col or p.j not in col:
            continue
        idx = np.arange(len(p.uv_i))
        if len(idx) > max_per_pair:
            idx = gen.choice(idx, max_per_pair, replace=False)
        blocks.append((p.i, p.j, np.asarray(p.uv_i, float)[idx], np.asarray(p.uv_j, float)[idx],
                       1.0 / (np.sqrt(2.0) * feature_sigma_px)))
    w_att = 1.0 / max(np.deg2rad(sigma.attitude_sigma_deg), MIN_ATTITUDE_SIGMA_RAD)
    w_xy = 1.0 / max(sigma.gps_sigma_m, MIN_POSITION_SIGMA_M)
    w_z = 1.0 / max(sigma.altitude_sigma_m, MIN_POSITION_SIGMA_M)
    w_prior = np.array([w_att, w_att, w_att, w_xy, w_xy, w_z])
    n_par = 6 * len(keys)

    def g_of(k, d):
        R = Rotation.from_rotvec(d[:3]).as_matrix() @ R0[k]
        return ground_from_pose(Ks[k], R, C0[k] + d[3:], ground_z_m)

    def homographies(x):
        return {k: g_of(k, x[col[k]:col[k] + 6]) for k in keys}

    def match_residuals(x, blocks):
        """Per block, the (n, 4) symmetric transfer errors in sigmas."""
        G = homographies(x)
        Gi = {k: np.linalg.inv(v) for k, v in G.items()}
        return [np.c_[_apply(Gi[j] @ G[i], ui) - uj, _apply(Gi[i] @ G[j], uj) - ui] * w
                for i, j, ui, uj, w in blocks]

    def solve(x0, blocks, max_nfev):
        n_match = sum(4 * len(b[2]) for b in blocks)
        n_res = n_match + n_par + 2
        w_mean = w_att * MEAN_TILT_WEIGHT * np.sqrt(len(keys))
        homog = [(np.c_[ui, np.ones(len(ui))], np.c_[uj, np.ones(len(uj))]) for _, _, ui, uj, _ in blocks]

        def residuals(x):
            out = [r.ravel() for r in match_residuals(x, blocks)]
            out.append((x.reshape(-1, 6) * w_prior).ravel())
            out.append(x.reshape(-1, 6)[:, :2].mean(0) * w_mean)
            return np.concatenate(out)

        def jac(x):
            # d G_k / d param by central differences of the 3x3 (cheap), then the chain rule through
            # the transfer homographies and the projective division, analytically and vectorised
            G = homographies(x)
            Gi = {k: np.linalg.inv(v) for k, v in G.items()}
            dG = {}
            for k in keys:
                d = x[col[k]:col[k] + 6]
                e = np.eye(6) * _FD_STEP
                dG[k] = np.stack([(g_of(k, d + e[p]) - g_of(k, d - e[p])) / (2 * _FD_STEP) for p in range(6)])
            rows, cols, vals = [], [], []
            r0 = 0
            for (i, j, ui, uj, w), (hi, hj) in zip(blocks, homog):
                n = len(ui)
                idx = r0 + np.arange(4 * n).reshape(n, 4)
                H1 = Gi[j] @ G[i]  # image i -> image j
                H2 = Gi[i] @ G[j]
                for c0, uh, H, own, other in ((0, hi, H1, i, j), (2, hj, H2, j, i)):
                    q = uh @ H.T
                    pr = q[:, :2] / q[:, 2:3]
                    Ginv_other = Gi[other]
                    for frame, dH in ((own, Ginv_other @ dG[own]), (other, -Ginv_other @ dG[other] @ H)):
                        dq = np.einsum("nk,pak->pna", uh, dH)  # (6, n, 3)
                        dpi = (dq[:, :, :2] - pr[None] * dq[:, :, 2:3]) / q[None, :, 2:3] * w  # (6, n, 2)
                        rr = np.broadcast_to(idx[None, :, c0:c0 + 2], (6, n, 2))
                        cc = np.broadcast_to((col[frame] + np.arange(6))[:, None, None], (6, n, 2))
                        rows.append(rr.ravel())
                        cols.append(cc.ravel())
                        vals.append(dpi.ravel())
                r0 += 4 * n
            pr_rows = n_match + np.arange(n_par)
            rows.append(pr_rows)
            cols.append(np.arange(n_par))
            vals.append(np.tile(w_prior, len(keys)))
            for a in range(2):
                rows.append(np.full(len(keys), n_res - 2 + a))
                cols.append(np.array([col[k] + a for k in keys]))
                vals.append(np.full(len(keys), w_mean / len(keys)))
            J = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(n_res, n_par)).tocsr()
            return J.toarray() if dense else J

        dense = n_par <= DENSE_MAX_PARAMS
        analytic = jacobian == "analytic"
        if analytic and not dense:
            return sparse_levenberg_marquardt(residuals, jac, x0, max_nfev)
        return least_squares(residuals, x0, jac=jac if analytic else "2-point", method="trf",
                             max_nfev=max_nfev, tr_solver="exact").x

    # Plain least squares, then rounds that drop the matches beyond a threshold and solve again from
    # there. The threshold starts at 3 robust sigmas of the current residuals (median absolute
    # deviation), so gross outliers cannot drag the first solution far enough to condemn good matches,
    # and shrinks to OUTLIER_SIGMAS. (A Huber loss from the start crawls: tens of sigmas off, every
    # residual sits in its linear tail; even from the converged start it used all of 50 evaluations.)
    x = solve(np.zeros(n_par), blocks, 100)
    for _ in range(TRIM_ROUNDS):
        worst = [np.abs(r).max(axis=1) for r in match_residuals(x, blocks)]
        spread = 1.4826 * float(np.median(np.concatenate(worst))) if worst else 0.0
        limit = max(OUTLIER_SIGMAS, 3.0 * spread)
        keep = [w <= limit for w in worst]
        if all(k.all() for k in keep):
            break
        blocks = [(i, j, ui[k], uj[k], w) for (i, j, ui, uj, w), k in zip(blocks, keep) if k.any()]
        x = solve(x, blocks, 50)
    return homographies(x)

__all__ = ["ground_from_pose", "refine_poses", "sparse_levenberg_marquardt"]
