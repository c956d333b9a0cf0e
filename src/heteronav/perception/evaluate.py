"""Evaluation of disparity maps against ground truth: Middlebury-style folders and the simulator.

A scene folder holds a ``meta.json`` naming the left and right images and the ground truth
(``disparity_left``), with ``disparity_scale`` (disparity = stored value / scale) and ``invalid``
(the stored value meaning "unknown"). Ground truth may be a scaled-integer PGM or PNG, a PFM
(float32; ``inf`` unknown) or a ``.npy`` array (float pixels; NaN or inf unknown).

Metrics (:func:`disparity_metrics`): bad-k is the share of pixels **with ground truth** whose error
exceeds k px, counting pixels with no estimate as bad; ``bad2_est`` is bad-2 on the estimated pixels
only, with ``density`` the share estimated; MSE and RMSE are over pixels with both.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from heteronav.errors import InputError
from heteronav.io.arrays import read_npy
from heteronav.io.atomic import read_image
from heteronav.perception.pfm import read_pfm
from heteronav.progress import ProgressHook

#: Error thresholds of the bad-k metrics [px].
BAD_THRESHOLDS_PX = (1.0, 2.0, 4.0)


@dataclass(frozen=True)
class StereoScene:
    """One evaluation pair.

    Attributes
    ----------
    name : str
    left, right : (H, W, 3) uint8 ndarray
        RGB (grey scenes are repeated into three channels).
    gt_px : (H, W) float32 ndarray
        Ground-truth left disparity [px]; NaN where unknown.
    max_disp_px : int
        Largest disparity to search (from ``max_disparity`` in meta.json, or the ground truth).
    """

    name: str
    left: np.ndarray
    right: np.ndarray
    gt_px: np.ndarray
    max_disp_px: int


def read_ground_truth(path, scale: float = 1.0, invalid: float | None = None) -> np.ndarray:
    """Read a ground-truth disparity file as float32 pixels with NaN unknown.

    Parameters
    ----------
    path : str or Path
        ``.pgm``/``.png`` (integers, 8 or 16 bit), ``.pfm`` or ``.npy``.
    scale : float
        Disparity = stored value / scale.
    invalid : float, optional
        Stored value meaning "unknown" (besides NaN and inf).

    Raises
    ------
    InputError
        If the file is missing, unreadable or of an unknown type.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"ground truth: no such file {str(p)!r}")
    ext = p.suffix.lower()
    if ext == ".pfm":
        raw = read_pfm(p, "ground truth").astype(np.float64)
    elif ext == ".npy":
        raw = read_npy(p, "ground truth").astype(np.float64)  # declared size checked before reading
        if raw.ndim != 2:
            raise InputError(f"ground truth: expected a (H, W) array in {str(p)!r}, got {raw.shape}")
    elif ext in (".pgm", ".png", ".ppm", ".tif", ".tiff"):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"ground truth: cannot read {str(p)!r} as an image")
        raw = (img[..., 0] if img.ndim == 3 else img).astype(np.float64)
    else:
        raise InputError(f"ground truth: unknown file type {ext!r} of {str(p)!r} (expected .pgm, .png, .pfm, .npy)")
    bad = ~np.isfinite(raw)
    if invalid is not None:
        bad |= raw == invalid
    out = (raw / float(scale)).astype(np.float32)
    out[bad] = np.nan
    return out


def load_scene_dir(folder) -> StereoScene:
    """Load one scene folder described by its ``meta.json``.

    Raises
    ------
    InputError
        If ``meta.json`` is missing or malformed, or a file is unreadable or of a different size.
    """
    d = Path(folder)
    mp = d / "meta.json"
    if not mp.is_file():
        raise InputError(f"data_dir: no meta.json in {str(d)!r}")
    try:
        meta = json.loads(mp.read_text(encoding="utf-8"))
        left_name, right_name, gt_name = meta["left"], meta["right"], meta["disparity_left"]
        scale = float(meta.get("disparity_scale", 1.0))
        max_disp = meta.get("max_disparity")
        max_disp = None if max_disp is None else float(max_disp)
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"meta.json: malformed in {str(d)!r} ({exc})") from None
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"meta.json: disparity_scale must be a finite number > 0 in {str(d)!r}, got {scale!r}")
    if max_disp is not None and not (np.isfinite(max_disp) and 0 < max_disp <= 100_000):
        raise InputError(f"meta.json: max_disparity must be a number in (0, 100000] in {str(d)!r}, got {max_disp!r}")
    for key, fname in (("left", left_name), ("right", right_name), ("disparity_left", gt_name)):
        if (not isinstance(fname, str) or not fname or Path(fname).is_absolute() or ".." in Path(fname).parts
                or not (d / fname).resolve().is_relative_to(d.resolve())):
            raise InputError(f"meta.json: {key} must name a file inside {str(d)!r}, got {fname!r}")
    left = read_image(d / left_name, "left")
    right = read_image(d / right_name, "right")
    if left.shape != right.shape:
        raise InputError(f"right: {right_name} is {right.shape[:2]}, left is {left.shape[:2]}")
    gt = read_ground_truth(d / gt_name, scale, meta.get("invalid"))
    if gt.shape != left.shape[:2]:
        raise InputError(f"disparity_left: {gt_name} is {gt.shape}, the images are {left.shape[:2]}")
    top = max_disp or float(np.nanmax(gt))
    return StereoScene(str(meta.get("name", d.name)), left, right, gt, int(np.ceil(top)))


