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


def _rasterio():
    try:
        import rasterio
        from rasterio.transform import from_origin
    except ImportError:
        raise MissingExtraError("rasterio", "geo") from None
    return rasterio, from_origin


def write_rgb_geotiff(image: np.ndarray, grid: GridSpec, path) -> Path:
    """Write an (H, W, 3) uint8 RGB raster on ``grid`` as a 3-band GeoTIFF.

    Raises
    ------
    MissingExtraError
        If rasterio is not installed (``pip install 'heteronav[geo]'``).
    InputError
        If the image does not match the grid.
    """
    rasterio, from_origin = _rasterio()
    img = np.asarray(image)
    if img.shape != grid.shape + (3,) or img.dtype != np.uint8:
        raise InputError(f"image: expected a uint8 array of shape {grid.shape + (3,)}, got {img.dtype} {img.shape}")
    x_min, _, _, y_max = grid.extent_xy
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", height=grid.rows, width=grid.cols, count=3, dtype="uint8",
                           transform=from_origin(x_min, y_max, grid.resolution_m, grid.resolution_m)) as ds:
            ds.write(np.moveaxis(img, 2, 0))
    return Path(path)
