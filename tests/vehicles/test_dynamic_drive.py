"""Costmap, DWA and the dynamic drive: marking/clearing, kinematics, and the named statuses."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.sim.depth_sensor import DepthSensorSpec, frame_points, render_depth
from heteronav.sim.movers import parked_mover
from heteronav.sim.config import SceneConfig
from heteronav.vehicles.costmap import LocalCostmap
from heteronav.vehicles.dynamic_drive import (
    DriveConfig, DriveStatus, DriveWorld, drive_dynamic, footprint_gap, footprint_hits_static,
)
from heteronav.vehicles.local_planner import DwaParams, MoverPrediction, arcs, dwa_command
from heteronav.vehicles.ugv import unicycle_step

RES = 0.02
SENSOR = DepthSensorSpec(min_range_m=0.1, max_range_m=1.2, noise_coeff_per_m=0.0, mount_height_m=0.12,
                         forward_offset_m=0.15)


def _world(size=3.0, boxes=(), movers=(), map_boxes=(), start=(0.4, 1.5, 0.0), goal=(2.6, 1.5)):
    grid = GridSpec.covering(size, size, RES)
    X, Y = grid.xy_mesh()
    true_b = np.zeros(grid.shape, bool)
    map_b = np.zeros(grid.shape, bool)
    height = np.zeros(grid.shape)
    for (x0, x1, y0, y1), in_map in [(b, False) for b in boxes] + [(b, True) for b in map_boxes]:
        m = (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1)
        true_b |= m
        height[m] = 0.2
        if in_map:
            map_b |= m
    return DriveWorld(grid, true_b, height, map_b, np.zeros(grid.shape), None, tuple(movers), (),
                      np.array(start, float), np.array(goal, float), 0.05, 0.3, 0.25, 0.2)


CFG = DriveConfig(speed_m_s=0.3, sensor=SENSOR, uav_width_px_per_m=400.0)


def test_costmap_marks_a_box_and_clears_it_when_gone():
    grid = GridSpec.covering(3.0, 3.0, RES)
    X, Y = grid.xy_mesh()
    h = np.zeros(grid.shape)
    box = (np.abs(X - 1.5) <= 0.1) & (np.abs(Y - 1.5) <= 0.1)
    h[box] = 0.3
    cm = LocalCostmap(grid, np.zeros(grid.shape), np.zeros(grid.shape, bool), 2.5, 0.2, 0.03)
    pose = np.array([0.8, 1.5, 0.0])
    cm.recentre(pose[:2])
    for _ in range(3):
        f = render_depth(SENSOR, pose, grid, h)
        cm.update(*frame_points(SENSOR, f), f.origin_m[:2])
    gr, gc, wr, wc = cm.window()
    occ_global = np.zeros(grid.shape, bool)
    occ_global[gr, gc] = cm.occupied[wr, wc]
    # Marked cells lie on the box's near face (within a cell), none elsewhere.
    near = (np.abs(X - 1.5) <= 0.1 + 1.5 * RES) & (np.abs(Y - 1.5) <= 0.1 + 1.5 * RES)
    assert occ_global.sum() >= 5 and not (occ_global & ~near).any()
    # Clearance 0.3 m ahead of the box face is 0.3 m (cell-centre distance, within a cell).
    assert cm.clearance_at(np.array([[1.4 - 0.3, 1.5]]))[0] == pytest.approx(0.3, abs=1.5 * RES)
    # The box is taken away: the rays now reach the ground behind and clear it.
    for _ in range(8):
        f = render_depth(SENSOR, pose, grid, np.zeros(grid.shape))
        cm.update(*frame_points(SENSOR, f), f.origin_m[:2])
    assert not cm.occupied.any()


def test_costmap_recentres_and_keeps_overlap():
    grid = GridSpec.covering(3.0, 3.0, RES)
    cm = LocalCostmap(grid, np.zeros(grid.shape), np.zeros(grid.shape, bool), 1.0, 0.2, 0.03)
    cm.recentre([1.5, 1.5])
    r, c = cm.n // 2 + 3, cm.n // 2 + 4
    cm.hits[r, c] = 5
    cm.recentre([1.5 + 2 * RES, 1.5])  # two cells east: the window's columns shift by 2
    assert cm.hits[r, c - 2] == 5 and cm.hits.sum() == 5


@settings(max_examples=30, deadline=None)
@given(v=st.floats(-0.2, 0.4), w=st.floats(-2.0, 2.0), t=st.floats(0.05, 3.0))
def test_arcs_are_the_exact_unicycle_motion(v, w, t):
    pose = np.array([0.3, -0.2, 0.7])
    got = arcs(pose, np.array([v]), np.array([w]), np.array([t]))[0, 0]
    assert np.allclose(got, unicycle_step(pose, v, w, t), atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(v0=st.floats(0.0, 0.3), w0=st.floats(-2.0, 2.0), seed=st.integers(0, 1000))
def test_dwa_stays_in_the_dynamic_window_and_clear(v0, w0, seed):
    rng = np.random.default_rng(seed)
    p = DwaParams.for_robot(0.3, 0.2)
    obstacles = rng.uniform(-1.0, 1.0, (6, 2))

    def clearance(xy):
        d = np.hypot(xy[..., None, 0] - obstacles[:, 0], xy[..., None, 1] - obstacles[:, 1])
        return d.min(axis=-1)

    pose = np.array([0.0, 0.0, 0.0])
    ch = dwa_command(pose, v0, w0, 0.1, [1.0, 0.0], np.zeros((0, 2)), clearance, MoverPrediction.none(), 0.0,
                     0.05, p)
    assert v0 - p.accel_m_s2 * 0.1 - 1e-9 <= ch.v_m_s <= v0 + p.accel_m_s2 * 0.1 + 1e-9
    assert -p.v_reverse_m_s - 1e-9 <= ch.v_m_s <= p.v_max_m_s + 1e-9
    assert abs(ch.omega_rad_s - w0) <= p.alpha_rad_s2 * 0.1 + 1e-9
    if ch.admissible:  # the chosen rollout really keeps the margin (independent re-simulation:
        # 1 ms steps of the unicycle, the twist ramping to the target at the limits)
        q, n = pose.copy(), int(round(p.horizon_s / 1e-3))
        every = n // p.n_steps
        for j in range(n):
            tm = (j + 0.5) * 1e-3
            v = v0 + np.clip(ch.target_v_m_s - v0, -p.accel_m_s2 * tm, p.accel_m_s2 * tm)
            w = w0 + np.clip(ch.target_omega_rad_s - w0, -p.alpha_rad_s2 * tm, p.alpha_rad_s2 * tm)
            q = unicycle_step(q, v, w, 1e-3)
            if (j + 1) % every == 0:
                assert clearance(q[None, :2])[0] - 0.05 >= p.safety_m - 2e-3  # the rollout's pieces are coarser


def test_dwa_dodges_a_predicted_mover():
    p = DwaParams.for_robot(0.3, 0.2)
    far = lambda xy: np.full(np.shape(xy)[:-1], 10.0)  # noqa: E731
    # A mover coming head-on along the robot's line.
    mv = MoverPrediction(np.array([[1.0, 0.0]]), np.array([[-0.3, 0.0]]), np.array([0.1]), 0.0)
    ch = dwa_command(np.zeros(3), 0.3, 0.0, 0.1, [2.0, 0.0], np.zeros((0, 2)), far, mv, 0.0, 0.2, p)
    free = dwa_command(np.zeros(3), 0.3, 0.0, 0.1, [2.0, 0.0], np.zeros((0, 2)), far, MoverPrediction.none(),
                       0.0, 0.2, p)
    assert abs(free.omega_rad_s) < 1e-9 and free.v_m_s == pytest.approx(0.3)
    assert abs(ch.omega_rad_s) > 0.3 or ch.v_m_s < 0.2


def test_footprint_checks():
    grid = GridSpec.covering(2.0, 2.0, 0.01)
    blocked = np.zeros(grid.shape, bool)
    rc = grid.world_to_index(np.array([[1.0 + 0.16, 1.0]]))[0]
    blocked[rc[0], rc[1]] = True  # 1 cm past the front edge of a 0.30 m long UGV at (1, 1)
    from heteronav.vehicles.dynamic_drive import _footprint_points

    pts = _footprint_points(0.3, 0.25, 0.01)
    assert not footprint_hits_static(np.array([1.0, 1.0, 0.0]), pts, grid, blocked)
    assert footprint_hits_static(np.array([1.02, 1.0, 0.0]), pts, grid, blocked)
    assert not footprint_hits_static(np.array([1.0, 1.0, np.pi / 2]), pts, grid, blocked)
    gap = footprint_gap(np.array([0.0, 0.0, 0.0]), 0.3, 0.25, np.array([[0.5, 0.0], [0.0, 0.3]]), np.array([0.1, 0.1]))
    assert np.allclose(gap, [0.5 - 0.15 - 0.1, 0.3 - 0.125 - 0.1])


def test_open_world_is_reached_and_baseline_hits_an_unseen_box():
    box = (1.4, 1.6, 1.3, 1.7)
    world = _world(boxes=[box])
    ours = drive_dynamic(world, CFG, rng=0)
    assert ours.status is DriveStatus.REACHED
    assert len(ours.replans) >= 1
    # Never inside the box: the whole track keeps the footprint off it (independent check).
    from heteronav.vehicles.dynamic_drive import _footprint_points

    pts = _footprint_points(0.3, 0.25, RES)
    assert not any(footprint_hits_static(p, pts, world.grid, world.true_blocked) for p in ours.pose)
    base = drive_dynamic(world, DriveConfig(speed_m_s=0.3, reactive=False), rng=0)
    assert base.status is DriveStatus.COLLISION and base.collision_with == "static"
    # D* Lite's repairs agree with A* from scratch.
    cmp = drive_dynamic(world, DriveConfig(speed_m_s=0.3, sensor=SENSOR, compare_astar=True), rng=0)
    costs = [(r.cost, r.astar_cost) for r in cmp.replans if r.astar_cost is not None]
    assert costs and all(c == pytest.approx(a, rel=1e-9) or c == a for c, a in costs)


def test_goal_blocked_for_good_by_a_parked_mover():
    cfg = SceneConfig(width_m=3.0, height_m=3.0, clearance_m=0.9 * 3.0 / 15.18)
    m = parked_mover([2.6, 1.5], cfg)
    world = _world(movers=[m])
    res = drive_dynamic(world, DriveConfig(speed_m_s=0.3, sensor=SENSOR, patience_s=2.0), rng=0)
    assert res.status is DriveStatus.BLOCKED and "no path" in res.reason
    assert res.collision_with is None and res.min_mover_gap_m > 0


def test_boxed_in_ugv_stops_blocked_without_moving_through():
    # Unseen walls all around the start, 0.35 m out: the UGV sees them and gives up.
    walls = [(0.0, 0.8, 1.85, 1.95), (0.0, 0.8, 1.05, 1.15), (0.75, 0.85, 1.05, 1.95)]
    world = _world(boxes=walls, start=(0.3, 1.5, 0.0))
    res = drive_dynamic(world, DriveConfig(speed_m_s=0.3, sensor=SENSOR, patience_s=2.0), rng=0)
    assert res.status is DriveStatus.BLOCKED
    assert res.collision_with is None
    assert np.all(res.pose[:, 0] < 0.75)


def test_nan_depth_frames_stop_the_ugv():
    world = _world()
    cfg = DriveConfig(speed_m_s=0.3, sensor=SENSOR, patience_s=1.5, depth_hook=lambda d: np.full_like(d, np.nan))
    res = drive_dynamic(world, cfg, rng=0)
    assert res.status is DriveStatus.BLOCKED and "depth sensor" in res.reason
    assert np.allclose(res.pose[:, :2], res.pose[0, :2])  # it never drove


def test_bad_input():
    world = _world(goal=(5.0, 1.5))
    with pytest.raises(InputError, match="^goal_xy"):
        drive_dynamic(world, CFG)
    with pytest.raises(InputError, match="^speed_m_s"):
        DriveConfig(speed_m_s=0.0)


class _Biased:
    """A pose source that believes the robot is ``offset`` from where it is (a fixed localisation error)."""

    def __init__(self, pose0, offset):
        self.offset = np.array([*offset, 0.0])
        self.p = np.asarray(pose0, float) + self.offset

    def pose(self):
        return self.p.copy()

    def advance(self, true_pose, v, w, dt):
        self.p = np.asarray(true_pose, float) + self.offset


def test_pose_source_is_what_the_controller_sees_and_truth_judges():
    world = _world()
    true_src = drive_dynamic(world, CFG, rng=0)
    assert true_src.status is DriveStatus.REACHED
    assert np.array_equal(true_src.seen_pose, true_src.pose)
    # Believing it is 0.3 m north of where it is, the robot drives its belief onto the goal: its true
    # centre ends 0.3 m south of it, outside the 0.05 m goal circle, so it never counts as reached.
    off = (0.0, 0.3)
    res = drive_dynamic(world, CFG, rng=0, pose_source=_Biased(world.start_pose, off))
    assert np.allclose(res.seen_pose[:, :2] - res.pose[:, :2], off)
    assert res.status is not DriveStatus.REACHED
    closest = np.argmin(np.hypot(*(res.seen_pose[:, :2] - world.goal_xy).T))
    assert np.hypot(*(res.seen_pose[closest, :2] - world.goal_xy)) < 0.1
    assert np.hypot(*(res.pose[closest, :2] - (world.goal_xy - off))) < 0.1
    assert res.summary()["max_pose_error_m"] == pytest.approx(0.3)


def test_a_passing_mover_does_not_wipe_a_box_seen_before():
    grid = GridSpec.covering(3.0, 3.0, RES)
    X, Y = grid.xy_mesh()
    h = np.zeros(grid.shape)
    box = (np.abs(X - 1.5) <= 0.1) & (np.abs(Y - 1.5) <= 0.1)
    h[box] = 0.3
    cm = LocalCostmap(grid, np.zeros(grid.shape), np.zeros(grid.shape, bool), 2.5, 0.2, 0.03)
    pose = np.array([0.8, 1.5, 0.0])
    cm.recentre(pose[:2])
    for k in range(3):
        f = render_depth(SENSOR, pose, grid, h)
        cm.update(*frame_points(SENSOR, f), f.origin_m[:2], t_s=0.1 * k)
    seen = cm.occupied.copy()
    assert seen.sum() > 3
    # 2 s later a tracked mover's disc covers the box: the box's old cells stay ...
    no_pts = np.zeros((0, 3))
    cm.update(no_pts, np.zeros(0, bool), pose[:2], np.array([[1.5, 1.5]]), np.array([0.3]), t_s=2.0)
    assert np.array_equal(cm.occupied, seen)
    # ... while a cell first marked just now (the mover's own return) is reset.
    r, c = np.argwhere(~seen & (cm.hits == 0))[0]
    cm.hits[r, c] = 3
    cm.first_t[r, c] = 2.0
    xy = grid.cell_to_world(np.array([[r + cm.r0, c + cm.c0]]))[0]
    cm.update(no_pts, np.zeros(0, bool), pose[:2], xy[None], np.array([0.05]), t_s=2.1)
    assert cm.hits[r, c] == 0


def test_collision_details_name_the_mover_and_the_ugv_speed():
    # A person walking head-on at 0.6 m/s (faster than the UGV) down a corridor too narrow for the
    # UGV's disc and the person's to pass: the UGV stops and the person walks into it. That is
    # counted as a collision, with what happened.
    from heteronav.sim.movers import Mover

    t = np.arange(0, 20, 0.05)
    m = Mover("person", "constant", 0.08, 0.3, t, np.stack([2.6 - 0.6 * t, np.full_like(t, 1.5)], 1))
    walls = [(0.0, 3.0, 1.85, 1.95), (0.0, 3.0, 1.05, 1.15)]
    world = _world(boxes=walls, movers=[m], start=(0.4, 1.5, 0.0), goal=(2.8, 1.5))
    res = drive_dynamic(world, CFG, rng=0)
    assert res.status is DriveStatus.COLLISION and res.collision_with == "mover"
    c = res.collision
    assert c["mover"] == 0 and c["kind"] == "person" and c["mover_speed_m_s"] == pytest.approx(0.6)
    assert c["reported"] is True and c["mover_faster"] is True
    # Whether it came from behind (the UGV may have turned to get away): the person's centre
    # against the UGV's axle line at the last pose, recomputed here.
    last = res.pose[-1]
    behind = float(np.dot(m.position(res.t_s[-1]) - last[:2], [np.cos(last[2]), np.sin(last[2])])) < 0
    assert c["from_behind"] is behind
    assert c["ugv_stopped"] is (c["ugv_speed_m_s"] < 0.1 * CFG.speed_m_s)
    assert "person at 0.60 m/s" in res.reason and ("standing" in res.reason) is c["ugv_stopped"]
    # Judged independently: the footprint and the person's disc overlap at the last pose.
    assert footprint_gap(res.pose[-1], 0.3, 0.25, m.position(res.t_s[-1])[None], np.array([0.08]))[0] < 0


def test_a_mover_the_detector_misses_is_not_predicted():
    # The same head-on person with a detector that never sees it (recall 0): the collision says it
    # was not reported, and the UGV had no prediction of it (it only saw it in its depth frames).
    from heteronav.sim.movers import Mover

    t = np.arange(0, 20, 0.05)
    m = Mover("person", "constant", 0.08, 0.3, t, np.stack([2.6 - 0.6 * t, np.full_like(t, 1.5)], 1))
    walls = [(0.0, 3.0, 1.85, 1.95), (0.0, 3.0, 1.05, 1.15)]
    world = _world(boxes=walls, movers=[m], start=(0.4, 1.5, 0.0), goal=(2.8, 1.5))
    blind = drive_dynamic(world, dataclasses.replace(CFG, uav_recall=0.0), rng=0)
    assert blind.status is DriveStatus.COLLISION and blind.collision["reported"] is False
    seen = drive_dynamic(world, CFG, rng=0)
    assert seen.collision["reported"] is True
    with pytest.raises(InputError, match="^uav_recall"):
        dataclasses.replace(CFG, uav_recall=1.5)


def test_costmap_seen_layer_is_the_cameras_view_and_the_footprint():
    grid = GridSpec.covering(3.0, 3.0, RES)
    X, Y = grid.xy_mesh()
    cm = LocalCostmap(grid, np.zeros(grid.shape), np.zeros(grid.shape, bool), 2.8, 0.2, 0.03)
    pose = np.array([1.0, 1.5, 0.0])
    cm.recentre(pose[:2])
    f = render_depth(SENSOR, pose, grid, np.zeros(grid.shape))
    cm.update(*frame_points(SENSOR, f), f.origin_m[:2])
    gr, gc, wr, wc = cm.window()
    seen = np.zeros(grid.shape, bool)
    seen[gr, gc] = cm.seen[wr, wc]
    # Independent check: the camera's horizontal field of view (29 deg either side of the
    # heading, from the camera on the front edge) and its range; a cell of slack at the edges.
    cam = pose[:2] + [SENSOR.forward_offset_m, 0.0]
    dx, dy = X - cam[0], Y - cam[1]
    bearing = np.degrees(np.abs(np.arctan2(dy, dx)))
    slack = np.degrees(np.arctan2(1.5 * RES, np.maximum(np.hypot(dx, dy), 1e-9)))
    in_view = (bearing <= 29.0 + slack) & (np.hypot(dx, dy) <= SENSOR.max_range_m / np.cos(np.radians(29.0)) + RES)
    assert seen.sum() > 100
    assert not (seen & ~in_view & (dx > 1.5 * RES)).any()
    assert not seen[dx < -RES].any()  # nothing behind the camera
    # Well inside the view (past the ground's first return, short of the range): all seen.
    core = (bearing <= 20.0) & (dx >= 0.4) & (dx <= 0.9)
    assert seen[core].all()
    # The footprint's cells are marked seen by the robot, the window keeps them when it moves.
    cm.mark_seen(np.array([[0.9, 1.5], [0.92, 1.46]]))
    r, c = grid.world_to_index(np.array([[0.9, 1.5]]))[0]
    cm.recentre([1.0 + 3 * RES, 1.5])
    assert cm.seen[r - cm.r0, c - cm.c0]
    assert np.isinf(cm.unknown_distance_m).sum() == 0  # the window's edge is unknown


def test_guard_refuses_a_turn_into_the_unseen_side_of_a_box():
    # A box beside the UGV's left rear, of which the camera saw only the far end of its front
    # face when it drove past: the disc check against what was sensed lets the UGV turn on the
    # spot, and the turn would swing a corner into the box's unseen part (the third session's lab
    # collisions). The guard refuses both turns and lets it drive on.
    from heteronav.vehicles.dynamic_drive import _UnknownGuard, _footprint_points
    from heteronav.vehicles.local_planner import ramp_rollouts

    grid = GridSpec.covering(3.0, 3.0, RES)
    X, Y = grid.xy_mesh()
    box = (X >= 0.78) & (X <= 0.98) & (Y >= 1.65) & (Y <= 1.85)
    face = box & (X >= 0.96) & (Y >= 1.74)
    cm = LocalCostmap(grid, np.zeros(grid.shape), np.zeros(grid.shape, bool), 2.8, 0.2, 0.03)
    pose = np.array([1.0, 1.5, 0.0])
    cm.recentre(pose[:2])
    gr, gc, wr, wc = cm.window()
    cm.seen[wr, wc] = ~(box & ~face)[gr, gc]
    cm.hits[wr, wc] = np.where(face[gr, gc], 6, 0)
    cm._dist = cm._udist = None
    r_robot = float(np.hypot(0.3, 0.25) / 2)
    assert cm.clearance_at(pose[None, :2])[0] - r_robot > 0.02  # the sensed face is out of reach
    guard = _UnknownGuard(cm, 0.3, 0.25, 0.35)
    guard.set_pose(pose)
    body = _footprint_points(0.3, 0.25, RES)
    for w_target in (2.0, -2.0):
        traj = ramp_rollouts(pose, 0.0, 0.0, np.array([0.0]), np.array([w_target]), 0.9, 6.0, 1.0, 6)
        assert any(footprint_hits_static(p, body, grid, box) for p in traj[0])  # the truth: it would hit
        assert not guard(traj)[0]
    straight = ramp_rollouts(pose, 0.0, 0.0, np.array([0.3]), np.array([0.0]), 0.9, 6.0, 1.0, 6)
    assert not any(footprint_hits_static(p, body, grid, box) for p in straight[0])
    assert guard(straight)[0]
    # Once the camera has seen the rest of the box (marked occupied, nothing unseen), the unseen
    # rule has nothing to say; the guard's exact footprint check against the sensed cells still
    # refuses the turn (the truth above: it hits), and still lets the robot drive straight on.
    cm.seen[wr, wc] = True
    cm.hits[wr, wc] = np.where(box[gr, gc], 6, 0)
    cm._dist = cm._udist = None
    guard.set_pose(pose)
    assert np.isinf(guard.margin(traj[0])).all()
    assert not guard(traj)[0] and guard(straight)[0]


@pytest.mark.slow
def test_lab_trial_that_turned_into_an_unseen_box_now_does_not():
    # Lab trial 27 without movers (seed 2027, the third session's benchmark): the UGV turned on
    # the spot into the corner of a box it had driven past, outside its camera's view.
    from heteronav.sim import load_scene
    from heteronav.vehicles.dynamic_bench import drive_base, drive_configs, trial_world

    base = drive_base(load_scene("lab"))
    cfg, _ = drive_configs(base, snapshots=0)
    w_seed, d_seed = np.random.SeedSequence([2027, 0, 27]).spawn(2)
    world = trial_world(base, 0, 2, np.random.default_rng(w_seed))
    r = drive_dynamic(world, cfg, np.random.default_rng(d_seed))
    assert r.status is not DriveStatus.COLLISION, r.reason
    # The truth, independently: the footprint never covered a blocked cell of the true world.
    from heteronav.vehicles.dynamic_drive import _footprint_points
    body = _footprint_points(world.length_m, world.width_m, world.grid.resolution_m)
    assert not any(footprint_hits_static(p, body, world.grid, world.true_blocked) for p in r.pose)


def _closed_loop_min_gap(mover_xy, mover_v, mover_r, seconds, clearance=None, reverse_ok=None, pose0=(0.0, 0.0, 0.0),
                         carrot=True):
    """Drive the DWA in closed loop against one constant-velocity mover (exact predictions);
    the smallest distance between the robot's circumscribed disc and the mover's disc [m]."""
    p = DwaParams.for_robot(0.3, 0.195)
    far = clearance or (lambda xy: np.full(np.shape(xy)[:-1], 10.0))  # noqa: E731
    pose, v, w, gap = np.array(pose0, float), 0.0, 0.0, np.inf
    for k in range(int(round(seconds / 0.1))):
        t = 0.1 * k
        m_now = np.asarray(mover_xy, float) + t * np.asarray(mover_v, float)
        gap = min(gap, float(np.hypot(*(pose[:2] - m_now)) - 0.195 - mover_r))
        pred = MoverPrediction(m_now[None], np.asarray(mover_v, float)[None], np.array([mover_r]), t)
        ch = dwa_command(pose, v, w, 0.1, pose[:2] + [1.0, 0.0] if carrot else None, np.zeros((0, 2)), far, pred, t,
                         0.195, p, reverse_ok=reverse_ok)
        for _ in range(10):
            pose = unicycle_step(pose, ch.v_m_s, ch.omega_rad_s, 0.01)
        v, w = ch.v_m_s, ch.omega_rad_s
    return gap


def test_dwa_evades_a_faster_mover_from_behind():
    # A lab vehicle (0.41 m/s, 1.4 x the UGV's top speed) on the robot's own line, 0.6 m behind a
    # standing robot: standing still it hits within 1.5 s, and fleeing straight ahead it catches up
    # within 3 s. The robot must get off its track (sideways), which the fallback's true-contact
    # rule finds when no arc keeps the full margin. Truth: the discs' gap in the simulation.
    standing_hit_s = (0.6 - 0.195 - 0.13) / 0.41
    assert standing_hit_s < 1.0
    gap = _closed_loop_min_gap([-0.6, 0.0], [0.41, 0.0], 0.13, 8.0)
    assert gap > 0.0


@pytest.mark.parametrize("mover_xy, mover_v", [([0.0, 0.9], [0.0, -0.21]), ([-0.7, 0.0], [0.41, 0.0]),
                                               ([1.2, 0.05], [-0.41, 0.0])])
def test_dwa_without_a_path_gets_out_of_a_movers_way(mover_xy, mover_v):
    # The drive's no-path branch has no carrot: the DWA scores safety only and still gets the
    # standing robot out of the way of a person from the side, a vehicle from behind, one head-on.
    gap = _closed_loop_min_gap(mover_xy, mover_v, 0.05 if abs(mover_v[1]) else 0.13, 8.0, carrot=False)
    assert gap > 0.0


def test_dwa_evades_a_head_on_mover():
    gap = _closed_loop_min_gap([1.2, 0.05], [-0.41, 0.0], 0.13, 8.0)
    assert gap > 0.0


def test_reverse_rollouts_only_along_the_own_track():
    from heteronav.vehicles.dynamic_drive import _OwnTrack

    guard = _OwnTrack(0.25 * 0.25)
    x = np.linspace(-0.6, 0.0, 31)
    guard.set_trail(np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1))
    p = DwaParams.for_robot(0.3, 0.195)
    times = np.linspace(0.1, 1.0, 10)
    straight = arcs(np.zeros(3), np.array([-0.15]), np.array([0.0]), times)
    turning = arcs(np.zeros(3), np.array([-0.15]), np.array([1.5]), times)
    assert guard(straight)[0] and not guard(turning)[0]
    assert not guard(straight + np.array([0.0, 0.1, 0.0]))[0]  # beside the track
    assert not guard(arcs(np.zeros(3), np.array([-0.15]), np.array([0.0]), np.linspace(0.1, 6.0, 10)))[0]  # past its end
    # A dead end ahead and a mover head-on: the DWA backs off along the track; without the track
    # (reverse_ok refusing everything) it has no such way and takes the latest contact.
    # A dead end: walls at x = 0.25 m and y = +-0.25 m (clearance = distance to the nearest).
    wall = lambda xy: np.maximum(np.minimum(0.25 - xy[..., 0], 0.25 - np.abs(xy[..., 1])), 0.0)  # noqa: E731
    mv = MoverPrediction(np.array([[0.9, 0.0]]), np.array([[-0.3, 0.0]]), np.array([0.05]), 0.0)
    ch = dwa_command(np.zeros(3), 0.0, 0.0, 0.1, [1.0, 0.0], np.zeros((0, 2)), wall, mv, 0.0, 0.195, p,
                     reverse_ok=guard)
    no = dwa_command(np.zeros(3), 0.0, 0.0, 0.1, [1.0, 0.0], np.zeros((0, 2)), wall, mv, 0.0, 0.195, p,
                     reverse_ok=lambda tr: np.zeros(len(tr), bool))
    assert ch.target_v_m_s < 0 and no.target_v_m_s >= 0


@settings(max_examples=40, deadline=None)
@given(x=st.floats(0.9, 1.3), y=st.floats(0.9, 1.3), th=st.floats(-np.pi, np.pi),
       v=st.floats(-0.15, 0.3), w=st.floats(-2.0, 2.0), layout=st.integers(0, 2 ** 31 - 1))
def test_guard_exact_check_never_lets_a_corner_into_a_known_cell(x, y, th, v, w, layout):
    # Known blocked cells (the UAV map's and the sensed ones) scattered around the robot: a
    # rollout the guard accepts never covers one of them at any instant, by the drive's own
    # truth test on every body point (the disc test between cell centres let turns clip them).
    from heteronav.vehicles.dynamic_drive import _UnknownGuard, _footprint_points
    from heteronav.vehicles.local_planner import ramp_rollouts

    gen = np.random.default_rng(layout)
    grid = GridSpec.covering(2.2, 2.2, RES)
    static = gen.random(grid.shape) < 0.002
    sensed = gen.random(grid.shape) < 0.002
    body = _footprint_points(0.3, 0.25, RES)
    pose = np.array([x, y, th])
    blocked = static | sensed
    if footprint_hits_static(pose, body, grid, blocked):
        return  # the robot stands on one already: not the case under test
    cm = LocalCostmap(grid, np.zeros(grid.shape), static, 2.0, 0.195, 0.03)
    cm.recentre(pose[:2])
    gr, gc, wr, wc = cm.window()
    cm.seen[:] = True
    cm.hits[wr, wc] = np.where(sensed[gr, gc], 6, 0)
    cm._dist = cm._udist = None
    guard = _UnknownGuard(cm, 0.3, 0.25, 0.35)
    guard.set_pose(pose)
    traj = ramp_rollouts(pose, 0.0, 0.0, np.array([v]), np.array([w]), 0.9, 6.0, 2.0, 12)
    if guard(traj)[0]:
        assert not any(footprint_hits_static(p, body, grid, blocked) for p in traj[0])


def test_dwa_keeps_off_the_scene_edge_where_movers_enter_unreported():
    # A robot 0.3 m from the scene's west edge, heading north along it, its carrot ahead: with
    # the edge band (movers enter there before the UAV reports them) the rollout it picks ends
    # farther from the edge than without, and still makes headway toward the carrot. The edge
    # term alone (no heading term: with the carrot straight ahead along the edge, the heading
    # term, since the seventh session, outweighs the band and the robot keeps straight on).
    from heteronav.vehicles.local_planner import ramp_rollouts

    pose = np.array([0.3, 1.0, np.pi / 2])
    far = lambda xy: np.full(np.shape(xy)[:-1], 10.0)  # noqa: E731
    bounds = (0.0, 2.5, 0.0, 2.5)
    ends = []
    for band in (0.0, 0.74):
        p = dataclasses.replace(DwaParams.for_robot(0.3, 0.195), edge_band_m=band, w_edge=3.0, w_heading=0.0)
        c = dwa_command(pose, 0.2, 0.0, 0.1, (0.3, 1.6), np.array([[0.3, 1.0 + 0.05 * k] for k in range(13)]), far,
                        MoverPrediction.none(), 0.0, 0.195, p, bounds=bounds)
        assert c.admissible
        end = ramp_rollouts(pose, 0.2, 0.0, np.array([c.target_v_m_s]), np.array([c.target_omega_rad_s]),
                            p.accel_m_s2, p.alpha_rad_s2, p.horizon_s, p.n_steps)[0, -1]
        ends.append(end)
    assert ends[1][0] > ends[0][0] + 0.02  # farther from the west edge (x = 0)
    assert ends[1][1] > pose[1] + 0.1  # still northward, toward the carrot


def test_dwa_brakes_toward_a_standstill_when_every_rollout_hits_something():
    # Reversing at half cruise and turning, with every rollout blocked (a wall everywhere in the
    # clearance): the command brakes in speed and turn rate; it does not keep reversing.
    p = DwaParams.for_robot(0.3, 0.195)
    wall = lambda xy: np.zeros(np.shape(xy)[:-1])  # noqa: E731
    for v0, w0 in ((-0.15, -1.2), (-0.15, 0.6), (0.3, 1.0)):
        c = dwa_command(np.array([1.0, 1.0, 0.3]), v0, w0, 0.1, (1.5, 1.0), np.zeros((0, 2)), wall,
                        MoverPrediction.none(), 0.0, 0.195, p)
        assert not c.admissible
        assert abs(c.v_m_s) <= max(abs(v0) - p.accel_m_s2 * 0.1, 0.0) + 1e-9
        assert abs(c.omega_rad_s) <= max(abs(w0) - p.alpha_rad_s2 * 0.1, 0.0) + 1e-9


@pytest.mark.parametrize(("cls_name", "kw"), [("DwaParams", {"mover_spread": -1.0}), ("DwaParams", {"edge_band_m": float("nan")}),
                                               ("DwaParams", {"w_edge": -5.0}), ("DriveConfig", {"edge_band_m": -0.1})])
def test_bad_drive_settings_are_named_errors(cls_name, kw):
    from heteronav.vehicles import dynamic_drive, local_planner

    cls = getattr(local_planner if cls_name == "DwaParams" else dynamic_drive, cls_name)
    with pytest.raises(InputError, match="^" + next(iter(kw))):
        cls(**kw)


@settings(max_examples=40, deadline=None)
@given(v0=st.floats(-0.15, 0.3), w0=st.floats(-2.0, 2.0), seed=st.integers(0, 2 ** 31 - 1))
def test_dwa_reverses_only_straight_whoever_calls(v0, w0, seed):
    # Without the drive's reverse check (reverse_ok None, as callers outside the drive
    # pass): a dead end ahead and movers around, so reversing is often the choice; any reverse
    # target the DWA takes turns at zero rate (the window's turning reverse arcs are not candidates).
    rng = np.random.default_rng(seed)
    p = DwaParams.for_robot(0.3, 0.195)
    wall = lambda xy: np.maximum(np.minimum(0.25 - xy[..., 0], 0.4 - np.abs(xy[..., 1])), 0.0)  # noqa: E731
    mv = MoverPrediction(rng.uniform(-0.8, 0.8, (3, 2)), rng.uniform(-0.4, 0.4, (3, 2)), np.full(3, 0.05), 0.0)
    ch = dwa_command(np.zeros(3), v0, w0, 0.1, [1.0, 0.0], np.zeros((0, 2)), wall, mv, 0.0, 0.195, p)
    if ch.target_v_m_s < -1e-12:  # the DWA's own reverse rule (a speed of -2e-16 m/s is a standstill)
        assert abs(ch.target_omega_rad_s) < 1e-12  # the rule's own tolerance for "zero turn rate"


def test_dwa_backs_straight_off_a_head_on_mover_without_a_reverse_check():
    # The dead end of test_reverse_rollouts_only_along_the_own_track with no reverse check at all:
    # the DWA still reverses, and straight.
    p = DwaParams.for_robot(0.3, 0.195)
    wall = lambda xy: np.maximum(np.minimum(0.25 - xy[..., 0], 0.25 - np.abs(xy[..., 1])), 0.0)  # noqa: E731
    mv = MoverPrediction(np.array([[0.9, 0.0]]), np.array([[-0.3, 0.0]]), np.array([0.05]), 0.0)
    ch = dwa_command(np.zeros(3), 0.0, 0.0, 0.1, [1.0, 0.0], np.zeros((0, 2)), wall, mv, 0.0, 0.195, p)
    assert ch.target_v_m_s < 0 and ch.target_omega_rad_s == 0.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), spread=st.floats(0.0, 0.5), lead=st.floats(0.0, 1.0),
       aged=st.booleans())
def test_mover_gap_is_the_grown_disc(seed, spread, lead, aged):
    # Against a per-point loop: the gap to a mover's disc at its constant-velocity position,
    # grown by its speed x (lead + spread x the prediction's whole age).
    rng = np.random.default_rng(seed)
    m = 3
    age = rng.uniform(0.0, 1.0, m) if aged else None
    pred = MoverPrediction(rng.uniform(-1, 1, (m, 2)), rng.uniform(-1, 1, (m, 2)), rng.uniform(0.05, 0.2, m), 2.0, age)
    t = 2.0 + rng.uniform(0.0, 4.0, 4)
    xy = rng.uniform(-2, 2, (4, 5, 2))
    got = pred.gap(xy, t, spread, lead)
    for a in range(4):
        for b in range(5):
            for j in range(m):
                pos = pred.xy_m[j] + (t[a] - 2.0) * pred.v_m_s[j]
                tau = (t[a] - 2.0) + (age[j] if aged else 0.0)
                want = (np.hypot(*(xy[a, b] - pos)) - pred.radius_m[j]
                        - np.hypot(*pred.v_m_s[j]) * (lead + spread * tau))
                assert got[a, b, j] == pytest.approx(want, abs=1e-12)


def test_standing_and_backing_off_use_the_grown_discs():
    # A mover whose reported disc passes 0.25 m beside the robot's centre (outside the robot's
    # radius plus the mover margin) but whose disc, grown over the horizon, reaches closer:
    # standing and backing off are unsafe by the DWA's own disc rule.
    from heteronav.vehicles.dynamic_drive import _backoff, _OwnTrack
    from heteronav.vehicles.local_planner import standing_is_safe

    r = 0.195
    p = DwaParams.for_robot(0.3, r)
    keep = r + p.mover_safety_m + p.safety_m
    off = keep + 0.03  # the reported disc's closest approach, beyond the margin
    mv = MoverPrediction(np.array([[1.0, off + 0.05]]), np.array([[-0.4, 0.0]]), np.array([0.05]), 0.0)
    bare = dataclasses.replace(p, mover_spread=0.0)
    assert standing_is_safe(np.zeros(3), mv, 0.0, r + p.mover_safety_m, bare)
    assert not standing_is_safe(np.zeros(3), mv, 0.0, r + p.mover_safety_m, p)
    track = _OwnTrack(0.25 * 0.25)
    x = np.linspace(-0.6, 0.0, 31)
    track.set_trail(np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1))
    quiet = MoverPrediction.none()
    assert _backoff(np.zeros(3), track, 0.15, quiet, 0.0, r, p) < 0  # along its own track
    assert _backoff(np.array([0.0, 0.0, 0.5]), track, 0.15, quiet, 0.0, r, p) == 0.0  # off it
    # The same mover behind: within the grown disc while backing off, not within the bare one.
    behind = MoverPrediction(np.array([[-0.9, r + p.mover_safety_m + 0.06]]), np.array([[0.3, 0.0]]),
                             np.array([0.05]), 0.0, np.array([1.0]))
    assert _backoff(np.zeros(3), track, 0.15, behind, 0.0, r, bare) < 0
    assert _backoff(np.zeros(3), track, 0.15, behind, 0.0, r, dataclasses.replace(p, mover_spread=0.5)) == 0.0


def test_a_mover_prediction_with_ages_of_the_wrong_length_is_a_named_error():
    with pytest.raises(InputError, match=r"^age_s: expected \(2,\)"):
        MoverPrediction(np.zeros((2, 2)), np.zeros((2, 2)), np.full(2, 0.1), 0.0, age_s=np.zeros(3))
    with pytest.raises(InputError, match=r"^age_s:"):
        MoverPrediction(np.zeros((2, 2)), np.zeros((2, 2)), np.full(2, 0.1), 0.0, age_s=np.array([0.1, -1.0]))
    assert MoverPrediction(np.zeros((2, 2)), np.zeros((2, 2)), np.full(2, 0.1), 0.0, age_s=np.zeros(2)).age_s.shape == (2,)


def _guard_costmap(side_m: float, occupied):
    """A costmap of a ``side_m`` square centred on it, nothing seen, the cells where
    ``occupied(Xw, Yw)`` (window coordinates [m]) holds occupied; (cm, Xw, Yw, wr, wc)."""
    grid = GridSpec.covering(side_m, side_m, RES)
    cm = LocalCostmap(grid, np.zeros(grid.shape), np.zeros(grid.shape, bool), side_m - 0.2, 0.195, 0.03)
    cm.recentre((side_m / 2, side_m / 2))
    X, Y = grid.xy_mesh()
    gr, gc, wr, wc = cm.window()
    Xw, Yw = X[gr, gc], Y[gr, gc]
    cm.hits[wr, wc] = np.where(occupied(Xw, Yw), 6, 0)
    cm.seen[:] = False
    cm._dist = cm._udist = None
    return cm, Xw, Yw, wr, wc


def test_guard_danger_spreads_through_unseen_cells_only():
    # A box's seen face at x = 1.5 m (occupied cells), everything west of it seen free up to the
    # robot's camera cone, the rest unseen. The box's hidden part lies east of the face (unseen,
    # joined to it): dangerous. Unseen cells west of the robot, 1 m from the face but cut off from
    # it by seen free cells, are not (a box cannot reach through cells its rays crossed); with
    # an unseen strip joining them to the face, they are again.
    from heteronav.vehicles.dynamic_drive import _UnknownGuard

    cm, Xw, Yw, wr, wc = _guard_costmap(3.0, lambda x, y: (np.abs(x - 1.5) < RES) & (np.abs(y - 1.5) < 0.2))
    seen = (Xw > 0.9) & (Xw < 1.5 - RES)  # the corridor the camera looked along
    cm.seen[wr, wc] = seen

    def margin_at(x, y):
        guard = _UnknownGuard(cm, 0.3, 0.25, 1.2)  # boxes up to 1.2 m across
        guard.set_pose(np.array([1.2, 1.5, 0.0]))
        return float(guard.margin(np.array([x, y, 0.0])))

    assert margin_at(1.75, 1.5) < 0  # behind the face: the box's hidden part
    # Unseen, 0.9 m from the face (within the 1.2 m a box may reach), cut off by the seen corridor.
    assert margin_at(0.6, 1.5) > 0.1
    cm.seen[wr, wc] = seen & ~(np.abs(Yw - 2.0) < 0.1)  # an unseen strip across the corridor
    assert margin_at(0.75, 2.0) < 0


def test_guard_danger_stays_within_the_extent_along_diagonals():
    # Everything unseen, one occupied cell: the danger reaches the extent (1.2 m) in every
    # direction and no farther; an 8-connected dilation alone would reach 1.2 x sqrt(2) m along
    # the diagonals (a chessboard distance), beyond what any box of that size can.
    from heteronav.vehicles.dynamic_drive import _UnknownGuard

    cm, *_ = _guard_costmap(4.0, lambda x, y: (np.abs(x - 2.0) < 0.5 * RES) & (np.abs(y - 2.0) < 0.5 * RES))
    assert cm.occupied.sum() == 1
    guard = _UnknownGuard(cm, 0.3, 0.25, 1.2)
    guard.set_pose(np.array([0.3, 0.3, 0.0]))

    def dangerous(x, y):
        r, c, inside = cm._cells(np.array([[x, y]]))
        return bool(inside[0]) and guard._dist[r[0], c[0]] == 0.0

    u = 1 / np.sqrt(2)
    assert dangerous(2.0 + 1.15, 2.0) and dangerous(2.0 + 1.15 * u, 2.0 + 1.15 * u)
    assert not dangerous(2.0 + 1.3, 2.0)
    assert not dangerous(2.0 + 1.5 * u, 2.0 + 1.5 * u)  # chessboard 1.06 m: inside a dilation's reach


@pytest.mark.parametrize("rule, vehicle_full_m_s", [("walking", 1.3), ("kind", 2.5)])
def test_the_speed_rule_reaches_the_trial_worlds_and_the_edge_band(rule, vehicle_full_m_s):
    # bench_dynamic's mover_speed is threaded through the base's scene config: the trial world's
    # vehicles walk at the rule's speed, and the edge band takes the largest radius (a vehicle's
    # 0.8 m) plus 1 s of the fastest speed the rule gives.
    from heteronav.sim import load_scene
    from heteronav.vehicles.dynamic_bench import _edge_band, drive_base, trial_world

    base = drive_base(load_scene("lab"))
    cfg = base.config
    cfg = dataclasses.replace(cfg, movers=dataclasses.replace(cfg.movers, speed=rule, vehicle_fraction=1.0))
    base = dataclasses.replace(base, config=cfg)
    world = trial_world(base, 3, 0, np.random.default_rng(2))
    scale = base.world.scale
    for m in world.movers[:3]:
        assert m.kind == "vehicle"
        step = np.hypot(*np.diff(m.xy_m, axis=0).T)
        assert np.median(step) == pytest.approx(vehicle_full_m_s * scale * 0.05, rel=1e-9)
    assert _edge_band(cfg, scale) == pytest.approx((0.8 + vehicle_full_m_s) * scale)
