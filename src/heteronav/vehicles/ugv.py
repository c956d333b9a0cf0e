"""Skid-steer UGV kinematics, treated as a differential drive (thesis eqs. 2.7-2.9).

The robot's pose is ``(x_m, y_m, heading_rad)`` in the world frame (ENU, metres; heading measured
counter-clockwise from world +x). Its body frame is x forward, y left. Wheel speeds are angular
speeds of the left and right wheel sets [rad/s]; both wheels on one side get the same command.

Eq. 2.8 with ``L`` the **track width** (distance between the left and right wheel centres):

    v = r (w_r + w_l) / 2,        omega = r (w_r - w_l) / L

(eq. 2.6 writes ``L`` for the half-width; we use the full width and say so.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import in_range, positive
from heteronav.errors import InputError

#: Wheel radius of the default UGV [m] (a small skid-steer lab robot).
DEFAULT_WHEEL_RADIUS_M = 0.05
#: Track width of the default UGV [m].
DEFAULT_TRACK_WIDTH_M = 0.30
#: Wheel-speed limit of the default UGV [rad/s] (1.0 m/s at the rim).
DEFAULT_MAX_WHEEL_SPEED_RAD_S = 20.0


@dataclass(frozen=True)
class DiffDriveParams:
    """Geometry and actuator limits of a differential-drive (skid-steer) robot.

    Parameters
    ----------
    wheel_radius_m : float
        Wheel radius ``r`` [m].
    track_width_m : float
        Distance between left and right wheel centres ``L`` [m].
    max_wheel_speed_rad_s : float
        Saturation of each wheel's angular speed [rad/s]; ``inf`` disables it.
    slip_fraction : float
        Longitudinal slip ``s`` in [0, 1): each wheel's ground speed is ``(1 - s) r w``. Both
        ``v`` and ``omega`` shrink by ``1 - s``.
    """

    wheel_radius_m: float = DEFAULT_WHEEL_RADIUS_M
    track_width_m: float = DEFAULT_TRACK_WIDTH_M
    max_wheel_speed_rad_s: float = DEFAULT_MAX_WHEEL_SPEED_RAD_S
    slip_fraction: float = 0.0

    def __post_init__(self) -> None:
        positive("wheel_radius_m", self.wheel_radius_m)
        positive("track_width_m", self.track_width_m)
        if not self.max_wheel_speed_rad_s > 0:
            raise InputError(f"max_wheel_speed_rad_s: expected a value > 0, got {self.max_wheel_speed_rad_s!r}")
        in_range("slip_fraction", self.slip_fraction, 0.0, 1.0, high_open=True)


def twist_from_wheel_speeds(left_rad_s, right_rad_s, params: DiffDriveParams) -> tuple[np.ndarray, np.ndarray]:
    """Body twist from wheel speeds, eq. 2.8 (no slip, no saturation).

    Parameters
    ----------
    left_rad_s, right_rad_s : float or (N,) array_like
        Wheel angular speeds [rad/s].
    params : DiffDriveParams

    Returns
    -------
    v_m_s, omega_rad_s : ndarray
        Forward speed [m/s] and yaw rate [rad/s], same shape as the inputs.

    Examples
    --------
    >>> v, w = twist_from_wheel_speeds(10.0, 10.0, DiffDriveParams())
    >>> float(v), float(w)
    (0.5, 0.0)
    """
    wl = np.asarray(left_rad_s, dtype=float)
    wr = np.asarray(right_rad_s, dtype=float)
    if wl.shape != wr.shape:
        raise InputError(f"right_rad_s: expected the shape of left_rad_s {wl.shape}, got {wr.shape}")
    r = params.wheel_radius_m
    return r * (wr + wl) / 2.0, r * (wr - wl) / params.track_width_m


def wheel_speeds_from_twist(v_m_s, omega_rad_s, params: DiffDriveParams) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speeds that produce a body twist: the inverse of :func:`twist_from_wheel_speeds`.

    Parameters
    ----------
    v_m_s, omega_rad_s : float or (N,) array_like
        Forward speed [m/s] and yaw rate [rad/s].
    params : DiffDriveParams

    Returns
    -------
    left_rad_s, right_rad_s : ndarray
        Wheel angular speeds [rad/s] (not saturated; see :func:`saturate_wheel_speeds`).

    Examples
    --------
    >>> wl, wr = wheel_speeds_from_twist(0.0, 1.0, DiffDriveParams())
    >>> round(float(wl), 9), round(float(wr), 9)
    (-3.0, 3.0)
    """
    v = np.asarray(v_m_s, dtype=float)
    w = np.asarray(omega_rad_s, dtype=float)
    if v.shape != w.shape:
        raise InputError(f"omega_rad_s: expected the shape of v_m_s {v.shape}, got {w.shape}")
    r, half = params.wheel_radius_m, params.track_width_m / 2.0
    return (v - half * w) / r, (v + half * w) / r


def saturate_wheel_speeds(left_rad_s, right_rad_s, params: DiffDriveParams) -> tuple[np.ndarray, np.ndarray]:
    """Scale both wheel speeds down together so neither exceeds the limit.

    Scaling both by the same factor keeps the path curvature ``omega / v`` of the command, which is
    what a tracking controller needs; clipping each wheel alone would bend the path.
    """
    wl = np.asarray(left_rad_s, dtype=float)
    wr = np.asarray(right_rad_s, dtype=float)
    peak = np.maximum(np.abs(wl), np.abs(wr))
    scale = np.where(peak > params.max_wheel_speed_rad_s, params.max_wheel_speed_rad_s / np.maximum(peak, 1e-300), 1.0)
    return wl * scale, wr * scale


def unicycle_step(pose, v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """Advance a pose by a constant twist for ``dt_s``, integrating eq. 2.9 exactly (arc motion).

    Parameters
    ----------
    pose : (3,) array_like
        ``(x_m, y_m, heading_rad)`` in the world frame.
    v_m_s, omega_rad_s : float
        Forward speed [m/s] and yaw rate [rad/s], held over the step.
    dt_s : float
        Step length [s].

    Returns
    -------
    (3,) ndarray
        The new pose; the heading is not wrapped (it stays continuous).

    Examples
    --------
    >>> np.round(unicycle_step([0.0, 0.0, 0.0], 1.0, np.pi / 2, 1.0), 6).tolist()
    [0.63662, 0.63662, 1.570796]
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    dth = omega_rad_s * dt_s
    # sin(a + dth) - sin(a) = 2 sin(dth/2) cos(a + dth/2): exact arc, stable as dth -> 0.
    chord = v_m_s * dt_s * (np.sinc(dth / (2.0 * np.pi)))  # v dt sin(dth/2)/(dth/2)
    mid = th + dth / 2.0
    return np.array([x + chord * np.cos(mid), y + chord * np.sin(mid), th + dth])


def apply_drive(v_cmd_m_s: float, omega_cmd_rad_s: float, params: DiffDriveParams) -> tuple[float, float]:
    """The twist the robot really achieves for a commanded twist: saturation, then slip.

    Returns
    -------
    v_m_s, omega_rad_s : float
    """
    wl, wr = wheel_speeds_from_twist(v_cmd_m_s, omega_cmd_rad_s, params)
    wl, wr = saturate_wheel_speeds(wl, wr, params)
    v, w = twist_from_wheel_speeds(wl, wr, params)
    keep = 1.0 - params.slip_fraction
    return float(v) * keep, float(w) * keep
