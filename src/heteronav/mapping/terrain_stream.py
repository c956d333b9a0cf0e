"""Rig-stereo terrain in flat memory: per-pair tasks to disk, a tie from small summaries, fusion per tile.

:func:`heteronav.mapping.terrain_build.build_terrain_map` takes every pair's disparity at once and
concatenates every pair's points (about 13 MB a pair at the default 400,000 points): a 288-pair
field survey needs 10 GB. :func:`terrain_from_rig_pairs` computes the same map without holding
the survey:

1. **Per pair** (:func:`pair_points_task`, one task per rig pair on the executor): the disparity
   (the stereo module's ``survey`` preset, or the simulator's exact one), the pair's world points
   and their height variances exactly as ``build_terrain_map`` computes them
   (:func:`~heteronav.mapping.terrain_build.points_from_disparity`,
   :func:`~heteronav.mapping.terrain_build.disparity_variance`), written to one ``.npz`` per pair;
   the task returns only the pair's bounding box and its *tie summary*: the median height of its
   points in each tie cell holding at least 8 of them (what
   :func:`~heteronav.mapping.terrain_build.tie_pairs` reduces each pair to).
2. **The tie** (this process): :func:`~heteronav.mapping.terrain_build.tie_pairs` on the summaries
   (one point per tie cell at its median height, ``min_points=1``): the same equations, so the same
   offsets and tilts, from a few kilobytes a pair.
3. **Fusion per tile** (:func:`fuse_tile_task`, one task per tile of ``TILE_CELLS`` cells): the
   points of the pairs whose boxes reach the tile, tied, restricted to the tile's cells, fused by
   :func:`~heteronav.mapping.terrain_build.fuse_weighted`, written to one ``.npz`` per tile, which
   this process reads into the grid one at a time (and removes). A cell's fusion uses only that
   cell's points, so tiles need no overlap and the fused grid is the one-shot fusion's, cell for cell.
4. **The layers** (this process): the fused elevation and variance go through
   :func:`~heteronav.mapping.terrain_build.terrain_from_fused` (the layers of
   ``build_terrain_from_points``): the same median filter, pits, raised tops, slopes, steps and
   shadows as the one-shot build. These work on the map grid, not on points: the fusion of one
   point per known cell, which ``build_terrain_from_points`` would do first (building, sorting and
   grouping a point per cell: about 130 bytes a cell at its peak), is done on the grid itself
   (:func:`_one_point_fusion`: the same floats).

The result equals ``build_terrain_map`` on the same disparities (tested); memory is one pair per
worker, one tile's points, and the map grid. A Dask cluster's workers must see ``work_dir``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.mapping.parallel_tasks import work_folder
from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import HazardRules, TerrainMap
from heteronav.mapping.terrain_build import TerrainBuildConfig

#: Side of a fusion tile [cells].
TILE_CELLS = 384
#: Fewest points of a pair in a tie cell for it to count (``tie_pairs``' default).
TIE_MIN_POINTS = 8
#: Rows of a block of the grid-wide steps done here in blocks (their temporaries: one block's).
BLOCK_ROWS = 256
#: Tie cell side in map cells (``tie_pairs``' default ``cell_m`` = 6 map cells).
TIE_CELLS = 6


def release_freed_memory() -> None:
    """Hand the C heap's free pages back to the system (glibc's ``malloc_trim(0)``; nothing elsewhere).

    NumPy's large arrays come from the C heap; once freed, glibc keeps their pages for reuse, so a
    step's temporaries (the tie's equations, a tile's points) stay in the process's resident memory
    through the next steps. Called after the tie and at the end of each pair and tile task.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):  # not glibc
        return
    trim.argtypes = [ctypes.c_size_t]
    trim(0)


def tie_grid(grid: GridSpec) -> GridSpec:
    """The tie cells of :func:`~heteronav.mapping.terrain_build.tie_pairs` (its default ``cell_m``) over ``grid``."""
    cell = TIE_CELLS * grid.resolution_m
    return GridSpec((max(int(np.ceil(grid.rows * grid.resolution_m / cell)), 1),
                     max(int(np.ceil(grid.cols * grid.resolution_m / cell)), 1)), cell,
                    (grid.origin_xy[0] - grid.resolution_m / 2 + cell / 2,
                     grid.origin_xy[1] + grid.resolution_m / 2 - cell / 2))


