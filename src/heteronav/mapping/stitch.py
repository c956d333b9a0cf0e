"""Stitching: one call from frames to a ground-referenced mosaic.

Usage::

    mosaic = stitch(frames, method="hybrid")
    mosaic.image, mosaic.grid.resolution_m, [p.reason for p in mosaic.frames if not p.placed]

A :class:`Mosaic` is an RGB image on a north-up :class:`~heteronav.geometry.grid.GridSpec` (metres
per pixel and origin, world ENU) with a :class:`~heteronav.mapping.register.Placement` per frame:
placed or not, and why. See :mod:`heteronav.mapping.register` for the three methods.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.homography import apply_homography
from heteronav.mapping.blend import TILED_BLENDERS, TileBlender, _roi, blend_tiles, box_overlap, pixel_from_world, warp_to_grid
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.register import Placement, Registration, RegistrationConfig, register_frames
from heteronav.progress import ProgressHook

#: Largest mosaic side [px]; a finer requested resolution is coarsened to fit.
MAX_MOSAIC_SIDE_PX = 6000


@dataclass(frozen=True)
class Mosaic:
    """A stitched ground image.

    Attributes
    ----------
    image : (rows, cols, 3) uint8 ndarray
        RGB, north-up; black outside ``coverage``.
    coverage : (rows, cols) bool ndarray
    grid : GridSpec
        Resolution [m/px] and origin (world x, y of pixel (0, 0)'s centre). When ``georeferenced``
        is False (feature-only, no telemetry) the "world" is the anchor image's pixel frame.
    frames : tuple of Placement
    method : str
    georeferenced : bool
    seconds : float
        Registration plus compositing time [s].
    registration : Registration
    png : bytes, optional
        ``image`` as a PNG file (:mod:`heteronav.io.png_bands`), when :func:`stitch` was asked for
        it (``png=True``): on two or more workers its bands are encoded where they are blended.
    """

    image: np.ndarray
    coverage: np.ndarray
    grid: GridSpec
    frames: tuple[Placement, ...]
    method: str
    georeferenced: bool
    seconds: float
    registration: Registration
    png: bytes | None = field(default=None, repr=False, compare=False)

    @property
    def n_placed(self) -> int:
        return sum(p.placed for p in self.frames)

    def counts(self) -> dict:
        """Frames placed, refined by features, placed on telemetry alone, and flagged (yaw / gps / altitude)."""
        return self.registration.counts()

    @property
    def telemetry_flags(self) -> dict[str, list[str]]:
        """Frame name -> its flags, for every frame whose telemetry contradicts the images."""
        return {p.name: list(p.flags) for p in self.frames if p.flags}

    def summary_line(self) -> str:
        """One line: placed frames, how (features / telemetry alone), and the telemetry flags."""
        c = self.counts()
        line = (f"{self.method}: placed {c['placed']}/{c['frames']} frames ({c['refined_by_features']} refined by "
                f"features, {c['telemetry_only']} on telemetry alone)")
        if c["flagged"]:
            kinds = [f"{c['flagged_' + k]} {k}" for k in ("yaw", "gps", "altitude") if c["flagged_" + k]]
            line += f"; telemetry contradicts the images in {c['flagged']} frames ({', '.join(kinds)})"
        return line

    def mosaic_from_image(self, index: int) -> np.ndarray | None:
        """(3, 3) homography from frame ``index``'s pixels to mosaic pixels (col, row); None if not placed."""
        p = self.frames[index]
        return None if p.ground_from_image is None else pixel_from_world(self.grid) @ p.ground_from_image

    def to_json(self) -> dict:
        return {"method": self.method, "georeferenced": self.georeferenced, "grid": self.grid.to_dict(),
                "frames_total": len(self.frames), "frames_placed": self.n_placed, "seconds": self.seconds,
                "counts": self.counts(), "summary": self.summary_line(),
                "convention": "ground_from_image maps image pixel (u, v, 1) of an image width x height "
                              "(frames[i].width, .height) to world ground (x, y, 1) [m, ENU]; "
                              "mosaic pixel (col, row) = grid affine^-1 (x, y); frames[i].flags: where the telemetry "
                              "contradicts the images (yaw, gps, altitude) and what was done",
                "frames": [dict(p.to_dict(), mosaic_from_image=None if (m := self.mosaic_from_image(k)) is None
                                else m.tolist()) for k, p in enumerate(self.frames)]}


def mosaic_grid(frames: list[Frame], placements, resolution_m: float | None = None) -> GridSpec:
    """North-up grid covering every placed frame; resolution = the finest frame's ground sampling by default."""
    pts, gsds = [], []
    for f, p in zip(frames, placements):
        if not p.placed:
            continue
        w, h = f.camera.width - 1, f.camera.height - 1
        c = apply_homography(p.ground_from_image, np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2],
                                                           [w / 2 + 1, h / 2], [w / 2, h / 2 + 1]], float))
        pts.append(c[:4])
        a, b = c[5] - c[4], c[6] - c[4]
        gsds.append(np.sqrt(abs(a[0] * b[1] - a[1] * b[0])))
    if not pts:
        return GridSpec((1, 1), resolution_m or 1.0, (0.0, 0.0))
    pts = np.concatenate(pts)
    res = float(resolution_m) if resolution_m else float(np.median(gsds))
    x0, y0 = pts.min(0)
    x1, y1 = pts.max(0)
    side = max(x1 - x0, y1 - y0)
    if resolution_m and res < side / MAX_MOSAIC_SIDE_PX:  # a requested resolution is never silently changed
        raise InputError(f"resolution_m: {res:g} m/px over {side:g} m gives {side / res:.0f} px a side, over the "
                         f"limit of {MAX_MOSAIC_SIDE_PX}; use at least {side / MAX_MOSAIC_SIDE_PX:.3g} m/px")
    res = max(res, side / MAX_MOSAIC_SIDE_PX)  # the automatic resolution (median GSD) is capped
    cols, rows = int(np.ceil((x1 - x0) / res)) + 1, int(np.ceil((y1 - y0) / res)) + 1
    return GridSpec((rows, cols), res, (x0 + res / 2, y1 - res / 2))


