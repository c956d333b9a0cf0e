"""D* Lite: incremental shortest paths on the planning grid (Koenig & Likhachev, AAAI 2002).

The search runs backwards, from the goal towards the robot, so that the ``g`` values it keeps are
costs-to-goal. When cells change (a newly seen obstacle, a cleared one, a new cost) only the
vertices whose outgoing edges changed are made inconsistent, and the next search repairs the
affected part of the tree instead of starting over. When the robot moves, the key modifier
``k_m`` grows by the heuristic distance moved, so the queue's keys stay valid lower bounds without
being recomputed ("optimized D* Lite", fig. 4 of the paper).

The graph is exactly the one :func:`~heteronav.planning.grid_planners.plan_astar` searches, so the
two give the same optimal costs (tested):

* 8-connected moves on ``passable`` cells; a diagonal needs both orthogonal neighbours passable
  (the MovingAI rule, ``cut_corners=False``).
* A step costs its length (1 or sqrt(2) cells) times the mean of its two cells' costs (or its
  length alone without a cost layer). Costs are in "cells x cost"; multiply by the resolution for
  metres.
* The heuristic is the octile distance times the smallest cost, which is consistent.

Cells are ``(row, col)`` of the map (row 0 = north). The compiled core works on a grid padded with
a blocked border (flat index ``(r + 1) * (W + 2) + c + 1``), so moves need no bounds checks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from heteronav.checks import as_array
from heteronav.errors import InputError

SQRT2 = math.sqrt(2.0)
_INF = np.inf

#: Relative tolerance on the first key component in the termination test (float round-off).
KEY_TOL = 1e-9


# ---------------------------------------------------------------------- graph
# The 8 moves k = 0..7: N, S, W, E, NW, NE, SW, SE. Written as branches on scalars: a tuple or an
# array constant indexed by k inside a helper, or any array passed to a helper called per edge,
# costs numba ~25 ns per call (measured: 56 ns against 2 ns per edge), so the hot loops below use
# closures over the arrays instead (numba inlines them) and helpers that take scalars only.
@njit(cache=True, nogil=True, inline="always")
def _dr(k):
    if k == 0 or k == 4 or k == 5:
        return -1
    if k == 1 or k == 6 or k == 7:
        return 1
    return 0


@njit(cache=True, nogil=True, inline="always")
def _dc(k):
    if k == 2 or k == 4 or k == 6:
        return -1
    if k == 3 or k == 5 or k == 7:
        return 1
    return 0


@njit(cache=True, nogil=True)
def _edge(free, cp, has_cost, wp, u, k):
    """Cost of the k-th move out of ``u`` (inf if either end is blocked or a corner is cut)."""
    dr = _dr(k)
    dc = _dc(k)
    v = u + dr * wp + dc
    if not (free[u] and free[v]):
        return _INF
    step = 1.0
    if k >= 4:
        if not (free[u + dr * wp] and free[u + dc]):
            return _INF
        step = SQRT2
    if has_cost:
        step = step * 0.5 * (cp[u] + cp[v])
    return step


@njit(cache=True, nogil=True, inline="always")
def _h(wp, a, b, h_scale):
    ar = a // wp
    br = b // wp
    dr = abs(ar - br)
    dc = abs((a - ar * wp) - (b - br * wp))
    lo = min(dr, dc)
    return ((max(dr, dc) - lo) + SQRT2 * lo) * h_scale


@njit(cache=True, nogil=True)
def _extract(free, cp, has_cost, wp, g, start, goal, out):
    """Greedy descent of ``c + g`` from the start into ``out`` ((max_len, 2) int64 rows of
    (row, col) cells of the unpadded grid); returns the cell count, 0 if it does not reach."""
    max_len = out.shape[0]
    n = 0
    u = start
    while True:
        if n >= max_len:
            return 0
        r = u // wp
        out[n, 0] = r - 1
        out[n, 1] = u - r * wp - 1
        n += 1
        if u == goal:
            return n
        best = _INF
        nxt = -1
        for k in range(8):
            v = u + _dr(k) * wp + _dc(k)
            if not free[v]:
                continue
            step = 1.0
            if k >= 4:
                if not (free[u + _dr(k) * wp] and free[u + _dc(k)]):
                    continue
                step = SQRT2
            if has_cost:
                step = step * 0.5 * (cp[u] + cp[v])
            t = step + g[v]
            if t < best:
                best = t
                nxt = v
        if nxt < 0 or best == _INF:
            return 0
        u = nxt


# The int64 state block of the packed I array (see DStarLite.__init__): indices.
ST_GEN, ST_END, ST_OFF, ST_VALID, ST_SIZE, ST_START, ST_GOAL, ST_WP, ST_HAS_COST, ST_EXPANDED, ST_COMPACT, \
    ST_RESUME, ST_STAMP = range(13)
N_STATE = 16
#: Rows of the path buffer before the first cell of a freshly extracted path: room for the
#: prefixes that later starts join onto it with (a start that strayed or went back).
PATH_PAD = 256
_MASK = 0xFFFFFFFF


@njit(cache=True, nogil=True)
def _run(F, B, I, H, hn, cells, new_free, new_cost, mode):
    """Apply cell changes, then ComputeShortestPath (fig. 4 of the paper), then extract the path.

    Everything the search keeps between calls is in the five packed arrays (one numba dispatch
    per repair: each array argument costs it about 1.5 us when the caches are cold, as they are
    between two control cycles; the Python glue around a call cost as much again and is gone):

    * ``F`` (6, N) float64 rows g, rhs, queued key (2), cost; row 5 holds ``k_m`` and the
      heuristic's scale in its first two entries.
    * ``B`` (2, N) bool rows free, queued.
    * ``I`` int64: ``near`` (N) | ``pidx`` (N) | ``touch`` (N: the call's stamp on the vertices
      whose rhs it recomputed for the changes, so that a block of changed cells recomputes each
      once) | the state (``N_STATE``: ``ST_*``) | the path buffer (rows of (row, col)).
    * ``H`` (2, cap) float64 the heap's keys, ``hn`` (cap,) int64 its nodes.

    ``cells`` (M, 2) int64 are (row, col) of the unpadded grid, ``new_free`` (M,) their
    passability, ``new_cost`` (M,) their cost (empty: keep it). ``mode`` 0 only applies the
    changes, 1 also searches, 2 also extracts the path. Returns ``(status, lo, hi, cost)``: status 1
    done (the path is ``path[lo:hi]``, empty when the goal is unreachable or ``mode`` < 2, and
    ``cost`` is ``rhs`` at the start, inf without a path), 2 the
    heap needs room (grow it and call again without changes: the search resumes where it stopped),
    3 the heap has no room for the changes (nothing was done: grow it and call again with them).

    Path reuse: the kept path is ``path[ST_OFF:ST_END]``. ``pidx[x]`` = generation << 32 | row + 1
    says which buffer row a cell is on; ``near[x]`` = generation << 32 | r + 1 where r is the
    largest row whose 3 x 3 block (what the greedy descent read to leave that row's cell) holds
    ``x``. A change of ``free``, ``cp`` or ``g`` at ``x`` means that rows up to r may now descend
    differently, so the rows from ``ST_VALID`` on, ``ST_VALID`` = max(r + 1), are still what the
    descent gives. The descent from a new start runs until it meets a cell of the kept path on a
    row >= max(``ST_OFF``, ``ST_VALID``); the rest is that row's suffix, cell for cell the full
    descent's. Without a kept path (or when it is met too early in the buffer) it runs to the
    goal, from ``PATH_PAD``, under a new generation.
    """
    g, rhs, qk1, qk2, cp = F[0], F[1], F[2], F[3], F[4]
    km, h_scale = F[5, 0], F[5, 1]
    free, inq = B[0], B[1]
    nn = F.shape[1]
    near, pidx, touch, st = I[:nn], I[nn:2 * nn], I[2 * nn:3 * nn], I[3 * nn:3 * nn + N_STATE]
    path = I[3 * nn + N_STATE:].reshape((-1, 2))
    h1, h2 = H[0], H[1]
    gen = st[ST_GEN]
    size = st[ST_SIZE]
    start = st[ST_START]
    goal = st[ST_GOAL]
    wp = st[ST_WP]
    has_cost = st[ST_HAS_COST] != 0
    cap = h1.shape[0]
    n_cells = cells.shape[0]
    if size + 9 * n_cells + 20 > cap:
        return 3, 0, 0, _INF
    if size > st[ST_COMPACT]:
        size = _compact(qk1, qk2, inq, h1, h2, hn, size)
        st[ST_COMPACT] = max(4 * size, 1 << 12)
    valid = st[ST_VALID]

    def edge(u, k):
        dr = _dr(k)
        dc = _dc(k)
        v = u + dr * wp + dc
        if not (free[u] and free[v]):
            return _INF
        step = 1.0
        if k >= 4:
            if not (free[u + dr * wp] and free[u + dc]):
                return _INF
            step = SQRT2
        if has_cost:
            step = step * 0.5 * (cp[u] + cp[v])
        return step

    def best_succ(u):
        best = _INF
        for k in range(8):
            c = edge(u, k)
            if c < _INF:
                t = c + g[u + _dr(k) * wp + _dc(k)]
                if t < best:
                    best = t
        return best

    def push(sz, k1, k2, n):
        i = sz
        while i > 0:
            p = (i - 1) >> 1
            if k1 < h1[p] or (k1 == h1[p] and k2 < h2[p]):
                h1[i] = h1[p]
                h2[i] = h2[p]
                hn[i] = hn[p]
                i = p
            else:
                break
        h1[i] = k1
        h2[i] = k2
        hn[i] = n
        return sz + 1

    def pop(sz):
        last = sz - 1
        k1, k2, n = h1[last], h2[last], hn[last]
        i = 0
        while True:
            child = 2 * i + 1
            if child >= last:
                break
            if child + 1 < last and (h1[child + 1] < h1[child] or
                                     (h1[child + 1] == h1[child] and h2[child + 1] < h2[child])):
                child += 1
            if h1[child] < k1 or (h1[child] == k1 and h2[child] < k2):
                h1[i] = h1[child]
                h2[i] = h2[child]
                hn[i] = hn[child]
                i = child
            else:
                break
        if last > 0:
            h1[i] = k1
            h2[i] = k2
            hn[i] = n
        return last

    def update_vertex(sz, u):
        # Queue u under its current key if inconsistent, else take it off (lazily).
        if g[u] != rhs[u]:
            m = min(g[u], rhs[u])
            k1 = m + _h(wp, start, u, h_scale) + km
            if not (inq[u] and qk1[u] == k1 and qk2[u] == m):
                inq[u] = True
                qk1[u] = k1
                qk2[u] = m
                sz = push(sz, k1, m, u)
        else:
            inq[u] = False
        return sz

    # 1. Changed cells: set them, then recompute rhs of every vertex whose outgoing edges changed,
    # the cell itself and its 8 neighbours (a diagonal past a changed corner joins two of them).
    keep_cost = new_cost.shape[0] != n_cells
    for i in range(n_cells):
        f = (cells[i, 0] + 1) * wp + cells[i, 1] + 1
        free[f] = new_free[i]
        if has_cost and not keep_cost:
            cp[f] = new_cost[i]
        m = near[f]
        if (m >> 32) == gen and (m & _MASK) > valid:
            valid = m & _MASK
    stamp = st[ST_STAMP] + 1
    st[ST_STAMP] = stamp
    for i in range(n_cells):
        f = (cells[i, 0] + 1) * wp + cells[i, 1] + 1
        for k in range(9):
            u = f if k == 8 else f + _dr(k) * wp + _dc(k)
            if u == goal or touch[u] == stamp:
                continue
            touch[u] = stamp
            rhs[u] = best_succ(u) if free[u] else _INF
            size = update_vertex(size, u)
    st[ST_VALID] = valid
    st[ST_SIZE] = size
    if mode == 0:
        return 1, 0, 0, _INF
    # 2. ComputeShortestPath.
    expanded = 0
    if st[ST_RESUME] != 0:
        expanded = st[ST_EXPANDED]
    need_room = False
    while True:
        if size + 20 > cap:
            # Leave by the loop's end: with numba 0.68.1 a return from here lost the stores to
            # ``st`` just before it (tests/planning: the heap-growth test).
            need_room = True
            break
        # Pop stale entries (nodes no longer queued, or queued under another key) off the top.
        while size > 0:
            n = hn[0]
            if inq[n] and qk1[n] == h1[0] and qk2[n] == h2[0]:
                break
            size = pop(size)
        ms = min(g[start], rhs[start])
        ks1 = ms + km
        if size == 0:
            break
        t1, t2 = h1[0], h2[0]
        # Keys are sums of floats: g + h of a node on the start's optimal path can round one ulp
        # above the start's own key. Treat k1 within KEY_TOL as a tie and go on while any node
        # ties the start (expanding a few more nodes never hurts D* Lite's correctness).
        if not (t1 <= ks1 + KEY_TOL * (1.0 + abs(ks1)) or rhs[start] != g[start]):
            break
        u = hn[0]
        m = min(g[u], rhs[u])
        n1 = m + _h(wp, start, u, h_scale) + km
        n2 = m
        if t1 < n1 or (t1 == n1 and t2 < n2):
            # Stale key (the robot moved since it was queued): requeue under the new key.
            size = pop(size)
            qk1[u] = n1
            qk2[u] = n2
            size = push(size, n1, n2, u)
            continue
        size = pop(size)
        inq[u] = False
        expanded += 1
        mk = near[u]
        if (mk >> 32) == gen and (mk & _MASK) > valid:
            valid = mk & _MASK  # g changes where the kept path's descent looked
        if g[u] > rhs[u]:
            g[u] = rhs[u]
            for k in range(8):
                # Edges are symmetric, so u's successors are its predecessors.
                c = edge(u, k)
                if c == _INF:
                    continue
                s = u + _dr(k) * wp + _dc(k)
                if s != goal and c + g[u] < rhs[s]:
                    rhs[s] = c + g[u]
                size = update_vertex(size, s)
        else:
            g_old = g[u]
            g[u] = _INF
            for k in range(9):
                if k == 8:
                    s = u
                    c = 0.0
                else:
                    c = edge(u, k)
                    if c == _INF:
                        continue
                    s = u + _dr(k) * wp + _dc(k)
                if s != goal and (s == u or rhs[s] == c + g_old):
                    rhs[s] = best_succ(s)
                size = update_vertex(size, s)
    st[ST_VALID] = valid
    st[ST_SIZE] = size
    st[ST_EXPANDED] = expanded
    st[ST_RESUME] = 1 if need_room else 0
    if need_room:
        return 2, 0, 0, _INF
    if not (mode == 2 and free[start] and rhs[start] < _INF):
        return 1, 0, 0, _INF
    # 3. The path: greedy descent of c + g from the start.
    max_len = path.shape[0]
    end = st[ST_END]
    lo = max(st[ST_OFF], valid)
    joinable = lo < end
    base = end if joinable else PATH_PAD  # scratch rows past the kept path, or the fresh place
    u = start
    p = 0
    j = -1
    reached = False
    while base + p < max_len:
        if joinable:
            m = pidx[u]
            if (m >> 32) == gen:
                i = (m & _MASK) - 1
                r = u // wp
                if lo <= i < end and path[i, 0] == r - 1 and path[i, 1] == u - r * wp - 1:
                    j = i
                    break
        r = u // wp
        path[base + p, 0] = r - 1
        path[base + p, 1] = u - r * wp - 1
        p += 1
        if u == goal:
            reached = True
            break
        best = _INF
        nxt = -1
        for k in range(8):
            c = edge(u, k)
            if c < _INF:
                v = u + _dr(k) * wp + _dc(k)
                t = c + g[v]
                if t < best:
                    best = t
                    nxt = v
        if nxt < 0 or best == _INF:
            break
        u = nxt
    if j >= p:
        # Joined the kept path at row j: the new prefix goes on the rows before it.
        for q in range(p):
            i = j - p + q
            path[i, 0] = path[base + q, 0]
            path[i, 1] = path[base + q, 1]
            f = (path[i, 0] + 1) * wp + path[i, 1] + 1
            tag = (gen << 32) | (i + 1)
            pidx[f] = tag
            for k in range(9):
                y = f if k == 8 else f + _dr(k) * wp + _dc(k)
                mk = near[y]
                if (mk >> 32) != gen or (mk & _MASK) < i + 1:
                    near[y] = tag
        st[ST_OFF] = j - p
        st[ST_VALID] = j - p
        return 1, j - p, end, rhs[start]
    if j >= 0:
        # Joined too close to the buffer's start for the prefix: a full descent instead.
        n_path = _extract(free, cp, has_cost, wp, g, start, goal, path[PATH_PAD:])
    elif reached:
        if base != PATH_PAD:  # the descent never met the kept path: move it to its place
            for q in range(p):
                path[PATH_PAD + q, 0] = path[base + q, 0]
                path[PATH_PAD + q, 1] = path[base + q, 1]
        n_path = p
    else:
        n_path = 0
    # A new generation of marks for the whole path (rows in ascending order: near gets the largest).
    gen += 1
    st[ST_GEN] = gen
    for i in range(PATH_PAD, PATH_PAD + n_path):
        f = (path[i, 0] + 1) * wp + path[i, 1] + 1
        tag = (gen << 32) | (i + 1)
        pidx[f] = tag
        for k in range(9):
            near[f if k == 8 else f + _dr(k) * wp + _dc(k)] = tag
    st[ST_END] = PATH_PAD + n_path if n_path > 0 else 0
    st[ST_OFF] = PATH_PAD
    st[ST_VALID] = PATH_PAD
    if n_path == 0:
        return 1, 0, 0, _INF
    return 1, PATH_PAD, PATH_PAD + n_path, rhs[start]


@njit(cache=True, nogil=True)
def _repair(F, B, I, H, hn, cells, new_free):
    """:func:`_run` in mode 2 with the costs kept: the drive's repair with two arguments fewer to
    dispatch (each costs the cold dispatch a little)."""
    return _run(F, B, I, H, hn, cells, new_free, F[5, :0], 2)


@njit(cache=True, nogil=True)
def _compact(qk1, qk2, inq, h1, h2, hn, size):
    """Drop the heap's stale entries and re-heapify; returns the new size."""
    m = 0
    for i in range(size):
        n = hn[i]
        if inq[n] and qk1[n] == h1[i] and qk2[n] == h2[i]:
            h1[m] = h1[i]
            h2[m] = h2[i]
            hn[m] = n
            m += 1
    for start in range(m // 2 - 1, -1, -1):
        i = start
        k1, k2, n = h1[i], h2[i], hn[i]
        while True:
            child = 2 * i + 1
            if child >= m:
                break
            if child + 1 < m and (h1[child + 1] < h1[child] or
                                  (h1[child + 1] == h1[child] and h2[child + 1] < h2[child])):
                child += 1
            if h1[child] < k1 or (h1[child] == k1 and h2[child] < k2):
                h1[i] = h1[child]
                h2[i] = h2[child]
                hn[i] = hn[child]
                i = child
            else:
                break
        h1[i] = k1
        h2[i] = k2
        hn[i] = n
    return m


@njit(cache=True, nogil=True)
def _path_cost(free, cp, has_cost, wp, path):
    total = 0.0
    for i in range(path.shape[0] - 1):
        d = path[i + 1] - path[i]
        for k in range(8):
            if _dr(k) * wp + _dc(k) == d:
                total += _edge(free, cp, has_cost, wp, path[i], k)
                break
    return total


class DStarLite:
    """Incremental planner from a moving start to a fixed goal on a grid.

    Parameters
    ----------
    passable : (H, W) bool array_like
        Where the robot's centre may be (configuration space).
    start, goal : (int, int)
        Cells (row, col); both must lie on the grid.
    cost : (H, W) float array_like, optional
        Cost per cell length, finite and > 0 on passable cells; ``None`` for uniform cost 1.
    h_scale : float, optional
        Heuristic weight per octile cell; default the smallest cost on a passable cell, which
        keeps the heuristic admissible as long as no later cost falls below it (a changed cost
        below it raises).

    Examples
    --------
    >>> free = np.ones((5, 5), bool)
    >>> d = DStarLite(free, (0, 0), (4, 4))
    >>> path, cost = d.plan()
    >>> len(path), round(cost, 6)
    (5, 5.656854)
    >>> d.update_cells([[2, 2]], [False])   # the centre is blocked: one cell changed
    1
    >>> path, cost = d.plan(); round(cost, 6)   # 2 straight steps + 2 diagonals (no corner cutting)
    6.828427
    """

    def __init__(self, passable, start, goal, cost=None, h_scale: float | None = None) -> None:
        free = np.asarray(passable)
        if free.ndim != 2 or min(free.shape) == 0:
            raise InputError(f"passable: expected a 2-D (H, W) mask, got shape {free.shape}")
        self.shape = (int(free.shape[0]), int(free.shape[1]))
        rows, cols = self.shape
        self._wp = cols + 2
        n = (rows + 2) * self._wp
        # Node arrays packed by type for _run (its docstring; views below): F = g, rhs, qk1, qk2,
        # cost, the float parameters; B = free, queued; I = the kept path's marks (near, pidx), the
        # change stamps, the state and the path buffer (a path visits a cell once; the rest is room for prefixes and
        # scratch for the descent that joins the kept path).
        self._F = np.zeros((6, n), np.float64)
        self._B = np.zeros((2, n), np.bool_)
        self._I = np.zeros(3 * n + N_STATE + 2 * (PATH_PAD + 2 * rows * cols + 2), np.int64)
        self._st = self._I[3 * n:3 * n + N_STATE]
        self._fpar = self._F[5, :2]  # k_m, heuristic scale
        self._free = self._B[0]
        self._free.reshape(rows + 2, self._wp)[1:-1, 1:-1] = free.astype(bool)
        self._cp = self._F[4]
        self._cp[:] = 1.0
        self._has_cost = cost is not None
        if self._has_cost:
            c = as_array("cost", cost, self.shape)
            ok = c[free.astype(bool)]
            if ok.size and (not np.all(np.isfinite(ok)) or ok.min() <= 0):
                raise InputError("cost: expected finite values > 0 on every passable cell")
            self._cp.reshape(rows + 2, self._wp)[1:-1, 1:-1] = np.where(np.isfinite(c), c, 1.0)
            self.h_scale = float(ok.min()) if (h_scale is None and ok.size) else float(h_scale or 1.0)
        else:
            self.h_scale = 1.0 if h_scale is None else float(h_scale)
        self._goal = self._flat(goal, "goal")
        self._start = self._flat(start, "start")
        self._last = self._start
        self._g, self._rhs, self._qk1, self._qk2 = self._F[0], self._F[1], self._F[2], self._F[3]
        self._g[:] = np.inf
        self._rhs[:] = np.inf
        self._inq = self._B[1]
        cap = 1 << 12
        self._H = np.empty((2, cap))
        self._hn = np.empty(cap, np.int64)
        self._path = self._I[3 * n + N_STATE:].reshape(-1, 2)
        st = self._st
        st[ST_GEN] = 1
        st[ST_START], st[ST_GOAL], st[ST_WP] = self._start, self._goal, self._wp
        st[ST_HAS_COST] = int(self._has_cost)
        st[ST_COMPACT] = cap
        self._fpar[0] = 0.0
        self._fpar[1] = self.h_scale
        self._rhs[self._goal] = 0.0
        # The goal is the one inconsistent vertex (g = inf, rhs = 0): queue it.
        k1 = _h(self._wp, self._start, self._goal, self.h_scale)
        self._inq[self._goal], self._qk1[self._goal], self._qk2[self._goal] = True, k1, 0.0
        self._H[0, 0], self._H[1, 0], self._hn[0] = k1, 0.0, self._goal
        st[ST_SIZE] = 1
        self._no_cells = np.zeros((0, 2), np.int64)
        self._no_cost = np.zeros(0, np.float64)
        self._no_free = np.zeros(0, np.bool_)

    # ------------------------------------------------------------------ helpers
    def _flat(self, rc, name: str) -> int:
        try:
            arr = np.asarray(rc, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{name}: expected a cell (row, col), got {rc!r}") from None
        if arr.size != 2 or not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise InputError(f"{name}: expected integer cell indices (row, col), got {rc!r}")
        r, c = int(arr[0]), int(arr[1])
        if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]):
            raise InputError(f"{name}: cell ({r}, {c}) is off the {self.shape[0]} x {self.shape[1]} grid")
        return (r + 1) * self._wp + c + 1

    def _grow(self) -> None:
        size = int(self._st[ST_SIZE])
        m = 2 * self._H.shape[1]
        H = np.empty((2, m))
        H[:, :size] = self._H[:, :size]
        hn = np.empty(m, np.int64)
        hn[:size] = self._hn[:size]
        self._H, self._hn = H, hn

    def _forget_path(self) -> None:
        """Make the next extraction a full greedy descent (the tests' reference)."""
        self._st[ST_VALID] = self._st[ST_END]

    def _cells(self, flat: np.ndarray) -> np.ndarray:
        r = flat // self._wp - 1
        return np.stack([r, flat - (r + 1) * self._wp - 1], axis=1).astype(np.int64)

    @property
    def km(self) -> float:
        """The key modifier ``k_m`` (heuristic distance the start has moved, summed)."""
        return float(self._fpar[0])

    @property
    def expanded(self) -> int:
        """Vertices expanded by the last search (:meth:`plan` or :meth:`repair`)."""
        return int(self._st[ST_EXPANDED])

    @property
    def passable(self) -> np.ndarray:
        """(H, W) bool: the planner's current map (a copy)."""
        return self._free.reshape(self.shape[0] + 2, self._wp)[1:-1, 1:-1].copy()

    @property
    def cost(self) -> np.ndarray | None:
        """(H, W) float64: the planner's current cost layer (a copy; 1 on blocked cells), or None."""
        if not self._has_cost:
            return None
        return self._cp.reshape(self.shape[0] + 2, self._wp)[1:-1, 1:-1].copy()

    @property
    def start(self) -> tuple[int, int]:
        rc = self._cells(np.array([self._start]))[0]
        return int(rc[0]), int(rc[1])

    # ------------------------------------------------------------------ public API
    def move_start(self, start) -> None:
        """The robot is now at cell ``start``: raise ``k_m`` by the heuristic distance moved."""
        s = self._flat(start, "start")
        if s != self._start:
            self._fpar[0] += _h(self._wp, self._last, s, self.h_scale)
            self._last = s
            self._start = s
            self._st[ST_START] = s

    def update_cells(self, cells, passable, cost=None) -> int:
        """Change cells' passability (and cost); returns how many actually changed.

        Parameters
        ----------
        cells : (N, 2) int array_like
            Cells (row, col) on the grid.
        passable : (N,) bool array_like
            Their new passability.
        cost : (N,) float array_like, optional
            Their new cost (maps with a cost layer only); ``None`` keeps the old cost.
        """
        rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        pv = np.asarray(passable, dtype=bool).reshape(-1)
        if pv.shape[0] != rc.shape[0]:
            raise InputError(f"passable: expected {rc.shape[0]} values (one per cell), got {pv.shape[0]}")
        if rc.size and (rc.min(axis=0) < 0).any() or rc.size and (rc.max(axis=0) >= self.shape).any():
            raise InputError("cells: every cell must lie on the grid")
        flat = (rc[:, 0] + 1) * self._wp + rc[:, 1] + 1
        if self._has_cost:
            cv = (self._cp[flat].copy() if cost is None
                  else np.asarray(cost, dtype=np.float64).reshape(-1))
            if cv.shape[0] != rc.shape[0]:
                raise InputError(f"cost: expected {rc.shape[0]} values (one per cell), got {cv.shape[0]}")
            if np.any(pv & ~(np.isfinite(cv) & (cv >= self.h_scale))):
                raise InputError(f"cost: expected finite values >= {self.h_scale} (the heuristic's scale) "
                                 "on passable cells")
            cv = np.where(np.isfinite(cv), cv, 1.0)
            changed = (self._free[flat] != pv) | (self._cp[flat] != cv)
        else:
            cv = np.ones(1)
            changed = self._free[flat] != pv
        return self._apply(rc[changed], pv[changed], cv[changed] if self._has_cost else self._no_cost)

    def update_passable_fast(self, cells: np.ndarray, passable: np.ndarray) -> int:
        """:meth:`update_cells` for trusted input: (N, 2) int64 cells on the grid that really
        change, (N,) bool new passability, costs kept."""
        return self._apply(np.ascontiguousarray(cells, np.int64), np.asarray(passable, np.bool_), self._no_cost)

    def _apply(self, rc: np.ndarray, pv: np.ndarray, cv: np.ndarray) -> int:
        while _run(self._F, self._B, self._I, self._H, self._hn, rc, pv, cv, 0)[0] == 3:
            self._grow()
        return int(len(rc))

    def repair(self, cells: np.ndarray, passable: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`update_passable_fast` then :meth:`plan` in one compiled call (the drive loop's
        hot path; trusted input: (N, 2) int64 cells that really change, (N,) bool; same result,
        except that the path is a **view** of the planner's own buffer, valid until its next call:
        copy it to keep it)."""
        # Slicing the buffer here costs less than boxing a view in the compiled call (measured,
        # benchmarks/dstar_repair_bench.py: numpy's own slicing is warm after the caller's numpy work).
        status, lo, hi, c = _repair(self._F, self._B, self._I, self._H, self._hn, cells, passable)
        if status == 1:
            return self._path[lo:hi], c
        return self._search(cells, passable, False)

    def set_passable(self, passable) -> int:
        """Replace the whole map; only the cells that differ are updated. Returns their count."""
        new = as_array("passable", np.asarray(passable, dtype=float), self.shape) > 0.5
        diff = np.argwhere(new != self.passable)
        if len(diff):
            self.update_cells(diff, new[diff[:, 0], diff[:, 1]])
        return int(len(diff))

    def plan(self) -> tuple[np.ndarray, float]:
        """Repair the search and return the current optimal path.

        Returns
        -------
        path : (K, 2) int64 ndarray
            Cells (row, col) from the start to the goal; (0, 2) if the goal is unreachable.
        cost : float
            Its cost [cells x cost], D* Lite's ``rhs`` at the start (``inf`` when unreachable);
            :meth:`path_cost` re-adds it edge by edge.
        """
        return self._search(self._no_cells, self._no_free)

    def _search(self, rc, pv, copy: bool = True) -> tuple[np.ndarray, float]:
        rc = np.ascontiguousarray(rc, np.int64)
        pv = np.asarray(pv, np.bool_)
        while True:
            status, lo, hi, c = _run(self._F, self._B, self._I, self._H, self._hn, rc, pv, self._no_cost, 2)
            if status == 1:
                break
            if status == 2:  # the changes are in: resume without them
                rc, pv = self._no_cells, self._no_free
            self._grow()
        if hi == lo:
            return np.zeros((0, 2), np.int64), float("inf")
        path = self._path[lo:hi]
        return (path.copy() if copy else path), c

    def path_cost(self, path) -> float:
        """Cost of a cell path (K, 2) on the current map, summed edge by edge (inf if not a path)."""
        rc = np.asarray(path, np.int64).reshape(-1, 2)
        flat = (rc[:, 0] + 1) * self._wp + rc[:, 1] + 1
        return float(_path_cost(self._free, self._cp, self._has_cost, self._wp, flat))
