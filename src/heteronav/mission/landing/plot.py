"""The landing plot, drawn with OpenCV (it needs no plotting library).

Left: top view of the UAV's and the UGV's tracks (world x, y; north up) with the touchdown point.
Right: the UAV's altitude and the roof's height over time, over a strip coloured by the state
machine's state.
"""

from __future__ import annotations

import cv2
import numpy as np

from heteronav.errors import InputError
from heteronav.mission.landing.loop import LandingResult
from heteronav.mission.landing.fsm import STATE_CODES

#: Panel size [px] and margin [px].
PANEL_PX = 480
MARGIN_PX = 50
#: Colours (RGB).
UAV_RGB = (30, 90, 220)
UGV_RGB = (210, 40, 40)
AXIS_RGB = (90, 90, 90)
STATE_RGB = {"search": (200, 200, 200), "track": (120, 190, 250), "descend": (250, 210, 90),
             "land": (120, 210, 120), "abort": (240, 120, 120), "landed": (60, 160, 60)}
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img, s, xy, scale=0.45, rgb=(0, 0, 0)):
    cv2.putText(img, s, (int(xy[0]), int(xy[1])), FONT, scale, rgb, 1, cv2.LINE_AA)


def _nice_step(span: float) -> float:
    raw = span / 5.0
    mag = 10 ** np.floor(np.log10(max(raw, 1e-9)))
    return float(min((m * mag for m in (1, 2, 5, 10) if m * mag >= raw), default=10 * mag))


