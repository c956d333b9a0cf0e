"""Cascaded PID, LQR and step metrics."""

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.vehicles.control import (
    CascadedPid, LqrController, design_dlqry, design_hover_lqr, simulate_closed_loop, step_metrics, step_reference,
)
from heteronav.vehicles.control.lqr import dc_reference_gain, discretize
from heteronav.vehicles.quadrotor import QuadrotorParams

P = QuadrotorParams()


def test_step_metrics_second_order_analytic():
    z, wn = 0.4, 2.0
    t = np.linspace(0, 20, 20001)
    wd = wn * np.sqrt(1 - z ** 2)
    y = 1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / np.sqrt(1 - z ** 2) * np.sin(wd * t))
    m = step_metrics(t, y, 0.0, 1.0)
    assert m.overshoot_pct == pytest.approx(100 * np.exp(-z * np.pi / np.sqrt(1 - z ** 2)), rel=1e-3)
    # Independent: the last time the response is outside the 2 % band; and 10-90 % crossings.
    assert m.settling_time_s == pytest.approx(t[np.flatnonzero(np.abs(y - 1) > 0.02)[-1] + 1], abs=2e-3)
    rise = t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]
    assert m.rise_time_s == pytest.approx(rise, abs=2e-3)
    with pytest.raises(InputError, match="target"):
        step_metrics(t, y, 1.0, 1.0)


def test_thesis_pi_position_loop_is_unstable():
    # Eq. 4.31: PI on a double integrator: s^3 + Kp s + Ki has a right-half-plane root for any Kp, Ki > 0.
    for kp, ki in [(1.0, 0.1), (4.0, 1.0), (9.0, 2.0)]:
        assert np.max(np.roots([1, 0, kp, ki]).real) > 0
    # and on the nonlinear model: the cascade with a PI-only x loop oscillates with growing amplitude
    # after a 1 m step, while the same gains with the D term settle
    import dataclasses

    from heteronav.vehicles.control.pid import CascadedPidGains, PidAxisGains

    pi_only = dataclasses.replace(CascadedPidGains(), x=PidAxisGains(kp=9.0, ki=1.0, kd=0.0))
    x = simulate_closed_loop(CascadedPid(P, pi_only), step_reference((1, 0, 1, 0)), 20.0, P).states[:, 0]
    q = len(x) // 4
    assert np.abs(x[-q:] - 1).max() > 1.5 * np.abs(x[:q] - 1).max() > 1.0
    x_pid = simulate_closed_loop(CascadedPid(P), step_reference((1, 0, 1, 0)), 20.0, P).states[:, 0]
    assert np.abs(x_pid[-q:] - 1).max() < 0.02


def test_pid_step_reaches_target():
    run = simulate_closed_loop(CascadedPid(P), step_reference((1, 1, 2, 0)), 8.0, P)
    assert run.status.value == "ok"
    assert np.allclose(run.states[-1, :3], [1, 1, 2], atol=0.02)
    assert np.allclose(run.states[-1, 6:9], 0.0, atol=0.01)


def test_lqr_poles_stable_and_dc_gain_unity():
    d = design_hover_lqr(P)
    assert np.all(np.abs(d.closed_loop_poles) < 1)
    n = d.A.shape[0]
    Ct = d.C[[0, 1, 2, 5]]
    G = Ct @ np.linalg.solve(np.eye(n) - d.A + d.B @ d.K, d.B @ d.N)
    assert np.allclose(G, np.eye(4), atol=1e-8)
    run = simulate_closed_loop(LqrController(d, P), step_reference((1, 1, 2, 0)), 12.0, P)
    assert np.allclose(run.states[-1, :2], [1, 1], atol=0.01)


def test_dlqry_scalar_integrator_known_solution():
    # x+ = x + u, y = x, Q = q, R = r: Riccati s = q + s - s^2/(s + r)  ->  s = (q + sqrt(q^2 + 4qr))/2.
    q, r = 1.0, 0.5
    d = design_dlqry([[1.0]], [[1.0]], [[1.0]], q, r, 1.0, tracked=(0,))
    s = (q + np.sqrt(q * q + 4 * q * r)) / 2
    assert d.S[0, 0] == pytest.approx(s) and d.K[0, 0] == pytest.approx(s / (s + r))
    assert dc_reference_gain(d.A, d.B, d.C, d.K)[0, 0] == pytest.approx(d.K[0, 0])
    with pytest.raises(InputError, match="R"):
        design_dlqry([[1.0]], [[1.0]], [[1.0]], 1.0, -1.0, 1.0)


def test_discretize_matches_exponential():
    Ad, Bd = discretize([[-2.0]], [[1.0]], 0.1)
    assert Ad[0, 0] == pytest.approx(np.exp(-0.2)) and Bd[0, 0] == pytest.approx((1 - np.exp(-0.2)) / 2)


def test_lqr_controller_errors():
    with pytest.raises(InputError, match="reference_gain"):
        LqrController(design_hover_lqr(P), P, reference_gain="x")


def _exact_model(dt_s=0.01):
    # The hover linearisation, discretised, posing as a perfectly identified model.
    from heteronav.vehicles.control.lqr import hover_output_matrix
    from heteronav.vehicles.quadrotor import hover_motor_speed_rad_s, linearize_hover
    from heteronav.vehicles.sysid.n4sid import StateSpaceModel

    import scipy.linalg

    A, B = discretize(*linearize_hover(P), dt_s)
    C = hover_output_matrix()
    # Steady-state Kalman predictor gain for small process and measurement noise.
    S = scipy.linalg.solve_discrete_are(A.T, C.T, 1e-4 * np.eye(12), 1e-4 * np.eye(6))
    K = A @ S @ C.T @ np.linalg.inv(C @ S @ C.T + 1e-4 * np.eye(6))
    return StateSpaceModel(A=A, B=B, C=C, D=np.zeros((6, 4)), K=K,
                           u_mean=np.full(4, hover_motor_speed_rad_s(P)), y_mean=np.zeros(6), dt_s=dt_s)


def test_identified_lqr_tracks_step_with_an_exact_model():
    from heteronav.vehicles.control.identified_lqr import IdentifiedLqrController, design_identified_lqr

    model = _exact_model()
    d = design_identified_lqr(model)
    assert np.all(np.abs(d.closed_loop_poles) < 1)
    # The plant is the nonlinear model; the predictor corrects the linear model's drift.
    run = simulate_closed_loop(IdentifiedLqrController(model, d, P), step_reference((1, 1, 2, 0)), 12.0, P,
                               plant_substeps=10)
    assert run.status.value == "ok"
    assert np.allclose(run.states[-1, :3], [1, 1, 2], atol=0.05)


def test_identified_lqr_errors():
    from heteronav.vehicles.control.identified_lqr import design_identified_lqr
    from heteronav.vehicles.sysid.n4sid import StateSpaceModel

    m = _exact_model()
    bad = StateSpaceModel(A=m.A, B=m.B[:, :3], C=m.C, D=m.D[:, :3], K=m.K, u_mean=m.u_mean[:3], y_mean=m.y_mean, dt_s=0.01)
    with pytest.raises(InputError, match="model"):
        design_identified_lqr(bad)


def test_step_metrics_never_rising_response():
    t = np.linspace(0, 5, 501)
    m = step_metrics(t, -0.5 * t, 0.0, 1.0)  # goes the wrong way
    assert np.isnan(m.rise_time_s) and np.isnan(m.settling_time_s) and m.overshoot_pct == 0.0
    assert m.steady_state_error == pytest.approx(1.0 + 2.5)
