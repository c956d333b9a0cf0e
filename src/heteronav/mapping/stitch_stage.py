"""The stitching stage: load a survey folder, stitch, evaluate against the truth, write outputs.

A survey folder is either the simulator's (``images/``, ``telemetry.csv``, ``camera.json``, and
``truth/`` for evaluation) or a folder of real JPEGs whose EXIF/XMP tags give the telemetry (see
:mod:`heteronav.io.exif`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.grid import GridSpec
from heteronav.io.arrays import read_npy
from heteronav.io.atomic import atomic_dir, ensure_output_dir, read_image, read_text_file, write_bytes, write_json
from heteronav.mapping.evaluate import FIELD_TOLERANCE_M, LAB_TOLERANCE_M, flat_ground_points, registration_errors
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.stitch import Mosaic, stitch
from heteronav.progress import ProgressHook

JPEG_SUFFIXES = (".jpg", ".jpeg")
#: Real images are downscaled to at most this width before stitching [px].
MAX_REAL_WIDTH_PX = 1200
#: Scenes at least this wide use the field success tolerance [m].
FIELD_SCALE_WIDTH_M = 10.0
#: Default stated error of real (consumer GNSS + IMU) telemetry.
REAL_TELEMETRY_SIGMA = TelemetrySigma(gps_sigma_m=3.0, altitude_sigma_m=2.0, attitude_sigma_deg=3.0)


@dataclass(frozen=True)
class Survey:
    """Frames of a survey folder, with the truth when it is a simulated one."""

    frames: list[Frame]
    sigma: TelemetrySigma
    kind: str  # "sim" or "jpeg"
    truth_poses: list | None = None
    truth_dir: Path | None = None


def read_camera_json(folder) -> Camera:
    """The camera of a simulator survey folder (``camera.json``).

    Raises
    ------
    InputError
        Naming ``survey_dir``, if the file is missing, not UTF-8 JSON, or not a camera.
    """
    text = read_text_file(Path(folder) / "camera.json", "survey_dir: camera.json")  # a FIFO is never read
    try:
        return Camera.from_dict(json.loads(text))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"survey_dir: cannot read camera.json ({type(exc).__name__}: {exc})") from None


def read_scene_json(truth_dir) -> dict:
    """The simulator's ``truth/scene.json`` of a survey folder.

    Raises
    ------
    InputError
        Naming ``survey_dir``, if it is missing, not UTF-8 JSON, or not an object with a ``grid``.
    """
    try:
        info = json.loads((Path(truth_dir) / "scene.json").read_text(encoding="utf-8"))
        GridSpec.from_dict(info["grid"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"survey_dir: cannot read truth/scene.json ({type(exc).__name__}: {exc})") from None
    _check_obstacles(info.get("obstacles", []))
    return info


def _check_obstacles(obstacles) -> None:
    """Each obstacle of ``scene.json``: a ``kind``, finite ``x_m``, ``y_m``, ``height_m`` and a
    ``size_m`` of two finite numbers > 0 (the readers use them without further checks)."""
    where = "survey_dir: truth/scene.json"
    if not isinstance(obstacles, list):
        raise InputError(f"{where}: 'obstacles' must be a list")
    for k, o in enumerate(obstacles):
        if not isinstance(o, dict) or not isinstance(o.get("kind"), str):
            raise InputError(f"{where}: obstacle {k} must be an object with a 'kind'")
        size = o.get("size_m")
        if (not isinstance(size, list) or len(size) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0
                           for v in size)):
            raise InputError(f"{where}: obstacle {k} ({o['kind']}): 'size_m' must be two numbers > 0, got {size!r}")
        for key in ("x_m", "y_m", "height_m"):
            v = o.get(key)
            if key in o and not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)):
                raise InputError(f"{where}: obstacle {k} ({o['kind']}): '{key}' must be a finite number, got {v!r}")
        for key in ("x_m", "y_m"):
            if key not in o:
                raise InputError(f"{where}: obstacle {k} ({o['kind']}): missing '{key}'")


@dataclass(frozen=True)
class Truth:
    """The truth arrays of a simulated survey (see :func:`load_truth`)."""

    info: dict
    grid: GridSpec
    surface: np.ndarray
    elevation: np.ndarray
    hazard: np.ndarray


def load_truth(truth_dir) -> Truth:
    """scene.json, surface.npy, elevation.npy and hazard.png of a survey's ``truth/`` folder.

    Raises
    ------
    InputError
        Naming the file that is missing or unreadable.
    """
    t = Path(truth_dir)
    info = read_scene_json(t)
    grid = GridSpec.from_dict(info["grid"])
    arrays = {}
    for name in ("surface", "elevation"):
        a = read_npy(t / f"{name}.npy", f"truth/{name}.npy", ndim=2)  # sizes checked first
        if a.dtype.kind not in "fiu":
            raise InputError(f"truth/{name}.npy: array of {a.dtype} in {str(t / f'{name}.npy')!r}, expected numbers")
        if a.shape != grid.shape:
            raise InputError(f"truth/{name}.npy: array of shape {a.shape} in {str(t / f'{name}.npy')!r} does not "
                             f"match the grid of truth/scene.json {grid.shape}")
        if not np.isfinite(a).all():
            raise InputError(f"truth/{name}.npy: {int((~np.isfinite(a)).sum())} values of "
                             f"{str(t / f'{name}.npy')!r} are NaN or infinite")
        arrays[name] = a
    hazard = read_image(t / "hazard.png", "truth/hazard.png", grey=True, max_pixels=grid.rows * grid.cols) > 127
    if hazard.shape != grid.shape:
        raise InputError(f"truth/hazard.png: image of {hazard.shape[1]} x {hazard.shape[0]} px in "
                         f"{str(t / 'hazard.png')!r} does not match the grid of truth/scene.json "
                         f"({grid.cols} x {grid.rows} cells)")
    return Truth(info, grid, arrays["surface"], arrays["elevation"], hazard)


def load_sim_survey(path) -> Survey:
    """Frames of a simulator survey folder, read through :func:`heteronav.io.survey_folder.read_survey_folder`.

    The frames are lazy (:class:`~heteronav.mapping.frames.ImageSource`: a path, the size, and the
    distortion to undo): nothing is decoded here, and the stitcher decodes each image where it
    needs it. The stated telemetry sigmas come from ``team.json``, never from the truth; the
    truth poses (``truth/poses.csv``) are read only for ``--eval``.
    """
    from heteronav.io.survey_folder import read_survey_folder
    from heteronav.io.telemetry import read_telemetry_csv
    from heteronav.mapping.frames import ImageSource

    path = Path(path)
    sf = read_survey_folder(path, check_overlap=False)  # rows, images, sizes, names inside the folder: checked first
    frames = []
    for i, r in enumerate(sf.telemetry):
        cam = sf.cameras[i]
        ideal = Camera(cam.width, cam.height, cam.K, np.zeros(5))
        src = ImageSource(str(sf.image_paths[i]), cam.width, cam.height, tuple(map(tuple, np.asarray(cam.K, float))),
                          tuple(float(v) for v in np.ravel(cam.dist)))
        frames.append(Frame(None, ideal, r.world_from_camera(), r.image, source=src))
    sigma = TelemetrySigma()
    truth_poses = None
    sensors = sf.team.get("sensors")  # the stated sigmas, never the truth
    if isinstance(sensors, dict) and sensors:
        try:
            sigma = TelemetrySigma(float(sensors["gps_sigma_m"]), float(sensors["altitude_sigma_m"]),
                                   float(sensors["attitude_sigma_deg"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"team.json: malformed sensors ({exc!r})") from None
    scene_json = path / "truth" / "scene.json"
    if scene_json.is_file():
        poses = path / "truth" / "poses.csv"
        if poses.is_file():
            by_name = {t.image: t.world_from_camera() for t in read_telemetry_csv(poses)}
            truth_poses = [by_name.get(r.image) for r in sf.telemetry]
    return Survey(frames, sigma, "sim", truth_poses, path / "truth" if scene_json.is_file() else None)


def _camera_for(camera: Camera, w: int, h: int, name: str) -> Camera:
    """The given camera at an image's real size (same aspect ratio: a resized copy)."""
    if (camera.width, camera.height) == (w, h):
        return camera
    if abs(camera.width / camera.height - w / h) > 0.01 * w / h:
        raise InputError(f"--camera: the camera is {camera.width}x{camera.height} but {name} is {w}x{h} "
                         "(a different aspect ratio)")
    return camera.with_size(w, h)


