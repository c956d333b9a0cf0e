"""The mission's steps, each a function of the inputs and the earlier steps' products.

No step reads the simulator's truth. The drive and the landing act through a *world* (the robots,
real or simulated: see :mod:`heteronav.mission.world`), which they only command and observe.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from heteronav.errors import HeteronavError, InputError
from heteronav.mission.inputs import MissionInputs
from heteronav.mission.stages import StepSkipped

#: The UGV turns in place toward the path before tracking it, until its heading error is below this.
PRE_ROTATION_TOL_RAD = np.deg2rad(3.0)
#: Turn rate of the pre-rotation [rad/s].
PRE_ROTATION_RATE_RAD_S = 1.0
#: Virtual top-view camera for the image planner's disparity input: ground disparity [px].
TOP_VIEW_GROUND_DISPARITY_PX = 40.0
#: 1-sigma error of the survey's marker detection, as a start pose for the UGV's estimator [m, rad].
START_SIGMA_M = 0.03
START_SIGMA_RAD = np.deg2rad(5.0)
#: A start given as a point has an unknown heading.
UNKNOWN_HEADING_SIGMA_RAD = np.pi
#: The drive stops when its estimated pose leaves the time reference by more than this [m], or
#: this long after the trajectory's end [s].
DRIVE_DIVERGENCE_M = 1.0
DRIVE_EXTRA_TIME_S = 2.0


@dataclass(frozen=True)
class PlanRow:
    """One planner's result on the estimated map. The truth fields (``valid``,
    ``hazard_cells_crossed``, ``min_clearance_m``) are filled by scoring, when truth exists."""

    planner: str
    found: bool
    time_s: float
    length_m: float | None = None
    reason: str = ""
    xy_m: np.ndarray | None = None
    input: str = "terrain (estimated)"

    def to_dict(self) -> dict:
        return {"planner": self.planner, "found": self.found, "time_s": self.time_s, "length_m": self.length_m,
                "reason": self.reason, "input": self.input}


@dataclass(frozen=True)
class Detections:
    """Start and goal in world metres, and where each came from (``marker``, ``circle``, ``option``)."""

    start_xy_m: np.ndarray
    start_yaw_rad: float
    start_yaw_known: bool
    start_source: str
    start_frame: str
    start_footprint_xy_m: np.ndarray | None
    goal_xy_m: np.ndarray
    goal_radius_m: float
    goal_source: str
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class DriveRecord:
    """The drive as the team observed it: estimated poses, commands, and how it ended.

    Attributes
    ----------
    t_s : (N,) ndarray
    estimated_pose : (N, 3) ndarray
        The estimator's pose (x, y, theta) at each control period [m, m, rad].
    command : (N, 2) ndarray
        Commanded (v [m/s], omega [rad/s]).
    pre_rotation_steps : int
        Control periods spent turning in place before the tracking started.
    status : str
        ``ok``, ``diverged`` (the estimate left the reference) or ``incomplete``.
    fixes_accepted, fixes_refused : int
    trajectory : Trajectory
    """

    t_s: np.ndarray
    estimated_pose: np.ndarray
    command: np.ndarray
    pre_rotation_steps: int
    status: str
    fixes_accepted: int
    fixes_refused: int
    trajectory: object


# --- grids --------------------------------------------------------------------------------------

def survey_extent(inputs: MissionInputs) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) [m]: the bounding box of every shot's ground footprint (plane z = 0)."""
    from heteronav.io.survey_folder import ground_footprint

    pts = []
    for cam, rec in zip(inputs.survey.cameras, inputs.survey.telemetry):
        fp = ground_footprint(cam, rec)
        if fp is not None:
            pts.append(fp)
    if not pts:
        raise InputError("survey: no shot's footprint reaches the ground")
    p = np.concatenate(pts)
    return float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max())


def survey_gsd_m(inputs: MissionInputs) -> float:
    """The survey's median ground sampling distance [m/px]: height over focal length."""
    z = np.array([r.z_m for r in inputs.survey.telemetry])
    f = np.array([c.fx for c in inputs.survey.cameras])
    return float(np.median(np.maximum(z, 1e-6) / f))


