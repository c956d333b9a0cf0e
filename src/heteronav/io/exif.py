"""Telemetry from real JPEGs: EXIF GPS and the senseFly / DJI XMP tags.

No imaging library is needed: the JPEG's APP1 segments are read directly. EXIF is a TIFF structure
(IFD0 -> Exif IFD and GPS IFD); XMP is an XML packet whose tags appear either as elements
(``<sensefly:Heading>30.4</sensefly:Heading>``, ExifTool's style) or as attributes
(``drone-dji:GimbalYawDegree="+30.4"``, DJI's style). Both are accepted.

Angles stay in **degrees** in :class:`ImageTags` (this is the I/O boundary);
:func:`telemetry_from_tags` converts to the project's conventions (ENU metres, Z-Y-X FLU radians).

Attitude conventions of the sources:

- senseFly ``Heading`` is a compass heading (deg clockwise from north); ``PitchAngle`` and
  ``RollAngle`` are aerospace (NED) angles: pitch > 0 nose up, roll > 0 right wing down. The
  Swinglet has no gimbal, so the camera follows the airframe.
- DJI ``GimbalYawDegree``, ``GimbalPitchDegree`` (-90 = straight down) and ``GimbalRollDegree`` give
  the camera's attitude; they are used in preference to the ``Flight*`` (airframe) tags.

Our body frame is FLU with ENU yaw (0 = east, counter-clockwise), so ``yaw = 90 deg - heading``,
``pitch_flu = -pitch_ned`` and ``roll_flu = roll_ned``.

Focal length in pixels (:func:`focal_px_from_tags`), the first of these that the tags allow:

1. ``FocalLength`` [mm] x ``FocalPlaneXResolution`` [px per ``FocalPlaneResolutionUnit``], at the
   EXIF image width, scaled to the real width (resized images);
2. ``FocalLengthIn35mmFilm`` with the **diagonal** convention of CIPA DC-008 (Exif 2.3):
   the equivalent focal length is the one that gives the same diagonal field of view on a
   36 x 24 mm frame, whose diagonal is 43.27 mm, so ``f_px = f35 * hypot(W, H) / 43.27``. The
   36 mm-width rule (``f_px = f35 * W / 36``) agrees only for 3:2 sensors; on a 4:3 sensor it is 4 %
   short. Checked on the Seneca camera (Canon PowerShot ELPH 300 HS, 4.3 mm, advertised as 24 mm
   equivalent): the diagonal rule reproduces its focal-plane focal length within 0.1 %;
3. ``FocalLength`` and the sensor width of the ``Model`` tag in :data:`SENSOR_WIDTH_MM`;
4. otherwise an :class:`~heteronav.errors.InputError` that names the tags tried and says how to
   pass the intrinsics (``--camera camera.json``).

A truncated or damaged EXIF block raises an ``InputError`` naming the file, never a ``struct.error``.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError

_TIFF_TYPES = {1: (1, "B"), 2: (1, "s"), 3: (2, "H"), 4: (4, "I"), 5: (8, "II"), 7: (1, "B"),
               9: (4, "i"), 10: (8, "ii"), 11: (4, "f"), 12: (8, "d")}
_TAG_EXIF_IFD, _TAG_GPS_IFD = 0x8769, 0x8825
_TAG_MAKE, _TAG_MODEL = 0x010F, 0x0110
_TAG_FOCAL_MM, _TAG_WIDTH, _TAG_HEIGHT = 0x920A, 0xA002, 0xA003
_TAG_FP_XRES, _TAG_FP_UNIT = 0xA20E, 0xA210
_TAG_DATETIME = 0x9003
_TAG_FOCAL_35MM = 0xA405
#: Diagonal of the 36 x 24 mm frame [mm], the reference of ``FocalLengthIn35mmFilm`` (CIPA DC-008).
FULL_FRAME_DIAGONAL_MM = 43.27
#: Sensor width [mm] of common drone cameras by their EXIF ``Model`` tag (from the makers' data sheets:
#: 1-inch 13.2 x 8.8 mm, 1/2.3-inch 6.17 x 4.55 mm, 1/2-inch 6.4 x 4.8 mm).
SENSOR_WIDTH_MM = {
    "FC6310": 13.2,    # DJI Phantom 4 Pro, 1 inch
    "FC6310S": 13.2,   # DJI Phantom 4 Pro V2.0
    "L1D-20c": 13.2,   # DJI Mavic 2 Pro (Hasselblad), 1 inch
    "FC330": 6.17,     # DJI Phantom 4, 1/2.3 inch
    "FC300X": 6.17,    # DJI Phantom 3 Professional, 1/2.3 inch
    "FC300S": 6.17,    # DJI Phantom 3 Advanced, 1/2.3 inch
    "FC220": 6.17,     # DJI Mavic Pro, 1/2.3 inch
    "FC2103": 6.17,    # DJI Mavic Air, 1/2.3 inch
    "FC7203": 6.17,    # DJI Mavic Mini, 1/2.3 inch
    "FC3170": 6.4,     # DJI Mavic Air 2, 1/2 inch
}
#: FocalPlaneResolutionUnit codes -> millimetres per unit.
_FP_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}
#: Pitch of DJI's gimbal when looking straight down [deg].
DJI_NADIR_PITCH_DEG = -90.0


@dataclass(frozen=True)
class ImageTags:
    """Position, attitude and lens tags of one image (degrees and metres, as stored).

    Attributes
    ----------
    lat_deg, lon_deg : float
        WGS84 latitude and longitude [deg] (EXIF GPS, or XMP when EXIF has none).
    gps_alt_m : float
        Altitude from EXIF GPS [m] (WGS84 for senseFly); NaN if absent.
    height_agl_m : float
        Height above ground (senseFly ``Height``, DJI ``RelativeAltitude``) [m]; NaN if absent.
    heading_deg, pitch_deg, roll_deg : float
        Camera attitude in the source's convention (see the module docstring) [deg]; NaN if absent.
    focal_mm : float
        Lens focal length [mm]; NaN if absent.
    focal_plane_px_per_mm : float
        EXIF focal-plane resolution [px/mm] at ``exif_width_px``; NaN if absent.
    exif_width_px, exif_height_px : int
        Image size stated in EXIF (0 if absent); may differ from the real size if resized.
    focal_35mm : float
        ``FocalLengthIn35mmFilm`` [mm]; NaN if absent or 0 (unknown).
    source : str
        ``"sensefly"``, ``"dji"`` or ``"exif"`` (GPS only, no attitude).
    make, model : str
    """

    lat_deg: float
    lon_deg: float
    gps_alt_m: float
    height_agl_m: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    focal_mm: float = float("nan")
    focal_plane_px_per_mm: float = float("nan")
    exif_width_px: int = 0
    exif_height_px: int = 0
    source: str = "exif"
    make: str = ""
    model: str = ""
    datetime: str = ""
    focal_35mm: float = float("nan")

    def focal_px(self, width_px: int) -> float:
        """Focal length [px] for an image actually ``width_px`` wide (scales a resized image's EXIF)."""
        if not (np.isfinite(self.focal_mm) and np.isfinite(self.focal_plane_px_per_mm) and self.exif_width_px):
            return float("nan")
        return self.focal_mm * self.focal_plane_px_per_mm * width_px / self.exif_width_px


def jpeg_app1_segments(data: bytes) -> list[bytes]:
    """Payloads of every APP1 segment of a JPEG byte string (EXIF and XMP live there)."""
    if data[:2] != b"\xff\xd8":
        raise InputError("image: not a JPEG (no SOI marker)")
    out, i = [], 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            break
        marker = data[i + 1]
        if marker == 0xD9 or marker == 0xDA:  # EOI or start of scan: no more metadata
            break
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if marker == 0xE1:
            out.append(data[i + 4:i + 2 + length])
        i += 2 + length
    return out


def _read_ifd(tiff: bytes, offset: int, endian: str) -> dict[int, object]:
    (n,) = struct.unpack(endian + "H", tiff[offset:offset + 2])
    out: dict[int, object] = {}
    for k in range(n):
        e = offset + 2 + 12 * k
        tag, typ, count = struct.unpack(endian + "HHI", tiff[e:e + 8])
        if typ not in _TIFF_TYPES:
            continue
        size, fmt = _TIFF_TYPES[typ]
        total = size * count
        if total <= 4:
            raw = tiff[e + 8:e + 8 + total]
        else:
            (ptr,) = struct.unpack(endian + "I", tiff[e + 8:e + 12])
            raw = tiff[ptr:ptr + total]
        if len(raw) < total:
            continue
        if typ == 2:
            out[tag] = raw.split(b"\x00", 1)[0].decode("latin-1").strip()
        elif typ in (5, 10):
            vals = struct.unpack(endian + fmt[0] * (2 * count), raw)
            out[tag] = [a / b if b else float("nan") for a, b in zip(vals[::2], vals[1::2])]
        else:
            out[tag] = list(struct.unpack(endian + fmt * count, raw))
    return out


def parse_exif(payload: bytes) -> dict[str, dict[int, object]]:
    """IFD0, Exif and GPS IFDs of an ``Exif\\0\\0`` APP1 payload, as ``{"ifd0"|"exif"|"gps": {tag: value}}``."""
    tiff = payload[6:]
    if tiff[:2] == b"II":
        endian = "<"
    elif tiff[:2] == b"MM":
        endian = ">"
    else:
        raise InputError("image: EXIF block has no TIFF byte-order mark")
    (ifd0_off,) = struct.unpack(endian + "I", tiff[4:8])
    ifd0 = _read_ifd(tiff, ifd0_off, endian)
    out = {"ifd0": ifd0, "exif": {}, "gps": {}}
    if _TAG_EXIF_IFD in ifd0:
        out["exif"] = _read_ifd(tiff, int(ifd0[_TAG_EXIF_IFD][0]), endian)
    if _TAG_GPS_IFD in ifd0:
        out["gps"] = _read_ifd(tiff, int(ifd0[_TAG_GPS_IFD][0]), endian)
    return out


def parse_xmp(payload: bytes) -> dict[str, str]:
    """Every ``prefix:Name`` tag of an XMP packet -> its text, from elements and attributes."""
    text = payload.decode("utf-8", errors="replace")
    tags: dict[str, str] = {}
    for m in re.finditer(r"<([A-Za-z][\w.-]*:[A-Za-z]\w*)>([^<]*)</\1>", text):
        tags[m.group(1)] = m.group(2).strip()
    for m in re.finditer(r"\s([A-Za-z][\w.-]*:[A-Za-z]\w*)=[\"']([^\"']*)[\"']", text):
        if not m.group(1).startswith("xmlns:"):
            tags.setdefault(m.group(1), m.group(2).strip())
    return tags


def _dms(v) -> float:
    return float(v[0]) + float(v[1]) / 60.0 + float(v[2]) / 3600.0


def _num(tags: dict[str, str], *keys: str) -> float:
    for k in keys:
        if k in tags:
            try:
                return float(tags[k])
            except ValueError:
                raise InputError(f"image: XMP tag {k} is not a number ({tags[k]!r})") from None
    return float("nan")


def read_image_tags(path) -> ImageTags:
    """Read GPS, attitude and lens tags from a JPEG.

    Parameters
    ----------
    path : path-like
        A JPEG file.

    Returns
    -------
    ImageTags

    Raises
    ------
    InputError
        If the file is missing, not a JPEG, or carries no GPS position (neither EXIF nor XMP).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"image: no such file {str(p)!r}")
    data = p.read_bytes()
    exif: dict = {"ifd0": {}, "exif": {}, "gps": {}}
    xmp: dict[str, str] = {}
    for seg in jpeg_app1_segments(data):
        if seg.startswith(b"Exif\x00\x00"):
            try:
                exif = parse_exif(seg)
            except (struct.error, IndexError, TypeError, ValueError, OverflowError) as exc:
                if isinstance(exc, InputError):
                    raise InputError(f"image: {p.name}: {str(exc).removeprefix('image: ')}") from None
                raise InputError(f"image: {p.name} has a truncated or damaged EXIF block "
                                 f"({type(exc).__name__}: {exc})") from None
        elif seg.startswith(b"http://ns.adobe.com/xap/1.0/"):
            xmp.update(parse_xmp(seg))
    gps = exif["gps"]
    lat = lon = alt = float("nan")
    if 2 in gps and 4 in gps:
        lat = _dms(gps[2]) * (-1.0 if str(gps.get(1, "N")).upper().startswith("S") else 1.0)
        lon = _dms(gps[4]) * (-1.0 if str(gps.get(3, "E")).upper().startswith("W") else 1.0)
    if 6 in gps:
        below = 5 in gps and int(gps[5][0]) == 1
        alt = float(gps[6][0]) * (-1.0 if below else 1.0)
    if any(k.startswith("sensefly:") for k in xmp):
        source = "sensefly"
        agl = _num(xmp, "sensefly:Height")
        heading, pitch, roll = (_num(xmp, "sensefly:Heading"), _num(xmp, "sensefly:PitchAngle"),
                                _num(xmp, "sensefly:RollAngle"))
        if not np.isfinite(lat):
            lat, lon = _num(xmp, "sensefly:Latitude"), _num(xmp, "sensefly:Longitude")
        if not np.isfinite(alt):
            alt = _num(xmp, "sensefly:AltitudeWGS84")
    elif any(k.startswith("drone-dji:") for k in xmp):
        source = "dji"
        agl = _num(xmp, "drone-dji:RelativeAltitude")
        heading = _num(xmp, "drone-dji:GimbalYawDegree", "drone-dji:FlightYawDegree")
        gp = _num(xmp, "drone-dji:GimbalPitchDegree")
        # convert the gimbal's pitch (-90 = nadir) to the aerospace pitch of an equivalent airframe
        pitch = gp - DJI_NADIR_PITCH_DEG if np.isfinite(gp) else _num(xmp, "drone-dji:FlightPitchDegree")
        roll = _num(xmp, "drone-dji:GimbalRollDegree", "drone-dji:FlightRollDegree")
        if not np.isfinite(lat):
            lat = _num(xmp, "drone-dji:GpsLatitude")
            lon = _num(xmp, "drone-dji:GpsLongitude", "drone-dji:GpsLongtitude")
        if not np.isfinite(alt):
            alt = _num(xmp, "drone-dji:AbsoluteAltitude")
    else:
        source, agl, heading, pitch, roll = "exif", float("nan"), float("nan"), float("nan"), float("nan")
    if not (np.isfinite(lat) and np.isfinite(lon)):
        raise InputError(f"image: {p.name} has no GPS position in EXIF or XMP")
    ex, i0 = exif["exif"], exif["ifd0"]
    focal = float(ex[_TAG_FOCAL_MM][0]) if _TAG_FOCAL_MM in ex else float("nan")
    fp = float("nan")
    try:
        if _TAG_FP_XRES in ex:
            unit_mm = _FP_UNIT_MM.get(int(ex.get(_TAG_FP_UNIT, [2])[0]), 25.4)
            fp = float(ex[_TAG_FP_XRES][0]) / unit_mm
        f35 = float(ex[_TAG_FOCAL_35MM][0]) if _TAG_FOCAL_35MM in ex else float("nan")
        size = int(ex.get(_TAG_WIDTH, [0])[0]), int(ex.get(_TAG_HEIGHT, [0])[0])
    except (IndexError, TypeError, ValueError) as exc:
        raise InputError(f"image: {p.name} has a malformed EXIF lens or size tag ({exc})") from None
    if not (np.isfinite(focal) and focal > 0):
        focal = float("nan")
    if not (np.isfinite(fp) and fp > 0):
        fp = float("nan")
    if not (np.isfinite(f35) and f35 > 0):
        f35 = float("nan")
    return ImageTags(lat, lon, alt, agl, heading, pitch, roll, focal, fp, size[0], size[1], source,
                     str(i0.get(_TAG_MAKE, "")), str(i0.get(_TAG_MODEL, "")), str(ex.get(_TAG_DATETIME, "")), f35)


def focal_px_from_tags(tags: ImageTags, width_px: int, height_px: int, name: str = "image") -> tuple[float, str]:
    """Focal length [px] of an image ``width_px`` x ``height_px`` (as stored) from its lens tags.

    Parameters
    ----------
    tags : ImageTags
    width_px, height_px : int
        Real size of the image [px] (may be a resized copy of the one the EXIF describes).
    name : str
        File name for the error message.

    Returns
    -------
    focal_px : float
        Focal length [px] at ``width_px``.
    source : str
        Which rule gave it: ``"FocalLength x FocalPlaneXResolution"``,
        ``"FocalLengthIn35mmFilm (43.27 mm diagonal)"`` or ``"FocalLength + sensor table (MODEL)"``.

    Raises
    ------
    InputError
        If no rule applies; the message names every tag tried and ``--camera camera.json``.

    Examples
    --------
    >>> t = ImageTags(0, 0, 0, 0, 0, 0, 0, focal_35mm=24.0, exif_width_px=4000, exif_height_px=3000)
    >>> round(focal_px_from_tags(t, 4000, 3000)[0], 1)  # 24 mm * 5000 px / 43.27 mm
    2773.3
    """
    w_e, h_e = (tags.exif_width_px, tags.exif_height_px) if tags.exif_width_px and tags.exif_height_px \
        else (width_px, height_px)
    scale = width_px / w_e
    if np.isfinite(tags.focal_mm) and np.isfinite(tags.focal_plane_px_per_mm):
        return tags.focal_mm * tags.focal_plane_px_per_mm * scale, "FocalLength x FocalPlaneXResolution"
    if np.isfinite(tags.focal_35mm):
        return (tags.focal_35mm * float(np.hypot(w_e, h_e)) / FULL_FRAME_DIAGONAL_MM * scale,
                "FocalLengthIn35mmFilm (43.27 mm diagonal)")
    sensor = SENSOR_WIDTH_MM.get(tags.model.strip())
    if np.isfinite(tags.focal_mm) and sensor is not None:
        return tags.focal_mm / sensor * w_e * scale, f"FocalLength + sensor table ({tags.model.strip()})"
    raise InputError(
        f"image: {name} has no usable focal length (tried FocalLength + FocalPlaneXResolution, "
        f"FocalLengthIn35mmFilm, FocalLength + the sensor table for model {tags.model.strip() or '(none)'!r}); "
        "pass the intrinsics with --camera camera.json")


def telemetry_from_tags(tags: list[ImageTags], names: list[str], origin_llh=None):
    """Telemetry records in a local ENU frame from the tags of a series of images.

    Parameters
    ----------
    tags : list of ImageTags
    names : list of str
        Image file names, one per tag (kept in each record's ``image``).
    origin_llh : (3,) array_like, optional
        ENU origin (lat [deg], lon [deg], ellipsoid height [m]). Default: the first image's
        latitude and longitude, at the first image's GPS altitude minus its height above ground, so
        that ``z`` is the height above the (assumed flat) ground and the ground plane is z = 0.

    Returns
    -------
    list of Telemetry
        ``t_s`` is the image index (the tags hold no reliable sub-second time).

    Raises
    ------
    InputError
        If an image lacks the height above ground or the attitude (nothing to place it with), its
        height above ground is not positive, or its latitude / longitude is missing or out of range.
    """
    from heteronav.geometry.geodesy import enu_from_geodetic
    from heteronav.io.telemetry import Telemetry

    if len(tags) != len(names):
        raise InputError(f"names: expected {len(tags)} names, got {len(names)}")
    if not tags:
        raise InputError("tags: no images")
    for t, n in zip(tags, names):
        if not np.isfinite(t.height_agl_m) or not np.isfinite(t.heading_deg):
            raise InputError(f"image: {n} has no height above ground or heading tag (source {t.source})")
        if t.height_agl_m <= 0:
            raise InputError(f"image: {n}: height above ground {t.height_agl_m} m (source {t.source}); the camera "
                             "must fly above the ground (> 0)")
        if not (np.isfinite(t.lat_deg) and np.isfinite(t.lon_deg) and abs(t.lat_deg) <= 90 and abs(t.lon_deg) <= 180):
            raise InputError(f"image: {n}: GPS position ({t.lat_deg}, {t.lon_deg}) deg is missing or out of range")
    if origin_llh is None:
        t0 = tags[0]
        alt0 = t0.gps_alt_m if np.isfinite(t0.gps_alt_m) else 0.0
        origin_llh = (t0.lat_deg, t0.lon_deg, alt0 - t0.height_agl_m)
    llh = np.array([[t.lat_deg, t.lon_deg, t.gps_alt_m if np.isfinite(t.gps_alt_m) else 0.0] for t in tags])
    enu = enu_from_geodetic(llh, origin_llh)
    out = []
    for i, (t, n) in enumerate(zip(tags, names)):
        pitch = 0.0 if not np.isfinite(t.pitch_deg) else t.pitch_deg
        roll = 0.0 if not np.isfinite(t.roll_deg) else t.roll_deg
        yaw = np.deg2rad(90.0 - t.heading_deg)
        out.append(Telemetry(float(i), float(enu[i, 0]), float(enu[i, 1]), float(t.height_agl_m),
                             np.deg2rad(roll), np.deg2rad(-pitch), float(np.arctan2(np.sin(yaw), np.cos(yaw))), n))
    return out


__all__ = ["DJI_NADIR_PITCH_DEG", "FULL_FRAME_DIAGONAL_MM", "ImageTags", "SENSOR_WIDTH_MM", "focal_px_from_tags", "jpeg_app1_segments", "parse_exif", "parse_xmp", "read_image_tags",
           "telemetry_from_tags"]
