"""Stage functions behind the CLI: load inputs, compute, write outputs atomically, return a summary.

Library code under them never touches files; these are the only planning functions that do.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_dir, ensure_output_dir, ensure_writable_file, write_image, write_json, write_text
from heteronav.planning.api import plan
from heteronav.planning.gridmap import GridMap
from heteronav.planning.mapio import read_movingai_map, read_occupancy_image, read_terrain_map
from heteronav.planning.overlay import draw_path
from heteronav.planning.validate import validate
from heteronav.progress import ProgressHook

MAP_KINDS = ("terrain", "occupancy", "movingai")


@dataclass(frozen=True)
class PlanOutcome:
    """What :func:`run_plan` did: whether a path was found, its summary and the files written."""

    found: bool
    summary: dict
    files: tuple[FsPath, ...]


def load_map(path, kind: str, resolution_m: float = 1.0, threshold: float = 127.0) -> GridMap:
    """Load a map file of the given kind (``terrain`` .npz, ``occupancy`` image, ``movingai`` .map).

    Raises
    ------
    InputError
        Also for a file of the wrong kind that a user would try: a DEM (GeoTIFF, ESRI ASCII, .npy)
        given as a terrain map or an occupancy image, or a 16-bit elevation image as occupancy;
        the message points to ``--dem``.
    """
    _refuse_dem_as_map(FsPath(path), kind)
    if kind == "terrain":
        return read_terrain_map(path)
    if kind == "occupancy":
        return read_occupancy_image(path, resolution_m, threshold)
    if kind == "movingai":
        return read_movingai_map(path)
    raise InputError(f"kind: expected one of {', '.join(MAP_KINDS)}, got {kind!r}")


def _refuse_dem_as_map(p: FsPath, kind: str) -> None:
    suffix = p.suffix.lower()
    if kind == "terrain" and p.is_file() and suffix != ".npz":
        raise InputError(f"--map: {p.name} is not a terrain map .npz (TerrainMap.save_npz); "
                         "for an elevation model (GeoTIFF, .asc, .npy) use --dem FILE")
    if kind == "occupancy" and suffix in (".npy", ".tif", ".tiff", ".asc"):
        raise InputError(f"--map: {p.name} looks like an elevation model, not an occupancy image; use --dem FILE")
    if kind == "occupancy" and p.is_file() and _more_than_8_bits(p):
        raise InputError(f"--map: {p.name} is an image of more than 8 bits a channel (an elevation raster?), not an "
                         "8-bit occupancy image; save its heights as .npy and plan with --dem FILE --resolution M")


def _more_than_8_bits(p: FsPath) -> bool:
    """From the header only (no pixel decoded): PNG's IHDR bit depth, else Pillow's lazy mode."""
    with open(p, "rb") as fh:
        head = fh.read(26)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 25:
        return head[24] > 8
    try:
        from PIL import Image

        with Image.open(p) as im:
            return im.mode in ("I", "F") or im.mode.startswith("I;16")
    except Exception:  # noqa: BLE001 - an unreadable header is the image reader's error to report
        return False


def path_csv(path) -> str:
    """CSV text of a path: one row per waypoint, ``row,col,x_m,y_m``."""
    lines = ["row,col,x_m,y_m"]
    for (r, c), (x, y) in zip(path.cells, path.xy_m):
        lines.append(f"{r:.6f},{c:.6f},{x:.6f},{y:.6f}")
    return "\n".join(lines) + "\n"


def run_plan(map_path, kind: str, start, goal, planner: str, out_dir, *, robot_radius_m: float = 0.0,
             resolution_m: float = 1.0, threshold: float = 127.0, options: dict | None = None) -> PlanOutcome:
    """Plan on a map file and write ``path.json``, ``path.csv`` and ``overlay.png`` into ``out_dir``.

    Parameters
    ----------
    map_path : path
    kind : {"terrain", "occupancy", "movingai"}
    start, goal : (int, int) or WorldXY
    planner : str
    out_dir : path
        Created if needed; files appear only when everything succeeded.
    robot_radius_m : float
        Inflation radius [m].
    resolution_m, threshold : float
        For occupancy images: cell size [m] and the obstacle grey level.
    options : dict, optional
        Planner options.

    Returns
    -------
    PlanOutcome
        With ``found=False`` when the planner returned ``NoPath``: ``path.json`` then records the
        reason, and no CSV or overlay path is drawn.
    """
    gmap = load_map(map_path, kind, resolution_m, threshold)
    if robot_radius_m:
        gmap = gmap.inflate(robot_radius_m)
    res = plan(gmap, start, goal, planner=planner, **(options or {}))
    doc: dict[str, Any] = {"map": str(map_path), "map_kind": kind, "grid": gmap.grid.to_dict(), "robot_radius_m": gmap.robot_radius_m}
    doc.update(res.to_dict())
    if res:
        doc["validation"] = validate(res, gmap).to_dict()
    written = []
    with atomic_dir(out_dir, "--out") as tmp:
        write_json(tmp / "path.json", doc)
        written.append("path.json")
        if res:
            write_text(tmp / "path.csv", path_csv(res))
            written.append("path.csv")
        write_image(tmp / "overlay.png", draw_path(gmap, res.cells if res else None))
        written.append("overlay.png")
    out = FsPath(out_dir)
    summary: dict[str, object] = {k: doc[k] for k in ("found", "planner") if k in doc}
    if res:
        summary.update({"length_m": res.length_m, "time_s": res.time_s, "valid": doc["validation"]["valid"]})
    else:
        summary.update({"reason": res.reason.value, "detail": res.detail})
    summary["fallback"] = res.parameters.get("fallback")
    return PlanOutcome(bool(res), summary, tuple(out / w for w in written))


def _dem_endpoint(dem, point, name: str):
    """A cell (row, col), WorldXY in the DEM's map metres, or LatLon -> what :func:`plan` takes."""
    from heteronav.io.dem import LatLon, latlon_to_map
    from heteronav.planning.gridmap import WorldXY

    if isinstance(point, LatLon):
        return WorldXY(*latlon_to_map(dem, point.lat_deg, point.lon_deg, f"--{name}-latlon"))
    return point