def stitch(frames: list[Frame], method: str = "hybrid", *, config: RegistrationConfig | None = None,
           sigma: TelemetrySigma | None = None, grid: GridSpec | None = None, resolution_m: float | None = None,
           blend: str = "feather", exposure: bool = False, rng=None,
           progress: ProgressHook | None = None, executor=None, work_dir=None, png: bool = False) -> Mosaic:
    """Stitch frames into a ground mosaic.

    Parameters
    ----------
    frames : list of Frame
        Frames holding their images, or lazy ones (``Frame.source``): those are decoded where
        they are needed, one at a time (memory: one frame per worker, the features of one pair,
        the output canvas).
    method : {"pose", "features", "hybrid"}
        ``pose``: telemetry only (thesis 3.2.1); ``features``: image matching only, tied to the ground by
        one similarity to the telemetry; ``hybrid``: telemetry prior refined by features.
    config : RegistrationConfig, optional
    sigma : TelemetrySigma, optional
        The telemetry's stated error (hybrid).
    grid : GridSpec, optional
        Output grid; default: covering the placed frames (see :func:`mosaic_grid`).
    resolution_m : float, optional
        Output resolution [m/px] when ``grid`` is not given.
    blend : {"feather", "multiband", "none"}
    exposure : bool
        Gain compensation before blending.
    rng : Generator or int, optional
    progress : ProgressHook, optional
    executor : heteronav.parallel.Executor, optional
        Where the per-frame feature detection and the per-pair matching run (default: this process).
    work_dir : path-like, optional
        Where the features' files go (default: a temporary folder); see :func:`register_frames`.
    png : bool
        Also encode the mosaic as a PNG file (``Mosaic.png``; the same bytes on any executor).

    Returns
    -------
    Mosaic

    Raises
    ------
    InputError
        For an unknown method or blender, or no frames.
    """
    t0 = time.perf_counter()
    if blend not in ("feather", "multiband", "none"):
        raise InputError(f"blend: expected feather, multiband or none, got {blend!r}")
    from heteronav.parallel import single_blas_thread

    with single_blas_thread():  # this process's small solves (the workers limit their own threads)
        reg = register_frames(frames, method, config=config, sigma=sigma, rng=rng, progress=progress,
                              executor=executor, work_dir=work_dir)
    g = grid or mosaic_grid(frames, reg.placements, resolution_m)
    # without gain compensation each frame is decoded, warped and fed to the blender, then dropped
    tiles = []
    if not exposure and blend in TILED_BLENDERS and _warp_in_workers(frames, executor):
        # warped and blended tile by tile on the workers (the whole-canvas mosaic, byte for byte)
        img, cov, data = _blend_on_executor(frames, reg.placements, g, blend, executor, work_dir, progress, png)
        return Mosaic(img, cov, g, reg.placements, method, reg.georeferenced, time.perf_counter() - t0, reg, data)
    blender = None if exposure else TileBlender(g, blend)
    if blender is not None and _warp_in_workers(frames, executor):
        _warp_on_executor(frames, reg.placements, g, blender, executor, work_dir, progress)
    else:
        for k, (f, p) in enumerate(zip(frames, reg.placements)):
            if p.placed:
                t = warp_to_grid(f.pixels(), p.ground_from_image, g)
                if t is not None:
                    if blender is None:
                        tiles.append(t)
                    else:
                        blender.add(t)
            if progress:
                progress(k + 1, len(frames), "warping")
    img, cov = blend_tiles(tiles, g, blend, exposure) if blender is None else blender.result()
    data = None
    if png:
        from heteronav.io.png_bands import encode_png

        data = encode_png(img)
    return Mosaic(img, cov, g, reg.placements, method, reg.georeferenced, time.perf_counter() - t0, reg, data)


