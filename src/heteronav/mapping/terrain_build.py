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

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from heteronav.checks import as_array, in_range, positive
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
    gate_sigma : float
        Outlier gate of the fusion, in standard deviations (:func:`fuse_weighted`).
    floor_sigma_m : float
        Height standard deviation added to every point's for the gate [m].
    sigma_d_px : float
        Disparity error of a matched pixel [px] (sub-pixel SGBM), for the depth variance.
    tie : bool
        Tie overlapping pairs to each other (:func:`tie_pairs`) before fusing.
    tie_offset_sigma_m, tie_slope_sigma : float
        The tie's prior on each pair's height offset [m] and tilt [m/m]: the telemetry's stated
        height error and ``tan`` of its attitude error (defaults: 2 cm, 0.2 deg).
    tie_shift_sigma_m : float, optional
        Also tie each pair's horizontal position (:func:`tie_pairs`' ``shift_sigma_m``: the prior on
        its shift, the telemetry's stated ground error [m]); None (default) ties heights only.
    raised : bool
        Also mark cells more than ``max_step_m`` above the local ground (:func:`raised_mask`).
    shadow : bool
        Unknown cells next to a hazard (its stereo shadow) are hazards too (:func:`shadow_mask`);
        they stay ``unknown``.
    dilate_cells : int
        Grow the hazard by this many cells over known ground (0 = off).
    shadow_reach : float
        How far the shadow rule reaches from a hazard through unknown cells, as a share of the
        rules' ``step_window_m`` (default 1).
    rim_percentile : float, optional
        The rim rule (:func:`rim_mask`), off by default (None): a known cell beside a hazard whose
        step exceeds the given percentile (e.g. 99.9) of the step over the map's open ground (cells
        away from every hazard) is a hazard too. Motion stereo turns it on
        (``MotionStereoConfig.rim_percentile``); the rig's map does not use it.
    fill_holes_cells : int
        Unknown patches of at most this many cells, and gaps at most 2 cells wide, enclosed by
        known flat ground (neighbours within the rules' ``max_step_m``), are sampling holes (cells
        that too few of a pair's subsampled points fell in), not unseen ground: they take the median
        of their known neighbours (:func:`fill_small_holes`). 0 (default) = off; :func:`tie_config`
        sets 2.
    """

    min_points: int = 3
    ground_window_m: float = 0.6
    min_disparity_px: float = 0.5
    max_points_per_pair: int = 400_000
    median_cells: int = 3
    gate_sigma: float = 3.0
    floor_sigma_m: float = 0.003
    sigma_d_px: float = 0.3
    tie: bool = True
    tie_offset_sigma_m: float = 0.02
    tie_slope_sigma: float = 0.0035
    tie_shift_sigma_m: float | None = None
    raised: bool = True
    shadow: bool = True
    dilate_cells: int = 0
    shadow_reach: float = 1.0
    fill_holes_cells: int = 0
    rim_percentile: float | None = None

    def __post_init__(self) -> None:
        if int(self.min_points) < 1:
            raise InputError(f"min_points: expected >= 1, got {self.min_points}")
        positive("ground_window_m", self.ground_window_m)
        if self.rim_percentile is not None:
            in_range("rim_percentile", self.rim_percentile, 0.0, 100.0)


def tie_config(sigma, height_m: float, *, shift: bool = True, **fields) -> TerrainBuildConfig:
    """A :class:`TerrainBuildConfig` whose pair tie takes its priors from the stated telemetry error.

    Parameters
    ----------
    sigma : heteronav.mapping.frames.TelemetrySigma
        Stated 1-sigma GNSS [m], altitude [m] and attitude [deg] error.
    height_m : float
        The camera's height above the ground [m] (an attitude error moves the ground by
        ``height tan(error)``).
    shift : bool
        Tie the pairs' horizontal positions too (``tie_shift_sigma_m``).
    **fields
        Other fields of the config (e.g. ``ground_window_m``).

    Returns
    -------
    TerrainBuildConfig
        ``tie_offset_sigma_m`` = the altitude sigma, ``tie_slope_sigma`` = ``tan`` of the attitude
        sigma, ``tie_shift_sigma_m`` = ``hypot(gps, height tan(attitude))`` (floors: 1 mm, 0.01 deg),
        ``fill_holes_cells`` = 2 (sampling holes filled).
    """
    positive("height_m", height_m)
    att = np.deg2rad(max(float(sigma.attitude_sigma_deg), 0.01))
    base = dict(tie_offset_sigma_m=max(float(sigma.altitude_sigma_m), 1e-3), tie_slope_sigma=float(np.tan(att)),
                fill_holes_cells=2)
    if shift:
        base["tie_shift_sigma_m"] = max(float(np.hypot(sigma.gps_sigma_m, height_m * np.tan(att))), 1e-3)
    base.update(fields)
    return TerrainBuildConfig(**base)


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


def pit_mask(elevation: np.ndarray, grid: GridSpec, rules: HazardRules, ground_window_m: float, *,
             ground: np.ndarray | None = None) -> np.ndarray:
    """Cells deeper than ``rules.pit_depth_m`` below the median of their surroundings (NaN-aware).

    ``ground``: the surroundings' median (:func:`local_ground`) when the caller already has it.
    """
    elevation = np.asarray(elevation)
    known = np.isfinite(elevation)
    if not known.any():
        return np.zeros(elevation.shape, bool)
    if ground is None:  # float64 medians of the float64 heights (local_ground gathers them so)
        ground = local_ground(elevation, known, grid, ground_window_m)
    del known
    return _beyond_ground(elevation, ground, rules.pit_depth_m, 1.0)


def raised_mask(elevation: np.ndarray, grid: GridSpec, rules: HazardRules, ground_window_m: float, *,
                ground: np.ndarray | None = None) -> np.ndarray:
    """Cells more than ``rules.max_step_m`` above the median of their surroundings (NaN-aware):
    the flat tops of boxes and walls, which neither the slope nor the step rule sees away from
    their edges (the mirror of :func:`pit_mask`; ``ground`` as there)."""
    elevation = np.asarray(elevation)
    known = np.isfinite(elevation)
    if not known.any():
        return np.zeros(elevation.shape, bool)
    if ground is None:  # float64 medians of the float64 heights (local_ground gathers them so)
        ground = local_ground(elevation, known, grid, ground_window_m)
    del known
    return _beyond_ground(elevation, ground, rules.max_step_m, -1.0)


def local_ground(z: np.ndarray, known: np.ndarray, grid: GridSpec, ground_window_m: float) -> np.ndarray:
    """(rows, cols) float64 median of each cell's surroundings over ``ground_window_m`` [m], unknown
    cells filled from their nearest known one; the median runs on a subsample (at most about 15
    cells a window side) and is bilinearly zoomed back, which keeps it fast on large grids.

    ``z`` may be float32 (the fused grid): only the subsample's cells are gathered, in float64, so
    the result is the one of ``z.astype(np.float64)`` without that copy or a filled full grid."""
    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    win = max(int(round(ground_window_m / grid.resolution_m)) | 1, 3)
    step = max(win // 15, 1)
    sub = z[tuple(idx[:, ::step, ::step])].astype(np.float64)  # = the filled grid's subsample
    del idx
    coarse = ndimage.median_filter(sub, size=max(win // step, 3), mode="nearest")
    ground = ndimage.zoom(coarse, (z.shape[0] / coarse.shape[0], z.shape[1] / coarse.shape[1]), order=1)
    return ground[: z.shape[0], : z.shape[1]]


def _beyond_ground(elevation: np.ndarray, ground: np.ndarray, limit: float, sign: float) -> np.ndarray:
    """``known & (sign * (ground - z) > limit)`` with ``z`` the elevation in float64, in blocks of
    rows (the float64 copy of one block at a time)."""
    out = np.empty(elevation.shape, bool)
    for r0 in range(0, elevation.shape[0], 256):
        z = elevation[r0:r0 + 256].astype(np.float64)
        out[r0:r0 + 256] = np.isfinite(z) & (sign * (ground[r0:r0 + 256] - z) > limit)
    return out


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
    pts, variances = [], []
    for d, K, b, p in zip(disparities, Ks, baselines_m, poses):
        d = np.asarray(d)
        stride = max(int(np.ceil(np.sqrt(d.size / config.max_points_per_pair))), 1)
        q = points_from_disparity(d, K, b, p, config.min_disparity_px, stride)
        depth = p.inverse().apply(q)[:, 2]
        pts.append(q)
        variances.append(disparity_variance(depth, float(np.asarray(K)[0, 0]), b, config.sigma_d_px))
    if config.tie and n > 1:
        pivots = np.array([p.translation[:2] for p in poses])
        tie = tie_pairs(pts, pivots, grid, config.tie_offset_sigma_m, config.tie_slope_sigma,
                        shift_sigma_m=config.tie_shift_sigma_m)
        pts = [tie.apply(k, q, pivots[k]) for k, q in enumerate(pts)]
    return build_terrain_from_points(pts, variances, grid, rules, config)


def _cell_groups(cell: np.ndarray, z: np.ndarray):
    """Sort points by (cell, z); return the sorted arrays, each group's start and size."""
    order = np.lexsort((z, cell))
    cell, z = cell[order], z[order]
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]]) if len(cell) else np.zeros(0, int)
    n = np.diff(np.r_[starts, len(cell)])
    return order, cell, z, starts, n


