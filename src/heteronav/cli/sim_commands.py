"""Simulator commands: ``scene list``, ``survey``, ``render`` and ``demo``."""

from __future__ import annotations

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console

scene_app = typer.Typer(help="Built-in scenes.", no_args_is_help=True)
app.add_typer(scene_app, name="scene")


@scene_app.command("list")
@cli_errors
def scene_list() -> None:
    """Print the names of the built-in scenes."""
    from heteronav.sim.scenes import BUILTIN_SCENES

    for name in BUILTIN_SCENES:
        console.print(name)
