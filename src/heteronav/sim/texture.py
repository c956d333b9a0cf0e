"""Procedural, seeded ground textures and paint.

Textures are albedo only (an overcast sky: no shading), so hills and pits, which wear the ground's
texture, are invisible in a single image; only depth shows them.
"""

from __future__ import annotations

import cv2
import numpy as np

GRASS_RGB = np.array([72, 118, 46], np.float32)
SOIL_RGB = np.array([128, 100, 66], np.float32)
DRY_RGB = np.array([150, 146, 84], np.float32)

BOX_COLOURS_RGB = np.array([[200, 40, 35], [40, 80, 190], [230, 140, 20], [120, 40, 150], [20, 150, 160]], np.uint8)
WALL_RGB = np.array([205, 205, 200], np.uint8)
UGV_ROOF_RGB = np.array([45, 45, 50], np.uint8)
GOAL_FILL_RGB = np.array([250, 250, 245], np.uint8)
GOAL_RING_RGB = np.array([215, 30, 30], np.uint8)


def smooth_noise(shape: tuple[int, int], cell_px: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-variance value noise of feature size ``cell_px`` (bicubic upsampling)."""
    out = np.zeros(shape, np.float32)
    _add_smooth_noise(out, cell_px, rng, None)
    return out


def _add_smooth_noise(total: np.ndarray, cell_px: float, rng: np.random.Generator, amp: float | None) -> None:
    """``total += amp * smooth_noise(total.shape, cell_px, rng)`` (``amp`` None: ``total`` holds
    zeros and gets the noise itself), in bands of rows: the float32 operations and their order
    are those of the whole-array formula, so the bytes are the same, without a second
    (H, W) temporary."""
    h, w = total.shape
    gh, gw = max(int(np.ceil(h / cell_px)) + 3, 4), max(int(np.ceil(w / cell_px)) + 3, 4)
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    scale = cell_px
    big = cv2.resize(coarse, (int(np.ceil(gw * scale)), int(np.ceil(gh * scale))), interpolation=cv2.INTER_CUBIC)
    oy = int(rng.integers(0, max(big.shape[0] - h, 0) + 1))
    ox = int(rng.integers(0, max(big.shape[1] - w, 0) + 1))
    out = big[oy : oy + h, ox : ox + w]
    mean, std = out.mean(), out.std()
    for rows in _bands(h):
        band = out[rows] - mean
        band /= std + 1e-9
        if amp is None:
            total[rows] = band
        else:
            band *= amp
            total[rows] += band


def fractal_noise(shape: tuple[int, int], finest_px: float, coarsest_px: float, rng: np.random.Generator,
                  persistence: float = 0.6) -> np.ndarray:
    """Sum of octaves of :func:`smooth_noise` from ``coarsest_px`` down to ``finest_px``; unit variance."""
    total = np.zeros(shape, np.float32)
    amp, size = 1.0, float(coarsest_px)
    while size >= finest_px * 0.999:
        _add_smooth_noise(total, max(size, 1.0), rng, amp)
        amp *= persistence
        size /= 2.0
    mean, std = total.mean(), total.std()
    total -= mean
    total /= std + 1e-9
    return total


def ground_texture(shape: tuple[int, int], resolution_m: float, texture: str, texture_scale_m: float,
                   rng: np.random.Generator) -> np.ndarray:
    """Albedo of bare ground: (H, W, 3) uint8 RGB.

    ``"grass"``: grass and soil patches with detail down to ``texture_scale_m``, rich in corners for
    feature matching. ``"uniform"``: an even lawn with faint, fine-grained variation only, so
    features are scarce.
    """
    finest = max(texture_scale_m / resolution_m, 1.0)
    out = np.empty((*shape, 3), np.uint8)
    if texture == "uniform":
        fine = smooth_noise(shape, max(finest, 1.0), rng)
        for rows in _bands(shape[0]):
            grey = 1.0 + 0.015 * fine[rows]
            out[rows] = np.clip(GRASS_RGB[None, None, :] * grey[..., None], 0, 255).astype(np.uint8)
        return out
    patches = fractal_noise(shape, finest * 8, finest * 64, rng)
    dry_noise = fractal_noise(shape, finest * 4, finest * 32, rng)
    # light = 1 + 0.22 detail + 0.10 speck, built in place (the same values, fewer whole-grid arrays)
    light = fractal_noise(shape, finest, finest * 8, rng, persistence=0.8)
    light *= 0.22
    light += 1.0
    speck = np.empty(shape, np.float32)
    for rows in _bands(shape[0]):  # drawn in order by bands: the same stream, no float64 (H, W) array
        speck[rows] = rng.standard_normal((rows.stop - rows.start, shape[1]), dtype=np.float64)
    cv2.GaussianBlur(speck, (0, 0), max(finest * 0.35, 0.5), dst=speck)
    speck /= speck.std() + 1e-9
    speck *= 0.10
    light += speck
    del speck
    # the colour per band of rows: the (H, W, 3) float temporaries of a field-size albedo would be
    # several GB at once; every value is elementwise, so the bands give the same bytes
    for rows in _bands(shape[0]):
        soil = np.clip(0.5 + 0.6 * patches[rows], 0.0, 1.0)[..., None]
        dry = np.clip(dry_noise[rows] * 0.5, 0.0, 1.0)[..., None]
        base = GRASS_RGB * (1 - soil) + SOIL_RGB * soil
        base = base * (1 - 0.5 * dry) + DRY_RGB * (0.5 * dry)
        out[rows] = np.clip(base * light[rows][..., None], 0, 255).astype(np.uint8)
    return out


#: Rows of the albedo composed at once (bounds the float temporaries to a few tens of MB).
TEXTURE_BAND_ROWS = 512


def _bands(rows: int) -> list[slice]:
    return [slice(r, min(r + TEXTURE_BAND_ROWS, rows)) for r in range(0, rows, TEXTURE_BAND_ROWS)]


def aruco_decal(marker_id: int) -> np.ndarray:
    """(8, 8) uint8 ArUco DICT_4X4_50 marker, one value per cell, with a one-cell white quiet zone."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, int(marker_id), 6)
    return np.pad(marker, 1, constant_values=255)
