"""Fit percentage in the MATLAB ``compare`` sense."""

from __future__ import annotations

import numpy as np


def fit_percent(y, y_hat) -> np.ndarray:
    """``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` per output column (NRMSE fit).

    Parameters
    ----------
    y, y_hat : (N,) or (N, p) array_like
        Measured and predicted outputs.

    Returns
    -------
    float or (p,) ndarray
        100 is a perfect fit, 0 is no better than the mean, negative is worse. ``nan`` where the
        prediction is not finite.

    Examples
    --------
    >>> float(fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 2.0]))
    100.0
    """
    y = np.asarray(y, float)
    yh = np.asarray(y_hat, float)
    with np.errstate(all="ignore"):
        num = np.linalg.norm(y - yh, axis=0)
        den = np.linalg.norm(y - y.mean(axis=0), axis=0)
        out = 100.0 * (1.0 - num / np.where(den > 0, den, np.nan))
    out = np.where(np.all(np.isfinite(yh), axis=0), out, np.nan)
    return float(out) if np.ndim(out) == 0 else out
