"""Movers, unseen boxes and the UGV's depth sensor against closed-form truth."""

import math

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.sim.config import SceneConfig, config_from_dict
from heteronav.sim.depth_sensor import DepthSensorSpec, frame_points, render_depth
from heteronav.sim.movers import (
    KINDS, kind_speed, movers_for_path, parked_mover, unseen_boxes_for_path, world_scale,
)

CFG = SceneConfig(width_m=4.0, height_m=3.0, clearance_m=0.9)


@pytest.mark.parametrize("speed", ["walking", "kind"])
def test_movers_cross_the_path_and_stay_in_the_scene(speed):
    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    movers = movers_for_path(CFG, path, 0.5, 12, rng=3, motion="constant", edges="reflect", vehicle_fraction=0.5,
                             speed=speed)
    assert len(movers) == 12
    assert {m.kind for m in movers} == {"person", "vehicle"}
    s = world_scale(CFG)
    for m in movers:
        kind = KINDS[m.kind]
        assert m.radius_m == pytest.approx(kind.radius_m * s)
        # Walking: every mover at the person's 1.3 m/s (full scale); kind: a vehicle at its own 2.5 m/s.
        v = KINDS["person"].speed_m_s if speed == "walking" else kind.speed_m_s
        assert kind_speed(kind, speed) == v
        step = np.hypot(*np.diff(m.xy_m, axis=0).T)
        # Constant speed; a reflection off an edge shortens that one step's chord.
        assert np.median(step) == pytest.approx(v * s * 0.05, rel=1e-9)
        assert step.max() <= v * s * 0.05 * (1 + 1e-9)
        assert (m.xy_m[:, 0] >= m.radius_m - 1e-9).all() and (m.xy_m[:, 0] <= 4.0 - m.radius_m + 1e-9).all()
        assert (m.xy_m[:, 1] >= m.radius_m - 1e-9).all() and (m.xy_m[:, 1] <= 3.0 - m.radius_m + 1e-9).all()
    # Aimed at the path: most come within a radius of the line y = 1.5 at some time.
    crossing = [np.min(np.abs(m.xy_m[:, 1] - 1.5)) <= m.radius_m for m in movers]
    assert sum(crossing) >= 9


@pytest.mark.parametrize("motion", ["constant", "random_walk"])
def test_movers_that_reach_the_edge_leave_the_scene(motion):
    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    movers = movers_for_path(CFG, path, 0.5, 12, rng=3, motion=motion, duration_s=60.0, respawn=False)
    lo, hi = np.array([0.0, 0.0]), np.array([4.0, 3.0])
    left = 0
    for m in movers:
        kind = KINDS[m.kind]
        step = np.diff(m.xy_m, axis=0)
        assert np.allclose(np.hypot(*step.T), kind_speed(kind) * world_scale(CFG) * 0.05, rtol=1e-9)
        out = np.any((m.xy_m < lo + m.radius_m - 1e-9) | (m.xy_m > hi - m.radius_m + 1e-9), axis=1)
        if out.any():
            left += 1
            k = int(np.argmax(out))
            # From there on: a straight line, never back in (60 s at walking speed is far out).
            assert np.allclose(step[k:], step[k], atol=1e-12)
            assert out[k:].all()
    assert left >= 10  # 60 s is long enough for nearly all of them to walk out of a 4 x 3 m scene
    with pytest.raises(InputError, match="^edges"):
        movers_for_path(CFG, path, 0.5, 1, rng=3, edges="wrap")
    with pytest.raises(InputError, match="^speed"):
        movers_for_path(CFG, path, 0.5, 1, rng=3, speed="run")
    with pytest.raises(InputError, match="^movers.speed"):
        config_from_dict({"movers": {"speed": "fast"}})


