"""The mission's glue to each subsystem: one function per step, on :class:`MissionState`.

Kept apart from :mod:`heteronav.mission.pipeline` so that the pipeline reads as the list of steps,
and each subsystem's call is in one place.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from heteronav.errors import HeteronavError, InputError

#: The UGV turns in place toward the path before tracking it, until its heading error is below this.
PRE_ROTATION_TOL_RAD = np.deg2rad(3.0)
#: Turn rate of the pre-rotation [rad/s].
PRE_ROTATION_RATE_RAD_S = 1.0
#: Control rate of the UGV simulation [Hz].
UGV_RATE_HZ = 50.0
#: Stereo search range: terrain may rise up to this fraction of the camera's height above the datum.
MAX_RELIEF_FRACTION = 0.4
#: Planning keeps this many terrain cells of extra clearance, for the estimated map's edge error.
MAP_ERROR_CELLS = 3
#: Mosaic pixels are about this many ground sampling distances of the survey wide.
MOSAIC_CELL_GSD = 1.5
#: Terrain cells are about this many ground sampling distances of the survey wide.
TERRAIN_CELL_GSD = 4.0
#: Virtual top-view camera for the image planner's disparity input: ground disparity [px].
TOP_VIEW_GROUND_DISPARITY_PX = 40.0


def robot_radius_m(scene) -> float:
    """The UGV's circumscribed radius: half its footprint's diagonal [m]."""
    u = scene.config.ugv
    return float(np.hypot(u.length_m, u.width_m) / 2)


def clear_footprint(terrain, centre_xy: np.ndarray, radius_m: float):
    """A copy of ``terrain`` where the disc of ``radius_m`` around the UGV is free ground.

    The estimated map sees the UGV itself as a box-shaped obstacle, and its step hazard spreads a
    few centimetres past the footprint. The robot is where it stands, so everything within its
    circumscribed disc (plus a margin) is its own body and must not block its start. The scenes keep
    true obstacles farther than that from the UGV.
    """
    g = terrain.grid
    X, Y = g.xy_mesh()
    m = np.hypot(X - centre_xy[0], Y - centre_xy[1]) <= radius_m
    hazard, unknown, cost = terrain.hazard.copy(), terrain.unknown.copy(), terrain.cost.copy()
    hazard[m] = False
    unknown[m] = False
    cost[m] = 1.0
    return dataclasses.replace(terrain, hazard=hazard, unknown=unknown, cost=cost)


def locate_ugv(st):
    """The UGV's start from its marker in the survey frames: (StartEstimate, frame name)."""
    from heteronav.perception.markers import DetectionError, detect_marker, ugv_from_marker_pose

    spec = st.scene.config.ugv
    centre = np.array([(st.camera.width - 1) / 2, (st.camera.height - 1) / 2])
    best = None
    ambiguous = []
    for fr in st.frames:
        try:
            det = detect_marker(fr.view.image, spec.marker_id, camera=st.camera, marker_size_m=spec.marker_size_m)
        except DetectionError as exc:
            if "ambiguous" in str(exc):
                ambiguous.append(fr.shot.name)
            continue
        off = float(np.hypot(*(det.centre_uv - centre)))
        if best is None or off < best[0]:
            best = (off, det, fr)
    if best is None:
        why = f"ambiguous in {', '.join(ambiguous)}" if ambiguous else "not seen"
        raise DetectionError(f"detect: the UGV's marker id {spec.marker_id} is {why} in all {len(st.frames)} frames")
    _, det, fr = best
    world_from_marker = fr.telemetry.world_from_camera() @ det.camera_from_marker
    return ugv_from_marker_pose(world_from_marker, spec.length_m, spec.width_m), fr.shot.name


def planning_map(st):
    """The estimated terrain, with the UGV's footprint freed, inflated by the UGV's radius."""
    from heteronav.mission.pipeline import FOOTPRINT_MARGIN_M
    from heteronav.planning import GridMap

    r = robot_radius_m(st.scene)
    terrain = clear_footprint(st.terrain, st.start.xy_m, r + FOOTPRINT_MARGIN_M)
    terrain = known_goal(terrain, st.goal_xy, st.goal_radius_m)
    return GridMap.from_terrain(terrain).inflate(r + planning_margin_m(st))


def planning_margin_m(st) -> float:
    """Safety margin added to the UGV's radius when planning on the estimated map [m]:
    :data:`MAP_ERROR_CELLS` terrain cells, for the map's edge error (stereo edges, pose noise)."""
    return MAP_ERROR_CELLS * st.terrain.grid.resolution_m


