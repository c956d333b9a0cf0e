"""RRT* (Karaman & Frazzoli 2011): a tree grown toward random samples, with best-parent choice
and rewiring inside a shrinking radius."""

from __future__ import annotations

import math

import numpy as np

from heteronav.checks import in_range, positive, whole_number
from heteronav.planning._los import segment_free, sight_eps
from heteronav.planning._raw import Raw
from heteronav.planning._sampling import as_rng
from heteronav.planning.gridmap import GridMap

#: Most iterations a run may ask for (memory is allocated up front).
MAX_ITERATIONS = 10_000_000


def plan_rrtstar(gmap: GridMap, start, goal, *, n_iterations: int = 2000, step_cells: float = 10.0,
                 goal_bias: float = 0.05, radius_factor: float = 1.0, rng=None, cut_corners: bool = False) -> Raw:
    """RRT* in continuous cell coordinates.

    Parameters
    ----------
    gmap : GridMap
    start, goal : (int, int)
        Passable cells.
    n_iterations : int
        Samples drawn (the tree has at most this many nodes plus the start).
    step_cells : float
        Largest extension per sample [cells].
    goal_bias : float
        Probability in [0, 1) of sampling the goal.
    radius_factor : float
        Scales the rewiring radius ``gamma * sqrt(log(n) / n)``, gamma as for PRM* over the free
        area; the radius never exceeds ``3 * step_cells``.
    rng : None, int or numpy.random.Generator
        Randomness; never the global state.
    cut_corners : bool
        Lenient edge check.

    Returns
    -------
    Raw
        The cheapest start-goal path in the final tree (an anytime planner: it keeps improving
        until ``n_iterations``); ``cells=None`` if the tree never reached the goal.
    """
    gen = as_rng(rng)
    n_iter = whole_number("n_iterations", n_iterations, 1, MAX_ITERATIONS)
    step = positive("step_cells", step_cells)
    bias = in_range("goal_bias", goal_bias, 0.0, 1.0, high_open=True)
    rf = positive("radius_factor", radius_factor)
    eps = sight_eps(cut_corners)
    passable = gmap.passable
    rows, cols = passable.shape
    free_cells = float(passable.sum())
    gamma = 2.0 * math.sqrt(1.5) * math.sqrt(free_cells / math.pi) * rf
    nodes = np.empty((n_iter + 1, 2))
    parent = np.full(n_iter + 1, -1, np.int64)
    cost = np.zeros(n_iter + 1)
    nodes[0] = start
    n = 1
    goal_pt = np.array(goal, np.float64)
    best_goal_parent, best_goal_cost = -1, np.inf
    for _ in range(n_iter):
        if gen.random() < bias:
            x = goal_pt.copy()
        else:
            x = np.array([gen.uniform(0, rows - 1), gen.uniform(0, cols - 1)])
        d = np.hypot(*(nodes[:n] - x).T)
        near_i = int(np.argmin(d))
        if d[near_i] == 0.0:
            continue
        if d[near_i] > step:
            x = nodes[near_i] + (x - nodes[near_i]) * (step / d[near_i])
        ri, ci = int(math.floor(x[0] + 0.5)), int(math.floor(x[1] + 0.5))
        if not (0 <= ri < rows and 0 <= ci < cols and passable[ri, ci]):
            continue
        if not segment_free(passable, nodes[near_i, 0], nodes[near_i, 1], x[0], x[1], eps):
            continue
        radius = min(gamma * math.sqrt(math.log(n + 1) / (n + 1)), 3.0 * step)
        dx = np.hypot(*(nodes[:n] - x).T)
        near = np.flatnonzero(dx <= max(radius, dx[near_i]))
        best_p, best_c = near_i, cost[near_i] + dx[near_i]
        for j in near[np.argsort(cost[near] + dx[near])]:
            cj = cost[j] + dx[j]
            if cj >= best_c:
                break
            if segment_free(passable, nodes[j, 0], nodes[j, 1], x[0], x[1], eps):
                best_p, best_c = int(j), cj
                break
        new = n
        nodes[new] = x
        parent[new] = best_p
        cost[new] = best_c
        n += 1
        # rewire
        for j in near:
            if j == best_p:
                continue
            cand = best_c + dx[j]
            if cand < cost[j] - 1e-12 and segment_free(passable, x[0], x[1], nodes[j, 0], nodes[j, 1], eps):
                delta = cost[j] - cand
                parent[j] = new
                # propagate the saving to j's subtree
                stack = [int(j)]
                while stack:
                    v = stack.pop()
                    cost[v] -= delta
                    stack.extend(np.flatnonzero(parent[:n] == v).tolist())
        dg = math.hypot(*(goal_pt - x))
        if dg <= step and best_c + dg < best_goal_cost and segment_free(passable, x[0], x[1], goal_pt[0], goal_pt[1], eps):
            best_goal_parent, best_goal_cost = new, best_c + dg
    params = {"n_iterations": n_iter, "step_cells": step, "goal_bias": bias, "radius_factor": rf,
              "cut_corners": bool(cut_corners), "tree_nodes": n}
    # the goal's best parent may have become cheaper by rewiring: re-scan the goal's neighbourhood
    dg_all = np.hypot(*(nodes[:n] - goal_pt).T)
    for j in np.flatnonzero(dg_all <= step)[np.argsort(cost[:n][dg_all <= step] + dg_all[dg_all <= step])]:
        if cost[j] + dg_all[j] >= best_goal_cost:
            break
        if segment_free(passable, nodes[j, 0], nodes[j, 1], goal_pt[0], goal_pt[1], eps):
            best_goal_parent, best_goal_cost = int(j), cost[j] + dg_all[j]
            break
    if best_goal_parent < 0:
        return Raw(None, None, n, params, detail=f"the tree of {n} nodes did not reach the goal (try more iterations)")
    seq = [best_goal_parent]
    while seq[-1] != 0:
        seq.append(int(parent[seq[-1]]))
    pts = np.vstack([nodes[seq[::-1]], goal_pt[None]])
    return Raw(pts, None, n, params)
