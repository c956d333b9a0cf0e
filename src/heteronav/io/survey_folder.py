"""The survey folder: heteronav's exchange format for a flight, read and written in one place.

Three layouts are read, in this order of detection:

1. **heteronav survey folder** (what ``heteronav survey`` and ``heteronav mission --scene`` write)::

       images/<name>              the shots (PNG or JPEG, RGB)
       telemetry.csv              one row per shot (see :mod:`heteronav.io.telemetry`)
       camera.json                the shots' intrinsics (:meth:`Camera.to_dict`)
       team.json                  optional: what the team states about its robots and sensors
                                  (marker, UGV body, goal, hazard rules, sensor sigmas, home;
                                  ``ground_level``: true when the area's ground is level on the whole;
                                  ``gcp_sigma_m``: the ground control's survey error)
       gcp_list.txt               optional: ground control points, OpenDroneMap's format
                                  (:mod:`heteronav.io.gcp`; read by the single-camera terrain)
       stereo/rig.json            optional: rig stereo pairs (``pairs[].name``, ``left_shot``,
                                  ``baseline_m``, ``right_shot`` null for a rig pair), with
                                  ``stereo/<name>_left.png`` and ``_right.png``
       truth/                     optional: the simulator's truth, read only for scoring

2. **images with a telemetry CSV**: image files at the folder's top level plus one ``*.csv`` with
   either heteronav's columns or ``image, lat_deg, lon_deg, alt_m, roll_deg, pitch_deg,
   heading_deg`` (compass heading, 0 = north, clockwise; ``alt_m`` above the ground). The camera
   comes from ``camera.json`` when present, else from the images' EXIF.

3. **geotagged JPEGs**: EXIF GPS plus senseFly/DJI XMP attitude (see :mod:`heteronav.io.exif`).

Reading checks the folder before any long work: every image named by the telemetry exists and
stays inside the folder, every image has a telemetry row, the camera matches every image's size
(read from the file headers, nothing decoded), and every shot's ground footprint overlaps
another's. Each failure is an :class:`~heteronav.errors.InputError` naming the file and the row.
Images are decoded only when :meth:`SurveyFolder.image` asks for one, so a large survey is never
held in memory.
"""

from __future__ import annotations

import csv
import io
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.io.telemetry import TELEMETRY_COLUMNS, Telemetry, read_telemetry_csv, telemetry_csv

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
JPEG_SUFFIXES = (".jpg", ".jpeg")
#: Real images are decoded at most this wide by default [px] (the camera is scaled to match).
MAX_REAL_WIDTH_PX = 1200
#: Columns of the lat/lon telemetry CSV.
LATLON_COLUMNS = ("image", "lat_deg", "lon_deg", "alt_m", "roll_deg", "pitch_deg", "heading_deg")
TEAM_FILE = "team.json"


@dataclass(frozen=True)
class RigPair:
    """A rectified rig stereo pair of a survey folder.

    ``left_shot`` names the survey shot whose telemetry gives the left camera's pose; the right
    camera sits ``baseline_m`` along the left camera's +x axis. Convention: left pixel (u, v)
    matches right pixel (u - d, v), ``d = focal_px * baseline_m / Z``.
    """

    name: str
    left_image: Path
    right_image: Path
    left_shot: str
    baseline_m: float
    focal_px: float