def known_goal(terrain, goal_xy: np.ndarray, radius_m: float):
    """A copy of ``terrain`` where unknown cells inside the detected goal circle are known ground.

    The goal is an evenly painted disc: stereo finds no texture on it and leaves it unknown, but the
    detector has just seen it painted flat on the ground. Hazards there are kept.
    """
    X, Y = terrain.grid.xy_mesh()
    m = (np.hypot(X - goal_xy[0], Y - goal_xy[1]) <= radius_m) & terrain.unknown
    unknown, cost = terrain.unknown.copy(), terrain.cost.copy()
    unknown[m] = False
    cost[m & ~terrain.hazard] = 1.0
    return dataclasses.replace(terrain, unknown=unknown, cost=cost)


def _top_view_disparity(st) -> tuple[np.ndarray, float, float]:
    """A top-view disparity for the image planner, from the estimated elevation.

    It is the disparity a virtual nadir stereo rig over the map would measure, ``d = f B / (A - z)``
    with ``f = A / resolution`` and ``B`` such that the ground (z = 0) has
    :data:`TOP_VIEW_GROUND_DISPARITY_PX`: the same information as the elevation, in the thesis's form.
    """
    g = st.terrain.grid
    altitude = g.cols * g.resolution_m / (2 * np.tan(np.deg2rad(30.0)))
    f = altitude / g.resolution_m
    b = TOP_VIEW_GROUND_DISPARITY_PX * g.resolution_m
    z = np.where(np.isfinite(st.terrain.elevation), st.terrain.elevation, 0.0)
    return (f * b / (altitude - z)).astype(np.float32), f, b


def run_planner(st, name: str, seed: int):
    """Plan with one planner from the detected start to the detected goal; a :class:`PlanRow`."""
    import cv2

    from heteronav.mission.pipeline import PlanRow
    from heteronav.planning import GridMap, WorldXY, plan

    start = WorldXY(*map(float, st.start.xy_m))
    goal = WorldXY(*map(float, st.goal_xy))
    opts: dict = {"rng": seed} if name in ("prm", "rrtstar") else {}
    gmap = st.plan_map
    if name == "image":
        disp, f, b = _top_view_disparity(st)
        free = np.zeros(st.terrain.grid.shape, bool)
        gmap = GridMap(st.terrain.grid, ~free, free).inflate(robot_radius_m(st.scene) + planning_margin_m(st))
        g = st.terrain.grid
        top = cv2.resize(st.mosaic.image, (g.cols, g.rows), interpolation=cv2.INTER_AREA)
        opts = {"image": top, "disparity": disp, "focal_px": f, "baseline_m": b}
    t0 = time.perf_counter()
    try:
        res = plan(gmap, start, goal, planner=name, **opts)
    except HeteronavError as exc:
        return PlanRow(name, False, time.perf_counter() - t0, reason=str(exc))
    if not res:
        return PlanRow(name, False, res.time_s, reason=f"{res.reason.value}: {res.detail}")
    return PlanRow(name, True, res.time_s, res.length_m, xy_m=res.xy_m, reason="")


def validate_rows(st) -> None:
    """Check every found path against the true hazards at the UGV's radius (independent checker)."""
    from heteronav.planning import Validator

    t = st.scene.truth.terrain
    v = Validator(np.asarray(t.blocked, bool), t.grid.resolution_m, robot_radius_m(st.scene), t.elevation, t.slope_rad)
    for row in st.plans:
        if row.found:
            cells = t.grid.world_to_cell(row.xy_m)
            res = v.check(cells)
            row.valid = bool(res.valid)
            row.hazard_cells_crossed = int(res.hazard_cells_crossed)
            row.min_clearance_m = float(res.min_clearance_m)


def drive_path(st, speed_m_s: float) -> None:
    """Turn in place toward the path, then track it with eq. 2.14 at ``speed_m_s``."""
    from heteronav.geometry import wrap_angle
    from heteronav.vehicles.trajectory import SpeedLimits, time_parameterise
    from heteronav.vehicles.ugv import unicycle_step
    from heteronav.vehicles.ugv_control import TrackingGains
    from heteronav.vehicles.ugv_sim import UgvSimConfig, simulate_ugv, tracking_metrics

    u = st.scene.truth.ugv
    traj = time_parameterise(st.chosen.xy_m, SpeedLimits(v_max_m_s=speed_m_s))
    pose = np.array([u.x_m, u.y_m, u.yaw_rad])
    dt = 1.0 / UGV_RATE_HZ
    turned = [pose.copy()]
    for _ in range(int(2 * np.pi / (PRE_ROTATION_RATE_RAD_S * dt)) + 1):
        err = wrap_angle(traj.heading_rad[0] - pose[2])
        if abs(err) < PRE_ROTATION_TOL_RAD:
            break
        w = np.sign(err) * min(PRE_ROTATION_RATE_RAD_S, abs(err) / dt)
        pose = unicycle_step(pose, 0.0, w, dt)
        turned.append(pose.copy())
    run = simulate_ugv(traj, TrackingGains(), config=UgvSimConfig(rate_hz=UGV_RATE_HZ), initial_pose=pose)
    st.ugv_trajectory = traj
    st.ugv_run = run
    st.ugv_pre_rotation = np.array(turned)
    st.ugv_metrics = tracking_metrics(run, traj)
    goal = st.scene.truth.goal
    st.reached_goal = bool(np.hypot(*(run.pose[-1, :2] - goal.xy)) <= goal.radius_m)
    status = st.ugv_metrics.status.value  # the run's own status, or "incomplete" if it fell short of the end
    if status != "ok":
        raise InputError(f"drive: the UGV did not complete the path ({status}, "
                         f"{100 * st.ugv_metrics.progress_fraction:.0f} % of it); "
                         f"RMS cross-track error {st.ugv_metrics.rms_cross_track_m:.3f} m")


