"""Ground control targets in the simulator: placed, painted into the ground, found in the rendered shots.

A survey team lays out targets on flat ground, surveys their centres (GNSS RTK or a total station,
a few millimetres) and finds them in the images. Here (``heteronav survey SCENE --gcp N``):

1. :func:`place_targets`: N positions on flat ground away from every hazard, the UGV and the goal,
   each seen whole in at least two shots (by the true poses: the simulator lays the targets out),
   well spread (farthest-point order from the area's corners);
2. :func:`paint_targets`: each target is an ArUco marker (``DICT_4X4_50``, ids from
   :data:`FIRST_ID` up, never the UGV's) with a one-cell white quiet zone, painted into the
   ground's albedo, so it is in the images as the renderer draws them. Only the albedo changes:
   the elevation, the hazards and the labels stay the scene's (tested);
3. :func:`detect_targets`: OpenCV's ArUco detector (AprilTag corner refinement) on each rendered
   shot; a target's image position is the intersection of its square's diagonals, taken in
   undistorted coordinates (a projected square's centre is exactly there) and distorted back to
   the image as captured: what ``gcp_list.txt`` states (:mod:`heteronav.io.gcp`);
4. the surveyed positions are the true centres plus the stated survey error (``sigma_m``, drawn
   from ``rng``); the true centres go to ``truth/gcp.json``, for scoring only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.sim.scene import LABELS, Scene

#: The first ArUco id of the targets (the UGV's marker id is skipped).
FIRST_ID = 20
#: Most targets a survey may lay out.
MAX_TARGETS = 20


@dataclass(frozen=True)
class Targets:
    """Ground control targets laid out in a scene.

    Attributes
    ----------
    ids : (N,) int ndarray
        ArUco ids (``DICT_4X4_50``).
    xyz_m : (N, 3) ndarray
        True centres (ENU) [m]: on the ground's surface.
    side_m : float
        Side of the black square [m] (the quiet zone adds one cell of ``side_m / 6`` all round).
    """

    ids: np.ndarray
    xyz_m: np.ndarray
    side_m: float

    @property
    def names(self) -> list[str]:
        return [f"gcp_{int(i)}" for i in self.ids]


def _surface_at(scene: Scene, xy: np.ndarray) -> np.ndarray:
    rc = scene.grid.world_to_index(np.asarray(xy, float).reshape(-1, 2))
    rc = np.clip(rc, 0, np.array(scene.grid.shape) - 1)
    return scene.truth.terrain.elevation[rc[:, 0], rc[:, 1]].astype(float)


def place_targets(scene: Scene, camera: Camera, poses, n: int, *, side_m: float | None = None,
                  clearance_m: float = 0.05, max_relief_m: float = 0.015, min_views: int = 2) -> Targets:
    """Lay out ``n`` targets on flat ground away from hazards, each seen whole in ``min_views`` shots.

    Parameters
    ----------
    scene : Scene
    camera : Camera
        The survey's camera (lens distortion included).
    poses : list of Pose
        The shots' **true** ``world_from_camera`` (the targets are laid out on the ground, then flown).
    n : int
        Targets (1 .. :data:`MAX_TARGETS`).
    side_m : float, optional
        The black square's side [m]; default the UGV marker's (16 cm in the lab).
    clearance_m : float
        Least distance from the target's quiet zone to any true hazard, the UGV or the goal [m].
    max_relief_m : float
        Largest height range of the true ground under a target [m] (flat ground: the lab floor's gentle
        1 cm undulation ranges up to about 1.3 cm under a 21 cm target; a step or a hill's flank far more).
    min_views : int
        Shots that must see the whole target.

    Returns
    -------
    Targets

    Raises
    ------
    InputError
        ``gcp: ...`` when ``n`` is out of range or fewer than ``n`` places qualify.
    """
    if not (1 <= int(n) <= MAX_TARGETS):
        raise InputError(f"gcp: expected 1 to {MAX_TARGETS} targets, got {n}")
    side = float(side_m if side_m is not None else scene.config.ugv.marker_size_m)
    half = side * 8.0 / 6.0 / 2.0  # with the quiet zone
    g = scene.grid
    t = scene.truth
    bad = t.terrain.hazard.astype(bool) | np.isin(t.labels, [LABELS["ugv"], LABELS["goal"]])
    reach = int(np.ceil((half * np.sqrt(2.0) + clearance_m) / g.resolution_m))
    from scipy import ndimage

    near_bad = ndimage.binary_dilation(bad, structure=np.ones((3, 3), bool), iterations=max(reach, 1))
    # the ground's relief under a target: range of the elevation over its square
    win = max(int(np.ceil(2 * half / g.resolution_m)), 1)
    elev = t.terrain.elevation.astype(float)
    relief = ndimage.maximum_filter(elev, win) - ndimage.minimum_filter(elev, win)
    step = max(int(round(0.05 / g.resolution_m)), 1)  # candidates every 5 cm
    rr, cc = np.mgrid[0:g.rows:step, 0:g.cols:step]
    rr, cc = rr.ravel(), cc.ravel()
    ok = ~near_bad[rr, cc] & (relief[rr, cc] <= max_relief_m)
    xy_all = g.cell_to_world(np.c_[rr, cc])
    x0, x1, y0, y1 = g.extent_xy
    edge = half + clearance_m  # the whole target and its clearance inside the scene
    ok &= (xy_all[:, 0] - edge >= x0) & (xy_all[:, 0] + edge <= x1) & (xy_all[:, 1] - edge >= y0) \
        & (xy_all[:, 1] + edge <= y1)
    xy = xy_all[ok]
    if len(xy) == 0:
        raise InputError("gcp: no flat ground away from the hazards for a target")
    z = elev[rr[ok], cc[ok]]
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half], [0.0, 0.0]])
    views = np.zeros(len(xy), int)
    margin = 8.0  # px inside the image
    for p in poses:
        inside = np.ones(len(xy), bool)
        for d in corners:
            P = np.c_[xy + d, z]
            uv, depth = camera.project(p, P)
            inside &= (depth > 0) & (uv[:, 0] >= margin) & (uv[:, 0] <= camera.width - 1 - margin) \
                & (uv[:, 1] >= margin) & (uv[:, 1] <= camera.height - 1 - margin)
        views += inside
    good = views >= int(min_views)
    xy, z = xy[good], z[good]
    if len(xy) < int(n):
        raise InputError(f"gcp: only {len(xy)} places on flat ground seen in {min_views} shots, need {n}")
    # well spread: farthest-point order, starting nearest the area's south-west corner, at least
    # two target sizes apart
    chosen = [int(np.argmin(np.sum((xy - xy.min(0)) ** 2, axis=1)))]
    dmin = np.linalg.norm(xy - xy[chosen[0]], axis=1)
    while len(chosen) < int(n):
        k = int(np.argmax(dmin))
        if dmin[k] < 4 * half:
            raise InputError(f"gcp: room for only {len(chosen)} well-spread targets, asked for {n}")
        chosen.append(k)
        dmin = np.minimum(dmin, np.linalg.norm(xy - xy[k], axis=1))
    P = np.c_[xy[chosen], z[chosen]]
    P[:, 2] = _surface_at(scene, P[:, :2])
    ids, k = [], FIRST_ID
    while len(ids) < int(n):
        if k != int(scene.config.ugv.marker_id):
            ids.append(k)
        k += 1
    return Targets(np.array(ids, int), P, side)


def target_pattern(marker_id: int) -> np.ndarray:
    """(8, 8) uint8: the ArUco ``DICT_4X4_50`` marker ``marker_id`` (6 x 6 cells) with a white quiet zone."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    return np.pad(cv2.aruco.generateImageMarker(d, int(marker_id), 6), 1, constant_values=255)


def paint_targets(scene: Scene, targets: Targets) -> Scene:
    """The scene with the targets painted into its ground albedo (north-up, the marker's top edge to the
    north); everything else, the truth's elevation, hazards and labels included, unchanged. The
    orthophoto is redrawn from the new albedo."""
    from heteronav.sim.terrain import _orthophoto

    ag = scene.albedo_grid
    albedo, ground = scene.albedo.copy(), scene.ground_albedo.copy()
    cell = targets.side_m / 6.0
    for mid, (x, y, _) in zip(targets.ids, targets.xyz_m):
        pat = target_pattern(int(mid))
        half = 4 * cell
        r0, c0 = ag.world_to_index(np.array([[x - half, y + half]]))[0]
        r1, c1 = ag.world_to_index(np.array([[x + half, y - half]]))[0]
        r0, c0 = max(int(r0), 0), max(int(c0), 0)
        r1, c1 = min(int(r1), ag.rows - 1), min(int(c1), ag.cols - 1)
        if r1 < r0 or c1 < c0:
            continue
        rr, cc = np.mgrid[r0:r1 + 1, c0:c1 + 1]
        w = ag.cell_to_world(np.c_[rr.ravel(), cc.ravel()])
        # each albedo cell takes the pattern's mean over its area (4 x 4 samples): the renderer's bilinear
        # lookup then puts every edge where it is, not half a cell off where it falls on a cell centre
        sub = (np.arange(4) + 0.5) / 4 - 0.5
        acc = np.zeros(len(w))
        for dy in sub:
            for dx in sub:
                i = np.floor((y + half - (w[:, 1] + dy * ag.resolution_m)) / cell).astype(int)  # row 0: north edge
                j = np.floor(((w[:, 0] + dx * ag.resolution_m) - (x - half)) / cell).astype(int)
                inside = (i >= 0) & (i < 8) & (j >= 0) & (j < 8)
                val = np.zeros(len(w))
                val[inside] = pat[i[inside], j[inside]]
                acc += np.where(inside, val, np.nan)
        m = np.isfinite(acc)  # cells wholly inside the target (its white quiet zone blends into the ground)
        v = np.clip(np.round(acc[m] / 16.0), 0, 255).astype(np.uint8)
        for a in (albedo, ground):
            a[rr.ravel()[m], cc.ravel()[m]] = v[:, None]
    t = scene.truth
    u = t.ugv
    ortho = _orthophoto(albedo, scene.grid, scene.decal, u)
    return dataclasses.replace(scene, albedo=albedo, ground_albedo=ground,
                               truth=dataclasses.replace(t, orthophoto=ortho))


def detect_targets(image: np.ndarray, camera: Camera, ids) -> dict[int, np.ndarray]:
    """The targets found in one image as captured: ArUco id -> (2,) pixel ``(u, v)`` of the square's centre.

    Corners by OpenCV's ArUco detector with the AprilTag corner refinement; the centre is where the
    square's diagonals cross, computed on the undistorted corners (the projection of a square's centre)
    and distorted back with the camera's lens model. Markers with other ids, or found twice, are left out.
    """
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    found, got, _ = det.detectMarkers(grey)
    if got is None:
        return {}
    want = {int(i) for i in ids}
    got = got.ravel().astype(int)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    out: dict[int, np.ndarray] = {}
    for c, k in zip(found, got):
        if k not in want or int(np.sum(got == k)) != 1:
            continue
        xy = cv2.undistortPoints(c.reshape(-1, 1, 2).astype(np.float64), camera.K, camera.dist, None, None, None,
                                 crit).reshape(4, 2)
        a, b = np.cross(np.r_[xy[0], 1.0], np.r_[xy[2], 1.0]), np.cross(np.r_[xy[1], 1.0], np.r_[xy[3], 1.0])
        h = np.cross(a, b)
        if abs(h[2]) < 1e-12:
            continue
        xn = h[:2] / h[2]
        pt = cv2.projectPoints(np.array([[xn[0], xn[1], 1.0]]), np.zeros(3), np.zeros(3), camera.K, camera.dist)[0]
        out[k] = pt.reshape(2)
    return out


__all__ = ["FIRST_ID", "MAX_TARGETS", "Targets", "detect_targets", "paint_targets", "place_targets", "target_pattern"]