@dataclass(frozen=True)
class SurveyFolder:
    """A flight as the pipeline sees it: shots, telemetry, cameras, optional rig pairs.

    Attributes
    ----------
    root : Path
    kind : str
        ``"folder"`` (heteronav layout), ``"csv"`` (images + telemetry CSV) or ``"jpeg"``.
    telemetry : tuple of Telemetry
        One record per shot, in flight order (world ENU metres, radians).
    cameras : tuple of Camera
        The intrinsics each shot is decoded with (scaled for downsized real images).
    image_paths : tuple of Path
    pairs : tuple of RigPair
        Rig stereo pairs (empty without a rig).
    team : dict
        ``team.json``'s content (empty without one).
    truth_dir : Path or None
        ``truth/`` when the folder holds a simulator's truth. The pipeline never reads it.
    home_llh : (3,) ndarray or None
        Geodetic origin of the local frame (lat, lon [deg], ellipsoid height [m]) when the
        telemetry came from geodetic coordinates.
    """

    root: Path
    kind: str
    telemetry: tuple[Telemetry, ...]
    cameras: tuple[Camera, ...]
    image_paths: tuple[Path, ...]
    pairs: tuple[RigPair, ...] = ()
    team: dict = field(default_factory=dict)
    truth_dir: Path | None = None
    home_llh: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.telemetry)

    @property
    def names(self) -> list[str]:
        return [t.image for t in self.telemetry]

    def image(self, i: int) -> np.ndarray:
        """Shot ``i`` decoded as (H, W, 3) uint8 RGB, at the size of ``cameras[i]``."""
        import cv2

        from heteronav.io.atomic import read_image

        cam = self.cameras[i]
        img = read_image(self.image_paths[i], "image")
        if img.shape[1] != cam.width or img.shape[0] != cam.height:
            img = cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        return img

    def pair_images(self, pair: RigPair) -> tuple[np.ndarray, np.ndarray]:
        """The left and right images of a rig pair, RGB uint8."""
        from heteronav.io.atomic import read_image

        return read_image(pair.left_image, "left"), read_image(pair.right_image, "right")


# --- image headers ------------------------------------------------------------------------------

