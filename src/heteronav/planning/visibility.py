"""Visibility-graph planner: any-angle shortest paths around polygonal obstacles.

Steps
-----
1. Trace the contours of the map's obstacles (``base_blocked``) with OpenCV.
2. Simplify each contour by Douglas-Peucker (``simplify_cells`` tolerance).
3. Keep the convex vertices (the obstacle wedge spans less than 180 degrees) and inflate them by
   the robot radius: ring each with points on its offset arc (every ``arc_step_deg``, at the
   radius plus a margin), snapped to passable cell centres of the configuration space.
4. Join start, goal and the vertices by every straight segment that does not head into the
   obstacle at a vertex end, and search the graph with A* (Euclidean heuristic), testing an
   edge's line of sight (the same test as Theta*, on the configuration space) only when the search
   pops it. With a cost layer (``use_cost=True``) every edge is tested and weighed, then Dijkstra.

On a map of polygonal obstacles this gives the Euclidean shortest path up to the vertex
placement (within about a cell per bend). Every edge is line-of-sight checked on the passable
mask, so the path is never invalid, whatever the simplification did.

Costs: with ``use_cost=True`` and a cost layer, each edge is weighted by its sampled cost
integral, giving the cheapest path *through visibility-graph vertices* (not the cheapest path in
general: where costs vary smoothly the optimum bends between obstacle corners). The default
``use_cost=False`` plans the geometric shortest path. If the graph does not connect start and
goal (a vertex could not be placed in a narrow passage), or would exceed ``max_vertices`` vertices,
the planner falls back to ``thetastar`` and says so in ``parameters["fallback"]``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

from heteronav.checks import in_range, whole_number
from heteronav.planning._gridsearch import lazy_graph_astar
from heteronav.planning._los import segment_cost, segments_free, sight_eps
from heteronav.planning._raw import Raw
from heteronav.planning._sampling import graph_shortest_path
from heteronav.planning.gridmap import GridMap

#: Default Douglas-Peucker tolerance [cells].
DEFAULT_SIMPLIFY_CELLS = 1.0
#: Offsets tried beyond the robot radius plus the simplification tolerance when placing a vertex [cells].
VERTEX_MARGINS_CELLS = (0.25, 0.75, 1.25, 2.0, 3.0, 4.5)
#: Largest visibility graph built before falling back to Theta*.
DEFAULT_MAX_VERTICES = 3000
#: Grid corner cells are added as vertices automatically up to this many.
AUTO_GRID_CORNERS = 600
#: Default angular spacing of the vertices placed around a corner's offset arc [deg].
DEFAULT_ARC_STEP_DEG = 22.5
#: An edge may leave a vertex at most this far into the obstacle side: cos(angle to outward) >= -this.
TANGENT_COS = 0.75


def convex_vertices(blocked: np.ndarray, simplify_cells: float, max_contours: int | None = None):
    """Convex corners of the obstacles' simplified contours.

    Parameters
    ----------
    blocked : (H, W) bool ndarray
    simplify_cells : float
        Douglas-Peucker tolerance [cells].
    max_contours : int, optional
        Give up (return None) when the obstacles have more contours than this.

    Returns
    -------
    corners : (V, 2) float ndarray
        Corner cells (row, col).
    bisector : (V, 2) float ndarray
        Unit outward bisector (row, col) of each corner.
    sides : (V, 2, 2) float ndarray
        Unit vectors from the corner to its two polygon neighbours.
    """
    contours, _ = cv2.findContours(blocked.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    if max_contours is not None and len(contours) > max_contours:
        return None
    rows, cols = blocked.shape
    corners, bis, sides = [], [], []
    for cnt in contours:
        poly = cv2.approxPolyDP(cnt, simplify_cells, True)[:, 0, ::-1].astype(np.float64)  # (row, col)
        if len(poly) < 3:
            # a speck or a thin segment: try its points with the four diagonal directions
            for v in np.unique(cnt[:, 0, ::-1], axis=0).astype(np.float64)[:8]:
                for d in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                    u = np.array(d, np.float64) / math.sqrt(2.0)
                    corners.append(v)
                    bis.append(u)
                    sides.append(np.zeros((2, 2)))  # no wedge: every edge counts as tangent
            continue
        prev = np.roll(poly, 1, axis=0)
        nxt = np.roll(poly, -1, axis=0)
        for v, a, b in zip(poly, prev, nxt):
            ea, eb = a - v, b - v
            na, nb = np.hypot(*ea), np.hypot(*eb)
            if na == 0 or nb == 0:
                continue
            ea, eb = ea / na, eb / nb
            u = -(ea + eb)
            nu = np.hypot(*u)
            if nu < 1e-6:
                continue
            u /= nu
            # convex obstacle corner: just outside along the bisector is free
            q = np.floor(v + 1.5 * u + 0.5).astype(int)
            if 0 <= q[0] < rows and 0 <= q[1] < cols and blocked[q[0], q[1]]:
                continue
            corners.append(v)
            bis.append(u)
            sides.append(np.stack([ea, eb]))
    if not corners:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2))
    return np.array(corners), np.array(bis), np.array(sides)


@njit(cache=True, nogil=True)
def grid_corner_cells(passable, cap):
    """Free cells at a convex corner of the configuration-space obstacles (at most ``cap + 1``).

    A cell qualifies for a diagonal direction (dr, dc) when the diagonal neighbour is blocked (or
    off the map) and both orthogonal neighbours it shares with that diagonal are free. Any-angle
    paths on the grid bend only at such cells. The scan stops after ``cap + 1`` hits, so a caller
    can tell "more than cap" cheaply.

    Returns
    -------
    cells : (K, 2) float ndarray
        (row, col).
    outward : (K, 2) float ndarray
        Unit direction away from the blocked diagonal neighbour.
    """
    h, w = passable.shape
    cells = np.empty((cap + 1, 2))
    outs = np.empty((cap + 1, 2))
    k = 0
    inv = 1.0 / math.sqrt(2.0)
    for r in range(h):
        for c in range(w):
            if not passable[r, c]:
                continue
            for dr in (-1, 1):
                for dc in (-1, 1):
                    nr, nc = r + dr, c + dc
                    vert = 0 <= nr < h and passable[nr, c]
                    horz = 0 <= nc < w and passable[r, nc]
                    if not (vert and horz):
                        continue
                    if passable[nr, nc]:
                        continue
                    cells[k, 0] = r
                    cells[k, 1] = c
                    outs[k, 0] = -dr * inv
                    outs[k, 1] = -dc * inv
                    k += 1
                    if k > cap:
                        return cells[:k], outs[:k]
    return cells[:k], outs[:k]


@njit(cache=True, nogil=True)
def candidate_edges(nodes, outward, tangent_cos, use_filter):
    """All node pairs that pass the tangent filter, as a symmetric CSR adjacency.

    Nodes 0 and 1 (start and goal) are never filtered; a zero ``outward`` row disables the filter
    at that vertex.

    Returns
    -------
    indptr : (N + 1,) int64 ndarray
    indices : (E,) int64 ndarray
    """
    n = nodes.shape[0]
    deg = np.zeros(n, np.int64)
    for twice in range(2):
        if twice == 1:
            indptr = np.zeros(n + 1, np.int64)
            for i in range(n):
                indptr[i + 1] = indptr[i] + deg[i]
            indices = np.empty(indptr[n], np.int64)
            fill = indptr[:-1].copy()
        for i in range(n):
            for j in range(i + 1, n):
                if use_filter:
                    er = nodes[j, 0] - nodes[i, 0]
                    ec = nodes[j, 1] - nodes[i, 1]
                    ne = math.sqrt(er * er + ec * ec)
                    if ne == 0.0:
                        continue
                    if i >= 2 and (er * outward[i, 0] + ec * outward[i, 1]) / ne < -tangent_cos:
                        continue
                    if j >= 2 and -(er * outward[j, 0] + ec * outward[j, 1]) / ne < -tangent_cos:
                        continue
                if twice == 0:
                    deg[i] += 1
                    deg[j] += 1
                else:
                    indices[fill[i]] = j
                    fill[i] += 1
                    indices[fill[j]] = i
                    fill[j] += 1
    return indptr, indices


def _perp_toward(e, u):
    """Unit normal of direction ``e`` on the side of ``u``."""
    n = np.array([-e[1], e[0]])
    return n if n @ u >= 0 else -n


def _place(passable, corners, bisector, sides, radius_cells, arc_step_rad, tolerance_cells):
    """Ring each convex corner with vertices on its offset arc, in the configuration space.

    The offset of a polygon corner by the robot radius is a circular arc from the normal of one
    side to the normal of the other. The arc is replaced by points every ``arc_step_rad`` at
    radius ``(r + margin) / cos(step / 2)`` (a circumscribed polygon, so its edges clear the arc),
    each snapped to the nearest passable cell, trying larger margins where the first is blocked.

    Returns
    -------
    points : (P, 2) float ndarray
        Vertex cells (row, col).
    outward : (P, 2) float ndarray
        Unit direction from the corner to each vertex.
    """
    rows, cols = passable.shape
    pts, outs = [], []
    for v, u, sd in zip(corners, bisector, sides):
        if not sd.any():
            dirs = [u]
        else:
            na, nb = _perp_toward(sd[0], u), _perp_toward(sd[1], u)
            ext = math.acos(float(np.clip(na @ nb, -1.0, 1.0)))
            k = max(int(math.ceil(ext / arc_step_rad)), 1)
            ang_a = math.atan2(na[1], na[0])
            turn = math.atan2(na[0] * nb[1] - na[1] * nb[0], na @ nb)
            dirs = [np.array([math.cos(ang_a + turn * t / k), math.sin(ang_a + turn * t / k)]) for t in range(k + 1)]
            step = abs(turn) / k
        scale = 1.0 / math.cos(min(step if sd.any() else 0.0, 1.2) / 2.0)
        for d in dirs:
            for margin in VERTEX_MARGINS_CELLS:
                q = np.floor(v + d * ((radius_cells + tolerance_cells + margin) * scale) + 0.5).astype(np.int64)
                if 0 <= q[0] < rows and 0 <= q[1] < cols and passable[q[0], q[1]]:
                    pts.append(q)
                    outs.append(d)
                    break
    if not pts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.array(pts, np.float64), np.array(outs, np.float64)


def _fallback(gmap, start, goal, cut_corners, use_cost, params, why, expanded=0) -> Raw:
    from heteronav.planning.thetastar import plan_thetastar

    fb = plan_thetastar(gmap, start, goal, cut_corners=cut_corners, use_cost=use_cost)
    params["fallback"] = why
    return Raw(fb.cells, fb.cost_cells, expanded + fb.expanded, params, fb.proves_unreachable, fb.detail)


def plan_visibility(gmap: GridMap, start, goal, *, simplify_cells: float = DEFAULT_SIMPLIFY_CELLS,
                    arc_step_deg: float = DEFAULT_ARC_STEP_DEG, tangent_filter: bool = True,
                    grid_corners: bool | None = None, max_vertices: int = DEFAULT_MAX_VERTICES,
                    use_cost: bool = False, cut_corners: bool = False) -> Raw:
    """Shortest path on the visibility graph of the inflated, simplified obstacle polygons.

    Parameters
    ----------
    gmap : GridMap
        Obstacles come from ``base_blocked``; line of sight is tested on ``passable`` (which
        already carries the robot radius ``robot_radius_m``).
    start, goal : (int, int)
        Passable cells.
    simplify_cells : float
        Douglas-Peucker tolerance [cells], >= 0.
    arc_step_deg : float
        Angular spacing of the vertices around each corner's offset arc [deg], in (0, 90].
    tangent_filter : bool
        Drop edges that head into the obstacle at a vertex end (they cannot lie on a shortest
        path); saves line-of-sight tests.
    grid_corners : bool, optional
        Also use every convex corner cell of the configuration space as a vertex
        (:func:`grid_corner_cells`). This makes the result at least as short as the octile
        optimum on cluttered maps whose obstacles are not polygons at the simplification scale,
        at a cost quadratic in their number. Default: only when there are at most
        :data:`AUTO_GRID_CORNERS` of them.
    max_vertices : int
        Above this many vertices (maps of many small obstacles, e.g. random noise) the graph
        would be too large: the planner falls back to ``thetastar`` and says so in
        ``parameters["fallback"]``.
    use_cost : bool
        Weigh edges by the cost layer (see the module notes).
    cut_corners : bool
        Lenient line-of-sight test.

    Returns
    -------
    Raw
    """
    tol = in_range("simplify_cells", simplify_cells, 0.0)
    max_vertices = whole_number("max_vertices", max_vertices, 2)
    arc_step = in_range("arc_step_deg", arc_step_deg, 0.0, 90.0, low_open=True)
    eps = sight_eps(cut_corners)
    passable = gmap.passable
    r_cells = gmap.robot_radius_m / gmap.resolution_m
    has_cost = bool(use_cost) and gmap.cost is not None
    params = {"simplify_cells": tol, "arc_step_deg": arc_step, "tangent_filter": bool(tangent_filter),
              "max_vertices": max_vertices, "use_cost": has_cost,
              "cut_corners": bool(cut_corners), "fallback": None}
    s = np.array(start, np.float64)
    g = np.array(goal, np.float64)
    found = convex_vertices(gmap.base_blocked, max(tol, 1e-3), max_contours=max_vertices // 2)
    if found is None:
        return _fallback(gmap, start, goal, cut_corners, use_cost, params,
                         f"thetastar (more than {max_vertices // 2} obstacle contours)")
    corners, bis, sides = found
    verts, outward = _place(passable, corners, bis, sides, r_cells, math.radians(arc_step), tol)
    cap = AUTO_GRID_CORNERS if grid_corners is None else (min(passable.size * 4, 1 << 21) if grid_corners else 0)
    gc_cells, gc_out = grid_corner_cells(passable, cap)
    use_gc = len(gc_cells) <= AUTO_GRID_CORNERS if grid_corners is None else bool(grid_corners)
    params["grid_corners"] = use_gc
    if use_gc and len(gc_cells):
        verts = np.vstack([verts, gc_cells]) if len(verts) else gc_cells
        outward = np.vstack([outward, gc_out]) if len(outward) else gc_out
    if len(verts):
        verts, first, counts = np.unique(verts, axis=0, return_index=True, return_counts=True)
        outward = outward[first]
        # a cell reached from several corners has no single outward side: do not filter its edges
        outward[counts > 1] = 0.0
    nodes = np.vstack([s[None], g[None], verts])
    n = len(nodes)
    params["vertices"] = n - 2
    if n > max_vertices:
        return _fallback(gmap, start, goal, cut_corners, use_cost, params,
                         f"thetastar (graph of {n} vertices exceeds max_vertices={max_vertices})")
    out_all = np.vstack([np.zeros((2, 2)), outward]) if len(outward) else np.zeros((2, 2))
    indptr, indices = candidate_edges(nodes, np.ascontiguousarray(out_all), TANGENT_COS, bool(tangent_filter))
    if has_cost:
        src = np.repeat(np.arange(n), np.diff(indptr))
        keep = src < indices
        ii, jj = src[keep], indices[keep]
        free = segments_free(passable, nodes[ii], nodes[jj], eps) if len(ii) else np.zeros(0, bool)
        ii, jj = ii[free], jj[free]
        w = np.array([segment_cost(gmap.cost, *nodes[a], *nodes[b]) for a, b in zip(ii, jj)])
        params["edges_checked"] = int(len(free))
        seq, _ = graph_shortest_path(n, np.stack([ii, jj], axis=1), w, 0, 1)
    else:
        # geometric lengths: lazy A*, testing line of sight only on edges it pops
        found, _, tests = lazy_graph_astar(nodes, indptr, indices, passable, eps, 0, 1)
        params["edges_checked"] = int(tests)
        seq = found.tolist() if len(found) else None
    if seq is None:
        return _fallback(gmap, start, goal, cut_corners, use_cost, params,
                         "thetastar (the visibility graph does not connect start and goal)", n)
    return Raw(nodes[seq], None, n, params)