def run_plan_dem(dem_path, start, goal, planner: str, out_dir, *, resolution_m: float | None = None,
                 crs: str | None = None, config=None, robot_radius_m: float = 0.0, use_cost: bool = True,
                 options: dict | None = None, **rules) -> PlanOutcome:
    """Plan on a DEM file: terrain layers by the hazard rules, then :func:`plan`, then the files.

    Writes ``path.json`` (as :func:`run_plan`, plus the DEM, its CRS and the rules), ``path.csv``,
    ``overlay.png`` and, for a path found, ``path_crs.geojson`` (the DEM's CRS) and
    ``path.geojson`` (WGS84, RFC 7946; only when the DEM has a CRS).

    Parameters
    ----------
    dem_path : path
        GeoTIFF, ESRI ASCII grid or ``.npy`` (:func:`heteronav.io.dem.read_dem`).
    start, goal : (int, int), WorldXY or LatLon
        A cell (row, col), a point in the DEM's map coordinates [m] or WGS84 lat/lon [deg].
    planner : str
    out_dir : path
    resolution_m : float, optional
        Cell size [m] of a ``.npy``.
    crs : str, optional
        CRS for a file without one.
    config : path, optional
        YAML/TOML hazard rules (:func:`heteronav.mapping.dem_stage.read_rules_config`).
    robot_radius_m : float
        Inflation radius [m].
    use_cost : bool
        Plan on the slope cost layer (default) or on uniform cost.
    options : dict, optional
        Planner options.
    **rules
        HazardRules fields from the command line (None = not given).
    """
    from heteronav.io.dem import path_geojson_crs, read_dem
    from heteronav.mapping.dem_stage import rules_for, terrain_from_dem

    if planner == "image":
        raise InputError("--planner: the image planner needs a top view and its disparity, which a DEM has not")
    import time

    ensure_output_dir(out_dir, "--out")  # before the DEM is read
    clock = [time.perf_counter()]
    timings: dict[str, float] = {}

    def lap(name):
        now = time.perf_counter()
        timings[name] = now - clock[0]
        clock[0] = now

    dem = read_dem(dem_path, resolution_m, crs)
    lap("read_s")
    hz = rules_for(dem, config, **rules)
    tm = terrain_from_dem(dem, hz)
    gmap = GridMap.from_terrain(tm, use_cost=use_cost)
    if robot_radius_m:
        gmap = gmap.inflate(robot_radius_m)
    lap("layers_s")
    s, g = _dem_endpoint(dem, start, "start"), _dem_endpoint(dem, goal, "goal")
    res = plan(gmap, s, g, planner=planner, **(options or {}))
    lap("plan_s")
    doc: dict[str, Any] = {"map": str(dem_path), "map_kind": "dem", "dem": dem.to_dict(), "grid": gmap.grid.to_dict(),
           "rules": {k: getattr(hz, k) for k in hz.__dataclass_fields__}, "robot_radius_m": gmap.robot_radius_m,
           "frame": "waypoints_xy_m are the DEM's map coordinates (easting, northing) [m] in its CRS"}
    doc.update(res.to_dict())
    if res:
        doc["validation"] = validate(res, gmap).to_dict()
    lap("validate_s")
    doc["stage_timings_s"] = timings  # write_s is measured after the files are written (summary only)
    written = []
    with atomic_dir(out_dir, "--out") as tmp:
        write_json(tmp / "path.json", doc)
        written.append("path.json")
        if res:
            write_text(tmp / "path.csv", path_csv(res))
            props = {"planner": res.planner, "length_m": res.length_m}
            write_json(tmp / "path_crs.geojson", path_geojson_crs(res.xy_m, dem.crs, props))
            written.append("path.csv")
            written.append("path_crs.geojson")
            if dem.crs is not None:
                write_json(tmp / "path.geojson", path_geojson_crs(res.xy_m, dem.crs, props, to_wgs84=True))
                written.append("path.geojson")
        write_image(tmp / "overlay.png", draw_path(gmap, res.cells if res else None))
        written.append("overlay.png")
    lap("write_s")
    out = FsPath(out_dir)
    summary = {"found": bool(res), "planner": res.planner, "fallback": res.parameters.get("fallback"),
               "stage_timings_s": dict(timings),
               "grid_shape": list(gmap.grid.shape), "resolution_m": gmap.grid.resolution_m,
               "hazard_fraction": float(tm.hazard.mean()), "unknown_fraction": float(tm.unknown.mean())}
    if res:
        summary.update({"length_m": res.length_m, "time_s": res.time_s, "valid": doc["validation"]["valid"]})
    else:
        summary.update({"reason": res.reason.value, "detail": res.detail})
    return PlanOutcome(bool(res), summary, tuple(out / w for w in written))


