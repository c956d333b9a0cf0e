"""The ``heteronav`` command: one program with a subcommand per stage.

Each subcommand module defines its commands on :data:`app` (or a sub-app added to it) and only
parses arguments, calls one stage function and prints where the outputs went.
"""

from __future__ import annotations

from heteronav.cli import _startup

_startup.install()  # a Ctrl-C while the modules load: one line, exit 130 (console script only)

import typer  # noqa: E402

app = typer.Typer(
    name="heteronav",
    help="Vision-based navigation of a UAV + UGV team: survey, map, plan, drive, land.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # help texts use [m], [deg], [px] for units: not Rich markup
)

# Subcommand modules register themselves on `app` when imported. One line per module.
from heteronav.cli import sim_commands  # noqa: E402,F401
from heteronav.cli import vehicle_commands  # noqa: E402,F401
from heteronav.cli import plan_commands  # noqa: E402,F401
from heteronav.cli import mission_commands  # noqa: E402,F401
from heteronav.cli import stereo_commands  # noqa: E402,F401
from heteronav.cli import mapping_commands  # noqa: E402,F401
from heteronav.cli import landing_commands  # noqa: E402,F401
from heteronav.cli import io_commands  # noqa: E402,F401
from heteronav.cli import link_commands  # noqa: E402,F401
from heteronav.cli import dynamic_commands  # noqa: E402,F401


def main() -> None:
    """Console-script entry point."""
    _startup.restore()
    try:
        app()
    finally:
        _startup.finishing()