def fuse_weighted(points_list, variances_list, grid: GridSpec, min_points: int = 3, gate_sigma: float = 3.0,
                  floor_sigma_m: float = 0.003) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse-variance fusion of stereo points into cells, with an outlier gate.

    Each cell's robust centre is the median z of its points; a point is an outlier when it lies
    more than ``gate_sigma * sqrt(var_i + floor_sigma_m^2)`` from it (the floor stands for the
    relief inside a cell and the pose error, which no point's disparity error contains). The
    inliers are averaged with weights ``1 / var_i``; the cell's variance is ``1 / sum(1 / var_i)``
    (the measurement part only, as in elevation_mapping's fusion).

    Parameters
    ----------
    points_list : list of (N_k, 3) ndarray
        World points [m] of each pair.
    variances_list : list of (N_k,) ndarray
        Each point's height variance [m^2] (> 0).
    grid : GridSpec
    min_points : int
        Fewest inliers for a known cell.
    gate_sigma : float
        Outlier gate in standard deviations.
    floor_sigma_m : float
        Standard deviation added in quadrature to each point's for the gate only [m].

    Returns
    -------
    elevation : (rows, cols) float32 ndarray
        Weighted mean z [m]; NaN where unknown.
    variance : (rows, cols) float32 ndarray
        Variance of that mean [m^2]; NaN where unknown.
    count : (rows, cols) int32 ndarray
        Inlier points per cell.
    """
    if len(points_list) != len(variances_list):
        raise InputError(f"variances_list: expected one array per points array ({len(points_list)}), "
                         f"got {len(variances_list)}")
    elev = np.full(grid.shape, np.nan, np.float32)
    var_out = np.full(grid.shape, np.nan, np.float32)
    count = np.zeros(grid.shape, np.int32)
    if not points_list:
        return elev, var_out, count
    pts = np.concatenate([np.asarray(p, float).reshape(-1, 3) for p in points_list])
    var = np.concatenate([np.asarray(v, float).ravel() for v in variances_list])
    if len(var) != len(pts):
        raise InputError("variances_list: expected one variance per point")
    if len(pts) == 0:
        return elev, var_out, count
    if not np.all(var > 0):
        raise InputError("variances_list: expected positive variances")
    rc = grid.world_to_index(pts[:, :2])
    inside = grid.contains(rc) & np.isfinite(pts[:, 2])
    rc, z, var = rc[inside], pts[inside, 2], var[inside]
    order, cell, z, starts, n = _cell_groups(rc[:, 0] * grid.cols + rc[:, 1], z)
    var = var[order]
    med = 0.5 * (z[starts + (n - 1) // 2] + z[starts + n // 2])
    group = np.repeat(np.arange(len(starts)), n)
    keep = np.abs(z - med[group]) <= gate_sigma * np.sqrt(var + floor_sigma_m ** 2)
    w = np.where(keep, 1.0 / var, 0.0)
    sw = np.bincount(group, w, len(starts))
    swz = np.bincount(group, w * z, len(starts))
    nk = np.bincount(group, keep.astype(float), len(starts)).astype(int)
    good = (nk >= min_points) & (sw > 0)
    cells = cell[starts]
    count.ravel()[cells] = nk
    elev.ravel()[cells[good]] = swz[good] / sw[good]
    var_out.ravel()[cells[good]] = 1.0 / sw[good]
    return elev, var_out, count


@dataclass(frozen=True)
class PairTie:
    """Per-pair corrections from the overlaps: ``xy' = xy + shift_xy``, then
    ``z' = z + offset + slope_xy . (xy' - pivot_xy)``.

    Attributes
    ----------
    offset_m : (K,) ndarray
    slope_xy : (K, 2) ndarray
        dz/dx, dz/dy of each pair's correction [m/m].
    residual_before_m, residual_after_m : float
        RMS height disagreement of overlapping pairs on shared tie cells, before and after [m].
    links : int
        Shared (cell, pair, pair) observations used.
    shift_xy : (K, 2) ndarray, optional
        Horizontal shift of each pair's points (east, north) [m]; zeros when the tie solved heights
        only (the default; ``None`` reads as zeros).
    iterations : int
        Gauss-Newton iterations of the horizontal tie (0 without it).
    """

    offset_m: np.ndarray
    slope_xy: np.ndarray
    residual_before_m: float
    residual_after_m: float
    links: int
    shift_xy: np.ndarray | None = None
    iterations: int = 0

    def shift(self, k: int) -> np.ndarray:
        """(2,) pair ``k``'s horizontal shift [m] (zeros without one)."""
        return np.zeros(2) if self.shift_xy is None else np.asarray(self.shift_xy[k], float)

    def apply(self, k: int, points: np.ndarray, pivot_xy) -> np.ndarray:
        """Pair ``k``'s points with its correction applied (a copy)."""
        p = np.array(points, float, copy=True)
        if self.shift_xy is not None:
            p[:, :2] += self.shift_xy[k]
        d = p[:, :2] - np.asarray(pivot_xy, float)[None]
        p[:, 2] += self.offset_m[k] + d @ self.slope_xy[k]
        return p

    def to_dict(self) -> dict:
        """A JSON summary: the RMS disagreement before and after [m], links, the largest and RMS
        corrections (offset [m], tilt [deg], shift [m])."""
        sh = np.zeros((len(self.offset_m), 2)) if self.shift_xy is None else np.asarray(self.shift_xy)
        tilt = np.rad2deg(np.arctan(np.hypot(self.slope_xy[:, 0], self.slope_xy[:, 1]))) if len(self.slope_xy) else np.zeros(0)
        rms = lambda a: float(np.sqrt(np.mean(np.square(a)))) if len(a) else 0.0  # noqa: E731
        mx = lambda a: float(np.max(np.abs(a))) if len(a) else 0.0  # noqa: E731
        return {"residual_before_m": self.residual_before_m, "residual_after_m": self.residual_after_m,
                "links": self.links, "iterations": self.iterations,
                "offset_rms_m": rms(self.offset_m), "offset_max_m": mx(self.offset_m),
                "tilt_rms_deg": rms(tilt), "tilt_max_deg": mx(tilt),
                "shift_rms_m": rms(np.hypot(sh[:, 0], sh[:, 1])) if len(sh) else 0.0,
                "shift_max_m": mx(np.hypot(sh[:, 0], sh[:, 1])) if len(sh) else 0.0}

    def apply_scaled(self, k: int, points: np.ndarray, centre_m) -> np.ndarray:
        """Pair ``k``'s points with its tilt applied about the camera's ground point and its offset
        applied as a **depth scale** about the camera centre ``centre_m`` (a copy).

        For one moving camera the offset is mostly a scale error (the telemetry baseline's), which
        also stretches the points sideways in proportion to their distance from the nadir; scaling
        about the camera, ``p' = C + (1 + s)(p - C)`` with ``s = -offset / mean depth``, undoes both.
        """
        c = np.asarray(centre_m, float)
        p = np.array(points, float, copy=True)
        p[:, 2] += (p[:, :2] - c[None, :2]) @ self.slope_xy[k]
        depth = float(np.median(c[2] - p[:, 2])) if len(p) else 1.0
        s = -self.offset_m[k] / max(depth, 1e-6)
        return c[None] + (1.0 + s) * (p - c[None])


def tie_pairs(points_list, pivots_xy, grid: GridSpec, offset_sigma_m, slope_sigma, *, cell_m: float | None = None,
              min_points: int = 8, rounds: int = 6, shift_sigma_m=None, iterations: int = 8) -> PairTie:
    """Least-squares height offset and tilt per pair so that overlapping pairs agree on shared ground.

    Each pair's points are reduced to a median height per tie cell (``cell_m``, default 6 map
    cells). For every tie cell seen by two pairs ``k, l`` the equation
    ``(z_k + a_k + s_k . d_k) - (z_l + a_l + s_l . d_l) = 0`` is added, ``d`` being the cell's
    offset from each pair's pivot (its reference camera's ground position), and each pair's
    correction has the prior ``a_k ~ N(0, offset_sigma_k^2)``, ``s_k ~ N(0, slope_sigma_k^2)`` (the
    telemetry's stated height and tilt error), which fixes the gauge: the map keeps the mean height
    its telemetry gives it, but the pairs no longer step against each other. Disagreements beyond
    3 robust sigmas (relief edges seen with a lateral error) are dropped in up to ``rounds`` solves.

    With ``shift_sigma_m`` each pair also gets a horizontal shift ``u_k`` (its GNSS error and the
    ground shift of its attitude error, which move a pair's relief sideways: on a slope a shift reads
    as a height error, and obstacles seen by two pairs land at two places). This is DEM matching,
    solved by Gauss-Newton: each pair's tie-cell heights are resampled (bilinear) at ``x - u_k``,
    the equation gains ``- g . du_k`` on each side (``g`` the gradient of the pairs' mean surface at
    the cell; cells steeper than 45 deg, the sides of boxes and walls, give no equation: no linear
    model holds there), and the offsets, tilts and shift increments are solved jointly with the same
    robust rounds; the prior ``u_k ~ N(0, shift_sigma^2)`` fixes the common shift at the telemetry's
    mean, which no overlap can see. At most ``iterations`` solves, each step at most 2 tie cells.

    Parameters
    ----------
    points_list : list of (N_k, 3) ndarray
        World points of each pair [m].
    pivots_xy : (K, 2) array_like
        Pivot of each pair's tilt [m].
    grid : GridSpec
        The map grid (the tie cells are multiples of its cells).
    offset_sigma_m, slope_sigma : float or (K,) array_like
        Prior standard deviations of the offset [m] and of each slope component [m/m] (> 0).
    cell_m : float, optional
    min_points : int
        Fewest points of a pair in a tie cell for it to count.
    rounds : int
        Robust rounds (drop beyond 3 sigmas, solve again) of each solve.
    shift_sigma_m : float or (K,) array_like, optional
        Prior standard deviation of each pair's horizontal shift per axis [m] (> 0); None (default):
        heights only.
    iterations : int
        Gauss-Newton iterations of the horizontal tie.

    Returns
    -------
    PairTie
    """
    K = len(points_list)
    piv = np.asarray(pivots_xy, float).reshape(K, 2) if K else np.zeros((0, 2))
    so = np.broadcast_to(np.asarray(offset_sigma_m, float), (K,))
    ss = np.broadcast_to(np.asarray(slope_sigma, float), (K,))
    if K and (np.any(so <= 0) or np.any(ss <= 0)):
        raise InputError("offset_sigma_m: expected positive prior sigmas of the offset and the slope")
    cell = float(cell_m) if cell_m is not None else 6 * grid.resolution_m
    positive("cell_m", cell)
    tie_grid = GridSpec((max(int(np.ceil(grid.rows * grid.resolution_m / cell)), 1),
                         max(int(np.ceil(grid.cols * grid.resolution_m / cell)), 1)), cell,
                        (grid.origin_xy[0] - grid.resolution_m / 2 + cell / 2,
                         grid.origin_xy[1] + grid.resolution_m / 2 - cell / 2))
    obs_cell, obs_pair, obs_z = [], [], []
    for k, p in enumerate(points_list):
        p = np.asarray(p, float).reshape(-1, 3)
        if len(p) == 0:
            continue
        rc = tie_grid.world_to_index(p[:, :2])
        inside = tie_grid.contains(rc)
        if not inside.any():
            continue
        _, c, z, starts, n = _cell_groups(rc[inside, 0] * tie_grid.cols + rc[inside, 1], p[inside, 2])
        ok = n >= min_points
        med = 0.5 * (z[starts + (n - 1) // 2] + z[starts + n // 2])
        obs_cell.append(c[starts][ok])
        obs_pair.append(np.full(int(ok.sum()), k))
        obs_z.append(med[ok])
    zeros = PairTie(np.zeros(K), np.zeros((K, 2)), float("nan"), float("nan"), 0,
                    None if shift_sigma_m is None else np.zeros((K, 2)))
    if not obs_cell:
        return zeros
    oc, op, oz = np.concatenate(obs_cell), np.concatenate(obs_pair), np.concatenate(obs_z)
    if shift_sigma_m is not None:
        su = np.broadcast_to(np.asarray(shift_sigma_m, float), (K,))
        if np.any(~(su > 0)):
            raise InputError("shift_sigma_m: expected positive prior sigmas of the horizontal shift")
        return _tie_with_shifts(oc, op, oz, tie_grid, piv, so, ss, su, rounds, iterations) or zeros
    order = np.lexsort((op, oc))
    oc, op, oz = oc[order], op[order], oz[order]
    starts = np.flatnonzero(np.r_[True, oc[1:] != oc[:-1]])
    ends = np.r_[starts[1:], len(oc)]
    ia, ib = [], []
    for s0, e0 in zip(starts, ends):
        if e0 - s0 < 2:
            continue
        idx = np.arange(s0, e0)
        a, b = np.triu_indices(len(idx), 1)
        ia.append(idx[a])
        ib.append(idx[b])
    if not ia:
        return zeros
    ia, ib = np.concatenate(ia), np.concatenate(ib)
    cxy = tie_grid.cell_to_world(np.stack([oc // tie_grid.cols, oc % tie_grid.cols], 1).astype(float))
    da, db = cxy[ia] - piv[op[ia]], cxy[ib] - piv[op[ib]]
    rhs = -(oz[ia] - oz[ib])
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    M = len(ia)
    rows = np.repeat(np.arange(M), 6)
    cols = np.stack([3 * op[ia], 3 * op[ia] + 1, 3 * op[ia] + 2, 3 * op[ib], 3 * op[ib] + 1, 3 * op[ib] + 2], 1).ravel()
    vals = np.stack([np.ones(M), da[:, 0], da[:, 1], -np.ones(M), -db[:, 0], -db[:, 1]], 1).ravel()
    A = sparse.csr_matrix((vals, (rows, cols)), shape=(M, 3 * K))
    prior = np.stack([1 / so ** 2, 1 / ss ** 2, 1 / ss ** 2], 1).ravel()
    before = float(np.sqrt(np.mean(rhs ** 2)))
    w = np.ones(M)
    x = np.zeros(3 * K)
    noise = 1e-4  # variance of one tie equation [m^2]; re-estimated from the residuals each round
    for _ in range(max(int(rounds), 1)):
        Aw = A.multiply(w[:, None]).tocsr()
        N = (A.T @ Aw).tocsc() + sparse.diags(prior * noise)
        x = spsolve(N, A.T @ (w * rhs))
        r = rhs - A @ x
        new_noise = _tie_noise_var(r, w)
        scale = np.sqrt(new_noise)
        new_w = (np.abs(r) <= 3 * max(scale, 1e-4)).astype(float)
        if np.array_equal(new_w, w) and abs(new_noise - noise) <= 0.1 * noise:
            break
        w, noise = new_w, new_noise
    r = rhs - A @ x
    after = float(np.sqrt(np.mean(r[w > 0] ** 2))) if np.any(w > 0) else float("nan")
    x = x.reshape(K, 3)
    return PairTie(x[:, 0].copy(), x[:, 1:].copy(), before, after, int((w > 0).sum()))


def _shared_pairs(oc: np.ndarray, op: np.ndarray):
    """Indices (ia, ib) of every two observations of one tie cell by two pairs; ``oc``, ``op``
    sorted by (cell, pair)."""
    starts = np.flatnonzero(np.r_[True, oc[1:] != oc[:-1]]) if len(oc) else np.zeros(0, int)
    ends = np.r_[starts[1:], len(oc)]
    n = ends - starts
    ia, ib = [], []
    for m in np.unique(n[n >= 2]):  # cells seen by m pairs: all their pairs of observations at once
        s0 = starts[n == m]
        a, b = np.triu_indices(int(m), 1)
        ia.append((s0[:, None] + a[None]).ravel())
        ib.append((s0[:, None] + b[None]).ravel())
    if not ia:
        return np.zeros(0, int), np.zeros(0, int)
    return np.concatenate(ia), np.concatenate(ib)


#: Equations per block when the tie's normal equations are summed (bounds the temporaries: a block's
#: rows are built, reduced into the normal matrix and dropped).
TIE_BLOCK_EQUATIONS = 65536


def _tie_blocks(M: int, block: int | None = None):
    block = int(block or TIE_BLOCK_EQUATIONS)  # read at call time (the tests vary it)
    for s0 in range(0, M, block):
        yield slice(s0, min(s0 + block, M))


def _tie_normal(ka: np.ndarray, kb: np.ndarray, rows, w: np.ndarray, rhs: np.ndarray, K: int, nu: int):
    """The tie's normal equations ``J^T W J`` and ``J^T W rhs`` summed block by block, never ``J``.

    Equation ``i`` ties pair ``ka[i]`` to pair ``kb[i]`` (``ka != kb``): its Jacobian row is ``va``
    on pair ``ka[i]``'s ``nu`` unknowns and ``vb`` on pair ``kb[i]``'s, ``rows(sl) -> (va, vb)``
    giving them ((m, nu) each) for a slice of the equations. Per block of
    :data:`TIE_BLOCK_EQUATIONS` equations the ``nu x nu`` products are summed per pair (diagonal
    blocks) and per pair of pairs (off-diagonal blocks), so the memory is the blocks of ``N`` (which
    grow with the pairs that overlap, not with the equations) plus one block of rows.

    Parameters
    ----------
    ka, kb : (M,) int ndarray
        The two pairs of each equation.
    rows : callable
        ``rows(slice) -> (va, vb)``, (m, nu) float arrays.
    w : (M,) ndarray
        Weight of each equation (0: dropped).
    rhs : (M,) ndarray
    K, nu : int
        Pairs, and unknowns a pair.

    Returns
    -------
    (N, g)
        ``N`` (nu K, nu K) scipy.sparse CSC matrix, ``g`` (nu K,) ndarray.
    """
    from scipy import sparse

    lo, hi = np.minimum(ka, kb), np.maximum(ka, kb)
    keys, inv = np.unique(lo.astype(np.int64) * K + hi, return_inverse=True)
    inv = inv.ravel()
    off = np.zeros((len(keys), nu, nu))  # block (lo, hi): sum of w * v_lo v_hi^T
    diag = np.zeros((K, nu, nu))
    g = np.zeros((K, nu))
    for sl in _tie_blocks(len(ka)):
        va, vb = rows(sl)
        ww = w[sl]
        a, b, kk = ka[sl], kb[sl], inv[sl]
        swap = a > b  # the block is stored (lo, hi): v_lo v_hi^T
        vlo = np.where(swap[:, None], vb, va)
        vhi = np.where(swap[:, None], va, vb)
        wr = ww * rhs[sl]
        for i in range(nu):
            g[:, i] += np.bincount(a, wr * va[:, i], K) + np.bincount(b, wr * vb[:, i], K)
            for j in range(nu):
                diag[:, i, j] += (np.bincount(a, ww * va[:, i] * va[:, j], K)
                                  + np.bincount(b, ww * vb[:, i] * vb[:, j], K))
                off[:, i, j] += np.bincount(kk, ww * vlo[:, i] * vhi[:, j], len(keys))
    klo, khi = keys // K, keys % K
    e = np.arange(nu)
    ri, cj = np.repeat(e, nu), np.tile(e, nu)  # (i, j) of a block's entries, row-major
    r_d = (nu * np.arange(K)[:, None] + ri[None]).ravel()
    c_d = (nu * np.arange(K)[:, None] + cj[None]).ravel()
    r_o = (nu * klo[:, None] + ri[None]).ravel()
    c_o = (nu * khi[:, None] + cj[None]).ravel()
    ov = off.reshape(len(keys), -1).ravel()
    N = sparse.coo_matrix((np.r_[diag.ravel(), ov, ov], (np.r_[r_d, r_o, c_o], np.r_[c_d, c_o, r_o])),
                          shape=(nu * K, nu * K)).tocsc()
    return N, g.ravel()


def _tie_residual(ka, kb, rows, rhs: np.ndarray, x: np.ndarray, nu: int) -> np.ndarray:
    """``rhs - J x`` of :func:`_tie_normal`'s equations, block by block."""
    X = x.reshape(-1, nu)
    r = np.empty(len(ka))
    for sl in _tie_blocks(len(ka)):
        va, vb = rows(sl)
        r[sl] = rhs[sl] - np.einsum("ij,ij->i", va, X[ka[sl]]) - np.einsum("ij,ij->i", vb, X[kb[sl]])
    return r


def _robust_tie_solve(ka, kb, rows, rhs, K: int, nu: int, prior: np.ndarray, prior_mean: np.ndarray, rounds: int):
    """The tie's robust least squares: ``min |W (J x - rhs)|^2 + noise |x - prior_mean|^2_prior``,
    equations beyond 3 robust sigmas dropped, the noise re-estimated, at most ``rounds`` solves; the
    normal equations assembled per block (:func:`_tie_normal`), ``J`` never built. Returns (x,
    inlier weights, residuals)."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    M = len(ka)
    w = np.ones(M)
    x = np.zeros(nu * K)
    noise = 1e-4
    r = rhs
    for _ in range(max(int(rounds), 1)):
        N, g = _tie_normal(ka, kb, rows, w, rhs, K, nu)
        x = spsolve((N + sparse.diags(prior * noise)).tocsc(), g + noise * prior * prior_mean)
        r = _tie_residual(ka, kb, rows, rhs, x, nu)
        new_noise = _tie_noise_var(r, w)
        new_w = (np.abs(r) <= 3 * max(np.sqrt(new_noise), 1e-4)).astype(float)
        if np.array_equal(new_w, w) and abs(new_noise - noise) <= 0.1 * noise:
            break
        w, noise = new_w, new_noise
    return x, w, r


#: Steepest mean surface at a tie cell that still gives the horizontal tie an equation [m/m].
MAX_TIE_GRADIENT = 1.0


def _tie_with_shifts(oc, op, oz, tg: GridSpec, piv, so, ss, su, rounds: int, iterations: int) -> PairTie | None:
    """The horizontal tie of :func:`tie_pairs` (Gauss-Newton over resampled tie fields); each
    iteration's normal equations summed per block of equations (:func:`_robust_tie_solve`)."""
    K = len(piv)
    cell = tg.resolution_m
    fields = []  # each pair's tie-cell heights on its own box of the tie grid: (r0, c0, heights)
    for k in range(K):
        m = op == k
        if not m.any():
            fields.append(None)
            continue
        r, c = oc[m] // tg.cols, oc[m] % tg.cols
        f = np.full((r.max() - r.min() + 1, c.max() - c.min() + 1), np.nan)
        f[r - r.min(), c - c.min()] = oz[m]
        # a cell on the edge of a pair's cover holds its points only on one side: its median stands
        # for another place than the cell's centre, and the edges move with the shift. Edges out.
        inner = ndimage.binary_erosion(np.isfinite(f), border_value=0)
        f[~inner] = np.nan
        fields.append((int(r.min()), int(c.min()), f))
    u = np.zeros((K, 2))
    x = np.zeros((K, 5))
    before = after = float("nan")
    links = 0
    done = 0
    for it in range(max(int(iterations), 1)):
        cells, pairs, zs = [], [], []
        for k, fl in enumerate(fields):
            if fl is None:
                continue
            r0, c0, f = fl
            g = int(np.ceil(np.abs(u[k]).max() / cell)) + 1
            R, C = np.mgrid[r0 - g:r0 + f.shape[0] + g, c0 - g:c0 + f.shape[1] + g]
            ok = (R >= 0) & (R < tg.rows) & (C >= 0) & (C < tg.cols)
            R, C = R[ok], C[ok]
            # the pair's heights at x - u_k: rows grow southward
            src = np.stack([R - r0 + u[k, 1] / cell, C - c0 - u[k, 0] / cell])
            z, valid = _bilinear(f, src)
            cells.append(R[valid] * tg.cols + C[valid])
            pairs.append(np.full(int(valid.sum()), k))
            zs.append(z[valid])
        qc, qp, qz = np.concatenate(cells), np.concatenate(pairs), np.concatenate(zs)
        order = np.lexsort((qp, qc))
        qc, qp, qz = qc[order], qp[order], qz[order]
        ia, ib = _shared_pairs(qc, qp)
        if len(ia) == 0:
            return None
        rc = np.stack([qc // tg.cols, qc % tg.cols], 1)
        cxy = tg.cell_to_world(rc.astype(float))
        d = cxy - piv[qp]
        # the pairs' mean surface, corrected by the current offsets and tilts, and its gradient
        zc = qz + x[qp, 0] + np.sum(x[qp, 1:3] * d, 1)
        tot = np.bincount(qc, zc, tg.rows * tg.cols)
        cnt = np.bincount(qc, None, tg.rows * tg.cols)
        mean = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan).reshape(tg.shape)
        gy_r, gx_c = np.gradient(mean)  # NaN next to unknown cells: no equation there
        gx, gy = gx_c / cell, -gy_r / cell
        G = np.stack([gx.ravel()[qc], gy.ravel()[qc]], 1)
        usable = np.all(np.isfinite(G), 1) & (np.hypot(G[:, 0], G[:, 1]) <= MAX_TIE_GRADIENT)
        keep = usable[ia] & usable[ib]
        ia, ib = ia[keep], ib[keep]
        if len(ia) == 0:
            return None
        del rc, cxy, zc, tot, cnt, mean, gy_r, gx_c, gx, gy, usable, keep
        rhs = -(qz[ia] - qz[ib])
        ka, kb = qp[ia], qp[ib]

        def rows(sl, ia=ia, ib=ib, d=d, G=G):
            # one gradient per equation (the cell's): the mean of the two observations' (the same cell)
            Ga = 0.5 * (G[ia[sl]] + G[ib[sl]])
            va = np.c_[np.ones(len(Ga)), d[ia[sl]], -Ga]
            vb = np.c_[-np.ones(len(Ga)), -d[ib[sl]], Ga]
            return va, vb

        prior = np.stack([1 / so ** 2, 1 / ss ** 2, 1 / ss ** 2, 1 / su ** 2, 1 / su ** 2], 1).ravel()
        mean_prior = np.c_[np.zeros((K, 3)), -u].ravel()  # the prior holds u + du near zero
        sol, w, r = _robust_tie_solve(ka, kb, rows, rhs, K, 5, prior, mean_prior, rounds)
        if it == 0:
            before = float(np.sqrt(np.mean(rhs ** 2)))
        after = float(np.sqrt(np.mean(r[w > 0] ** 2))) if np.any(w > 0) else float("nan")
        links = int((w > 0).sum())
        sol = sol.reshape(K, 5)
        du = sol[:, 3:]
        step = np.hypot(du[:, 0], du[:, 1])
        du = du * np.minimum(1.0, 2 * cell / np.maximum(step, 1e-12))[:, None]
        x = np.c_[sol[:, :3], np.zeros((K, 2))]
        u = u + du
        done = it + 1
        if step.max() < 0.01 * cell:
            break
    return PairTie(x[:, 0].copy(), x[:, 1:3].copy(), before, after, links, u, done)


def _bilinear(f: np.ndarray, rc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``f`` (NaN = missing) at fractional (row, col) ``rc`` (2, N): the bilinear value, valid only
    where all four neighbours are known (on the cells themselves: exact)."""
    from scipy.ndimage import map_coordinates

    known = np.isfinite(f)
    filled = np.where(known, f, 0.0)
    rr, cc = rc
    inside = (rr > -0.5) & (rr < f.shape[0] - 0.5) & (cc > -0.5) & (cc < f.shape[1] - 0.5)
    z = map_coordinates(filled, rc, order=1, mode="nearest")
    k = map_coordinates(known.astype(float), rc, order=1, mode="nearest")
    # on a cell centre (an integer position) only that cell counts, as the unshifted summary
    near = (np.abs(rr - np.round(rr)) < 1e-9) & (np.abs(cc - np.round(cc)) < 1e-9)
    ri = np.clip(np.round(rr).astype(int), 0, f.shape[0] - 1)
    ci = np.clip(np.round(cc).astype(int), 0, f.shape[1] - 1)
    exact = near & inside & known[ri, ci]
    valid = exact | (inside & (k > 1 - 1e-9))
    out = np.where(exact, f[ri, ci] if f.size else 0.0, z)
    return out, valid


def _tie_noise_var(r: np.ndarray, w: np.ndarray) -> float:
    """Variance of one tie equation's noise (robust, from the current residuals), floored at (1 mm)^2."""
    rr = r[w > 0]
    if len(rr) == 0:
        return 1e-6
    return max(float((1.4826 * np.median(np.abs(rr))) ** 2), 1e-6)


def build_terrain_from_points(points_list, variances_list, grid: GridSpec, rules: HazardRules | None = None,
                              config: TerrainBuildConfig | None = None) -> TerrainMap:
    """A :class:`TerrainMap` from world points with per-point height variances (any stereo source).

    Inverse-variance fusion with an outlier gate (:func:`fuse_weighted`), the optional median
    filter, pits, and the layers of :func:`terrain_map_from_elevation`; the fused variance is the
    map's ``variance_m2``.

    Raises
    ------
    InputError
        If no point falls on the grid.
    """
    rules = rules or HazardRules()
    config = config or TerrainBuildConfig()
    elev, var, _ = fuse_weighted(points_list, variances_list, grid, config.min_points, config.gate_sigma,
                                 config.floor_sigma_m)
    return terrain_from_fused(elev, var, grid, rules, config)


def terrain_from_fused(elev: np.ndarray, var: np.ndarray, grid: GridSpec, rules: HazardRules | None = None,
                       config: TerrainBuildConfig | None = None, *, band_rows: int | None = None,
                       overwrite: bool = False) -> TerrainMap:
    """The layers of :func:`build_terrain_from_points` from its fused grid (:func:`fuse_weighted`'s
    (H, W) elevation [m] and variance [m^2], NaN unknown): hole filling, median, pits, raised tops,
    the layers of :func:`terrain_map_from_elevation` (in bands of ``band_rows`` rows, default
    :func:`band_rows_for` the grid's width: :func:`terrain_map_in_bands`), dilation and shadows.

    ``overwrite``: the hole filling may write into ``elev`` and ``var`` (float32 arrays the caller
    gives up) instead of copying them (8 bytes a cell less at the peak); the map is the same.

    Raises
    ------
    InputError
        If no cell is known.
    """
    rules = rules or HazardRules()
    config = config or TerrainBuildConfig()
    if not np.isfinite(elev).any():
        raise InputError("points_list: no valid point falls on the grid")
    if config.fill_holes_cells > 0:
        elev, var = fill_small_holes(elev, var, int(config.fill_holes_cells), rules.max_step_m, copy=not overwrite)
    known = np.isfinite(elev)
    if config.median_cells > 1:
        idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
        filled = elev[tuple(idx)]
        del idx
        elev = ndimage.median_filter(filled, size=int(config.median_cells), mode="nearest")
        del filled
        elev[~known] = np.nan
    known = np.isfinite(elev)
    # one median of the surroundings for both rules (it is most of their cost on a field-size grid);
    # float64 medians of the float64 heights, gathered from the float32 grid (local_ground)
    ground = local_ground(elev, known, grid, config.ground_window_m) if known.any() else None
    del known
    extra = pit_mask(elev, grid, rules, config.ground_window_m, ground=ground)
    if config.raised:
        extra |= raised_mask(elev, grid, rules, config.ground_window_m, ground=ground)
    del ground  # 8 bytes a cell, not needed by the layers
    tm = terrain_map_in_bands(elev, grid, rules, extra_hazard=extra, variance_m2=var,
                              band_rows=band_rows_for(grid.cols) if band_rows is None else int(band_rows),
                              own_variance=overwrite)
    hazard = tm.hazard
    if config.dilate_cells > 0:
        hazard = ndimage.binary_dilation(hazard, iterations=int(config.dilate_cells)) & ~tm.unknown
    if config.rim_percentile is not None:
        hazard = hazard | rim_mask(hazard, tm.step_m, tm.unknown, grid, rules, config.rim_percentile)
    if config.shadow:
        hazard = hazard | shadow_mask(hazard, tm.unknown, grid, rules, config.shadow_reach)
    if hazard is tm.hazard:
        return tm
    cost = tm.cost.copy()
    cost[hazard] = np.inf
    return dataclasses.replace(tm, hazard=hazard, cost=cost)


#: Rows of a band of :func:`terrain_map_in_bands` (its halo comes on top), at most.
BAND_ROWS = 512
#: Cells of a band (rows x columns, without the halo): wider grids get fewer rows a band, so that a
#: band's temporaries (about 100 bytes a cell) do not grow with the map's width.
BAND_CELLS = 512 * 1664


def band_rows_for(cols: int) -> int:
    """Rows of a band of :func:`terrain_map_in_bands` on a grid of ``cols`` columns:
    :data:`BAND_CELLS` / ``cols``, between 64 and :data:`BAND_ROWS` (512 up to the field's 1664
    columns, 256 on field4's 3320)."""
    return int(min(BAND_ROWS, max(64, BAND_CELLS // max(int(cols), 1))))


def _band_halo(rules: HazardRules, resolution_m: float) -> int:
    """Rows on each side of a band that :func:`~heteronav.mapping.terrain.slope_step_roughness`
    reaches: the Gaussian's radius (scipy's ``truncate`` 4), the gradient's cell, the step window."""
    sigma = max(rules.slope_window_m / resolution_m, 0.5)
    win = max(int(round(rules.step_window_m / resolution_m)), 2)
    return int(4.0 * sigma + 0.5) + 1 + win + 2


def terrain_map_in_bands(elevation: np.ndarray, grid: GridSpec, rules: HazardRules | None = None, *,
                         extra_hazard: np.ndarray | None = None, variance_m2: np.ndarray | None = None,
                         band_rows: int | None = None, own_variance: bool = False) -> TerrainMap:
    """:func:`~heteronav.mapping.terrain.terrain_map_from_elevation` computed in bands of
    ``band_rows`` rows, each with a halo of the rows its filters reach: the same map, in the memory of
    the output layers and one band (``terrain_map_from_elevation`` on the whole grid peaks at about
    100 bytes a cell: float64 copies, the filters' outputs; the layers themselves are 26).

    The unknown cells (NaN) are filled from their nearest known cell on the whole grid first, as
    ``terrain_map_from_elevation`` does, so each band sees the same filled elevation; the filters
    (Gaussian, gradient, maximum, minimum, uniform) are local, so a band's core rows get the whole
    grid's values. (The roughness's running mean may differ in the last bits, from where its sum
    starts.)

    Parameters
    ----------
    elevation : (H, W) float ndarray
        Elevation [m], NaN unknown.
    grid : GridSpec
    rules : HazardRules, optional
    extra_hazard : (H, W) bool ndarray, optional
    variance_m2 : (H, W) float ndarray, optional
    band_rows : int, optional
        Rows a band (>= 1); default :func:`band_rows_for` the grid's width.
    own_variance : bool
        ``variance_m2`` (float32) is the caller's to give up: its unknown cells are set to NaN in
        place and it becomes the map's variance, instead of a copy.

    Returns
    -------
    TerrainMap
    """
    rules = rules or HazardRules()
    z = np.asarray(elevation)
    if band_rows is None:
        band_rows = band_rows_for(grid.cols)
    if z.shape != grid.shape or int(band_rows) >= grid.rows:
        return terrain_map_from_elevation(z, grid, rules, extra_hazard=extra_hazard, variance_m2=variance_m2)
    unk = ~np.isfinite(z)
    if unk.all():
        raise InputError("elevation: no known cell")
    filled = z
    if unk.any():
        idx = ndimage.distance_transform_edt(unk, return_distances=False, return_indices=True)
        filled = z[tuple(idx)]  # the values terrain_map_from_elevation fills in (its float64 copy holds the same)
        del idx
    H = grid.rows
    halo = _band_halo(rules, grid.resolution_m)
    out = {k: np.empty(grid.shape, np.float32) for k in ("elevation", "slope_rad", "step_m", "roughness_m", "cost")}
    hazard = np.empty(grid.shape, bool)
    for r0 in range(0, H, int(band_rows)):
        r1 = min(r0 + int(band_rows), H)
        a, b = max(r0 - halo, 0), min(r1 + halo, H)
        band = GridSpec((b - a, grid.cols), grid.resolution_m, (grid.origin_xy[0], grid.origin_xy[1] - a * grid.resolution_m))
        t = terrain_map_from_elevation(filled[a:b], band, rules,
                                       extra_hazard=None if extra_hazard is None else extra_hazard[a:b])
        for k in out:
            out[k][r0:r1] = getattr(t, k)[r0 - a:r1 - a]
        hazard[r0:r1] = t.hazard[r0 - a:r1 - a]
        del t
    del filled
    # what terrain_map_from_elevation does with its unknown cells (none in the filled bands)
    hazard &= ~unk
    out["cost"][hazard | unk] = np.inf
    out["elevation"][unk] = np.nan
    var = None
    if variance_m2 is not None:
        var = np.asarray(variance_m2, np.float32)
        if not (own_variance and var is variance_m2):
            var = var.copy()
        var[unk] = np.nan
    return TerrainMap(grid, out["elevation"], out["slope_rad"], out["step_m"], out["roughness_m"], hazard, unk,
                      out["cost"], rules, var)


def fill_small_holes(elevation: np.ndarray, variance: np.ndarray, max_cells: int,
                     max_range_m: float = np.inf, *, copy: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Sampling holes filled: unknown cells of a 4-connected patch of at most ``max_cells`` cells, or
    of a gap at most 2 cells wide between known cells (a binary closing of the known cells), not
    on the grid's edge, where the known cells around the whole unknown patch agree within
    ``max_range_m`` (flat ground: a gap between a box's top and the ground beside it is a stereo
    shadow and stays unknown). Each takes
    the median of its known neighbours and the largest of their variances. Returns copies
    (elevation [m], variance [m^2]), (H, W) float32.

    A field rig pair's points are subsampled (``max_points_per_pair``); where a single pair sees
    the ground obliquely, a lattice of cells gets fewer than ``min_points`` points. Planners block
    unknown cells and inflate them by the robot's radius, so such a lattice closed whole corners of
    a field crop to the planner (every start there was "in the robot-radius margin").

    ``copy=False``: float32 inputs are filled in place (and returned) instead of copied."""
    z = np.array(elevation, np.float32, copy=True if copy else None)
    v = np.array(variance, np.float32, copy=True if copy else None)
    unk = ~np.isfinite(z)
    if not unk.any() or max_cells < 1:
        return z, v
    lab, n = ndimage.label(unk)
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    ok = sizes <= max_cells
    ok[0] = False
    cand = ok[lab] | (unk & ndimage.binary_closing(~unk, np.ones((3, 3), bool), border_value=1))
    edge = np.zeros(z.shape, bool)
    edge[0], edge[-1], edge[:, 0], edge[:, -1] = True, True, True, True
    cand &= ~np.isin(lab, np.unique(lab[edge]))  # unknown reaching the grid's edge: unseen ground
    cells = np.argwhere(cand)
    if len(cells) == 0:
        return z, v
    pad_z = np.pad(z, 1, constant_values=np.nan)
    pad_v = np.pad(v, 1, constant_values=np.nan)
    offs = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    nz = np.stack([pad_z[cells[:, 0] + 1 + dr, cells[:, 1] + 1 + dc] for dr, dc in offs], 1)
    nv = np.stack([pad_v[cells[:, 0] + 1 + dr, cells[:, 1] + 1 + dc] for dr, dc in offs], 1)
    has = np.isfinite(nz).any(1)
    cells, nz, nv = cells[has], nz[has], nv[has]
    # flat: all the known cells around the whole unknown patch agree (a shadow between a box's top and
    # the ground has both beside it)
    comp = lab[cells[:, 0], cells[:, 1]]
    hi = np.full(n + 1, -np.inf)
    lo = np.full(n + 1, np.inf)
    np.maximum.at(hi, comp, np.nanmax(nz, 1))
    np.minimum.at(lo, comp, np.nanmin(nz, 1))
    flat = (hi - lo)[comp] <= max_range_m
    cells, nz, nv = cells[flat], nz[flat], nv[flat]
    z[cells[:, 0], cells[:, 1]] = np.nanmedian(nz, 1)
    v[cells[:, 0], cells[:, 1]] = np.nanmax(nv, 1)
    return z, v


def rim_mask(hazard: np.ndarray, step_m: np.ndarray, unknown: np.ndarray, grid: GridSpec, rules: HazardRules,
             percentile: float = 99.9) -> np.ndarray:
    """(H, W) bool: the rim rule, known cells beside a hazard (4-neighbours) whose step [m] exceeds
    what the map's open ground shows, i.e. the ``percentile`` of the step over the known cells
    further than ``step_window_m`` + 2 cells from every hazard (at most the rules' ``max_step_m``;
    nothing without open ground).

    Why: a step in a map from images is softer than the truth's (each cell the mean of its
    points, a few centimetres of matching window, pairs fused with their small relative errors),
    so the foot of a box's or a hill's edge reads as a step below the limit, and any horizontal
    error of the map moves the rim out of the truth's on one side. A hazard's neighbour with a
    step no open ground reaches belongs to that edge (hysteresis thresholding: the limit seeds,
    the ground's own relief bounds the growth). One ring only, and never into open ground: on
    the lab's single camera, cells beside a hazard have a median step of 3 mm, the open floor
    reaches 6-9 mm at its 99.9th percentile.
    """
    hz = np.asarray(hazard, bool)
    unk = np.asarray(unknown, bool)
    if not hz.any():
        return np.zeros_like(hz)
    win = max(int(round(rules.step_window_m / grid.resolution_m)), 2) + 2
    open_ground = ~ndimage.maximum_filter(hz, size=2 * win + 1, mode="constant") & ~unk
    if not open_ground.any():
        return np.zeros_like(hz)
    limit = min(float(np.percentile(step_m[open_ground], float(percentile))), rules.max_step_m)
    beside = ndimage.binary_dilation(hz) & ~hz & ~unk
    return beside & (step_m > limit)


def shadow_mask(hazard: np.ndarray, unknown: np.ndarray, grid: GridSpec, rules: HazardRules,
                reach_share: float = 1.0) -> np.ndarray:
    """Unknown cells within ``reach_share * rules.step_window_m`` of a hazard, reached through unknown
    cells: the stereo shadow of a step (the side of a box no pair sees) is part of the obstacle."""
    reach = max(int(round(reach_share * rules.step_window_m / grid.resolution_m)), 1)
    grown = hazard.copy()
    for _ in range(reach):
        grown = ndimage.binary_dilation(grown) & (grown | unknown)
    return grown & unknown


def disparity_variance(depth_m: np.ndarray, focal_px: float, baseline_m: float, sigma_d_px) -> np.ndarray:
    """Depth variance of stereo points: ``sigma_Z = Z^2 sigma_d / (f B)`` [m^2] (first-order error
    propagation of ``Z = f B / d``); ``sigma_d_px`` is a scalar or one value per point [px]."""
    z = np.asarray(depth_m, float)
    return (z * z * np.asarray(sigma_d_px, float) / (focal_px * baseline_m)) ** 2


__all__ = ["MAX_TIE_GRADIENT", "PairTie", "TerrainBuildConfig", "build_terrain_from_points", "build_terrain_map",
           "disparity_variance", "band_rows_for", "fill_small_holes", "fuse_elevation", "fuse_weighted", "pit_mask", "points_from_disparity", "rim_mask", "terrain_from_fused",
           "terrain_map_in_bands", "tie_config", "tie_pairs"]