def movingai_markdown(doc: dict) -> str:
    """A readable table of a MovingAI benchmark document."""
    any_angle = doc["maps"] and "mean_length_ratio" in doc["maps"][0]
    head = "| map | queries | mismatches | max abs error | mean time (ms) | max time (ms) | invalid |"
    sep = "|---|---|---|---|---|---|---|"
    if any_angle:
        head += " mean ratio | max ratio |"
        sep += "---|---|"
    rows = [f"# MovingAI benchmark: {doc['planner']}", "",
            f"Rules: {doc['rules']}; tolerance {doc['tolerance_rel']:g} x max(1, optimal length); "
            f"limit: {doc['limit'] or 'all scenarios'}.", "", head, sep]
    for e in doc["maps"]:
        line = (f"| {e['map']} | {e['queries']} | {e['mismatches']} | {e['max_abs_error']:.2e} | "
                f"{1000 * e['mean_time_s']:.2f} | {1000 * e['max_time_s']:.2f} | {e['invalid_paths']} |")
        if any_angle:
            line += f" {e['mean_length_ratio']:.4f} | {e['max_length_ratio']:.4f} |"
        rows.append(line)
    rows += ["", f"Total: {doc['total_queries']} queries, {doc['total_mismatches']} mismatches, "
                 f"{doc['total_invalid_paths']} invalid paths."]
    return "\n".join(rows) + "\n"


