"""Stereo stages for the CLI: load inputs, compute, write outputs atomically, return a small result."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import read_image, write_image, write_json, write_npy
from heteronav.progress import ProgressHook

#: Output formats of :func:`write_disparity`.
DISPARITY_SUFFIXES = (".npy", ".pfm")


@dataclass(frozen=True)
class DisparityFiles:
    """Where :func:`write_disparity` put its outputs, with the run's figures."""

    disparity: Path
    preview: Path
    method: str
    density: float
    time_s: float
    shape: tuple[int, int]


def check_disparity_out(out: Path) -> None:
    """Raise InputError unless ``out`` ends in .npy or .pfm."""
    if out.suffix.lower() not in DISPARITY_SUFFIXES:
        raise InputError(f"--out: expected a .npy or .pfm file name, got {out.name!r}")


def write_disparity(left_path, right_path, out, method: str | None = None, max_disp: int | None = None,
                    min_disp: int = 0) -> DisparityFiles:
    """Disparity of a pair of image files, written as .npy or .pfm plus a colour .png preview."""
    from heteronav.perception.pfm import write_pfm
    from heteronav.perception.stereo import disparity
    from heteronav.sim.pictures import colourise

    out = Path(out)
    check_disparity_out(out)
    left = read_image(left_path, "left")
    right = read_image(right_path, "right")
    if left.shape != right.shape:
        raise InputError(f"right: expected the same size as left {left.shape[1]}x{left.shape[0]}, "
                         f"got {right.shape[1]}x{right.shape[0]}")
    res = disparity(left, right, method, max_disp, min_disp=min_disp)
    preview = out.with_suffix(".png")
    colour = colourise(res.disparity_px, float(res.min_disp_px), float(res.max_disp_px))
    if out.suffix.lower() == ".pfm":
        write_pfm(out, np.where(np.isfinite(res.disparity_px), res.disparity_px, np.inf))
    else:
        write_npy(out, res.disparity_px)
    write_image(preview, colour)
    return DisparityFiles(out, preview, res.method, res.density, res.time_s, res.shape)


def run_eval(data_dir, method: str | None = None, json_out=None, progress: ProgressHook | None = None,
             **options) -> tuple[list[dict], dict]:
    """Evaluate a method on every scene folder under ``data_dir``; optionally write JSON.

    Returns the per-scene rows and their mean (see :func:`heteronav.perception.evaluate.evaluate_scenes`).
    """
    from heteronav.perception.evaluate import evaluate_scenes, load_scene_dir, mean_row, scene_dirs
    from heteronav.perception.stereo import DEFAULT_METHOD, disparity

    scenes = [load_scene_dir(d) for d in scene_dirs(data_dir)]
    name = method or DEFAULT_METHOD
    rows = evaluate_scenes(scenes, lambda s: disparity(s.left, s.right, name, s.max_disp_px, **options).disparity_px,
                           progress)
    mean = mean_row(rows)
    if json_out is not None:
        write_json(json_out, {"data_dir": str(data_dir), "method": name, "scenes": rows, "mean": mean})
    return rows, mean


def train_cnn_files(data_dir, out, rng=0, progress: ProgressHook | None = None) -> tuple[Path, Path]:
    """Train the stereo CNN on the training scenes under ``data_dir``; write ``out`` (.onnx) and its log (.json).

    Raises
    ------
    InputError
        If ``out`` is not an .onnx name or a training scene is missing.
    MissingExtraError
        Without PyTorch and onnx (extra ``train``).
    """
    from dataclasses import asdict

    from heteronav.perception.cnn_train import CNN_TRAIN_SCENES, export_onnx, train_cnn
    from heteronav.perception.evaluate import load_scene_dir

    out = Path(out)
    if out.suffix.lower() != ".onnx":
        raise InputError(f"--out: expected an .onnx file name, got {out.name!r}")
    scenes = [load_scene_dir(Path(data_dir) / name) for name in CNN_TRAIN_SCENES]
    net, log = train_cnn(scenes, rng=rng, progress=progress)
    export_onnx(net, out)
    log_path = out.with_suffix(".json")
    write_json(log_path, {"trained_on": list(CNN_TRAIN_SCENES), "seed": rng, **asdict(log)})
    return out, log_path
