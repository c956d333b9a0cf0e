"""The thesis's image-based planner (sec. 4.1.1 a-g; paper [43]), working from a top-view image and
its disparity map, never from the truth.

Steps (thesis letter in brackets)
---------------------------------
1. (a) Pre-filter: Gaussian smoothing, then Canny (default), Prewitt, Sobel or LoG edges of the
   grey image.
2. (f) The disparity map becomes a second image. ``disparity_mode="colormap"`` is the thesis's:
   the disparity is smoothed over ``window_px`` and mapped linearly onto 0-255 over an interval of
   ``omega_px`` pixels centred on its median. ``disparity_mode="slope"`` (our default) converts it
   to terrain slope, ``atan(|grad(f B / d)|)``, and scales ``max_slope_deg`` to grey 255, so gentle
   hills and pits whose disparity changes by a pixel or two still give strong borders.
3. (b) Corners (FAST by default; Harris or Shi-Tomasi) on both edge maps.
4. (c) Borders: probabilistic Hough line segments on the image's edges, and on the disparity's
   edges either Hough segments (thesis) or, by default, the edge contours simplified into closed
   polygons (round hills and pits otherwise leave gaps between chords); end points closer than
   ``merge_distance_px`` are merged into their mean.
5. (g) Waypoints: start, goal, the corners and the merged line ends. Two waypoints are joined when
   their segment crosses no border line, by the line-intersection test of eqs. 4.3-4.6 (a crossing
   when both lambdas lie in [0, 1]). We add a margin the thesis lacks: the segment must also keep
   ``clearance_px`` from every border (default: the map's robot radius), and waypoints closer than
   that to a border are pushed away from it first.
6. Dijkstra over the accepted segments joins start and goal by straight lines.

Features of the UGV itself (around the start) would read as an obstacle, as the thesis notes, and so
would the painted goal circle; those within ``start_clear_radius_px`` of the start or the goal are
dropped.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.planning._raw import Raw
from heteronav.planning._sampling import graph_shortest_path
from heteronav.planning.gridmap import GridMap

PREFILTERS = ("canny", "prewitt", "sobel", "log")
CORNER_METHODS = ("fast", "harris", "shi-tomasi")
#: Thesis stereo settings (sec. 5.2.1): colour-map interval omega [px] and window size [px].
THESIS_OMEGA_PX = 50.0
THESIS_WINDOW_PX = 10
#: Douglas-Peucker tolerance of the disparity contour borders [px].
CONTOUR_TOLERANCE_PX = 2.0
#: Waypoints are pushed at least this far off every border [px] (a waypoint on a border line would
#: make every segment through it "cross" that line at lambda = 0 or 1).
MIN_WAYPOINT_OFFSET_PX = 2.0
#: Pushing a waypoint away from a border: steps tried.
_PUSH_ITERATIONS = 4
#: A border farther than the clearance plus this from a segment's bounding box is not tested [px]:
#: it can neither cross the segment nor come within the clearance (the slack covers rounding).
_BOX_SLACK_PX = 1e-6
#: Cells of the disparity image's slope computed at once (a band of rows).
_BAND_ELEMENTS = 1 << 20
#: Waypoints pushed per block, so that the (points x borders) arrays stay small on large maps.
_PUSH_BLOCK_ELEMENTS = 1 << 20


# ---------------------------------------------------------------- geometry (eqs. 4.3-4.6)
@njit(cache=True, nogil=True)
def line_intersection_lambdas(p1, q1, p2, q2):
    """Solve eq. 4.6 for the two segments p1-q1 and p2-q2.

    With ``L1 = P1 + l1 * u1`` and ``L2 = P2 + l2 * u2`` (u the segment vectors, so lambda in
    [0, 1] spans each segment), ``[l1, l2] = [[u1, -u2]]^-1 (P2 - P1)``.

    Returns
    -------
    (float, float, bool)
        lambda1, lambda2, and whether the matrix was invertible (not parallel).
    """
    u1x, u1y = q1[0] - p1[0], q1[1] - p1[1]
    u2x, u2y = q2[0] - p2[0], q2[1] - p2[1]
    det = u1x * (-u2y) - (-u2x) * u1y
    if abs(det) < 1e-12:
        return 0.0, 0.0, False
    bx, by = p2[0] - p1[0], p2[1] - p1[1]
    l1 = (bx * (-u2y) - (-u2x) * by) / det
    l2 = (u1x * by - u1y * bx) / det
    return l1, l2, True


@njit(cache=True, nogil=True)
def _point_seg_dist(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    L = dx * dx + dy * dy
    t = 0.0 if L == 0.0 else ((px - ax) * dx + (py - ay) * dy) / L
    t = min(max(t, 0.0), 1.0)
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return math.sqrt(ex * ex + ey * ey)


@njit(cache=True, nogil=True)
def _segment_clear(p, q, lines, boxes, clearance):
    # a line whose bounding box lies more than the clearance (and a rounding slack) away from the
    # segment's on either axis can neither cross it nor come within the clearance: skipped
    reach = clearance + _BOX_SLACK_PX
    lo0, hi0 = min(p[0], q[0]) - reach, max(p[0], q[0]) + reach
    lo1, hi1 = min(p[1], q[1]) - reach, max(p[1], q[1]) + reach
    for k in range(lines.shape[0]):
        if boxes[k, 0] > hi0 or boxes[k, 2] < lo0 or boxes[k, 1] > hi1 or boxes[k, 3] < lo1:
            continue
        a = lines[k, 0:2]
        b = lines[k, 2:4]
        l1, l2, ok = line_intersection_lambdas(p, q, a, b)
        if ok and 0.0 <= l1 <= 1.0 and 0.0 <= l2 <= 1.0:
            return False
        if clearance > 0.0:
            d = min(_point_seg_dist(p[0], p[1], a[0], a[1], b[0], b[1]),
                    _point_seg_dist(q[0], q[1], a[0], a[1], b[0], b[1]),
                    _point_seg_dist(a[0], a[1], p[0], p[1], q[0], q[1]),
                    _point_seg_dist(b[0], b[1], p[0], p[1], q[0], q[1]))
            if d < clearance:
                return False
    return True


@njit(cache=True, nogil=True)
def accepted_pairs(nodes, lines, clearance):
    """(M, 2) index pairs of nodes whose segment crosses no line and keeps ``clearance`` [px].

    Parameters
    ----------
    nodes : (N, 2) float64 ndarray
        Waypoints (row, col) [px].
    lines : (L, 4) float64 ndarray
        Border segments (r0, c0, r1, c1) [px].
    clearance : float
        Smallest distance kept from every border [px]; 0 keeps the bare crossing test.

    Returns
    -------
    (M, 2) int64 ndarray
        Pairs ``i < j`` in row-major order.
    """
    n = nodes.shape[0]
    boxes = np.empty((lines.shape[0], 4))
    for k in range(lines.shape[0]):
        boxes[k, 0] = min(lines[k, 0], lines[k, 2])
        boxes[k, 1] = min(lines[k, 1], lines[k, 3])
        boxes[k, 2] = max(lines[k, 0], lines[k, 2])
        boxes[k, 3] = max(lines[k, 1], lines[k, 3])
    out = np.empty((n * (n - 1) // 2, 2), np.int64)
    m = 0
    for i in range(n):
        for j in range(i + 1, n):
            if _segment_clear(nodes[i], nodes[j], lines, boxes, clearance):
                out[m, 0] = i
                out[m, 1] = j
                m += 1
    return out[:m]


# ---------------------------------------------------------------- vision steps
def edge_map(grey: np.ndarray, prefilter: str, canny_low: float, canny_high: float, blur_sigma_px: float) -> np.ndarray:
    """(H, W) uint8 edge map (0 or 255) of a grey image (step a)."""
    g: np.ndarray = grey.astype(np.float32)
    if blur_sigma_px > 0:
        g = cv2.GaussianBlur(g, (0, 0), blur_sigma_px)
    if prefilter == "canny":
        return cv2.Canny(np.clip(g, 0, 255).astype(np.uint8), canny_low, canny_high)
    if prefilter in ("prewitt", "sobel"):
        w = 1.0 if prefilter == "prewitt" else 2.0
        kx = np.array([[-1, 0, 1], [-w, 0, w], [-1, 0, 1]], np.float32)
        gx = cv2.filter2D(g, -1, kx)
        gy = cv2.filter2D(g, -1, kx.T)
        mag = np.hypot(gx, gy) / (2 + w)
    else:  # log
        mag = np.abs(cv2.filter2D(g, -1, np.array([[0, 1, 0], [1, -4, 1], [0, 1, 0]], np.float32)))
    return np.where(mag >= canny_high / 4.0, 255, 0).astype(np.uint8)


def disparity_image(disparity: np.ndarray, mode: str, omega_px: float, window_px: int, focal_px: float | None,
                    baseline_m: float | None, resolution_m: float, max_slope_deg: float) -> np.ndarray:
    """(H, W) uint8 image of the disparity map for the detectors (step f); see the module notes.

    Parameters
    ----------
    disparity : (H, W) float ndarray
        Disparity [px]; NaN or <= 0 invalid (filled with the median of the valid values).
    mode : {"slope", "colormap"}
    omega_px : float
        ``colormap``: the disparity interval mapped onto 0-255 [px].
    window_px : int
        Box smoothing window [px].
    focal_px, baseline_m : float or None
        ``slope``: the rig that turns disparity into depth [px], [m].
    resolution_m : float
        Grid cell size [m] (the slope's run).
    max_slope_deg : float
        ``slope``: the slope mapped onto 255 [deg].

    Returns
    -------
    (H, W) uint8 ndarray

    Notes
    -----
    The arithmetic is in float64, in place, and the slope by bands of rows with the gradient's
    neighbour rows: the whole map's values, with two map-sized arrays at most (issue 15: a map of
    10.8 M cells had needed 0.6 GB of temporaries here).
    """
    d: np.ndarray = np.array(disparity, np.float64)
    valid = np.isfinite(d)
    valid &= d > 0
    if not valid.any():
        raise InputError("disparity: no valid (finite, > 0) value")
    fill = float(np.median(d[valid], overwrite_input=True))
    np.logical_not(valid, out=valid)
    np.copyto(d, fill, where=valid)
    del valid
    if window_px > 1:
        d = cv2.blur(d, (int(window_px), int(window_px)))
    if mode == "colormap":
        d -= fill
        d /= omega_px
        d += 0.5
        d *= 255.0
        return np.clip(d, 0, 255, out=d).astype(np.uint8)
    if focal_px is None or baseline_m is None:
        raise InputError(f"focal_px, baseline_m: mode {mode!r} needs both, got {focal_px!r} and {baseline_m!r}")
    depth_m = np.divide(focal_px * baseline_m, d, out=d)
    out = np.empty(depth_m.shape, np.uint8)
    rows = depth_m.shape[0]
    band = max(1, _BAND_ELEMENTS // max(depth_m.shape[1], 1))
    for r0 in range(0, rows, band):
        # np.gradient's central differences need a row on each side: the band is cut with one more
        # row above and below (where the map has them), so every value is the whole map's
        r1 = min(r0 + band, rows)
        a, b = max(r0 - 1, 0), min(r1 + 1, rows)
        block = depth_m[a:b]
        if block.shape[0] > 1:
            gy, gx = np.gradient(block, resolution_m)
        else:  # a map of one row: no north-south gradient
            gy, gx = np.zeros_like(block), np.gradient(block[0], resolution_m)[None]
        slope = np.hypot(gx, gy, out=gx)
        del gy
        np.arctan(slope, out=slope)
        np.degrees(slope, out=slope)
        slope /= max_slope_deg
        slope *= 255.0
        out[r0:r1] = np.clip(slope, 0, 255, out=slope)[r0 - a:r0 - a + (r1 - r0)]
    return out


def detect_corners(img: np.ndarray, method: str, fast_threshold: int, max_corners: int, quality: float,
                   min_distance_px: float) -> np.ndarray:
    """(K, 2) corners (row, col) of a uint8 image (step b), strongest first, at most ``max_corners``."""
    if method == "fast":
        kps = cv2.FastFeatureDetector_create(  # type: ignore[attr-defined]
            threshold=int(fast_threshold), nonmaxSuppression=True).detect(img)
        kps = sorted(kps, key=lambda k: -k.response)
        pts = np.array([[k.pt[1], k.pt[0]] for k in kps], np.float64).reshape(-1, 2)
        # keep strongest with a minimum spacing
        kept: list[np.ndarray] = []
        for p in pts:
            if len(kept) >= max_corners:
                break
            if not kept or np.min(np.hypot(*(np.array(kept) - p).T)) >= min_distance_px:
                kept.append(p)
        return np.array(kept, np.float64).reshape(-1, 2)
    found = cv2.goodFeaturesToTrack(img, maxCorners=int(max_corners), qualityLevel=float(quality),
                                    minDistance=float(min_distance_px), useHarrisDetector=(method == "harris"))
    if found is None:
        return np.zeros((0, 2))
    return found[:, 0, ::-1].astype(np.float64)


def detect_borders(edges: np.ndarray, threshold: int, min_length_px: float, max_gap_px: float) -> np.ndarray:
    """(L, 4) Hough line segments (r0, c0, r1, c1) of an edge map (step c)."""
    lines = cv2.HoughLinesP(edges, 1.0, np.pi / 180.0, int(threshold), minLineLength=float(min_length_px),
                            maxLineGap=float(max_gap_px))
    if lines is None:
        return np.zeros((0, 4))
    seg = np.asarray(lines).reshape(-1, 4)
    x0, y0, x1, y1 = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3]
    return np.stack([y0, x0, y1, x1], axis=1).astype(np.float64)


def detect_contour_borders(edges: np.ndarray, tolerance_px: float, min_length_px: float) -> np.ndarray:
    """(L, 4) segments (r0, c0, r1, c1) of the edge map's contours, simplified by Douglas-Peucker.

    Unlike Hough segments, consecutive segments share their end points, so a round border (a hill
    or a pit in the disparity) comes out closed.
    """
    contours, _ = cv2.findContours((edges > 0).astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    segs = []
    for cnt in contours:
        if cv2.arcLength(cnt, True) < min_length_px:
            continue
        poly = cv2.approxPolyDP(cnt, tolerance_px, True)[:, 0, ::-1].astype(np.float64)
        if len(poly) < 2:
            continue
        nxt = np.roll(poly, -1, axis=0)
        segs.append(np.hstack([poly, nxt]))
    if not segs:
        return np.zeros((0, 4))
    out = np.vstack(segs)
    return out[np.hypot(out[:, 0] - out[:, 2], out[:, 1] - out[:, 3]) > 0]


def merge_endpoints(lines: np.ndarray, merge_distance_px: float) -> np.ndarray:
    """Replace end points closer than ``merge_distance_px`` (transitively) by their mean."""
    if len(lines) == 0 or merge_distance_px <= 0:
        return lines.copy()
    pts = lines.reshape(-1, 2)
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(pts).query_pairs(merge_distance_px, output_type="ndarray")
    from scipy.sparse import coo_matrix

    n = len(pts)
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else coo_matrix((n, n))
    _, lab = connected_components(adj, directed=False)
    sums = np.zeros((lab.max() + 1, 2))
    np.add.at(sums, lab, pts)
    counts = np.bincount(lab)
    merged = (sums / counts[:, None])[lab]
    out = merged.reshape(-1, 4)
    keep = np.hypot(out[:, 0] - out[:, 2], out[:, 1] - out[:, 3]) > 0
    return out[keep]


def _push_away(points: np.ndarray, lines: np.ndarray, clearance: float, shape) -> np.ndarray:
    """Move points closer than ``clearance`` to a line away from it; drop those that stay too close.

    Each point moves on its own, so the points go in blocks of at most
    :data:`_PUSH_BLOCK_ELEMENTS` point-line pairs.
    """
    if len(lines) == 0 or clearance <= 0 or len(points) == 0:
        return points
    step = max(1, _PUSH_BLOCK_ELEMENTS // len(lines))
    return np.concatenate([_push_block(points[i:i + step], lines, clearance, shape)
                           for i in range(0, len(points), step)])


def _push_block(points: np.ndarray, lines: np.ndarray, clearance: float, shape) -> np.ndarray:
    a, b = lines[:, 0:2], lines[:, 2:4]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(axis=1), 1e-12)
    pts = points.copy()
    for _ in range(_PUSH_ITERATIONS):
        t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(-1) / L2[None], 0, 1)
        near = a[None] + t[..., None] * ab[None]
        vec = pts[:, None, :] - near
        dist = np.hypot(vec[..., 0], vec[..., 1])
        k = np.argmin(dist, axis=1)
        dmin = dist[np.arange(len(pts)), k]
        bad = dmin < clearance
        if not bad.any():
            break
        v = vec[np.arange(len(pts)), k]
        norm = np.maximum(dmin, 1e-9)[:, None]
        direction = np.where(dmin[:, None] > 1e-9, v / norm, np.array([[1.0, 0.0]]))
        pts[bad] = near[np.arange(len(pts)), k][bad] + direction[bad] * (clearance + 1.0)
    t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(-1) / L2[None], 0, 1)
    dist = np.hypot(*(pts[:, None, :] - (a[None] + t[..., None] * ab[None])).transpose(2, 0, 1))
    ok = (dist.min(axis=1) >= clearance) & (pts[:, 0] >= 0) & (pts[:, 1] >= 0) & \
        (pts[:, 0] <= shape[0] - 1) & (pts[:, 1] <= shape[1] - 1)
    return pts[ok]


def plan_image(gmap: GridMap, start, goal, *, image=None, disparity=None, focal_px: float | None = None,
               baseline_m: float | None = None, prefilter: str = "canny", blur_sigma_px: float = 2.0,
               canny_low: float = 60.0, canny_high: float = 180.0, disparity_mode: str = "slope",
               omega_px: float = THESIS_OMEGA_PX, window_px: int = THESIS_WINDOW_PX, max_slope_deg: float = 20.0,
               corner_method: str = "fast", fast_threshold: int = 20, max_corners: int = 150,
               corner_quality: float = 0.01, corner_min_distance_px: float = 15.0, hough_threshold: int = 30,
               hough_min_length_px: float = 40.0, hough_max_gap_px: float = 5.0,
               disparity_borders: str = "contours", disparity_hough_threshold: int = 10,
               disparity_hough_min_length_px: float = 10.0,
               merge_distance_px: float = 10.0,
               clearance_px: float | None = None, start_clear_radius_px: float | None = None) -> Raw:
    """The thesis's image-based planner (see the module notes for the steps).

    Parameters
    ----------
    gmap : GridMap
        Gives only the grid (image pixel (col, row) = grid cell (row, col)) and the robot radius;
        its obstacles are not used.
    start, goal : (int, int)
        Start (the UGV) and goal cells, e.g. from the marker and circle detectors.
    image : (H, W, 3) uint8 ndarray
        Top-view RGB image on the grid.
    disparity : (H, W) float ndarray
        Disparity [px] of the top view (NaN or <= 0 invalid).
    focal_px, baseline_m : float
        Stereo rig; needed by ``disparity_mode="slope"``.
    prefilter : {"canny", "prewitt", "sobel", "log"}
    blur_sigma_px, canny_low, canny_high : float
        Smoothing before the edge filter [px] and its thresholds (grey levels).
    disparity_mode : {"slope", "colormap"}
    omega_px : float
        Thesis's omega: the disparity interval mapped onto 0-255 in ``colormap`` mode [px].
    window_px : int
        Thesis's window: the disparity smoothing window [px].
    max_slope_deg : float
        Slope mapped to grey 255 in ``slope`` mode [deg].
    corner_method : {"fast", "harris", "shi-tomasi"}
    fast_threshold : int
        FAST intensity threshold.
    max_corners : int
        Most corners kept per image.
    corner_quality, corner_min_distance_px : float
        Harris / Shi-Tomasi quality level; minimum corner spacing [px].
    hough_threshold : int
        Votes for a Hough line.
    hough_min_length_px, hough_max_gap_px : float
        Shortest segment and largest gap [px] of the image's Hough lines (long, so that ground
        texture gives none).
    disparity_borders : {"contours", "hough"}
        Borders on the disparity edges: closed Douglas-Peucker polygons of the edge contours (our
        default: round hills and pits stay closed) or Hough segments as on the image (thesis).
    disparity_hough_threshold : int
        Votes for a Hough line on the disparity edges.
    disparity_hough_min_length_px : float
        Shortest segment on the disparity edges [px] (short, so that the round borders of hills and
        pits come out as chains of chords).
    merge_distance_px : float
        End points closer than this are merged [px].
    clearance_px : float, optional
        Margin kept from every border [px]; default the map's robot radius (0 reproduces the
        thesis's bare intersection test).
    start_clear_radius_px : float, optional
        Features this close to the start (the UGV itself) or to the goal (its painted circle) are
        ignored; default 1.5 x the robot radius, at least 10 px.

    Returns
    -------
    Raw
        Waypoints from start to goal, or no path when the accepted segments do not connect them.
    """
    if image is None or disparity is None:
        raise InputError("image: the image planner needs image= (H, W, 3) and disparity= (H, W)")
    img = np.asarray(image)
    disp = np.asarray(disparity)
    if img.ndim != 3 or img.shape[:2] != gmap.shape:
        raise InputError(f"image: expected shape ({gmap.shape[0]}, {gmap.shape[1]}, 3), got {img.shape}")
    if disp.shape != gmap.shape:
        raise InputError(f"disparity: expected shape {gmap.shape}, got {disp.shape}")
    if prefilter not in PREFILTERS:
        raise InputError(f"prefilter: expected one of {', '.join(PREFILTERS)}, got {prefilter!r}")
    if corner_method not in CORNER_METHODS:
        raise InputError(f"corner_method: expected one of {', '.join(CORNER_METHODS)}, got {corner_method!r}")
    if disparity_borders not in ("contours", "hough"):
        raise InputError(f"disparity_borders: expected 'contours' or 'hough', got {disparity_borders!r}")
    if disparity_mode not in ("slope", "colormap"):
        raise InputError(f"disparity_mode: expected 'slope' or 'colormap', got {disparity_mode!r}")
    if disparity_mode == "slope":
        if focal_px is None or baseline_m is None:
            raise InputError("focal_px: disparity_mode='slope' needs focal_px= and baseline_m=")
        positive("focal_px", focal_px)
        positive("baseline_m", baseline_m)
    positive("omega_px", omega_px)
    in_range("window_px", window_px, 1, None)
    for name, v in (("canny_low", canny_low), ("canny_high", canny_high), ("blur_sigma_px", blur_sigma_px),
                    ("merge_distance_px", merge_distance_px)):
        in_range(name, v, 0.0)
    r_px = gmap.robot_radius_m / gmap.resolution_m
    clearance = r_px if clearance_px is None else in_range("clearance_px", clearance_px, 0.0)
    start_clear = max(1.5 * r_px, 10.0) if start_clear_radius_px is None else in_range(
        "start_clear_radius_px", start_clear_radius_px, 0.0)
    params = {"prefilter": prefilter, "blur_sigma_px": blur_sigma_px, "canny_low": canny_low,
              "canny_high": canny_high, "disparity_mode": disparity_mode, "omega_px": omega_px,
              "window_px": int(window_px), "max_slope_deg": max_slope_deg, "corner_method": corner_method,
              "fast_threshold": int(fast_threshold), "max_corners": int(max_corners),
              "hough_threshold": int(hough_threshold), "hough_min_length_px": hough_min_length_px,
              "hough_max_gap_px": hough_max_gap_px, "disparity_hough_threshold": int(disparity_hough_threshold),
              "disparity_hough_min_length_px": disparity_hough_min_length_px, "disparity_borders": disparity_borders, "merge_distance_px": merge_distance_px,
              "clearance_px": clearance, "start_clear_radius_px": start_clear}

    grey = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2GRAY)
    dimg = disparity_image(disp, disparity_mode, float(omega_px), int(window_px), focal_px, baseline_m,
                           gmap.resolution_m, float(max_slope_deg))
    corners, lines = [], []
    for src, blur, votes, min_len, how in ((grey, blur_sigma_px, hough_threshold, hough_min_length_px, "hough"),
                                           (dimg, 0.0, disparity_hough_threshold, disparity_hough_min_length_px,
                                            disparity_borders)):
        edges = edge_map(src, prefilter, canny_low, canny_high, blur)
        corners.append(detect_corners(edges, corner_method, fast_threshold, int(max_corners), corner_quality,
                                      corner_min_distance_px))
        if how == "hough":
            lines.append(detect_borders(edges, votes, min_len, hough_max_gap_px))
        else:
            lines.append(detect_contour_borders(edges, CONTOUR_TOLERANCE_PX, min_len))
    L = merge_endpoints(np.vstack(lines), merge_distance_px)
    s = np.array(start, np.float64)
    g = np.array(goal, np.float64)
    for end in (s, g):
        # drop the UGV's own borders and those of the painted goal
        if len(L):
            mid = 0.5 * (L[:, 0:2] + L[:, 2:4])
            de = np.min(np.stack([np.hypot(*(L[:, 0:2] - end).T), np.hypot(*(L[:, 2:4] - end).T),
                                  np.hypot(*(mid - end).T)]), axis=0)
            L = L[de > start_clear]
    cand = np.vstack(corners + [L[:, 0:2], L[:, 2:4]])
    for end in (s, g):
        if len(cand):
            cand = cand[np.hypot(cand[:, 0] - end[0], cand[:, 1] - end[1]) > start_clear]
    cand = _push_away(cand, L, max(clearance, MIN_WAYPOINT_OFFSET_PX), gmap.shape)
    if len(cand):
        cand = np.unique(np.round(cand, 1), axis=0)
    nodes = np.vstack([s[None], g[None], cand])
    pairs = accepted_pairs(nodes, np.ascontiguousarray(L), float(clearance))
    params.update({"corners": int(sum(len(c) for c in corners)), "border_lines": int(len(L)),
                   "waypoint_candidates": int(len(cand)), "accepted_segments": int(len(pairs))})
    w = np.hypot(*(nodes[pairs[:, 0]] - nodes[pairs[:, 1]]).T) if len(pairs) else np.zeros(0)
    seq, _ = graph_shortest_path(len(nodes), pairs, w, 0, 1)
    if seq is None:
        return Raw(None, None, len(nodes), params,
                   detail="no chain of border-free segments joins start and goal in the image")
    return Raw(nodes[seq], None, len(nodes), params)


def image_features(image, disparity, *, focal_px=None, baseline_m=None, resolution_m=1.0, prefilter="canny",
                   blur_sigma_px=2.0, canny_low=40.0, canny_high=120.0, disparity_mode="slope",
                   omega_px=THESIS_OMEGA_PX, window_px=THESIS_WINDOW_PX, max_slope_deg=20.0):
    """Edge maps of the image and the disparity (for overlays and tests): two (H, W) uint8 arrays."""
    grey = cv2.cvtColor(np.asarray(image).astype(np.uint8), cv2.COLOR_RGB2GRAY)
    dimg = disparity_image(np.asarray(disparity), disparity_mode, omega_px, window_px, focal_px,
                           baseline_m, resolution_m, max_slope_deg)
    return (edge_map(grey, prefilter, canny_low, canny_high, blur_sigma_px),
            edge_map(dimg, prefilter, canny_low, canny_high, 0.0))
