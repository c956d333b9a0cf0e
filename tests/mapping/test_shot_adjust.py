"""Block adjustment of one camera's shots: tracks from pairwise matches, centres from the tracks."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import Pose, world_from_nadir_camera
from heteronav.mapping.frames import TelemetrySigma
from heteronav.mapping.shot_adjust import adjust_shots, build_tracks


def test_tracks_join_chains_and_drop_a_track_that_lands_twice_in_one_shot():
    # shot 0 kp 5 <-> shot 1 kp 2 <-> shot 2 kp 7: one track of three
    # shot 0 kp 1 <-> shot 1 kp 3, shot 1 kp 3 <-> shot 2 kp 4, shot 2 kp 4 <-> shot 0 kp 9: lands twice in shot 0
    matches = [(0, 1, np.array([5, 1]), np.array([2, 3])), (1, 2, np.array([2, 3]), np.array([7, 4])),
               (2, 0, np.array([4]), np.array([9]))]
    track, shot, kp = build_tracks([10, 10, 10], matches)
    assert len(np.unique(track)) == 1
    assert sorted(zip(shot.tolist(), kp.tolist())) == [(0, 5), (1, 2), (2, 7)]
    with pytest.raises(InputError, match="^matches"):
        build_tracks([10, 10], [(0, 1, np.array([1, 2]), np.array([1]))])


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4), st.integers(0, 5), st.integers(0, 5)),
                min_size=1, max_size=40))
def test_every_track_holds_at_most_one_keypoint_per_shot_and_only_matched_ones(raw):
    matches = [(i, j, np.array([a]), np.array([b])) for i, j, a, b in raw if i != j]
    track, shot, kp = build_tracks([6] * 5, matches)
    pairs = set(zip(track.tolist(), shot.tolist()))
    assert len(pairs) == len(track)                     # one keypoint per (track, shot)
    matched = {(i, a) for i, j, a, b in raw if i != j} | {(j, b) for i, j, a, b in raw if i != j}
    assert set(zip(shot.tolist(), kp.tolist())) <= matched
    if len(track):
        assert np.array_equal(np.unique(track), np.arange(track.max() + 1))  # ids are 0 .. T-1


def _block(rng, gps_sigma=0.02, pixel_noise=0.1, outliers=0):
    """Nine nadir shots at 1.75 m over relief; observations of every ground point in every shot that sees it."""
    cam = Camera.from_fov(960, 720, 70.0)
    true = [world_from_nadir_camera(np.array([0.6 + 0.45 * i, 0.6 + 0.35 * j, 1.75 + rng.normal(0, 0.01)]),
                                    rng.normal(0, 0.01), rng.normal(0, 0.01), np.pi / 2 + rng.normal(0, 0.01))
            for j in range(3) for i in range(3)]
    X = np.c_[rng.uniform(0.0, 2.0, 1500), rng.uniform(0.0, 1.6, 1500), rng.normal(0, 0.05, 1500)]
    track, shot, xy = [], [], []
    for s, p in enumerate(true):
        q = p.inverse().apply(X)
        uv = cam.K[:2, :2] @ (q[:, :2] / q[:, 2:]).T + cam.K[:2, 2:3]
        vis = (uv[0] >= 0) & (uv[0] < cam.width) & (uv[1] >= 0) & (uv[1] < cam.height)
        n = q[vis, :2] / q[vis, 2:] + rng.normal(0, pixel_noise / cam.fx, (vis.sum(), 2))
        track.append(np.flatnonzero(vis))
        shot.append(np.full(vis.sum(), s))
        xy.append(n)
    track, shot, xy = np.concatenate(track), np.concatenate(shot), np.concatenate(xy)
    if outliers:
        bad = rng.choice(len(xy), outliers, replace=False)
        xy[bad] += rng.normal(0, 40 / cam.fx, (outliers, 2))
    _, track = np.unique(track, return_inverse=True)
    tel = [Pose(p.rotation, p.translation + rng.normal(0, 1, 3) * [gps_sigma, gps_sigma, 0.01], p.to_frame,
                p.from_frame) for p in true]
    return cam, true, tel, track, shot, xy


def test_adjusted_centres_agree_with_each_other_and_keep_the_telemetrys_mean():
    rng = np.random.default_rng(4)
    cam, true, tel, track, shot, xy = _block(rng)
    res = adjust_shots(tel, track, shot, xy, cam.fx, TelemetrySigma(0.02, 0.01, 1.0), rng=0, max_tracks=3000)
    c_true = np.array([p.translation for p in true])
    c_tel = np.array([p.translation for p in tel])
    c_adj = np.array([p.translation for p in res.poses])
    # relative to each other (the block's mean removed) the shots are placed far better than by the GPS
    rel = lambda c: np.sqrt(np.mean(((c - c.mean(0)) - (c_true - c_true.mean(0))) ** 2))  # noqa: E731
    assert rel(c_tel) > 0.01 and rel(c_adj) < 0.3 * rel(c_tel)
    # the block as a whole stays where the telemetry puts it on average (no image can see that)
    assert np.linalg.norm((c_adj - c_tel).mean(0)) < 0.01
    assert res.rms_after_px < 0.3 < res.rms_before_px
    assert np.all(res.centre_shift_m < 0.1)
    assert res.parts == 1


def test_gross_outliers_are_trimmed():
    rng = np.random.default_rng(5)
    cam, true, tel, track, shot, xy = _block(rng, outliers=200)
    res = adjust_shots(tel, track, shot, xy, cam.fx, TelemetrySigma(0.02, 0.01, 1.0), rng=0, max_tracks=3000)
    assert res.observations < len(track) and res.rms_after_px < 0.5
    c_true = np.array([p.translation for p in true])
    c_adj = np.array([p.translation for p in res.poses])
    err = (c_adj - c_adj.mean(0)) - (c_true - c_true.mean(0))
    assert np.sqrt(np.mean(err ** 2)) < 0.01


def test_too_few_tracks_leave_the_poses_unchanged():
    poses = [world_from_nadir_camera(np.array([k, 0.0, 1.0]), 0, 0, 0) for k in range(3)]
    res = adjust_shots(poses, np.array([0, 0]), np.array([0, 1]), np.zeros((2, 2)), 500.0, TelemetrySigma())
    assert res.tracks == 0 and res.poses == poses and np.isnan(res.rms_after_px)
    with pytest.raises(InputError, match="^track"):
        adjust_shots(poses, np.array([0]), np.array([0, 1]), np.zeros((2, 2)), 500.0, TelemetrySigma())


def test_a_common_tilt_of_the_telemetry_is_seen_in_the_adjusted_altitudes():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(6)
    cam, true, tel, track, shot, xy = _block(rng, gps_sigma=0.002)
    tilt = Rotation.from_rotvec([np.deg2rad(1.0), 0.0, 0.0]).as_matrix()  # every shot's attitude 1 deg off
    tilted = [Pose(tilt @ t.rotation, np.r_[t.translation[:2], p.translation[2] + rng.normal(0, 0.001)],
                   t.to_frame, t.from_frame) for t, p in zip(tel, true)]
    sigma = TelemetrySigma(0.002, 0.001, 1.0)

    def tilt_left(res):
        return max(np.rad2deg(Rotation.from_matrix(a.rotation @ b.rotation.T).magnitude())
                   for a, b in zip(res.poses, true))

    held = adjust_shots(tilted, track, shot, xy, cam.fx, sigma, rng=0, max_tracks=2000)
    fitted = adjust_shots(tilted, track, shot, xy, cam.fx, sigma, rng=0, max_tracks=2000, fit_rotation=True)
    assert tilt_left(held) > 0.95 and tilt_left(fitted) < 0.3


def test_a_marker_of_known_size_measures_the_blocks_scale():
    from heteronav.mapping.shot_adjust import marker_scale, scale_block

    true = [world_from_nadir_camera(np.array([0.8 + 0.45 * i, 0.9 + 0.35 * j, 1.75]), 0.01 * i, -0.01 * j, np.pi / 2)
            for i in range(2) for j in range(2)]
    h = 0.08
    corners = np.array([[1.0 - h, 1.1 + h, 0.12], [1.0 + h, 1.1 + h, 0.12], [1.0 + h, 1.1 - h, 0.12],
                        [1.0 - h, 1.1 - h, 0.12]])
    seen = {}
    for k, p in enumerate(true):
        q = p.inverse().apply(corners)
        seen[k] = q[:, :2] / q[:, 2:]
    assert marker_scale(true, seen, 0.16).scale == pytest.approx(1.0, abs=1e-9)
    big = scale_block(true, 1.03)          # a block 3 % too large (the GPS spread's scale error)
    m = marker_scale(big, seen, 0.16)
    assert m.reason == "used" and m.scale == pytest.approx(1 / 1.03, rel=1e-6) and m.views == 4
    fixed = scale_block(big, m.scale)
    assert max(np.linalg.norm(a.translation - b.translation) for a, b in zip(fixed, true)) < 1e-9
    assert marker_scale(true, {0: seen[0]}, 0.16).reason.startswith("marker seen in 1 shot")
    assert marker_scale(scale_block(true, 1.5), seen, 0.16).scale == 1.0   # beyond the allowed change: refused


def _observe(cam, poses, X, rng, pixel_noise=0.1):
    track, shot, xy = [], [], []
    for s, p in enumerate(poses):
        q = p.inverse().apply(X)
        uv = cam.K[:2, :2] @ (q[:, :2] / q[:, 2:]).T + cam.K[:2, 2:3]
        vis = (q[:, 2] > 0) & (uv[0] >= 0) & (uv[0] < cam.width) & (uv[1] >= 0) & (uv[1] < cam.height)
        track.append(np.flatnonzero(vis))
        shot.append(np.full(vis.sum(), s))
        xy.append(q[vis, :2] / q[vis, 2:] + rng.normal(0, pixel_noise / cam.fx, (vis.sum(), 2)))
    track, shot, xy = np.concatenate(track), np.concatenate(shot), np.concatenate(xy)
    _, track = np.unique(track, return_inverse=True)
    return track, shot, xy


def test_parts_that_share_no_track_take_their_scales_from_their_own_telemetry():
    # two pairs of shots 20 m apart, no ground point seen by both: each pair's scale can only come from
    # its own telemetry baseline (here 30 % too long and 20 % too short), never from the other pair's
    rng = np.random.default_rng(8)
    cam = Camera.from_fov(960, 720, 70.0)
    true, tel = [], []
    for x0, err in ((0.0, 1.3), (20.0, 0.8)):
        for dx in (0.0, 0.45):
            c = np.array([x0 + dx, 0.0, 1.75])
            true.append(world_from_nadir_camera(c, 0.0, 0.0, np.pi / 2))
            tel.append(world_from_nadir_camera(np.array([x0 + err * dx, 0.0, 1.75]), 0.0, 0.0, np.pi / 2))
    X = np.concatenate([np.c_[rng.uniform(x0 - 0.6, x0 + 1.0, 800), rng.uniform(-0.6, 0.6, 800),
                              rng.normal(0, 0.05, 800)] for x0 in (0.0, 20.0)])
    track, shot, xy = _observe(cam, true, X, rng)
    res = adjust_shots(tel, track, shot, xy, cam.fx, TelemetrySigma(0.2, 0.01, 1.0), rng=0)
    assert res.parts == 2 and res.to_dict()["parts"] == 2
    c_adj = np.array([p.translation for p in res.poses])
    c_tel = np.array([p.translation for p in tel])
    for a, b in ((0, 1), (2, 3)):
        ratio = np.linalg.norm(c_adj[b] - c_adj[a]) / np.linalg.norm(c_tel[b] - c_tel[a])
        assert abs(ratio - 1.0) < 0.05, ratio
