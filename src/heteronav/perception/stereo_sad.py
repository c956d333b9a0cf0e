"""Block matching with the sum of absolute differences (SAD), compiled with numba.

The cost of disparity d at left pixel (u, v) is the sum over a ``window`` x ``window`` box of
``|L(u', v') - R(u' - d, v')|``. Box sums come from running sums, so the cost per disparity is O(1)
per pixel whatever the window. Winner takes all, with a parabola through the three costs around the
minimum for sub-pixel disparity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from heteronav.perception.volume import wta_left_right


@dataclass(frozen=True)
class SADOptions:
    """SAD block matching: ``window`` is the box side [px] (even sizes allowed)."""

    window: int = 9
    uniqueness: float = 0.0  # reject when the second-best cost (>1 px away) is within this ratio


#: The thesis's fixed stereo settings (section 4.1.1 f): disparity range omega = 50, window 10.
THESIS_PRESET = {"max_disp": 50, "window": 10}


@nb.njit(cache=True, parallel=True)
def sad_volume(left, right, dmin, ndisp, window):
    """(H, W, D) float32 SAD cost volume; columns whose match leaves the image get +inf."""
    h, w = left.shape
    lo = window // 2
    hi = window - lo  # box spans [x - lo, x + hi)
    cost = np.empty((h, w, ndisp), np.float32)
    for k in nb.prange(ndisp):
        d = dmin + k
        diff = np.zeros((h + 1, w + 1), np.float32)
        for r in range(h):
            acc = np.float32(0.0)
            for c in range(w):
                cr = c - d
                if cr < 0:
                    cr = 0
                elif cr >= w:
                    cr = w - 1
                acc += abs(left[r, c] - right[r, cr])
                diff[r + 1, c + 1] = diff[r, c + 1] + acc
        for r in range(h):
            r0 = max(r - lo, 0)
            r1 = min(r + hi, h)
            for c in range(w):
                if c - d < 0 or c - d >= w:
                    cost[r, c, k] = np.inf
                    continue
                c0 = max(c - lo, 0)
                c1 = min(c + hi, w)
                s = diff[r1, c1] - diff[r0, c1] - diff[r1, c0] + diff[r0, c0]
                cost[r, c, k] = s / ((r1 - r0) * (c1 - c0))
    return cost


def match_sad(left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int, options: SADOptions,
              want_right: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """SAD block matching on grey float images; returns (left, right or None) disparity [px]."""
    vol = sad_volume(left, right, int(min_disp), int(max_disp - min_disp + 1), int(options.window))
    return wta_left_right(vol, int(min_disp), float(options.uniqueness), want_right)
