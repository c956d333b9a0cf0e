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

# reassociation (vectorised sums) without assuming finite values: NaN marks invalid disparities
_FAST = {"reassoc", "contract", "arcp", "nsz"}


@nb.njit(cache=True, fastmath=_FAST, inline="always")
def _window_sums(left, right, gx, w1, r, c, d, r_lo, r_hi, half):
    """``sum w e g`` and ``sum w g g`` over the window of pixel (r, c) at disparity ``d``."""
    w = left.shape[1]
    # The whole window is sampled at one fractional offset, x = c + dc - d: the interpolation
    # weight ``f`` and the integer base are shared, and clipping to the image is a range of dc.
    x = c - d
    base = int(np.floor(x))
    f = x - base
    dc_lo = max(-half, -c, -base)
    if f > 0.0:
        dc_hi = min(half, w - 1 - c, w - 2 - base)
    else:
        dc_hi = min(half, w - 1 - c, w - 1 - base)
    num = 0.0
    den = 0.0
    g1 = 1.0 - f
    for dr in range(r_lo, r_hi + 1):
        rr = r + dr
        sn = 0.0
        sd = 0.0
        if f > 0.0:
            for dc in range(dc_lo, dc_hi + 1):
                x0 = base + dc
                g = gx[rr, x0] * g1 + gx[rr, x0 + 1] * f
                e = left[rr, c + dc] - (right[rr, x0] * g1 + right[rr, x0 + 1] * f)
                wt = w1[dc + half]
                sn += wt * e * g
                sd += wt * g * g
        else:
            for dc in range(dc_lo, dc_hi + 1):
                x0 = base + dc
                g = gx[rr, x0]
                e = left[rr, c + dc] - right[rr, x0]
                wt = w1[dc + half]
                sn += wt * e * g
                sd += wt * g * g
        num += w1[dr + half] * sn
        den += w1[dr + half] * sd
    return num, den


@nb.njit(cache=True, parallel=True, fastmath=_FAST)
def _refine(disp, left, right, gx, half, iters, max_shift, stride):
    h, w = disp.shape
    out = disp.copy()
    sigma = max(half / 1.5, 0.5)
    size = 2 * half + 1
    # the Gaussian window is separable: w(dr, dc) = w1[dr] w1[dc]
    w1 = np.empty(size, np.float64)
    for i in range(size):
        w1[i] = np.exp(-((i - half) ** 2) / (2.0 * sigma * sigma))
    for ru in nb.prange((h + stride - 1) // stride):
        r = np.int64(ru) * stride  # the prange index may be unsigned: -r must not wrap
        r_lo = max(-half, -r)
        r_hi = min(half, h - 1 - r)
        for c in range(0, w, stride):
            d0 = disp[r, c]
            if not np.isfinite(d0):
                continue
            d = d0
            ok = True
            for _ in range(iters):
                num, den = _window_sums(left, right, gx, w1, r, c, d, r_lo, r_hi, half)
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
                    iters: int = 5, max_shift_px: float = 1.0, stride: int = 1) -> np.ndarray:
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
    stride : int
        Refine only the pixels ``[::stride, ::stride]`` (the ones a caller that subsamples keeps);
        the others keep their starting value (default 1: every pixel).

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
    if int(stride) < 1:
        raise InputError(f"stride: expected an integer >= 1, got {stride}")
    gx = np.zeros_like(rf)
    gx[:, 1:-1] = 0.5 * (rf[:, 2:] - rf[:, :-2])
    return _refine(d, lf, rf, gx, int(window_px) // 2, int(iters), float(max_shift_px), int(stride))
