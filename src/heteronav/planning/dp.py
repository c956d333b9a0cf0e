"""The thesis's dynamic-programming method on a topographic map (sec. 2.2.3.1 b, fig. 2.6).

The thesis's steps: split the terrain into square blocks, average each block's value (elevation),
and from the current block step to the neighbour whose value is closest, trading the value change
against the distance to the goal. Done greedily, such a walk can stall or loop; here the same
trade-off is solved by dynamic programming: the cost-to-go of every block is computed exactly
(Dijkstra from the goal block over the 8-connected block graph), and the path follows it. Step
cost between neighbouring blocks: ``distance_m + value_weight * |mean elevation change|_m``.

A block is traversable only when every one of its cells is passable, and a diagonal block step
needs both orthogonal blocks traversable, so the straight segments between block centres stay on
passable cells. Coarse blocks can therefore close narrow passages: the result is then ``NoPath``.
"""

from __future__ import annotations

import numpy as np

from heteronav.checks import in_range, whole_number
from heteronav.planning._raw import Raw
from heteronav.planning._sampling import graph_shortest_path
from heteronav.planning.gridmap import GridMap

#: Default block side [cells]; the thesis does not state its grid size.
DEFAULT_BLOCK_CELLS = 10
#: Default weight of one metre of mean-elevation change against one metre of travel.
DEFAULT_VALUE_WEIGHT = 10.0


def block_means(values: np.ndarray, passable: np.ndarray, block: int):
    """Per-block mean value and traversability.

    Parameters
    ----------
    values : (H, W) float ndarray
        Cell values (elevation [m]); NaN ignored in the mean.
    passable : (H, W) bool ndarray
    block : int
        Block side [cells].

    Returns
    -------
    mean : (BH, BW) float ndarray
    free : (BH, BW) bool ndarray
        True where every cell of the block is passable.
    centre : (BH, BW, 2) float ndarray
        Centre of each block's cells, in continuous cells (row, col).
    """
    h, w = passable.shape
    bh, bw = -(-h // block), -(-w // block)
    pad_h, pad_w = bh * block - h, bw * block - w
    v = np.pad(np.where(np.isfinite(values), values, np.nan).astype(np.float64), ((0, pad_h), (0, pad_w)),
               constant_values=np.nan)
    p = np.pad(passable, ((0, pad_h), (0, pad_w)), constant_values=True)
    vb = v.reshape(bh, block, bw, block)
    with np.errstate(invalid="ignore"):
        cnt = np.isfinite(vb).sum(axis=(1, 3))
        mean = np.where(cnt > 0, np.nansum(vb, axis=(1, 3)) / np.maximum(cnt, 1), 0.0)
    free = p.reshape(bh, block, bw, block).all(axis=(1, 3))
    r0 = np.arange(bh) * block
    c0 = np.arange(bw) * block
    rc = (r0 + (np.minimum(r0 + block, h) - 1)) / 2.0
    cc = (c0 + (np.minimum(c0 + block, w) - 1)) / 2.0
    centre = np.stack(np.meshgrid(rc, cc, indexing="ij"), axis=-1)
    return mean, free, centre


def plan_dp(gmap: GridMap, start, goal, *, block_cells: int = DEFAULT_BLOCK_CELLS,
            value_weight: float = DEFAULT_VALUE_WEIGHT) -> Raw:
    """Dynamic programming over averaged terrain blocks (thesis fig. 2.6).

    Parameters
    ----------
    gmap : GridMap
        Uses ``gmap.elevation`` as the block value when present (else every block's value is 0,
        and the method reduces to a coarse shortest path).
    start, goal : (int, int)
        Passable cells.
    block_cells : int
        Block side [cells].
    value_weight : float
        Cost of one metre of mean-elevation change between neighbouring blocks, in metres of
        travel (>= 0).

    Returns
    -------
    Raw
        Start cell, the centres of the blocks on the optimal block path, goal cell.
    """
    block = whole_number("block_cells", block_cells)
    wv = in_range("value_weight", value_weight, 0.0)
    values = gmap.elevation if gmap.elevation is not None else np.zeros(gmap.shape, np.float32)
    mean, free, centre = block_means(values, gmap.passable, block)
    params = {"block_cells": block, "value_weight": wv, "uses_elevation": gmap.elevation is not None}
    bh, bw = free.shape
    sb = (start[0] // block, start[1] // block)
    gb = (goal[0] // block, goal[1] // block)
    if sb == gb and free[sb]:
        return Raw(np.array([start, goal], np.float64), None, 1, params)
    if not (free[sb] and free[gb]):
        return Raw(None, None, 0, params,
                   detail=f"the start or goal block ({block} cells) holds an obstacle; try a smaller block_cells")
    res = gmap.resolution_m
    ids = np.arange(bh * bw).reshape(bh, bw)
    edges, weights = [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a_r = slice(0, bh - dr)
        b_r = slice(dr, bh)
        a_c = slice(max(0, -dc), bw - max(0, dc))
        b_c = slice(max(0, dc), bw - max(0, -dc))
        ok = free[a_r, a_c] & free[b_r, b_c]
        if dr and dc:
            # both orthogonal blocks of a diagonal step must be traversable
            ok &= free[b_r, a_c] & free[a_r, b_c]
        d = np.hypot(centre[b_r, b_c, 0] - centre[a_r, a_c, 0], centre[b_r, b_c, 1] - centre[a_r, a_c, 1]) * res
        dv = np.abs(mean[b_r, b_c] - mean[a_r, a_c])
        edges.append(np.stack([ids[a_r, a_c][ok], ids[b_r, b_c][ok]], axis=1))
        weights.append((d + wv * dv)[ok])
    e = np.concatenate(edges)
    w = np.concatenate(weights)
    seq, _ = graph_shortest_path(bh * bw, e, w, int(ids[gb]), int(ids[sb]))
    if seq is None:
        return Raw(None, None, int(free.sum()), params,
                   detail=f"no chain of obstacle-free {block}-cell blocks joins start and goal; try a smaller block_cells")
    blocks = np.array(seq)[::-1]  # start block -> goal block (the DP policy)
    pts = centre.reshape(-1, 2)[blocks]
    cells = np.vstack([np.array(start, np.float64)[None], pts, np.array(goal, np.float64)[None]])
    return Raw(cells, None, int(free.sum()), params)