def scene_dirs(data_dir) -> list[Path]:
    """Scene folders under ``data_dir`` (those with a ``meta.json``), sorted by name; or itself."""
    d = Path(data_dir)
    if not d.is_dir():
        raise InputError(f"data_dir: no such directory {str(d)!r}")
    if (d / "meta.json").is_file():
        return [d]
    found = sorted(p.parent for p in d.glob("*/meta.json"))
    if not found:
        raise InputError(f"data_dir: no scene folders with a meta.json under {str(d)!r}")
    return found


def disparity_metrics(estimate: np.ndarray, truth: np.ndarray) -> dict:
    """Compare a disparity map with ground truth.

    Parameters
    ----------
    estimate : (H, W) float ndarray
        Estimated disparity [px], NaN where none.
    truth : (H, W) float ndarray
        Ground truth [px], NaN (or inf) where unknown.

    Returns
    -------
    dict
        ``bad1``, ``bad2``, ``bad4`` (fractions of ground-truth pixels; missing = bad), ``bad2_est``
        (on estimated ground-truth pixels), ``density`` (estimated share of ground-truth pixels),
        ``mse`` [px²], ``rmse`` [px], ``mae`` [px], ``n_gt`` (pixel count).

    Raises
    ------
    InputError
        If the shapes differ or there is no ground truth.

    Examples
    --------
    >>> gt = np.array([[1.0, 2.0, np.nan, 4.0]])
    >>> m = disparity_metrics(np.array([[1.0, 5.0, 3.0, np.nan]]), gt)
    >>> round(m["bad2"], 3), round(m["density"], 3), round(m["bad2_est"], 2), m["mse"]
    (0.667, 0.667, 0.5, 4.5)
    """
    est = np.asarray(estimate, np.float64)
    gt = np.asarray(truth, np.float64)
    if est.shape != gt.shape:
        raise InputError(f"estimate: expected shape {gt.shape} like the truth, got {est.shape}")
    has_gt = np.isfinite(gt)
    n = int(has_gt.sum())
    if n == 0:
        raise InputError("truth: no pixel has ground truth")
    has_est = has_gt & np.isfinite(est)
    err = np.abs(est[has_est] - gt[has_est])
    out: dict = {"n_gt": n, "density": float(has_est.sum() / n)}
    missing = n - int(has_est.sum())
    for k in BAD_THRESHOLDS_PX:
        out[f"bad{k:g}"] = float((np.count_nonzero(err > k) + missing) / n)
    out["bad2_est"] = float(np.mean(err > 2.0)) if err.size else float("nan")
    out["mse"] = float(np.mean(err ** 2)) if err.size else float("nan")
    out["rmse"] = float(np.sqrt(out["mse"]))
    out["mae"] = float(np.mean(err)) if err.size else float("nan")
    return out


def evaluate_scenes(scenes: list[StereoScene], compute: Callable[[StereoScene], np.ndarray],
                    progress: ProgressHook | None = None) -> list[dict]:
    """Run ``compute(scene) -> disparity`` on each scene and return one metrics dict per scene.

    Each dict has ``scene``, the keys of :func:`disparity_metrics` and ``time_s`` (wall time of
    ``compute``).
    """
    rows = []
    if progress:
        progress(0, len(scenes), "stereo eval")
    for i, s in enumerate(scenes):
        t0 = time.perf_counter()
        est = compute(s)
        dt = time.perf_counter() - t0
        rows.append({"scene": s.name, **disparity_metrics(est, s.gt_px), "time_s": dt})
        if progress:
            progress(i + 1, len(scenes), "stereo eval")
    return rows


def mean_row(rows: list[dict]) -> dict:
    """The mean of each numeric metric over scenes (``scene`` = "mean")."""
    keys = [k for k in rows[0] if k != "scene"]
    return {"scene": "mean", **{k: float(np.mean([r[k] for r in rows])) for k in keys}}
