"""Draw a path on its map (an RGB array; writing it is the caller's job)."""

from __future__ import annotations

import cv2
import numpy as np

from heteronav.planning.gridmap import GridMap

#: Colours (RGB) of the overlay.
FREE_RGB = (235, 235, 235)
MARGIN_RGB = (170, 170, 170)
OBSTACLE_RGB = (40, 40, 40)
PATH_RGB = (220, 30, 30)
START_RGB = (30, 90, 220)
GOAL_RGB = (20, 160, 60)


def draw_path(gmap: GridMap, cells: np.ndarray | None, background: np.ndarray | None = None) -> np.ndarray:
    """Render the map with the path drawn on it.

    Parameters
    ----------
    gmap : GridMap
    cells : (N, 2) float ndarray or None
        Waypoints (row, col); None draws the map alone.
    background : (H, W, 3) uint8 ndarray, optional
        Image to draw on (e.g. the top view); obstacles are then tinted, not painted.

    Returns
    -------
    (H, W, 3) uint8 ndarray
        RGB image.
    """
    h, w = gmap.shape
    if background is None:
        img = np.empty((h, w, 3), np.uint8)
        img[:] = FREE_RGB
        if gmap.elevation is not None and np.isfinite(gmap.elevation).any():
            z = gmap.elevation.astype(np.float64)
            lo, hi = np.nanpercentile(z, [1, 99])
            shade = np.clip((z - lo) / max(hi - lo, 1e-9), 0, 1)
            shade = np.where(np.isfinite(shade), shade, 0.5)
            img[:] = (np.array(FREE_RGB) * (0.75 + 0.25 * shade[..., None])).astype(np.uint8)
        img[~gmap.passable] = MARGIN_RGB
        img[gmap.base_blocked] = OBSTACLE_RGB
    else:
        img = np.asarray(background, np.uint8).copy()
        tint = ~gmap.passable
        img[tint] = (0.6 * img[tint] + 0.4 * np.array(OBSTACLE_RGB)).astype(np.uint8)
    if cells is not None and len(cells):
        thick = max(1, int(round(min(h, w) / 300)))
        pts = np.round(np.asarray(cells)[:, ::-1]).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], False, PATH_RGB, thick, lineType=cv2.LINE_AA if thick > 1 else cv2.LINE_8)
        rad = max(2, 2 * thick)
        cv2.circle(img, tuple(int(v) for v in pts[0, 0]), rad, START_RGB, -1)
        cv2.circle(img, tuple(int(v) for v in pts[-1, 0]), rad, GOAL_RGB, -1)
    return img
