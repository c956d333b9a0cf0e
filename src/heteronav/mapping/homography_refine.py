"""Joint least-squares refinement of every frame's homography over all inlier matches (``features``)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from heteronav.geometry.homography import apply_homography
from heteronav.mapping.frames import Frame
from heteronav.mapping.pair_match import PairMatch
from heteronav.mapping.priors import control_points

#: Joint refinements with at most this many parameters use a dense Jacobian (faster when small).
DENSE_REFINE_MAX_PARAMS = 800


def _normaliser(frame: Frame) -> np.ndarray:
    s = 2.0 / max(frame.camera.width, frame.camera.height)
    return np.array([[s, 0, -s * frame.camera.width / 2], [0, s, -s * frame.camera.height / 2], [0, 0, 1.0]])


def _compose(G0: np.ndarray, T: np.ndarray, T_inv: np.ndarray, d: np.ndarray) -> np.ndarray:
    D = np.eye(3) + np.array([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], 0.0]])
    return G0 @ T_inv @ D @ T


_PARAM_INDEX = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1))


def _homog(uv: np.ndarray) -> np.ndarray:
    return np.c_[uv, np.ones(len(uv))]


def refine_placements(frames: list[Frame], G_init: dict[int, np.ndarray], pairs: list[PairMatch],
                      fixed: set[int], scale: dict[int, float], priors: dict[int, np.ndarray] | None = None,
                      prior_sigma: dict[int, float] | None = None, max_per_pair: int = 80, rng=None) -> dict[int, np.ndarray]:
    """Joint least squares over every frame's homography.

    Residuals: for each inlier match ``(uv_i, uv_j)``, ``(G_i uv_i - G_j uv_j) / scale`` (in the
    output frame's units, divided by the 1-sigma match error ``scale``), and, for frames with a
    prior, ``(G_i p - G_prior p) / prior_sigma`` at the image corners and centre. The Jacobian
    is analytic and sparse (trust-region reflective, LSMR), with a Huber loss at 3 sigma.
    """
    free = [k for k in sorted(G_init) if k not in fixed]
    if not free:
        return dict(G_init)
    col = {k: 8 * n for n, k in enumerate(free)}
    gen = np.random.default_rng(rng)
    T = {k: _normaliser(frames[k]) for k in G_init}
    Ti = {k: np.linalg.inv(v) for k, v in T.items()}
    blocks = []
    for p in pairs:
        if p.i not in G_init or p.j not in G_init or (p.i in fixed and p.j in fixed):
            continue
        idx = np.arange(len(p.uv_i))
        if len(idx) > max_per_pair:
            idx = gen.choice(idx, max_per_pair, replace=False)
        w = 1.0 / np.sqrt(0.5 * (scale[p.i] ** 2 + scale[p.j] ** 2))
        blocks.append(("pair", p.i, p.j, p.uv_i[idx], p.uv_j[idx], w))
    if priors:
        for k in free:
            if k in priors:
                blocks.append(("prior", k, -1, control_points(frames[k]), apply_homography(priors[k], control_points(frames[k])),
                               1.0 / prior_sigma[k]))
    n_res = sum(2 * len(b[3]) for b in blocks)
    if n_res == 0:
        return dict(G_init)
    A = {k: G_init[k] @ Ti[k] for k in G_init}
    Y = [(_homog(b[3]) @ T[b[1]].T, None if b[0] == "prior" else _homog(b[4]) @ T[b[2]].T) for b in blocks]

    def project(x, k, y):
        """Projected points (n, 2), and (n, 8, 2) derivatives w.r.t. frame k's 8 parameters (or None)."""
        D = np.eye(3)
        if k in col:
            d = x[col[k]:col[k] + 8]
            D = D + np.array([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], 0.0]])
        z = y @ D.T
        w = z @ A[k].T
        p = w[:, :2] / w[:, 2:3]
        if k not in col:
            return p, None
        J = np.empty((len(y), 8, 2))
        for n_, (a, b) in enumerate(_PARAM_INDEX):
            dw = A[k][:, a][None, :] * y[:, b:b + 1]
            J[:, n_, :] = (dw[:, :2] - p * dw[:, 2:3]) / w[:, 2:3]
        return p, J

    def residuals(x):
        out = []
        for (kind, i, j, a, b, w), (yi, yj) in zip(blocks, Y):
            pi, _ = project(x, i, yi)
            if kind == "pair":
                pj, _ = project(x, j, yj)
                out.append(((pi - pj) * w).ravel())
            else:
                out.append(((pi - b) * w).ravel())
        return np.concatenate(out)

    def jacobian(x):
        rows, cols, vals = [], [], []
        r0 = 0
        for (kind, i, j, a, b, w), (yi, yj) in zip(blocks, Y):
            n = len(a)
            ridx = r0 + np.arange(2 * n).reshape(n, 2)
            for k, y, sgn in ((i, yi, 1.0), (j, yj, -1.0)):
                if k < 0 or y is None or k not in col:
                    continue
                _, J = project(x, k, y)
                rr = np.broadcast_to(ridx[:, None, :], (n, 8, 2))
                cc = np.broadcast_to((col[k] + np.arange(8))[None, :, None], (n, 8, 2))
                rows.append(rr.ravel())
                cols.append(cc.ravel())
                vals.append((sgn * w * J).ravel())
            r0 += 2 * n
        J = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n_res, 8 * len(free))).tocsr()
        return J.toarray() if dense else J

    dense = 8 * len(free) <= DENSE_REFINE_MAX_PARAMS

    def current(x, k):
        if k in col:
            return _compose(G_init[k], T[k], Ti[k], x[col[k]:col[k] + 8])
        return G_init[k]

    res = least_squares(residuals, np.zeros(8 * len(free)), jac=jacobian, method="trf", loss="huber",
                        f_scale=3.0, x_scale="jac", max_nfev=50,
                        tr_solver="exact" if dense else "lsmr")
    out = dict(G_init)
    for k in free:
        G = current(res.x, k)
        out[k] = G / G[2, 2]
    return out


__all__ = ["DENSE_REFINE_MAX_PARAMS", "refine_placements"]
