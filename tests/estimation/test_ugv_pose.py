"""The UGV pose estimator: odometry alone integrates eq. 2.9; a delayed fix equals an on-time one."""

import numpy as np
from hypothesis import given, settings, strategies as st

from heteronav.estimation.ugv_pose import MarkerFix, OdometryNoise, UgvPoseEstimator
from heteronav.vehicles.ugv import unicycle_step


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-1.0, 1.0), st.integers(1, 60))
def test_odometry_alone_integrates_the_unicycle(v, w, n):
    est = UgvPoseEstimator([0.3, -0.2, 0.4], [0.01, 0.01, 0.01])
    pose = np.array([0.3, -0.2, 0.4])
    for _ in range(n):
        est.predict(v, w, 0.02)
        pose = unicycle_step(pose, v, w, 0.02)
    assert np.allclose(est.pose, pose, atol=1e-12)


def test_a_delayed_fix_gives_the_same_estimate_as_the_same_fix_on_time():
    rng = np.random.default_rng(3)
    inputs = [(0.3 + 0.05 * rng.normal(), 0.4 * np.sin(k / 20)) for k in range(100)]
    fix = MarkerFix(0.02 * 40, np.array([0.25, 0.05, 0.3]), 0.01, 0.03)
    on_time = UgvPoseEstimator([0, 0, 0], [0.03, 0.03, 0.1])
    delayed = UgvPoseEstimator([0, 0, 0], [0.03, 0.03, 0.1])
    for k, (v, w) in enumerate(inputs):
        on_time.predict(v, w, 0.02)
        delayed.predict(v, w, 0.02)
        if k == 39:
            assert on_time.update(fix)
        if k == 49:  # the same fix, 10 periods late
            assert delayed.update(fix)
    assert np.allclose(on_time.pose, delayed.pose, atol=1e-9)
    assert np.allclose(on_time.P, delayed.P, atol=1e-12)


def test_fixes_bound_the_drift_of_biased_odometry():
    rng = np.random.default_rng(0)
    truth = np.array([0.0, 0.0, 0.0])
    est = UgvPoseEstimator(truth, [0.02, 0.02, 0.05], OdometryNoise(0.01, np.radians(2), 0.05, 0.08))
    blind = UgvPoseEstimator(truth, [0.02, 0.02, 0.05])
    pending = []
    for k in range(1500):
        v, w = 0.3, 0.3 * np.sin(k / 100)
        truth = unicycle_step(truth, v, w, 0.02)
        vm, wm = v * 1.05 + rng.normal(0, 0.01), w * 1.08 + rng.normal(0, 0.03)
        est.predict(vm, wm, 0.02)
        blind.predict(vm, wm, 0.02)
        if k % 3 == 0:
            pending.append((k + 5, MarkerFix(est.t, truth + rng.normal(0, [0.01, 0.01, 0.03]), 0.01, 0.03)))
        while pending and pending[0][0] <= k:
            est.update(pending.pop(0)[1])
    assert np.hypot(*(est.pose[:2] - truth[:2])) < 0.03
    assert np.hypot(*(blind.pose[:2] - truth[:2])) > 0.3  # odometry alone drifts


def test_an_outlier_fix_is_refused():
    est = UgvPoseEstimator([0, 0, 0], [0.01, 0.01, 0.02])
    est.predict(0.1, 0.0, 0.02)
    assert not est.update(MarkerFix(0.0, np.array([5.0, 5.0, 0.0]), 0.01, 0.03))
    assert est.refused == 1
    assert np.hypot(*est.pose[:2]) < 0.01
