"""``heteronav land``: Monte Carlo of the vision-based landing on the moving UGV."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar


@app.command("land")
@cli_errors
def land(
    trials: int = typer.Option(10, "--trials", help="Number of landings (independent seeds)."),
    ugv_speed: float = typer.Option(0.3, "--ugv-speed", help="UGV speed [m/s] (0 parks it)."),
    path: str = typer.Option("straight", "--path", help="UGV path: 'straight' or 'curved'."),
    seed: int = typer.Option(0, "--seed", help="Seed of the study."),
    frame_rate: float = typer.Option(30.0, "--frame-rate", help="Camera frames per second."),
    json_out: Path = typer.Option(None, "--json", help="Write success_rate, median_error_m and per-trial entries."),
    plot: Path = typer.Option(None, "--plot", help="Landing plot of trial 0 (PNG); default beside --json."),
    uav: str = typer.Option(None, "--uav", help="Fly a real drone instead: tello:HOST[:PORT] (e.g. a "
                                                "heteronav tello-sim on tello:127.0.0.1:8889)."),
    state_port: int = typer.Option(8890, "--state-port", help="With --uav: local port for the drone's state."),
    video_port: int = typer.Option(11111, "--video-port", help="With --uav: local port for the drone's video."),
) -> None:
    """Fly N vision-based landings on the UGV in the lab scene and report success, error and time."""
    if isinstance(uav, str):  # (not None, nor typer's OptionInfo when called as a function)
        from heteronav.links.tello_landing import land_tello

        with progress_bar() as hook:
            r = land_tello(uav, state_port=state_port, video_port=video_port, progress=hook)
        console.print(f"landing over the link: {r.ended} after {r.time_s:.2f} s, {r.frames} frames, "
                      f"{r.detections} detections")
        return
    from heteronav.mission.landing.stage import land_stage

    if plot is None and json_out is not None:
        plot = json_out.with_name(json_out.stem + "_plot.png")
    with progress_bar() as hook:
        res = land_stage(trials, ugv_speed, path, seed, frame_rate_hz=frame_rate, json_out=json_out, plot_out=plot,
                         progress=hook)
    st = res.study.stats()
    table = Table(title=f"landing: {path} path, UGV {ugv_speed:g} m/s, {trials} trials, seed {seed}")
    for col in ("trial", "status", "error [cm]", "time [s]", "aborts", "runtime [s]"):
        table.add_column(col, justify="right")
    for t in res.study.trials:
        r = t.result
        err = "-" if r.error_m != r.error_m else f"{100 * r.error_m:.2f}"
        table.add_row(str(t.index), r.status.value, err, f"{r.time_s:.2f}", str(r.aborts), f"{r.runtime_s:.1f}")
    console.print(table)
    med, tmed = st["median_error_m"], st["median_time_s"]
    med_s = "-" if med is None else f"{100 * med:.2f} cm"
    tmed_s = "-" if tmed is None else f"{tmed:.2f} s"
    console.print(f"success {100 * st['success_rate']:.1f} %, median error {med_s}, median time {tmed_s}")
    for name, p in (("results", res.json_path), ("plot", res.plot_path)):
        if p is not None:
            console.print(f"{name} -> {p}")
