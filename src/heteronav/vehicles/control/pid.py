"""Cascaded PID for the quadrotor (thesis eqs. 4.30-4.31): position outside, attitude and altitude inside.

Outer loop (x, y): a PID on the position error gives a desired world acceleration; eq. 4.31 is a PI
only, which cannot stabilise the double integrator from acceleration to position (the closed-loop
polynomial ``s^3 + Kp s + Ki`` lacks an ``s^2`` term; see ``tests/vehicles/test_control.py``), so a
derivative term on the measured velocity is added. The acceleration becomes roll and pitch set
points by inverting the small-angle thrust direction at the current yaw (FLU body, ENU world):

    a_x = g (theta cos(psi) + phi sin(psi)),   a_y = g (theta sin(psi) - phi cos(psi))

Inner loop (eq. 4.30): ``U1 = m (g + PID_z) / (cos(phi) cos(theta))`` and
``U2..U4 = J_i (Kp e_i - Kd rate_i)``; the motor speeds follow by inverse mixing with saturation.
Derivative terms act on measurements (no derivative kick on a reference step). The position
derivative is a first-order filtered difference of the measured position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import in_range, positive
from heteronav.geometry import wrap_angle
from heteronav.vehicles.quadrotor import QuadrotorParams, mixer_matrix

#: Default tilt limit of the outer loop [rad].
DEFAULT_MAX_TILT_RAD = np.radians(25.0)


@dataclass(frozen=True)
class PidAxisGains:
    """PID gains of one axis, in units of the axis's acceleration per unit error.

    Parameters
    ----------
    kp : float
        Proportional gain [1/s^2].
    ki : float
        Integral gain [1/s^3].
    kd : float
        Derivative gain [1/s].
    integral_limit : float
        Clamp of the integral state (anti-windup) [error unit x s].
    integral_zone : float
        The integrator runs only while ``|error| < integral_zone`` (integrator separation, so a
        large step does not wind it up) [error unit].
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    integral_limit: float = 0.5
    integral_zone: float = 0.2

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "integral_limit", "integral_zone"):
            in_range(name, getattr(self, name), 0.0)


@dataclass(frozen=True)
class CascadedPidGains:
    """Gains of the cascade. Defaults place the inner attitude poles near 20 rad/s and the outer
    position poles near 3 rad/s (critically damped pairs, ``kp = wn^2``, ``kd = 2 wn``), with a
    small integrator for model mismatch.

    Parameters
    ----------
    x, y, z : PidAxisGains
        Position loops (x, y give accelerations, z gives the thrust correction) [m].
    roll, pitch, yaw : PidAxisGains
        Attitude loops [rad].
    max_tilt_rad : float
        Roll and pitch set-point limit [rad].
    derivative_filter_s : float
        Time constant of the filtered position derivative [s].
    """

    x: PidAxisGains = PidAxisGains(kp=9.0, ki=1.0, kd=6.0)
    y: PidAxisGains = PidAxisGains(kp=9.0, ki=1.0, kd=6.0)
    z: PidAxisGains = PidAxisGains(kp=9.0, ki=1.0, kd=6.0)
    roll: PidAxisGains = PidAxisGains(kp=400.0, kd=40.0)
    pitch: PidAxisGains = PidAxisGains(kp=400.0, kd=40.0)
    yaw: PidAxisGains = PidAxisGains(kp=64.0, kd=16.0)
    max_tilt_rad: float = DEFAULT_MAX_TILT_RAD
    derivative_filter_s: float = 0.02

    def __post_init__(self) -> None:
        in_range("max_tilt_rad", self.max_tilt_rad, 0.0, np.pi / 2, low_open=True, high_open=True)
        in_range("derivative_filter_s", self.derivative_filter_s, 0.0)