def image_size(path) -> tuple[int, int]:
    """(width, height) of a PNG or JPEG from its header, without decoding the pixels.

    Other formats fall back to decoding. Raises :class:`InputError` naming the file when the
    header is damaged.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(32)
            if head.startswith(b"\x89PNG\r\n\x1a\n") and head[12:16] == b"IHDR":
                w, h = struct.unpack(">II", head[16:24])
                return int(w), int(h)
            if head.startswith(b"\xff\xd8"):
                fh.seek(2)
                return _jpeg_size(fh, p)
    except OSError as exc:
        raise InputError(f"image: cannot read {p.name!r} ({exc.strerror or exc})") from None
    from heteronav.io.atomic import read_image

    img = read_image(p, "image")
    return img.shape[1], img.shape[0]


def _jpeg_size(fh, p: Path) -> tuple[int, int]:
    sof = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
    for _ in range(10000):
        b = fh.read(1)
        while b and b != b"\xff":
            b = fh.read(1)
        while b == b"\xff":
            b = fh.read(1)
        if not b:
            break
        marker = b[0]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            continue
        raw = fh.read(2)
        if len(raw) < 2:
            break
        (length,) = struct.unpack(">H", raw)
        if marker in sof:
            data = fh.read(5)
            if len(data) < 5:
                break
            h, w = struct.unpack(">HH", data[1:5])
            return int(w), int(h)
        fh.seek(length - 2, 1)
    raise InputError(f"image: {p.name!r} is a damaged JPEG (no frame header)")


# --- reading ------------------------------------------------------------------------------------

def _inside(root: Path, name: str, what: str) -> Path:
    """``root / name``, refusing names that leave ``root`` (``..``, absolute paths, links out)."""
    if not name or Path(name).is_absolute() or any(part == ".." for part in Path(name).parts):
        raise InputError(f"{what}: image name {name!r} must be a plain name inside the folder")
    p = root / name
    try:
        if not p.resolve().is_relative_to(root.resolve()):
            raise InputError(f"{what}: image {name!r} resolves outside {str(root)!r}")
    except OSError as exc:
        raise InputError(f"{what}: cannot resolve {name!r} ({exc})") from None
    return p


def _read_json(p: Path, what: str) -> dict:
    from heteronav.io.atomic import read_text_file

    try:
        data = json.loads(read_text_file(p, what))  # a FIFO or device is refused, never read
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{what}: cannot read {p.name} ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    if not isinstance(data, dict):
        raise InputError(f"{what}: {p.name} must hold a JSON object")
    return data


def read_camera_file(path) -> Camera:
    """A :class:`Camera` from a ``camera.json`` file (:meth:`Camera.to_dict` layout).

    Raises
    ------
    InputError
        Naming the file, if it is missing, not JSON, or not a valid camera (NaN or non-positive
        focal length, wrong matrix shape, ...).
    """
    p = Path(path)
    data = _read_json(p, "camera.json")
    try:
        cam = Camera.from_dict(data)
    except InputError as exc:
        raise InputError(f"camera.json: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"camera.json: not a camera ({type(exc).__name__}: {exc})") from None
    K = np.asarray(cam.K, float)
    if not np.all(np.isfinite(K)) or not np.all(np.isfinite(cam.dist)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError("camera.json: K and dist must be finite with positive focal lengths")
    return cam


def _images_at(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def read_survey_folder(path, *, camera_file=None, max_width_px: int = MAX_REAL_WIDTH_PX,
                       check_overlap: bool = True) -> SurveyFolder:
    """Read and check a survey folder in any of the three layouts (see the module docstring).

    Parameters
    ----------
    path : path-like
        The folder.
    camera_file : path-like, optional
        A ``camera.json`` that overrides the folder's camera and the EXIF intrinsics.
    max_width_px : int
        Real (EXIF or CSV) images wider than this are decoded downscaled to it.
    check_overlap : bool
        Require every shot's ground footprint to overlap another shot's (surveys of two or more shots).

    Returns
    -------
    SurveyFolder

    Raises
    ------
    InputError
        Naming the file and row, for a missing or inconsistent part.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"survey: no such directory {str(root)!r}")
    cam_override = read_camera_file(camera_file) if camera_file is not None else None
    team = _read_json(root / TEAM_FILE, TEAM_FILE) if (root / TEAM_FILE).is_file() else {}
    if (root / "telemetry.csv").is_file() and (root / "images").is_dir():
        sf = _read_heteronav_folder(root, cam_override, team)
    else:
        csvs = sorted(p for p in root.iterdir() if p.suffix.lower() == ".csv" and p.is_file())
        if csvs:
            if len(csvs) > 1:
                raise InputError(f"survey: {str(root)!r} holds {len(csvs)} CSV files; keep one telemetry CSV")
            sf = _read_csv_folder(root, csvs[0], cam_override, team, max_width_px)
        else:
            sf = _read_jpeg_folder(root, cam_override, team, max_width_px)
    for i, rec in enumerate(sf.telemetry):
        if rec.z_m <= 0:
            raise InputError(f"telemetry row {i + 1} ({rec.image}): z_m = {rec.z_m} m; the camera must fly above "
                             "the ground (z > 0)")
    if check_overlap and len(sf) > 1:
        check_footprints_overlap(sf)
    return sf


def _read_heteronav_folder(root: Path, cam_override: Camera | None, team: dict) -> SurveyFolder:
    records = read_telemetry_csv(root / "telemetry.csv")
    camera = cam_override or read_camera_file(root / "camera.json")
    images_dir = root / "images"
    paths = []
    for line, r in enumerate(records, start=2):
        p = _inside(images_dir, r.image, f"telemetry.csv line {line}")
        if not p.is_file():
            raise InputError(f"telemetry.csv line {line}: image {r.image!r} is not in images/")
        paths.append(p)
    _check_unique(records, "telemetry.csv")
    named = {p.name for p in paths}
    extra = [p.name for p in _images_at(images_dir) if p.name not in named]
    if extra:
        raise InputError(f"images/{extra[0]}: no telemetry row in telemetry.csv"
                         + (f" ({len(extra) - 1} more images lack one)" if len(extra) > 1 else ""))
    for line, p in enumerate(paths, start=2):
        w, h = image_size(p)
        if (w, h) != (camera.width, camera.height):
            raise InputError(f"camera.json: says {camera.width}x{camera.height} px but images/{p.name} "
                             f"(telemetry.csv line {line}) is {w}x{h}")
    pairs = _read_rig(root, camera, {r.image for r in records})
    truth = root / "truth"
    return SurveyFolder(root, "folder", tuple(records), tuple(camera for _ in records), tuple(paths), pairs, team,
                        truth if truth.is_dir() else None)


