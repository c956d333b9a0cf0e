"""Ground control in the single-camera block: the block's common error fixed by GCPs (shot_adjust.control_block)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import Pose, world_from_nadir_camera
from heteronav.mapping.shot_adjust import control_block, well_spread

CAM = Camera.from_fov(960, 720, 82.6)
GCPS = np.array([[0.4, 0.4, 0.0], [2.1, 0.5, 0.01], [2.0, 2.1, -0.005], [0.5, 2.0, 0.0]])


def _true_block():
    xs, ys = np.linspace(0.3, 2.2, 4), np.linspace(0.6, 1.9, 3)
    return [world_from_nadir_camera(np.array([x, y, 1.75]), 0.0, 0.0, np.pi / 2) for y in ys for x in xs]


def _observe(poses, X, rng, noise_px=0.2):
    sh, gi, xy = [], [], []
    for k, p in enumerate(poses):
        v = (X - p.translation) @ p.rotation  # camera frame: R^T (X - c)
        uv = CAM.K[:2, :2] @ (v[:, :2] / v[:, 2:]).T + CAM.K[:2, 2:3]
        inside = (uv[0] >= 0) & (uv[0] < CAM.width) & (uv[1] >= 0) & (uv[1] < CAM.height) & (v[:, 2] > 0)
        for g in np.flatnonzero(inside):
            sh.append(k)
            gi.append(g)
            xy.append(v[g, :2] / v[g, 2] + rng.normal(0, noise_px, 2) / CAM.fx)
    return np.array(sh), np.array(gi), np.array(xy)


def _disturb(poses, w, t, s, pivot):
    Q = Rotation.from_rotvec(w).as_matrix()
    return [Pose(Q @ p.rotation, pivot + s * Q @ (p.translation - pivot) + t, p.to_frame, p.from_frame) for p in poses]


def _ground_error(poses, true, z=0.0):
    """Mean horizontal displacement of the image centres' ground points between two blocks [m]."""
    def ground(p):
        ray = p.rotation[:, 2]
        return p.translation + (z - p.translation[2]) / ray[2] * ray
    return float(np.mean([np.linalg.norm((ground(a) - ground(b))[:2]) for a, b in zip(poses, true)]))


def _fit(poses, sh, gi, xy, X, **kw):
    pivot = np.mean([p.translation for p in poses], 0)
    return control_block(poses, sh, gi, xy, X, CAM.fx, pivot_m=pivot, prior_shift_m=(0.007, 0.007, 0.003),
                         prior_rotation_rad=np.deg2rad(0.3), prior_scale=0.01, sigma_px=0.5, sigma_m=0.003, **kw)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000))
def test_gcps_remove_a_common_shift_tilt_and_scale_of_the_block(seed):
    rng = np.random.default_rng(seed)
    true = _true_block()
    sh, gi, xy = _observe(true, GCPS, rng)
    pivot = np.mean([p.translation for p in true], 0)
    w = np.r_[rng.normal(0, np.deg2rad(0.3), 2), rng.normal(0, np.deg2rad(0.2))]
    t = np.r_[rng.normal(0, 0.01, 2), rng.normal(0, 0.005)]
    bad = _disturb(true, w, t, 1.0 + rng.normal(0, 0.01), pivot)
    surveyed = GCPS + rng.normal(0, 0.003, GCPS.shape)
    before = _ground_error(bad, true)
    out, fit = _fit(bad, sh, gi, xy, surveyed)
    after = _ground_error(out, true)
    assert fit.applied and fit.flagged == 0
    # the block's common error was 1-4 cm; what is left is the survey error's mean (3 mm / sqrt(4) per axis)
    assert after < max(0.006, 0.3 * before)
    assert all(g["residual_px"] < 1.5 for g in fit.gcps)
    assert all(g["residual_ground_m"] < 0.012 for g in fit.gcps)


def test_a_misclicked_gcp_observation_is_flagged_and_does_not_bend_the_block():
    rng = np.random.default_rng(3)
    true = _true_block()
    sh, gi, xy = _observe(true, GCPS, rng)
    bad = _disturb(true, np.deg2rad([0.3, -0.2, 0.1]), np.array([0.015, -0.01, 0.004]), 1.006,
                   np.mean([p.translation for p in true], 0))
    clean, _ = _fit(bad, sh, gi, xy, GCPS)
    xy_click = xy.copy()
    xy_click[0] += 40.0 / CAM.fx  # one point clicked 40 px off
    out, fit = _fit(bad, sh, gi, xy_click, GCPS)
    flagged = [g for g in fit.gcps if g["flagged"]]
    assert len(flagged) == 1 and flagged[0]["name"] == f"gcp_{gi[0]}"
    assert _ground_error(out, clean) < 0.0015  # within 1.5 mm of the fit without the mis-click
    assert _ground_error(out, true) < 0.004
    # without the robust loss (its scale far beyond the click) the same click bends the block more
    plain, _ = _fit(bad, sh, gi, xy_click, GCPS, robust_sigmas=1e6)
    assert _ground_error(plain, clean) > 3 * _ground_error(out, clean)


def test_without_observations_nothing_moves():
    true = _true_block()
    out, fit = _fit(true, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)), GCPS)
    assert not fit.applied and out == true


def test_one_gcp_fixes_the_shift_the_priors_keep_the_rest():
    rng = np.random.default_rng(5)
    true = _true_block()
    X = GCPS[:1]
    sh, gi, xy = _observe(true, X, rng, noise_px=0.1)
    bad = _disturb(true, np.zeros(3), np.array([0.02, -0.015, 0.0]), 1.0, np.mean([p.translation for p in true], 0))
    out, fit = _fit(bad, sh, gi, xy, X)
    assert fit.applied and fit.gcps[0]["residual_ground_m"] < 0.006
    # one point cannot tell a shift from a tilt about it: the priors share the 2.5 cm out between them,
    # so the map is right at the GCP and better, not right, elsewhere
    assert _ground_error(out, true) < 0.4 * _ground_error(bad, true)


def test_well_spread_needs_three_points_off_one_line():
    assert well_spread(GCPS)
    assert not well_spread(GCPS[:2])
    assert not well_spread(np.array([[0, 0], [1, 1.0], [2, 2.0], [3, 3.01]]))
    assert well_spread(np.array([[0, 0], [2, 0.0], [1, 1.0]]))


def test_the_level_ground_prior_gives_way_only_to_three_well_spread_gcps_seen_in_the_shots():
    """motion stereo skips the level-ground prior when the GCPs seen in its shots fix the tilt."""
    from heteronav.io.gcp import format_gcp_list, parse_gcp_list
    from heteronav.mapping.motion_stereo import _spread_gcps

    names = ["a.png", "b.png"]
    obs = [(g, "a.png" if g < 2 else "b.png", 10.0, 10.0) for g in range(4)]
    four = parse_gcp_list(format_gcp_list([f"g{k}" for k in range(4)], GCPS, obs))
    assert _spread_gcps(four, names)
    assert not _spread_gcps(four, ["a.png"])  # only two of them in these shots
    on_a_line = parse_gcp_list(format_gcp_list(["p", "q", "r"], [[0, 0, 0], [1, 1, 0], [2, 2, 0]],
                                               [(g, "a.png", 1.0, 1.0) for g in range(3)]))
    assert not _spread_gcps(on_a_line, names)
