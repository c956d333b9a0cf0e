"""Quadrotor model: hover, mixing, conservation laws, linearisation, the thesis's thrust coefficient."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.vehicles.quadrotor import (
    QuadrotorParams, SimStatus, hover_motor_speed_rad_s, hover_state, induced_velocity_m_s,
    inputs_from_motor_speeds, linearize_hover, mixer_matrix, motor_speeds_from_inputs, rk4_step,
    simulate_open_loop, state_derivative, thesis_thrust_coefficient,
)
from heteronav.geometry import rotation_from_rpy

P = QuadrotorParams()


def test_hover_is_equilibrium_and_near_15000_rpm():
    w = hover_motor_speed_rad_s(P)
    assert 4 * P.thrust_coeff_n_s2 * w ** 2 == pytest.approx(P.mass_kg * P.gravity_m_s2)
    assert 14_000 < w * 60 / (2 * np.pi) < 16_000
    assert np.allclose(state_derivative(hover_state(P), np.full(4, w), P), 0.0, atol=1e-12)


@given(st.lists(st.floats(500, 2400), min_size=4, max_size=4))
def test_mixing_round_trip(ws):
    w = np.array(ws)
    assert np.allclose(motor_speeds_from_inputs(inputs_from_motor_speeds(w, P), P), w, rtol=1e-9)


def test_mixing_signs_match_torques():
    # Without motor lag the state's motor entries are the rotor speeds.
    x = hover_state(P)
    x[15] += 50  # faster left motor (4) rolls about +x (FLU): left side up
    d = state_derivative(x, x[12:], P)
    assert d[9] > 0 and abs(d[10]) < 1e-12
    x = hover_state(P)
    x[[13, 15]] += 50  # clockwise pair faster: body yaws CCW (+z)
    assert state_derivative(x, x[12:], P)[11] > 0


def test_saturation_and_errors():
    w = motor_speeds_from_inputs([10.0, 0, 0, 0], P)
    assert np.all(w == P.max_motor_speed_rad_s)
    with pytest.raises(InputError, match="inputs"):
        motor_speeds_from_inputs([1.0, 2.0], P)
    with pytest.raises(InputError, match="inertia_kg_m2"):
        QuadrotorParams(inertia_kg_m2=(1e-5, -1.0, 1e-5))
    with pytest.raises(InputError, match="mass_kg"):
        QuadrotorParams(mass_kg=0)
    with pytest.raises(InputError, match="state0"):
        simulate_open_loop(np.zeros(3), np.zeros((2, 4)), 1e-3)
    with pytest.raises(InputError, match="dt_s"):
        rk4_step(hover_state(P), np.zeros(4), -1.0)


def test_free_fall_is_analytic():
    p = QuadrotorParams(drag_n_s_m=(0, 0, 0))
    run = simulate_open_loop(hover_state(p, (0, 0, 10.0)), np.zeros((1000, 4)), 1e-3, p)
    assert run.states[-1, 2] == pytest.approx(10.0 - 0.5 * p.gravity_m_s2 * 1.0 ** 2, abs=1e-9)


def test_angular_momentum_and_energy_conserved_without_torques():
    """With k = 0 (no thrust or yaw torque) the body + rotor angular momentum is constant in the
    world frame and the rotational kinetic energy is constant: checks the Euler and gyroscopic terms."""
    p = QuadrotorParams(thrust_coeff_n_s2=1e-30, rotor_inertia_kg_m2=5e-6)
    x = hover_state(p)
    x[9:12] = [3.0, -2.0, 1.5]
    cmds = np.tile([3000.0, 0.0, 3000.0, 0.0], (2000, 1))
    p2 = QuadrotorParams(thrust_coeff_n_s2=1e-30, rotor_inertia_kg_m2=5e-6, max_motor_speed_rad_s=5000)
    run = simulate_open_loop(x, cmds, 1e-4, p2)
    J = np.diag(p2.inertia_kg_m2)
    h = np.array([0, 0, p2.rotor_inertia_kg_m2 * 6000.0])

    def L(s):
        return rotation_from_rpy(*s[6:9]) @ (J @ s[9:12] + h)

    def E(s):
        return 0.5 * s[9:12] @ J @ s[9:12]

    assert np.allclose(L(run.states[-1]), L(run.states[1]), rtol=1e-6, atol=1e-12)
    assert E(run.states[-1]) == pytest.approx(E(run.states[1]), rel=1e-6)


def test_divergence_is_a_status():
    w = np.full((3000, 4), hover_motor_speed_rad_s(P))
    w[:, 3] += 300
    run = simulate_open_loop(hover_state(P), w, 1e-3, P)
    assert run.status is SimStatus.DIVERGED and len(run.states) < 3001


def test_linearisation_matches_analytic_entries():
    A, B = linearize_hover(P)
    wh = hover_motor_speed_rad_s(P)
    assert A[3, 7] == pytest.approx(P.gravity_m_s2, rel=1e-6)   # x'' = g theta
    assert A[4, 6] == pytest.approx(-P.gravity_m_s2, rel=1e-6)  # y'' = -g phi (FLU)
    assert B[9, 3] == pytest.approx(2 * P.arm_m * P.thrust_coeff_n_s2 * wh / P.inertia_kg_m2[0], rel=1e-6)
    assert B[5, 0] == pytest.approx(2 * P.thrust_coeff_n_s2 * wh / P.mass_kg, rel=1e-6)


def test_thesis_thrust_coefficient_is_unphysical():
    th = thesis_thrust_coefficient()
    assert th.thrust_n == pytest.approx(105.06, rel=1e-3) and th.thrust_coeff_n_s2 == pytest.approx(2.395e-5, rel=1e-3)
    # Independent check: the thrust would lift >100 Tellos, and k would make it hover at < 1000 rpm.
    assert th.thrust_n > 100 * P.weight_n
    hover_rpm_thesis = np.sqrt(P.weight_n / (4 * th.thrust_coeff_n_s2)) * 60 / (2 * np.pi)
    assert hover_rpm_thesis < 1000
    # The real induced velocity is a few m/s, not the 88 m/s tip speed the thesis used.
    v_h = induced_velocity_m_s(P.weight_n / 4, 0.084)
    assert 2 < v_h < 6 and th.tip_speed_m_s > 15 * v_h
    with pytest.raises(InputError, match="diameter_m"):
        thesis_thrust_coefficient(diameter_m=0)


@settings(max_examples=20, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3, 3))
def test_rk4_matches_fine_integration(roll, pitch, yaw):
    x = hover_state(P)
    x[6:9] = roll, pitch, yaw
    x[9:12] = 0.3, -0.2, 0.1
    w = np.array([1500.0, 1600, 1550, 1580])
    coarse = rk4_step(x, w, 2e-3, P)
    fine = x
    for _ in range(20):
        fine = rk4_step(fine, w, 1e-4, P)
    assert np.allclose(coarse, fine, atol=1e-9)
