"""Ground control points: OpenDroneMap's ``gcp_list.txt``.

The file is plain text. Its first line names the coordinate system of the points; every other
non-blank line is one observation of one ground control point (GCP) in one image::

    LOCAL_ENU
    geo_x geo_y geo_z im_x im_y image_name [gcp_name] [extra ...]

- ``geo_x geo_y geo_z``: the GCP's surveyed position.
- ``im_x im_y``: where the GCP is in the image, in pixels of the image **as captured** (lens
  distortion included), ``(u, v) = (col, row)`` with (0, 0) at the centre of the top-left pixel
  (docs/conventions.md; OpenDroneMap's pixel convention is the same up to that half pixel, which
  hand-clicked points do not resolve).
- ``image_name``: the image's file name as in ``telemetry.csv``'s ``image`` column.
- ``gcp_name``: optional; observations of one GCP share it. Without it, observations with the same
  ``geo_x geo_y geo_z`` (to the text) are one GCP, as OpenDroneMap groups them. Further columns are
  ignored (OpenDroneMap allows extras).
- Blank lines and lines starting with ``#`` are skipped.

Coordinate systems accepted (the header, case-insensitive):

- ``LOCAL_ENU`` (also ``LOCAL``, ``ENU``): x east, y north, z up, metres, in the survey folder's own
  local frame, the one ``telemetry.csv``'s ``x_m, y_m, z_m`` are in (the simulator writes this);
- ``EPSG:4326`` or ``WGS84``: ``geo_x`` = longitude [deg], ``geo_y`` = latitude [deg], ``geo_z`` =
  ellipsoidal height [m], converted to the survey's local ENU with
  :mod:`heteronav.geometry.geodesy` about the survey's geodetic home (``team.json``'s ``home``, or
  the first geotagged image's; ``z`` is the height above the home's height). Only when the survey
  has a home.

Any other header (a UTM zone, a proj string, another EPSG code) is refused with a one-line error:
convert the points first (e.g. ``cs2cs``) to one of the above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from heteronav.errors import InputError

#: The file a survey folder may hold beside telemetry.csv (``heteronav terrain DIR`` reads it).
GCP_FILE = "gcp_list.txt"

#: Headers meaning the survey folder's local ENU frame.
LOCAL_HEADERS = ("LOCAL_ENU", "LOCAL", "ENU")
#: Headers meaning WGS84 longitude / latitude / ellipsoidal height.
WGS84_HEADERS = ("EPSG:4326", "WGS84", "WGS 84")

#: The most observations a file may hold (a file beyond it is not a GCP list).
MAX_OBSERVATIONS = 100_000


@dataclass(frozen=True)
class GcpObservation:
    """One sighting of a GCP in one image.

    Attributes
    ----------
    gcp : str
        The GCP's name.
    image : str
        The image's file name.
    uv_px : (2,) ndarray
        Pixel position ``(u, v)`` in the image as captured (distorted) [px].
    line : int
        Line number in the file (1-based), for messages.
    """

    gcp: str
    image: str
    uv_px: np.ndarray
    line: int


@dataclass(frozen=True)
class GroundControl:
    """The ground control points of a survey, in its local ENU frame.

    Attributes
    ----------
    names : tuple of str
        GCP names, in the order of first appearance.
    xyz_m : (G, 3) ndarray
        Surveyed positions (ENU, metres, the survey's local frame).
    observations : tuple of GcpObservation
    crs : str
        The file's header as given.
    sigma_m : float
        Stated 1-sigma error of each surveyed coordinate [m] (from the caller; the file format
        carries none).
    source : str
        Where it was read from (a path, or ``"<memory>"``).
    """

    names: tuple
    xyz_m: np.ndarray
    observations: tuple
    crs: str
    sigma_m: float = 0.01
    source: str = "<memory>"
    _index: dict = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {n: k for k, n in enumerate(self.names)})

    def index(self, name: str) -> int:
        """Row of ``xyz_m`` of the GCP called ``name``."""
        return self._index[name]

    def __len__(self) -> int:
        return len(self.names)

    def to_dict(self) -> dict:
        return {"source": self.source, "crs": self.crs, "sigma_m": self.sigma_m, "gcps_given": len(self.names),
                "observations": len(self.observations)}


def _is(header: str, options) -> bool:
    return header.strip().upper() in options


def parse_gcp_list(text: str, *, name: str = GCP_FILE, sigma_m: float = 0.01, home_llh=None,
                   images=None) -> GroundControl:
    """Parse the text of a ``gcp_list.txt`` (see the module docstring for the format).

    Parameters
    ----------
    text : str
        The file's text.
    name : str
        What to call the file in messages (its path).
    sigma_m : float
        Stated 1-sigma error of each surveyed coordinate [m].
    home_llh : (3,) array_like, optional
        The survey's geodetic home (lat [deg], lon [deg], height [m]); needed for ``EPSG:4326``.
    images : collection of str, optional
        The survey's image names; an observation in any other image is an error naming its line.

    Returns
    -------
    GroundControl

    Raises
    ------
    InputError
        ``"<name> line N: ..."`` for a bad line (too few columns, a number that is not one, an
        unknown image, one GCP name at two positions); ``"<name> line 1: ..."`` for an unsupported
        coordinate system; ``"<name>: ..."`` for a file without observations.
    """
    if not (isinstance(sigma_m, (int, float)) and math.isfinite(sigma_m) and sigma_m > 0):
        raise InputError(f"sigma_m: expected a positive number of metres, got {sigma_m!r}")
    lines = text.splitlines()
    k0 = next((k for k, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")), None)
    if k0 is None:
        raise InputError(f"{name}: empty (expected a coordinate-system line, then one line per GCP observation)")
    header = lines[k0].strip()
    if _is(header, LOCAL_HEADERS):
        geodetic = False
    elif _is(header, WGS84_HEADERS):
        if home_llh is None:
            raise InputError(f"{name} line {k0 + 1}: {header!r} needs the survey's geodetic home (team.json 'home') "
                             f"to convert to the local frame; none is stated")
        geodetic = True
    else:
        raise InputError(f"{name} line {k0 + 1}: coordinate system {header[:60]!r} is not supported "
                         f"(expected LOCAL_ENU, the survey's local ENU metres, or EPSG:4326); convert the points first")
    known = None if images is None else set(images)
    pos: dict[str, tuple[np.ndarray, int]] = {}
    order: list[str] = []
    obs: list[GcpObservation] = []
    for k in range(k0 + 1, len(lines)):
        s = lines[k].strip()
        if not s or s.startswith("#"):
            continue
        n = k + 1
        cols = s.split()
        if len(cols) < 6:
            raise InputError(f"{name} line {n}: expected 'geo_x geo_y geo_z im_x im_y image_name [gcp_name]', "
                             f"got {len(cols)} column(s)")
        try:
            vals = [float(v) for v in cols[:5]]
        except ValueError:
            bad = next(v for v in cols[:5] if not _number(v))
            raise InputError(f"{name} line {n}: {bad[:30]!r} is not a number") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{name} line {n}: coordinates must be finite")
        image = cols[5]
        if known is not None and image not in known:
            raise InputError(f"{name} line {n}: image {image[:80]!r} is not in the survey")
        xyz = np.array(vals[:3], float)
        if geodetic:
            lon, lat, h = xyz
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0):
                raise InputError(f"{name} line {n}: EPSG:4326 expects longitude latitude height, got "
                                 f"latitude {lat:g}")
            from heteronav.geometry.geodesy import enu_from_geodetic

            home = np.asarray(home_llh, float).reshape(3)
            xyz = enu_from_geodetic([lat, lon, h], home)[0]
        gname = cols[6] if len(cols) >= 7 else "gcp@" + " ".join(cols[:3])
        if gname in pos:
            if np.max(np.abs(pos[gname][0] - xyz)) > 1e-6:
                raise InputError(f"{name} line {n}: GCP {gname!r} given at another position on line {pos[gname][1]}")
        else:
            pos[gname] = (xyz, n)
            order.append(gname)
        if len(obs) >= MAX_OBSERVATIONS:
            raise InputError(f"{name}: more than {MAX_OBSERVATIONS} observations")
        obs.append(GcpObservation(gname, image, np.array(vals[3:5], float), n))
    if not obs:
        raise InputError(f"{name}: no GCP observation after the coordinate-system line")
    # unnamed GCPs get short names in order of appearance
    rename = {g: (g if not g.startswith("gcp@") else f"gcp_{k}") for k, g in enumerate(order)}
    obs = [GcpObservation(rename[o.gcp], o.image, o.uv_px, o.line) for o in obs]
    xyz = np.array([pos[g][0] for g in order], float).reshape(-1, 3)
    return GroundControl(tuple(rename[g] for g in order), xyz, tuple(obs), header, float(sigma_m), name)


def _number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def read_gcp_list(path, *, sigma_m: float = 0.01, home_llh=None, images=None, name: str | None = None) -> GroundControl:
    """Read a ``gcp_list.txt`` file (:func:`parse_gcp_list`); ``name`` (default the path) in messages."""
    from heteronav.io.atomic import read_text_file

    p = Path(path)
    label = name or str(p)
    text = read_text_file(p, label, max_bytes=16 * 1024 * 1024)
    return parse_gcp_list(text, name=label, sigma_m=sigma_m, home_llh=home_llh, images=images)


def stated_gcp_sigma(team: dict | None, default: float = 0.01) -> float:
    """``team.json``'s ``gcp_sigma_m``: the stated 1-sigma error of each surveyed GCP coordinate [m]
    (``default`` 1 cm without the key: a GNSS RTK survey; the simulator states its own)."""
    v = (team or {}).get("gcp_sigma_m", default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise InputError(f"team.json: gcp_sigma_m: expected a positive number of metres, got {v!r}")
    return float(v)


def survey_ground_control(survey, path=None, *, name: str | None = None) -> GroundControl | None:
    """A survey folder's ground control: ``path`` if given, else the folder's ``gcp_list.txt`` (None
    when it has none); the stated error from its ``team.json`` (:func:`stated_gcp_sigma`), WGS84
    points converted about its home, every image checked against its telemetry.

    Parameters
    ----------
    survey : heteronav.io.survey_folder.SurveyFolder
    path : path, optional
    name : str, optional
        What to call the file in messages (default its path; the CLI passes ``--gcp FILE``).
    """
    if path is None:
        path = Path(survey.root) / GCP_FILE
        if not path.is_file():
            return None
    return read_gcp_list(path, sigma_m=stated_gcp_sigma(survey.team), home_llh=survey.home_llh,
                         images=[r.image for r in survey.telemetry], name=name)


def format_gcp_list(names, xyz_m, observations, header: str = "LOCAL_ENU") -> str:
    """The text of a ``gcp_list.txt``.

    Parameters
    ----------
    names : sequence of str
        GCP names (no whitespace).
    xyz_m : (G, 3) array_like
        Their positions in the header's system (``LOCAL_ENU``: ENU metres).
    observations : iterable of (gcp_index, image_name, u_px, v_px)
    header : str
    """
    P = np.asarray(xyz_m, float).reshape(-1, 3)
    out = [header]
    for g, image, u, v in observations:
        nm = str(names[g])
        if any(ch.isspace() for ch in nm) or any(ch.isspace() for ch in str(image)):
            raise InputError(f"names: GCP and image names must not contain whitespace, got {nm!r} / {image!r}")
        x, y, z = P[g]
        out.append(f"{x:.4f} {y:.4f} {z:.4f} {float(u):.3f} {float(v):.3f} {image} {nm}")
    return "\n".join(out) + "\n"


__all__ = ["GCP_FILE", "GcpObservation", "GroundControl", "LOCAL_HEADERS", "WGS84_HEADERS", "format_gcp_list",
           "parse_gcp_list", "read_gcp_list", "stated_gcp_sigma", "survey_ground_control"]