def test_movers_that_leave_are_replaced_at_the_edge():
    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    lo, hi = np.array([0.0, 0.0]), np.array([4.0, 3.0])
    plain = movers_for_path(CFG, path, 0.5, 6, rng=5, duration_s=60.0, respawn=False)
    movers = movers_for_path(CFG, path, 0.5, 6, rng=5, duration_s=60.0)
    assert len(movers) > 6  # 60 s: some left and were replaced
    for a, b in zip(plain, movers[:6]):  # the originals do not change
        assert a.kind == b.kind and np.array_equal(a.xy_m, b.xy_m)
    # (one that leaves in the trajectories' last second is not replaced: nothing is left to walk)
    n = min(min(len(m.t_s) for m in movers), int(round((60.0 - 1.0) / 0.05)))
    inside = np.array([np.all((m.xy_m[:n] >= lo + m.radius_m - 1e-9) & (m.xy_m[:n] <= hi - m.radius_m + 1e-9), axis=1)
                       for m in movers])
    # Six in the scene at every instant (the one that leaves and its replacement swap in one step).
    assert np.all(inside.sum(axis=0) == 6)
    for m in movers[6:]:
        k = int(np.argmax(np.all((m.xy_m >= lo + m.radius_m - 1e-9) & (m.xy_m <= hi - m.radius_m + 1e-9), axis=1)))
        assert k > 0  # it was outside before
        e = m.xy_m[k]
        on_edge = min(e[0] - m.radius_m, e[1] - m.radius_m, 4.0 - m.radius_m - e[0], 3.0 - m.radius_m - e[1])
        assert abs(on_edge) < 1e-9  # it enters on the edge ...
        step = np.diff(m.xy_m[:k + 1], axis=0)  # ... walking in at its kind's speed
        assert np.allclose(np.hypot(*step.T), kind_speed(KINDS[m.kind]) * world_scale(CFG) * 0.05, rtol=1e-9)
    again = movers_for_path(CFG, path, 0.5, 6, rng=5, duration_s=60.0)
    assert len(again) == len(movers) and all(np.array_equal(a.xy_m, b.xy_m) for a, b in zip(again, movers))


def test_movers_are_reproducible_and_interpolate():
    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    a = movers_for_path(CFG, path, 0.5, 3, rng=7)
    b = movers_for_path(CFG, path, 0.5, 3, rng=7)
    for m, n in zip(a, b):
        assert np.array_equal(m.xy_m, n.xy_m)
    m = a[0]
    mid = m.position(0.025)
    assert np.allclose(mid, (m.xy_m[0] + m.xy_m[1]) / 2)
    assert np.allclose(m.velocity(0.01), (m.xy_m[1] - m.xy_m[0]) / 0.05)


def test_waypoint_patrol_turns_back():
    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    m = movers_for_path(CFG, path, 0.5, 1, rng=1, motion="waypoints", duration_s=60.0)[0]
    d = np.hypot(*(m.xy_m - m.xy_m[0]).T)
    assert d.min() < 1e-9 and np.sum(d[1:] < 0.03) >= 1  # back at the start later on


def test_parked_mover_and_bad_input():
    m = parked_mover([1.0, 2.0], CFG)
    assert np.allclose(m.position(100.0), [1.0, 2.0]) and np.allclose(m.velocity(0.0), 0.0)
    with pytest.raises(InputError, match="^kind"):
        parked_mover([1.0, 2.0], CFG, kind="dog")
    with pytest.raises(InputError, match="^path_xy_m"):
        movers_for_path(CFG, np.zeros((1, 2)), 0.5, 1)
    with pytest.raises(InputError, match="^movers.motion"):
        config_from_dict({"movers": {"motion": "teleport"}})


def _connects(blocked, grid, radius_m, a, b):
    """Independent check: an A* path exists for the disc on a brute-force configuration space."""
    from heteronav.planning._gridsearch import SQRT2, grid_search

    cells = np.argwhere(blocked)
    rr, cc = np.mgrid[0:grid.rows, 0:grid.cols]
    free = np.ones(grid.shape, bool)
    for r, c in cells:
        free &= (rr - r) ** 2 + (cc - c) ** 2 > (radius_m / grid.resolution_m) ** 2
    (ra, ca), (rb, cb) = grid.world_to_index(np.array([a, b]))
    path, _, _ = grid_search(free, np.empty((1, 1)), False, ra, ca, rb, cb, True, False, 1.0, 1.0, SQRT2)
    return len(path) > 0


def test_unseen_boxes_keep_the_goal_reachable():
    grid = GridSpec.covering(4.0, 3.0, 0.02)
    blocked = np.zeros(grid.shape, bool)
    blocked[:, 95:105] = True  # a wall across with one gap
    blocked[55:100, 95:105] = False  # a 0.9 m gap
    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    cfg = CFG.replace(box_size_m=(0.3, 0.5))
    assert _connects(blocked, grid, 0.2, path[0], path[-1])
    boxes = unseen_boxes_for_path(cfg, grid, blocked, path, 4, 0.2, path[0], path[-1], rng=2)
    all_blocked = blocked.copy()
    for b in boxes:
        all_blocked |= b.mask(grid)
        assert min(np.hypot(b.x_m - 0.5, b.y_m - 1.5), np.hypot(b.x_m - 3.5, b.y_m - 1.5)) >= 0.2 + 0.45
    assert _connects(all_blocked, grid, 0.2, path[0], path[-1])


