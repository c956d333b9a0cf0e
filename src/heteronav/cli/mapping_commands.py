"""Mapping commands: ``stitch``, ``terrain``, ``calibrate dlt`` and ``sfm``."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar
from heteronav.errors import InputError


WORKERS_HELP = "Worker processes for the per-frame / per-pair work (default: every core; 1 = this process)."
SCHEDULER_HELP = "tcp://HOST:PORT of a running Dask scheduler to run the tasks on (needs the 'dask' extra)."
DASK_HELP = "Run the tasks on a local Dask cluster of --workers processes (needs the 'dask' extra)."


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
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    method: StitchMethod = typer.Option(StitchMethod.hybrid, "--method", help="pose, features or hybrid."),
    evaluate: bool = typer.Option(False, "--eval", help="Write eval.json against the survey's truth/."),
    blend: Blend = typer.Option(Blend.feather, "--blend", help="feather, multiband or none."),
    exposure: bool = typer.Option(False, "--exposure", help="Gain compensation before blending."),
    resolution: Optional[float] = typer.Option(None, "--resolution", help="Mosaic resolution [m/px]."),
    camera: Optional[Path] = typer.Option(None, "--camera",
                                          help="camera.json (width, height, K, dist) for JPEGs without usable lens EXIF."),
    workers: Optional[int] = typer.Option(None, "--workers", help=WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
    dask: bool = typer.Option(False, "--dask", help=DASK_HELP),
) -> None:
    """Stitch a survey into a ground mosaic (mosaic.png, mosaic.json; eval.json with --eval)."""
    from heteronav.checks import positive
    from heteronav.mapping.stitch_stage import run_stitch
    from heteronav.parallel import make_executor

    if resolution is not None:
        positive("--resolution", resolution)
    with progress_bar() as hook, make_executor(workers, scheduler, "dask" if dask else "auto") as ex:
        res = run_stitch(survey_dir, out, method.value, evaluate=evaluate, blend=blend.value, exposure=exposure,
                         resolution_m=resolution, camera=camera, progress=hook, executor=ex)
    console.print(f"{res.summary} in {res.seconds:.1f} s -> {res.out_dir}/mosaic.png")
    for name, flags in (res.flags or {}).items():
        console.print(f"  {name}: " + "; ".join(flags))
    if res.evaluation:
        e = res.evaluation
        rms = "n/a" if e["rms_m"] is None else f"{100 * e['rms_m']:.2f} cm"
        console.print(f"registration RMS {rms}, success {100 * e['success_rate']:.0f} % -> {res.out_dir}/eval.json")


class DisparitySource(str, Enum):
    stereo = "stereo"
    truth = "truth"


class PoseSource(str, Enum):
    telemetry = "telemetry"
    truth = "truth"


@app.command("terrain")
@cli_errors
def terrain_cmd(
    survey_dir: Optional[Path] = typer.Argument(None, help="Simulated survey folder with stereo/ pairs (or --dem FILE)."),
    out: Path = typer.Option(..., "--out", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    evaluate: bool = typer.Option(False, "--eval", help="Write eval.json against the survey's truth/."),
    disparity: DisparitySource = typer.Option(DisparitySource.stereo, "--disparity",
                                              help="stereo (the stereo module, survey preset) or truth (the simulator's exact disparity)."),
    poses: PoseSource = typer.Option(PoseSource.telemetry, "--poses", help="telemetry or truth camera poses."),
    resolution: Optional[float] = typer.Option(None, "--resolution", help="Map resolution [m/cell]."),
    geotiff: bool = typer.Option(False, "--geotiff", help="Also write terrain.tif (needs the 'geo' extra)."),
    workers: Optional[int] = typer.Option(None, "--workers", help=WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
    dask: bool = typer.Option(False, "--dask", help=DASK_HELP),
    level_ground: Optional[bool] = typer.Option(None, "--level-ground/--no-level-ground",
                                                help="Single camera: the ground is level on the whole; level the adjusted block on it (default: team.json's ground_level)."),
    gcp: Optional[Path] = typer.Option(None, "--gcp", help="Single camera: ground control points, an OpenDroneMap gcp_list.txt (default: the survey's gcp_list.txt if any)."),
    # --- DEM input (issue 17) ---
    dem: Optional[Path] = typer.Option(None, "--dem", help="Build the map from a DEM (GeoTIFF, .asc, or .npy with --resolution) instead of a survey."),
    crs: Optional[str] = typer.Option(None, "--crs", help="CRS of a DEM file that has none."),
    config: Optional[Path] = typer.Option(None, "--config", help="YAML/TOML file of hazard rules for --dem."),
    max_slope_deg: Optional[float] = typer.Option(None, "--max-slope-deg", help="DEM hazard: steepest slope [deg]."),
    max_step_m: Optional[float] = typer.Option(None, "--max-step-m", help="DEM hazard: highest step [m]."),
    step_window_m: Optional[float] = typer.Option(None, "--step-window-m", help="DEM hazard: step window [m]."),
    slope_window_m: Optional[float] = typer.Option(None, "--slope-window-m", help="DEM hazard: slope smoothing sigma [m]."),
) -> None:
    """Build the terrain map (terrain.npz, hazard.png; eval.json with --eval) from a survey's stereo pairs or a DEM."""
    from heteronav.checks import positive
    from heteronav.mapping.terrain_stage import run_terrain
    from heteronav.parallel import make_executor

    if dem is not None:
        _terrain_dem(dem, survey_dir, out, resolution, crs, config, geotiff,
                     dict(max_slope_deg=max_slope_deg, max_step_m=max_step_m, step_window_m=step_window_m,
                          slope_window_m=slope_window_m))
        return
    if survey_dir is None:
        raise InputError("survey_dir: give a survey folder (or --dem FILE)")

    if resolution is not None:
        positive("--resolution", resolution)
    with progress_bar() as hook, make_executor(workers, scheduler, "dask" if dask else "auto") as ex:
        res = run_terrain(survey_dir, out, evaluate=evaluate, disparity=disparity.value, poses=poses.value,
                          resolution_m=resolution, geotiff=geotiff, executor=ex, progress=hook, level_ground=level_ground,
                          gcp=gcp)
    g = res.terrain.grid
    console.print(f"terrain from {res.pairs} pairs: {g.cols}x{g.rows} cells at {100 * g.resolution_m:.2f} cm, "
                  f"{100 * res.terrain.hazard.mean():.1f} % hazard, {100 * res.terrain.unknown.mean():.1f} % unknown "
                  f"-> {res.out_dir}/terrain.npz")
    if res.evaluation:
        e = res.evaluation
        console.print(f"elevation RMSE flat {100 * e['rmse_flat_m']:.2f} cm; hazard recall {e['hazard_recall']:.2f}, "
                      f"precision {e['hazard_precision']:.2f} -> {res.out_dir}/eval.json")