def load_jpeg_survey(path, max_width_px: int = MAX_REAL_WIDTH_PX, camera: Camera | None = None) -> Survey:
    """Frames of a folder of JPEGs with EXIF GPS and senseFly/DJI XMP attitude (downscaled).

    The intrinsics come from ``camera`` when given (undistorting the images when it has
    distortion), else from each image's lens tags (:func:`heteronav.io.exif.focal_px_from_tags`:
    focal-plane resolution, the 35 mm equivalent, or the sensor table), principal point at the centre.
    """
    from heteronav.io.exif import focal_px_from_tags, read_image_tags, telemetry_from_tags

    path = Path(path)
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in JPEG_SUFFIXES)
    if not files:
        raise InputError(f"survey_dir: {str(path)!r} has neither telemetry.csv nor JPEG images")
    tags = [read_image_tags(f) for f in files]
    records = telemetry_from_tags(tags, [f.name for f in files])
    from heteronav.io.survey_folder import image_size
    from heteronav.mapping.frames import ImageSource

    frames = []
    for f, t, r in zip(files, tags, records):
        if camera is None:
            # EXIF intrinsics, no distortion: a lazy frame (decoded and downscaled where it is needed)
            w, h = image_size(f)
            fpx, _ = focal_px_from_tags(t, w, h, f.name)
            cam = Camera(w, h, np.array([[fpx, 0, (w - 1) / 2], [0, fpx, (h - 1) / 2], [0, 0, 1.0]]), np.zeros(5))
            if w > max_width_px:
                s = max_width_px / w
                cam = cam.with_size(int(round(w * s)), int(round(h * s)))
            frames.append(Frame(None, cam, r.world_from_camera(), f.name,
                                source=ImageSource(str(f), cam.width, cam.height)))
            continue
        img = read_image(f, "image")
        h, w = img.shape[:2]
        if camera is not None:
            cam = _camera_for(camera, w, h, f.name)
            if np.any(cam.dist):
                img = cv2.undistort(img, cam.K, cam.dist)
                cam = Camera(w, h, cam.K, np.zeros(5))
        else:
            fpx, _ = focal_px_from_tags(t, w, h, f.name)
            cam = Camera(w, h, np.array([[fpx, 0, (w - 1) / 2], [0, fpx, (h - 1) / 2], [0, 0, 1.0]]), np.zeros(5))
        if w > max_width_px:
            s = max_width_px / w
            nw, nh = int(round(w * s)), int(round(h * s))
            img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA)
            cam = cam.with_size(nw, nh)
        frames.append(Frame(img, cam, r.world_from_camera(), f.name))
    return Survey(frames, REAL_TELEMETRY_SIGMA, "jpeg")


