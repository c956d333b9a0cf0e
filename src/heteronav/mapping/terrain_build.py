"""Terrain maps from stereo: disparity -> depth -> world points -> fused elevation -> hazards.

Pure functions over arrays; the survey-folder stage is :mod:`heteronav.mapping.terrain_stage`.

1. :func:`points_from_disparity`: ``Z = f B / d`` in the left camera, back-projected through K and
   moved into the world by the pair's ``world_from_camera`` (ENU metres).
2. :func:`fuse_elevation`: every point falls in a grid cell; the cell's elevation is the
   **median** of its points' z over all pairs (robust to mismatches and to one bad pair), kept only
   with at least ``min_points`` points.
3. Holes (cells with too few points) are filled from their nearest known neighbours for the
   derivatives and flagged ``unknown`` (planners treat unknown as blocked by default).
4. :func:`build_terrain_map`: slope, step and roughness through
   :func:`heteronav.mapping.terrain.terrain_map_from_elevation`, plus pits: cells deeper than
   ``rules.pit_depth_m`` below the local ground (a median over ``ground_window_m``) are hazards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from heteronav.checks import as_array, positive
from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.pose import Pose
from heteronav.mapping.terrain import HazardRules, TerrainMap, terrain_map_from_elevation


@dataclass(frozen=True)
class TerrainBuildConfig:
    """Settings of elevation fusion.

    Parameters
    ----------
    min_points : int
        Fewest points for a cell to be known.
    ground_window_m : float
        Width of the median window that estimates the surrounding ground for pit detection [m].
    min_disparity_px : float
        Disparities below this are ignored (far or invalid) [px].
    max_points_per_pair : int
        Points kept per pair (an even subsample) to bound memory.
    median_cells : int
        Side of a median filter applied to the fused elevation before the derivatives (1 = none, default 3); it
        removes isolated matching errors, which would otherwise read as steps.
    """

    min_points: int = 3
    ground_window_m: float = 0.6
    min_disparity_px: float = 0.5
    max_points_per_pair: int = 400_000
    median_cells: int = 3

    def __post_init__(self) -> None:
        if int(self.min_points) < 1:
            raise InputError(f"min_points: expected >= 1, got {self.min_points}")
        positive("ground_window_m", self.ground_window_m)


def points_from_disparity(disparity_px, K, baseline_m: float, world_from_camera: Pose,
                          min_disparity_px: float = 0.5, stride: int = 1) -> np.ndarray:
    """World points of a left disparity map.

    Parameters
    ----------
    disparity_px : (H, W) array_like
        Left disparity [px], NaN where invalid; left (u, v) matches right (u - d, v).
    K : (3, 3) array_like
        Left camera intrinsics [px].
    baseline_m : float
        Stereo baseline [m].
    world_from_camera : Pose
        Pose of the left camera (OpenCV axes) in the world frame.
    min_disparity_px : float
        Smaller disparities are dropped.
    stride : int
        Use every ``stride``-th pixel in each direction.

    Returns
    -------
    (N, 3) ndarray
        World points (ENU) [m].

    Examples
    --------
    >>> from heteronav.geometry.pose import world_from_nadir_camera
    >>> K = np.array([[100.0, 0, 1], [0, 100.0, 1], [0, 0, 1]])
    >>> d = np.full((3, 3), 5.0)                      # f B / d = 100 * 0.1 / 5 = 2 m
    >>> p = points_from_disparity(d, K, 0.1, world_from_nadir_camera([0, 0, 2.5], 0, 0, 0))
    >>> np.round(p[4], 6).tolist()                    # the centre pixel: 2 m below the camera
    [0.0, 0.0, 0.5]
    """
    d = as_array("disparity_px", disparity_px, (None, None))
    K = as_array("K", K, (3, 3))
    positive("baseline_m", baseline_m)
    v, u = np.mgrid[0:d.shape[0]:stride, 0:d.shape[1]:stride]
    dd = d[::stride, ::stride]
    ok = np.isfinite(dd) & (dd > min_disparity_px)
    u, v, dd = u[ok].astype(float), v[ok].astype(float), dd[ok].astype(float)
    z = K[0, 0] * baseline_m / dd
    y = (v - K[1, 2]) / K[1, 1] * z
    x = (u - K[0, 2] - K[0, 1] * y / z) / K[0, 0] * z
    cam = np.stack([x, y, z], axis=1)
    return world_from_camera.apply(cam)


def fuse_elevation(points_list, grid: GridSpec, min_points: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Median elevation per cell over every point of every pair.

    Parameters
    ----------
    points_list : list of (N_k, 3) ndarray
        World points [m] of each pair.
    grid : GridSpec
    min_points : int
        Fewest points for a known cell.

    Returns
    -------
    elevation : (rows, cols) float32 ndarray
        Median z [m]; NaN where unknown.
    count : (rows, cols) int32 ndarray
        Points per cell.
    """
    pts = np.concatenate([np.asarray(p, float).reshape(-1, 3) for p in points_list]) if points_list else np.zeros((0, 3))
    elev = np.full(grid.shape, np.nan, np.float32)
    count = np.zeros(grid.shape, np.int32)
    if len(pts) == 0:
        return elev, count
    rc = grid.world_to_index(pts[:, :2])
    inside = grid.contains(rc)
    rc, z = rc[inside], pts[inside, 2]
    cell = rc[:, 0] * grid.cols + rc[:, 1]
    order = np.lexsort((z, cell))
    cell, z = cell[order], z[order]
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    n = np.diff(np.r_[starts, len(cell)])
    med = 0.5 * (z[starts + (n - 1) // 2] + z[starts + n // 2])
    flat_count = count.ravel()
    flat_count[cell[starts]] = n
    keep = n >= min_points
    elev.ravel()[cell[starts][keep]] = med[keep]
    return elev, count


def pit_mask(elevation: np.ndarray, grid: GridSpec, rules: HazardRules, ground_window_m: float) -> np.ndarray:
    """Cells deeper than ``rules.pit_depth_m`` below the median of their surroundings (NaN-aware)."""
    z = elevation.astype(np.float64)
    known = np.isfinite(z)
    if not known.any():
        return np.zeros(z.shape, bool)
    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    filled = z[tuple(idx)]
    win = max(int(round(ground_window_m / grid.resolution_m)) | 1, 3)
    # a median over a coarse subsample keeps this fast on large grids
    step = max(win // 15, 1)
    coarse = ndimage.median_filter(filled[::step, ::step], size=max(win // step, 3), mode="nearest")
    ground = ndimage.zoom(coarse, (z.shape[0] / coarse.shape[0], z.shape[1] / coarse.shape[1]), order=1)
    ground = ground[: z.shape[0], : z.shape[1]]
    return known & (ground - z > rules.pit_depth_m)


def build_terrain_map(disparities, Ks, baselines_m, poses, grid: GridSpec, rules: HazardRules | None = None,
                      config: TerrainBuildConfig | None = None) -> TerrainMap:
    """A :class:`TerrainMap` from a survey's stereo pairs.

    Parameters
    ----------
    disparities : list of (H, W) ndarray
        Left disparity of each pair [px], NaN = invalid.
    Ks : list of (3, 3) ndarray
        Left intrinsics of each pair.
    baselines_m : list of float
    poses : list of Pose
        ``world_from_camera`` of each pair's left camera.
    grid : GridSpec
        Output grid.
    rules : HazardRules, optional
    config : TerrainBuildConfig, optional

    Returns
    -------
    TerrainMap
        ``unknown`` marks cells with fewer than ``config.min_points`` points.

    Raises
    ------
    InputError
        If the lists differ in length, or no point falls on the grid.
    """
    rules = rules or HazardRules()
    config = config or TerrainBuildConfig()
    n = len(disparities)
    if not (len(Ks) == len(baselines_m) == len(poses) == n) or n == 0:
        raise InputError(f"disparities: expected equal, non-zero numbers of disparities, Ks, baselines and poses, "
                         f"got {n}, {len(Ks)}, {len(baselines_m)}, {len(poses)}")
    pts = []
    for d, K, b, p in zip(disparities, Ks, baselines_m, poses):
        d = np.asarray(d)
        stride = max(int(np.ceil(np.sqrt(d.size / config.max_points_per_pair))), 1)
        pts.append(points_from_disparity(d, K, b, p, config.min_disparity_px, stride))
    elev, _ = fuse_elevation(pts, grid, config.min_points)
    if not np.isfinite(elev).any():
        raise InputError("disparities: no valid point falls on the grid")
    if config.median_cells > 1:
        known = np.isfinite(elev)
        idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
        elev = ndimage.median_filter(elev[tuple(idx)], size=int(config.median_cells), mode="nearest")
        elev[~known] = np.nan
    pits = pit_mask(elev, grid, rules, config.ground_window_m)
    return terrain_map_from_elevation(elev, grid, rules, extra_hazard=pits)


__all__ = ["TerrainBuildConfig", "build_terrain_map", "fuse_elevation", "pit_mask", "points_from_disparity"]
