"""The unicycle EKF against simulated unicycles with known truth."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry import wrap_angle
from heteronav.estimation.ekf import OMEGA, THETA, V, EkfConfig, UnicycleEkf, unicycle_jacobian, unicycle_predict
from heteronav.vehicles.ugv import unicycle_step

R_MEAS = np.diag([0.003 ** 2, 0.003 ** 2, 0.005 ** 2, np.radians(3.0) ** 2])


@given(st.floats(-np.pi, np.pi), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0), st.floats(0.0, 0.5))
@settings(max_examples=60, deadline=None)
def test_predict_matches_the_vehicles_exact_arc(theta, v, omega, dt):
    x = np.array([0.3, -0.2, 0.12, theta, v, omega])
    ref = unicycle_step([0.3, -0.2, theta], v, omega, dt)
    got = unicycle_predict(x, dt)
    assert np.allclose(got[[0, 1, 3]], ref, atol=1e-12)
    assert got[2] == 0.12 and got[V] == v and got[OMEGA] == omega


@given(st.floats(-np.pi, np.pi), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0), st.floats(0.001, 0.2))
@settings(max_examples=40, deadline=None)
def test_jacobian_matches_finite_differences(theta, v, omega, dt):
    x = np.array([0.0, 0.0, 0.1, theta, v, omega])
    F = unicycle_jacobian(x, dt)
    num = np.zeros((6, 6))
    for j in range(6):
        h = np.zeros(6)
        h[j] = 1e-6
        num[:, j] = (unicycle_predict(x + h, dt) - unicycle_predict(x - h, dt)) / 2e-6
    assert np.allclose(F, num, atol=1e-6)


def _circle_truth(t, v=0.3, omega=0.4):
    th = omega * t
    return np.array([v / omega * np.sin(th), v / omega * (1 - np.cos(th)), 0.12, th])


def _filter_on_circle(duration_s, rng, dropout=None, rate=30.0):
    ekf = UnicycleEkf()
    for k in range(int(duration_s * rate) + 1):
        t = k / rate
        if dropout is not None and dropout[0] <= t < dropout[1]:
            continue
        z = _circle_truth(t) + rng.multivariate_normal(np.zeros(4), R_MEAS)
        if not ekf.initialized:
            ekf.initialize(t, z, R_MEAS)
        else:
            ekf.predict(t)
            ekf.update(z, R_MEAS)
    return ekf


def test_ekf_converges_on_speed_and_yaw_rate_of_a_circling_ugv():
    rng = np.random.default_rng(1)
    ekf = _filter_on_circle(4.0, rng)
    truth = _circle_truth(ekf.t_s)
    assert abs(ekf.state[V] - 0.3) < 0.05
    assert abs(ekf.state[OMEGA] - 0.4) < 0.1
    # Consistent: the errors lie within 3 sigma of the filter's own covariance.
    assert abs(ekf.state[V] - 0.3) < 3 * np.sqrt(ekf.covariance[V, V])
    assert abs(ekf.state[OMEGA] - 0.4) < 3 * np.sqrt(ekf.covariance[OMEGA, OMEGA])
    assert np.hypot(*(ekf.state[:2] - truth[:2])) < 0.006
    assert abs(wrap_angle(ekf.state[THETA] - truth[3])) < np.radians(2.0)


def test_ekf_predicts_through_a_dropout():
    rng = np.random.default_rng(2)
    ekf = _filter_on_circle(3.0, rng)
    std_before = ekf.position_std_m
    t_end = ekf.t_s + 1.0
    pred = ekf.extrapolate(t_end)
    truth = _circle_truth(t_end)
    # One second blind on a 0.3 m/s circle: the prediction stays within 6 cm of the truth, where
    # holding the last position would be 30 cm off, and within 3 sigma of its grown covariance.
    err = np.hypot(*(pred[:2] - truth[:2]))
    hold = np.hypot(*(_circle_truth(ekf.t_s)[:2] - truth[:2]))
    assert err < 0.06 and hold > 0.29
    ekf.predict(t_end)
    assert ekf.position_std_m > 2 * std_before
    assert err < 3 * np.sqrt(2) * ekf.position_std_m


def test_ekf_gates_an_outlier_and_keeps_its_state():
    ekf = _filter_on_circle(2.0, np.random.default_rng(3))
    ekf.predict(ekf.t_s + 1 / 30)
    before = ekf.state.copy()
    z = _circle_truth(ekf.t_s)
    z[0] += 1.0
    assert not ekf.update(z, R_MEAS)
    assert np.array_equal(ekf.state, before)
    assert ekf.last_nis > EkfConfig().gate_chi2


def test_heading_residual_wraps_across_pi():
    ekf = UnicycleEkf()
    ekf.initialize(0.0, [0, 0, 0.1, np.pi - 0.01], R_MEAS)
    ekf.predict(0.033)
    assert ekf.update([0, 0, 0.1, -np.pi + 0.01], R_MEAS)
    assert abs(wrap_angle(ekf.state[THETA] - np.pi)) < 0.02


def test_errors_name_the_argument():
    ekf = UnicycleEkf()
    with pytest.raises(InputError, match="ekf: not initialised"):
        ekf.predict(1.0)
    with pytest.raises(InputError, match="measurement: expected shape"):
        ekf.initialize(0.0, [0, 0, 0], R_MEAS)
    ekf.initialize(1.0, [0, 0, 0, 0], R_MEAS)
    with pytest.raises(InputError, match="t_s: expected a time >="):
        ekf.predict(0.5)
    with pytest.raises(InputError, match="accel_sigma_m_s2"):
        EkfConfig(accel_sigma_m_s2=-1.0)
