"""N4SID subspace identification (our own implementation) with an innovation-form Kalman gain.

Steps (Van Overschee and De Moor, 1994, the unweighted N4SID variant):

1. Block Hankel matrices of past and future inputs and outputs, ``i`` block rows each.
2. Oblique projection of the future outputs along the future inputs onto the past data,
   ``O_i = Yf /_{Uf} [Up; Yp]``, from one least-squares regression of ``Yf`` on ``[Wp; Uf]``.
3. SVD of ``O_i``; the ``n`` dominant directions give the extended observability matrix and the
   state sequence ``X_i = Gamma_i^+ O_i``.
4. ``A, B, C, D`` by least squares from ``[X_{t+1}; Y_t] = [A B; C D] [X_t; U_t]`` on consecutive
   state columns; noise covariances from the residuals, and the Kalman gain from the Riccati
   equation.

It is tested on systems with known poles (``tests/vehicles/test_sysid.py``). Like every subspace
method it is biased on closed-loop data when the input is correlated with past noise: use it on
reference-to-output data, not on motor-speed-to-output data from a flight under feedback.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from heteronav.errors import InputError


@dataclass(frozen=True)
class StateSpaceModel:
    """Discrete innovation-form model ``x+ = A x + B u + K e``, ``y = C x + D u + e``, in the
    original (unscaled) units, around the offsets ``u_mean``, ``y_mean``.

    Attributes
    ----------
    A (n, n), B (n, m), C (p, n), D (p, m), K (n, p) : ndarray
    u_mean (m,), y_mean (p,) : ndarray
    dt_s : float
        Sample time [s].
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray
    u_mean: np.ndarray
    y_mean: np.ndarray
    dt_s: float

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A``."""
        return np.linalg.eigvals(self.A)

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}


def _hankel(data: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    """Block Hankel matrix: block row r holds data[start + r : start + r + cols].T."""
    return np.vstack([data[start + r: start + r + cols].T for r in range(rows)])


def n4sid(y, u, order: int, block_rows: int = 10, dt_s: float = 1.0, feedthrough: bool = False) -> StateSpaceModel:
    """Identify a state-space model of ``order`` states by N4SID.

    Parameters
    ----------
    y : (N, p) array_like
        Outputs.
    u : (N, m) array_like
        Inputs.
    order : int
        Number of states ``n`` (``1 <= n <= block_rows * p``).
    block_rows : int
        Block rows ``i`` of the Hankel matrices (past and future horizon).
    dt_s : float
        Sample time stored with the model [s].
    feedthrough : bool
        Estimate ``D``; otherwise ``D = 0``.

    Returns
    -------
    StateSpaceModel

    Raises
    ------
    InputError
        For a bad order or too few samples.
    """
    y = np.asarray(y, float)
    u = np.asarray(u, float)
    if y.ndim == 1:
        y = y[:, None]
    if u.ndim == 1:
        u = u[:, None]
    n_s, p = y.shape
    m = u.shape[1]
    i = int(block_rows)
    if not 1 <= order <= i * p:
        raise InputError(f"order: expected 1 <= order <= block_rows * outputs = {i * p}, got {order}")
    j = n_s - 2 * i + 1
    if j < 2 * i * (m + p) + order:
        raise InputError(f"log: expected at least {2 * i + 2 * i * (m + p) + order} samples for N4SID with "
                         f"{i} block rows, got {n_s}")
    u_mean, y_mean = u.mean(axis=0), y.mean(axis=0)
    u_scale = np.where(u.std(axis=0) > 0, u.std(axis=0), 1.0)
    y_scale = np.where(y.std(axis=0) > 0, y.std(axis=0), 1.0)
    us = (u - u_mean) / u_scale
    ys = (y - y_mean) / y_scale
    Up, Uf = _hankel(us, 0, i, j), _hankel(us, i, i, j)
    Yp, Yf = _hankel(ys, 0, i, j), _hankel(ys, i, i, j)
    Wp = np.vstack([Up, Yp])
    reg = np.vstack([Wp, Uf])
    L, *_ = np.linalg.lstsq(reg.T, Yf.T, rcond=None)
    Lw = L[: Wp.shape[0]].T
    O = Lw @ Wp
    U_svd, s, Vt = np.linalg.svd(O, full_matrices=False)
    gamma = U_svd[:, :order] * np.sqrt(s[:order])
    X = np.linalg.pinv(gamma) @ O  # states at times i .. i + j - 1
    Xt, Xn = X[:, :-1], X[:, 1:]
    Ut = us[i: i + j - 1].T
    Yt = ys[i: i + j - 1].T
    if feedthrough:
        regs = np.vstack([Xt, Ut])
        theta, *_ = np.linalg.lstsq(regs.T, np.vstack([Xn, Yt]).T, rcond=None)
        theta = theta.T
        A, B = theta[:order, :order], theta[:order, order:]
        C, D = theta[order:, :order], theta[order:, order:]
    else:
        th1, *_ = np.linalg.lstsq(np.vstack([Xt, Ut]).T, Xn.T, rcond=None)
        A, B = th1.T[:, :order], th1.T[:, order:]
        th2, *_ = np.linalg.lstsq(Xt.T, Yt.T, rcond=None)
        C, D = th2.T, np.zeros((p, m))
    W = Xn - A @ Xt - B @ Ut
    V = Yt - C @ Xt - D @ Ut
    cov = np.cov(np.vstack([W, V]))
    Qn, Sn, Rn = cov[:order, :order], cov[:order, order:], cov[order:, order:]
    Rn = Rn + 1e-9 * np.eye(p)
    try:
        P = scipy.linalg.solve_discrete_are(A.T, C.T, Qn, Rn, s=Sn)
        K = (A @ P @ C.T + Sn) @ np.linalg.inv(C @ P @ C.T + Rn)
    except (np.linalg.LinAlgError, ValueError):
        K = np.zeros((order, p))
    # Undo the scaling: u_s = (u - u_mean)/u_scale, y = y_scale * y_s + y_mean.
    B = B / u_scale[None, :]
    D = (y_scale[:, None] * D) / u_scale[None, :]
    C = y_scale[:, None] * C
    K = K / y_scale[None, :]
    return StateSpaceModel(A=A, B=B, C=C, D=D, K=K, u_mean=u_mean, y_mean=y_mean, dt_s=float(dt_s))


def _run_predictor(model: StateSpaceModel, y, u, x0=None) -> tuple[np.ndarray, np.ndarray]:
    """One-step predictor states x(t|t-1) for all t, and the state after the last sample."""
    yy = np.asarray(y, float) - model.y_mean
    uu = np.asarray(u, float) - model.u_mean
    n = model.A.shape[0]
    x = np.zeros(n) if x0 is None else x0.copy()
    xs = np.empty((len(yy), n))
    Ak = model.A - model.K @ model.C
    Bk = model.B - model.K @ model.D
    for t in range(len(yy)):
        xs[t] = x
        x = Ak @ x + Bk @ uu[t] + model.K @ yy[t]
    return xs, x


def simulate_ss(model: StateSpaceModel, u, x0=None) -> np.ndarray:
    """Free-run output for inputs ``u`` (N, m) from state ``x0`` (default 0). Returns (N, p)."""
    uu = np.asarray(u, float) - model.u_mean
    x = np.zeros(model.A.shape[0]) if x0 is None else np.asarray(x0, float).copy()
    out = np.empty((len(uu), model.C.shape[0]))
    for t in range(len(uu)):
        out[t] = model.C @ x + model.D @ uu[t]
        x = model.A @ x + model.B @ uu[t]
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 1e12:
            out[t + 1:] = np.nan
            break
    return out + model.y_mean


def initial_state(model: StateSpaceModel, y_hist, u_hist) -> np.ndarray:
    """State at the end of a history, from the Kalman predictor run over it."""
    return _run_predictor(model, y_hist, u_hist)[1]


def predict_ss(model: StateSpaceModel, y, u, k: int, x0=None) -> np.ndarray:
    """k-step-ahead prediction ``y_hat(t | t - k)`` with the innovation-form predictor. (N, p)."""
    if k < 1:
        raise InputError(f"k: expected >= 1, got {k}")
    uu = np.asarray(u, float) - model.u_mean
    xs, _ = _run_predictor(model, y, u, x0)  # x(t | t-1)
    # Propagate x(t-k+1 | t-k) forward k-1 steps without measurements: X[t] = x(t | t-k).
    X = xs.copy()
    for _ in range(k - 1):
        nxt = X[:-1] @ model.A.T + uu[:-1] @ model.B.T
        X = np.vstack([xs[:1], nxt])
    return X @ model.C.T + uu @ model.D.T + model.y_mean
