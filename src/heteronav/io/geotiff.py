"""GeoTIFF output of a north-up raster (the ``geo`` extra: rasterio).

Rasters are in the world frame's local ENU metres (no CRS is attached); the affine transform puts
cell edges exactly where :class:`~heteronav.geometry.grid.GridSpec` has them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from heteronav.errors import InputError, MissingExtraError
from heteronav.geometry.grid import GridSpec
from heteronav.io.atomic import atomic_path


def require_rasterio():
    """The ``rasterio`` module and its ``from_origin``; a named error when the ``geo`` extra is missing.

    Raises
    ------
    MissingExtraError
        If rasterio is not installed (``pip install 'heteronav[geo]'``).
    """
    try:
        import rasterio
        from rasterio.transform import from_origin
    except ImportError:
        raise MissingExtraError("rasterio", "geo") from None
    return rasterio, from_origin


def write_bands_geotiff(bands: np.ndarray, grid: GridSpec, path, names=(), nodata=None) -> Path:
    """Write a (B, H, W) stack of rasters on ``grid`` as one B-band GeoTIFF, atomically.

    Parameters
    ----------
    bands : (B, H, W) ndarray
        uint8 or float32 (other dtypes are written as float32).
    grid : GridSpec
        North-up grid of the rasters (local ENU metres, no CRS).
    path : path-like
    names : sequence of str, optional
        Band descriptions.
    nodata : float, optional

    Raises
    ------
    MissingExtraError
        If rasterio is not installed.
    InputError
        If the bands do not match the grid.
    """
    rasterio, from_origin = require_rasterio()
    data = np.asarray(bands)
    if data.ndim != 3 or data.shape[1:] != grid.shape:
        raise InputError(f"bands: expected shape (B, {grid.rows}, {grid.cols}), got {data.shape}")
    if data.dtype != np.uint8:
        data = data.astype(np.float32)
    x_min, _, _, y_max = grid.extent_xy
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", height=grid.rows, width=grid.cols, count=data.shape[0],
                           dtype=str(data.dtype), nodata=nodata,
                           transform=from_origin(x_min, y_max, grid.resolution_m, grid.resolution_m)) as ds:
            ds.write(data)
            for i, name in enumerate(names):
                ds.set_band_description(i + 1, name)
    return Path(path)


def write_rgb_geotiff(image: np.ndarray, grid: GridSpec, path) -> Path:
    """Write an (H, W, 3) uint8 RGB raster on ``grid`` as a 3-band GeoTIFF.

    Raises
    ------
    MissingExtraError
        If rasterio is not installed (``pip install 'heteronav[geo]'``).
    InputError
        If the image does not match the grid.
    """
    require_rasterio()
    img = np.asarray(image)
    if img.shape != grid.shape + (3,) or img.dtype != np.uint8:
        raise InputError(f"image: expected a uint8 array of shape {grid.shape + (3,)}, got {img.dtype} {img.shape}")
    return write_bands_geotiff(np.moveaxis(img, 2, 0), grid, path)
