"""Digital elevation models (DEMs) as planning maps: GeoTIFF, ESRI ASCII grids and plain ``.npy``.

GeoTIFF and ESRI ASCII grids (``.asc``) are read through rasterio (the ``geo`` extra); a plain
``.npy`` array needs its cell size from the caller. What comes out is a :class:`Dem`: a north-up
elevation raster on a :class:`~heteronav.geometry.grid.GridSpec` whose world x, y are the DEM's own
map coordinates (easting, northing in the file's projected CRS, metres), so ``--start-m X,Y`` is a
point in the DEM's CRS.

Rules:

* **No-data** cells (the file's no-data value, or NaN) become NaN elevation, i.e. *unknown* in the
  terrain map, so planners avoid them.
* **CRS and resolution** come from the file. A DEM in a geographic CRS (degrees, e.g. EPSG:4326)
  is reprojected once, bilinearly, to the UTM zone of its centre at the metre size of its
  smaller cell side (``Dem.reprojected_from`` records the original CRS). Non-square cells in a
  projected CRS, rotated rasters and non-metre linear units are refused with an ``InputError``.
* A file without a CRS (an ``.asc`` with no ``.prj``, or ``.npy``) is taken to be in local metres;
  lat/lon start or goal and WGS84 output then need ``--crs``.

Vertical units are assumed to be metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError, MissingExtraError
from heteronav.geometry.grid import GridSpec

#: File name endings read through rasterio (anything GDAL reads works; these are the tested ones).
RASTER_SUFFIXES = (".tif", ".tiff", ".asc")
#: Relative tolerance for square cells.
SQUARE_CELL_RTOL = 1e-6
#: Largest DEM read [cells], checked from the file's header before any data is read: the terrain
#: layers of a DEM take about 40 bytes a cell, so 100 M cells need about 4 GB.
MAX_DEM_CELLS = 100_000_000


@dataclass(frozen=True)
class LatLon:
    """A start or goal in WGS84 latitude, longitude [deg], placed on a DEM through its CRS."""

    lat_deg: float
    lon_deg: float


@dataclass(frozen=True)
class Dem:
    """An elevation raster in metres on a north-up grid in its map coordinates.

    Attributes
    ----------
    elevation : (H, W) float32 ndarray
        Elevation [m]; NaN where the file has no data.
    grid : GridSpec
        Cell size [m] and the map coordinates (x easting, y northing, metres, the DEM's CRS) of the
        centre of cell (0, 0).
    crs : str or None
        The CRS of ``grid`` as WKT (the reprojected one for a geographic input); None when the file
        has none (local metres).
    source : str
        The file read.
    reprojected_from : str or None
        The file's own CRS when it was geographic and has been reprojected to UTM.
    """

    elevation: np.ndarray
    grid: GridSpec
    crs: str | None
    source: str
    reprojected_from: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready description (no arrays)."""
        known = np.isfinite(self.elevation)
        return {"source": self.source, "grid": self.grid.to_dict(), "crs": self.crs,
                "reprojected_from": self.reprojected_from, "unknown_fraction": float(1.0 - known.mean()),
                "elevation_range_m": [float(np.nanmin(self.elevation)), float(np.nanmax(self.elevation))]
                if known.any() else None}


def _require_rasterio():
    try:
        import rasterio
        import rasterio.warp  # noqa: F401
    except ImportError:
        raise MissingExtraError("rasterio", "geo") from None
    return rasterio


def read_dem(path, resolution_m: float | None = None, crs: str | None = None) -> Dem:
    """Read a DEM file into a :class:`Dem`.

    Parameters
    ----------
    path : path-like
        ``.tif``/``.tiff`` (GeoTIFF), ``.asc`` (ESRI ASCII grid) or ``.npy`` ((H, W) elevation in
        metres, row 0 north, NaN = no data).
    resolution_m : float, optional
        Cell size [m] of a ``.npy`` (required for it, refused for the georeferenced kinds, whose
        cell size comes from the file).
    crs : str, optional
        CRS to assume when the file has none (e.g. ``"EPSG:32617"``); refused when the file has one.

    Returns
    -------
    Dem

    Raises
    ------
    InputError
        Missing or unreadable file, unknown kind, a ``.npy`` without ``--resolution``, not 2-D,
        no known cell, non-square or rotated cells, a non-metre projected CRS.
    MissingExtraError
        A GeoTIFF or ASCII grid without rasterio (the ``geo`` extra).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--dem: no such file {str(p)!r}")
    suffix = p.suffix.lower()
    if suffix == ".npy":
        if resolution_m is None:
            raise InputError("--resolution: a .npy DEM needs its cell size in metres (--resolution)")
        if not (np.isfinite(resolution_m) and resolution_m > 0):
            raise InputError(f"--resolution: expected a positive cell size [m], got {resolution_m}")
        from heteronav.io.arrays import read_npy

        # header checked (size, no pickle) before the data: float64 at most MAX_DEM_CELLS
        z = _check_elevation(read_npy(p, "--dem", max_bytes=8 * MAX_DEM_CELLS), p)
        rows, cols = z.shape
        grid = GridSpec((rows, cols), resolution_m, (0.5 * resolution_m, (rows - 0.5) * resolution_m))
        return Dem(z, grid, _crs_wkt(crs) if crs else None, str(p))
    if suffix not in RASTER_SUFFIXES:
        raise InputError(f"--dem: unsupported file type {suffix or '(none)'!r} of {p.name}; "
                         f"expected one of {', '.join(RASTER_SUFFIXES + ('.npy',))}")
    if resolution_m is not None:
        raise InputError("--resolution: only for a .npy DEM; a GeoTIFF or ASCII grid gives its own cell size")
    return _read_raster(p, crs)


def _crs_wkt(text: str) -> str:
    rasterio = _require_rasterio()
    try:
        return rasterio.crs.CRS.from_user_input(text).to_wkt()
    except Exception as exc:  # rasterio raises CRSError, a subclass of several
        raise InputError(f"--crs: not a CRS rasterio understands: {text!r} ({exc})") from None


def _check_elevation(z, p: Path) -> np.ndarray:
    z = np.asarray(z)
    if z.ndim != 2 or min(z.shape) < 2:
        raise InputError(f"--dem: expected a 2-D elevation grid in {p.name}, got shape {z.shape}")
    if not np.issubdtype(z.dtype, np.number) or np.iscomplexobj(z):
        raise InputError(f"--dem: expected numeric elevations in {p.name}, got {z.dtype}")
    z = z.astype(np.float32)
    z[~np.isfinite(z)] = np.nan
    if not np.isfinite(z).any():
        raise InputError(f"--dem: {p.name} has no cell with data")
    return z


def _read_raster(p: Path, crs_override: str | None) -> Dem:
    rasterio = _require_rasterio()
    import warnings

    try:
        with warnings.catch_warnings():  # a missing geotransform gets our own one-line error below
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(p) as ds:
                if ds.width * ds.height > MAX_DEM_CELLS:
                    raise InputError(f"--dem: {p.name} has {ds.width} x {ds.height} cells, over the limit of "
                                     f"{MAX_DEM_CELLS:,}; crop or resample it first")
                band = ds.read(1, masked=True)
                transform, file_crs = ds.transform, ds.crs
    except rasterio.errors.RasterioIOError as exc:
        raise InputError(f"--dem: cannot read {p.name} as a raster ({exc})") from None
    z = np.ma.filled(band.astype(np.float32), np.nan)
    z = _check_elevation(z, p)
    if transform.is_identity:
        raise InputError(f"--dem: {p.name} has no georeference (no geotransform); save its heights as .npy "
                         "and give --resolution")
    if transform.b != 0 or transform.d != 0:
        raise InputError(f"--dem: {p.name} is a rotated raster; warp it north-up first (gdalwarp)")
    if transform.e >= 0:
        raise InputError(f"--dem: {p.name} is not north-up (its rows run south to north)")
    if file_crs is not None and crs_override:
        raise InputError(f"--crs: {p.name} has its own CRS; --crs is only for files without one")
    crs = file_crs if file_crs is not None else (rasterio.crs.CRS.from_wkt(_crs_wkt(crs_override))
                                               if crs_override else None)
    reprojected_from = None
    if crs is not None and crs.is_geographic:
        reprojected_from = crs.to_wkt()
        z, transform, crs = _to_utm(z, transform, crs)
    elif crs is not None:
        unit = (crs.linear_units or "").lower()
        if unit not in ("metre", "meter", "m", "metres", "meters"):
            raise InputError(f"--dem: the CRS of {p.name} is in {crs.linear_units!r}, expected metres")
    dx, dy = transform.a, -transform.e
    if abs(dx - dy) > SQUARE_CELL_RTOL * max(dx, dy):
        raise InputError(f"--dem: {p.name} has non-square cells ({dx:g} x {dy:g}); resample it to square cells")
    rows, cols = z.shape
    grid = GridSpec((rows, cols), dx, (transform.c + 0.5 * dx, transform.f - 0.5 * dx))
    return Dem(z, grid, crs.to_wkt() if crs is not None else None, str(p), reprojected_from)


def utm_epsg(lon_deg: float, lat_deg: float) -> int:
    """EPSG code of the WGS84 UTM zone containing (lon, lat) [deg] (326zz north, 327zz south).

    Examples
    --------
    >>> utm_epsg(-84.25, 36.6), utm_epsg(2.35, 48.86), utm_epsg(151.2, -33.9)
    (32616, 32631, 32756)
    """
    zone = int(math.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


def _to_utm(z: np.ndarray, transform, crs):
    """Reproject a geographic raster to the UTM zone of its centre, square cells, bilinear, NaN kept."""
    rasterio = _require_rasterio()
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    rows, cols = z.shape
    lon_c, lat_c = transform.c + transform.a * cols / 2.0, transform.f + transform.e * rows / 2.0
    dst = rasterio.crs.CRS.from_epsg(utm_epsg(lon_c, lat_c))
    # Metre size of the cells at the centre; the finer side becomes the square cell size.
    xs, ys = rasterio.warp.transform(crs, dst, [lon_c, lon_c + transform.a, lon_c],
                                     [lat_c, lat_c, lat_c + transform.e])
    res = min(math.hypot(xs[1] - xs[0], ys[1] - ys[0]), math.hypot(xs[2] - xs[0], ys[2] - ys[0]))
    left, top = transform.c, transform.f
    right, bottom = left + cols * transform.a, top + rows * transform.e
    dst_transform, w, h = calculate_default_transform(crs, dst, cols, rows, left, bottom, right, top,
                                                      resolution=res)
    out = np.full((h, w), np.nan, np.float32)
    reproject(z, out, src_transform=transform, src_crs=crs, dst_transform=dst_transform, dst_crs=dst,
              resampling=Resampling.bilinear, src_nodata=np.nan, dst_nodata=np.nan)
    return out, dst_transform, dst


def transform_points(xy, src_crs: str, dst_crs: str) -> np.ndarray:
    """(N, 2) points from ``src_crs`` to ``dst_crs`` (each WKT or ``"EPSG:n"``), x/y or lon/lat order.

    Raises
    ------
    MissingExtraError
        Without rasterio.
    """
    rasterio = _require_rasterio()
    pts = np.asarray(xy, float).reshape(-1, 2)
    xs, ys = rasterio.warp.transform(rasterio.crs.CRS.from_user_input(src_crs),
                                     rasterio.crs.CRS.from_user_input(dst_crs), pts[:, 0].tolist(), pts[:, 1].tolist())
    return np.column_stack([xs, ys])


def latlon_to_map(dem: Dem, lat_deg: float, lon_deg: float, name: str = "--start-latlon") -> tuple[float, float]:
    """Map coordinates (x, y) [m] in the DEM's CRS of a WGS84 latitude, longitude [deg].

    Raises
    ------
    InputError
        If the DEM has no CRS, or the latitude or longitude is out of range.
    """
    if dem.crs is None:
        raise InputError(f"{name}: the DEM has no CRS, so lat/lon cannot be placed on it (give --crs)")
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
        raise InputError(f"{name}: expected LAT,LON in degrees, got {lat_deg},{lon_deg}")
    x, y = transform_points([[lon_deg, lat_deg]], "EPSG:4326", dem.crs)[0]
    return float(x), float(y)


def path_geojson_crs(xy_m, crs: str | None, properties: dict | None = None, to_wgs84: bool = False) -> dict:
    """A GeoJSON FeatureCollection with the path as a LineString, in the DEM's CRS or in WGS84.

    Parameters
    ----------
    xy_m : (N, 2) array_like
        Waypoints in the DEM's map coordinates [m].
    crs : str or None
        The DEM's CRS (WKT). For the CRS file, it is named in the (pre-RFC 7946) ``crs`` member as
        an EPSG URN when it has an EPSG code, else as WKT.
    properties : dict, optional
        Properties of the LineString feature.
    to_wgs84 : bool
        Write [lon, lat] in WGS84 (RFC 7946) instead.
    """
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    doc: dict = {"type": "FeatureCollection"}
    if to_wgs84:
        if crs is None:
            raise InputError("--crs: the DEM has no CRS, so the path cannot be written in WGS84")
        coords = transform_points(xy, crs, "EPSG:4326")
    else:
        coords = xy
        if crs is not None:
            rasterio = _require_rasterio()
            epsg = rasterio.crs.CRS.from_wkt(crs).to_epsg()
            doc["crs"] = ({"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{epsg}"}} if epsg
                          else {"type": "wkt", "properties": {"wkt": crs}})
    line = [[float(a), float(b)] for a, b in coords]
    doc["features"] = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": line},
                        "properties": dict(properties or {})}]
    return doc
