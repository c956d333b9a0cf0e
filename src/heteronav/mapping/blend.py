"""Warping placed frames onto a ground grid and blending them (OpenCV ``cv2.detail`` blenders)."""

from __future__ import annotations

import cv2
import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec

BLENDERS = ("feather", "multiband", "none")

#: Feather blender sharpness (OpenCV's default is 0.02; larger = narrower seams).
FEATHER_SHARPNESS = 0.02
#: Bands of the multi-band blender.
MULTIBAND_BANDS = 5
#: Blenders whose value at a mosaic pixel depends only on the frames' pixels near it, so that a
#: mosaic tile can be blended on its own (:func:`blend_region`); the multi-band blender's pyramids
#: reach across the whole canvas.
TILED_BLENDERS = ("feather", "none")
#: Rim [px] around a tile that a frame's feather weight inside the tile depends on: OpenCV's weight
#: is ``min(sharpness * d, 1)`` with ``d`` the L1 distance transform of the frame's mask, so only
#: zeros of the mask within ``1 / sharpness`` px matter (and every L1 shortest path between two
#: pixels of a rectangle stays inside it).
FEATHER_HALO_PX = int(np.ceil(1.0 / FEATHER_SHARPNESS)) + 1


def pixel_from_world(grid: GridSpec) -> np.ndarray:
    """(3, 3) affine: world (x, y, 1) [m] -> raster pixel (col, row, 1) of ``grid``."""
    return np.linalg.inv(grid.world_from_pixel_matrix())


def _roi(H: np.ndarray, size_wh: tuple[int, int], grid: GridSpec) -> tuple[int, int, int, int] | None:
    w, h = size_wh
    c = np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], float) @ H.T
    if np.any(c[:, 2] <= 0):
        return None
    c = c[:, :2] / c[:, 2:3]
    x0, y0 = np.floor(c.min(0)).astype(int)
    x1, y1 = np.ceil(c.max(0)).astype(int) + 1
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, grid.cols), min(y1, grid.rows)
    if x1 <= x0 or y1 <= y0:
        return None
    return int(x0), int(y0), int(x1 - x0), int(y1 - y0)


