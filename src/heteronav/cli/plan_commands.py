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
    map_file: Path = typer.Option(..., "--map", help="Map file: terrain .npz, occupancy image or MovingAI .map."),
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
    resolution_m: float = typer.Option(1.0, "--resolution", help="Cell size [m] of an occupancy image."),
    threshold: float = typer.Option(127.0, "--threshold", help="Grey level at or below which a pixel is an obstacle."),
    option: list[str] = typer.Option([], "--option", help="Planner option KEY=VALUE (repeatable), e.g. rng=3."),
) -> None:
    """Plan a path on a map and write path.json, path.csv and overlay.png."""
    from heteronav.planning.gridmap import WorldXY
    from heteronav.planning.stages import parse_pair, run_plan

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
    if res.found:
        sm = res.summary
        console.print(f"plan: {sm['planner']} found a path of {sm['length_m']:.3f} m in {sm['time_s']:.3f} s "
                      f"(valid: {sm['valid']}); wrote {', '.join(str(f) for f in res.files)}")
    else:
        console.print(f"plan: no path ({res.summary['reason']}: {res.summary['detail']}); "
                      f"wrote {', '.join(str(f) for f in res.files)}")
        raise typer.Exit(1)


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
