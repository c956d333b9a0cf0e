"""Vehicle commands: ``ugv track``, ``sysid log`` and ``sysid fit``."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar

ugv_app = typer.Typer(help="Ground robot: trajectory tracking.", no_args_is_help=True)
sysid_app = typer.Typer(help="Quadrotor system identification from flight logs.", no_args_is_help=True)
app.add_typer(ugv_app, name="ugv")
app.add_typer(sysid_app, name="sysid")


@ugv_app.command("track")
@cli_errors
def ugv_track(
    path: str = typer.Option("figure8", "--path", help="'figure8' or a CSV of x_m,y_m waypoints (header row)."),
    speed: float = typer.Option(0.3, "--speed", help="Top speed [m/s]."),
    controller: str = typer.Option("tracking", "--controller", help="'tracking' (eq. 2.14) or 'pursuit'."),
    noise_m: float = typer.Option(0.0, "--noise-m", help="Position noise std [m] (heading noise: 1 deg per cm)."),
    delay_s: float = typer.Option(0.0, "--delay-s", help="Command delay [s]."),
    slip: float = typer.Option(0.0, "--slip", help="Wheel slip fraction in [0, 1)."),
    seed: int = typer.Option(0, "--seed", help="Noise seed."),
    json_out: Path = typer.Option(..., "--json", help="Where to write the metrics JSON."),
) -> None:
    """Drive a path in simulation and report tracking errors."""
    from heteronav.checks import in_range
    from heteronav.errors import InputError
    from heteronav.io.atomic import ensure_writable_file, write_json
    from heteronav.vehicles.trajectory import SpeedLimits, figure_eight_path, time_parameterise
    from heteronav.vehicles.ugv import DiffDriveParams
    from heteronav.vehicles.ugv_control import PurePursuitParams, TrackingGains
    from heteronav.vehicles.ugv_sim import UgvSimConfig, simulate_ugv, tracking_metrics

    if controller not in ("tracking", "pursuit"):
        raise InputError(f"--controller: expected 'tracking' or 'pursuit', got {controller!r}")
    in_range("--speed", speed, 0.01, 5.0)  # m/s: below 1 cm/s a lap takes hours of simulation
    from heteronav.checks import whole_number

    whole_number("--seed", seed, 0)
    ensure_writable_file(json_out, "--json")
    limits = SpeedLimits(v_max_m_s=speed)
    if path == "figure8":
        traj = time_parameterise(figure_eight_path(), limits)
    else:
        p = Path(path)
        if not p.is_file():
            raise InputError(f"--path: no such file {path!r}")
        try:
            with warnings.catch_warnings():  # a header-only file: numpy warns, then returns an empty array
                warnings.simplefilter("ignore", UserWarning)
                pts = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
        except ValueError as exc:
            raise InputError(f"--path: cannot read {path!r} as x_m,y_m CSV ({exc})") from None
        if pts.size == 0:
            raise InputError(f"--path: {path!r}: no waypoints after the header row")
        bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=1))
        if len(bad):
            raise InputError(f"--path: {path!r}: NaN or infinite coordinate in waypoint {bad[0] + 1} "
                             f"({len(bad)} such waypoint(s))")
        try:
            traj = time_parameterise(pts, limits)
        except InputError as exc:
            msg = str(exc).removeprefix("path_xy_m: ")
            raise InputError(f"--path: {path!r}: {msg}") from None
    cfg = UgvSimConfig(pose_noise_m=noise_m, heading_noise_rad=np.radians(100.0 * noise_m), delay_s=delay_s)
    ctrl = TrackingGains() if controller == "tracking" else PurePursuitParams()
    run = simulate_ugv(traj, ctrl, DiffDriveParams(slip_fraction=slip), cfg, rng=seed)
    metrics = tracking_metrics(run, traj).as_dict()
    metrics.update({"controller": controller, "speed_m_s": speed, "noise_m": noise_m, "delay_s": delay_s,
                    "slip": slip, "path_length_m": traj.length_m, "duration_s": traj.duration_s})
    write_json(json_out, metrics)
    console.print(f"rms cross-track {metrics['rms_cross_track_m'] * 100:.2f} cm, final error "
                  f"{metrics['final_error_m'] * 100:.2f} cm, progress {metrics['progress_fraction'] * 100:.1f} % "
                  f"({metrics['status']}) -> {json_out}")


@sysid_app.command("log")
@cli_errors
def sysid_log(
    out: Path = typer.Option(..., "--out", help="CSV file to write."),
    scenario: str = typer.Option("hover-step", "--scenario", help="Flight scenario (hover-step)."),
    duration_s: float = typer.Option(50.0, "--duration-s", help="Length [s]."),
    rate_hz: float = typer.Option(1000.0, "--rate-hz", help="Log rate [Hz]."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
) -> None:
    """Simulate an identification flight and write its log (CSV, documented columns)."""
    from heteronav.checks import whole_number
    from heteronav.io.atomic import ensure_writable_file
    from heteronav.vehicles.logs import generate_log, write_log

    whole_number("--seed", seed, 0)
    ensure_writable_file(out, "--out")
    with progress_bar() as hook:
        log = generate_log(scenario, duration_s, rate_hz, rng=seed, progress=hook)
    write_log(out, log)
    console.print(f"{len(log.t_s)} samples at {log.rate_hz:.0f} Hz -> {out}")


@sysid_app.command("fit")
@cli_errors
def sysid_fit(
    log_path: Path = typer.Argument(..., help="Flight log: CSV, PX4 ULog (.ulg) or ArduPilot dataflash (.bin)."),
    out: Path = typer.Option(..., "--out", help="Output directory (fit.json, models.json, plots)."),
    mass_kg: float = typer.Option(None, "--mass-kg", help="Vehicle mass [kg] for the grey-box fit (autopilot logs do not carry it)."),
    arm_m: float = typer.Option(None, "--arm-m", help="Rotor arm length [m] for the grey-box fit."),
    jz_kg_m2: float = typer.Option(None, "--jz", help="Yaw inertia [kg m^2], optional for the grey-box fit."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out that heteronav did not write."),
) -> None:
    """Identify black-box and grey-box models from a log; write the fit table, models and plots."""
    from heteronav.io.atomic import atomic_dir, ensure_output_dir, write_image, write_json
    from heteronav.vehicles.logs import read_log, with_vehicle_metadata
    from heteronav.vehicles.sysid import identify
    from heteronav.vehicles.sysid.plot import plot_validation

    ensure_output_dir(out, "--out")  # before reading the log and fitting, not after
    log = with_vehicle_metadata(read_log(log_path), mass_kg=mass_kg, arm_m=arm_m, jz_kg_m2=jz_kg_m2)
    with progress_bar() as hook:
        result = identify(log, progress=hook)
    table = {"log": str(log_path), **result.table}
    with atomic_dir(out, "--out") as staging:
        write_json(staging / "fit.json", table)
        write_json(staging / "models.json", result.models)
        for name, v in result.validation.items():
            write_image(staging / f"plot_{name}.png", plot_validation(v["t_s"], v["measured"], v["free_run"], name))
    for note in result.table["notes"]:
        console.print(f"note: {note}")
    console.print(f"fit table, models and {len(result.validation)} plots -> {out}")