def warp_to_grid(image: np.ndarray, ground_from_image: np.ndarray, grid: GridSpec):
    """Warp one (H, W, 3) uint8 RGB image onto ``grid``, cropped to its footprint.

    Returns
    -------
    (tile, mask, (x0, y0)) or None
        ``tile`` (h, w, 3) uint8, ``mask`` (h, w) uint8 (255 inside the image) and the tile's top-left
        raster pixel; None if the image does not reach the grid.
    """
    H = pixel_from_world(grid) @ ground_from_image
    roi = _roi(H, (image.shape[1], image.shape[0]), grid)
    if roi is None:
        return None
    x0, y0, w, h = roi
    Ht = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ H
    tile = cv2.warpPerspective(image, Ht, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    ones = np.full(image.shape[:2], 255, np.uint8)
    mask = cv2.warpPerspective(ones, Ht, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    mask = cv2.erode(mask, np.ones((3, 3), np.uint8))  # drop the interpolated rim
    return tile, mask, (x0, y0)


class TileBlender:
    """Blend warped tiles into a mosaic one at a time: each tile is fed and can be dropped.

    The memory is the output canvas's (OpenCV's blender keeps an int16 image and a weight per
    pixel), whatever the number of tiles. The result is the same as :func:`blend_tiles` without
    exposure compensation on the same tiles in the same order (gain compensation needs every tile
    at once, so it is not streamed).

    Parameters
    ----------
    grid : GridSpec
        The output grid.
    blender : {"feather", "multiband", "none"}

    Raises
    ------
    InputError
        For an unknown blender.
    """

    def __init__(self, grid: GridSpec, blender: str = "feather") -> None:
        if blender not in BLENDERS:
            raise InputError(f"blend: expected one of {', '.join(BLENDERS)}, got {blender!r}")
        self.grid, self.blender = grid, blender
        rows, cols = grid.shape
        self.coverage = np.zeros((rows, cols), bool)
        self.count = 0
        self._out = None
        self._b = None
        if blender == "none":
            self._out = np.zeros((rows, cols, 3), np.uint8)
        else:
            self._b = (cv2.detail.FeatherBlender(FEATHER_SHARPNESS) if blender == "feather"
                       else cv2.detail.MultiBandBlender(0, MULTIBAND_BANDS))
            self._b.prepare((0, 0, cols, rows))

    def add(self, tile) -> None:
        """Feed one ``(tile, mask, (x0, y0))`` of :func:`warp_to_grid` (RGB)."""
        img, m, (x0, y0) = cv2.cvtColor(tile[0], cv2.COLOR_RGB2BGR), tile[1], (int(tile[2][0]), int(tile[2][1]))
        self._feed(img, m, (x0, y0))

    def _feed(self, img: np.ndarray, m: np.ndarray, corner: tuple[int, int]) -> None:
        x0, y0 = corner
        self.coverage[y0:y0 + m.shape[0], x0:x0 + m.shape[1]] |= m > 0
        if self._out is not None:
            region = self._out[y0:y0 + m.shape[0], x0:x0 + m.shape[1]]
            region[m > 0] = img[m > 0]
        else:
            self._b.feed(img.astype(np.int16), m, corner)
        self.count += 1

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """The (rows, cols, 3) uint8 RGB mosaic (black outside the coverage) and its (rows, cols) bool coverage."""
        rows, cols = self.grid.shape
        if self.count == 0:
            return np.zeros((rows, cols, 3), np.uint8), self.coverage
        if self._out is not None:
            return cv2.cvtColor(self._out, cv2.COLOR_BGR2RGB), self.coverage
        res, res_mask = self._b.blend(None, None)
        res = np.clip(res, 0, 255).astype(np.uint8)
        res[res_mask == 0] = 0
        return cv2.cvtColor(res, cv2.COLOR_BGR2RGB), self.coverage


def box_overlap(a, b):
    """Intersection ``(x0, y0, x1, y1)`` of two half-open boxes ``(x0, y0, x1, y1)``, or None."""
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    return None if x1 <= x0 or y1 <= y0 else (x0, y0, x1, y1)


def blend_region(pieces, region: tuple[int, int, int, int], grid: GridSpec, blender: str = "feather"):
    """One tile of the mosaic that :class:`TileBlender` makes of ``pieces``, blended on its own.

    Every frame piece that reaches the tile is cropped to the tile grown by
    :data:`FEATHER_HALO_PX` (the feather weights inside the tile depend on the frame's mask that
    far) and fed, in order, to a blender over that grown box only. The feather blender's sums are
    per pixel (``int16`` colour times weight, ``float32`` weights, in feed order) and so is its
    normalisation: the tile equals the whole-canvas mosaic's pixels there, byte for byte (tested).

    Parameters
    ----------
    pieces : iterable of (tile, mask, (x0, y0))
        :func:`warp_to_grid`'s pieces (RGB), in the order the whole mosaic feeds them.
    region : (x0, y0, w, h)
        The tile [raster px of ``grid``].
    grid : GridSpec
        The mosaic's grid.
    blender : {"feather", "none"}

    Returns
    -------
    (image, coverage)
        (h, w, 3) uint8 RGB (black outside the coverage) and (h, w) bool.

    Raises
    ------
    InputError
        For a blender that is not per pixel (``multiband``) or unknown.
    """
    if blender not in TILED_BLENDERS:
        raise InputError(f"blend: a tile can be blended alone with {' or '.join(TILED_BLENDERS)}, not {blender!r}")
    x0, y0, w, h = (int(v) for v in region)
    tile = (x0, y0, x0 + w, y0 + h)
    halo = FEATHER_HALO_PX if blender == "feather" else 0
    rows, cols = grid.shape
    box = (max(x0 - halo, 0), max(y0 - halo, 0), min(x0 + w + halo, cols), min(y0 + h + halo, rows))
    sub = GridSpec((box[3] - box[1], box[2] - box[0]), grid.resolution_m, grid.origin_xy)  # only its shape is used
    tb = TileBlender(sub, blender)
    for img, m, (px, py) in pieces:
        px, py = int(px), int(py)
        roi = (px, py, px + m.shape[1], py + m.shape[0])
        if box_overlap(roi, tile) is None:
            continue
        a0, b0, a1, b1 = box_overlap(roi, box)
        crop = (img[b0 - py:b1 - py, a0 - px:a1 - px], np.ascontiguousarray(m[b0 - py:b1 - py, a0 - px:a1 - px]),
                (a0 - box[0], b0 - box[1]))
        tb.add(crop)
    out, cov = tb.result()
    i0, j0 = y0 - box[1], x0 - box[0]
    return np.ascontiguousarray(out[i0:i0 + h, j0:j0 + w]), np.ascontiguousarray(cov[i0:i0 + h, j0:j0 + w])


def blend_tiles(tiles, grid: GridSpec, blender: str = "feather", exposure: bool = False):
    """Blend warped tiles into one (rows, cols, 3) uint8 RGB mosaic and its (rows, cols) bool coverage.

    Parameters
    ----------
    tiles : list of (tile, mask, (x0, y0))
        From :func:`warp_to_grid`.
    grid : GridSpec
    blender : {"feather", "multiband", "none"}
        ``none`` lets later tiles overwrite earlier ones.
    exposure : bool
        Gain compensation (``cv2.detail.GainCompensator`` in blocks) before blending.

    Raises
    ------
    InputError
        For an unknown blender.
    """
    if blender not in BLENDERS:
        raise InputError(f"blend: expected one of {', '.join(BLENDERS)}, got {blender!r}")
    rows, cols = grid.shape
    coverage = np.zeros((rows, cols), bool)
    if not tiles:
        return np.zeros((rows, cols, 3), np.uint8), coverage
    if not exposure or len(tiles) == 1:
        tb = TileBlender(grid, blender)
        for t in tiles:
            tb.add(t)
        return tb.result()
    imgs = [cv2.cvtColor(t[0], cv2.COLOR_RGB2BGR) for t in tiles]
    masks = [t[1] for t in tiles]
    corners = [tuple(int(v) for v in t[2]) for t in tiles]
    if exposure and len(tiles) > 1:
        comp = cv2.detail.ExposureCompensator_createDefault(cv2.detail.ExposureCompensator_GAIN_BLOCKS)
        comp.feed(corners=corners, images=[cv2.UMat(i) for i in imgs], masks=[cv2.UMat(m) for m in masks])
        for k in range(len(imgs)):
            imgs[k] = comp.apply(k, corners[k], imgs[k], masks[k])
            imgs[k] = imgs[k].get() if isinstance(imgs[k], cv2.UMat) else imgs[k]
    tb = TileBlender(grid, blender)
    for img, m, c in zip(imgs, masks, corners):
        tb._feed(img, m, c)
    return tb.result()


__all__ = ["BLENDERS", "FEATHER_HALO_PX", "TILED_BLENDERS", "TileBlender", "blend_region", "blend_tiles", "box_overlap", "pixel_from_world",
           "warp_to_grid"]
