"""Planning commands: ``plan`` and the ``bench movingai`` / ``bench planners`` benchmarks."""

from __future__ import annotations

from pathlib import Path

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar
from heteronav.errors import InputError

bench_app = typer.Typer(help="Benchmarks that write JSON (and Markdown) results.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


def _option_value(text: str):
    low = text.lower()
    if low in ("true", "yes", "on", "false", "no", "off"):
        return low in ("true", "yes", "on")
    if low == "none":
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _options(pairs: list[str]) -> dict:
    out = {}
    for item in pairs:
        if "=" not in item:
            raise InputError(f"--option: expected KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = _option_value(v.strip())
    return out


@app.command("plan")
@cli_errors
def plan_command(
    map_file: Path = typer.Option(None, "--map", help="Map file: terrain .npz, occupancy image or MovingAI .map."),
    terrain: bool = typer.Option(False, "--terrain", help="The map is a terrain map (.npz from TerrainMap.save_npz)."),
    occupancy: bool = typer.Option(False, "--occupancy", help="The map is an occupancy image (dark = obstacle)."),
    movingai: bool = typer.Option(False, "--movingai", help="The map is a MovingAI .map file."),
    start: str = typer.Option(None, "--start", help="Start cell R,C (row, column)."),
    goal: str = typer.Option(None, "--goal", help="Goal cell R,C."),
    start_m: str = typer.Option(None, "--start-m", help="Start in world metres X,Y (instead of --start)."),
    goal_m: str = typer.Option(None, "--goal-m", help="Goal in world metres X,Y (instead of --goal)."),
    planner: str = typer.Option("astar", "--planner", help="dijkstra, astar, thetastar, visibility, prm, rrtstar, dp."),
    out: Path = typer.Option(..., "--out", help="Output directory (path.json, path.csv, overlay.png)."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    robot_radius_m: float = typer.Option(0.0, "--robot-radius", help="Robot radius [m] to inflate obstacles by."),
    resolution_m: float = typer.Option(None, "--resolution", help="Cell size [m] of an occupancy image (default 1) or a .npy DEM."),
    threshold: float = typer.Option(127.0, "--threshold", help="Grey level at or below which a pixel is an obstacle."),
    option: list[str] = typer.Option([], "--option", help="Planner option KEY=VALUE (repeatable), e.g. rng=3."),
    # --- DEM maps (issue 17) ---
    dem: Path = typer.Option(None, "--dem", help="DEM: GeoTIFF, ESRI ASCII grid (.asc) or .npy (with --resolution); instead of --map."),
    start_latlon: str = typer.Option(None, "--start-latlon", help="Start as WGS84 LAT,LON [deg] (DEM with a CRS)."),
    goal_latlon: str = typer.Option(None, "--goal-latlon", help="Goal as WGS84 LAT,LON [deg]."),
    crs: str = typer.Option(None, "--crs", help="CRS of a DEM file that has none, e.g. EPSG:32617."),
    config: Path = typer.Option(None, "--config", help="YAML/TOML file of hazard rules (max_slope_deg, ...)."),
    max_slope_deg: float = typer.Option(None, "--max-slope-deg", help="DEM hazard: steepest slope [deg] (default 20)."),
    max_step_m: float = typer.Option(None, "--max-step-m", help="DEM hazard: highest step [m] (default: a 35 deg rise over the step window)."),
    step_window_m: float = typer.Option(None, "--step-window-m", help="DEM hazard: step window [m] (default 2 cells)."),
    slope_window_m: float = typer.Option(None, "--slope-window-m", help="DEM hazard: slope smoothing sigma [m] (default 1 cell)."),
) -> None:
    """Plan a path on a map or a DEM and write path.json, path.csv and overlay.png (DEM: also GeoJSON)."""
    from heteronav.planning.gridmap import WorldXY
    from heteronav.planning.stages import parse_pair, run_plan

    if dem is not None:
        if terrain or occupancy or movingai:
            raise InputError("--dem: a DEM is its own map kind; drop --terrain/--occupancy/--movingai")
        _plan_dem(dem, map_file, start, goal, start_m, goal_m, start_latlon, goal_latlon, planner, out,
                  robot_radius_m, resolution_m, crs, config, option,
                  dict(max_slope_deg=max_slope_deg, max_step_m=max_step_m, step_window_m=step_window_m,
                       slope_window_m=slope_window_m))
        return
    if map_file is None:
        raise InputError("--map: give a map file (or --dem FILE)")
    if start_latlon is not None or goal_latlon is not None:
        raise InputError("--start-latlon/--goal-latlon: only with --dem (a map with a CRS)")
    resolution_m = 1.0 if resolution_m is None else resolution_m

    kinds = [k for k, flag in (("terrain", terrain), ("occupancy", occupancy), ("movingai", movingai)) if flag]
    if len(kinds) != 1:
        raise InputError("--terrain/--occupancy/--movingai: give exactly one map kind")
    if planner == "image":
        raise InputError("--planner: the image planner needs a top view; run it through `bench planners --scene`")

    def endpoint(cell, metres, label):
        if (cell is None) == (metres is None):
            raise InputError(f"--{label}: give exactly one of --{label} R,C or --{label}-m X,Y")
        if cell is not None:
            return parse_pair(cell, f"--{label}", integer=True)
        return WorldXY(*parse_pair(metres, f"--{label}-m", integer=False))

    s = endpoint(start, start_m, "start")
    g = endpoint(goal, goal_m, "goal")
    res = run_plan(map_file, kinds[0], s, g, planner, out, robot_radius_m=robot_radius_m,
                   resolution_m=resolution_m, threshold=threshold, options=_options(option))
    _print_plan(res)


def _print_plan(res) -> None:
    """One line for the outcome, preceded by a note when the planner fell back to another."""
    if res.summary.get("fallback"):
        console.print(f"note: {res.summary['planner']} fell back to {res.summary['fallback']}")
    if res.found:
        sm = res.summary
        console.print(f"plan: {sm['planner']} found a path of {sm['length_m']:.3f} m in {sm['time_s']:.3f} s "
                      f"(valid: {sm['valid']}); wrote {', '.join(str(f) for f in res.files)}")
    else:
        console.print(f"plan: no path ({res.summary['reason']}: {res.summary['detail']}); "
                      f"wrote {', '.join(str(f) for f in res.files)}")
        raise typer.Exit(1)


def _plan_dem(dem, map_file, start, goal, start_m, goal_m, start_latlon, goal_latlon, planner, out,
              robot_radius_m, resolution_m, crs, config, option, rules) -> None:
    """``plan --dem``: parse the endpoints (cell, map metres or lat/lon), call run_plan_dem, print."""
    from heteronav.io.dem import LatLon
    from heteronav.planning.gridmap import WorldXY
    from heteronav.planning.stages import parse_pair, run_plan_dem

    if map_file is not None:
        raise InputError("--dem: give either --map or --dem, not both")

    def endpoint(cell, metres, latlon, label):
        given = [v is not None for v in (cell, metres, latlon)]
        if sum(given) != 1:
            raise InputError(f"--{label}: give exactly one of --{label} R,C, --{label}-m X,Y or --{label}-latlon LAT,LON")
        if cell is not None:
            return parse_pair(cell, f"--{label}", integer=True)
        if metres is not None:
            return WorldXY(*parse_pair(metres, f"--{label}-m", integer=False))
        return LatLon(*parse_pair(latlon, f"--{label}-latlon", integer=False))

    s = endpoint(start, start_m, start_latlon, "start")
    g = endpoint(goal, goal_m, goal_latlon, "goal")
    with progress_bar() as hook:
        if hook:
            hook(0, 1, f"plan {planner} on DEM")
        res = run_plan_dem(dem, s, g, planner, out, resolution_m=resolution_m, crs=crs, config=config,
                           robot_radius_m=robot_radius_m, options=_options(option), **rules)
        if hook:
            hook(1, 1, f"plan {planner} on DEM")
    sm = res.summary
    console.print(f"dem: {sm['grid_shape'][0]}x{sm['grid_shape'][1]} cells at {sm['resolution_m']:g} m, "
                  f"{100 * sm['hazard_fraction']:.1f} % hazard, {100 * sm['unknown_fraction']:.1f} % unknown")
    _print_plan(res)


@bench_app.command("movingai")
@cli_errors
def bench_movingai_command(
    maps: list[Path] = typer.Argument(..., help="MovingAI .map files or folders (each .map needs its .map.scen)."),
    planner: str = typer.Option("astar", "--planner", help="astar, dijkstra, thetastar or visibility."),
    limit: int = typer.Option(None, "--limit", help="Solve only the N longest scenarios of each map."),
    json_out: Path = typer.Option(..., "--json", help="Output JSON file."),
    md_out: Path = typer.Option(None, "--md", help="Also write a Markdown table here."),
) -> None:
    """Solve MovingAI scenarios and compare with their optimal lengths."""
    from heteronav.planning.stages import run_bench_movingai

    if limit is not None and limit < 1:
        raise InputError(f"--limit: expected an integer >= 1, got {limit}")
    with progress_bar() as hook:
        doc = run_bench_movingai(maps, planner, limit, json_out, md_out, hook)
    console.print(f"bench movingai: {doc['total_queries']} queries on {len(doc['maps'])} maps, "
                  f"{doc['total_mismatches']} mismatches, {doc['total_invalid_paths']} invalid paths; wrote {json_out}")


@bench_app.command("planners")
@cli_errors
def bench_planners_command(
    scene: str = typer.Option("lab", "--scene", help="Built-in scene name (see `heteronav scene list`)."),
    seed: int = typer.Option(None, "--seed", help="Scene seed (default: the scene's own)."),
    json_out: Path = typer.Option(..., "--json", help="Output JSON file."),
    md_out: Path = typer.Option(None, "--md", help="Also write a Markdown table here."),
    anchors: bool = typer.Option(True, "--anchors/--no-anchors", help="Also time pyastar2d, skimage MCP, OMPL."),
) -> None:
    """Run every planner on a built-in scene; validate each path against the true hazards."""
    from heteronav.planning.stages import run_bench_planners

    with progress_bar() as hook:
        doc = run_bench_planners(scene, json_out, md_out, seed, anchors, hook)
    ok = sum(1 for e in doc["planners"] if e["valid"])
    console.print(f"bench planners: {len(doc['planners'])} planners on '{doc['scene']}', {ok} valid; wrote {json_out}")