def load_survey(survey_dir, camera=None) -> Survey:
    """A simulator survey folder or a folder of JPEGs (see the module docstring).

    ``camera`` (a :class:`Camera` or a path to a camera.json) overrides the JPEGs' EXIF intrinsics;
    a simulator folder brings its own camera.json.
    """
    path = Path(survey_dir)
    if not path.is_dir():
        raise InputError(f"survey_dir: no such directory {str(path)!r}")
    if camera is not None and not isinstance(camera, Camera):
        from heteronav.io.survey_folder import read_camera_file

        camera = read_camera_file(camera)
    if (path / "telemetry.csv").is_file():
        if camera is not None:
            raise InputError("--camera: a simulated survey folder brings its own camera.json")
        return load_sim_survey(path)
    return load_jpeg_survey(path, camera=camera)


def _check_evaluable(survey: Survey) -> Truth:
    if survey.truth_dir is None or survey.truth_poses is None or any(p is None for p in survey.truth_poses):
        raise InputError("--eval: the survey has no truth/ folder (only simulated surveys can be evaluated)")
    return load_truth(survey.truth_dir)


def evaluate_mosaic(mosaic: Mosaic, survey: Survey, step_m: float | None = None, truth: Truth | None = None):
    """Registration errors of a mosaic of a simulated survey against its truth folder."""
    truth = truth or _check_evaluable(survey)
    grid, surface, elevation, hazard = truth.grid, truth.surface, truth.elevation, truth.hazard
    width_m = grid.cols * grid.resolution_m
    tol = FIELD_TOLERANCE_M if width_m >= FIELD_SCALE_WIDTH_M else LAB_TOLERANCE_M
    pts = flat_ground_points(surface, elevation, hazard, grid, step_m or width_m / 50)
    return registration_errors(mosaic.frames, survey.truth_poses, [f.camera for f in survey.frames], pts,
                               mosaic.grid.resolution_m, tol, mosaic.registration.seconds)