#: Frames warped per round on the executor (at least this many, and 2 per worker): the tiles of one
#: round are on disk at a time, then fed to the blender in frame order.
WARP_ROUND_FRAMES = 16


def _warp_in_workers(frames: list[Frame], executor) -> bool:
    """Warp on the executor's workers when there are several and every frame is lazy (a path to send)."""
    return (executor is not None and getattr(executor, "kind", "serial") != "serial"
            and getattr(executor, "workers", 1) > 1 and all(f.image is None for f in frames))


def _warp_on_executor(frames, placements, grid: GridSpec, blender: TileBlender, executor, work_dir, progress) -> None:
    """Decode and warp the placed frames on the executor (:func:`~heteronav.mapping.parallel_tasks.warp_frame_task`),
    in rounds of :data:`WARP_ROUND_FRAMES`; each round's tiles are fed to ``blender`` in frame order
    (the mosaic of the serial loop, byte for byte) and their files removed."""
    import os

    from heteronav.mapping.parallel_tasks import load_tile, warp_frame_task, work_folder
    from heteronav.parallel import run_map

    todo = [k for k, p in enumerate(placements) if p.placed]
    step = max(WARP_ROUND_FRAMES, 2 * int(getattr(executor, "workers", 1)))
    done = len(frames) - len(todo)
    with work_folder(work_dir, "heteronav-tiles-") as wd:
        for a in range(0, len(todo), step):
            ks = todo[a:a + step]
            paths = run_map(executor, warp_frame_task, [(k, frames[k].source, placements[k].ground_from_image)
                                                        for k in ks],
                            label="warping", names=[frames[k].name for k in ks], grid=grid, out_dir=str(wd))
            for path in paths:
                if path is not None:
                    blender.add(load_tile(path))
                    os.remove(path)
            done += len(ks)
            if progress:
                progress(done, len(frames), "warping")


#: Frames warped per round of the tiled blending at most (their warped files are on disk at once):
#: a round takes the next bands of the mosaic whose new frames fit.
BLEND_ROUND_FRAMES = 64


