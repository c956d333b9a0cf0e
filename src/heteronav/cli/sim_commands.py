"""Simulator commands: ``scene list``, ``scene show``, ``survey``, ``render`` and ``demo``."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar
from heteronav.errors import InputError

scene_app = typer.Typer(help="Built-in scenes.", no_args_is_help=True)
app.add_typer(scene_app, name="scene")


class Texture(str, Enum):
    grass = "grass"
    uniform = "uniform"


class StereoMode(str, Enum):
    rig = "rig"
    shots = "shots"
    none = "none"


class CameraChoice(str, Enum):
    scene = "scene"
    tello = "tello"
    dji = "dji"


def _load(scene: str, seed: Optional[int], config: Optional[Path], **overrides):
    from heteronav.sim import load_config, load_scene

    if config is not None:
        cfg = load_config(config)
        return load_scene(cfg, seed, **overrides)
    return load_scene(scene, seed, **overrides)


def _floats(name: str, text: str, n: int) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"{name}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n:
        raise InputError(f"{name}: expected {n} comma-separated numbers, got {len(vals)}")
    bad = [t.strip() for t, v in zip(text.split(","), vals) if not math.isfinite(v)]
    if bad:
        raise InputError(f"{name}: expected finite numbers, got {bad[0]!r} in {text!r}")
    return vals


@scene_app.command("list")
@cli_errors
def scene_list() -> None:
    """Print the names of the built-in scenes."""
    from heteronav.sim.scenes import BUILTIN_SCENES

    for name in BUILTIN_SCENES:
        console.print(name)


@scene_app.command("show")
@cli_errors
def scene_show(scene: str = typer.Argument(..., help="Scene name (see `scene list`)."),
               seed: Optional[int] = typer.Option(None, help="Seed (default: the scene's own).")) -> None:
    """Print a scene's size, UGV, goal and obstacles."""
    s = _load(scene, seed, None)
    g = s.grid
    u, goal = s.truth.ugv, s.truth.goal
    console.print(f"{s.name}: {g.cols}x{g.rows} cells at {g.resolution_m * 1000:.2f} mm/cell "
                  f"({g.cols * g.resolution_m:.2f} m x {g.rows * g.resolution_m:.2f} m), seed {s.config.seed}")
    console.print(f"UGV at ({u.x_m:.3f}, {u.y_m:.3f}) m, yaw {u.yaw_rad * 57.29578:.1f} deg; "
                  f"goal at ({goal.x_m:.3f}, {goal.y_m:.3f}) m")
    for o in s.truth.obstacles:
        console.print(f"  {o.kind:5s} at ({o.x_m:.2f}, {o.y_m:.2f}) m, height {o.height_m:+.2f} m"
                      + ("  [across the UGV-goal line]" if o.on_line else ""))
    console.print(f"hazard: {100 * s.truth.terrain.hazard.mean():.1f} % of cells")