@dataclass(frozen=True)
class StitchResult:
    out_dir: Path
    placed: int
    frames: int
    seconds: float
    evaluation: dict | None
    summary: str = ""
    flags: dict | None = None


def run_stitch(survey_dir, out_dir, method: str = "hybrid", *, evaluate: bool = False, blend: str = "feather",
               exposure: bool = False, resolution_m: float | None = None, camera=None, rng=0,
               progress: ProgressHook | None = None, executor=None) -> StitchResult:
    """Stitch a survey folder and write ``mosaic.png``, ``mosaic.json`` and (``evaluate``) ``eval.json``.

    ``camera``: a camera.json path (or :class:`Camera`) for JPEG folders whose EXIF has no usable
    focal length. ``executor`` (a :class:`heteronav.parallel.Executor`) runs the per-frame and
    per-pair work; default this process. The frames are read lazily (each image decoded where it
    is needed, then dropped); the features' files are staged in a temporary folder beside
    ``out_dir`` (which a Dask cluster's workers see when they see ``out_dir``), removed afterwards.
    """
    survey = load_survey(survey_dir, camera)
    truth = None
    if evaluate:
        if survey.kind != "sim":
            raise InputError("--eval: only a simulated survey folder (with truth/) can be evaluated")
        truth = _check_evaluable(survey)  # before the stitching, not after it
    ensure_output_dir(out_dir, "--out")
    import tempfile

    parent = Path(out_dir).resolve().parent
    parent.mkdir(parents=True, exist_ok=True)  # atomic_dir publishes there anyway
    with tempfile.TemporaryDirectory(prefix=".heteronav-stitch-", dir=parent) as work:
        mosaic = stitch(survey.frames, method, sigma=survey.sigma, resolution_m=resolution_m, blend=blend,
                        exposure=exposure, rng=rng, progress=progress, executor=executor, work_dir=work, png=True)
    ev = evaluate_mosaic(mosaic, survey, truth=truth).to_dict() if evaluate else None
    with atomic_dir(out_dir, "--out") as stage:
        write_bytes(stage / "mosaic.png", mosaic.png)  # encoded band by band where the bands were blended
        write_json(stage / "mosaic.json", dict(mosaic.to_json(), sigma=survey.sigma.__dict__, source=survey.kind))
        if ev is not None:
            write_json(stage / "eval.json", dict(ev, method=method))
    return StitchResult(Path(out_dir), mosaic.n_placed, len(mosaic.frames), mosaic.seconds, ev,
                        mosaic.summary_line(), mosaic.telemetry_flags)


__all__ = ["Survey", "StitchResult", "evaluate_mosaic", "load_jpeg_survey", "load_sim_survey", "load_survey", "run_stitch"]
