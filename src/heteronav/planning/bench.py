"""Benchmarks as library functions (no files, no printing): the MovingAI suite and the planners on a
built-in scene. :mod:`heteronav.planning.stages` writes their results.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from heteronav.errors import InputError
from heteronav.planning.api import plan
from heteronav.planning.gridmap import GridMap, WorldXY
from heteronav.planning.mapio import read_movingai_map, read_scenarios
from heteronav.planning.validate import Validator
from heteronav.progress import ProgressHook

#: Planners the MovingAI benchmark accepts, and whether each must reproduce the optimum exactly.
MOVINGAI_PLANNERS = {"astar": True, "dijkstra": True, "thetastar": False, "visibility": False}
#: Relative tolerance on a MovingAI optimal length (the files give about 5 significant digits).
MOVINGAI_TOL = 1e-4


def find_movingai_maps(paths) -> list[FsPath]:
    """Expand files and folders into ``.map`` files that have a ``.map.scen`` beside them.

    Raises
    ------
    InputError
        If a path does not exist, or no map with scenarios is found.
    """
    out: list[FsPath] = []
    for p in (FsPath(x) for x in paths):
        if p.is_dir():
            out.extend(sorted(m for m in p.glob("*.map") if m.with_name(m.name + ".scen").is_file()))
        elif p.is_file():
            if not p.with_name(p.name + ".scen").is_file():
                raise InputError(f"maps: {str(p)!r} has no scenario file {p.name + '.scen'!r} beside it")
            out.append(p)
        else:
            raise InputError(f"maps: no such file or directory {str(p)!r}")
    if not out:
        raise InputError("maps: found no MovingAI .map file with a .map.scen beside it")
    return out


def bench_movingai_map(map_path, planner: str = "astar", limit: int | None = None,
                       progress: ProgressHook | None = None) -> dict:
    """Solve a map's scenarios and compare with the optimal octile lengths.

    Parameters
    ----------
    map_path : path
        A ``.map`` file with its ``.map.scen`` beside it.
    planner : {"astar", "dijkstra", "thetastar", "visibility"}
    limit : int, optional
        Solve only the ``limit`` longest scenarios.
    progress : ProgressHook, optional

    Returns
    -------
    dict
        ``map``, ``queries``, ``mismatches`` (exact planners: length differs from the optimum by more
        than the tolerance; any-angle planners: longer than the optimum), ``max_abs_error`` [cells],
        ``mean_time_s``, ``max_time_s``, ``invalid_paths`` (independent validation),
        ``no_path``, and for any-angle planners ``mean_length_ratio`` / ``max_length_ratio`` (to
        the octile optimum).
    """
    if planner not in MOVINGAI_PLANNERS:
        raise InputError(f"planner: expected one of {', '.join(MOVINGAI_PLANNERS)}, got {planner!r}")
    p = FsPath(map_path)
    gmap = read_movingai_map(p)
    scen = read_scenarios(p.with_name(p.name + ".scen"))
    if limit is not None:
        if limit < 1:
            raise InputError(f"limit: expected an integer >= 1, got {limit}")
        scen = sorted(scen, key=lambda s: -s.optimal_length)[:limit]
    validator = Validator(gmap.base_blocked, gmap.resolution_m, 0.0)
    exact = MOVINGAI_PLANNERS[planner]
    times, errors, ratios = [], [], []
    mismatches = invalid = no_path = 0
    label = f"{p.stem} ({planner})"
    if scen:
        plan(gmap, scen[0].start, scen[0].goal, planner=planner)  # warm-up: load the compiled code
    if progress:
        progress(0, len(scen), label)
    for k, s in enumerate(scen):
        res = plan(gmap, s.start, s.goal, planner=planner)
        if not res:
            no_path += 1
            mismatches += 1
        else:
            times.append(res.time_s)
            length = res.length_cells
            err = length - s.optimal_length
            errors.append(abs(err))
            tol = MOVINGAI_TOL * max(1.0, s.optimal_length)
            if exact and abs(err) > tol or not exact and err > tol:
                mismatches += 1
            if s.optimal_length > 0:
                ratios.append(length / s.optimal_length)
            if not validator.check(res.cells).valid:
                invalid += 1
        if progress:
            progress(k + 1, len(scen), label)
    entry = {"map": p.name, "planner": planner, "queries": len(scen), "mismatches": mismatches,
             "max_abs_error": float(max(errors)) if errors else 0.0,
             "mean_time_s": float(np.mean(times)) if times else 0.0,
             "max_time_s": float(np.max(times)) if times else 0.0,
             "invalid_paths": invalid, "no_path": no_path}
    if not exact:
        entry["mean_length_ratio"] = float(np.mean(ratios)) if ratios else float("nan")
        entry["max_length_ratio"] = float(np.max(ratios)) if ratios else float("nan")
    return entry


def bench_movingai(paths, planner: str = "astar", limit: int | None = None,
                   progress: ProgressHook | None = None) -> dict:
    """Run :func:`bench_movingai_map` on every map found under ``paths``; returns the JSON document."""
    maps = find_movingai_maps(paths)
    entries = [bench_movingai_map(m, planner, limit, progress) for m in maps]
    return {"benchmark": "movingai", "planner": planner, "limit": limit, "tolerance_rel": MOVINGAI_TOL,
            "rules": "8-connected, diagonal sqrt(2), no corner cutting",
            "total_queries": sum(e["queries"] for e in entries),
            "total_mismatches": sum(e["mismatches"] for e in entries),
            "total_invalid_paths": sum(e["invalid_paths"] for e in entries), "maps": entries}


# ---------------------------------------------------------------- scene benchmark
@dataclass(frozen=True)
class SceneMaps:
    """The maps one scene gives the planners.

    Attributes
    ----------
    occupancy : GridMap
        What a 2-D top view shows: boxes and walls only (depth-blind), inflated by the robot radius.
    terrain : GridMap
        The true terrain map (hazard | unknown blocked, slope cost), inflated.
    blind : GridMap
        No obstacles at all (the image planner sees only its images), with the robot radius.
    true_hazard : (H, W) bool ndarray
        True hazards, for validation.
    start, goal : WorldXY
    robot_radius_m : float
    """

    occupancy: GridMap
    terrain: GridMap
    blind: GridMap
    true_hazard: np.ndarray
    start: WorldXY
    goal: WorldXY
    robot_radius_m: float


def scene_maps(scene, robot_radius_m: float | None = None) -> SceneMaps:
    """Build the occupancy, terrain and blind maps of a simulator scene.

    Parameters
    ----------
    scene : heteronav.sim.Scene
    robot_radius_m : float, optional
        Default: the UGV's circumscribed radius (half its footprint diagonal).
    """
    from heteronav.sim.scene import LABELS

    t = scene.truth.terrain
    u = scene.truth.ugv
    r = float(np.hypot(u.spec.length_m, u.spec.width_m) / 2) if robot_radius_m is None else float(robot_radius_m)
    labels = scene.truth.labels
    visible = (labels == LABELS["box"]) | (labels == LABELS["wall"])
    occ = GridMap(t.grid, ~visible, visible).inflate(r)
    terr = GridMap.from_terrain(t).inflate(r)
    none = np.zeros(t.grid.shape, bool)
    blind = GridMap(t.grid, ~none, none).inflate(r)
    return SceneMaps(occ, terr, blind, np.asarray(t.blocked, bool), WorldXY(u.x_m, u.y_m),
                     WorldXY(scene.truth.goal.x_m, scene.truth.goal.y_m), r)


#: (planner, input, options) run by :func:`bench_planners`, in report order.
SCENE_RUNS: tuple[tuple[str, str, dict[str, object]], ...] = (
    ("astar", "occupancy", {}), ("prm", "occupancy", {"rng": 0}), ("dijkstra", "occupancy", {}),
    ("thetastar", "occupancy", {}), ("rrtstar", "occupancy", {"rng": 0}),
    ("astar", "terrain", {}), ("dijkstra", "terrain", {}), ("thetastar", "terrain", {}),
    ("visibility", "terrain", {}), ("prm", "terrain", {"rng": 0}), ("rrtstar", "terrain", {"rng": 0}),
    ("dp", "terrain", {}), ("image", "terrain", {}),
)


def _entry(name, inp, res, validator, extra=None) -> dict:
    e = {"planner": name, "input": inp, "found": bool(res)}
    if res:
        v = validator.check(res.cells)
        e.update({"time_s": res.time_s, "length_m": res.length_m, "cost": res.cost, "valid": v.valid,
                  "hazard_cells_crossed": v.hazard_cells_crossed, "collisions_at_radius": v.collisions,
                  "min_clearance_m": v.min_clearance_m, "max_slope_deg": v.max_slope_deg,
                  "waypoints": int(len(res.cells)), "nodes_expanded": res.nodes_expanded,
                  "parameters": {k: v for k, v in res.parameters.items() if not isinstance(v, np.ndarray)}})
    else:
        e.update({"time_s": res.time_s, "length_m": None, "valid": False, "hazard_cells_crossed": None,
                  "reason": res.reason.value, "detail": res.detail})
    if extra:
        e.update(extra)
    return e


def bench_planners(scene, top_view=None, anchors: bool = True, progress: ProgressHook | None = None) -> dict:
    """Run every planner on one scene and validate each path against the true hazards.

    Parameters
    ----------
    scene : heteronav.sim.Scene
    top_view : heteronav.sim.topview.TopView, optional
        Input of the image planner; rendered when omitted.
    anchors : bool
        Also time the installed reference implementations (pyastar2d, scikit-image MCP, OMPL) on
        the same occupancy and terrain grids.
    progress : ProgressHook, optional

    Returns
    -------
    dict
        ``scene``, ``grid``, ``robot_radius_m``, ``planners`` (one entry each: ``planner``,
        ``input``, ``time_s``, ``length_m``, ``valid``, ``hazard_cells_crossed``, ...) and
        ``anchors``.
    """
    from heteronav.sim.topview import render_top_view

    maps = scene_maps(scene)
    if top_view is None:
        top_view = render_top_view(scene)
    validator = Validator(maps.true_hazard, scene.grid.resolution_m, maps.robot_radius_m,
                          scene.truth.terrain.elevation, scene.truth.terrain.slope_rad)
    entries = []
    total = len(SCENE_RUNS)
    for k, (name, inp, opts) in enumerate(SCENE_RUNS):
        if progress:
            progress(k, total, f"planners on {scene.name}")
        if name == "image":
            res = plan(maps.blind, maps.start, maps.goal, planner="image", image=top_view.image,
                       disparity=top_view.disparity, focal_px=top_view.focal_px, baseline_m=top_view.baseline_m)
            entries.append(_entry(name, inp, res, validator, {"source": "top-view image + disparity"}))
            continue
        gmap = maps.occupancy if inp == "occupancy" else maps.terrain
        res = plan(gmap, maps.start, maps.goal, planner=name, **opts)
        entries.append(_entry(name, inp, res, validator))
    if progress:
        progress(total, total, f"planners on {scene.name}")
    anchor_entries = []
    if anchors:
        from heteronav.planning import anchors as anc

        s = maps.terrain.cell_of(maps.start, "start")
        g = maps.terrain.cell_of(maps.goal, "goal")
        for inp, gmap in (("occupancy", maps.occupancy), ("terrain", maps.terrain)):
            for run in anc.available_anchors():
                r = run(gmap, s, g)
                if r is None:
                    continue
                e = {"planner": r.name, "input": inp, "rules": r.rules, "time_s": r.time_s,
                     "length_m": r.length_cells * gmap.resolution_m if r.cells is not None else None}
                if r.cells is not None:
                    v = validator.check(r.cells)
                    e.update({"valid": v.valid, "hazard_cells_crossed": v.hazard_cells_crossed,
                              "collisions_at_radius": v.collisions})
                anchor_entries.append(e)
    return {"benchmark": "planners", "scene": scene.name, "grid": scene.grid.to_dict(),
            "robot_radius_m": maps.robot_radius_m,
            "start_cell": list(maps.terrain.cell_of(maps.start, "start")),
            "goal_cell": list(maps.terrain.cell_of(maps.goal, "goal")),
            "validation": "against the true hazard (terrain.blocked) at the robot radius; "
                          "hazard_cells_crossed counts true hazard cells under the path's centre line",
            "planners": entries, "anchors": anchor_entries}