def grid_of_gsd(inputs: MissionInputs, n_gsd: float, max_side_px: int | None = None):
    """A north-up grid over the survey's footprints with cells of ``n_gsd`` ground sampling distances;
    with ``max_side_px`` the cells are coarsened so that the longer side has at most that many."""
    from heteronav.geometry.grid import GridSpec

    x0, x1, y0, y1 = survey_extent(inputs)
    res = n_gsd * survey_gsd_m(inputs)
    if max_side_px:
        res = max(res, max(x1 - x0, y1 - y0) / int(max_side_px))
    cols, rows = max(int(math.ceil((x1 - x0) / res)), 1), max(int(math.ceil((y1 - y0) / res)), 1)
    if rows * cols > 64_000_000:  # the terrain grid (the mosaic keeps max_side_px); a config's option names it
        raise InputError(f"survey: a {cols} x {rows} map is too large; raise terrain.cell_gsd")
    return GridSpec((rows, cols), res, (x0 + res / 2, y1 - res / 2))


def terrain_grid(inputs: MissionInputs):
    return grid_of_gsd(inputs, inputs.config.terrain.cell_gsd)


# --- stitch -------------------------------------------------------------------------------------

def survey_frames(inputs: MissionInputs) -> list:
    """The shots as stitching frames: ideal cameras, telemetry poses, and lazy images
    (:class:`~heteronav.mapping.frames.ImageSource`: decoded, resized to the camera and undistorted
    where the stitcher needs them, never all held)."""
    from heteronav.geometry.camera import Camera
    from heteronav.mapping.frames import Frame, ImageSource

    frames = []
    for i, rec in enumerate(inputs.survey.telemetry):
        cam = inputs.survey.cameras[i]
        src = ImageSource(str(inputs.survey.image_paths[i]), cam.width, cam.height,
                          tuple(map(tuple, np.asarray(cam.K, float))), tuple(float(v) for v in np.ravel(cam.dist)))
        ideal = Camera(cam.width, cam.height, cam.K, np.zeros(5))
        frames.append(Frame(None, ideal, rec.world_from_camera(), rec.image, source=src))
    return frames


def mission_executor(inputs: MissionInputs):
    """The executor of the stitch and terrain steps: ``workers`` processes (0: every core)."""
    from heteronav.parallel import make_executor

    return make_executor(inputs.config.workers or None)


def stitch_step(inputs: MissionInputs, progress=None):
    """The survey's shots stitched into a north-up mosaic over their footprints.

    Its cells are ``stitch.mosaic_cell_gsd`` ground sampling distances, coarsened where needed so
    that its longer side stays within :data:`~heteronav.mapping.stitch.MAX_MOSAIC_SIDE_PX`, as
    ``heteronav stitch`` does with its automatic resolution (a 4x field's mosaic at 1.5 GSD would be
    8783 x 8797 px); the mosaic's ``grid`` (``mosaic.json``) gives the resolution used."""
    from heteronav.mapping.stitch import MAX_MOSAIC_SIDE_PX, stitch

    cfg = inputs.config
    grid = grid_of_gsd(inputs, cfg.stitch.mosaic_cell_gsd, MAX_MOSAIC_SIDE_PX)
    with mission_executor(inputs) as ex:
        mosaic = stitch(survey_frames(inputs), cfg.stitch.method, sigma=inputs.telemetry_sigma, grid=grid,
                        rng=cfg.seed, progress=progress, executor=ex)
    if not any(p.placed for p in mosaic.frames):
        raise InputError(f"stitch: no frame could be placed by the {cfg.stitch.method!r} method")
    return mosaic


# --- terrain ------------------------------------------------------------------------------------

