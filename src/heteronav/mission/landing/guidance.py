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


__all__ = ["lead_setpoint", "spiral_setpoint"]