def _check_unique(records, what: str) -> None:
    seen: dict[str, int] = {}
    for line, r in enumerate(records, start=2):
        if r.image in seen:
            raise InputError(f"{what} line {line}: image {r.image!r} already has a row (line {seen[r.image]})")
        seen[r.image] = line


def _read_rig(root: Path, camera: Camera, shots: set[str]) -> tuple[RigPair, ...]:
    rig_file = root / "stereo" / "rig.json"
    if not rig_file.is_file():
        return ()
    rig = _read_json(rig_file, "stereo/rig.json")
    try:
        focal = float(rig["focal_px"])
        entries = list(rig["pairs"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"stereo/rig.json: lacks focal_px or pairs ({type(exc).__name__}: {exc})") from None
    if not np.isfinite(focal) or focal <= 0:
        raise InputError(f"stereo/rig.json: focal_px must be a positive number, got {focal}")
    out = []
    for k, e in enumerate(entries):
        where = f"stereo/rig.json pairs[{k}]"
        try:
            name, left, b, right = str(e["name"]), str(e["left_shot"]), float(e["baseline_m"]), e.get("right_shot")
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{where}: malformed ({type(exc).__name__}: {exc})") from None
        if right is not None:
            continue  # a consecutive-shot pair: motion stereo, not the rig
        if not np.isfinite(b) or b <= 0:
            raise InputError(f"{where}: baseline_m must be a positive number, got {b}")
        if left not in shots:
            raise InputError(f"{where}: left_shot {left!r} has no telemetry row")
        lp = _inside(root / "stereo", f"{name}_left.png", where)
        rp = _inside(root / "stereo", f"{name}_right.png", where)
        for p in (lp, rp):
            if not p.is_file():
                raise InputError(f"{where}: stereo/{p.name} is missing")
        out.append(RigPair(name, lp, rp, left, b, focal))
    return tuple(out)


def _read_csv_folder(root: Path, csv_path: Path, cam_override: Camera | None, team: dict,
                     max_width_px: int) -> SurveyFolder:
    try:
        text = csv_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{csv_path.name}: cannot read ({type(exc).__name__}: {exc})") from None
    header = next(csv.reader(io.StringIO(text)), [])
    home = None
    if all(c in header for c in TELEMETRY_COLUMNS):
        records = read_telemetry_csv(csv_path)
    elif all(c in header for c in LATLON_COLUMNS):
        records, home = _read_latlon_csv(csv_path.name, text, team)
    else:
        raise InputError(f"{csv_path.name}: expected the columns {', '.join(TELEMETRY_COLUMNS)} or "
                         f"{', '.join(LATLON_COLUMNS)}")
    _check_unique(records, csv_path.name)
    paths = []
    for line, r in enumerate(records, start=2):
        p = _inside(root, r.image, f"{csv_path.name} line {line}")
        if not p.is_file():
            raise InputError(f"{csv_path.name} line {line}: image {r.image!r} is not in the folder")
        paths.append(p)
    named = {p.name for p in paths}
    extra = [p.name for p in _images_at(root) if p.name not in named]
    if extra:
        raise InputError(f"{extra[0]}: no telemetry row in {csv_path.name}")
    if cam_override is None and (root / "camera.json").is_file():
        cam_override = read_camera_file(root / "camera.json")
    cameras = _cameras_for(paths, cam_override, max_width_px)
    return SurveyFolder(root, "csv", tuple(records), cameras, tuple(paths), (), team, None, home)


def _read_latlon_csv(name: str, text: str, team: dict):
    from heteronav.geometry.geodesy import enu_from_geodetic

    rows = []
    for line, row in enumerate(csv.DictReader(io.StringIO(text, newline="")), start=2):
        vals = []
        for col in LATLON_COLUMNS[1:]:
            try:
                v = float(row[col])
            except (TypeError, ValueError):
                raise InputError(f"{name}: line {line}, column {col}: not a number ({row[col]!r})") from None
            if not np.isfinite(v):
                raise InputError(f"{name}: line {line}, column {col}: {row[col]} is not finite")
            vals.append(v)
        lat, lon, alt, roll, pitch, heading = vals
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise InputError(f"{name}: line {line}: latitude/longitude ({lat}, {lon}) out of range")
        if alt <= 0:
            raise InputError(f"{name}: line {line}, column alt_m: the height above the ground must be positive")
        t = float(row["t_s"]) if row.get("t_s") not in (None, "") else float(line - 2)
        rows.append((row["image"], t, lat, lon, alt, roll, pitch, heading))
    if not rows:
        raise InputError(f"{name}: no records")
    h = team.get("home")
    home = np.array([h["lat_deg"], h["lon_deg"], h.get("height_m", 0.0)], float) if isinstance(h, dict) \
        else np.array([rows[0][2], rows[0][3], 0.0])
    enu = enu_from_geodetic(np.array([[r[2], r[3], home[2]] for r in rows]), home)
    recs = []
    for k, (img, t, _, _, alt, roll, pitch, heading) in enumerate(rows):
        yaw = np.deg2rad(90.0 - heading)
        recs.append(Telemetry(t, float(enu[k, 0]), float(enu[k, 1]), alt, np.deg2rad(roll), np.deg2rad(pitch),
                              float(np.arctan2(np.sin(yaw), np.cos(yaw))), img))
    return recs, home


def _cameras_for(paths: list[Path], cam_override: Camera | None, max_width_px: int) -> tuple[Camera, ...]:
    """One camera per image: the override scaled to each image's decoded size, or the EXIF one."""
    cams = []
    for p in paths:
        w, h = image_size(p)
        if cam_override is not None:
            if (w, h) != (cam_override.width, cam_override.height):
                raise InputError(f"camera.json: says {cam_override.width}x{cam_override.height} px but "
                                 f"{p.name} is {w}x{h}")
            cam = cam_override
        else:
            cam = _exif_camera(p, w, h)
        if cam.width > max_width_px:
            s = max_width_px / cam.width
            cam = cam.with_size(int(round(cam.width * s)), int(round(cam.height * s)))
        cams.append(cam)
    return tuple(cams)


def _exif_camera(p: Path, w: int, h: int) -> Camera:
    from heteronav.io.exif import focal_px_from_tags, read_image_tags

    # focal-plane resolution, else the 35 mm equivalent, else the sensor table; else a named error
    fpx, _ = focal_px_from_tags(read_image_tags(p), w, h, p.name)
    return Camera(w, h, np.array([[fpx, 0, (w - 1) / 2], [0, fpx, (h - 1) / 2], [0, 0, 1.0]]), np.zeros(5))


def _read_jpeg_folder(root: Path, cam_override: Camera | None, team: dict, max_width_px: int) -> SurveyFolder:
    from heteronav.io.exif import read_image_tags, telemetry_from_tags

    files = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in JPEG_SUFFIXES)
    if not files:
        raise InputError(f"survey: {str(root)!r} has no telemetry.csv with images/, no telemetry CSV and no JPEG images")
    tags = [read_image_tags(f) for f in files]
    records = telemetry_from_tags(tags, [f.name for f in files])
    t0 = tags[0]
    alt0 = t0.gps_alt_m if np.isfinite(t0.gps_alt_m) else 0.0
    home = np.array([t0.lat_deg, t0.lon_deg, alt0 - t0.height_agl_m])
    cameras = _cameras_for(files, cam_override, max_width_px)
    return SurveyFolder(root, "jpeg", tuple(records), cameras, tuple(files), (), team, None, home)


