"""Pictures of a scene for people: the truth overview with hazards, UGV, goal and survey footprints."""

from __future__ import annotations

import cv2
import numpy as np

from heteronav.geometry.camera import Camera
from heteronav.geometry.homography import apply_homography, image_from_ground
from heteronav.sim.scene import Scene

HAZARD_TINT_RGB = np.array([230, 30, 30], np.float32)
MAX_PICTURE_PX = 1200


def footprint_xy(camera: Camera, world_from_camera, ground_z_m: float = 0.0) -> np.ndarray:
    """(4, 2) world (x, y) [m] where the image's outer corners see the plane z = ground_z_m
    (pixel edges, so (-0.5, -0.5) to (W - 0.5, H - 0.5); distortion is ignored)."""
    H = image_from_ground(camera.K, world_from_camera, ground_z_m)
    w, h = camera.width - 0.5, camera.height - 0.5
    corners = np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]], float)
    return apply_homography(np.linalg.inv(H), corners)


def overview_picture(scene: Scene, footprints: list[np.ndarray] | None = None, centres: np.ndarray | None = None) -> np.ndarray:
    """RGB (H', W', 3) uint8: orthophoto with true hazards tinted red, the UGV and goal outlined,
    and optional survey footprints ((4, 2) world polygons) and shot centres ((N, 2) world)."""
    g = scene.grid
    img = scene.truth.orthophoto.astype(np.float32)
    hz = scene.truth.terrain.hazard
    img[hz] = 0.55 * img[hz] + 0.45 * HAZARD_TINT_RGB
    scale = min(1.0, MAX_PICTURE_PX / max(g.shape))
    img = cv2.resize(img.astype(np.uint8), (int(g.cols * scale), int(g.rows * scale)), interpolation=cv2.INTER_AREA)

    def px(xy):
        rc = g.world_to_cell(np.atleast_2d(xy))
        return np.round(rc[:, ::-1] * scale).astype(np.int32)

    lw = max(1, int(round(2 * scale * max(g.shape) / 1000)))
    cv2.polylines(img, [px(scene.truth.ugv.footprint())], True, (255, 255, 0), lw + 1, cv2.LINE_AA)
    goal = scene.truth.goal
    cv2.circle(img, tuple(int(v) for v in px(goal.xy)[0]), max(int(goal.radius_m / g.resolution_m * scale) + 3, 4),
               (255, 255, 0), lw + 1, cv2.LINE_AA)
    for fp in footprints or []:
        cv2.polylines(img, [px(fp)], True, (255, 255, 255), lw, cv2.LINE_AA)
    if centres is not None and len(centres):
        pts = px(centres)
        cv2.polylines(img, [pts], False, (60, 160, 255), lw, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, tuple(int(v) for v in p), lw + 2, (60, 160, 255), -1, cv2.LINE_AA)
    return img


def colourise(values: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """Map a float array to RGB with a perceptual colour map; NaN becomes black."""
    v = np.asarray(values, np.float32)
    finite = np.isfinite(v)
    if not finite.any():
        return np.zeros(v.shape + (3,), np.uint8)
    lo = float(np.nanmin(v)) if lo is None else lo
    hi = float(np.nanmax(v)) if hi is None else hi
    norm = np.zeros(v.shape, np.uint8)
    norm[finite] = np.clip((v[finite] - lo) / max(hi - lo, 1e-12) * 255, 0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(norm, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    rgb[~finite] = 0
    return rgb