def _blend_on_executor(frames, placements, grid: GridSpec, blend: str, executor, work_dir, progress, png: bool):
    """Warp the placed frames and blend the mosaic band by band on the executor.

    The mosaic is cut into bands of :func:`blend_band_rows` rows (whole PNG bands: a band task
    also deflates its PNG bands when ``png``, so the file does not depend on the blend bands), taken
    in rounds whose frames fit
    :data:`BLEND_ROUND_FRAMES`. A round warps its new frames
    (:func:`~heteronav.mapping.parallel_tasks.warp_frame_task`, one file each), then blends its
    bands (:func:`~heteronav.mapping.parallel_tasks.blend_tile_task`, each from the rows of the
    frames' files that it needs, in frame order: :func:`~heteronav.mapping.blend.blend_region`, the
    whole-canvas blender's pixels); a frame's file is removed after the last band it reaches. This
    process only pastes the bands: its memory is the mosaic (4 bytes a pixel) and one round's bands.

    Returns
    -------
    (image, coverage, png)
        (rows, cols, 3) uint8 RGB, (rows, cols) bool, and the PNG file's bytes (or None).
    """
    import os

    from heteronav.io import png_bands
    from heteronav.io.png_bands import assemble_png
    from heteronav.mapping.parallel_tasks import blend_tile_task, warp_frame_task, work_folder
    from heteronav.parallel import run_map

    rows, cols = grid.shape
    image = np.zeros((rows, cols, 3), np.uint8)
    coverage = np.zeros((rows, cols), bool)
    T = blend_band_rows(rows, int(getattr(executor, "workers", 1)))
    to_px = pixel_from_world(grid)
    rois = {}
    for k, p in enumerate(placements):
        if p.placed:
            r = _roi(to_px @ p.ground_from_image, (frames[k].camera.width, frames[k].camera.height), grid)
            if r is not None:  # the worker's warp_to_grid computes the same box
                rois[k] = (r[0], r[1], r[0] + r[2], r[1] + r[3])
    n_bands = -(-rows // T)
    first = {k: b[1] // T for k, b in rois.items()}
    last = {k: (b[3] - 1) // T for k, b in rois.items()}
    paths: dict[int, str] = {}
    encoded = []
    done_frames = 0
    with work_folder(work_dir, "heteronav-tiles-") as wd:
        band = 0
        while band < n_bands:
            end, new = band, []
            while end < n_bands:  # the next bands whose new frames fit the round (at least one band)
                more = [k for k in rois if first[k] == end]
                if end > band and len(new) + len(more) > BLEND_ROUND_FRAMES:
                    break
                new += more
                end += 1
            new.sort()
            if new:
                out = run_map(executor, warp_frame_task, [(k, frames[k].source, placements[k].ground_from_image)
                                                          for k in new],
                              label="warping", names=[frames[k].name for k in new], grid=grid, out_dir=str(wd))
                paths.update({k: q for k, q in zip(new, out) if q is not None})
                done_frames += len(new)
                if progress:
                    progress(done_frames, len(rois), "warping")
            items = []
            for b in range(band, end):
                t = (0, b * T, cols, min((b + 1) * T, rows))
                items.append(((0, t[1], cols, t[3] - t[1]), [paths[k] for k in sorted(paths) if box_overlap(rois[k], t) is not None],
                              b == n_bands - 1))
            if not png:  # a band that no frame reaches stays black
                items = [it for it in items if it[1]]
            for (x0, y0, w, h), img, cov, enc in run_map(executor, blend_tile_task, items, label="blending bands",
                                                        progress=progress, grid=grid, blender=blend,
                                                        encode=png_bands.BAND_ROWS if png else 0):
                image[y0:y0 + h, x0:x0 + w] = img
                coverage[y0:y0 + h, x0:x0 + w] = cov
                encoded.extend(enc or ())
            for k in [k for k in paths if last[k] < end]:
                os.remove(paths.pop(k))
            band = end
    return image, coverage, (assemble_png(encoded, cols, rows, 3) if png else None)


#: Most PNG bands (:data:`heteronav.io.png_bands.BAND_ROWS` rows) a blend band takes.
BLEND_BAND_MAX = 4


def blend_band_rows(rows: int, workers: int) -> int:
    """Rows of a blend band: whole PNG bands, as many as leave about 4 bands a worker, at most
    :data:`BLEND_BAND_MAX` (a band blends its frames' rows grown by the feather halo on both sides:
    51 + 51 px on 128 rows is 1.8 times the rows, on 512 1.2 times)."""
    from heteronav.io.png_bands import BAND_ROWS

    n = -(-int(rows) // BAND_ROWS)
    return BAND_ROWS * max(1, min(BLEND_BAND_MAX, n // (4 * max(int(workers), 1))))


__all__ = ["BLEND_BAND_MAX", "BLEND_ROUND_FRAMES", "blend_band_rows", "MAX_MOSAIC_SIDE_PX", "WARP_ROUND_FRAMES", "Mosaic", "mosaic_grid", "stitch"]