def plot_landing(result: LandingResult, title: str = "") -> np.ndarray:
    """Draw the landing plot of one run.

    Parameters
    ----------
    result : LandingResult
    title : str
        Printed above the panels, after the outcome.

    Returns
    -------
    (PANEL_PX + 2 MARGIN_PX, 2 PANEL_PX + 3 MARGIN_PX, 3) uint8 ndarray
        RGB image.

    Raises
    ------
    InputError
        If the result has an empty log.
    """
    if not isinstance(result, LandingResult) or len(result.log) == 0:
        raise InputError("result: expected a LandingResult with a non-empty log")
    H, W = PANEL_PX + 2 * MARGIN_PX, 2 * PANEL_PX + 3 * MARGIN_PX
    img = np.full((H, W, 3), 255, np.uint8)
    uav = np.column_stack([result.column("uav_x_m"), result.column("uav_y_m")])
    ugv = np.column_stack([result.column("ugv_x_m"), result.column("ugv_y_m")])
    pts = np.vstack([uav, ugv])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 0.2)) * 1.1
    centre = 0.5 * (lo + hi)
    x0, y0 = MARGIN_PX, MARGIN_PX
    scale = PANEL_PX / span

    def to_px(xy):
        u = x0 + (xy[:, 0] - (centre[0] - span / 2)) * scale
        v = y0 + ((centre[1] + span / 2) - xy[:, 1]) * scale
        return np.column_stack([u, v]).astype(np.int32)

    cv2.rectangle(img, (x0, y0), (x0 + PANEL_PX, y0 + PANEL_PX), AXIS_RGB, 1)
    step = _nice_step(span)
    for gx in np.arange(np.ceil((centre[0] - span / 2) / step) * step, centre[0] + span / 2, step):
        u = int(to_px(np.array([[gx, centre[1]]]))[0, 0])
        cv2.line(img, (u, y0), (u, y0 + PANEL_PX), (235, 235, 235), 1)
        _text(img, f"{gx:.2f}", (u - 14, y0 + PANEL_PX + 15), 0.35, AXIS_RGB)
    for gy in np.arange(np.ceil((centre[1] - span / 2) / step) * step, centre[1] + span / 2, step):
        v = int(to_px(np.array([[centre[0], gy]]))[0, 1])
        cv2.line(img, (x0, v), (x0 + PANEL_PX, v), (235, 235, 235), 1)
        _text(img, f"{gy:.2f}", (4, v + 4), 0.35, AXIS_RGB)
    cv2.polylines(img, [to_px(ugv)], False, UGV_RGB, 2, cv2.LINE_AA)
    cv2.polylines(img, [to_px(uav)], False, UAV_RGB, 1, cv2.LINE_AA)
    cv2.circle(img, tuple(int(v) for v in to_px(uav[:1])[0]), 5, UAV_RGB, 1, cv2.LINE_AA)
    if np.all(np.isfinite(result.touchdown_uav_xy_m)):
        p = to_px(result.touchdown_uav_xy_m[None])[0]
        cv2.drawMarker(img, (int(p[0]), int(p[1])), (0, 0, 0), cv2.MARKER_CROSS, 14, 2)
    _text(img, "top view [m]: UAV (blue), UGV (red), touchdown (+)", (x0, y0 - 8))

    # Altitude panel.
    t = result.column("t_s")
    z = result.column("uav_z_m")
    roof = result.column("roof_z_m")
    xa = 2 * MARGIN_PX + PANEL_PX
    strip = 14
    plot_h = PANEL_PX - strip - 4
    zlo, zhi = 0.0, float(max(np.nanmax(z), np.nanmax(roof), 0.5)) * 1.05
    t_end = max(float(t[-1]), 1e-6)

    def tz(tt, zz):
        u = xa + tt / t_end * PANEL_PX
        v = y0 + plot_h - (np.clip(zz, zlo, zhi) - zlo) / (zhi - zlo) * plot_h
        return np.column_stack([u, v]).astype(np.int32)

    cv2.rectangle(img, (xa, y0), (xa + PANEL_PX, y0 + plot_h), AXIS_RGB, 1)
    zstep = _nice_step(zhi - zlo)
    for gz in np.arange(0.0, zhi, zstep):
        v = int(tz(np.array([0.0]), np.array([gz]))[0, 1])
        cv2.line(img, (xa, v), (xa + PANEL_PX, v), (235, 235, 235), 1)
        _text(img, f"{gz:.1f}", (xa - 30, v + 4), 0.35, AXIS_RGB)
    tstep = _nice_step(t_end)
    for gt in np.arange(0.0, t_end, tstep):
        u = int(xa + gt / t_end * PANEL_PX)
        _text(img, f"{gt:g}", (u - 6, y0 + PANEL_PX + 15), 0.35, AXIS_RGB)
    cv2.polylines(img, [tz(t, roof)], False, UGV_RGB, 2, cv2.LINE_AA)
    cv2.polylines(img, [tz(t, z)], False, UAV_RGB, 2, cv2.LINE_AA)
    names = {v: k.value for k, v in STATE_CODES.items()}
    codes = result.column("state").astype(int)
    for k in range(len(t)):
        u0 = int(xa + t[k] / t_end * PANEL_PX)
        u1 = int(xa + (t[k + 1] if k + 1 < len(t) else t_end) / t_end * PANEL_PX)
        cv2.rectangle(img, (u0, y0 + PANEL_PX - strip), (max(u1, u0 + 1), y0 + PANEL_PX), STATE_RGB[names[codes[k]]], -1)
    legend_x = xa
    for name, rgb in STATE_RGB.items():
        cv2.rectangle(img, (legend_x, H - 16), (legend_x + 10, H - 6), rgb, -1)
        _text(img, name, (legend_x + 13, H - 6), 0.35)
        legend_x += 75
    _text(img, "altitude [m] over time [s]: UAV (blue), UGV roof (red); state strip", (xa, y0 - 8))
    err = "-" if not np.isfinite(result.error_m) else f"{100 * result.error_m:.1f} cm"
    _text(img, f"{result.status.value}: error {err}, {result.time_s:.2f} s, {result.aborts} aborts  {title}",
          (MARGIN_PX, 20), 0.5)
    return img
