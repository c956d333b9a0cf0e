"""``heteronav mission``: the whole pipeline on a built-in scene or a survey folder, with its report."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar


def _pair(name: str, text: Optional[str]):
    """``"A,B"`` as two floats, or None; a one-line error naming the option otherwise."""
    from heteronav.errors import InputError

    if text is None:
        return None
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return [float(parts[0]), float(parts[1])]
    except ValueError:
        raise InputError(f"{name}: expected two numbers separated by a comma, got {text!r}") from None


@app.command()
@cli_errors
def mission(
    scene: Optional[str] = typer.Option(None, help="Built-in scene to simulate (see `heteronav scene list`); "
                                                   "default lab when --survey is not given."),
    survey: Optional[Path] = typer.Option(None, "--survey", help="Run on this survey folder instead of a simulation "
                                                                 "(heteronav layout, images + telemetry CSV, or "
                                                                 "geotagged JPEGs)."),
    out: Path = typer.Option(Path("out/mission"), "--out", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    config: Optional[Path] = typer.Option(None, "--config", help="Mission config (TOML or YAML, strict keys; "
                                                                 "see --print-config)."),
    print_config: bool = typer.Option(False, "--print-config", help="Print the default config as TOML and exit."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="camera.json overriding the survey's intrinsics."),
    start_m: Optional[str] = typer.Option(None, "--start-m", help="Start X,Y [m, local], if the marker is not seen."),
    start_latlon: Optional[str] = typer.Option(None, "--start-latlon", help="Start LAT,LON [deg]."),
    goal_m: Optional[str] = typer.Option(None, "--goal-m", help="Goal X,Y [m, local], if the goal circle is not seen."),
    goal_latlon: Optional[str] = typer.Option(None, "--goal-latlon", help="Goal LAT,LON [deg]."),
    planner: Optional[str] = typer.Option(None, help="Planner whose path the UGV drives (default visibility)."),
    seed: Optional[int] = typer.Option(None, help="Scene and noise seed (default: the scene's own)."),
    stitch: Optional[str] = typer.Option(None, help="Stitching method: pose, features or hybrid (default hybrid)."),
    land: Optional[bool] = typer.Option(None, help="Land the UAV on the UGV at the end (default yes)."),
    rerun: Optional[Path] = typer.Option(None, "--rerun", help="Also record the whole mission to this Rerun .rrd "
                                                               "file (the 'viz' extra)."),
    ugv: Optional[str] = typer.Option(None, "--ugv", help="Drive a real UGV: mavlink:CONN (e.g. "
                                                          "mavlink:udpout:127.0.0.1:14561, an ArduPilot rover)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Processes for the stitch and terrain steps "
                                          "(default: every core; the products do not depend on it)."),
    movers: Optional[int] = typer.Option(None, "--movers", help="Also drive among N movers and unseen boxes "
                                                                "(depth sensor, costmap, D* Lite, DWA; docs/dynamic.md)."),
) -> None:
    """Map, detect, plan with every planner, drive the UGV, land the UAV, write report.html.

    With --scene (or nothing) it simulates the scene's survey into OUT/survey first; with --survey it
    runs on your flight. With truth/ in the survey folder the report also scores against it.
    """
    from heteronav.errors import InputError
    from heteronav.mission.config import MissionConfig

    if print_config:
        typer.echo(MissionConfig().to_toml(), nl=False)
        return
    from heteronav.io.config_file import read_config_file
    from heteronav.mission.run import run_mission, run_mission_on_survey

    if survey is not None and (scene is not None or seed is not None):
        raise InputError("--survey: runs on a flown survey; --scene and --seed are for simulated ones")
    if not isinstance(rerun, (str, Path)):  # `demo` calls this function directly, leaving it at typer's OptionInfo
        rerun = None
    if rerun is not None:  # checked before the work
        from heteronav.viz.rerun_log import check_recording_path

        check_recording_path(rerun)
    file_data = read_config_file(config, "--config") if config is not None else None
    options: dict = {}
    if planner is not None:
        options.setdefault("planning", {})["planner"] = planner
    if stitch is not None:
        options.setdefault("stitch", {})["method"] = stitch
    if land is not None:
        options.setdefault("landing", {})["enabled"] = land
    if isinstance(workers, int):  # `demo` calls this function directly, leaving it at typer's OptionInfo
        if workers < 1:
            raise InputError(f"--workers: expected an integer >= 1, got {workers}")
        options["workers"] = workers
    if isinstance(movers, int):  # `demo` calls this function directly, leaving it at typer's OptionInfo
        if movers < 0:
            raise InputError(f"--movers: expected an integer >= 0, got {movers}")
        options.setdefault("drive", {})["movers"] = movers
    points = dict(start_m=_pair("--start-m", start_m), start_latlon=_pair("--start-latlon", start_latlon),
                  goal_m=_pair("--goal-m", goal_m), goal_latlon=_pair("--goal-latlon", goal_latlon))
    world = None
    if isinstance(ugv, str):  # `demo` calls this function directly, leaving --ugv at typer's OptionInfo
        from heteronav.links.mission_world import ugv_world

        world = ugv_world(ugv)
    with progress_bar() as hook:
        if survey is not None:
            res = run_mission_on_survey(survey, out, file_data=file_data, options=options, camera_file=camera,
                                        progress=hook, world=world, **points)
        else:
            if camera is not None:
                raise InputError("--camera: only with --survey (a simulated survey writes its own camera.json)")
            res = run_mission(scene or "lab", out, seed=seed, file_data=file_data, options=options, progress=hook,
                              world=world, **points)
    m = res.metrics
    failed = [s for s in m["stage_status"] if s["status"] == "failed"]
    for s in m["stage_status"]:
        console.print(f"  {s['name']:9s} {s['status']:>8s} {s['seconds']:7.2f} s  {s['message']}", markup=False,
                      highlight=False)
    p = m.get("path")
    if p:
        valid = f", valid against the truth: {p['valid']}" if "valid" in p else ""
        console.print(f"path ({p['planner']}): {p['length_m']:.2f} m{valid}", markup=False, highlight=False)
    if m.get("not_scored"):
        console.print(f"not scored: {m['not_scored']}", markup=False, highlight=False)
    console.print(f"report: {res.report.resolve()}", markup=False, highlight=False, soft_wrap=True)
    if rerun is not None:
        from heteronav.viz.rerun_log import record_mission

        rec = record_mission(res.outputs, survey if survey is not None else res.out_dir / "survey", rerun)
        console.print(f"rerun: {len(rec['entities'])} entities, {rec['bytes'] / 1e6:.1f} MB -> {rerun}", markup=False,
                      highlight=False, soft_wrap=True)
    if failed:
        raise typer.Exit(1)
