"""Measured-against-predicted plots drawn with OpenCV (no matplotlib below ``mission``)."""

from __future__ import annotations

import cv2
import numpy as np

from heteronav.vehicles.logs import OUTPUT_NAMES

#: Panel size [px].
PANEL_W, PANEL_H = 900, 150


def plot_validation(t_s, measured, predicted, title: str) -> np.ndarray:
    """Six stacked panels (x, y, z, roll, pitch, yaw): measured black, free-run prediction red.

    Returns
    -------
    (6 * PANEL_H, PANEL_W, 3) uint8 ndarray, RGB.
    """
    t = np.asarray(t_s, float)
    img = np.full((6 * PANEL_H, PANEL_W, 3), 255, np.uint8)
    for i, name in enumerate(OUTPUT_NAMES):
        y0 = i * PANEL_H
        m = np.asarray(measured)[:, i]
        p = np.asarray(predicted)[:, i]
        finite = np.isfinite(p)
        lo, hi = np.min(m), np.max(m)
        span = max(hi - lo, 1e-9)
        lo, hi = lo - 0.1 * span, hi + 0.1 * span

        def to_px(tt, yy):
            u = (tt - t[0]) / max(t[-1] - t[0], 1e-9) * (PANEL_W - 60) + 50
            v = y0 + PANEL_H - 10 - (np.clip(yy, lo, hi) - lo) / (hi - lo) * (PANEL_H - 30)
            return np.column_stack([u, v]).astype(np.int32)

        cv2.polylines(img, [to_px(t, m)], False, (0, 0, 0), 1, cv2.LINE_AA)
        if finite.any():
            cv2.polylines(img, [to_px(t[finite], p[finite])], False, (220, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{title}: {name}", (55, y0 + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.line(img, (0, y0 + PANEL_H - 1), (PANEL_W, y0 + PANEL_H - 1), (200, 200, 200), 1)
    return img