def _terrain_dem(dem, survey_dir, out, resolution, crs, config, geotiff, rules) -> None:
    """``terrain --dem``: the DEM's terrain layers by the hazard rules (run_terrain_dem), printed."""
    from heteronav.mapping.dem_stage import run_terrain_dem

    if survey_dir is not None:
        raise InputError("--dem: give either a survey folder or --dem, not both")
    res = run_terrain_dem(dem, out, resolution_m=resolution, crs=crs, config=config, geotiff=geotiff, **rules)
    g = res.terrain.grid
    console.print(f"terrain from DEM {dem}: {g.cols}x{g.rows} cells at {g.resolution_m:g} m, "
                  f"{100 * res.terrain.hazard.mean():.1f} % hazard, {100 * res.terrain.unknown.mean():.1f} % unknown "
                  f"-> {', '.join(str(res.out_dir / f) for f in res.files)}")


calibrate_app = typer.Typer(help="Camera calibration.", no_args_is_help=True)
app.add_typer(calibrate_app, name="calibrate")


@calibrate_app.command("dlt")
@cli_errors
def calibrate_dlt_cmd(
    points: Path = typer.Argument(..., help="CSV with header X,Y,Z,u,v: world points and their pixels."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the result as JSON to this file."),
) -> None:
    """DLT calibration (thesis 3.1.3): K, R, t and the reprojection error from >= 6 known points."""
    import numpy as np

    from heteronav.io.atomic import ensure_writable_file, write_json
    from heteronav.perception.calibration import calibrate_dlt, read_points_csv

    if out is not None:
        ensure_writable_file(out, "--out")  # before the work and its printout
    X, uv = read_points_csv(points)
    res = calibrate_dlt(X, uv)
    with np.printoptions(precision=4, suppress=True):
        console.print(f"K =\n{res.K}")
        console.print(f"R (camera_from_world) =\n{res.R}")
        console.print(f"t = {res.t}; camera centre (world) = {res.camera_centre}")
    console.print(f"reprojection error: RMS {res.rms_px:.3f} px, max {res.max_px:.3f} px over {res.n_points} points")
    if out is not None:
        write_json(out, res.to_dict())
        console.print(f"wrote {out}")


@app.command("sfm")
@cli_errors
def sfm_cmd(
    image_dir: Path = typer.Argument(..., help="Folder of images (all of them, in name order; two-view for two)."),
    out: Path = typer.Option(..., "--out", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    calib: Optional[Path] = typer.Option(None, "--calib", help="camera.json (K) or a Middlebury *_par.txt file."),
    pair: Optional[str] = typer.Option(None, "--pair", help="Two image names: two-view SfM of just these."),
    fix_intrinsics: bool = typer.Option(False, "--fix-intrinsics",
                                        help="Hold K as given (default: COLMAP refines the focal length, as pycolmap does)."),
) -> None:
    """SfM: cameras.json, points.ply and summary.json (errors against *_par.txt when given).

    More than two images run COLMAP's incremental mapper through pycolmap from the calibration's
    intrinsics, refining the focal length as pycolmap does by default (--fix-intrinsics holds it;
    the sfm extra); two (or --pair) run the thesis's two-view SfM.
    """
    from heteronav.perception.sfm_stage import run_sfm

    with progress_bar() as hook:
        res = run_sfm(image_dir, out, calib=calib, pair=pair, refine_intrinsics=not fix_intrinsics, progress=hook)
    if res["method"] == "two-view":
        console.print(f"{res['images'][0]} + {res['images'][1]}: {res['points']} points, reprojection "
                      f"{res['reproj_after_px']:.3f} px after BA -> {out}/points.ply")
        if "rot_err_deg" in res:
            console.print(f"against the calibration: rotation error {res['rot_err_deg']:.2f} deg, "
                          f"translation direction error {res['dir_err_deg']:.2f} deg")
        return
    console.print(f"registered {res['registered']}/{res['views']} views ({res['engine']}), {res['points']} points, "
                  f"reprojection {res['reproj_px']:.3f} px -> {out}/points.ply")
    for name, st in res["status"].items():
        if not st["registered"]:
            console.print(f"  {name}: not registered ({st['reason']})")
    if "against_calibration" in res:
        e = res["against_calibration"]
        console.print(f"against the calibration: camera centres {1000 * e['centre_err_mean']:.1f} mm mean, "
                      f"{1000 * e['centre_err_max']:.1f} mm max; rotations {e['rot_err_deg_mean']:.2f} deg mean, "
                      f"{e['rot_err_deg_max']:.2f} deg max")
