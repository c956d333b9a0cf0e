"""MISO ARX models by least squares, their free-run simulation and k-step-ahead prediction.

For each output ``y`` and inputs ``u_1..u_m`` (deviations from their estimation means):

    y(t) + a_1 y(t-1) + ... + a_na y(t-na) = sum_j sum_{i=0}^{nb-1} b_{j,i} u_j(t - nk - i) + e(t)

One common denominator per output, so each output carries ``m`` transfer functions
``B_j(q) / A(q)``; four inputs and six outputs give the thesis's 24.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.errors import InputError

#: A free-run simulation whose magnitude exceeds this many times the data range is stopped.
DIVERGENCE_FACTOR = 1e6


@dataclass(frozen=True)
class ArxModel:
    """A MISO ARX model of one output.

    Attributes
    ----------
    a : (na,) ndarray
        Denominator coefficients ``a_1..a_na``.
    b : (m, nb) ndarray
        Numerator coefficients per input.
    nk : int
        Input delay [samples].
    u_mean : (m,) ndarray
    y_mean : float
        Offsets removed before fitting.
    """

    a: np.ndarray
    b: np.ndarray
    nk: int
    u_mean: np.ndarray
    y_mean: float

    @property
    def poles(self) -> np.ndarray:
        """Roots of ``A(q)`` (discrete poles)."""
        return np.roots(np.r_[1.0, self.a]) if len(self.a) else np.array([])

    def transfer_functions(self) -> list[dict]:
        """Per input: ``{"num": [...], "den": [...]}`` in powers of ``q^-1`` (with the delay)."""
        den = np.r_[1.0, self.a].tolist()
        return [{"num": np.r_[np.zeros(self.nk), bj].tolist(), "den": den} for bj in self.b]

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {"a": self.a.tolist(), "b": self.b.tolist(), "nk": self.nk, "u_mean": self.u_mean.tolist(),
                "y_mean": self.y_mean, "transfer_functions": self.transfer_functions()}


def _regressors(y, u, na, nb, nk, start):
    n = len(y)
    rows = np.arange(start, n)
    cols = [-y[rows - i] for i in range(1, na + 1)]
    for j in range(u.shape[1]):
        cols += [u[rows - nk - i, j] for i in range(nb)]
    return np.column_stack(cols) if cols else np.zeros((len(rows), 0)), rows


def fit_arx(y, u, na: int = 2, nb: int = 2, nk: int = 1) -> ArxModel:
    """Least-squares ARX fit of one output.

    Parameters
    ----------
    y : (N,) array_like
        Output samples.
    u : (N, m) array_like
        Input samples.
    na, nb, nk : int
        Orders and delay (``nk >= 0``; ``nb >= 1``).

    Returns
    -------
    ArxModel

    Raises
    ------
    InputError
        For bad orders or too few samples for the number of parameters.
    """
    y = np.asarray(y, float)
    u = np.asarray(u, float)
    if na < 0 or nb < 1 or nk < 0:
        raise InputError(f"na, nb, nk: expected na >= 0, nb >= 1, nk >= 0, got {na}, {nb}, {nk}")
    start = max(na, nk + nb - 1, 1)
    n_params = na + nb * u.shape[1]
    if len(y) - start < 2 * n_params:
        raise InputError(f"log: expected at least {start + 2 * n_params} samples for ARX orders "
                         f"na={na}, nb={nb}, got {len(y)}")
    u_mean, y_mean = u.mean(axis=0), float(y.mean())
    phi, rows = _regressors(y - y_mean, u - u_mean, na, nb, nk, start)
    theta, *_ = np.linalg.lstsq(phi, (y - y_mean)[rows], rcond=None)
    return ArxModel(a=theta[:na].copy(), b=theta[na:].reshape(u.shape[1], nb), nk=nk, u_mean=u_mean, y_mean=y_mean)


def simulate_arx(model: ArxModel, u, y_init) -> np.ndarray:
    """Free-run (simulation) output: past outputs are the model's own.

    Parameters
    ----------
    u : (N, m) array_like
        Inputs over the simulated span, preceded by enough history: the first ``h`` rows are
        history, where ``h = len(y_init)``.
    y_init : (h,) array_like
        Measured outputs over the history rows (initial conditions).

    Returns
    -------
    (N - h,) ndarray
        Simulated output after the history. Stops (fills with ``nan``) if it diverges.
    """
    uu = np.asarray(u, float) - model.u_mean
    h = len(y_init)
    y = np.empty(len(uu))
    y[:h] = np.asarray(y_init, float) - model.y_mean
    na, nb, nk = len(model.a), model.b.shape[1], model.nk
    scale = DIVERGENCE_FACTOR * max(np.max(np.abs(y[:h])), 1.0)
    # Input contribution for all t at once.
    forced = np.zeros(len(uu))
    for j in range(uu.shape[1]):
        for i in range(nb):
            lag = nk + i
            forced[lag:] += model.b[j, i] * uu[: len(uu) - lag, j]
    for t in range(h, len(uu)):
        acc = forced[t]
        for i in range(1, na + 1):
            acc -= model.a[i - 1] * y[t - i]
        y[t] = acc
        if abs(acc) > scale:
            y[t:] = np.nan
            break
    return y[h:] + model.y_mean


def predict_arx(model: ArxModel, y, u, k: int) -> np.ndarray:
    """k-step-ahead prediction ``y_hat(t | t - k)``: measured outputs up to ``t - k``, then the
    model's own predictions.

    Parameters
    ----------
    y : (N,) array_like
        Measured outputs (with history before the span of interest).
    u : (N, m) array_like
        Inputs.
    k : int
        Horizon [samples], ``k >= 1``.

    Returns
    -------
    (N,) ndarray
        Predictions; the first ``max lag + k`` entries equal the measurements (no prediction).
    """
    if k < 1:
        raise InputError(f"k: expected >= 1, got {k}")
    yy = np.asarray(y, float) - model.y_mean
    uu = np.asarray(u, float) - model.u_mean
    na, nb, nk = len(model.a), model.b.shape[1], model.nk
    n = len(yy)
    forced = np.zeros(n)
    for j in range(uu.shape[1]):
        for i in range(nb):
            lag = nk + i
            forced[lag:] += model.b[j, i] * uu[: n - lag, j]
    # P[j][t] = y_hat(t | t - j); P[0] = y.
    preds = [yy]
    for j in range(1, k + 1):
        cur = forced.copy()
        for i in range(1, na + 1):
            src = preds[max(j - i, 0)]
            cur[i:] -= model.a[i - 1] * src[:-i]
        preds.append(cur)
    out = preds[k] + model.y_mean
    warm = max(na, nk + nb - 1) + k
    out[:warm] = np.asarray(y, float)[:warm]
    return out
