"""The planning map: a passable mask on a :class:`~heteronav.geometry.grid.GridSpec`, with optional
cost, elevation and slope layers.

Conventions
-----------
* Cells are ``(row, col)``; row 0 is the north (top) edge, as in :mod:`heteronav.geometry.grid`.
* Cell ``(i, j)`` covers the closed square ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]`` in
  continuous cell coordinates; its centre is ``(i, j)``.
* ``base_blocked`` holds the obstacles themselves; ``passable`` is the configuration space of a disk
  robot of radius ``robot_radius_m``: a cell is passable when its centre is farther than the radius
  from every base-blocked cell centre (see :meth:`GridMap.inflate`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec

#: Relative slack when comparing a cell's distance to the robot radius [cells].
RADIUS_SLACK_CELLS = 1e-9
#: Default grey level at or below which an occupancy image pixel is an obstacle (0-255).
DEFAULT_OCCUPANCY_THRESHOLD = 127


@dataclass(frozen=True)
class GridMap:
    """A grid for planning.

    Attributes
    ----------
    grid : GridSpec
        Shape (H, W), resolution [m/cell] and origin.
    passable : (H, W) bool ndarray
        Where the robot's centre may be (configuration space, after inflation).
    base_blocked : (H, W) bool ndarray
        The obstacles before inflation (hazard or unknown cells).
    cost : (H, W) float64 ndarray or None
        Traversal cost per metre (>= ``min_cost`` > 0) on passable cells; ``inf`` elsewhere.
        ``None`` means uniform cost 1.
    elevation : (H, W) float32 ndarray or None
        Terrain height [m]; NaN where unknown.
    slope_rad : (H, W) float32 ndarray or None
        Local slope magnitude [rad].
    robot_radius_m : float
        Radius [m] ``passable`` was inflated by (0 for a point robot).
    """

    grid: GridSpec
    passable: np.ndarray
    base_blocked: np.ndarray
    cost: np.ndarray | None = None
    elevation: np.ndarray | None = None
    slope_rad: np.ndarray | None = None
    robot_radius_m: float = 0.0

    def __post_init__(self) -> None:
        shape = self.grid.shape
        for name in ("passable", "base_blocked"):
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape:
                raise InputError(f"{name}: expected shape {shape} (the grid's), got {arr.shape}")
            object.__setattr__(self, name, np.ascontiguousarray(arr, dtype=bool))
        if self.cost is not None:
            c = np.asarray(self.cost, dtype=np.float64)
            if c.shape != shape:
                raise InputError(f"cost: expected shape {shape} (the grid's), got {c.shape}")
            free = c[self.passable]
            if free.size and (not np.all(np.isfinite(free)) or free.min() <= 0):
                raise InputError("cost: expected finite values > 0 on every passable cell")
            c = c.copy()
            c[~self.passable] = np.inf
            object.__setattr__(self, "cost", c)
        for name in ("elevation", "slope_rad"):
            arr = getattr(self, name)
            if arr is not None:
                arr = np.asarray(arr, dtype=np.float32)
                if arr.shape != shape:
                    raise InputError(f"{name}: expected shape {shape} (the grid's), got {arr.shape}")
                object.__setattr__(self, name, arr)
        in_range("robot_radius_m", self.robot_radius_m, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.grid.shape

    @property
    def resolution_m(self) -> float:
        """Cell size [m/cell]."""
        return self.grid.resolution_m

    @property
    def min_cost(self) -> float:
        """Smallest cost on a passable cell (1 without a cost layer)."""
        if self.cost is None:
            return 1.0
        free = self.cost[self.passable]
        return float(free.min()) if free.size else 1.0

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_blocked(cls, blocked, resolution_m: float = 1.0, origin_xy=(0.0, 0.0), *, cost=None,
                     elevation=None, slope_rad=None) -> "GridMap":
        """Map from an (H, W) bool obstacle mask (True = obstacle), not inflated.

        Examples
        --------
        >>> m = GridMap.from_blocked(np.zeros((3, 4), bool))
        >>> m.shape, int(m.passable.sum())
        ((3, 4), 12)
        """
        b = np.asarray(blocked)
        if b.ndim != 2 or min(b.shape) == 0:
            raise InputError(f"blocked: expected a 2-D (H, W) mask, got shape {b.shape}")
        b = b.astype(bool)
        grid = GridSpec(b.shape, resolution_m, origin_xy)
        return cls(grid, ~b, b, cost, elevation, slope_rad, 0.0)

    @classmethod
    def from_terrain(cls, terrain, use_cost: bool = True) -> "GridMap":
        """Map from a :class:`~heteronav.mapping.terrain.TerrainMap` (blocked = hazard | unknown).

        Parameters
        ----------
        terrain : TerrainMap
            Its ``cost`` layer becomes the cost layer when ``use_cost`` is true.
        use_cost : bool
            Keep the slope-based cost layer (default) or plan on uniform cost.
        """
        blocked = np.asarray(terrain.blocked, bool)
        cost = np.asarray(terrain.cost, np.float64) if use_cost else None
        return cls(terrain.grid, ~blocked, blocked, cost, terrain.elevation, terrain.slope_rad, 0.0)

    @classmethod
    def from_occupancy_image(cls, image, resolution_m: float = 1.0, origin_xy=(0.0, 0.0),
                             threshold: float = DEFAULT_OCCUPANCY_THRESHOLD) -> "GridMap":
        """Map from an occupancy image: pixels at or below ``threshold`` (dark) are obstacles.

        Parameters
        ----------
        image : (H, W) or (H, W, 3) uint8 array_like
            Grey or RGB image; RGB is averaged to grey.
        resolution_m : float
            Cell size [m/px].
        origin_xy : (float, float)
            World (x, y) [m] of the centre of pixel (0, 0).
        threshold : float
            Grey level in [0, 255].
        """
        img = np.asarray(image)
        if img.ndim == 3 and img.shape[2] in (3, 4):
            img = img[..., :3].astype(np.float64).mean(axis=2)
        if img.ndim != 2 or min(img.shape) == 0:
            raise InputError(f"image: expected an (H, W) or (H, W, 3) image, got shape {np.shape(image)}")
        in_range("threshold", threshold, 0.0, 255.0)
        return cls.from_blocked(img <= threshold, resolution_m, origin_xy)

    # ------------------------------------------------------------------ operations
    def inflate(self, robot_radius_m: float) -> "GridMap":
        """Configuration space of a disk robot: block every cell whose centre lies within
        ``robot_radius_m`` of an obstacle cell's centre (Euclidean distance transform).

        Inflation always starts from ``base_blocked``, so inflating twice does not compound.

        Parameters
        ----------
        robot_radius_m : float
            Robot radius [m], >= 0.

        Returns
        -------
        GridMap
            A new map with the same layers and ``robot_radius_m`` set.

        Examples
        --------
        >>> b = np.zeros((5, 5), bool); b[2, 2] = True
        >>> int((~GridMap.from_blocked(b).inflate(1.0).passable).sum())
        5
        """
        r = in_range("robot_radius_m", robot_radius_m, 0.0)
        blocked = self.base_blocked
        if r > 0 and blocked.any():
            dist_cells = ndimage.distance_transform_edt(~blocked)
            blocked = dist_cells <= r / self.resolution_m + RADIUS_SLACK_CELLS
        passable = ~blocked
        cost = None
        if self.cost is not None:
            cost = np.where(passable, self.cost, np.inf)
        return replace(self, passable=passable, cost=cost, robot_radius_m=r)

    def with_cost(self, cost) -> "GridMap":
        """Same map with another cost layer ((H, W) float, > 0 on passable cells) or ``None``."""
        return replace(self, cost=cost)

    def cell_of(self, point, name: str) -> tuple[int, int]:
        """Integer cell of a start or goal given as a cell or a :class:`WorldXY`.

        Off-map points are returned as they are (the planner reports them as ``NoPath``).

        Raises
        ------
        InputError
            If ``point`` is not two numbers, or a cell is not integral.
        """
        if isinstance(point, WorldXY):
            rc = self.grid.world_to_index([[point.x_m, point.y_m]])[0]
            return int(rc[0]), int(rc[1])
        try:
            arr = np.asarray(point, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{name}: expected a cell (row, col) or WorldXY, got {point!r}") from None
        if arr.size != 2 or not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: expected a cell (row, col) or WorldXY, got {point!r}")
        if not np.all(arr == np.round(arr)):
            raise InputError(f"{name}: expected integer cell indices (row, col), got {point!r}")
        return int(arr[0]), int(arr[1])

    def contains(self, rc: tuple[int, int]) -> bool:
        """Whether the integer cell lies on the map."""
        return 0 <= rc[0] < self.shape[0] and 0 <= rc[1] < self.shape[1]


@dataclass(frozen=True)
class WorldXY:
    """A start or goal given in world metres (ENU x east, y north).

    Examples
    --------
    >>> WorldXY(1.5, 2.0)
    WorldXY(x_m=1.5, y_m=2.0)
    """

    x_m: float
    y_m: float

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m"):
            v = getattr(self, name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise InputError(f"{name}: expected a number, got {v!r}") from None
            if not np.isfinite(fv):
                raise InputError(f"{name}: expected a finite number, got {v!r}")
            object.__setattr__(self, name, fv)

