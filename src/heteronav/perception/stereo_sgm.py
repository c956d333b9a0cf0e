"""Census-transform matching cost with semi-global matching (SGM), our own, compiled with numba.

1. Census transform of each image over a ``census_h`` x ``census_w`` window (at most 63 bits).
2. Matching cost: the Hamming distance between left and right census codes, blended with the
   truncated absolute intensity difference (AD-census), then averaged over a small box.
3. SGM (Hirschmüller, PAMI 2008): the cost is aggregated along 4 or 8 straight paths with penalty
   ``p1`` for a 1 px disparity change and ``p2`` for larger jumps; ``p2`` shrinks across intensity
   edges, where depth jumps are likely.
4. Winner takes all with a parabola for sub-pixel disparity. The right view's disparity comes from
   the same aggregated volume (Hirschmüller's approximation), for the left-right check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from heteronav.perception.volume import wta_left_right


@dataclass(frozen=True)
class SGMOptions:
    """Census-SGM parameters. Costs are in census bits (0..census_h*census_w-1)."""

    census_h: int = 7
    census_w: int = 9
    ad_weight: float = 0.3  # bits per grey level of truncated |L - R|
    ad_trunc: float = 20.0  # grey levels
    box: int = 3  # side of the box that averages the matching cost (1 = none)
    p1: float = 8.0
    p2: float = 96.0
    p2_edge_grey: float = 12.0  # p2 / (1 + |dI| / p2_edge_grey) across edges
    paths: int = 8
    uniqueness: float = 0.0


@nb.njit(cache=True, parallel=True)
def census(img, ch, cw):
    """(H, W) uint64 census codes over a ch x cw window (bit set where the neighbour is darker)."""
    h, w = img.shape
    out = np.zeros((h, w), np.uint64)
    hr = ch // 2
    hc = cw // 2
    for r in nb.prange(h):
        for c in range(w):
            centre = img[r, c]
            code = np.uint64(0)
            for dr in range(-hr, hr + 1):
                rr = min(max(r + dr, 0), h - 1)
                for dc in range(-hc, hc + 1):
                    if dr == 0 and dc == 0:
                        continue
                    cc = min(max(c + dc, 0), w - 1)
                    code = code << np.uint64(1)
                    if img[rr, cc] < centre:
                        code = code | np.uint64(1)
            out[r, c] = code
    return out


@nb.njit(cache=True, inline="always")
def _popcount(x):
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (x * np.uint64(0x0101010101010101)) >> np.uint64(56)


@nb.njit(cache=True, parallel=True)
def matching_cost(cl, cr, il, ir, dmin, ndisp, ad_weight, ad_trunc, border_cost):
    """(H, W, D) float32 AD-census cost; matches outside the right image cost ``border_cost``."""
    h, w = cl.shape
    cost = np.empty((h, w, ndisp), np.float32)
    for r in nb.prange(h):
        for c in range(w):
            for k in range(ndisp):
                cc = c - dmin - k
                if cc < 0 or cc >= w:
                    cost[r, c, k] = border_cost
                else:
                    ad = min(abs(il[r, c] - ir[r, cc]), ad_trunc)
                    cost[r, c, k] = np.float32(_popcount(cl[r, c] ^ cr[r, cc])) + ad_weight * ad
    return cost


@nb.njit(cache=True, parallel=True)
def box_mean(cost, size):
    """Average a (H, W, D) volume over a size x size box in (row, col), per disparity."""
    h, w, n = cost.shape
    k = size // 2
    tmp = np.empty_like(cost)
    for r in nb.prange(h):
        for c in range(w):
            c0 = max(c - k, 0)
            c1 = min(c + k + 1, w)
            for d in range(n):
                s = np.float32(0.0)
                for cc in range(c0, c1):
                    s += cost[r, cc, d]
                tmp[r, c, d] = s / (c1 - c0)
    out = np.empty_like(cost)
    for r in nb.prange(h):
        r0 = max(r - k, 0)
        r1 = min(r + k + 1, h)
        for c in range(w):
            for d in range(n):
                s = np.float32(0.0)
                for rr in range(r0, r1):
                    s += tmp[rr, c, d]
                out[r, c, d] = s / (r1 - r0)
    return out


@nb.njit(cache=True, inline="always")
def _step(cpix, lprev, mprev, p1, p2, lout):
    n = cpix.shape[0]
    best = np.inf
    for k in range(n):
        v = lprev[k]
        if k > 0:
            v = min(v, lprev[k - 1] + p1)
        if k < n - 1:
            v = min(v, lprev[k + 1] + p1)
        v = min(v, mprev + p2)
        x = cpix[k] + v - mprev
        lout[k] = x
        if x < best:
            best = x
    return best


@nb.njit(cache=True)
def _copy_min(cpix, lout):
    best = np.inf
    for k in range(cpix.shape[0]):
        lout[k] = cpix[k]
        if cpix[k] < best:
            best = cpix[k]
    return best


@nb.njit(cache=True, parallel=True)
def _horizontal(cost, img, total, dc, p1, p2, edge):
    h, w, n = cost.shape
    for r in nb.prange(h):
        a = np.empty(n, np.float32)
        b = np.empty(n, np.float32)
        c = 0 if dc > 0 else w - 1
        m = _copy_min(cost[r, c], a)
        for k in range(n):
            total[r, c, k] += a[k]
        for i in range(1, w):
            cp = c
            c = c + dc
            pen = max(p2 / (1.0 + abs(img[r, c] - img[r, cp]) / edge), p1 + 1.0)
            m = _step(cost[r, c], a, m, p1, pen, b)
            for k in range(n):
                total[r, c, k] += b[k]
            a, b = b, a


@nb.njit(cache=True)
def _vertical(cost, img, total, dr, dc, p1, p2, edge):
    h, w, n = cost.shape
    prev = np.empty((w, n), np.float32)
    cur = np.empty((w, n), np.float32)
    pmin = np.empty(w, np.float32)
    cmin = np.empty(w, np.float32)
    r = 0 if dr > 0 else h - 1
    for c in range(w):
        pmin[c] = _copy_min(cost[r, c], prev[c])
        for k in range(n):
            total[r, c, k] += prev[c, k]
    for i in range(1, h):
        rp = r
        r = r + dr
        for c in range(w):
            cp = c - dc
            if cp < 0 or cp >= w:
                cmin[c] = _copy_min(cost[r, c], cur[c])
            else:
                pen = max(p2 / (1.0 + abs(img[r, c] - img[rp, cp]) / edge), p1 + 1.0)
                cmin[c] = _step(cost[r, c], prev[cp], pmin[cp], p1, pen, cur[c])
            for k in range(n):
                total[r, c, k] += cur[c, k]
        prev, cur = cur, prev
        pmin, cmin = cmin, pmin


def sgm_aggregate(cost: np.ndarray, img: np.ndarray, p1: float, p2: float, edge: float, paths: int) -> np.ndarray:
    """Sum of the SGM path costs over 4 (horizontal, vertical) or 8 (plus diagonal) directions."""
    total = np.zeros_like(cost)
    p1, p2, edge = np.float32(p1), np.float32(p2), np.float32(edge)
    _horizontal(cost, img, total, 1, p1, p2, edge)
    _horizontal(cost, img, total, -1, p1, p2, edge)
    dirs = [(1, 0), (-1, 0)] + ([(1, 1), (1, -1), (-1, 1), (-1, -1)] if paths == 8 else [])
    for dr, dc in dirs:
        _vertical(cost, img, total, dr, dc, p1, p2, edge)
    return total


def match_sgm(left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int, options: SGMOptions,
              want_right: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Census-SGM on grey float32 images; returns (left, right or None) disparity [px]."""
    o = options
    n = int(max_disp - min_disp + 1)
    cl = census(left, o.census_h, o.census_w)
    cr = census(right, o.census_h, o.census_w)
    bits = o.census_h * o.census_w - 1
    cost = matching_cost(cl, cr, left, right, int(min_disp), n, np.float32(o.ad_weight), np.float32(o.ad_trunc),
                         np.float32(0.5 * bits + o.ad_weight * o.ad_trunc))
    if o.box > 1:
        cost = box_mean(cost, int(o.box))
    agg = sgm_aggregate(cost, left, o.p1, o.p2, o.p2_edge_grey, o.paths)
    return wta_left_right(agg, int(min_disp), float(o.uniqueness), want_right)
