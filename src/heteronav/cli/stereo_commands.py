"""Stereo commands: ``disparity``, ``stereo eval`` and ``stereo eval-sim``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from heteronav.cli import app
from heteronav.cli._ui import cli_errors, console, progress_bar
from heteronav.errors import InputError

stereo_app = typer.Typer(help="Stereo depth: evaluation on Middlebury-style folders and the simulator.",
                         no_args_is_help=True)
app.add_typer(stereo_app, name="stereo")


def _method(method: Optional[str]) -> Optional[str]:
    from heteronav.perception.stereo import METHODS

    if method is not None and method not in METHODS:
        raise InputError(f"--method: expected one of {', '.join(METHODS)}, got {method!r}")
    return method


def _positive_int(name: str, value: Optional[int]) -> None:
    if value is not None and value <= 0:
        raise InputError(f"{name}: expected a positive number of pixels, got {value}")


@app.command("disparity")
@cli_errors
def disparity_cmd(
    left: Path = typer.Argument(..., help="Left image of a rectified pair."),
    right: Path = typer.Argument(..., help="Right image (same size)."),
    out: Path = typer.Option(..., "--out", help="Output disparity (.npy or .pfm, float px); a .png preview beside it."),
    method: Optional[str] = typer.Option(None, help="sad, bm, sgbm, sgm, classifier or cnn (default sgbm)."),
    max_disp: Optional[int] = typer.Option(None, "--max-disp", help="Largest disparity searched [px] (default 64)."),
    min_disp: int = typer.Option(0, "--min-disp", help="Smallest disparity searched [px]."),
) -> None:
    """Disparity of the left view of a rectified pair."""
    from heteronav.io.atomic import ensure_writable_dir
    from heteronav.perception.stage import check_disparity_out, write_disparity

    _method(method)
    _positive_int("--max-disp", max_disp)
    check_disparity_out(out)
    ensure_writable_dir(out.parent if str(out.parent) else Path("."), "--out")
    res = write_disparity(left, right, out, method, max_disp, min_disp)
    console.print(f"{res.method}: {res.shape[1]}x{res.shape[0]} in {res.time_s:.2f} s, "
                  f"{100 * res.density:.1f} % estimated; wrote {res.disparity} and {res.preview}")


@stereo_app.command("eval")
@cli_errors
def eval_cmd(
    data_dir: Path = typer.Argument(..., help="Folder of scene folders, each with a meta.json."),
    method: Optional[str] = typer.Option(None, help="Stereo method (default sgbm)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the per-scene results as JSON."),
) -> None:
    """Evaluate a method against ground truth: bad-1/2/4, MSE, density and time per scene."""
    from rich.table import Table

    from heteronav.perception.stage import run_eval

    _method(method)
    if json_out is not None and json_out.suffix.lower() != ".json":
        raise InputError(f"--json: expected a .json file name, got {json_out.name!r}")
    with progress_bar() as hook:
        rows, mean = run_eval(data_dir, method, json_out, hook)
    from heteronav.perception.stereo import DEFAULT_METHOD

    table = Table(title=f"stereo eval: {method or DEFAULT_METHOD} on {data_dir}")
    for col in ("scene", "bad-1 %", "bad-2 %", "bad-4 %", "bad-2 est. %", "density %", "MSE px²", "RMSE px", "time s"):
        table.add_column(col, justify="left" if col == "scene" else "right")
    for r in rows + [mean]:
        table.add_row(r["scene"], f"{100 * r['bad1']:.2f}", f"{100 * r['bad2']:.2f}", f"{100 * r['bad4']:.2f}",
                      f"{100 * r['bad2_est']:.2f}", f"{100 * r['density']:.1f}", f"{r['mse']:.2f}", f"{r['rmse']:.2f}",
                      f"{r['time_s']:.3f}")
    console.print(table)
    if json_out is not None:
        console.print(f"wrote {json_out}")


@stereo_app.command("eval-sim")
@cli_errors
def eval_sim_cmd(
    scene: str = typer.Argument("lab", help="Built-in scene name."),
    method: Optional[str] = typer.Option(None, help="Stereo method (default: SGBM with sub-pixel refinement)."),
    pairs: Optional[int] = typer.Option(None, help="Use only the first N survey pairs."),
    seed: Optional[int] = typer.Option(None, help="Scene seed (default: the scene's own)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the results as JSON."),
) -> None:
    """Stereo on a simulated survey: disparity error [px] and elevation error [cm], by region."""
    from heteronav.io.atomic import write_json
    from heteronav.perception.sim_eval import evaluate_sim
    from heteronav.sim import load_scene

    _method(method)
    if pairs is not None and pairs <= 0:
        raise InputError(f"--pairs: expected a positive number, got {pairs}")
    s = load_scene(scene, seed)
    with progress_bar() as hook:
        res = evaluate_sim(s, method, max_pairs=pairs, progress=hook)
    console.print(f"{res.scene}: {res.method} on {res.n_pairs} pairs, {res.time_s_per_pair:.2f} s per pair")
    for name in ("flat", "hazard", "other"):
        r = getattr(res, name)
        console.print(f"  {name:6s} {r.n_px:9d} px  disparity RMSE {r.disp_rmse_px:.3f} px, bad-1 "
                      f"{100 * r.disp_bad1:.2f} %  elevation RMSE {r.elev_rmse_cm:.2f} cm, bias {r.elev_bias_cm:+.2f} cm")
    for c in res.reliefs:
        console.print(f"  {c.kind:4s} at ({c.x_m:.2f}, {c.y_m:.2f}) m: true relief {100 * c.true_relief_m:+.1f} cm, "
                      f"estimated {100 * c.est_relief_m:+.1f} cm -> {'seen' if c.detected else 'MISSED'}")
    if json_out is not None:
        write_json(json_out, res.to_dict())
        console.print(f"wrote {json_out}")


@stereo_app.command("train-cnn")
@cli_errors
def train_cnn_cmd(
    data_dir: Path = typer.Argument(..., help="Folder holding the Middlebury 2001 scenes (../shared/data/stereo)."),
    out: Path = typer.Option(..., "--out", help="Output network (.onnx); the training log goes beside it (.json)."),
    seed: int = typer.Option(0, help="Seed of the sampling and the weights."),
) -> None:
    """Train the FC-DCNN-like stereo network (needs the extra `train`) and export it to ONNX."""
    from heteronav.perception.stage import train_cnn_files

    if out.suffix.lower() != ".onnx":
        raise InputError(f"--out: expected an .onnx file name, got {out.name!r}")
    with progress_bar() as hook:
        net, log = train_cnn_files(data_dir, out, seed, hook)
    console.print(f"wrote {net} and its training log {log}")