# --- footprints ---------------------------------------------------------------------------------

def ground_footprint(camera: Camera, rec, ground_z_m: float = 0.0) -> np.ndarray | None:
    """(4, 2) ground corners [m, world ENU] of a shot's image on the plane ``z = ground_z_m``, or
    ``None`` when a corner ray does not reach the ground (a shot tilted to the horizon). ``rec`` is a
    :class:`Telemetry` record or a world-from-camera :class:`Pose`."""
    from heteronav.geometry.camera import normalized_rays

    uv = np.array([[0, 0], [camera.width - 1, 0], [camera.width - 1, camera.height - 1], [0, camera.height - 1]], float)
    rays = normalized_rays(camera.K, np.zeros(5), uv)
    pose = rec.world_from_camera() if isinstance(rec, Telemetry) else rec
    d = rays @ pose.rotation.T
    if np.any(d[:, 2] >= -1e-6):
        return None
    s = (ground_z_m - pose.translation[2]) / d[:, 2]
    return pose.translation[None, :2] + s[:, None] * d[:, :2]


def check_footprints_overlap(sf: SurveyFolder) -> None:
    """Require every shot's ground footprint to overlap at least one other shot's.

    Raises
    ------
    InputError
        Naming the telemetry row of the first shot that overlaps no other.
    """
    import cv2

    polys = []
    for i, rec in enumerate(sf.telemetry):
        fp = ground_footprint(sf.cameras[i], rec)
        if fp is None:
            raise InputError(f"telemetry row {i + 1} ({rec.image}): the camera does not look at the ground")
        polys.append(fp.astype(np.float32))
    boxes = np.array([[p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()] for p in polys])
    for i in range(len(polys)):
        cand = np.flatnonzero((boxes[:, 0] < boxes[i, 1]) & (boxes[:, 1] > boxes[i, 0])
                              & (boxes[:, 2] < boxes[i, 3]) & (boxes[:, 3] > boxes[i, 2]))
        ok = False
        for j in cand:
            if j == i:
                continue
            area, _ = cv2.intersectConvexConvex(polys[i], polys[j])
            if area > 0:
                ok = True
                break
        if not ok:
            raise InputError(f"telemetry row {i + 1} ({sf.telemetry[i].image}): its footprint overlaps no other shot")


