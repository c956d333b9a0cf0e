"""Theta* (the lazy variant): any-angle A* whose nodes may take any visible ancestor as parent."""

from __future__ import annotations

import numpy as np

from heteronav.planning._gridsearch import theta_star
from heteronav.planning._los import EMPTY_COST, sight_eps
from heteronav.planning._raw import Raw
from heteronav.planning.gridmap import GridMap



def plan_thetastar(gmap: GridMap, start, goal, *, cut_corners: bool = False, use_cost: bool = False) -> Raw:
    """Lazy Theta* (Nash et al. 2010) on the 8-connected grid, with line-of-sight checks.

    Parameters
    ----------
    gmap : GridMap
    start, goal : (int, int)
        Passable cells.
    cut_corners : bool
        Let segments pass through a corner shared by two blocked cells (default False: a segment
        may not touch any blocked cell, corners included).
    use_cost : bool
        With a cost layer, charge each segment its sampled cost integral (the path is then
        cheap but not guaranteed cheapest, and planning is much slower). Default False: Theta*
        plans geometric any-angle paths on the passable mask.

    Returns
    -------
    Raw
        Waypoints at the path's turning points (cell centres).
    """
    has_cost = bool(use_cost) and gmap.cost is not None
    cost = gmap.cost if has_cost else EMPTY_COST
    eps = sight_eps(cut_corners)
    params = {"cut_corners": bool(cut_corners), "use_cost": has_cost}
    path, g_goal, expanded = theta_star(gmap.passable, cost, has_cost, start[0], start[1], goal[0], goal[1],
                                        bool(cut_corners), eps)
    if path.shape[0] == 0:
        return Raw(None, None, int(expanded), params, proves_unreachable=True)
    return Raw(path.astype(np.float64), float(g_goal), int(expanded), params)
