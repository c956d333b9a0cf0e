"""Movement seen from above: moving objects and their ground velocity from two UAV frames.

Method (thesis future work, sections 6.1-6.2):

1. **Ego-motion.** The camera moved between the frames; for the ground plane that motion is a
   homography. It is estimated from the images themselves: Shi-Tomasi corners of frame 1 tracked
   into frame 2 by pyramidal Lucas-Kanade, then ``cv2.findHomography`` with RANSAC, so corners on
   movers (and on tall relief) are rejected as outliers. Frame 1 is warped by it onto frame 2.
2. **Residual flow.** Dense Farneback flow from the warped frame 1 to frame 2 is what the ground
   plane's motion does not explain: movers (and a little parallax of tall static relief).
3. **Objects.** Pixels whose residual flow exceeds ``min_flow_px`` *and* whose two registered
   frames differ are opened morphologically and grouped into connected components; components
   smaller than ``min_area_px`` are dropped.
4. **Ground velocity.** Farneback's flow is defined on its first image, so a component sits where
   the object was. Its own displacement ``f`` is the median of pyramidal-LK tracks of the corners
   inside it, the densest cluster of those that move (dense flow smears a small object that moves about its own size). The
   top of a tall object also shows the parallax ``q`` of its height (the camera moved), so it
   went from ``p + q`` to ``p + f``; both go through frame 2's homography of the plane of the
   object's top, ``ground_z_m + object_height_m`` (from the telemetry pose,
   :func:`heteronav.geometry.homography.image_from_ground`; a nadir camera sees the top of a
   person), and the displacement over ``dt_s`` is the velocity.
5. **Static relief.** With frame 1's pose, a component whose motion is what a static point at
   most ``max_static_height_m`` high would show (parallax along the camera's motion) is dropped.
6. **What LK misses.** A component's changed pixels (the registered frames differ by more than
   ``diff_threshold``) that its LK motions do not explain are matched by shift: the mean squared
   difference between the registered frame 1 and frame 2 moved by every integer shift within
   ``max_disp_px``, over those pixels only, so the unchanged ground around the object does not
   vote. A shift that brings it below :data:`_SHIFT_RHO` of the unshifted one is a motion (a
   small object with too few trackable corners, or a second object merged into the component);
   the pixels it explains are removed and the next one looked for (:data:`_SHIFT_MAX` at most).
7. Objects faster than ``max_speed_m_s`` are dropped; of detections closer than
   ``merge_radius_m``, the largest is kept.

Frames are RGB uint8 (docs/conventions.md); pixels ``(u, v)``; ground positions world ENU [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from heteronav.checks import in_range, positive, whole_number
from heteronav.errors import InputError
from heteronav.geometry.homography import apply_homography, image_from_ground
from heteronav.geometry.pose import Pose


#: A displacement found by matching must bring the mean squared difference over the changed
#: pixels below this fraction of the unshifted one (an object that moved explains its change).
_SHIFT_RHO = 0.6
#: At most this many motions found by matching per component.
_SHIFT_MAX = 2
#: ... and the pixels a matched motion explains as where the object was must number at least this
#: many times ``min_area_px / 2`` (a smaller explained piece is a match by chance, or a rim).
_LEFT_MIN = 1.5


@dataclass(frozen=True)
class MovingObject:
    """One moving object found in frame 2.

    Attributes
    ----------
    centroid_uv : (2,) ndarray
        Centroid in frame 2 [px].
    xy_m : (2,) ndarray
        Ground position (world ENU) under the centroid [m].
    velocity_m_s : (2,) ndarray
        Ground velocity (world ENU) [m/s].
    area_px : int
        Pixels in the component.
    width_px : float
        Equivalent diameter ``2 sqrt(area / pi)`` [px].
    """

    centroid_uv: np.ndarray
    xy_m: np.ndarray
    velocity_m_s: np.ndarray
    area_px: int
    width_px: float


def _grey(img, name: str) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] == 3 and a.dtype == np.uint8:
        return cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
    if a.ndim == 2 and a.dtype == np.uint8:
        return a
    raise InputError(f"{name}: expected an (H, W, 3) or (H, W) uint8 image, got {a.dtype} {a.shape}")


def ego_homography(grey1: np.ndarray, grey2: np.ndarray, max_corners: int = 800) -> np.ndarray:
    """(3, 3) homography frame 1 -> frame 2 pixels of the dominant (ground) plane, by LK + RANSAC.

    Raises
    ------
    InputError
        If fewer than 8 corners can be tracked (textureless or unrelated frames).
    """
    pts = cv2.goodFeaturesToTrack(grey1, max_corners, 0.01, 7)
    if pts is None or len(pts) < 8:
        raise InputError("frame1: too few corners to register the frames (textureless image?)")
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(grey1, grey2, pts, None, winSize=(21, 21), maxLevel=3)
    ok = st.reshape(-1) == 1
    if ok.sum() < 8:
        raise InputError("frame2: too few corners tracked from frame1 (frames do not overlap?)")
    H, _ = cv2.findHomography(pts[ok], nxt[ok], cv2.RANSAC, 1.5)
    if H is None:
        raise InputError("frame2: no ground-plane homography fits the tracked corners")
    return H


def _component_flows(warped: np.ndarray, g2: np.ndarray, sel: np.ndarray, min_flow_px: float,
                     quality: float = 0.01, fb_px: float = 1.0):
    """The motions inside a component: [(displacement (2,) px, where its corners were (2,) px,
    share of the moving corners)], densest first; [] if too few corners move.

    Corners of the registered frame 1 inside the component are tracked into frame 2 by pyramidal
    LK and back (a corner on the background the object uncovers, or on the smear around it, does
    not come back within a pixel and is dropped). The densest displacement (most tracks within
    1.5 px of it) is an object's own; tracks on the rim (part background, slower) scatter around
    it. Its cluster's median is the displacement and the median of its corners its place. The
    cluster is removed and the next one taken while it has 5 tracks and a quarter of them or more
    (the first needs 3): two movers whose smears merged into one component give two motions.
    """
    mask = cv2.dilate(sel.astype(np.uint8) * 255, np.ones((5, 5), np.uint8))
    pts = cv2.goodFeaturesToTrack(warped, 80, quality, 3, mask=mask)
    if pts is None or len(pts) < 3:
        return []
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(warped, g2, pts, None, winSize=(15, 15), maxLevel=3)
    ret, st_b, _ = cv2.calcOpticalFlowPyrLK(g2, warped, nxt, None, winSize=(15, 15), maxLevel=3)
    fb = np.hypot(*(ret - pts).reshape(-1, 2).T)
    ok = (st.reshape(-1) == 1) & (st_b.reshape(-1) == 1) & (fb <= fb_px)
    p0 = pts.reshape(-1, 2)[ok]
    d = (nxt - pts).reshape(-1, 2)[ok]
    mag = np.hypot(d[:, 0], d[:, 1])
    moving = mag > min_flow_px
    p0, d, mag = p0[moving], d[moving], mag[moving]
    total = len(d)
    out = []
    while len(d) >= 3:
        near = np.hypot(d[:, None, 0] - d[None, :, 0], d[:, None, 1] - d[None, :, 1]) <= 1.5
        k = int(np.argmax(near.sum(axis=1) + 1e-3 * mag / max(mag.max(), 1e-9)))
        members = near[k]
        if members.sum() < (3 if not out else max(5, 0.25 * total)):
            break
        out.append((np.median(d[members], axis=0), np.median(p0[members], axis=0), members.sum() / total))
        p0, d, mag = p0[~members], d[~members], mag[~members]
    return out


def _shift_ssd(wp: np.ndarray, gp: np.ndarray, pad: int, box, m: np.ndarray, search_px: int) -> np.ndarray:
    """Mean squared grey difference over the mask ``m`` (uint8, the box's shape) between the
    registered frame 1's patch ``box`` = (y0, y1, x0, x1) and frame 2 shifted by every integer
    (dx, dy) within +-``search_px``: a (2S + 1, 2S + 1) array, row dy + S, column dx + S.
    ``wp``, ``gp`` are the float32 frames padded by ``pad`` >= ``search_px`` (replicated edges)."""
    y0, y1, x0, x1 = box
    S = search_px
    tpl = wp[y0 + pad:y1 + pad, x0 + pad:x1 + pad]
    win = gp[y0 + pad - S:y1 + pad + S, x0 + pad - S:x1 + pad + S]
    return cv2.matchTemplate(win, tpl, cv2.TM_SQDIFF, mask=m) / max(float(m.sum()) / 255.0, 1.0)


def _explained(wp, gp, pad, box, f, tol):
    """(h, w) bool over ``box``: where the integer shift ``f`` (dx, dy) explains the change, as the
    place an object left (frame 1 there = frame 2 at +f) or the place it came to (frame 2 there =
    frame 1 at -f), within ``tol`` grey levels."""
    y0, y1, x0, x1 = box
    dx, dy = int(f[0]), int(f[1])
    a = wp[y0 + pad:y1 + pad, x0 + pad:x1 + pad]
    b = gp[y0 + pad:y1 + pad, x0 + pad:x1 + pad]
    b_f = gp[y0 + pad + dy:y1 + pad + dy, x0 + pad + dx:x1 + pad + dx]
    a_b = wp[y0 + pad - dy:y1 + pad - dy, x0 + pad - dx:x1 + pad - dx]
    return (np.abs(a - b_f) < tol) | (np.abs(b - a_b) < tol)


def _shift_flows(wp, gp, pad, sel, changed, min_flow_px, search_px, min_px, known, rho, tol):
    """Motions of a component found by matching its changed pixels (see detect_moving_objects):
    [(displacement (2,) px, where the object was (2,) px, share of the changed pixels)], for the
    changed pixels that the displacements in ``known`` do not explain, up to two more motions."""
    ys, xs = np.nonzero(sel)
    box = (int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1)
    y0, y1, x0, x1 = box
    ch = changed[y0:y1, x0:x1] & sel[y0:y1, x0:x1]
    total = int(ch.sum())
    S = search_px
    for f in known:
        ch &= ~_explained(wp, gp, pad, box, np.clip(np.round(f), -S, S), tol)
    out = []
    for _ in range(_SHIFT_MAX):
        if int(ch.sum()) < min_px:
            break
        m = ch.astype(np.uint8) * 255
        r = _shift_ssd(wp, gp, pad, box, m, S)
        yy, xx = np.mgrid[-S:S + 1, -S:S + 1]
        # Not the unshifted place, nor the search's rim (a minimum there is no minimum).
        rr = np.where((np.hypot(xx, yy) > min_flow_px) & (np.abs(xx) < S) & (np.abs(yy) < S), r, np.inf)
        iy, ix = np.unravel_index(int(np.argmin(rr)), rr.shape)
        if not rr[iy, ix] <= rho * r[S, S]:
            break

        def sub(a, i):
            if 0 < i < len(a) - 1 and np.isfinite(a[i - 1]) and np.isfinite(a[i + 1]):
                den = a[i - 1] - 2 * a[i] + a[i + 1]
                return i + (0.5 * (a[i - 1] - a[i + 1]) / den if den > 0 else 0.0)
            return float(i)

        f = np.array([sub(rr[iy], ix) - S, sub(rr[:, ix], iy) - S])
        fi = np.array([ix - S, iy - S])
        y0_, x0_ = box[0], box[2]
        a = wp[y0 + pad:y1 + pad, x0 + pad:x1 + pad]
        b_f = gp[y0 + pad + fi[1]:y1 + pad + fi[1], x0 + pad + fi[0]:x1 + pad + fi[0]]
        left = ch & (np.abs(a - b_f) < tol)  # the object's pixels where it was
        if left.sum() < _LEFT_MIN * min_px:
            break
        py, px = np.nonzero(left)
        out.append((f, np.array([x0_ + px.mean(), y0_ + py.mean()]), float(ch.sum()) / max(total, 1)))
        ch &= ~_explained(wp, gp, pad, box, fi, tol)
    return out


def _parallax_px(K, pose1: Pose, pose2: Pose, H, uv2, ground_z_m: float, height_m: float) -> np.ndarray:
    """Residual flow [px] (after the ground homography ``H``) of a static point ``height_m`` above
    the ground point seen at frame-2 pixel ``uv2``."""
    g = apply_homography(np.linalg.inv(image_from_ground(K, pose2, ground_z_m)), np.asarray(uv2, float)[None])[0]
    P = np.array([g[0], g[1], ground_z_m + height_m])

    def proj(pose: Pose):
        cam = pose.rotation.T @ (P - pose.translation)
        q = K @ cam
        return q[:2] / q[2]

    return proj(pose2) - apply_homography(H, proj(pose1)[None])[0]


def _object(K, world_from_camera1, world_from_camera2, H, ground_from_image, c, f, ground_z_m, object_height_m,
            max_static_height_m, min_speed_m_s, dt_s, area):
    """A MovingObject for displacement ``f`` of what was at frame-2 pixel ``c`` (of the registered
    frame 1), or None if it is static relief or too slow."""
    par_obj = np.zeros(2)
    if world_from_camera1 is not None:
        if max_static_height_m > 0:
            par = _parallax_px(np.asarray(K, float), world_from_camera1, world_from_camera2, H, c, ground_z_m,
                               max_static_height_m)
            pp = float(par @ par)
            s_along = float(np.clip(f @ par / pp, 0.0, 1.0)) if pp > 0 else 0.0
            if np.hypot(*(f - s_along * par)) <= 1.0 + 0.25 * np.sqrt(pp):
                return None
        # The top of the object shows the parallax of its height too: take it out.
        par_obj = _parallax_px(np.asarray(K, float), world_from_camera1, world_from_camera2, H, c, ground_z_m,
                               object_height_m) if object_height_m > 0 else np.zeros(2)
    # What was at c (registered frame 1) is at c + f in frame 2.
    g_before, g_now = apply_homography(ground_from_image, np.array([c + par_obj, c + f]))
    vel = (g_now - g_before) / dt_s
    if np.hypot(*vel) < min_speed_m_s:
        return None
    return MovingObject(np.asarray(c + f, float), g_now, vel, int(area), float(2 * np.sqrt(area / np.pi)))


def detect_moving_objects(frame1, frame2, K, world_from_camera2: Pose, dt_s: float, *, ground_z_m: float = 0.0,
                          object_height_m: float = 0.0, min_flow_px: float = 1.5, min_area_px: int = 30,
                          diff_threshold: float = 12.0, world_from_camera1: Pose | None = None,
                          max_static_height_m: float = 0.0, min_speed_m_s: float = 0.0,
                          max_disp_px: int = 24, max_speed_m_s: float = np.inf,
                          merge_radius_m: float = 0.0) -> list[MovingObject]:
    """Moving objects in ``frame2`` and their ground velocity (see the module docstring).

    Parameters
    ----------
    frame1, frame2 : (H, W, 3) uint8 array_like
        Consecutive RGB frames (undistorted) of a nadir camera.
    K : (3, 3) array_like
        Intrinsics.
    world_from_camera2 : Pose
        Frame 2's camera pose (telemetry), for the ground positions.
    dt_s : float
        Time between the frames [s], > 0.
    ground_z_m : float
        Height of the ground plane [m].
    object_height_m : float
        Height of the tracked top surface above the ground [m] (a person's height).
    min_flow_px : float
        Residual flow magnitude that counts as motion [px].
    min_area_px : int
        Smallest component kept [px].
    diff_threshold : float
        Grey-level difference between the registered frames that counts as change.
    world_from_camera1 : Pose, optional
        Frame 1's camera pose. With ``max_static_height_m`` > 0, a component whose residual flow
        is what a static point up to that height would show (parallax: along the vector from
        0 to the flow of a point ``max_static_height_m`` high at that place, within 1 px + 25 %)
        is dropped as tall static relief.
    max_static_height_m : float
        Tallest static relief to explain away [m].
    min_speed_m_s : float
        Objects slower than this are not reported (residual parallax of relief) [m/s].
    max_disp_px : int
        Largest displacement between the frames searched for by matching a component's changed
        pixels [px].
    max_speed_m_s : float
        Objects faster than this are not reported (a wrong match) [m/s].
    merge_radius_m : float
        Detections closer than this on the ground are one object seen in pieces (its sides, a
        rim of its old place); the largest is kept. 0: no merging.

    Returns
    -------
    list of MovingObject
    """
    g1, g2 = _grey(frame1, "frame1"), _grey(frame2, "frame2")
    if g1.shape != g2.shape:
        raise InputError(f"frame2: expected the shape of frame1 {g1.shape}, got {g2.shape}")
    positive("dt_s", dt_s)
    max_disp_px = whole_number("max_disp_px", max_disp_px, 1)
    in_range("merge_radius_m", merge_radius_m, 0.0)
    if not float(max_speed_m_s) > 0:  # inf (no limit) allowed
        raise InputError(f"max_speed_m_s: expected > 0 m/s, got {max_speed_m_s}")
    H = ego_homography(g1, g2)
    h, w = g2.shape
    warped = cv2.warpPerspective(g1, H, (w, h), flags=cv2.INTER_LINEAR)
    valid = cv2.warpPerspective(np.full_like(g1, 255), H, (w, h), flags=cv2.INTER_NEAREST) > 0
    valid = cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    flow = cv2.calcOpticalFlowFarneback(warped, g2, None, 0.5, 4, 21, 4, 7, 1.5, 0)
    mag = np.hypot(flow[..., 0], flow[..., 1])
    differs = cv2.absdiff(warped, g2) > diff_threshold
    diff = cv2.dilate(differs.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    mask = ((mag > min_flow_px) & diff & valid).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    ground_from_image = np.linalg.inv(image_from_ground(np.asarray(K, float), world_from_camera2,
                                                        ground_z_m + object_height_m))
    out: list[MovingObject] = []
    changed = differs & valid
    S = int(max_disp_px)
    pad = S + 1
    wp = cv2.copyMakeBorder(warped.astype(np.float32), pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    gp = cv2.copyMakeBorder(g2.astype(np.float32), pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    min_px = max(min_area_px // 2, 1)
    for k in range(1, n):
        area = int(stats[k, cv2.CC_STAT_AREA])
        if area < min_area_px:
            continue
        sel = labels == k
        # The object's own motion(s): LK on the component's corners (Farneback's dense flow smears
        # a small object moving its own size), see _component_flows; then what the changed pixels
        # that those motions do not explain say by matching (a small object with too few corners,
        # or a second object merged into the component), see _shift_flows.
        motions = _component_flows(warped, g2, sel, min_flow_px)
        motions = motions + _shift_flows(wp, gp, pad, sel, changed, min_flow_px, S, min_px,
                                         [m[0] for m in motions], _SHIFT_RHO, diff_threshold)
        for f, c, share in motions:
            obj = _object(K, world_from_camera1, world_from_camera2, H, ground_from_image, c, f, ground_z_m,
                          object_height_m, max_static_height_m, min_speed_m_s, dt_s, max(int(area * share), 1))
            if obj is not None and np.hypot(*obj.velocity_m_s) <= max_speed_m_s:
                out.append(obj)
    if merge_radius_m > 0 and len(out) > 1:
        # One object seen in pieces (its sides, a rim of its old place): of detections closer
        # than merge_radius_m, keep the largest.
        keep: list[MovingObject] = []
        for o in sorted(out, key=lambda o: -o.area_px):
            if all(np.hypot(*(o.xy_m - q.xy_m)) > merge_radius_m for q in keep):
                keep.append(o)
        out = keep
    return out
