"""``heteronav tello-sim`` and ``heteronav rover-sim``: emulator peers for the robot links."""

from __future__ import annotations

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console


def _check_duration(duration: float | None) -> None:
    if duration is not None:
        from heteronav.checks import positive

        positive("--duration", duration)


@app.command("tello-sim")
@cli_errors
def tello_sim(
    scene: str = typer.Option("lab", "--scene", help="Built-in scene the camera sees."),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on (loopback by default)."),
    port: int = typer.Option(8889, "--port", help="Command port (the real drone's is 8889)."),
    state_port: int = typer.Option(8890, "--state-port", help="State goes to the sender's host at this port."),
    video_port: int = typer.Option(11111, "--video-port", help="Video goes to the sender's host at this port."),
    time_scale: float = typer.Option(1.0, "--time-scale", help="Simulated seconds per wall second."),
    duration: float = typer.Option(None, "--duration", help="Stop after this many wall seconds (default: Ctrl-C)."),
) -> None:
    """Serve an emulated DJI Tello (SDK 2.0/3.0 over UDP) flying the simulator's quadrotor."""
    from heteronav.links.errors import check_host, check_port
    from heteronav.links.tello_sim import TelloSimConfig, serve_tello
    from heteronav.sim.scenes import load_scene

    check_host("--host", host)  # every option before the scene is built
    _check_duration(duration)
    for name, value in (("--port", port), ("--state-port", state_port), ("--video-port", video_port)):
        check_port(name, value)

    def ready(emu) -> None:
        console.print(f"tello-sim: scene {scene!r}, commands on {emu.host}:{emu.port}, state -> :{state_port}, "
                      f"video -> :{video_port}")

    serve_tello(load_scene(scene), host, port, state_port, video_port, TelloSimConfig(time_scale=time_scale),
                duration_s=duration, on_ready=ready)


@app.command("rover-sim")
@cli_errors
def rover_sim(
    scene: str = typer.Option("lab", "--scene", help="Built-in scene whose UGV start pose the rover takes."),
    mavlink: str = typer.Option(..., "--mavlink", help="pymavlink connection to listen on, e.g. udpin:127.0.0.1:14561."),
    time_scale: float = typer.Option(1.0, "--time-scale", help="Simulated seconds per wall second."),
    speed: float = typer.Option(0.3, "--speed", help="Cruise speed WP_SPEED [m/s]."),
    duration: float = typer.Option(None, "--duration", help="Stop after this many wall seconds (default: Ctrl-C)."),
) -> None:
    """Serve an emulated ArduPilot rover (MAVLink mission protocol, AUTO, GUIDED) driving the UGV simulator."""
    from heteronav.links.rover_sim import rover_config_for_scene, serve_rover

    _check_duration(duration)
    cfg = rover_config_for_scene(scene, speed_m_s=speed, time_scale=time_scale)

    def ready(emu) -> None:
        console.print(f"rover-sim: scene {scene!r}, MAVLink on {mavlink} (port {emu.port}), "
                      f"start pose {tuple(round(v, 3) for v in cfg.start_pose)}")

    serve_rover(mavlink, cfg, duration_s=duration, on_ready=ready)
