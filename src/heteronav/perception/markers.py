"""Start and goal detection: the UGV's ArUco marker and the goal's painted circle.

Both work on single frames and on a north-up mosaic (any image whose pixels map to the ground
through a :class:`~heteronav.geometry.grid.GridSpec`). Absence or ambiguity is a
:class:`DetectionError` that says which, never a guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from heteronav.checks import image as check_image
from heteronav.checks import positive
from heteronav.errors import HeteronavError, InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.pose import Pose

#: The thesis's goal detector settings (MATLAB imfindcircles): radius 10-40 px, sensitivity 0.9.
THESIS_GOAL_RADIUS_PX = (10, 40)
THESIS_GOAL_SENSITIVITY = 0.9
#: Circles whose centres are closer than this fraction of the larger radius are one candidate.
CONCENTRIC_FRACTION = 0.5
#: The goal's paint is even: grey-level standard deviation inside half its radius at most this.
MAX_PAINT_STD = 10.0
#: Grey-level tolerance of the flood fill that outlines the painted disc.
PAINT_TOLERANCE = 25
#: The painted region's farthest pixel may lie this many equivalent radii from the centre.
MAX_DISC_ELONGATION = 1.3

_DICTIONARIES = {"DICT_4X4_50": cv2.aruco.DICT_4X4_50, "DICT_4X4_100": cv2.aruco.DICT_4X4_100,
                 "DICT_5X5_50": cv2.aruco.DICT_5X5_50, "DICT_6X6_50": cv2.aruco.DICT_6X6_50}


class DetectionError(HeteronavError):
    """The marker or the goal is absent or ambiguous; the message says which."""


@dataclass(frozen=True)
class MarkerDetection:
    """One ArUco marker in an image.

    Attributes
    ----------
    marker_id : int
    corners_uv : (4, 2) ndarray
        Pixel corners (u, v), the marker's own top-left, top-right, bottom-right, bottom-left.
    centre_uv : (2,) ndarray
        Intersection of the diagonals [px].
    up_uv : (2,) ndarray
        Unit vector in the image from the marker's bottom edge toward its top edge (the UGV's
        forward direction).
    camera_from_marker : Pose or None
        From ``solvePnP(IPPE_SQUARE)`` when a camera and the marker size are given. Marker frame:
        x toward the marker's right edge, y toward its top edge, z out of the roof.
    """

    marker_id: int
    corners_uv: np.ndarray
    centre_uv: np.ndarray
    up_uv: np.ndarray
    camera_from_marker: Pose | None = None


@dataclass(frozen=True)
class CircleDetection:
    """The goal circle: centre (u, v) [px] and radius [px]."""

    centre_uv: np.ndarray
    radius_px: float


def _grey(img: np.ndarray) -> np.ndarray:
    img = check_image("image", img)
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def _diagonal_intersection(c: np.ndarray) -> np.ndarray:
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    denom = r[0] * s[1] - r[1] * s[0]
    if abs(denom) < 1e-12:
        return c.mean(axis=0)
    t = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / denom
    return p + t * r


def detect_marker(image, marker_id: int | None = None, dictionary: str = "DICT_4X4_50",
                  camera: Camera | None = None, marker_size_m: float | None = None) -> MarkerDetection:
    """Find the UGV's ArUco marker.

    Parameters
    ----------
    image : (H, W, 3) RGB or (H, W) grey uint8 ndarray
    marker_id : int, optional
        The UGV's marker id; if None, exactly one marker of the dictionary must be visible.
    dictionary : str
        OpenCV predefined dictionary name; default ``"DICT_4X4_50"``.
    camera : Camera, optional
        With ``marker_size_m``, the marker's pose is recovered by ``solvePnP(IPPE_SQUARE)``.
    marker_size_m : float, optional
        Side of the marker's black square [m].

    Returns
    -------
    MarkerDetection

    Raises
    ------
    DetectionError
        If no matching marker is found, or several are (ambiguous).
    InputError
        For an unknown dictionary or a malformed image.
    """
    if dictionary not in _DICTIONARIES:
        raise InputError(f"dictionary: unknown ArUco dictionary {dictionary!r}; one of {', '.join(_DICTIONARIES)}")
    grey = _grey(image)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(_DICTIONARIES[dictionary]), params)
    corners, ids, _ = det.detectMarkers(grey)
    found = [] if ids is None else [(int(i), c.reshape(4, 2).astype(np.float64)) for i, c in zip(ids.ravel(), corners)]
    if marker_id is not None:
        found = [f for f in found if f[0] == int(marker_id)]
    want = f"marker id {marker_id}" if marker_id is not None else f"a {dictionary} marker"
    if not found:
        raise DetectionError(f"marker: no {want} found in the image")
    if len(found) > 1:
        ids_s = ", ".join(str(f[0]) for f in found)
        raise DetectionError(f"marker: ambiguous, {len(found)} candidates for {want} (ids {ids_s})")
    mid, c = found[0]
    centre = _diagonal_intersection(c)
    up = (c[0] + c[1]) / 2 - (c[3] + c[2]) / 2
    up /= np.linalg.norm(up)
    pose = None
    if camera is not None and marker_size_m is not None:
        h = positive("marker_size_m", marker_size_m) / 2
        obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
        ok, rvec, tvec = cv2.solvePnP(obj, c, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            raise DetectionError("marker: solvePnP could not recover the marker's pose")
        pose = Pose(cv2.Rodrigues(rvec)[0], tvec.ravel(), "camera", "marker")
    return MarkerDetection(mid, c, centre, up, pose)


def detect_goal(image, radius_px: tuple[float, float] = THESIS_GOAL_RADIUS_PX,
                sensitivity: float = THESIS_GOAL_SENSITIVITY, min_contrast: float = 60.0) -> CircleDetection:
    """Find the goal circle by the Hough transform (OpenCV ``HOUGH_GRADIENT_ALT``).

    The thesis used MATLAB's ``imfindcircles`` with radius 10-40 px and sensitivity 0.9, where a
    higher sensitivity accepts weaker circles. Here the sensitivity sets OpenCV's circle-perfectness
    threshold as ``param2 = 1 - sensitivity / 2`` (0.55 for 0.9), with the same meaning: higher
    finds more. Concentric circles (the painted disc's inner and outer edges) count as one candidate,
    the largest. A candidate must be brighter inside than on its rim by ``min_contrast`` grey levels
    (the goal is a white disc in a red ring) and evenly painted (see :data:`MAX_PAINT_STD`), which
    rejects the circles that the Hough transform finds in grass texture.

    Parameters
    ----------
    image : (H, W, 3) RGB or (H, W) grey uint8 ndarray
    radius_px : (float, float)
        Smallest and largest radius [px].
    sensitivity : float
        In (0, 1].
    min_contrast : float
        Required mean brightness difference between the disc's centre and its surroundings.

    Returns
    -------
    CircleDetection

    Raises
    ------
    DetectionError
        If no circle or several non-concentric circles are found.
    """
    lo, hi = float(radius_px[0]), float(radius_px[1])
    if not 0 < lo < hi:
        raise InputError(f"radius_px: expected 0 < min < max, got {radius_px}")
    if not 0 < sensitivity <= 1:
        raise InputError(f"sensitivity: expected a value in (0, 1], got {sensitivity}")
    grey = _grey(image)
    blurred = cv2.GaussianBlur(grey, (0, 0), 1.0)
    circles = cv2.HoughCircles(blurred, cv2.HOUGH_GRADIENT_ALT, dp=1.5, minDist=lo, param1=150,
                               param2=1.0 - sensitivity / 2, minRadius=int(np.floor(lo)), maxRadius=int(np.ceil(hi)))
    cands = [] if circles is None else [c for c in circles.reshape(-1, 3)]
    cands = [c for c in cands if _disc_contrast(grey, c) >= min_contrast and _is_painted_disc(grey, c)]
    groups: list[np.ndarray] = []
    for c in sorted(cands, key=lambda c: -c[2]):
        if not any(np.hypot(*(c[:2] - g[:2])) < CONCENTRIC_FRACTION * max(g[2], c[2]) for g in groups):
            groups.append(c)
    if not groups:
        raise DetectionError(f"goal: no circle of radius {lo:g}-{hi:g} px found in the image")
    if len(groups) > 1:
        where = "; ".join(f"({g[0]:.0f}, {g[1]:.0f})" for g in groups[:5])
        raise DetectionError(f"goal: ambiguous, {len(groups)} candidate circles at (u, v) {where}")
    g = groups[0]
    return CircleDetection(np.array([g[0], g[1]], np.float64), float(g[2]))


def _disc_contrast(grey: np.ndarray, c) -> float:
    """Mean grey level inside half the radius minus that of an annulus at 1.3-1.6 radii; -inf when
    the inside is not evenly painted (its standard deviation exceeds :data:`MAX_PAINT_STD`)."""
    u, v, r = float(c[0]), float(c[1]), float(c[2])
    h, w = grey.shape
    r_out = 1.6 * r
    u0, u1 = int(max(u - r_out, 0)), int(min(u + r_out + 1, w))
    v0, v1 = int(max(v - r_out, 0)), int(min(v + r_out + 1, h))
    vv, uu = np.mgrid[v0:v1, u0:u1]
    d = np.hypot(uu - u, vv - v)
    patch = grey[v0:v1, u0:u1].astype(np.float64)
    inner = patch[d <= 0.5 * r]
    ring = patch[(d >= 1.3 * r) & (d <= r_out)]
    if inner.size == 0 or ring.size == 0 or inner.std() > MAX_PAINT_STD:
        return -np.inf
    return float(inner.mean() - ring.mean())


def _is_painted_disc(grey: np.ndarray, c) -> bool:
    """True if the evenly painted region around the centre is a disc, not the end of a bar.

    The region is flood-filled from the centre (tolerance :data:`PAINT_TOLERANCE`) inside a window of
    three radii; a disc of equivalent radius r_eq = sqrt(area / pi) has all its pixels within r_eq of
    its centre, so the region's farthest pixel may lie at most :data:`MAX_DISC_ELONGATION` r_eq away.
    """
    u, v, r = float(c[0]), float(c[1]), float(c[2])
    h, w = grey.shape
    half = int(np.ceil(3 * r))
    u0, v0 = int(max(u - half, 0)), int(max(v - half, 0))
    patch = grey[v0 : int(min(v + half + 1, h)), u0 : int(min(u + half + 1, w))].copy()
    seed = (int(round(u)) - u0, int(round(v)) - v0)
    if not (0 <= seed[0] < patch.shape[1] and 0 <= seed[1] < patch.shape[0]):
        return False
    mask = np.zeros((patch.shape[0] + 2, patch.shape[1] + 2), np.uint8)
    cv2.floodFill(patch, mask, seed, 0, PAINT_TOLERANCE, PAINT_TOLERANCE, 4 | cv2.FLOODFILL_MASK_ONLY | (1 << 8))
    region = mask[1:-1, 1:-1] > 0
    if region[0, :].any() or region[-1, :].any() or region[:, 0].any() or region[:, -1].any():
        return False  # runs out of the window: a bar, a wall, a large even surface
    vv, uu = np.nonzero(region)
    r_eq = np.sqrt(region.sum() / np.pi)
    far = np.hypot(uu + u0 - u, vv + v0 - v).max()
    return bool(r_eq >= 0.5 * r and far <= MAX_DISC_ELONGATION * r_eq + 1.5)


@dataclass(frozen=True)
class StartEstimate:
    """The UGV on the map: centre (x, y) [m], heading [rad], footprint corners (4, 2) [m]."""

    xy_m: np.ndarray
    yaw_rad: float
    footprint_xy: np.ndarray


def ugv_footprint(xy: np.ndarray, yaw: float, length_m: float, width_m: float) -> np.ndarray:
    """(4, 2) corners [m] of a ``length_m`` x ``width_m`` body centred at ``xy`` with heading ``yaw``."""
    return _footprint(np.asarray(xy, float), float(yaw), length_m, width_m)


def _footprint(xy: np.ndarray, yaw: float, length_m: float, width_m: float) -> np.ndarray:
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    hl, hw = length_m / 2, width_m / 2
    return np.array([xy + hl * fwd + hw * left, xy + hl * fwd - hw * left, xy - hl * fwd - hw * left,
                     xy - hl * fwd + hw * left])


def ugv_from_marker_pose(world_from_marker: Pose, length_m: float, width_m: float) -> StartEstimate:
    """The UGV on the ground from its marker's 3-D pose in the world (e.g. a single frame's
    ``camera_from_marker`` composed with that frame's ``world_from_camera``).

    The marker's y axis (toward its top edge) is the UGV's forward direction. Unlike a detection on a
    ground-plane mosaic, this has no parallax error from the roof's height.
    """
    positive("length_m", length_m)
    positive("width_m", width_m)
    xy = world_from_marker.translation[:2].copy()
    fwd = world_from_marker.rotation[:, 1]
    yaw = float(np.arctan2(fwd[1], fwd[0]))
    return StartEstimate(xy, yaw, _footprint(xy, yaw, length_m, width_m))


def ugv_on_map(detection: MarkerDetection, grid: GridSpec, length_m: float, width_m: float) -> StartEstimate:
    """The UGV's position, heading and footprint on a north-up map from its marker.

    The marker is centred on the roof with its top edge toward the front, so the marker centroid is
    the UGV's centre and the marker's up vector its heading. ``detection`` must come from an image
    whose pixels are the grid's cells, (u, v) = (col, row): a mosaic or an orthophoto.
    """
    positive("length_m", length_m)
    positive("width_m", width_m)
    xy = grid.cell_to_world(detection.centre_uv[None, ::-1])[0]
    fwd_xy = np.array([detection.up_uv[0], -detection.up_uv[1]])  # image v grows southward
    yaw = float(np.arctan2(fwd_xy[1], fwd_xy[0]))
    return StartEstimate(xy, yaw, _footprint(xy, yaw, length_m, width_m))


def goal_on_map(circle: CircleDetection, grid: GridSpec) -> tuple[np.ndarray, float]:
    """Goal centre (x, y) [m] and radius [m] from a circle found in a map image."""
    xy = grid.cell_to_world(circle.centre_uv[None, ::-1])[0]
    return xy, circle.radius_px * grid.resolution_m