@app.command()
@cli_errors
def survey(
    scene: str = typer.Argument("lab", help="Built-in scene name (see `heteronav scene list`)."),
    out: Path = typer.Option(..., "--out", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
    seed: Optional[int] = typer.Option(None, help="Scene and noise seed (default: the scene's own)."),
    texture: Optional[Texture] = typer.Option(None, help="Ground texture (default: the scene's)."),
    overlap: Optional[float] = typer.Option(None, help="Forward overlap, a fraction in (0, 1)."),
    altitude: Optional[float] = typer.Option(None, help="Flight altitude above the datum [m]."),
    gps_sigma: Optional[float] = typer.Option(None, help="Telemetry GPS noise sigma [m]."),
    attitude_sigma: Optional[float] = typer.Option(None, help="Telemetry attitude noise sigma [deg]."),
    config: Optional[Path] = typer.Option(None, help="Scene config file (.yaml or .toml) instead of a name."),
    stereo: Optional[StereoMode] = typer.Option(
        None, help="rig: a second camera beside each shot; shots: consecutive rectified shots; none: one "
                   "camera, ordinary shots only (default: the scene's, rig)."),
    camera: Optional[CameraChoice] = typer.Option(
        None, help="Camera: the scene's own, a Tello-like (960x720, 82.6 deg diagonal) or a DJI-like "
                   "(1368x912, 84 deg diagonal), both with lens distortion (default: tello with "
                   "--stereo none, else the scene's)."),
    attitude_jitter: Optional[float] = typer.Option(
        None, help="True attitude wobble of the airframe, sigma per angle [deg] (not with --stereo shots)."),
    area: Optional[str] = typer.Option(
        None, help="Fly only this part of the scene: x0,x1,y0,y1 in world metres (a crop of a large scene)."),
    gcp: int = typer.Option(0, "--gcp", help="Lay out N ground control targets (ArUco, on flat ground) and write gcp_list.txt with their detected image positions."),
    gcp_sigma: float = typer.Option(0.003, "--gcp-sigma", help="Survey error of the targets' positions, 1 sigma per coordinate [m]."),
) -> None:
    """Fly a lawnmower survey over a scene and write images, telemetry, stereo pairs and the truth."""
    from heteronav.sim.stage import survey_overrides, write_survey

    if overlap is not None and not 0 < overlap < 1:
        raise InputError(f"--overlap: expected a value in (0, 1), got {overlap}")
    if attitude_jitter is not None and not 0 <= attitude_jitter <= 30:
        raise InputError(f"--attitude-jitter: expected a value in [0, 30] deg, got {attitude_jitter}")
    from heteronav.sim.gcp import MAX_TARGETS

    if not 0 <= gcp <= MAX_TARGETS:
        raise InputError(f"--gcp: expected 0 to {MAX_TARGETS} targets, got {gcp}")
    if not 0 <= gcp_sigma <= 1:
        raise InputError(f"--gcp-sigma: expected a value in [0, 1] m, got {gcp_sigma}")
    area_m = _floats("--area", area, 4) if area is not None else None
    if area_m is not None and not (area_m[0] < area_m[1] and area_m[2] < area_m[3]):
        raise InputError(f"--area: expected x0,x1,y0,y1 with x0 < x1 and y0 < y1, got {area!r}")
    s = _load(scene, seed, config, **survey_overrides(texture.value if texture else None, overlap, gps_sigma,
                                                      attitude_sigma, altitude,
                                                      stereo.value if stereo else None,
                                                      camera.value if camera else None, attitude_jitter,
                                                      area_m))
    with progress_bar() as hook:
        res = write_survey(s, out, rng=seed, progress=hook, gcp=gcp, gcp_sigma_m=gcp_sigma)
    console.print(f"survey of {s.name}: {res.n_shots} shots, {res.n_pairs} stereo pairs in {res.seconds:.1f} s")
    if "gcp" in res.files:
        console.print(f"ground control: {res.files['gcp_found']} -> {res.out_dir}/gcp_list.txt")
    stereo_dir = "stereo/, " if "stereo" in res.files else ""
    console.print(f"outputs in {res.out_dir}/: images/, telemetry.csv, camera.json, {stereo_dir}truth/, overview.png")


#: Farthest camera position ``render`` accepts [m]: beyond it a scene is a sub-pixel dot.
MAX_VIEW_M = 10_000.0


@app.command("render")
@cli_errors
def render_cmd(
    scene: str = typer.Argument(..., help="Built-in scene name."),
    pose: str = typer.Option(..., help="UAV pose x,y,z,roll,pitch,yaw (metres, degrees)."),
    out: Path = typer.Option(..., "--out", help="Output image file (.png)."),
    seed: Optional[int] = typer.Option(None, help="Scene seed."),
) -> None:
    """Render one view of a scene from a UAV pose, with its depth map."""
    from heteronav.io.atomic import ensure_writable_file
    from heteronav.sim.stage import write_view

    vals = _floats("--pose", pose, 6)
    if not (0 < vals[2] <= MAX_VIEW_M and abs(vals[0]) <= MAX_VIEW_M and abs(vals[1]) <= MAX_VIEW_M):
        raise InputError(f"--pose: the camera at ({vals[0]:g}, {vals[1]:g}, {vals[2]:g}) m must be above the ground "
                         f"and within {MAX_VIEW_M:g} m of the scene (0 < z <= {MAX_VIEW_M:g}, |x|, |y| <= {MAX_VIEW_M:g})")
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"):
        raise InputError(f"--out: expected an image file name (.png, .jpg, .tif), got {out.name!r}")
    for target in (out, out.with_name(out.stem + "_depth.npy"), out.with_name(out.stem + "_depth.png")):
        ensure_writable_file(target, "--out")  # all three names, before the render
    s = _load(scene, seed, None)
    files = write_view(s, vals[:3], vals[3:], out)
    console.print(f"wrote {files['image']} and its depth {files['depth']} ({files['depth_preview']})")


@app.command()
@cli_errors
def demo(out: Path = typer.Option(Path("out/demo"), "--out", help="Output directory."),
         scene: str = typer.Option("lab", help="Built-in scene."),
         force: bool = typer.Option(False, "--force", help="Replace --out even if heteronav did not write it.")) -> None:
    """The main job on the built-in default scene: the full mission, then the path of its report."""
    from heteronav.cli.mission_commands import mission

    mission(scene=scene, survey=None, out=out, config=None, print_config=False, camera=None, start_m=None,
            start_latlon=None, goal_m=None, goal_latlon=None, planner=None, seed=None, stitch=None, land=None,
            force=force)
