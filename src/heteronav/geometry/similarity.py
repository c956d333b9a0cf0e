"""Least-squares similarity between two point sets (Umeyama 1991), in any dimension."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from heteronav.errors import InputError


def umeyama(src: ArrayLike, dst: ArrayLike) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``dst ≈ s R src + t`` minimising the squared distances, without reflection.

    Parameters
    ----------
    src, dst : (N, D) array_like
        Corresponding points, N >= 2 (N > D for a unique rotation).

    Returns
    -------
    s : float
    R : (D, D) ndarray
        A rotation (det +1).
    t : (D,) ndarray

    Examples
    --------
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> s, R, t = umeyama(a, 2 * a + [1, 2, 3])
    >>> round(s, 6), np.allclose(R, np.eye(3)), np.allclose(t, [1, 2, 3])
    (2.0, True, True)
    """
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if src.ndim != 2 or src.shape != dst.shape or len(src) < 2:
        raise InputError(f"src: expected two (N, D) arrays of the same shape with N >= 2, got {src.shape} and {dst.shape}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, D, Vt = np.linalg.svd(b.T @ a / len(src))
    S = np.eye(src.shape[1])
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1, -1] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / max((a ** 2).sum(1).mean(), 1e-300))
    return s, R, mu_d - s * R @ mu_s


def similarity_matrix(src: ArrayLike, dst: ArrayLike) -> np.ndarray:
    """The :func:`umeyama` similarity as a homogeneous (D+1, D+1) matrix."""
    s, R, t = umeyama(src, dst)
    d = len(t)
    S = np.eye(d + 1)
    S[:d, :d] = s * R
    S[:d, d] = t
    return S


__all__ = ["similarity_matrix", "umeyama"]
