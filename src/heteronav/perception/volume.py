"""Winner-takes-all over a cost volume, for the left view and (from the same volume) the right view.

A cost volume ``cost[v, u, k]`` holds the cost of disparity ``dmin + k`` at left pixel (u, v). The
right view's cost at (u, v) for disparity d is the left cost at (u + d, v), so one volume gives both
maps. Sub-pixel disparity comes from a parabola through the three costs around the minimum.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def _parabola(cm, c0, cp):
    den = cm - 2.0 * c0 + cp
    if den > 1e-9 and np.isfinite(cm) and np.isfinite(cp):
        off = 0.5 * (cm - cp) / den
        if off > 0.5:
            off = 0.5
        elif off < -0.5:
            off = -0.5
        return off
    return 0.0


@nb.njit(cache=True, parallel=True)
def _wta_left(cost, dmin, uniq):
    h, w, n = cost.shape
    out = np.full((h, w), np.nan, np.float32)
    for r in nb.prange(h):
        for c in range(w):
            best = np.inf
            kb = -1
            for k in range(n):
                v = cost[r, c, k]
                if v < best:
                    best = v
                    kb = k
            if kb < 0:
                continue
            if uniq > 0.0:
                second = np.inf
                for k in range(n):
                    if abs(k - kb) > 1 and cost[r, c, k] < second:
                        second = cost[r, c, k]
                if second * (1.0 - uniq) < best:
                    continue
            off = 0.0
            if 0 < kb < n - 1:
                off = _parabola(cost[r, c, kb - 1], best, cost[r, c, kb + 1])
            out[r, c] = dmin + kb + off
    return out


@nb.njit(cache=True, parallel=True)
def _wta_right(cost, dmin, uniq):
    h, w, n = cost.shape
    out = np.full((h, w), np.nan, np.float32)
    for r in nb.prange(h):
        for c in range(w):
            best = np.inf
            kb = -1
            for k in range(n):
                cl = c + dmin + k
                if cl < 0 or cl >= w:
                    continue
                v = cost[r, cl, k]
                if v < best:
                    best = v
                    kb = k
            if kb < 0:
                continue
            if uniq > 0.0:
                second = np.inf
                for k in range(n):
                    cl = c + dmin + k
                    if abs(k - kb) > 1 and 0 <= cl < w and cost[r, cl, k] < second:
                        second = cost[r, cl, k]
                if second * (1.0 - uniq) < best:
                    continue
            off = 0.0
            if 0 < kb < n - 1:
                a = c + dmin + kb - 1
                b = c + dmin + kb + 1
                if 0 <= a < w and 0 <= b < w:
                    off = _parabola(cost[r, a, kb - 1], best, cost[r, b, kb + 1])
            out[r, c] = dmin + kb + off
    return out


def wta_left_right(cost: np.ndarray, dmin: int, uniqueness: float, want_right: bool):
    """Left (and optionally right) disparity [px] from a (H, W, D) cost volume; NaN = rejected."""
    dl = _wta_left(cost, dmin, uniqueness)
    dr = _wta_right(cost, dmin, uniqueness) if want_right else None
    return dl, dr