class CascadedPid:
    """The cascaded PID controller with its integrator and filter states.

    Parameters
    ----------
    params : QuadrotorParams
        The model the controller believes in (mass, inertia, mixing coefficients).
    gains : CascadedPidGains
    dt_s : float
        Control period [s].

    Notes
    -----
    Call :meth:`reset` with the first measured state, then :meth:`__call__` once per period.
    After each call :attr:`attitude_reference_rad` holds the roll, pitch, yaw set points.
    """

    def __init__(self, params: QuadrotorParams = QuadrotorParams(), gains: CascadedPidGains = CascadedPidGains(),
                 dt_s: float = 1e-3) -> None:
        self.params = params
        self.gains = gains
        self.dt_s = positive("dt_s", dt_s)
        self._mix_inv = np.linalg.inv(mixer_matrix(params))
        self._w2_bounds = (params.min_motor_speed_rad_s ** 2, params.max_motor_speed_rad_s ** 2)
        self.reset(np.zeros(12))

    def reset(self, measured_state) -> None:
        """Zero the integrators and start the velocity filter at rest at ``measured_state[:3]``."""
        self._integral = np.zeros(4)  # x, y, z, (unused)
        self._last_pos = np.asarray(measured_state, float)[:3].copy()
        self._vel = np.zeros(3)
        self.attitude_reference_rad = np.zeros(3)

    def __call__(self, t_s: float, measured_state, reference) -> np.ndarray:
        """Motor commands for one period.

        Parameters
        ----------
        t_s : float
            Time [s] (unused; the law is time-invariant).
        measured_state : (>=12,) ndarray
            ``[pos, vel, rpy, pqr]`` as measured; the velocity entries are ignored (the controller
            differentiates position itself).
        reference : (4,) ndarray
            ``(x_m, y_m, z_m, yaw_rad)``.

        Returns
        -------
        (4,) ndarray
            Motor speed commands [rad/s].
        """
        g, p, dt = self.gains, self.params, self.dt_s
        pos = measured_state[0:3]
        roll, pitch, yaw = measured_state[6:9]
        rates = measured_state[9:12]
        # Filtered derivative of the measured position.
        raw_vel = (pos - self._last_pos) / dt
        alpha = dt / (g.derivative_filter_s + dt)
        self._vel += alpha * (raw_vel - self._vel)
        self._last_pos = pos.copy()
        err = reference[0:3] - pos
        acc = np.empty(3)
        for i, axis in enumerate((g.x, g.y, g.z)):
            if abs(err[i]) < axis.integral_zone:
                self._integral[i] = np.clip(self._integral[i] + err[i] * dt, -axis.integral_limit,
                                            axis.integral_limit)
            acc[i] = axis.kp * err[i] + axis.ki * self._integral[i] - axis.kd * self._vel[i]
        cy, sy = np.cos(yaw), np.sin(yaw)
        grav = p.gravity_m_s2
        pitch_ref = np.clip((acc[0] * cy + acc[1] * sy) / grav, -g.max_tilt_rad, g.max_tilt_rad)
        roll_ref = np.clip((acc[0] * sy - acc[1] * cy) / grav, -g.max_tilt_rad, g.max_tilt_rad)
        yaw_ref = reference[3]
        self.attitude_reference_rad = np.array([roll_ref, pitch_ref, yaw_ref])
        tilt = max(np.cos(roll) * np.cos(pitch), 0.5)
        u1 = p.mass_kg * (grav + acc[2]) / tilt
        jx, jy, jz = p.inertia_kg_m2
        u2 = jx * (g.roll.kp * (roll_ref - roll) - g.roll.kd * rates[0])
        u3 = jy * (g.pitch.kp * (pitch_ref - pitch) - g.pitch.kd * rates[1])
        u4 = jz * (g.yaw.kp * wrap_angle(yaw_ref - yaw) - g.yaw.kd * rates[2])
        # Inverse mixing (corrected eq. 4.32) with saturation, as motor_speeds_from_inputs.
        w2 = self._mix_inv @ np.array([u1, u2, u3, u4])
        return np.sqrt(np.clip(w2, *self._w2_bounds))