def run_bench_movingai(paths, planner: str, limit: int | None, json_out, md_out=None,
                       progress: ProgressHook | None = None) -> dict:
    """Run the MovingAI benchmark and write its JSON (and optionally Markdown) atomically."""
    from heteronav.planning.bench import bench_movingai

    _check_outputs(json_out, md_out)
    doc = bench_movingai(paths, planner, limit, progress)
    return _write_results(doc, json_out, md_out, movingai_markdown)


def _check_outputs(json_out, md_out) -> None:
    """Both result files can be written: checked before a run that may take an hour."""
    ensure_writable_file(json_out, "--json")
    if md_out is not None:
        ensure_writable_file(md_out, "--md")


def _write_results(doc: dict, json_out, md_out, markdown) -> dict:
    """The JSON and, if asked, its Markdown table (rendered first, so a failure writes neither)."""
    text = markdown(doc) if md_out is not None else None
    write_json(json_out, doc)
    if text is not None:
        write_text(md_out, text)
    return doc


def planners_markdown(doc: dict) -> str:
    """A readable table of a scene benchmark document."""
    def fmt(v, spec):
        return "-" if v is None else format(v, spec)

    rows = [f"# Planners on scene `{doc['scene']}`", "",
            f"Grid {doc['grid']['shape'][0]}x{doc['grid']['shape'][1]} at {doc['grid']['resolution_m']:g} m/cell; "
            f"robot radius {doc['robot_radius_m']:.3f} m. Validity is checked against the true hazards; "
            "`occupancy` = what a 2-D top view shows (boxes, walls), `terrain` = the depth-aware map.", "",
            "| planner | input | time (s) | length (m) | valid | hazard cells crossed | collisions at radius |",
            "|---|---|---|---|---|---|---|"]
    for e in doc["planners"]:
        rows.append(f"| {e['planner']} | {e['input']} | {fmt(e['time_s'], '.3f')} | {fmt(e['length_m'], '.3f')} | "
                    f"{e['valid']} | {fmt(e.get('hazard_cells_crossed'), 'd')} | "
                    f"{fmt(e.get('collisions_at_radius'), 'd')} |")
    if doc.get("anchors"):
        rows += ["", "Anchors (their own rules):", "",
                 "| anchor | input | rules | time (s) | length (m) | valid | hazard cells crossed |",
                 "|---|---|---|---|---|---|---|"]
        for e in doc["anchors"]:
            rows.append(f"| {e['planner']} | {e['input']} | {e['rules']} | {e['time_s']:.3f} | "
                        f"{fmt(e.get('length_m'), '.3f')} | {e.get('valid', '-')} | "
                        f"{fmt(e.get('hazard_cells_crossed'), 'd')} |")
    return "\n".join(rows) + "\n"


def run_bench_planners(scene_name: str, json_out, md_out=None, seed: int | None = None, anchors: bool = True,
                       progress: ProgressHook | None = None) -> dict:
    """Run every planner on a built-in scene and write the JSON (and optionally Markdown) atomically."""
    from heteronav.planning.bench import bench_planners
    from heteronav.sim import load_scene

    _check_outputs(json_out, md_out)
    scene = load_scene(scene_name, seed=seed)
    doc = bench_planners(scene, anchors=anchors, progress=progress)
    return _write_results(doc, json_out, md_out, planners_markdown)


def parse_pair(text: str, name: str, integer: bool) -> tuple:
    """Parse ``"A,B"`` into two numbers (ints when ``integer``)."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        vals = tuple(int(p) for p in parts) if integer else tuple(float(p) for p in parts)
    except ValueError:
        kind = "integers R,C" if integer else "numbers X,Y"
        raise InputError(f"{name}: expected two {kind}, got {text!r}") from None
    if not integer and not all(np.isfinite(vals)):
        raise InputError(f"{name}: expected finite numbers, got {text!r}")
    return vals
