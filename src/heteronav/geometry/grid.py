"""Geometry of a north-up raster map: (row, col) cells <-> world (x, y) metres.

Cell ``(row, col)`` has its centre at ``x = x0 + col * res`` and ``y = y0 - row * res``, where
``origin_xy = (x0, y0)`` is the world position of the centre of cell (0, 0), the top-left one.
Rows therefore grow southward (-y) and columns eastward (+x), so the raster displays north-up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from heteronav.checks import as_array, in_range, positive, whole_number
from heteronav.errors import InputError


@dataclass(frozen=True)
class GridSpec:
    """Shape, resolution and origin of a north-up raster.

    Parameters
    ----------
    shape : (int, int)
        (rows, cols).
    resolution_m : float
        Cell size [m per cell].
    origin_xy : (float, float)
        World (x, y) [m] of the centre of cell (0, 0).
    """

    shape: tuple[int, int]
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.shape) != 2:
            raise InputError(f"shape: expected (rows, cols) > 0, got {self.shape}")
        rows, cols = (whole_number("shape", n, 1) for n in self.shape)
        positive("resolution_m", self.resolution_m)
        if len(self.origin_xy) != 2:
            raise InputError(f"origin_xy: expected (x, y) [m], got {self.origin_xy}")
        x0, y0 = (in_range("origin_xy", v) for v in self.origin_xy)
        object.__setattr__(self, "shape", (rows, cols))
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        object.__setattr__(self, "origin_xy", (x0, y0))

    @classmethod
    def covering(cls, width_m: float, height_m: float, resolution_m: float) -> "GridSpec":
        """Grid whose top-left cell corner is at world (0, height_m) and bottom-right at (width_m, 0)."""
        cols = int(round(width_m / resolution_m))
        rows = int(round(height_m / resolution_m))
        return cls((rows, cols), resolution_m, (0.5 * resolution_m, rows * resolution_m - 0.5 * resolution_m))

    @property
    def rows(self) -> int:
        return self.shape[0]

    @property
    def cols(self) -> int:
        return self.shape[1]

    @property
    def extent_xy(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the cell edges [m]."""
        r, (x0, y0) = self.resolution_m, self.origin_xy
        return (x0 - r / 2, x0 + (self.cols - 0.5) * r, y0 - (self.rows - 0.5) * r, y0 + r / 2)

    def cell_to_world(self, rc: ArrayLike) -> np.ndarray:
        """(N, 2) cells (row, col), float allowed, to (N, 2) world (x, y) [m]."""
        rc = as_array("rc", rc, (None, 2))
        return np.stack([self.origin_xy[0] + rc[:, 1] * self.resolution_m,
                         self.origin_xy[1] - rc[:, 0] * self.resolution_m], axis=1)

    def world_to_cell(self, xy: ArrayLike) -> np.ndarray:
        """(N, 2) world (x, y) [m] to fractional (N, 2) cells (row, col)."""
        xy = as_array("xy", xy, (None, 2))
        return np.stack([(self.origin_xy[1] - xy[:, 1]) / self.resolution_m,
                         (xy[:, 0] - self.origin_xy[0]) / self.resolution_m], axis=1)

    def world_to_index(self, xy: ArrayLike) -> np.ndarray:
        """(N, 2) world (x, y) to the integer (N, 2) cell (row, col) containing each point."""
        return np.floor(self.world_to_cell(xy) + 0.5).astype(np.int64)

    def clamped_index(self, xy: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(N,) rows and (N,) cols of the cells containing world (x, y) points, clamped to the grid.

        Examples
        --------
        >>> g = GridSpec((2, 3), 1.0, (0.0, 1.0))
        >>> [a.tolist() for a in g.clamped_index([[0.2, 0.9], [9.0, -9.0]])]
        [[0, 1], [0, 2]]
        """
        rc = self.world_to_index(np.asarray(xy, float).reshape(-1, 2))
        return np.clip(rc[:, 0], 0, self.rows - 1), np.clip(rc[:, 1], 0, self.cols - 1)

    def contains(self, rc: ArrayLike) -> np.ndarray:
        """(N,) bool: integer cells inside the grid."""
        rc = np.asarray(rc)
        return (rc[:, 0] >= 0) & (rc[:, 0] < self.rows) & (rc[:, 1] >= 0) & (rc[:, 1] < self.cols)

    def world_from_pixel_matrix(self) -> np.ndarray:
        """(3, 3) affine mapping raster pixel (u, v) = (col, row) homogeneous to world (x, y, 1)."""
        r, (x0, y0) = self.resolution_m, self.origin_xy
        return np.array([[r, 0.0, x0], [0.0, -r, y0], [0.0, 0.0, 1.0]])

    def xy_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y [m] of every cell centre, each (rows, cols)."""
        r, (x0, y0) = self.resolution_m, self.origin_xy
        x = x0 + np.arange(self.cols) * r
        y = y0 - np.arange(self.rows) * r
        return np.meshgrid(x, y)

    def to_dict(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "resolution_m": self.resolution_m, "origin_xy": list(self.origin_xy)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GridSpec":
        return cls(tuple(d["shape"]), d["resolution_m"], tuple(d["origin_xy"]))
