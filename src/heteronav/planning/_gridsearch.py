"""Compiled grid searches: A* / Dijkstra and Lazy Theta*, over a binary heap with lazy deletion.

Moves: 4- or 8-connected. A diagonal step costs sqrt(2) (times the mean cost of its two cells) and,
unless ``cut_corners``, needs both orthogonal neighbours passable (the MovingAI rule). In A* and
Dijkstra, ties in f go on a last-in-first-out stack beside the heap, so the newest (deepest) node
of a tie is expanded first: on open maps the search runs straight to the goal.

These functions trust their inputs; :mod:`heteronav.planning.api` checks them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from heteronav.planning._los import segment_cost, segment_free

SQRT2 = math.sqrt(2.0)
_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)
_INITIAL_HEAP = 1 << 12


@njit(cache=True, nogil=True, inline="always")
def _before(fa, ga, fb, gb):
    return fa < fb or (fa == fb and ga > gb)


@njit(cache=True, nogil=True)
def _push(hf, hg, hn, size, f, g, n):
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if _before(f, g, hf[p], hg[p]):
            hf[i] = hf[p]
            hg[i] = hg[p]
            hn[i] = hn[p]
            i = p
        else:
            break
    hf[i] = f
    hg[i] = g
    hn[i] = n


@njit(cache=True, nogil=True)
def _pop(hf, hg, hn, size):
    """Remove the top; ``size`` is the size before removal. Returns the top node."""
    top = hn[0]
    last = size - 1
    f, g, n = hf[last], hg[last], hn[last]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= last:
            break
        child = left
        right = left + 1
        if right < last and _before(hf[right], hg[right], hf[left], hg[left]):
            child = right
        if _before(hf[child], hg[child], f, g):
            hf[i] = hf[child]
            hg[i] = hg[child]
            hn[i] = hn[child]
            i = child
        else:
            break
    if last > 0:
        hf[i] = f
        hg[i] = g
        hn[i] = n
    return top


@njit(cache=True, nogil=True)
def _grow(hf, hg, hn):
    m = hf.shape[0] * 2
    nf = np.empty(m, np.float64)
    ng = np.empty(m, np.float64)
    nn = np.empty(m, np.int64)
    nf[: hf.shape[0]] = hf
    ng[: hf.shape[0]] = hg
    nn[: hf.shape[0]] = hn
    return nf, ng, nn


@njit(cache=True, nogil=True, inline="always")
def _h(r, c, gr, gc, diagonal, euclid):
    dr = abs(r - gr)
    dc = abs(c - gc)
    if euclid:
        return math.sqrt(dr * dr + dc * dc)
    if diagonal:
        lo = min(dr, dc)
        return (max(dr, dc) - lo) + SQRT2 * lo
    return dr + dc


@njit(cache=True, nogil=True)
def _trace(parent, cols, start, goal, pad=0):
    """(K, 2) cells (row, col) from ``start`` to ``goal`` along ``parent``, on a grid ``cols`` wide
    whose flat indices include a border of ``pad`` cells (subtracted from the output)."""
    n = 1
    v = goal
    while v != start:
        v = parent[v]
        n += 1
    out = np.empty((n, 2), np.int64)
    v = goal
    for k in range(n - 1, -1, -1):
        out[k, 0] = v // cols - pad
        out[k, 1] = v - (v // cols) * cols - pad
        if k > 0:
            v = parent[v]
    return out


#: Relative width of the tie band: a node whose key is within ``TIE_BAND * key`` of the key last
#: taken from the heap goes on the LIFO tie stack instead. It is far below the smallest gap between
#: distinct octile f values (about 1 / (2 sqrt(2) W) on a map W cells wide), so on cost-free maps
#: it only reorders true ties.
TIE_BAND = 1e-10
_INITIAL_OPEN = 1 << 16


@njit(cache=True, nogil=True, inline="always")
def _kpush(hk, hn, size, key, n):
    """Push ``(key, n)`` on the key-ordered binary heap ``hk``/``hn`` of ``size`` entries."""
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if key < hk[p]:
            hk[i] = hk[p]
            hn[i] = hn[p]
            i = p
        else:
            break
    hk[i] = key
    hn[i] = n


@njit(cache=True, nogil=True, inline="always")
def _kpop(hk, hn, size):
    """Remove and return the node of the smallest key; ``size`` is the size before removal."""
    top = hn[0]
    last = size - 1
    key, n = hk[last], hn[last]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= last:
            break
        if child + 1 < last and hk[child + 1] < hk[child]:
            child += 1
        if hk[child] < key:
            hk[i] = hk[child]
            hn[i] = hn[child]
            i = child
        else:
            break
    hk[i] = key
    hn[i] = n
    return top


@njit(cache=True, nogil=True)
def _search_core(g, parent, closed, cp, has_cost, hk, hn, size, stack, top, band_top, wp, goal, gr1, gc1,
                 n_moves, cut_corners, hw, diag_cost, expanded):
    """The A* loop over a padded grid; returns when done or when the open lists are nearly full.

    ``g`` holds -1 on blocked and border cells, so one load tells "blocked" and "no better". The
    open list is a binary heap keyed by f plus a LIFO stack for nodes whose f ties (within
    :data:`TIE_BAND`) with the last heap key: ties are then expanded newest (deepest) first, which
    on open maps runs straight to the goal, and at O(1) cost.

    Returns
    -------
    status : int
        1 goal settled, 0 open list exhausted, 2 open lists need more room.
    size, top : int
        Heap and stack sizes.
    band_top : float
        Upper key of the current tie band.
    expanded : int
    """
    cap = hk.shape[0]
    scap = stack.shape[0]
    while size > 0 or top > 0:
        if size + 8 > cap or top + 8 > scap:
            return 2, size, top, band_top, expanded
        if top > 0:
            top -= 1
            u = stack[top]
        else:
            band_top = hk[0] + TIE_BAND * abs(hk[0])
            u = _kpop(hk, hn, size)
            size -= 1
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            return 1, size, top, band_top, expanded
        gu = g[u]
        ur = u // wp
        uc = u - ur * wp
        for k in range(n_moves):
            dr = (-1, 1, 0, 0, -1, -1, 1, 1)[k]
            dc = (0, 0, -1, 1, -1, 1, -1, 1)[k]
            v = u + dr * wp + dc
            if k >= 4:
                if not cut_corners and not (g[u + dr * wp] >= 0.0 and g[u + dc] >= 0.0):
                    continue
                step = diag_cost
            else:
                step = 1.0
            if has_cost:
                step = step * 0.5 * (cp[u] + cp[v])
            gv = gu + step
            if gv < g[v]:  # false on blocked cells (g = -1) and on settled ones
                g[v] = gv
                parent[v] = u
                ar = abs(ur + dr - gr1)
                ac = abs(uc + dc - gc1)
                if n_moves == 8:
                    lo = min(ar, ac)
                    h = (max(ar, ac) - lo) + diag_cost * lo
                else:
                    h = ar + ac
                f = gv + hw * h
                if f <= band_top:
                    stack[top] = v
                    top += 1
                    continue
                _kpush(hk, hn, size, f, v)
                size += 1
    return 0, size, top, band_top, expanded


@njit(cache=True, nogil=True)
def _doubled(a, n):
    out = np.empty(2 * a.shape[0], a.dtype)
    out[:n] = a[:n]
    return out


@njit(cache=True, nogil=True)
def grid_search(passable, cost, has_cost, sr, sc, gr, gc, diagonal, cut_corners, h_weight, h_scale,
                diag_cost=SQRT2, initial_open=_INITIAL_OPEN):
    """A* (``h_weight`` = 1) or Dijkstra (``h_weight`` = 0) on a grid.

    The grid is padded with a blocked border so that moves need no bounds checks. The open list is
    a binary heap with lazy deletion keyed by f, plus a LIFO stack for f ties (see
    :func:`_search_core`); costs are exact in float64 and the path is optimal up to the relative
    :data:`TIE_BAND` in key order.

    Parameters
    ----------
    passable : (H, W) bool ndarray
    cost : (H, W) float64 ndarray
        Cost per cell length; read only when ``has_cost``.
    sr, sc, gr, gc : int
        Start and goal cells, both passable.
    diagonal, cut_corners : bool
        8-connected moves; allow diagonals past a blocked orthogonal neighbour.
    h_weight, h_scale : float
        Heuristic weight, and the smallest cost (keeps the heuristic admissible).
    diag_cost : float
        Length of a diagonal step, in [1, 2] (sqrt(2) for octile distances).
    initial_open : int
        Starting capacity of the heap and of the tie stack (each doubles when full), >= 16.

    Returns
    -------
    path : (K, 2) int64 ndarray
        Cells from start to goal; (0, 2) when unreachable.
    g_goal : float
        Path cost [cells x cost]; inf when unreachable.
    expanded : int
        Nodes expanded.
    """
    rows, cols = passable.shape
    wp = cols + 2
    n_cells = (rows + 2) * wp
    g = np.full(n_cells, -1.0)
    for i in range(rows):
        base = (i + 1) * wp + 1
        for j in range(cols):
            if passable[i, j]:
                g[base + j] = np.inf
    cp = np.empty(1, np.float64)
    if has_cost:
        cp = np.zeros(n_cells, np.float64)
        for i in range(rows):
            base = (i + 1) * wp + 1
            for j in range(cols):
                cp[base + j] = cost[i, j]
    parent = np.empty(n_cells, np.int64)  # read only along the final path, where it is always set
    closed = np.zeros(n_cells, np.bool_)
    cap = max(initial_open, 16)
    hk = np.empty(cap, np.float64)
    hn = np.empty(cap, np.int64)
    stack = np.empty(cap, np.int64)
    start = (sr + 1) * wp + sc + 1
    goal = (gr + 1) * wp + gc + 1
    g[start] = 0.0
    hw = h_weight * h_scale
    hk[0] = 0.0
    hn[0] = start
    size, top, band_top, expanded = 1, 0, -np.inf, 0
    n_moves = 8 if diagonal else 4
    while True:
        status, size, top, band_top, expanded = _search_core(
            g, parent, closed, cp, has_cost, hk, hn, size, stack, top, band_top, wp, goal, gr + 1, gc + 1,
            n_moves, cut_corners, hw, diag_cost, expanded)
        if status != 2:
            break
        if size + 8 > hk.shape[0]:
            hk = _doubled(hk, size)
            hn = _doubled(hn, size)
        if top + 8 > stack.shape[0]:
            stack = _doubled(stack, top)
    if status == 0:
        return np.empty((0, 2), np.int64), np.inf, expanded
    return _trace(parent, wp, start, goal, 1), g[goal], expanded


@njit(cache=True, nogil=True, inline="always")
def _link_cost(cost, has_cost, ar, ac, br, bc):
    if has_cost:
        return segment_cost(cost, float(ar), float(ac), float(br), float(bc))
    return math.sqrt((br - ar) ** 2 + (bc - ac) ** 2)


@njit(cache=True, nogil=True)
def theta_star(passable, cost, has_cost, sr, sc, gr, gc, cut_corners, eps):
    """Lazy Theta* (Nash, Koenig & Tovey 2010) on an 8-connected grid.

    A node generated from ``u`` takes ``parent(u)`` as its parent *assuming* line of sight; the
    sight line is checked once, when the node is expanded, and if it is blocked the node falls back
    to its best expanded grid neighbour. The result equals basic Theta*'s in quality with one
    line-of-sight test per expansion instead of eight.

    Parameters
    ----------
    passable, cost, has_cost, sr, sc, gr, gc, cut_corners
        As in :func:`grid_search`.
    eps : float
        Line-of-sight square growth (see :func:`heteronav.planning._los.segment_free`).

    Returns
    -------
    path : (K, 2) int64 ndarray
        Waypoint cells (only the turning points); (0, 2) when unreachable.
    g_goal : float
        Cost of the path [cells x cost].
    expanded : int
        Nodes expanded.
    """
    rows, cols = passable.shape
    n_cells = rows * cols
    g = np.full(n_cells, np.inf)
    parent = np.full(n_cells, -1, np.int64)
    closed = np.zeros(n_cells, np.bool_)
    hf = np.empty(_INITIAL_HEAP, np.float64)
    hg = np.empty(_INITIAL_HEAP, np.float64)
    hn = np.empty(_INITIAL_HEAP, np.int64)
    start = sr * cols + sc
    goal = gr * cols + gc
    g[start] = 0.0
    parent[start] = start
    h_scale = 1.0
    if has_cost:
        h_scale = np.inf
        for i in range(rows):
            for j in range(cols):
                if passable[i, j] and cost[i, j] < h_scale:
                    h_scale = cost[i, j]
    _push(hf, hg, hn, 0, h_scale * _h(sr, sc, gr, gc, True, True), 0.0, start)
    size = 1
    expanded = 0
    while size > 0:
        u = _pop(hf, hg, hn, size)
        size -= 1
        if closed[u]:
            continue
        r = u // cols
        c = u - r * cols
        p = parent[u]
        pr = p // cols
        pc = p - pr * cols
        if p != u and not segment_free(passable, float(pr), float(pc), float(r), float(c), eps):
            # no sight line: fall back to the best expanded grid neighbour
            best_g = np.inf
            best_p = -1
            for k in range(8):
                nr = r + _DR[k]
                nc = c + _DC[k]
                if nr < 0 or nr >= rows or nc < 0 or nc >= cols or not passable[nr, nc]:
                    continue
                v = nr * cols + nc
                if not closed[v]:
                    continue
                step = 1.0
                if k >= 4:
                    if not cut_corners and not (passable[nr, c] and passable[r, nc]):
                        continue
                    step = SQRT2
                if has_cost:
                    step = step * 0.5 * (cost[r, c] + cost[nr, nc])
                if g[v] + step < best_g:
                    best_g = g[v] + step
                    best_p = v
            g[u] = best_g
            parent[u] = best_p
            p = best_p
            pr = p // cols
            pc = p - pr * cols
        closed[u] = True
        expanded += 1
        if u == goal:
            if goal == start:
                out = np.empty((1, 2), np.int64)
                out[0, 0] = sr
                out[0, 1] = sc
                return out, 0.0, expanded
            return _trace(parent, cols, start, goal), g[goal], expanded
        for k in range(8):
            nr = r + _DR[k]
            nc = c + _DC[k]
            if nr < 0 or nr >= rows or nc < 0 or nc >= cols:
                continue
            if not passable[nr, nc]:
                continue
            v = nr * cols + nc
            if closed[v]:
                continue
            if k >= 4 and not cut_corners and not (passable[nr, c] and passable[r, nc]):
                continue
            gv = g[p] + _link_cost(cost, has_cost, pr, pc, nr, nc)
            if gv < g[v]:
                g[v] = gv
                parent[v] = p
                if size >= hf.shape[0]:
                    hf, hg, hn = _grow(hf, hg, hn)
                _push(hf, hg, hn, size, gv + h_scale * _h(nr, nc, gr, gc, True, True), gv, v)
                size += 1
    return np.empty((0, 2), np.int64), np.inf, expanded


@njit(cache=True, nogil=True)
def label_reachable(passable, sr, sc, any_diagonal):
    """(H, W) bool: cells reachable from (sr, sc) (flood fill).

    With ``any_diagonal`` false the fill is 4-connected: with no corner cutting, 8-connected
    reachability equals 4-connected reachability, since a permitted diagonal step can be replaced
    by its two orthogonal steps. With ``any_diagonal`` true every diagonal step counts.
    """
    rows, cols = passable.shape
    seen = np.zeros((rows, cols), np.bool_)
    if not passable[sr, sc]:
        return seen
    stack = np.empty(rows * cols, np.int64)
    stack[0] = sr * cols + sc
    seen[sr, sc] = True
    top = 1
    n_moves = 8 if any_diagonal else 4
    while top > 0:
        top -= 1
        u = stack[top]
        r = u // cols
        c = u - r * cols
        for k in range(n_moves):
            nr = r + _DR[k]
            nc = c + _DC[k]
            if 0 <= nr < rows and 0 <= nc < cols and passable[nr, nc] and not seen[nr, nc]:
                seen[nr, nc] = True
                stack[top] = nr * cols + nc
                top += 1
    return seen


@njit(cache=True, nogil=True)
def lazy_graph_astar(nodes, indptr, indices, passable, eps, source, target):
    """A* on a geometric graph whose edges are line-of-sight checked only when popped.

    The queue holds edges (u -> v) keyed by ``g(u) + |uv| + |v target|``. When one is popped and
    ``v`` is still open, its segment is tested; a blocked edge is discarded, a free one settles
    ``v``. With the Euclidean (consistent) heuristic the first free edge popped into ``v`` is
    optimal, so the result equals eager A* on the checked graph with far fewer tests.

    Parameters
    ----------
    nodes : (N, 2) float ndarray
        Positions (row, col) [cells].
    indptr, indices : int ndarrays
        Candidate edges in CSR form (both directions).
    passable : (H, W) bool ndarray
    eps : float
        Line-of-sight square growth.
    source, target : int

    Returns
    -------
    seq : (K,) int64 ndarray
        Node sequence source -> target; empty when disconnected.
    length : float
    tests : int
        Line-of-sight tests run.
    """
    n = nodes.shape[0]
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    hf = np.empty(_INITIAL_HEAP, np.float64)
    hg = np.empty(_INITIAL_HEAP, np.float64)
    hn = np.empty(_INITIAL_HEAP, np.int64)
    tr, tc = nodes[target, 0], nodes[target, 1]
    _push(hf, hg, hn, 0, 0.0, 0.0, source * n + source)
    size = 1
    tests = 0
    while size > 0:
        gv = hg[0]
        e = _pop(hf, hg, hn, size)
        size -= 1
        u = e // n
        v = e - u * n
        if closed[v]:
            continue
        if u != v:
            tests += 1
            if not segment_free(passable, nodes[u, 0], nodes[u, 1], nodes[v, 0], nodes[v, 1], eps):
                continue
        closed[v] = True
        g[v] = gv
        parent[v] = u
        if v == target:
            break
        for k in range(indptr[v], indptr[v + 1]):
            w = indices[k]
            if closed[w]:
                continue
            gw = gv + math.hypot(nodes[w, 0] - nodes[v, 0], nodes[w, 1] - nodes[v, 1])
            if size >= hf.shape[0]:
                hf, hg, hn = _grow(hf, hg, hn)
            _push(hf, hg, hn, size, gw + math.hypot(tr - nodes[w, 0], tc - nodes[w, 1]), gw, v * n + w)
            size += 1
    if not closed[target]:
        return np.empty(0, np.int64), np.inf, tests
    cnt = 1
    x = target
    while x != source:
        x = parent[x]
        cnt += 1
    seq = np.empty(cnt, np.int64)
    x = target
    for k in range(cnt - 1, -1, -1):
        seq[k] = x
        x = parent[x]
    return seq, g[target], tests