def tie_summary(points: np.ndarray, tg: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """(cells, median z) of the tie cells holding at least :data:`TIE_MIN_POINTS` of ``points``."""
    if len(points) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    rc = tg.world_to_index(points[:, :2])
    inside = tg.contains(rc)
    if not inside.any():
        return np.zeros(0, np.int64), np.zeros(0)
    cell = rc[inside, 0] * tg.cols + rc[inside, 1]
    z = points[inside, 2]
    order = np.lexsort((z, cell))
    cell, z = cell[order], z[order]
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    n = np.diff(np.r_[starts, len(cell)])
    ok = n >= TIE_MIN_POINTS
    med = 0.5 * (z[starts + (n - 1) // 2] + z[starts + n // 2])
    return cell[starts][ok], med[ok]


def pair_points_task(item, *, out_dir: str, grid: dict, config: TerrainBuildConfig | None = None, post=None) -> dict:
    """One rig pair's world points and height variances to ``out_dir/<name>.npz``, and its tie summary.

    Parameters
    ----------
    item : dict
        ``name``; ``left``, ``right`` (image files), ``max_disp`` and optionally ``min_disp`` [px] for
        stereo (:func:`~heteronav.mapping.parallel_tasks.min_disparity`), or
        ``disparity`` (a ``.npy`` of the exact disparity); ``focal_px``, ``baseline_m``; ``K`` (3, 3)
        [px]; ``pose``: the left camera's world-from-camera :class:`Pose` (ENU, metres);
        ``keep_disparity``: also write the disparity to ``<name>_disparity.npy``.
    out_dir : str
    grid : dict
        The map grid (:meth:`GridSpec.to_dict`), for the tie cells.
    config : TerrainBuildConfig, optional
        ``max_points_per_pair``, ``min_disparity_px``, ``sigma_d_px`` are used.
    post : PostProcess, optional
        The stereo post-processing (the terrain stage passes ``MATCH_POST``).

    Returns
    -------
    dict
        ``points`` (the file), ``n``, ``bbox`` (x0, x1, y0, y1) [m] or None, ``tie_cells`` (M,),
        ``tie_z`` (M,) [m], and ``disparity`` (its file) when kept.
    """
    from heteronav.io.arrays import read_npy
    from heteronav.io.atomic import atomic_path, write_npy
    from heteronav.mapping.parallel_tasks import pair_disparity_task
    from heteronav.mapping.terrain_build import disparity_variance, points_from_disparity

    config = config or TerrainBuildConfig()
    if item.get("keep_disparity") and post is not None and post.stride_px > 1:
        # the kept disparity is shown whole (the report's picture): refined on every pixel, which
        # gives the same values on the strided pixels the points use
        post = replace(post, stride_px=1)
    if item.get("disparity"):
        d = read_npy(item["disparity"], f"stereo/{Path(item['disparity']).name}", ndim=2)
    else:
        d = pair_disparity_task((item["left"], item["right"], int(item["max_disp"]), float(item["focal_px"]),
                                 float(item["baseline_m"]), int(item.get("min_disp", 0))), post=post)
    d = np.asarray(d)
    K = np.asarray(item["K"], float)
    b = float(item["baseline_m"])
    pose = item["pose"]
    stride = max(int(np.ceil(np.sqrt(d.size / config.max_points_per_pair))), 1)
    q = points_from_disparity(d, K, b, pose, config.min_disparity_px, stride)
    depth = pose.inverse().apply(q)[:, 2]
    var = disparity_variance(depth, float(K[0, 0]), b, config.sigma_d_px)
    out = Path(out_dir) / f"{item['name']}.npz"
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, points=q, var=var)
    cells, tz = tie_summary(q, tie_grid(GridSpec.from_dict(grid)))
    res = {"points": str(out), "n": int(len(q)), "tie_cells": cells, "tie_z": tz,
           "bbox": None if len(q) == 0 else (float(q[:, 0].min()), float(q[:, 0].max()),
                                            float(q[:, 1].min()), float(q[:, 1].max()))}
    if item.get("keep_disparity"):
        res["disparity"] = str(write_npy(Path(out_dir) / f"{item['name']}_disparity.npy", d.astype(np.float32)))
    del d, q, depth, var
    release_freed_memory()  # the pair's disparity and points: not held while the worker waits
    return res


def fuse_tile_task(item, *, grid: dict, min_points: int, gate_sigma: float, floor_sigma_m: float,
                   out_dir: str | None = None):
    """Fuse the points of one tile of the map (:func:`~heteronav.mapping.terrain_build.fuse_weighted`).

    Parameters
    ----------
    item : ((r0, r1, c0, c1), list of (str, offset, (sx, sy), (px, py)[, (ux, uy)]))
        The tile's rows and columns on the map grid, and each pair reaching it: its points file and
        its tie correction ``xy += u``, ``z += offset + s . (xy - p)`` (zeros without a tie; no ``u``:
        no horizontal shift), in pair order.
    grid : dict
        The map grid.
    out_dir : str, optional
        Write the tile's arrays to ``out_dir/tile_r<r0>_c<c0>.npz`` (``elevation``, ``variance``,
        ``count``; temporary name, then rename) and return that file's name instead of the arrays:
        the calling process then reads one tile at a time instead of receiving every tile at once.

    Returns
    -------
    (elevation, variance, count) or str
        (r1 - r0, c1 - c0) float32, float32, int32 arrays of the tile, or their file (``out_dir``).
    """
    from heteronav.mapping.terrain_build import fuse_weighted

    g = GridSpec.from_dict(grid)
    (r0, r1, c0, c1), pairs = item
    tile = GridSpec((r1 - r0, c1 - c0), g.resolution_m, tuple(g.cell_to_world(np.array([[r0, c0]], float))[0]))
    pts_list, var_list = [], []
    for path, offset, slope, pivot, *shift in pairs:
        with np.load(path, allow_pickle=False) as z:
            p, v = z["points"], z["var"]
        if shift:  # PairTie.apply: the horizontal shift first
            p = np.c_[p[:, :2] + np.asarray(shift[0], float), p[:, 2]]
        rc = g.world_to_index(p[:, :2])
        m = (rc[:, 0] >= r0) & (rc[:, 0] < r1) & (rc[:, 1] >= c0) & (rc[:, 1] < c1)
        if not m.any():
            continue
        p, v, rc = p[m], v[m], rc[m]
        # PairTie.apply's arithmetic, in its order (the same floats)
        zc = p[:, 2] + (offset + (p[:, :2] - np.asarray(pivot, float)) @ np.asarray(slope, float))
        # each point stands at its cell's centre on the tile grid (the cell is all the fusion uses of x, y)
        xy = tile.cell_to_world((rc - [r0, c0]).astype(float))
        pts_list.append(np.c_[xy, zc])
        var_list.append(v)
    fused = fuse_weighted(pts_list, var_list, tile, min_points, gate_sigma, floor_sigma_m)
    del pts_list, var_list
    release_freed_memory()  # the tile's points: not held while the worker waits
    if out_dir is None:
        return fused
    from heteronav.io.atomic import atomic_path

    out = Path(out_dir) / f"tile_r{r0}_c{c0}.npz"
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, elevation=fused[0], variance=fused[1], count=fused[2])
    return str(out)


def _one_point_fusion(elev: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~heteronav.mapping.terrain_build.fuse_weighted` of one point per known cell at height
    ``elev`` with variance ``var`` ((H, W) float32, NaN unknown), on the grid itself: the same
    arithmetic (weight ``1 / var``, ``(w z) / w``, ``1 / w`` in float64, then float32), so the same
    floats, without building, sorting and grouping a point per cell. Works in place, in blocks of
    :data:`BLOCK_ROWS` rows (its float64 temporaries: one block's); returns (elevation, variance)."""
    for r0 in range(0, elev.shape[0], BLOCK_ROWS):
        e, v = elev[r0:r0 + BLOCK_ROWS], var[r0:r0 + BLOCK_ROWS]  # views: written in place
        known = np.isfinite(e)
        z = e[known].astype(np.float64)
        w = 1.0 / v[known].astype(np.float64)
        good = w > 0  # fuse_weighted's sw > 0
        e[known] = np.where(good, (w * z) / w, np.nan)
        v[known] = np.where(good, 1.0 / w, np.nan)
    return elev, var


def _tiles(grid: GridSpec, size: int):
    for r0 in range(0, grid.rows, size):
        for c0 in range(0, grid.cols, size):
            yield r0, min(r0 + size, grid.rows), c0, min(c0 + size, grid.cols)


def fuse_point_files(entries, grid: GridSpec, rules: HazardRules | None = None,
                     config: TerrainBuildConfig | None = None, *, executor=None, work_dir, progress=None,
                     tile_cells: int = TILE_CELLS) -> TerrainMap:
    """Steps 3 and 4 of the module notes: the pairs' point files fused per tile, then the layers.

    Parameters
    ----------
    entries : list of (str, bbox, offset, (sx, sy), (px, py), (ux, uy) or None)
        Per pair: its ``.npz`` (``points`` (N, 3) world [m], ``var`` (N,) [m^2]), its bounding box
        (x0, x1, y0, y1) [m] or None (no point), and its tie correction as :func:`fuse_tile_task`
        applies it (zeros and None: the points as written).
    grid : GridSpec
        The map grid.
    rules : HazardRules, optional
    config : TerrainBuildConfig, optional
    executor : heteronav.parallel.Executor, optional
    work_dir : path-like
        An existing folder for the tiles' files (removed as they are read).
    progress : ProgressHook, optional
    tile_cells : int
        Side of a fusion tile [cells].

    Returns
    -------
    TerrainMap
        ``build_terrain_from_points`` of the (corrected) points, cell for cell.
    """
    from heteronav.mapping.terrain_build import terrain_from_fused
    from heteronav.parallel import run_map

    rules = rules or HazardRules()
    config = config or TerrainBuildConfig()
    gd = grid.to_dict()
    tiles = []
    for r0, r1, c0, c1 in _tiles(grid, int(tile_cells)):
        # the tile's extent grown by a cell: a box test that can only keep too many pairs
        (x0, y1), (x1, y0) = grid.cell_to_world(np.array([[r0 - 1.5, c0 - 1.5], [r1 + 0.5, c1 + 0.5]], float))
        reach = []
        for path, b, off, sl, piv, u in entries:
            if b is None:
                continue
            ux, uy = (0.0, 0.0) if u is None else u
            if b[0] + ux <= x1 and b[1] + ux >= x0 and b[2] + uy <= y1 and b[3] + uy >= y0:
                reach.append((path, off, sl, piv) + ((u,) if u is not None else ()))
        if reach:
            tiles.append(((r0, r1, c0, c1), reach))
    tile_dir = Path(work_dir) / "tiles"
    tile_dir.mkdir(exist_ok=True)
    # each tile's fused arrays to a file: this process reads them one by one into the grid
    # (receiving every tile's at once held 12 bytes a cell on top of the grid's 8)
    files = run_map(executor, fuse_tile_task, tiles, label="fusing tiles",
                    names=[f"tile r{t[0][0]} c{t[0][2]}" for t in tiles], progress=progress, grid=gd,
                    min_points=config.min_points, gate_sigma=config.gate_sigma, floor_sigma_m=config.floor_sigma_m,
                    out_dir=str(tile_dir))
    spans = [t[0] for t in tiles]
    del tiles
    elev = np.full(grid.shape, np.nan, np.float32)
    var = np.full(grid.shape, np.nan, np.float32)
    for (r0, r1, c0, c1), f in zip(spans, files):  # each tile into the map, its file removed as it goes
        with np.load(f, allow_pickle=False) as z:
            elev[r0:r1, c0:c1], var[r0:r1, c0:c1] = z["elevation"], z["variance"]
        Path(f).unlink()
    release_freed_memory()
    # the layers on the fused grid (build_terrain_from_points with one point per known cell at its fused
    # height and variance, whose fusion is that point: the same floats, without the points)
    # (the grid is this function's own: the hole filling writes into it instead of copying it)
    return terrain_from_fused(*_one_point_fusion(elev, var), grid, rules, replace(config, min_points=1), overwrite=True)


def terrain_from_rig_pairs(pairs: list[dict], grid: GridSpec, rules: HazardRules | None = None,
                           config: TerrainBuildConfig | None = None, *, executor=None, work_dir=None, post=None,
                           keep_disparity: int | None = None, progress=None,
                           tile_cells: int = TILE_CELLS, tie_report: dict | None = None,
                           ) -> tuple[TerrainMap, np.ndarray | None]:
    """A terrain map of rig stereo pairs, equal to ``build_terrain_map``'s, in flat memory (module notes).

    Parameters
    ----------
    pairs : list of dict
        One :func:`pair_points_task` item per pair (without ``keep_disparity``).
    grid : GridSpec
        The map grid.
    rules : HazardRules, optional
    config : TerrainBuildConfig, optional
    executor : heteronav.parallel.Executor, optional
        Runs the pair and tile tasks (default: this process).
    work_dir : path-like, optional
        Where the pairs' points go (about 13 MB a pair; default a temporary folder, removed afterwards).
    post : PostProcess, optional
        The stereo post-processing of the disparities.
    keep_disparity : int, optional
        Also return pair ``keep_disparity``'s disparity (for a report).
    progress : ProgressHook, optional
    tile_cells : int
        Side of a fusion tile [cells].
    tie_report : dict, optional
        Filled with the tie's summary (:meth:`~heteronav.mapping.terrain_build.PairTie.to_dict`).

    Returns
    -------
    (TerrainMap, (H, W) float32 ndarray or None)

    Raises
    ------
    InputError
        Without pairs, or when no point falls on the grid.
    """
    from heteronav.mapping.terrain_build import tie_pairs
    from heteronav.parallel import run_map

    if not pairs:
        raise InputError("pairs: no rig stereo pair")
    if int(tile_cells) < 1:
        raise InputError(f"tile_cells: expected >= 1, got {tile_cells}")
    rules = rules or HazardRules()
    config = config or TerrainBuildConfig()
    gd = grid.to_dict()
    with work_folder(work_dir, "heteronav-terrain-") as wd:
        items = [dict(p, keep_disparity=(k == keep_disparity)) for k, p in enumerate(pairs)]
        res = run_map(executor, pair_points_task, items, label="disparity", names=[p["name"] for p in pairs],
                      progress=progress, out_dir=str(wd), grid=gd, config=config, post=post)
        kept = np.load(res[keep_disparity]["disparity"]) if keep_disparity is not None else None
        n = len(pairs)
        pivots = np.array([np.asarray(p["pose"].translation, float)[:2] for p in pairs])
        offset, slope, shift = np.zeros(n), np.zeros((n, 2)), None
        tie = None
        if config.tie and n > 1:
            tg = tie_grid(grid)
            summary = []
            for r in res:
                c = np.asarray(r["tie_cells"], np.int64)
                xy = tg.cell_to_world(np.stack([c // tg.cols, c % tg.cols], 1).astype(float))
                summary.append(np.c_[xy, np.asarray(r["tie_z"], float)])
            tie = tie_pairs(summary, pivots, grid, config.tie_offset_sigma_m, config.tie_slope_sigma, min_points=1,
                            shift_sigma_m=config.tie_shift_sigma_m)
            del summary
            release_freed_memory()  # the tie's equations: not held through the fusion and the layers
            offset, slope, shift = tie.offset_m, tie.slope_xy, tie.shift_xy
            if tie_report is not None:
                tie_report.update(tie.to_dict())
        entries = []
        for k, r in enumerate(res):
            u = None if shift is None else (float(shift[k][0]), float(shift[k][1]))
            entries.append((r["points"], r["bbox"], float(offset[k]), tuple(slope[k]), tuple(pivots[k]), u))
        del res  # the pairs' tie summaries
        tm = fuse_point_files(entries, grid, rules, config, executor=executor, work_dir=wd, progress=progress,
                              tile_cells=tile_cells)
    return tm, kept


__all__ = ["TILE_CELLS", "fuse_point_files", "fuse_tile_task", "pair_points_task", "release_freed_memory", "terrain_from_rig_pairs", "tie_grid",
           "tie_summary"]