# --- writing ------------------------------------------------------------------------------------

def write_survey_files(stage: Path, telemetry, camera: Camera, team: dict | None = None) -> None:
    """Write ``telemetry.csv``, ``camera.json`` and (given) ``team.json`` into a survey folder being
    staged (the images are written by the caller as they are rendered)."""
    from heteronav.io.atomic import write_json, write_text

    write_text(stage / "telemetry.csv", telemetry_csv(list(telemetry)))
    write_json(stage / "camera.json", camera.to_dict())
    if team is not None:
        write_json(stage / TEAM_FILE, team)


def stated_level_ground(team: dict) -> bool:
    """``team.json``'s ``ground_level``: the team states that the ground of the area is level on the
    whole (a lab floor), a prior the single-camera terrain may use
    (:attr:`heteronav.mapping.motion_stereo.MotionStereoConfig.level_ground`). False when absent."""
    v = (team or {}).get("ground_level", False)
    if not isinstance(v, bool):
        raise InputError(f"team.json: ground_level: expected true or false, got {v!r}")
    return v


def without_truth(sf: SurveyFolder) -> SurveyFolder:
    """The same survey as the pipeline may see it: the truth folder forgotten."""
    import dataclasses

    return dataclasses.replace(sf, truth_dir=None)


__all__ = ["IMAGE_SUFFIXES", "LATLON_COLUMNS", "MAX_REAL_WIDTH_PX", "RigPair", "SurveyFolder", "TEAM_FILE",
           "check_footprints_overlap", "ground_footprint", "image_size", "read_camera_file", "read_survey_folder",
           "stated_level_ground", "without_truth", "write_survey_files"]
