"""Mapping commands: ``stitch``, ``terrain``, ``calibrate dlt`` and ``sfm``."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar


class StitchMethod(str, Enum):
    pose = "pose"
    features = "features"
    hybrid = "hybrid"


class Blend(str, Enum):
    feather = "feather"
    multiband = "multiband"
    none = "none"


@app.command("stitch")
@cli_errors
def stitch_cmd(
    survey_dir: Path = typer.Argument(..., help="Simulated survey folder, or a folder of JPEGs with EXIF/XMP."),
    out: Path = typer.Option(..., "--out", help="Output directory."),
    method: StitchMethod = typer.Option(StitchMethod.hybrid, "--method", help="pose, features or hybrid."),
    evaluate: bool = typer.Option(False, "--eval", help="Write eval.json against the survey's truth/."),
    blend: Blend = typer.Option(Blend.feather, "--blend", help="feather, multiband or none."),
    exposure: bool = typer.Option(False, "--exposure", help="Gain compensation before blending."),
    resolution: Optional[float] = typer.Option(None, "--resolution", help="Mosaic resolution [m/px]."),
) -> None:
    """Stitch a survey into a ground mosaic (mosaic.png, mosaic.json; eval.json with --eval)."""
    from heteronav.checks import positive
    from heteronav.mapping.stitch_stage import run_stitch

    if resolution is not None:
        positive("--resolution", resolution)
    with progress_bar() as hook:
        res = run_stitch(survey_dir, out, method.value, evaluate=evaluate, blend=blend.value, exposure=exposure,
                         resolution_m=resolution, progress=hook)
    console.print(f"{method.value}: placed {res.placed}/{res.frames} frames in {res.seconds:.1f} s -> {res.out_dir}/mosaic.png")
    if res.evaluation:
        e = res.evaluation
        rms = "n/a" if e["rms_m"] is None else f"{100 * e['rms_m']:.2f} cm"
        console.print(f"registration RMS {rms}, success {100 * e['success_rate']:.0f} % -> {res.out_dir}/eval.json")


class DisparitySource(str, Enum):
    sgbm = "sgbm"
    truth = "truth"


class PoseSource(str, Enum):
    telemetry = "telemetry"
    truth = "truth"


@app.command("terrain")
@cli_errors
def terrain_cmd(
    survey_dir: Path = typer.Argument(..., help="Simulated survey folder with stereo/ pairs."),
    out: Path = typer.Option(..., "--out", help="Output directory."),
    evaluate: bool = typer.Option(False, "--eval", help="Write eval.json against the survey's truth/."),
    disparity: DisparitySource = typer.Option(DisparitySource.sgbm, "--disparity",
                                              help="sgbm (OpenCV) or truth (the simulator's exact disparity)."),
    poses: PoseSource = typer.Option(PoseSource.telemetry, "--poses", help="telemetry or truth camera poses."),
    resolution: Optional[float] = typer.Option(None, "--resolution", help="Map resolution [m/cell]."),
) -> None:
    """Build the terrain map (terrain.npz, hazard.png; eval.json with --eval) from a survey's stereo pairs."""
    from heteronav.checks import positive
    from heteronav.mapping.terrain_stage import run_terrain

    if resolution is not None:
        positive("--resolution", resolution)
    res = run_terrain(survey_dir, out, evaluate=evaluate, disparity=disparity.value, poses=poses.value,
                      resolution_m=resolution)
    g = res.terrain.grid
    console.print(f"terrain from {res.pairs} pairs: {g.cols}x{g.rows} cells at {100 * g.resolution_m:.2f} cm, "
                  f"{100 * res.terrain.hazard.mean():.1f} % hazard, {100 * res.terrain.unknown.mean():.1f} % unknown "
                  f"-> {res.out_dir}/terrain.npz")
    if res.evaluation:
        e = res.evaluation
        console.print(f"elevation RMSE flat {100 * e['rmse_flat_m']:.2f} cm; hazard recall {e['hazard_recall']:.2f}, "
                      f"precision {e['hazard_precision']:.2f} -> {res.out_dir}/eval.json")
