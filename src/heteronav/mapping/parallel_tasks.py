"""Per-frame and per-pair tasks for :mod:`heteronav.parallel`: disparity and features.

Each task is a module-level function of one small item (an index, a path, a tuple of paths and
numbers) and keyword arguments common to every task, so any :class:`~heteronav.parallel.Executor`
can ship it to a worker process or a Dask worker. Tasks read their inputs from files and either
return a small result or write their product through :mod:`heteronav.io.atomic` (a temporary name,
then a rename: a product that exists is complete). The survey's rendering tasks are in
:mod:`heteronav.sim.survey_tasks`.

- :func:`pair_disparity_task`: the disparity of one rig pair from its two image files, with the
  stereo module's ``survey`` preset (as the terrain stage and the mission's terrain step).
- :func:`frame_features_task`: SIFT keypoints and descriptors of one frame, saved as ``.npz``;
  :func:`load_features` reads them back.
- :func:`stitch_features_task`: the stitcher's feature detection of one frame (its image, or its
  :class:`~heteronav.mapping.frames.ImageSource` decoded in the worker), saved as ``.npz``.
- :func:`pair_match_task`: one candidate pair of the stitcher matched from two such files (guided by
  the telemetry prior or free), the RANSAC homography and its checks; returns the inliers only.
- :func:`warp_frame_task`: one placed frame decoded and warped onto the mosaic's grid, its tile
  saved as ``<k>_tile_<x0>_<y0>.npy`` ((h, w, 4) uint8: the RGB and the frame mask; :func:`load_tile`
  reads it) for the calling process's blender or for
  :func:`blend_tile_task`.
- :func:`blend_tile_task`: one tile of the mosaic blended from the warped frames that reach it
  (:func:`heteronav.mapping.blend.blend_region`: the whole-canvas blender's pixels there).
"""

from __future__ import annotations

import contextlib
import re
import tempfile
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_path, read_image, write_npy


@contextlib.contextmanager
def work_folder(work_dir, prefix: str = "heteronav-"):
    """``work_dir`` as given (created), or a temporary folder removed afterwards: where per-task
    products (features, points) are written between the tasks and their reduction."""
    if work_dir is not None:
        Path(work_dir).mkdir(parents=True, exist_ok=True)
        yield Path(work_dir)
        return
    with tempfile.TemporaryDirectory(prefix=prefix) as d:
        yield Path(d)


# --- disparity -----------------------------------------------------------------------------------

def pair_disparity_task(item, *, out_dir: str | None = None, post=None) -> np.ndarray | str:
    """Disparity of one rectified rig pair from its files (the stereo module's ``survey`` preset).

    Parameters
    ----------
    item : (left_path, right_path, max_disp, focal_px, baseline_m[, min_disp])
        The pair's image files, the largest disparity to search [px], the rig [px, m] and, optionally,
        the smallest disparity to search [px] (default 0; :func:`min_disparity`).
    out_dir : str, optional
        Write the disparity to ``out_dir/<left stem>_disparity.npy`` (atomically) and return that
        path instead of the array.
    post : PostProcess, optional
        The stereo module's post-processing (the terrain stage passes
        :data:`heteronav.mapping.motion_stereo.MATCH_POST`); default the preset's.

    Returns
    -------
    (H, W) float32 ndarray or str
        Left disparity [px], NaN where invalid; or the file it was written to.
    """
    from heteronav.perception.stereo import disparity

    left_path, right_path, max_disp, focal_px, baseline_m, *rest = item
    min_disp = int(rest[0]) if rest else 0
    left = read_image(left_path, "left")
    right = read_image(right_path, "right")
    d = disparity(left, right, preset="survey", max_disp=int(max_disp), min_disp=min_disp, focal_px=float(focal_px),
                  baseline_m=float(baseline_m), post=post).disparity_px.astype(np.float32)
    if out_dir is None:
        return d
    stem = Path(left_path).stem.removesuffix("_left")
    return str(write_npy(Path(out_dir) / f"{stem}_disparity.npy", d))


def min_disparity(focal_px: float, baseline_m: float, height_m: float, relief_fraction: float) -> int:
    """The smallest disparity [px] a nadir rig pair at ``height_m`` above the ground needs to search.

    The ground down to ``relief_fraction`` of the height below it (a pit, the telemetry's height
    error; the same fraction the largest disparity allows above it): depth ``(1 + relief_fraction)
    * height_m``, ``d = f B / Z`` rounded down. SGBM's cost is proportional to the range searched
    (in multiples of 16): the field's pairs (10 m, 0.5 m baseline, 685.5 px; the terrain stage's
    fraction 0.5) search 22-69 px instead of 0-69, 48 disparities instead of 80.

    Parameters
    ----------
    focal_px, baseline_m : float
        The rig [px, m].
    height_m : float
        The camera's height above the ground (the telemetry's altitude) [m].
    relief_fraction : float
        In (0, 1).

    Returns
    -------
    int
        >= 0.
    """
    fb = float(focal_px) * float(baseline_m)
    return max(int(np.floor(fb / ((1 + float(relief_fraction)) * max(float(height_m), 1e-6)))), 0)


