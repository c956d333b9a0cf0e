"""The landing's horizontal guidance: where the UAV is told to be over the (moving) marker.

Over a tracked marker the set point leads it by the PID's own velocity and acceleration gains, so
the loop tracks a moving target without lag::

    r_xy = p_marker + (k_d / k_p) v_marker + a_marker / k_p

which turns the PID's ``k_p (r - p) - k_d v`` into ``k_p (p_marker - p) + k_d (v_marker - v) +
a_marker``. With no recent detection the UAV flies an Archimedean spiral about its last anchor,
``r = b phi`` with ``b = pitch / 2 pi``, at a constant path speed: ``phi = sqrt(2 v tau / b)``.
"""

from __future__ import annotations

import math

import numpy as np


def lead_setpoint(p_xy, v_xy, a_xy, kx: float, ky: float, kp_x: float, kp_y: float) -> np.ndarray:
    """(2,) set point [m] leading the marker at ``p_xy`` moving with ``v_xy``, ``a_xy``;
    ``kx = k_d / k_p`` per axis."""
    return np.array([p_xy[0] + kx * v_xy[0] + a_xy[0] / kp_x, p_xy[1] + ky * v_xy[1] + a_xy[1] / kp_y])


def spiral_setpoint(anchor_xy: np.ndarray, tau_s: float, pitch_m: float, speed_m_s: float) -> np.ndarray:
    """(2,) set point [m] on the search spiral about ``anchor_xy``, ``tau_s`` after it started."""
    b = pitch_m / (2 * np.pi)
    phi = math.sqrt(2.0 * speed_m_s * tau_s / b) if tau_s > 0 else 0.0
    return anchor_xy + b * phi * np.array([math.cos(phi), math.sin(phi)])


def height_setpoint(h_ref_m: float, fsm_out, dt_s: float, safety_height_m: float) -> tuple[float, float]:
    """The height set point above the marker after one step, and its rate.

    Parameters
    ----------
    h_ref_m : float
        The set point [m above the marker] before the step.
    fsm_out : FsmOutput
        The state machine's output: ``hold``, ``rate_m_s`` toward ``target_height_m``, ``state``.
    dt_s : float
        The step [s].
    safety_height_m : float
        The floor of the set point in every state but LAND.

    Returns
    -------
    h_ref_m, h_rate_m_s : float
        Ramped toward the target at the state's rate, never past it.
    """
    from heteronav.mission.landing.fsm import FlightState

    h_rate = 0.0
    if not fsm_out.hold:
        step = fsm_out.rate_m_s * dt_s
        if fsm_out.target_height_m < h_ref_m:
            new = max(h_ref_m - step, fsm_out.target_height_m)
        else:
            new = min(h_ref_m + step, fsm_out.target_height_m)
        h_rate = (new - h_ref_m) / dt_s if dt_s > 0 else 0.0
        h_ref_m = new
    if fsm_out.state is not FlightState.LAND and h_ref_m < safety_height_m:
        h_ref_m, h_rate = max(h_ref_m, safety_height_m), max(h_rate, 0.0)
    return h_ref_m, h_rate


def fuse_marker_fix(ekf, t_capture_s: float, z, R) -> bool:
    """Feed one marker measurement to the target EKF at its capture time.

    The first one initialises the filter; later ones predict to ``t_capture_s`` (never backwards)
    and update. Returns False when the filter's gate refused the measurement.
    """
    if not ekf.initialized:
        ekf.initialize(t_capture_s, z, R)
        return True
    ekf.predict(max(t_capture_s, ekf.t_s))
    return bool(ekf.update(z, R))


__all__ = ["fuse_marker_fix", "height_setpoint", "lead_setpoint", "spiral_setpoint"]