def stitch_survey(st, method: str):
    """Stitch the survey's shots (telemetry poses) into a mosaic on the scene's grid."""
    from heteronav.mapping.frames import Frame, TelemetrySigma
    from heteronav.mapping.stitch import stitch

    noise = st.scene.config.noise
    frames = [Frame(f.view.image, st.camera, f.telemetry.world_from_camera(), f.shot.name) for f in st.frames]
    sigma = TelemetrySigma(noise.gps_sigma_m, noise.altitude_sigma_m, noise.attitude_sigma_deg)
    mosaic = stitch(frames, method, sigma=sigma, grid=_grid_of_gsd(st, MOSAIC_CELL_GSD), rng=st.scene.config.seed)
    if not any(p.placed for p in mosaic.frames):
        raise InputError(f"stitch: no frame could be placed by the {method!r} method")
    return mosaic


def terrain_from_pairs(st):
    """Disparity of every stereo pair (the stereo module's survey preset), fused into a terrain map
    on the scene's grid through the telemetry poses; returns (map, one pair's disparity)."""
    from heteronav.mapping.terrain_build import build_terrain_map
    from heteronav.perception.stereo import disparity

    disps, Ks, baselines, poses = [], [], [], []
    for spec, pair in st.pairs:
        # search range from the rig and the flight height: terrain up to MAX_RELIEF_FRACTION of it
        z_cam = st.telemetry[spec.left].z_m
        d_max = int(np.ceil(pair.focal_px * pair.baseline_m / ((1 - MAX_RELIEF_FRACTION) * z_cam))) + 2
        d = disparity(pair.left.image, pair.right.image, preset="survey", max_disp=d_max,
                      focal_px=pair.focal_px, baseline_m=pair.baseline_m)
        disps.append(d.disparity_px)
        Ks.append(st.camera.K)
        baselines.append(pair.baseline_m)
        poses.append(st.telemetry[spec.left].world_from_camera())
    terrain = build_terrain_map(disps, Ks, baselines, poses, terrain_grid(st), st.scene.config.hazard)
    return terrain, disps[len(disps) // 2]


def terrain_grid(st):
    """The terrain map's grid: cells of about :data:`TERRAIN_CELL_GSD` ground sampling distances, so
    that every cell collects several stereo points from every pair that sees it."""
    return _grid_of_gsd(st, TERRAIN_CELL_GSD)


def _grid_of_gsd(st, n_gsd: float):
    """The scene's extent with cells of about ``n_gsd`` ground sampling distances of the survey,
    rounded to a whole multiple of the scene's own cell."""
    from heteronav.geometry.grid import GridSpec

    g = st.scene.grid
    agl = st.scene.config.survey.altitude_m - float(np.nanmedian(st.scene.truth.terrain.elevation))
    gsd = agl / st.camera.fx
    k = max(int(round(n_gsd * gsd / g.resolution_m)), 1)
    return GridSpec.covering(g.cols * g.resolution_m, g.rows * g.resolution_m, k * g.resolution_m)


def land_on_ugv(st):
    """The UAV returns over the UGV's detected start and lands on it while it drives its path.

    The landing starts with the drive (t = 0), at the landing controller's search height above the
    detected start, so the UGV is usually moving when the UAV touches down.
    """
    from heteronav.mission.landing import LandingConfig, simulate_landing

    cfg = LandingConfig()
    start = np.array([st.start.xy_m[0], st.start.xy_m[1], cfg.fsm.search_height_m + _ground_height(st)])
    res = simulate_landing(st.scene, st.ugv_run, start, rng=st.scene.config.seed, config=cfg)
    return res


def _ground_height(st) -> float:
    z = st.scene.truth.terrain.elevation
    rc = st.scene.grid.world_to_index(st.start.xy_m[None])[0]
    return float(z[rc[0], rc[1]]) if st.scene.grid.contains(rc[None])[0] else 0.0
