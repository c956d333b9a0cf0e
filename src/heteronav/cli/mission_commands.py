"""``heteronav mission``: the whole pipeline on a built-in scene, with its report."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar, styled


@app.command()
@cli_errors
def mission(
    scene: str = typer.Option("lab", help="Built-in scene (see `heteronav scene list`)."),
    out: Path = typer.Option(Path("out/mission"), "--out", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    planner: str = typer.Option("visibility", help="Planner whose path the UGV drives."),
    seed: Optional[int] = typer.Option(None, help="Scene and noise seed (default: the scene's own)."),
    stitch: str = typer.Option("hybrid", help="Stitching method: pose, features or hybrid."),
    land: bool = typer.Option(True, help="Land the UAV on the UGV at the end."),
) -> None:
    """Survey, map, detect, plan with every planner, drive the UGV, land the UAV, write report.html."""
    from heteronav.mission.pipeline import MissionConfig, run_mission

    cfg = MissionConfig(scene=scene, seed=seed, planner=planner, stitch_method=stitch, land=land)
    with progress_bar() as hook:
        res = run_mission(cfg, out, progress=hook)
    failed = [s for s in res.metrics["stage_status"] if s["status"] != "ok"]
    for s in res.metrics["stage_status"]:
        colour = {"ok": "green", "failed": "red", "skipped": "yellow"}[s["status"]]
        console.print(styled(f"  {s['name']:9s} ", (f"{s['status']:>7s}", colour), f" {s['seconds']:7.2f} s  {s['message']}"))
    p = res.metrics.get("path")
    if p:
        console.print(f"path ({p['planner']}): {p['length_m']:.2f} m, valid against the truth: {p['valid']}")
    console.print(f"report: {res.report.resolve()}")
    if failed:
        raise typer.Exit(1)
