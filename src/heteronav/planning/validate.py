"""Independent path validation: shares no code with the planners.

Every segment of a path is rasterised with a supercover line (every cell whose closed square the
segment touches, found here by a row sweep, unlike the planners' column sweep), and the cells are
checked against a hazard mask at the robot's radius, with a nearest-neighbour search over the
hazard's boundary cells (the planners use a distance transform).

Rules checked, in cell coordinates (cell ``(i, j)`` is the square ``[i-0.5, i+0.5] x [j-0.5, j+0.5]``):

* a touched cell off the map is a violation;
* a touched cell whose centre lies within ``robot_radius_m`` of a hazard cell's centre is a
  collision (with radius 0: a touched hazard cell);
* with ``count_corner_touches`` (the default, the rule for planners that may not cut corners), a
  cell that the segment only touches at a corner or along an edge counts as touched.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from heteronav.errors import InputError

#: Growth (count touches) or shrink (ignore touches) of each cell square [cells]. Smaller than the
#: planners' margin, so the planners are always at least as strict as the validator.
VALIDATE_EPS = 1e-9
#: Cells whose centre is within this of the radius count as colliding [cells].
RADIUS_TOL_CELLS = 1e-9


@dataclass(frozen=True)
class Validation:
    """Result of :func:`validate`.

    Attributes
    ----------
    valid : bool
        No collision, no off-map cell, and at least one waypoint.
    collisions : int
        Distinct touched cells within the robot radius of a hazard cell.
    hazard_cells_crossed : int
        Distinct touched cells that are hazard cells themselves.
    off_map_cells : int
        Touched cells outside the map.
    min_clearance_m : float
        Smallest distance from a touched cell's centre to a hazard cell's centre [m] (0 when a
        hazard cell is touched; inf with no hazard).
    length_m : float
        Polyline length [m].
    max_slope_deg : float
        Largest slope-layer value over the touched cells [deg]; NaN without a slope layer.
    max_step_m : float
        Largest elevation change between consecutive touched cells [m]; NaN without elevation.
    cells_checked : int
        Number of touched cells (with repeats at segment joints removed).
    robot_radius_m : float
        Radius the check used [m].
    """

    valid: bool
    collisions: int
    hazard_cells_crossed: int
    off_map_cells: int
    min_clearance_m: float
    length_m: float
    max_slope_deg: float
    max_step_m: float
    cells_checked: int
    robot_radius_m: float

    def to_dict(self) -> dict:
        return asdict(self)


def supercover(p0, p1, count_touches: bool = True) -> np.ndarray:
    """Cells a segment touches, in order along it.

    Parameters
    ----------
    p0, p1 : (2,) array_like
        End points in continuous cell coordinates (row, col).
    count_touches : bool
        Count cells met only at a corner or along an edge.

    Returns
    -------
    (K, 2) int64 ndarray
        Cells (row, col), ordered by the projection of their centres on the segment.

    Examples
    --------
    >>> supercover((0, 0), (0, 2)).tolist()
    [[0, 0], [0, 1], [0, 2]]
    >>> supercover((0, 0), (1, 1)).tolist()
    [[0, 0], [0, 1], [1, 0], [1, 1]]
    >>> supercover((0, 0), (1, 1), count_touches=False).tolist()
    [[0, 0], [1, 1]]
    """
    e = VALIDATE_EPS if count_touches else -VALIDATE_EPS
    (ra, ca), (rb, cb) = (float(p0[0]), float(p0[1])), (float(p1[0]), float(p1[1]))
    r_lo, r_hi = min(ra, rb), max(ra, rb)
    rows = np.arange(int(np.ceil(r_lo - 0.5 - e)), int(np.floor(r_hi + 0.5 + e)) + 1)
    # the row band of each row, clipped to the segment's row extent
    band_lo = np.maximum(rows - 0.5 - e, r_lo)
    band_hi = np.minimum(rows + 0.5 + e, r_hi)
    keep = band_hi >= band_lo
    rows, band_lo, band_hi = rows[keep], band_lo[keep], band_hi[keep]
    if rb != ra:
        col_at_lo = ca + (cb - ca) * (band_lo - ra) / (rb - ra)
        col_at_hi = ca + (cb - ca) * (band_hi - ra) / (rb - ra)
        c_min = np.minimum(col_at_lo, col_at_hi) - e
        c_max = np.maximum(col_at_lo, col_at_hi) + e
    else:
        c_min = np.full(rows.shape, min(ca, cb) - e)
        c_max = np.full(rows.shape, max(ca, cb) + e)
    j_first = np.ceil(c_min - 0.5).astype(np.int64)
    j_last = np.floor(c_max + 0.5).astype(np.int64)
    counts = np.maximum(j_last - j_first + 1, 0)
    rr = np.repeat(rows, counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    cc = np.repeat(j_first, counts) + offsets
    cells = np.stack([rr, cc], axis=1).astype(np.int64)
    direction = np.array([rb - ra, cb - ca])
    t = (cells - np.array([ra, ca])) @ direction
    order = np.lexsort((cells[:, 1], cells[:, 0], t))
    return cells[order]


def _merge_collinear(pts: np.ndarray) -> np.ndarray:
    """Drop interior waypoints that continue a straight run in the same direction (same supercover)."""
    if len(pts) < 3:
        return pts
    d = np.diff(pts, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = (d[:-1] * d[1:]).sum(axis=1)
    straight = (cross == 0) & (dot > 0)
    keep = np.concatenate([[True], ~straight, [True]])
    return pts[keep]


class Validator:
    """Reusable checker for many paths on one map (builds the hazard index once).

    Parameters
    ----------
    hazard : (H, W) bool ndarray
        True on cells the robot must not overlap.
    resolution_m : float
        Cell size [m].
    robot_radius_m : float
        Robot radius [m], >= 0.
    elevation : (H, W) float ndarray, optional
        Elevation [m] for the step statistic.
    slope_rad : (H, W) float ndarray, optional
        Slope [rad] for the slope statistic.
    count_corner_touches : bool
        See the module notes.
    """

    def __init__(self, hazard, resolution_m: float, robot_radius_m: float = 0.0, elevation=None,
                 slope_rad=None, count_corner_touches: bool = True) -> None:
        hz = np.asarray(hazard, dtype=bool)
        if hz.ndim != 2:
            raise InputError(f"hazard: expected an (H, W) mask, got shape {hz.shape}")
        if not (np.isfinite(robot_radius_m) and robot_radius_m >= 0):
            raise InputError(f"robot_radius_m: expected a value >= 0, got {robot_radius_m!r}")
        self.hazard = hz
        self.resolution_m = float(resolution_m)
        self.robot_radius_m = float(robot_radius_m)
        # kept in their own dtype (a field-size float32 map is not doubled); the path's cells are
        # read in float64, so the statistics are those of a float64 copy
        self.elevation = None if elevation is None else np.asarray(elevation)
        self.slope_rad = None if slope_rad is None else np.asarray(slope_rad)
        self.count_corner_touches = bool(count_corner_touches)
        # only boundary hazard cells can be the nearest hazard cell to a cell outside the hazard
        padded = np.pad(hz, 1, constant_values=False)
        interior = (padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:])
        boundary = np.argwhere(hz & ~interior)
        self._tree = cKDTree(boundary) if boundary.size else None

    def check(self, cells) -> Validation:
        """Validate a polyline given as (N, 2) continuous cells (row, col)."""
        pts = np.asarray(cells, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise InputError(f"path: expected finite (N, 2) waypoints, got shape {pts.shape}")
        if pts.shape[0] == 0:
            return Validation(False, 0, 0, 0, float("nan"), 0.0, float("nan"), float("nan"), 0,
                              self.robot_radius_m)
        runs = _merge_collinear(pts)
        pieces = [supercover(a, b, self.count_corner_touches) for a, b in zip(runs[:-1], runs[1:])]
        if not pieces:
            pieces = [supercover(pts[0], pts[0], self.count_corner_touches)]
        touched = np.concatenate(pieces)
        if len(touched) > 1:
            same = np.all(touched[1:] == touched[:-1], axis=1)
            touched = touched[np.concatenate([[True], ~same])]
        rows, cols = self.hazard.shape
        on = (touched[:, 0] >= 0) & (touched[:, 0] < rows) & (touched[:, 1] >= 0) & (touched[:, 1] < cols)
        off_map = len({tuple(c) for c in touched[~on]})
        inside = touched[on]
        uniq = np.unique(inside, axis=0) if len(inside) else inside.reshape(0, 2)
        in_hazard = self.hazard[uniq[:, 0], uniq[:, 1]] if len(uniq) else np.zeros(0, bool)
        if self._tree is None or len(uniq) == 0:
            dist_cells = np.full(len(uniq), np.inf)
        else:
            dist_cells, _ = self._tree.query(uniq.astype(np.float64))
            dist_cells = np.where(in_hazard, 0.0, dist_cells)
        r_cells = self.robot_radius_m / self.resolution_m
        if r_cells > 0:
            colliding = dist_cells <= r_cells + RADIUS_TOL_CELLS
        else:
            colliding = in_hazard
        d = np.diff(pts, axis=0)
        length_m = float(np.sqrt((d ** 2).sum(axis=1)).sum()) * self.resolution_m
        max_slope = float("nan")
        if self.slope_rad is not None and len(uniq):
            max_slope = float(np.degrees(np.nanmax(self.slope_rad[uniq[:, 0], uniq[:, 1]].astype(np.float64))))
        max_step = float("nan")
        if self.elevation is not None and len(inside) > 1:
            z = self.elevation[inside[:, 0], inside[:, 1]].astype(np.float64)
            dz = np.abs(np.diff(z))
            max_step = float(np.nanmax(dz)) if np.any(np.isfinite(dz)) else float("nan")
        elif self.elevation is not None:
            max_step = 0.0
        n_coll = int(colliding.sum())
        clearance = float(dist_cells.min()) * self.resolution_m if len(dist_cells) else float("inf")
        return Validation(n_coll == 0 and off_map == 0, n_coll, int(in_hazard.sum()), off_map, clearance,
                          length_m, max_slope, max_step, int(len(touched)), self.robot_radius_m)


def validate(path, map, *, hazard=None, robot_radius_m: float | None = None,
             count_corner_touches: bool | None = None) -> Validation:
    """Check a path against a hazard mask, independently of the planner that made it.

    Parameters
    ----------
    path : Path or (N, 2) array_like
        A :class:`~heteronav.planning.result.Path`, or waypoints in continuous cells (row, col).
    map : GridMap
        Gives the grid, and the default hazard (``map.base_blocked``), radius, elevation and slope.
    hazard : (H, W) bool ndarray, optional
        Check against this mask instead (e.g. the simulator's true hazards).
    robot_radius_m : float, optional
        Defaults to ``map.robot_radius_m``.
    count_corner_touches : bool, optional
        Defaults to True, or to False when the path's planner ran with ``cut_corners=True``.

    Returns
    -------
    Validation

    Raises
    ------
    InputError
        On a hazard mask of the wrong shape or malformed waypoints.

    Examples
    --------
    >>> from heteronav.planning.gridmap import GridMap
    >>> b = np.zeros((3, 3), bool); b[1, 1] = True
    >>> validate(np.array([[0.0, 0.0], [2.0, 2.0]]), GridMap.from_blocked(b)).hazard_cells_crossed
    1
    """
    cells = getattr(path, "cells", path)
    hz = map.base_blocked if hazard is None else np.asarray(hazard, dtype=bool)
    if hz.shape != map.shape:
        raise InputError(f"hazard: expected shape {map.shape} (the map's), got {hz.shape}")
    radius = map.robot_radius_m if robot_radius_m is None else float(robot_radius_m)
    if count_corner_touches is None:
        count_corner_touches = not bool(getattr(path, "parameters", {}).get("cut_corners", False))
    v = Validator(hz, map.resolution_m, radius, map.elevation, map.slope_rad, count_corner_touches)
    return v.check(cells)
