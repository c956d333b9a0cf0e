"""Dijkstra and A* on the grid (compiled core in :mod:`heteronav.planning._gridsearch`)."""

from __future__ import annotations

import numpy as np

from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.planning._gridsearch import SQRT2, grid_search
from heteronav.planning._los import EMPTY_COST
from heteronav.planning._raw import Raw
from heteronav.planning.gridmap import GridMap



def _connectivity(connectivity) -> bool:
    if connectivity not in (4, 8):
        raise InputError(f"connectivity: expected 4 or 8, got {connectivity!r}")
    return connectivity == 8


def _run(gmap: GridMap, start, goal, connectivity, cut_corners, use_cost, h_weight, diagonal_cost) -> Raw:
    diagonal = _connectivity(connectivity)
    diag = in_range("diagonal_cost", diagonal_cost, 1.0, 2.0)
    has_cost = bool(use_cost) and gmap.cost is not None
    cost = gmap.cost if has_cost else EMPTY_COST
    h_scale = gmap.min_cost if has_cost else 1.0
    params: dict[str, int | float | bool] = {"connectivity": int(connectivity), "cut_corners": bool(cut_corners), "use_cost": has_cost}
    if diag != SQRT2:
        params["diagonal_cost"] = diag
    path, g_goal, expanded = grid_search(gmap.passable, cost, has_cost, start[0], start[1], goal[0], goal[1],
                                         diagonal, bool(cut_corners), h_weight, h_scale, diag)
    if path.shape[0] == 0:
        return Raw(None, None, int(expanded), params, proves_unreachable=True)
    return Raw(path.astype(np.float64), float(g_goal), int(expanded), params)


def plan_astar(gmap: GridMap, start, goal, *, connectivity: int = 8, cut_corners: bool = False,
               use_cost: bool = True, diagonal_cost: float = SQRT2) -> Raw:
    """A* with the octile (8-connected) or Manhattan (4-connected) heuristic.

    Parameters
    ----------
    gmap : GridMap
    start, goal : (int, int)
        Passable cells (checked by :func:`~heteronav.planning.api.plan`).
    connectivity : {4, 8}
        Moves per cell; a diagonal step has length sqrt(2) cells.
    cut_corners : bool
        Allow a diagonal step past a blocked orthogonal neighbour (default False: MovingAI rule).
    use_cost : bool
        Weigh each step by the mean cost of its two cells when the map has a cost layer.
    diagonal_cost : float
        Length charged for a diagonal step, in [1, 2]; sqrt(2) (default) gives octile lengths,
        1 reproduces pyastar2d's rule for side-by-side timing. The path's reported length is always
        its Euclidean polyline length.

    Returns
    -------
    Raw
        Optimal cell path; the heuristic is scaled by the map's smallest cost, so it stays
        admissible.
    """
    return _run(gmap, start, goal, connectivity, cut_corners, use_cost, 1.0, diagonal_cost)


def plan_dijkstra(gmap: GridMap, start, goal, *, connectivity: int = 8, cut_corners: bool = False,
                  use_cost: bool = True, diagonal_cost: float = SQRT2) -> Raw:
    """Dijkstra's algorithm (A* with a zero heuristic), stopping when the goal is settled.

    Parameters are those of :func:`plan_astar`.
    """
    return _run(gmap, start, goal, connectivity, cut_corners, use_cost, 0.0, diagonal_cost)
