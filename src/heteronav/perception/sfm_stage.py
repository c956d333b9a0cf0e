"""The SfM stage: read images and a calibration, reconstruct (two-view for two images, COLMAP's incremental
mapper through pycolmap for more), write cameras, points and a summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_dir, ensure_output_dir, read_image, write_json, write_text
from heteronav.perception.sfm import (direction_error_deg, ply_text, read_temple_par, relative_pose, rotation_error_deg,
                                      two_view)
from heteronav.perception.sfm_multiview import colmap_sfm, evaluate_against, require_pycolmap
from heteronav.progress import ProgressHook

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def run_sfm(image_dir, out_dir, *, calib=None, pair: str | None = None, rng=0, refine_intrinsics: bool = True,
            progress: ProgressHook | None = None) -> dict:
    """Reconstruct a folder of images; returns the summary dict.

    Two images, or ``pair``: the thesis's two-view SfM (the faithful baseline). More: COLMAP's
    incremental mapper (:func:`heteronav.perception.sfm_multiview.colmap_sfm`, the ``sfm`` extra)
    started from the given intrinsics, with every view's registration status in ``cameras.json``
    and ``summary.json``. ``refine_intrinsics`` (default True, pycolmap's default) lets its bundle
    adjustments refine the focal length; False holds K as given. ``cameras.json`` holds each view's
    K as COLMAP left it and the given one (``K_given``).

    JPEGs: without ``calib`` the intrinsics come from each image's lens EXIF
    (:func:`heteronav.io.exif.focal_px_from_tags`) when every image has them; when every image has
    an EXIF GPS position, the multi-view model is moved onto those centres (local ENU metres at the
    first image) by a similarity, and the summary says ``georeferenced``.

    Raises
    ------
    MissingExtraError
        For more than two images without pycolmap (checked before any image is read).
    """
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
        chosen = names
    if len(chosen) > 2:
        require_pycolmap()
    imgs = [read_image(d / n, "image") for n in chosen]
    truth = None
    tags = _jpeg_tags(d, chosen)
    if calib is None and tags is not None and (ks := _exif_Ks(tags, imgs, chosen)) is not None:
        Ks, source = ks
    elif calib is None:
        h, w = imgs[0].shape[:2]
        f = 1.2 * max(w, h)  # no calibration: a 45-degree guess, stated in the summary
        Ks = [np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])] * len(chosen)
        source = "guess (focal = 1.2 x image size)"
    elif Path(calib).suffix == ".json":
        from heteronav.io.atomic import read_text_file

        text = read_text_file(calib, "--calib")  # a FIFO or device is refused, never read
        try:
            K = np.asarray(json.loads(text)["K"], float)
        except (OSError, UnicodeDecodeError, KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise InputError(f"--calib: cannot read K from {str(calib)!r} ({exc})") from None
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"--calib: K in {str(calib)!r} must be a finite 3 x 3 matrix with fx, fy > 0")
        Ks, source = [K] * len(chosen), str(calib)
    else:
        par = read_temple_par(calib)
        missing = [n for n in chosen if n not in par]
        if missing:
            raise InputError(f"--calib: {Path(calib).name} has no entry for {missing}")
        Ks = [par[n][0] for n in chosen]
        truth = [par[n] for n in chosen]
        source = str(calib)
    ensure_output_dir(out_dir, "--out")  # before the reconstruction
    if len(chosen) > 2:
        return _run_multiview(d, chosen, Ks, source, truth, out_dir, rng, progress, _gps_centres(tags),
                              refine_intrinsics)
    r = two_view(imgs[0], imgs[1], Ks[0], Ks[1], rng=rng)
    summary = {"method": "two-view", "images": chosen, "calibration": source, "matches": r.n_matches, "inliers": r.n_inliers,
               "points": len(r.points), "reproj_before_px": r.reproj_before_px, "reproj_after_px": r.reproj_after_px,
               "frame": "camera 0 = world, baseline = 1 (scale unknown)"}
    if truth is not None:
        Rt, tt = relative_pose(truth[0][1], truth[0][2], truth[1][1], truth[1][2])
        summary.update(rot_err_deg=rotation_error_deg(r.R, Rt), dir_err_deg=direction_error_deg(r.t, tt))
    cameras = {"convention": "x_cam = R X + t (camera_from_world); world = camera 0",
               "cameras": [{"image": chosen[0], "K": Ks[0].tolist(), "R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0]},
                           {"image": chosen[1], "K": Ks[1].tolist(), "R": r.R.tolist(), "t": r.t.tolist()}]}
    return _write_outputs(out_dir, cameras, r.points, r.colours, summary)


def _write_outputs(out_dir, cameras: dict, points: np.ndarray, colours, summary: dict) -> dict:
    """cameras.json, points.ply and summary.json, all or none; returns ``summary``."""
    with atomic_dir(out_dir, "--out") as stage:
        write_json(stage / "cameras.json", cameras)
        write_text(stage / "points.ply", ply_text(points, colours))
        write_json(stage / "summary.json", summary)
    return summary


def _jpeg_tags(d: Path, names: list[str]):
    """EXIF/XMP tags of every image when all are JPEGs with a GPS position, else None."""
    from heteronav.io.exif import read_image_tags

    if not all(Path(n).suffix.lower() in (".jpg", ".jpeg") for n in names):
        return None
    try:
        return [read_image_tags(d / n) for n in names]
    except InputError:
        return None


def _exif_Ks(tags, imgs, names):
    """Per-image K from the lens EXIF (principal point at the centre), or None when a tag is missing."""
    from heteronav.io.exif import focal_px_from_tags

    Ks, rules = [], set()
    for t, im, n in zip(tags, imgs, names):
        h, w = im.shape[:2]
        try:
            f, rule = focal_px_from_tags(t, w, h, n)
        except InputError:
            return None
        rules.add(rule)
        Ks.append(np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]]))
    return Ks, "EXIF: " + ", ".join(sorted(rules))


def _gps_centres(tags):
    """(V, 3) local ENU centres [m] at the first image from EXIF GPS, or None."""
    from heteronav.geometry.geodesy import enu_from_geodetic

    if tags is None:
        return None
    llh = np.array([[t.lat_deg, t.lon_deg, t.gps_alt_m if np.isfinite(t.gps_alt_m) else 0.0] for t in tags])
    return enu_from_geodetic(llh, llh[0])


def _run_multiview(image_dir, names, Ks, source, truth, out_dir, rng, progress, centres=None,
                   refine_intrinsics: bool = True) -> dict:
    from heteronav.perception.sfm_multiview import ColmapConfig

    r = colmap_sfm(image_dir, names, np.array(Ks), centres=centres, rng=rng, progress=progress,
                   config=ColmapConfig(refine_intrinsics=refine_intrinsics))
    how = "focal length refined, pycolmap's default" if refine_intrinsics else "intrinsics fixed"
    summary = {"method": "colmap", "engine": f"pycolmap (COLMAP incremental mapper, {how})",
               "refine_intrinsics": bool(refine_intrinsics), "cameras": r.n_cameras,
               "images": names, "calibration": source,
               "registered": int(r.registered.sum()), "views": len(names), "verified_pairs": r.n_verified_pairs,
               "models": r.n_models, "points": len(r.points), "observations": r.n_observations,
               "reproj_px": r.reproj_px,
               "status": {n: {"registered": s.registered, "reason": s.reason, "points": s.n_points,
                              "reproj_px": None if not s.registered else s.reproj_px}
                          for n, s in zip(names, r.status)},
               "georeferenced": r.georeferenced,
               "frame": ("local ENU metres at the first image (similarity to the EXIF GPS centres)" if r.georeferenced
                         else "COLMAP's world (similarity unknown)") + "; the largest model when it split"}
    if truth is not None:
        e = evaluate_against(r, np.array([tr[1] for tr in truth]), np.array([tr[2] for tr in truth]))
        summary["against_calibration"] = {
            "alignment": "Umeyama similarity of the camera centres; rotations after the best world rotation",
            "centre_err_mean": e["centre_err_mean"], "centre_err_max": e["centre_err_max"],
            "rot_err_deg_mean": e["rot_err_deg_mean"], "rot_err_deg_max": e["rot_err_deg_max"],
            "units": "calibration units (templeSR: metres)"}
    cams = []
    K_used = r.Ks if r.Ks is not None else np.array(Ks)
    for n, K, K0, s, R, t in zip(names, K_used, Ks, r.status, r.R, r.t):
        c = {"image": n, "K": np.asarray(K).tolist(), "K_given": np.asarray(K0).tolist(), "registered": s.registered,
             "reason": s.reason}
        if s.registered:
            c.update(R=R.tolist(), t=t.tolist())
        cams.append(c)
    cameras = {"convention": "x_cam = R X + t (camera_from_world); world: " + summary["frame"], "cameras": cams}
    return _write_outputs(out_dir, cameras, r.points, r.colours, summary)


__all__ = ["run_sfm"]