def terrain_step(inputs: MissionInputs):
    """Disparity of every rig pair (the stereo module's ``survey`` preset) fused into a terrain map
    through the telemetry poses; returns (TerrainMap, one pair's disparity).

    Raises
    ------
    StepSkipped
        When the survey has no depth source (no rig pairs).
    """
    from heteronav.mapping.motion_stereo import match_post
    from heteronav.mapping.parallel_tasks import min_disparity
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs

    sf = inputs.survey
    source = inputs.config.terrain.source
    if source == "none":
        raise StepSkipped("terrain: terrain.source is none; planning uses the mosaic's coverage as its map")
    if terrain_source_name(inputs) == "motion stereo":
        return motion_terrain_step(inputs)
    if not sf.pairs:
        raise StepSkipped("terrain: the survey has no stereo pairs (no depth source); planning uses the "
                          "mosaic's coverage as its map")
    by_name = {r.image: r for r in sf.telemetry}
    cam_of = {r.image: sf.cameras[i] for i, r in enumerate(sf.telemetry)}
    jobs = []
    for pair in sf.pairs:
        rec = by_name[pair.left_shot]
        d_max = int(np.ceil(pair.focal_px * pair.baseline_m
                            / ((1 - inputs.config.terrain.max_relief_fraction) * rec.z_m))) + 2
        jobs.append({"name": pair.name, "left": str(pair.left_image), "right": str(pair.right_image),
                     "max_disp": d_max, "focal_px": pair.focal_px, "baseline_m": pair.baseline_m,
                     "min_disp": min_disparity(pair.focal_px, pair.baseline_m, rec.z_m,
                                               inputs.config.terrain.max_relief_fraction),
                     "K": cam_of[pair.left_shot].K, "pose": rec.world_from_camera()})
    # one task per pair (disparity, points to disk) and per tile (fusion): the map of build_terrain_map
    # in flat memory; MATCH_POST: no hole filling, a filled hole is a guess; its median and sub-pixel
    # refinement only on the pixels the points keep (match_post: the same values there), as the terrain
    # stage does; the pairs are tied in height, tilt and horizontal position with the team's stated
    # telemetry error as priors (issue 12, field)
    from heteronav.mapping.terrain_build import TerrainBuildConfig, tie_config

    cam = cam_of[sf.pairs[0].left_shot]
    post = match_post((cam.height, cam.width), TerrainBuildConfig().max_points_per_pair)

    height = float(np.median([j["pose"].translation[2] for j in jobs]))
    with mission_executor(inputs) as ex:
        terrain, preview = terrain_from_rig_pairs(jobs, terrain_grid(inputs), inputs.config.hazard.rules(),
                                                  tie_config(inputs.telemetry_sigma, height),
                                                  executor=ex, post=post, keep_disparity=len(jobs) // 2)
    return terrain, preview


def motion_terrain_step(inputs: MissionInputs):
    """Motion stereo on the survey's single shots (one moving camera) fused into a terrain map;
    returns (TerrainMap, None). The per-pair report is logged on the map's source line.

    Raises
    ------
    StepSkipped
        When the shots do not share one camera, or no pair gives depth (the reasons in the message).
    """
    from heteronav.io.gcp import survey_ground_control
    from heteronav.io.survey_folder import stated_level_ground
    from heteronav.mapping.motion_stereo import MotionStereoConfig, terrain_from_shots

    sf = inputs.survey
    gcp = survey_ground_control(sf)  # the folder's gcp_list.txt, if any: a bad one is an error, not a skip
    cam = sf.cameras[0]
    if any(not np.array_equal(c.K, cam.K) or not np.array_equal(c.dist, cam.dist) for c in sf.cameras):
        raise StepSkipped("terrain: motion stereo needs one camera for all shots")
    poses = [r.world_from_camera() for r in sf.telemetry]
    u = inputs.config.ugv  # the marker's known side scales the adjusted block where shots see it
    marker = {"marker_size_m": u.marker_size_m, "marker_id": u.marker_id, "marker_dictionary": u.marker_dictionary}
    try:
        terrain, _report = terrain_from_shots(sf.image, cam, poses, terrain_grid(inputs),
                                              inputs.config.hazard.rules(), sigma=inputs.telemetry_sigma,
                                              names=[r.image for r in sf.telemetry], rng=inputs.config.seed,
                                              marker=marker, gcp=gcp,
                                              config=MotionStereoConfig(level_ground=stated_level_ground(sf.team)))
    except InputError as exc:
        raise StepSkipped(f"terrain: motion stereo gave no depth ({exc})") from None
    return terrain, None


def terrain_source_name(inputs: MissionInputs) -> str:
    """What :func:`terrain_step` uses on these inputs: ``rig stereo`` or ``motion stereo``.

    ``auto`` takes motion stereo only for a heteronav-layout folder without rig pairs: its
    ``camera.json`` is a calibration with the lens model, which rectification needs; geotagged
    JPEGs (intrinsics from EXIF, no distortion) need ``terrain.source = "motion"`` to try it."""
    source = inputs.config.terrain.source
    sf = inputs.survey
    if source == "motion" or (source == "auto" and not sf.pairs and sf.kind == "folder" and len(sf.telemetry) >= 2):
        return "motion stereo"
    return "rig stereo"


def coverage_map(inputs: MissionInputs, mosaic):
    """The planning map without depth: the mosaic's covered cells are free ground, the rest unknown.

    Nothing is known about relief, so obstacles that only depth reveals are not in it: the report
    says so."""
    import cv2

    from heteronav.mapping.terrain import TerrainMap

    g = terrain_grid(inputs)
    cov = cv2.resize(mosaic.coverage.astype(np.uint8), (g.cols, g.rows), interpolation=cv2.INTER_NEAREST) > 0
    z = np.where(cov, 0.0, np.nan).astype(np.float32)
    zeros = np.zeros(g.shape, np.float32)
    return TerrainMap(grid=g, elevation=z, slope_rad=zeros, step_m=zeros, roughness_m=zeros,
                      hazard=np.zeros(g.shape, bool), unknown=~cov, cost=np.where(cov, 1.0, np.inf).astype(np.float32),
                      rules=inputs.config.hazard.rules())


# --- detect -------------------------------------------------------------------------------------

def locate_ugv(inputs: MissionInputs):
    """The UGV from its marker in the single shots: (StartEstimate, frame name).

    The marker sits on the UGV's roof, above the ground plane the mosaic is registered to, so it is
    found in the single frames, its pose recovered by ``solvePnP`` and mapped to the world through
    that frame's telemetry; the frame that sees it nearest its centre is used.
    """
    from heteronav.perception.markers import DetectionError, detect_marker, ugv_from_marker_pose

    u = inputs.config.ugv
    sf = inputs.survey
    best = None
    ambiguous = []
    for i, rec in enumerate(sf.telemetry):
        cam = sf.cameras[i]
        centre = np.array([(cam.width - 1) / 2, (cam.height - 1) / 2])
        try:
            det = detect_marker(sf.image(i), u.marker_id, dictionary=u.marker_dictionary, camera=cam,
                                marker_size_m=u.marker_size_m)
        except DetectionError as exc:
            if "ambiguous" in str(exc):
                ambiguous.append(rec.image)
            continue
        off = float(np.hypot(*(det.centre_uv - centre)))
        if best is None or off < best[0]:
            best = (off, det, rec)
    if best is None:
        why = f"ambiguous in {', '.join(ambiguous)}" if ambiguous else "not seen"
        raise DetectionError(f"detect: the UGV's marker id {u.marker_id} is {why} in all {len(sf)} frames")
    _, det, rec = best
    world_from_marker = rec.world_from_camera() @ det.camera_from_marker
    return ugv_from_marker_pose(world_from_marker, u.length_m, u.width_m), rec.image


def goal_radius_range_px(goal_radius_m: float, m_per_px: float) -> tuple[float, float]:
    """Search radii for the goal circle: the thesis's 10-40 px, widened to the configured goal."""
    r = goal_radius_m / m_per_px
    return (max(min(10.0, 0.5 * r), 3.0), max(40.0, 1.3 * r))


#: The goal circle is searched on the mosaic downscaled so that the goal's radius is about this many
#: pixels (the Hough transform's cost grows with the pixels times the radii), then refined at full
#: resolution in a window around the circle found.
GOAL_SEARCH_RADIUS_PX = 16.0


def goal_search_factor(r_px: float) -> int:
    """The integer downscaling of the coarse goal search for a goal of ``r_px`` pixels' radius: the
    one that brings the radius nearest :data:`GOAL_SEARCH_RADIUS_PX` (at least 1). (Flooring instead
    left a 31 px goal, a 4x field's mosaic, searched at full size: a Hough transform over 36 M px.)"""
    return max(1, int(round(float(r_px) / GOAL_SEARCH_RADIUS_PX)))


def find_goal_circle(image: np.ndarray, goal_radius_m: float, m_per_px: float):
    """The goal circle on a map image: a coarse search, then the full-resolution fit near it.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        The mosaic (north-up map image).
    goal_radius_m : float
        The stated goal radius [m].
    m_per_px : float
        The image's ground sampling [m/px].

    Returns
    -------
    CircleDetection
        Centre (u, v) [px] and radius [px] in ``image``. The image is downscaled by an integer
        factor ``f`` so the goal is about :data:`GOAL_SEARCH_RADIUS_PX` across its radius (``f = 1``:
        searched as it is); the circle found there is fitted again by the same detector in a
        full-resolution window of 3 radii around it (if that fit fails, the coarse circle, scaled).

    Raises
    ------
    DetectionError
        When the coarse search finds no circle or several (:func:`~heteronav.perception.markers.detect_goal`).
    """
    import cv2

    from heteronav.perception.markers import CircleDetection, DetectionError, detect_goal

    r_px = goal_radius_m / m_per_px
    f = goal_search_factor(r_px)
    h, w = image.shape[:2]
    if f == 1 or min(h, w) < 4 * f:
        return detect_goal(image, goal_radius_range_px(goal_radius_m, m_per_px))
    # integer blocks of f x f pixels: small pixel (u, v) covers full pixels [f u, f u + f)
    small = cv2.resize(image[: h // f * f, : w // f * f], (w // f, h // f), interpolation=cv2.INTER_AREA)
    coarse = detect_goal(small, goal_radius_range_px(goal_radius_m, m_per_px * f))
    centre = (coarse.centre_uv + 0.5) * f - 0.5
    r = coarse.radius_px * f
    half = int(np.ceil(3 * max(r, r_px)))
    u0, v0 = max(int(centre[0]) - half, 0), max(int(centre[1]) - half, 0)
    crop = image[v0: int(centre[1]) + half + 1, u0: int(centre[0]) + half + 1]
    try:
        fine = detect_goal(crop, goal_radius_range_px(goal_radius_m, m_per_px))
    except DetectionError:
        return CircleDetection(centre, float(r))
    return CircleDetection(fine.centre_uv + np.array([u0, v0], float), fine.radius_px)


def detect_step(inputs: MissionInputs, mosaic) -> Detections:
    """Start from the UGV's marker, goal from the goal circle on the mosaic; each falls back to the
    user's option when it is not seen, and is an error when neither exists."""
    from heteronav.perception.markers import DetectionError, goal_on_map

    notes = []
    try:
        start, frame = locate_ugv(inputs)
        s_xy, s_yaw, s_known, s_src, s_fp = start.xy_m, float(start.yaw_rad), True, "marker", start.footprint_xy
    except DetectionError as exc:
        if inputs.start_xy_m is None:
            raise DetectionError(f"{exc}; give the start with --start-m or --start-latlon") from None
        notes.append(f"start from the option ({exc})")
        s_xy, s_yaw, s_known, s_src, s_fp, frame = inputs.start_xy_m, 0.0, False, "option", None, ""
    try:
        circle = find_goal_circle(mosaic.image, inputs.config.goal.radius_m, mosaic.grid.resolution_m)
        g_xy, g_r = goal_on_map(circle, mosaic.grid)
        g_src = "circle"
    except DetectionError as exc:
        if inputs.goal_xy_m is None:
            raise DetectionError(f"detect: on the mosaic, {exc}; give the goal with --goal-m or --goal-latlon") from None
        notes.append(f"goal from the option (on the mosaic, {exc})")
        g_xy, g_r, g_src = inputs.goal_xy_m, inputs.config.goal.radius_m, "option"
    return Detections(np.asarray(s_xy, float), s_yaw, s_known, s_src, frame, s_fp, np.asarray(g_xy, float), float(g_r),
                      g_src, tuple(notes))


# --- plan ---------------------------------------------------------------------------------------

def disc_mask(grid, cx: float, cy: float, radius_m: float) -> np.ndarray:
    """(H, W) bool: the cells whose centre is within ``radius_m`` of (``cx``, ``cy``) [m].

    The same cells as ``hypot(X - cx, Y - cy) <= radius_m`` on :meth:`GridSpec.xy_mesh`'s
    coordinates, computed in the disc's bounding window only (a field-size grid's two float64
    meshes and their distances would be hundreds of MB for a disc of a few cells)."""
    res, (x0, y0) = grid.resolution_m, grid.origin_xy
    out = np.zeros(grid.shape, bool)
    if not (np.isfinite(cx) and np.isfinite(cy) and np.isfinite(radius_m)) or radius_m < 0:
        return out
    c0 = max(int(np.floor((cx - radius_m - x0) / res)) - 1, 0)
    c1 = min(int(np.ceil((cx + radius_m - x0) / res)) + 2, grid.cols)
    r0 = max(int(np.floor((y0 - cy - radius_m) / res)) - 1, 0)
    r1 = min(int(np.ceil((y0 - cy + radius_m) / res)) + 2, grid.rows)
    if c0 < c1 and r0 < r1:
        x = x0 + np.arange(c0, c1) * res
        y = y0 - np.arange(r0, r1) * res
        out[r0:r1, c0:c1] = np.hypot(x[None, :] - cx, y[:, None] - cy) <= radius_m
    return out


def clear_footprint(terrain, centre_xy: np.ndarray, radius_m: float):
    """A copy of ``terrain`` where the disc of ``radius_m`` around the UGV is free ground.

    The estimated map sees the UGV itself as a box-shaped obstacle, and its step hazard spreads a
    few centimetres past the footprint. The robot is where it stands, so everything within its
    circumscribed disc (plus a margin) is its own body and must not block its start.
    """
    m = disc_mask(terrain.grid, float(centre_xy[0]), float(centre_xy[1]), radius_m)
    hazard, unknown, cost = terrain.hazard.copy(), terrain.unknown.copy(), terrain.cost.copy()
    hazard[m] = False
    unknown[m] = False
    cost[m] = 1.0
    return dataclasses.replace(terrain, hazard=hazard, unknown=unknown, cost=cost)


def clear_own_body(terrain, start_xy: np.ndarray, body_radius_m: float, search_m: float):
    """A copy of ``terrain`` without the hazard/unknown blob that is the UGV itself.

    The detected start is placed through one shot's telemetry (its marker seen in that shot), the
    map through all pairs tied together: at the field (0.5 m GNSS) the two disagree by most of a
    metre, and the disc :func:`clear_footprint` frees around the detected start missed the UGV's
    body in the map, which then walled the start in. Every 8-connected patch of hazard or unknown
    cells that reaches within ``search_m`` of the detected start and fits within ``body_radius_m``
    of its own centre (the UGV's circumscribed radius, its step edges and two cells: nothing larger
    than the robot) is the robot's own body and is freed; a larger patch (an obstacle, or the robot
    touching one) is kept.
    """
    from scipy import ndimage

    g = terrain.grid
    lab, n = ndimage.label(terrain.hazard | terrain.unknown, np.ones((3, 3), bool))
    if n == 0:
        return terrain
    near = disc_mask(g, float(start_xy[0]), float(start_xy[1]), search_m)
    ids = np.unique(lab[near & (lab > 0)])
    free = np.zeros(g.shape, bool)
    res, (x0, y0) = g.resolution_m, g.origin_xy
    boxes = ndimage.find_objects(lab)
    for k in ids:
        box = boxes[k - 1]
        m = lab[box] == k
        rr, cc = np.nonzero(m)  # the patch's cells in row-major order, as a boolean index takes them
        x, y = x0 + (cc + box[1].start) * res, y0 - (rr + box[0].start) * res
        cx, cy = x.mean(), y.mean()
        if np.hypot(x - cx, y - cy).max() <= body_radius_m:
            free[box] |= m
    if not free.any():
        return terrain
    hazard, unknown, cost = terrain.hazard.copy(), terrain.unknown.copy(), terrain.cost.copy()
    hazard[free] = False
    unknown[free] = False
    cost[free] = 1.0
    return dataclasses.replace(terrain, hazard=hazard, unknown=unknown, cost=cost)


def start_uncertainty_m(inputs: MissionInputs) -> float:
    """About 2 sigma of the detected start's horizontal error [m]: one shot's stated GNSS error and
    the ground shift of its attitude error (``hypot(gps, H tan att)`` per axis)."""
    s = inputs.telemetry_sigma
    h = float(np.median([r.z_m for r in inputs.survey.telemetry])) if len(inputs.survey.telemetry) else 0.0
    return 2.0 * np.sqrt(2.0) * float(np.hypot(s.gps_sigma_m, max(h, 0.0) * np.tan(np.deg2rad(s.attitude_sigma_deg))))


def known_goal(terrain, goal_xy: np.ndarray, radius_m: float):
    """A copy of ``terrain`` where unknown cells inside the detected goal circle are known ground.

    The goal is an evenly painted disc: stereo finds no texture on it and leaves it unknown, but the
    detector has just seen it painted flat on the ground. Hazards there are kept.
    """
    m = disc_mask(terrain.grid, float(goal_xy[0]), float(goal_xy[1]), radius_m) & terrain.unknown
    unknown, cost = terrain.unknown.copy(), terrain.cost.copy()
    unknown[m] = False
    cost[m & ~terrain.hazard] = 1.0
    return dataclasses.replace(terrain, unknown=unknown, cost=cost)


def planning_margin_m(inputs: MissionInputs, terrain) -> float:
    """Safety margin added to the UGV's radius on the estimated map [m]."""
    return inputs.config.planning.margin_cells * terrain.grid.resolution_m


def planning_map(inputs: MissionInputs, terrain, det: Detections):
    """The estimated terrain, with the UGV's footprint freed, inflated by the UGV's radius + margin."""
    from heteronav.planning import GridMap

    r = inputs.config.ugv.radius_m
    t = clear_footprint(terrain, det.start_xy_m, r + inputs.config.planning.footprint_margin_m)
    # the UGV's own blob in the map, wherever the detected start's telemetry error put it (issue 12, field)
    t = clear_own_body(t, det.start_xy_m, r + terrain.rules.step_window_m + 2 * terrain.grid.resolution_m,
                       r + inputs.config.planning.footprint_margin_m + start_uncertainty_m(inputs))
    t = known_goal(t, det.goal_xy_m, det.goal_radius_m)
    return GridMap.from_terrain(t).inflate(r + planning_margin_m(inputs, terrain))


def top_view_disparity(terrain) -> tuple[np.ndarray, float, float]:
    """A top-view disparity for the image planner, from the estimated elevation.

    It is the disparity a virtual nadir stereo rig over the map would measure, ``d = f B / (A - z)``
    with ``f = A / resolution`` and ``B`` such that the ground (z = 0) has
    :data:`TOP_VIEW_GROUND_DISPARITY_PX`: the same information as the elevation, in the thesis's form.
    """
    g = terrain.grid
    altitude = g.cols * g.resolution_m / (2 * np.tan(np.deg2rad(30.0)))
    f = altitude / g.resolution_m
    b = TOP_VIEW_GROUND_DISPARITY_PX * g.resolution_m
    out = np.empty(g.shape, np.float32)
    band = max(1, (1 << 20) // max(g.cols, 1))  # float64 arithmetic, a band of rows at a time (issue 15)
    for r0 in range(0, g.rows, band):
        e = terrain.elevation[r0:r0 + band]
        z = np.where(np.isfinite(e), e, 0.0)
        out[r0:r0 + band] = f * b / (altitude - z)
    return out, f, b


def run_planner(inputs: MissionInputs, terrain, plan_map, mosaic, det: Detections, name: str,
                map_input: str) -> PlanRow:
    """Plan with one planner from the start to the goal; a :class:`PlanRow`."""
    import cv2

    from heteronav.planning import GridMap, WorldXY, plan

    start = WorldXY(*map(float, det.start_xy_m))
    goal = WorldXY(*map(float, det.goal_xy_m))
    seed = inputs.config.planning.sampling_seed
    opts: dict = {"rng": seed} if name in ("prm", "rrtstar") else {}
    gmap = plan_map
    what = map_input
    if name == "image":
        disp, f, b = top_view_disparity(terrain)
        g = terrain.grid
        free = np.zeros(g.shape, bool)
        gmap = GridMap(g, ~free, free).inflate(inputs.config.ugv.radius_m + planning_margin_m(inputs, terrain))
        top = cv2.resize(mosaic.image, (g.cols, g.rows), interpolation=cv2.INTER_AREA)
        opts = {"image": top, "disparity": disp, "focal_px": f, "baseline_m": b}
        what = "mosaic + disparity"
    t0 = time.perf_counter()
    try:
        res = plan(gmap, start, goal, planner=name, **opts)
    except HeteronavError as exc:
        return PlanRow(name, False, time.perf_counter() - t0, reason=str(exc), input=what)
    if not res:
        return PlanRow(name, False, res.time_s, reason=f"{res.reason.value}: {res.detail}", input=what)
    return PlanRow(name, True, res.time_s, res.length_m, "", res.xy_m, what)


def plan_step(inputs: MissionInputs, terrain, mosaic, det: Detections, map_input: str):
    """Every compared planner on the map; returns (plan_map, rows, chosen row)."""
    cfg = inputs.config.planning
    plan_map = planning_map(inputs, terrain, det)
    rows = [run_planner(inputs, terrain, plan_map, mosaic, det, name, map_input)
            for name in dict.fromkeys((*cfg.compare, cfg.planner))]
    chosen = next(r for r in rows if r.planner == cfg.planner)
    if not chosen.found:
        raise InputError(f"plan: the chosen planner {cfg.planner!r} found no path ({chosen.reason})")
    return plan_map, rows, chosen


# --- drive --------------------------------------------------------------------------------------

def ugv_speed_m_s(inputs: MissionInputs, extent) -> float:
    """The configured speed, else 0.3 m/s at lab scale (a mapped area under 5 m wide), else 1 m/s."""
    s = inputs.config.drive.speed_m_s
    if s is not None:
        return float(s)
    return 0.3 if extent[1] - extent[0] < 5.0 else 1.0


def pose_estimator(inputs: MissionInputs, det: Detections):
    """The UGV's pose estimator (odometry + marker fixes) started at the detected start pose."""
    from heteronav.estimation.ugv_pose import OdometryNoise, UgvPoseEstimator

    d = inputs.config.drive
    yaw_sigma = START_SIGMA_RAD if det.start_yaw_known else UNKNOWN_HEADING_SIGMA_RAD
    return UgvPoseEstimator([det.start_xy_m[0], det.start_xy_m[1], det.start_yaw_rad],
                            [START_SIGMA_M, START_SIGMA_M, yaw_sigma],
                            OdometryNoise(d.odometry_speed_noise_m_s, np.deg2rad(d.odometry_yaw_rate_noise_deg_s),
                                          d.odometry_scale_sigma, d.odometry_yaw_scale_sigma))


def drive_step(inputs: MissionInputs, link, path_xy_m: np.ndarray, det: Detections, speed_m_s: float) -> DriveRecord:
    """Turn in place toward the path, then track it with eq. 2.14, on the *estimated* pose.

    ``link`` is the UGV as the team reaches it: ``link.step(v, omega, dt)`` applies a command for
    one period, ``link.odometry()`` returns the wheel odometry's measured (v, omega) over it, and
    ``link.fixes()`` the marker fixes (:class:`~heteronav.estimation.ugv_pose.MarkerFix`) that have
    arrived. The estimator (:class:`~heteronav.estimation.ugv_pose.UgvPoseEstimator`) fuses them;
    the controller sees only its estimate.
    """
    from heteronav.geometry import wrap_angle
    from heteronav.vehicles.trajectory import SpeedLimits, time_parameterise
    from heteronav.vehicles.ugv_control import TrackingGains, critically_damped_lateral_gain, tracking_control

    d = inputs.config.drive
    dt = 1.0 / d.rate_hz
    traj = time_parameterise(path_xy_m, SpeedLimits(v_max_m_s=speed_m_s))
    est = pose_estimator(inputs, det)
    ts, poses, cmds = [], [], []
    t = 0.0

    def tick(v: float, w: float) -> None:
        nonlocal t
        ts.append(t)
        poses.append(est.pose)
        cmds.append((v, w))
        link.step(v, w, dt)
        vm, wm = link.odometry()
        est.predict(vm, wm, dt)
        for fix in link.fixes():
            est.update(fix)
        t += dt

    # pre-rotation: turn in place until the estimated heading points along the path
    n_pre = 0
    max_pre = int(2 * np.pi / (PRE_ROTATION_RATE_RAD_S * dt)) + int(2.0 / dt)
    while n_pre < max_pre:
        err = wrap_angle(traj.heading_rad[0] - est.pose[2])
        if abs(err) < PRE_ROTATION_TOL_RAD:
            break
        tick(0.0, float(np.sign(err) * min(PRE_ROTATION_RATE_RAD_S, abs(err) / dt)))
        n_pre += 1
    base = TrackingGains()
    ky = d.lateral_gain_per_m2 if d.lateral_gain_per_m2 is not None else \
        critically_damped_lateral_gain(base.k2_per_s, speed_m_s)
    gains = TrackingGains(base.k1_per_s, base.k2_per_s, ky)
    t_track0 = t
    n = int(np.ceil((traj.duration_s + DRIVE_EXTRA_TIME_S) / dt)) + 1
    status = "ok"
    for _ in range(n):
        ref = traj.sample(t - t_track0)
        pose = est.pose
        if np.hypot(*(pose[:2] - ref[:2])) > DRIVE_DIVERGENCE_M or not np.all(np.isfinite(pose)):
            status = "diverged"
            break
        v, w = tracking_control(pose, ref, gains)
        tick(float(v), float(w))
    ts.append(t)
    poses.append(est.pose)
    cmds.append((0.0, 0.0))
    link.step(0.0, 0.0, 0.0)
    return DriveRecord(np.array(ts), np.array(poses), np.array(cmds), n_pre, status, est.accepted, est.refused, traj)


def estimated_tracking(record: DriveRecord):
    """Tracking metrics of the drive against the path, from the estimated poses (what the team sees)."""
    from heteronav.vehicles.ugv_sim import RunStatus, UgvRun, tracking_metrics

    k = record.pre_rotation_steps
    run = UgvRun(record.t_s[k:] - record.t_s[k], record.estimated_pose[k:], record.command[k:],
                 RunStatus.DIVERGED if record.status == "diverged" else RunStatus.OK)
    return tracking_metrics(run, record.trajectory)


# --- land ---------------------------------------------------------------------------------------

def ground_height_m(terrain, xy_m: np.ndarray) -> float:
    """The estimated ground height near ``xy_m``: the median known elevation within 3 cells, or 0."""
    if terrain is None:
        return 0.0
    g = terrain.grid
    rc = np.round(g.world_to_cell(np.asarray(xy_m, float)[None])[0]).astype(int)
    r0, c0 = rc
    win = terrain.elevation[max(r0 - 3, 0):r0 + 4, max(c0 - 3, 0):c0 + 4]
    known = win[np.isfinite(win)] if win.size else win
    return float(np.median(known)) if known.size else 0.0


__all__ = ["DriveRecord", "Detections", "PlanRow", "StepSkipped", "coverage_map", "detect_step", "drive_step",
           "estimated_tracking", "find_goal_circle", "grid_of_gsd", "ground_height_m", "mission_executor", "plan_step",
           "stitch_step", "survey_extent", "terrain_step", "motion_terrain_step", "clear_own_body",
           "start_uncertainty_m", "terrain_source_name", "ugv_speed_m_s"]