# --- features ------------------------------------------------------------------------------------

def frame_features_task(image_path, *, out_dir: str, config=None) -> dict:
    """SIFT (or the configured detector's) keypoints and descriptors of one frame, saved as ``.npz``.

    Parameters
    ----------
    image_path : str
        The frame's image file (already undistorted).
    out_dir : str
        Written as ``out_dir/<image stem>.npz`` (atomically) with ``uv`` (N, 2) full-resolution
        pixels (u, v), ``desc`` (N, D) descriptors, ``angle_deg`` (N,), ``size_px`` (N,) and
        ``binary``.
    config : RegistrationConfig, optional
        The stitcher's detector settings; default :class:`~heteronav.mapping.register_config.RegistrationConfig`.

    Returns
    -------
    dict
        ``{"image": name, "features": npz path, "n": keypoints}``.
    """
    from heteronav.mapping.pair_match import detect_features
    from heteronav.mapping.register_config import RegistrationConfig

    config = config or RegistrationConfig()
    f = detect_features(read_image(image_path, "image"), config)
    out = Path(out_dir) / f"{Path(image_path).stem}.npz"
    _save_features(f, out)
    return {"image": Path(image_path).name, "features": str(out), "n": int(len(f.uv))}


def _save_features(f, out) -> None:
    desc = f.desc if f.desc is not None else np.zeros((0, 0), np.float32)
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, uv=f.uv, desc=desc, angle_deg=f.angle_deg, size_px=f.size_px, binary=f.binary)


def stitch_features_task(item, *, out_dir: str, config=None) -> str:
    """The stitcher's features of one frame, written to ``out_dir/<index>.npz`` (atomically).

    Parameters
    ----------
    item : (int, ndarray or ImageSource)
        The frame's index and its (H, W, 3) uint8 RGB image, or the
        :class:`~heteronav.mapping.frames.ImageSource` to decode it from (a path: nothing big is sent).
    out_dir : str
    config : RegistrationConfig, optional

    Returns
    -------
    str
        The ``.npz`` file (:func:`load_features` reads it).
    """
    from heteronav.mapping.pair_match import detect_features
    from heteronav.mapping.register_config import RegistrationConfig

    k, src = item
    image = src.load() if hasattr(src, "load") else src
    f = detect_features(image, config or RegistrationConfig())
    out = Path(out_dir) / f"{int(k):05d}.npz"
    _save_features(f, out)
    return str(out)


class _Size:
    """What :func:`heteronav.mapping.pair_match.match_pair` reads of a frame: its camera's size."""

    def __init__(self, wh) -> None:
        self.camera = self
        self.width, self.height = int(wh[0]), int(wh[1])


def pair_match_task(item, *, config) -> tuple:
    """Match one candidate pair of the stitcher from its two frames' feature files.

    Parameters
    ----------
    item : (str, str, (w_i, h_i), (w_j, h_j), H or None, float or None, (int, int), bool or "free")
        Features of frames i and j (:func:`stitch_features_task`), the frames' sizes [px], the
        prior homography j <- i and the search radius [px] (None: unguided), two RANSAC seeds
        (guided, free), and whether to also match without the prior when the guided match fails
        (the telemetry check's evidence); ``"free"``: only that match without the prior (the guided
        one is known to have failed; the result's match and reason are then None).
    config : RegistrationConfig

    Returns
    -------
    (PairMatch or None, str, (H, int) or None)
        The accepted match (inliers only; indices -1) or None and the reason; with the fallback,
        the free match's ``H_i_from_j`` and inlier count, or None.
    """
    from heteronav.mapping.pair_match import match_pair

    fi_path, fj_path, size_i, size_j, Hp, rad, seeds, fallback = item
    fi, fj = load_features(fi_path), load_features(fj_path)
    a, b = _Size(size_i), _Size(size_j)
    if fallback == "free":
        pm, why = None, None
    else:
        pm, why = match_pair(fi, fj, a, b, config, Hp, rad, rng=int(seeds[0]))
    free = None
    if pm is None and fallback:
        fr, _ = match_pair(fi, fj, a, b, config, rng=int(seeds[1]))
        if fr is not None:
            free = (fr.H_i_from_j, len(fr.uv_i))
    return pm, why, free


def warp_frame_task(item, *, grid, out_dir: str) -> str | None:
    """Decode one placed frame and warp it onto the mosaic grid (:func:`heteronav.mapping.blend.warp_to_grid`).

    Parameters
    ----------
    item : (int, ImageSource, (3, 3) ndarray)
        The frame's index, where its pixels are (a path: nothing big is sent) and its
        ``ground_from_image`` homography (image pixel -> world ground x, y [m]).
    grid : GridSpec
        The mosaic's grid.
    out_dir : str
        The tile goes to ``out_dir/<index>_tile_<x0>_<y0>.npy`` (atomically): one (h, w, 4) uint8
        array, the tile's RGB and its mask (255 inside the frame), whose top-left pixel is raster
        pixel (x0, y0) of the grid; :func:`load_tile` reads it, or only some of its rows.

    Returns
    -------
    str or None
        The ``.npy`` file, or None when the frame does not reach the grid.
    """
    from heteronav.mapping.blend import warp_to_grid

    k, src, G = item
    image = src.load() if hasattr(src, "load") else src
    t = warp_to_grid(image, np.asarray(G, float), grid)
    if t is None:
        return None
    x0, y0 = (int(v) for v in t[2])
    return str(write_npy(Path(out_dir) / f"{int(k):05d}_tile_{x0}_{y0}.npy", np.dstack([t[0], t[1]])))


