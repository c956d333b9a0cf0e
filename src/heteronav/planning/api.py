"""One interface to every planner: ``plan(map, start, goal, planner=NAME, **options)``."""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable

import numpy as np

from heteronav.errors import InputError
from heteronav.planning._gridsearch import label_reachable
from heteronav.planning._los import segment_cost, segments_free, sight_eps
from heteronav.planning._raw import Raw
from heteronav.planning.gridmap import GridMap
from heteronav.planning.result import NoPath, NoPathReason, Path


def _registry() -> dict[str, Callable]:
    from heteronav.planning import dp, grid_planners, image_planner, prm, rrtstar, thetastar, visibility

    return {
        "dijkstra": grid_planners.plan_dijkstra,
        "astar": grid_planners.plan_astar,
        "thetastar": thetastar.plan_thetastar,
        "prm": prm.plan_prm,
        "rrtstar": rrtstar.plan_rrtstar,
        "dp": dp.plan_dp,
        "image": image_planner.plan_image,
        "visibility": visibility.plan_visibility,
    }


#: Names accepted by :func:`plan`, in the order the benchmarks report them.
PLANNERS = ("dijkstra", "astar", "thetastar", "visibility", "prm", "rrtstar", "dp", "image")


def _path_free(gmap: GridMap, cells: np.ndarray, cut_corners: bool) -> bool:
    if len(cells) < 2:
        return bool(gmap.passable[int(round(cells[0, 0])), int(round(cells[0, 1]))]) if len(cells) else False
    eps = sight_eps(cut_corners)
    return bool(np.all(segments_free(gmap.passable, np.ascontiguousarray(cells[:-1]),
                                     np.ascontiguousarray(cells[1:]), eps)))


def _as_declared_type(name: str, value, default):
    """An option's value checked against the kind of its default: a flag must be a bool (or 0/1),
    so that a string such as ``"no"`` is not taken for true."""
    if isinstance(default, bool):
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, (int, float, np.integer, np.floating)) and value in (0, 1):
            return bool(value)
        raise InputError(f"{name}: expected true or false, got {value!r}")
    return value


def plan(map: GridMap, start, goal, planner: str = "astar", **options) -> Path | NoPath:
    """Plan a path from ``start`` to ``goal`` on ``map``.

    Parameters
    ----------
    map : GridMap
        The planning map; ``map.passable`` is the configuration space (inflate it first for a
        robot with a radius, :meth:`GridMap.inflate`).
    start, goal : (int, int) or WorldXY
        A cell (row, col), or world metres as :class:`~heteronav.planning.gridmap.WorldXY`
        (snapped to the cell that contains it).
    planner : str
        One of :data:`PLANNERS`.
    **options
        The planner's options (see each planner's function, e.g.
        :func:`heteronav.planning.grid_planners.plan_astar`).

    Returns
    -------
    Path or NoPath
        ``NoPath`` (falsy) when the start or goal is off the map or in an obstacle, when the goal is
        unreachable, or when a sampling planner found no path.

    Raises
    ------
    InputError
        On an unknown planner or option, or a malformed start or goal.

    Examples
    --------
    >>> m = GridMap.from_blocked(np.zeros((5, 5), bool))
    >>> p = plan(m, (0, 0), (4, 4), planner="astar")
    >>> round(p.length_m, 6), p.cells.shape
    (5.656854, (5, 2))
    >>> bool(plan(m, (0, 0), (9, 9)))
    False
    """
    if not isinstance(map, GridMap):
        raise InputError(f"map: expected a GridMap, got {type(map).__name__}")
    registry = _registry()
    if planner not in registry:
        raise InputError(f"planner: expected one of {', '.join(PLANNERS)}, got {planner!r}")
    fn = registry[planner]
    accepted = [p for p in inspect.signature(fn).parameters.values() if p.kind is p.KEYWORD_ONLY]
    names = {p.name for p in accepted}
    for key in options:
        if key not in names:
            raise InputError(f"{key}: not an option of planner {planner!r} (options: {', '.join(sorted(names))})")
    options = {key: _as_declared_type(key, value, next(p for p in accepted if p.name == key).default)
               for key, value in options.items()}
    s = map.cell_of(start, "start")
    g = map.cell_of(goal, "goal")
    for rc, off, blocked, label in ((s, NoPathReason.START_OFF_MAP, NoPathReason.START_BLOCKED, "start"),
                                    (g, NoPathReason.GOAL_OFF_MAP, NoPathReason.GOAL_BLOCKED, "goal")):
        if not map.contains(rc):
            return NoPath(planner, off, f"{label} cell {rc} is outside the {map.shape} map", parameters=options)
        if not map.passable[rc]:
            why = "an obstacle" if map.base_blocked[rc] else f"the robot-radius margin ({map.robot_radius_m:g} m)"
            return NoPath(planner, blocked, f"{label} cell {rc} lies in {why}", parameters=options)
    t0 = time.perf_counter()
    if s == g:
        cells = np.array([s], np.float64)
        return Path(planner, cells, map.grid.cell_to_world(cells), 0.0, 0.0, time.perf_counter() - t0, 0,
                    {"start_is_goal": True})
    raw: Raw = fn(map, s, g, **options)
    elapsed = time.perf_counter() - t0
    if raw.cells is None:
        any_diag = bool(raw.params.get("cut_corners", False))
        if raw.proves_unreachable or not label_reachable(map.passable, s[0], s[1], any_diag)[g]:
            return NoPath(planner, NoPathReason.UNREACHABLE, f"goal {g} is not reachable from start {s}",
                          elapsed, raw.expanded, raw.params)
        return NoPath(planner, NoPathReason.NOT_FOUND, raw.detail or "the planner found no path",
                      elapsed, raw.expanded, raw.params)
    cells = np.asarray(raw.cells, dtype=np.float64).reshape(-1, 2)
    if not _path_free(map, cells, bool(raw.params.get("cut_corners", False))):
        # a safety net: a planner must never hand back a path through its own obstacles
        return NoPath(planner, NoPathReason.NOT_FOUND,
                      "the planner's path failed the final line-of-sight check and was withheld",
                      elapsed, raw.expanded, raw.params)
    res = map.resolution_m
    d = np.diff(cells, axis=0)
    length_cells = float(np.hypot(d[:, 0], d[:, 1]).sum())
    if raw.cost_cells is not None:
        cost_cells = raw.cost_cells
    elif map.cost is None:
        cost_cells = length_cells
    else:
        cost_cells = float(sum(segment_cost(map.cost, a[0], a[1], b[0], b[1]) for a, b in zip(cells[:-1], cells[1:])))
    return Path(planner, cells, map.grid.cell_to_world(cells), length_cells * res, cost_cells * res,
                elapsed, int(raw.expanded), raw.params)
