"""The SfM stage: read two images and a calibration, reconstruct, write cameras, points and a summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_dir, read_image, write_json, write_text
from heteronav.perception.sfm import (direction_error_deg, ply_text, read_temple_par, relative_pose, rotation_error_deg,
                                      two_view)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def run_sfm(image_dir, out_dir, *, calib=None, pair: str | None = None, rng=0) -> dict:
    """Two-view reconstruction of a folder's first two images (or ``pair``); returns the summary dict."""
    d = Path(image_dir)
    if not d.is_dir():
        raise InputError(f"image_dir: no such directory {str(d)!r}")
    names = sorted(p.name for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if pair is not None:
        chosen = [s.strip() for s in pair.split(",")]
        if len(chosen) != 2 or any(c not in names for c in chosen):
            raise InputError(f"--pair: expected two image names from {str(d)!r}, got {pair!r}")
    else:
        if len(names) < 2:
            raise InputError(f"image_dir: {str(d)!r} holds fewer than two images")
        chosen = names[:2]
    imgs = [read_image(d / n, "image") for n in chosen]
    truth = None
    if calib is None:
        h, w = imgs[0].shape[:2]
        f = 1.2 * max(w, h)  # no calibration: a 45-degree guess, stated in the summary
        Ks = [np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])] * 2
        source = "guess (focal = 1.2 x image size)"
    elif Path(calib).suffix == ".json":
        try:
            K = np.asarray(json.loads(Path(calib).read_text())["K"], float)
        except (OSError, KeyError, json.JSONDecodeError) as exc:
            raise InputError(f"--calib: cannot read K from {str(calib)!r} ({exc})") from None
        Ks, source = [K, K], str(calib)
    else:
        par = read_temple_par(calib)
        if any(n not in par for n in chosen):
            raise InputError(f"--calib: {Path(calib).name} has no entry for {chosen}")
        Ks = [par[n][0] for n in chosen]
        truth = [par[n] for n in chosen]
        source = str(calib)
    r = two_view(imgs[0], imgs[1], Ks[0], Ks[1], rng=rng)
    summary = {"images": chosen, "calibration": source, "matches": r.n_matches, "inliers": r.n_inliers,
               "points": len(r.points), "reproj_before_px": r.reproj_before_px, "reproj_after_px": r.reproj_after_px,
               "frame": "camera 0 = world, baseline = 1 (scale unknown)"}
    if truth is not None:
        Rt, tt = relative_pose(truth[0][1], truth[0][2], truth[1][1], truth[1][2])
        summary.update(rot_err_deg=rotation_error_deg(r.R, Rt), dir_err_deg=direction_error_deg(r.t, tt))
    cameras = {"convention": "x_cam = R X + t (camera_from_world); world = camera 0",
               "cameras": [{"image": chosen[0], "K": Ks[0].tolist(), "R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0]},
                           {"image": chosen[1], "K": Ks[1].tolist(), "R": r.R.tolist(), "t": r.t.tolist()}]}
    with atomic_dir(out_dir) as stage:
        write_json(stage / "cameras.json", cameras)
        write_text(stage / "points.ply", ply_text(r.points, r.colours))
        write_json(stage / "summary.json", summary)
    return summary


__all__ = ["run_sfm"]
