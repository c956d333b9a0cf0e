"""Compiled line-of-sight tests on a passable mask (used by every any-angle and sampling planner).

A segment between continuous cell coordinates is free when every cell whose closed square it
touches is passable. The test is slightly conservative (squares are grown by ``TOUCH_EPS``), so a
segment that grazes a corner counts as touching it. With ``cut_corners`` the squares shrink by the
same amount instead, so a diagonal through a shared corner does not touch the two other cells.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Growth of each cell square in the conservative test [cells]; larger than the validator's.
TOUCH_EPS = 1e-6
#: Shrink of each cell square when corner cutting is allowed [cells]; smaller than the validator's.
CUT_EPS = 1e-9


def sight_eps(cut_corners: bool) -> float:
    """The square growth of the line-of-sight test for a planner's rules: ``TOUCH_EPS`` (grazing a
    blocked cell's corner blocks the sight line) or, with ``cut_corners``, ``-CUT_EPS`` (squares
    shrink, so a line may pass between two diagonal obstacles)."""
    return -CUT_EPS if cut_corners else TOUCH_EPS

#: An empty cost layer, passed to the compiled searches when a map has none.
EMPTY_COST = np.zeros((1, 1))


@njit(cache=True, nogil=True)
def segment_free(passable, r0, c0, r1, c1, eps):
    """Whether the segment (r0, c0)-(r1, c1) touches only passable cells.

    Parameters
    ----------
    passable : (H, W) bool ndarray
    r0, c0, r1, c1 : float
        End points in continuous cell coordinates (row, col).
    eps : float
        Square growth (> 0, conservative) or shrink (< 0, lenient) [cells].
    """
    rows, cols = passable.shape
    if c1 < c0:
        r0, c0, r1, c1 = r1, c1, r0, c0
    j_lo = int(math.ceil(c0 - 0.5 - eps))
    j_hi = int(math.floor(c1 + 0.5 + eps))
    dc = c1 - c0
    for j in range(j_lo, j_hi + 1):
        if dc > 0.0:
            ca = max(c0, j - 0.5 - eps)
            cb = min(c1, j + 0.5 + eps)
            if cb < ca:
                continue
            ra = r0 + (r1 - r0) * (ca - c0) / dc
            rb = r0 + (r1 - r0) * (cb - c0) / dc
        else:
            ra = r0
            rb = r1
        lo = min(ra, rb) - eps
        hi = max(ra, rb) + eps
        i_lo = int(math.ceil(lo - 0.5))
        i_hi = int(math.floor(hi + 0.5))
        for i in range(i_lo, i_hi + 1):
            if i < 0 or i >= rows or j < 0 or j >= cols:
                return False
            if not passable[i, j]:
                return False
    return True


@njit(cache=True, nogil=True)
def segments_free(passable, a, b, eps):
    """Batch of :func:`segment_free`: (M, 2) starts ``a`` and ends ``b`` -> (M,) bool."""
    m = a.shape[0]
    out = np.empty(m, dtype=np.bool_)
    for k in range(m):
        out[k] = segment_free(passable, a[k, 0], a[k, 1], b[k, 0], b[k, 1], eps)
    return out


@njit(cache=True, nogil=True)
def segment_cost(cost, r0, c0, r1, c1):
    """Cost layer integrated along a segment [cells x cost], by sampling every 0.25 cell."""
    length = math.hypot(r1 - r0, c1 - c0)
    if length == 0.0:
        return 0.0
    n = max(int(math.ceil(length / 0.25)), 1)
    total = 0.0
    for k in range(n):
        t = (k + 0.5) / n
        i = int(math.floor(r0 + (r1 - r0) * t + 0.5))
        j = int(math.floor(c0 + (c1 - c0) * t + 0.5))
        total += cost[i, j]
    return total * length / n