def blend_tile_task(item, *, grid, blender: str = "feather", encode: int = 0) -> tuple:
    """Blend one tile of the mosaic from the warped frames that reach it.

    Parameters
    ----------
    item : ((x0, y0, w, h), list of str, bool)
        The tile [raster px of ``grid``], the :func:`warp_frame_task` files of the frames that
        reach it, in the mosaic's frame order, and whether it holds the mosaic's last row.
    grid : GridSpec
        The mosaic's grid.
    blender : {"feather", "none"}
    encode : int
        If > 0, also deflate the tile's rows as the PNG's bands of that many rows
        (:func:`heteronav.io.png_bands.encode_band`; the calling process's
        :data:`~heteronav.io.png_bands.BAND_ROWS`): the tile must then span the grid's width and
        start at a multiple of them.

    Returns
    -------
    ((x0, y0, w, h), (h, w, 3) uint8 ndarray, (h, w) bool ndarray, list of (bytes, int, int) or None)
        The tile, its RGB pixels and its coverage, as the whole-canvas blender gives them there,
        and its PNG bands.
    """
    from heteronav.mapping.blend import FEATHER_HALO_PX, blend_region

    region, paths, last = item
    x0, y0, w, h = (int(v) for v in region)
    halo = FEATHER_HALO_PX if blender == "feather" else 0
    rows = (max(y0 - halo, 0), min(y0 + h + halo, grid.rows))  # only the rows the tile's blend reads
    img, cov = blend_region((load_tile(p, rows) for p in paths), (x0, y0, w, h), grid, blender)
    bands = None
    if encode > 0:  # the PNG's own bands, from the tile's first row (a multiple of them)
        from heteronav.io.png_bands import encode_band

        n = int(encode)
        starts = list(range(0, h, n))
        bands = [encode_band(img[r:r + n], bool(last) and r == starts[-1]) for r in starts]
    return (x0, y0, w, h), img, cov, bands


_TILE_NAME = re.compile(r"_tile_(-?\d+)_(-?\d+)\.npy$")


def load_tile(path, rows: tuple[int, int] | None = None) -> tuple:
    """The ``(tile, mask, (x0, y0))`` of :func:`warp_frame_task`'s file (what the blender is fed).

    Parameters
    ----------
    path : str
    rows : (int, int), optional
        Only the grid rows ``[rows[0], rows[1])`` of the tile (memory-mapped: the other rows are
        not read); ``(x0, y0)`` is then the top-left pixel of that part.

    Raises
    ------
    InputError
        Naming the file, if it cannot be read.
    """
    m = _TILE_NAME.search(str(path))
    try:
        if m is None:
            raise ValueError("not a tile file name")
        a = np.load(path, mmap_mode="r", allow_pickle=False)
        if a.ndim != 3 or a.shape[2] != 4 or a.dtype != np.uint8:
            raise ValueError(f"array {a.dtype} {a.shape}, expected (h, w, 4) uint8")
    except (OSError, ValueError) as exc:
        raise InputError(f"tile: cannot read {str(path)!r} ({exc})") from None
    x0, y0 = int(m.group(1)), int(m.group(2))
    h = a.shape[0]
    r0, r1 = (0, h) if rows is None else (min(max(int(rows[0]) - y0, 0), h), min(max(int(rows[1]) - y0, 0), h))
    part = np.array(a[r0:max(r1, r0)])  # only these rows are read from the file
    return np.ascontiguousarray(part[..., :3]), np.ascontiguousarray(part[..., 3]), (x0, y0 + r0)


def _read_npz(path, what: str, build):
    """``build(z)`` of the open ``.npz`` file ``z``; an unreadable file or a missing array is an
    :class:`InputError` that names ``what`` and the file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return build(z)
    except (OSError, KeyError, ValueError, IndexError) as exc:
        raise InputError(f"{what}: cannot read {str(path)!r} ({exc})") from None


def load_features(path):
    """The features of :func:`frame_features_task`'s ``.npz`` file, as the stitcher's feature record.

    Raises
    ------
    InputError
        Naming the file, if it cannot be read.
    """
    from heteronav.perception.features import Features

    return _read_npz(path, "features", lambda z: Features(z["uv"], z["desc"] if z["desc"].size else None,
                                                          z["angle_deg"], z["size_px"], bool(z["binary"])))


__all__ = ["blend_tile_task", "frame_features_task", "load_features", "load_tile", "min_disparity", "pair_disparity_task",
           "pair_match_task", "stitch_features_task", "warp_frame_task"]
