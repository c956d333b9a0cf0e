"""``heteronav bench dynamic``: the moving-world drive against today's drive (issue 14)."""

from __future__ import annotations

from pathlib import Path

import typer

from heteronav.cli._ui import cli_errors, console, progress_bar
from heteronav.cli.plan_commands import bench_app
from heteronav.errors import InputError


@bench_app.command("dynamic")
@cli_errors
def bench_dynamic_command(
    scene: str = typer.Option("lab", "--scene", help="Built-in scene name (see `heteronav scene list`)."),
    trials: int = typer.Option(100, "--trials", help="Seeded trials per mover count."),
    movers: int = typer.Option(None, "--movers", help="Mover count (default: 0, 2, 5 and 10)."),
    unseen_boxes: int = typer.Option(2, "--unseen-boxes", help="Static boxes the UAV's map lacks, per trial."),
    seed: int = typer.Option(0, "--seed", help="Seed of the trials."),
    json_out: Path = typer.Option(..., "--json", help="Output JSON file."),
    md_out: Path = typer.Option(None, "--md", help="Also write a Markdown table here."),
    mover_speed: str = typer.Option(None, "--mover-speed",
                                    help="walking (every mover at walking speed; the scenes' default) or kind "
                                         "(vehicles at their own, faster speed)."),
) -> None:
    """Drive with movers, the depth sensor, D* Lite and the DWA; compare with the global-path-only drive."""
    from heteronav.vehicles.dynamic_bench import DEFAULT_MOVERS, run_bench_dynamic

    if trials < 1:
        raise InputError(f"--trials: expected an integer >= 1, got {trials}")
    if movers is not None and movers < 0:
        raise InputError(f"--movers: expected an integer >= 0, got {movers}")
    if unseen_boxes < 0:
        raise InputError(f"--unseen-boxes: expected an integer >= 0, got {unseen_boxes}")
    counts = DEFAULT_MOVERS if movers is None else (movers,)
    with progress_bar() as hook:
        doc = run_bench_dynamic(scene, trials, counts, json_out, md_out, seed, unseen_boxes, hook, mover_speed)
    rows = ", ".join(f"{s['movers']} movers: {100 * s['collision_free_rate']:.0f} % collision-free "
                     f"(baseline {100 * s['baseline']['collision_free_rate']:.0f} %)" for s in doc["settings"])
    rp = doc["replanning"]
    console.print(f"bench dynamic on '{doc['scene']}': {rows}; D* Lite {rp['speedup']:.1f}x faster than A*; "
                  f"wrote {json_out}")
