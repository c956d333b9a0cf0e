"""Sub-pixel refinement of a disparity map by 1-D Lucas-Kanade on the intensities.

Winner-takes-all with a parabola through discrete costs is biased toward whole pixels ("pixel
locking"), which costs centimetres of elevation at survey baselines. Here each disparity is refined
by Gauss-Newton on the window's squared intensity difference, ``sum w (L(u) - R(u - d))^2``, with
linear interpolation of R along the row and Gaussian weights. A step that moves the estimate by more
than ``max_shift_px`` from the start, or a flat (textureless) window, keeps the starting value.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from heteronav.errors import InputError


@nb.njit(cache=True, parallel=True)
def _refine(disp, left, right, gx, half, iters, max_shift):
    h, w = disp.shape
    out = disp.copy()
    sigma = max(half / 1.5, 0.5)
    size = 2 * half + 1
    wts = np.empty((size, size), np.float32)
    for i in range(size):
        for j in range(size):
            wts[i, j] = np.exp(-((i - half) ** 2 + (j - half) ** 2) / (2.0 * sigma * sigma))
    for r in nb.prange(h):
        for c in range(w):
            d0 = disp[r, c]
            if not np.isfinite(d0):
                continue
            d = d0
            ok = True
            for _ in range(iters):
                num = 0.0
                den = 0.0
                for dr in range(-half, half + 1):
                    rr = r + dr
                    if rr < 0 or rr >= h:
                        continue
                    for dc in range(-half, half + 1):
                        cc = c + dc
                        if cc < 0 or cc >= w:
                            continue
                        x = cc - d
                        if x < 0.0 or x > w - 1.0:
                            continue
                        x0 = int(x)
                        if x0 >= w - 1:
                            x0 = w - 2
                        f = x - x0
                        rv = right[rr, x0] * (1.0 - f) + right[rr, x0 + 1] * f
                        g = gx[rr, x0] * (1.0 - f) + gx[rr, x0 + 1] * f
                        wt = wts[dr + half, dc + half]
                        e = left[rr, cc] - rv
                        num += wt * e * g
                        den += wt * g * g
                if den < 1e-6:
                    ok = False
                    break
                # e(d + s) ~ e + g s with g = dR/du at u - d, so the Gauss-Newton step is s = -sum(w e g) / sum(w g g)
                step = num / den
                d = d - step
                if abs(d - d0) > max_shift:
                    ok = False
                    break
                if abs(step) < 1e-3:
                    break
            if ok:
                out[r, c] = d
    return out


def refine_subpixel(disp: np.ndarray, left: np.ndarray, right: np.ndarray, window_px: int = 9,
                    iters: int = 5, max_shift_px: float = 1.0) -> np.ndarray:
    """Refine a disparity map to sub-pixel accuracy on the grey intensities.

    Parameters
    ----------
    disp : (H, W) float ndarray
        Starting disparity [px], NaN invalid (stays NaN).
    left, right : (H, W) float ndarray
        Grey images of the rectified pair.
    window_px : int
        Odd side of the matching window.
    iters : int
        Gauss-Newton iterations at most.
    max_shift_px : float
        Largest accepted change from the start [px].

    Returns
    -------
    (H, W) float32 ndarray

    Raises
    ------
    InputError
        If the shapes differ or ``window_px`` is not odd and >= 3.

    Examples
    --------
    >>> u = np.arange(80.0)
    >>> texture = lambda x: 100 + 40 * np.sin(0.7 * x) + 30 * np.sin(0.31 * x + 1)
    >>> right = np.tile(texture(u), (9, 1)).astype(np.float32)
    >>> left = np.tile(texture(u - 3.4), (9, 1)).astype(np.float32)
    >>> d = refine_subpixel(np.full((9, 80), 3.0, np.float32), left, right, 7)
    >>> round(float(d[4, 40]), 2)
    3.4
    """
    d = np.ascontiguousarray(disp, dtype=np.float32)
    lf = np.ascontiguousarray(left, dtype=np.float32)
    rf = np.ascontiguousarray(right, dtype=np.float32)
    if d.ndim != 2 or lf.shape != d.shape or rf.shape != d.shape:
        raise InputError(f"left: expected grey images of the disparity's shape {d.shape}, got {lf.shape}, {rf.shape}")
    if window_px < 3 or window_px % 2 == 0:
        raise InputError(f"window_px: expected an odd size >= 3, got {window_px}")
    gx = np.zeros_like(rf)
    gx[:, 1:-1] = 0.5 * (rf[:, 2:] - rf[:, :-2])
    return _refine(d, lf, rf, gx, int(window_px) // 2, int(iters), float(max_shift_px))