def _flat(res=0.01, size=4.0):
    grid = GridSpec.covering(size, size, res)
    return grid, np.zeros(grid.shape)


def test_depth_of_flat_ground_matches_the_closed_form():
    grid, h = _flat()
    spec = DepthSensorSpec(noise_coeff_per_m=0.0, mount_height_m=0.3, forward_offset_m=0.0, max_range_m=4.5,
                           min_range_m=0.3)
    frame = render_depth(spec, [1.0, 2.0, 0.0], grid, h)
    K = spec.intrinsics()
    v = np.arange(spec.height_px)
    yn = (v - K[1, 2]) / K[1, 1]
    expect = np.where(yn > 0, 0.3 / np.maximum(yn, 1e-12), np.nan)
    expect = np.where((expect >= 0.3) & (expect <= 4.5), expect, np.nan)
    got = frame.depth_m[:, spec.width_px // 2]
    assert np.array_equal(np.isnan(got), np.isnan(expect))
    ok = ~np.isnan(expect)
    # The march takes half-cell steps along a ray whose z is 1: depth error below one step.
    assert np.all(np.abs(got[ok] - expect[ok]) <= 0.5 * grid.resolution_m + 1e-6)
    # Back-projected points lie on the ground.
    pts, valid = frame_points(spec, frame)
    assert np.all(np.abs(pts[valid, 2]) <= 0.01)


def test_depth_sees_a_box_and_a_mover_and_noise_grows_with_range():
    grid, h = _flat()
    X, Y = grid.xy_mesh()
    box = (np.abs(X - 2.5) <= 0.1) & (np.abs(Y - 2.0) <= 0.5)
    h[box] = 1.0
    spec = DepthSensorSpec(noise_coeff_per_m=0.0, mount_height_m=0.3, forward_offset_m=0.1)
    frame = render_depth(spec, [1.0, 2.0, 0.0], grid, h)
    centre = frame.depth_m[spec.height_px // 2, spec.width_px // 2]
    assert centre == pytest.approx(2.4 - 1.0 - 0.1, abs=0.5 * grid.resolution_m + 1e-6)
    mover = render_depth(spec, [1.0, 2.0, 0.0], grid, np.zeros(grid.shape), [[1.8, 2.0]], [0.2], [1.0])
    assert mover.depth_m[spec.height_px // 2, spec.width_px // 2] == pytest.approx(1.8 - 0.2 - 1.1, abs=0.006)
    # Noise: sigma = c z^2, measured on many frames at two ranges.
    noisy = DepthSensorSpec(noise_coeff_per_m=0.01, mount_height_m=0.3, forward_offset_m=0.1)
    rng = np.random.default_rng(0)
    z = np.array([render_depth(noisy, [1.0, 2.0, 0.0], grid, h, rng=rng).depth_m[12, 16] for _ in range(300)])
    assert np.std(z) == pytest.approx(0.01 * 1.3 ** 2, rel=0.15)


def test_lab_scale_sensor_and_bad_input():
    s = DepthSensorSpec().scaled(0.5)
    assert (s.min_range_m, s.max_range_m) == (0.25, 2.25)
    assert s.noise_coeff_per_m * (2.0 * 0.5) ** 2 == pytest.approx(0.5 * 1.5e-3 * 2.0 ** 2)
    with pytest.raises(InputError, match="^min_range_m"):
        DepthSensorSpec(min_range_m=5.0)
    grid, h = _flat()
    with pytest.raises(InputError, match="^height_m"):
        render_depth(DepthSensorSpec(), [1, 1, 0], grid, np.zeros((3, 3)))
    assert math.isfinite(DepthSensorSpec().intrinsics()[0, 0])


@pytest.mark.parametrize("speed", ["walking", "kind"])
def test_no_mover_starts_within_seconds_of_the_ugv(speed):
    # A trial must not begin with a mover already on its way into the standing UGV: every mover
    # starts at least its radius + the scene's clearance + START_WARNING_S of its walk away.
    from heteronav.sim.movers import START_WARNING_S

    path = np.array([[0.5, 1.5], [3.5, 1.5]])
    for seed in range(5):
        movers = movers_for_path(CFG, path, 0.5, 12, rng=seed, vehicle_fraction=0.5, speed=speed, respawn=False)
        for m in movers:
            v = kind_speed(KINDS[m.kind], speed) * world_scale(CFG)
            need = m.radius_m + CFG.clearance_m + START_WARNING_S * v
            assert np.hypot(*(m.xy_m[0] - path[0])) > need
