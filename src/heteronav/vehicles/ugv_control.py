"""UGV controllers: trajectory tracking (eq. 2.14), parking (eq. 2.15) and pure pursuit.

Poses are ``(x_m, y_m, heading_rad)`` in the world frame. Errors follow eq. 2.13: the world error
``(e_x, e_y, e_theta) = pose - reference`` rotated into the robot frame,

    e1 =  cos(theta) e_x + sin(theta) e_y      (along the robot's x, forward)
    e2 = -sin(theta) e_x + cos(theta) e_y      (along the robot's y, left)
    e3 = wrap(theta - theta_ref)

With this sign (actual minus reference) the control law of eq. 2.14,

    u1 = -k1 e1 + u1_ref cos(e3)
    u2 = -ky u1_ref (sin(e3) / e3) e2 - k2 e3 + u2_ref

with ``ky = 1 / m^2`` (the thesis's law, which has no gain on ``e2``), makes
``V = (e1^2 + e2^2) / 2 + e3^2 / (2 ky)`` a Lyapunov function: ``dV/dt = -k1 e1^2 - (k2 / ky) e3^2``
(tested in ``tests/vehicles/test_ugv.py``, ``test_tracking_control_lyapunov_decreases``). The lateral
gain ``ky`` is our addition: linearised about the reference, ``e2'' + k2 e2' + ky u1_ref^2 e2 = 0``,
so with ``ky = 1`` the lateral error of a slow robot decays with a time constant of about
``k2 / u1_ref^2`` (44 s at 0.3 m/s); :func:`critically_damped_lateral_gain` gives the ``ky`` that
makes it critically damped at a cruise speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import as_array, positive
from heteronav.errors import InputError
from heteronav.geometry import wrap_angle


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the tracking controller, eq. 2.14.

    Parameters
    ----------
    k1_per_s : float
        Gain on the along-track error ``e1`` [1/s].
    k2_per_s : float
        Gain on the heading error ``e3`` [1/s].
    k_lateral_per_m2 : float
        Gain ``ky`` on the lateral error ``e2`` [1/m^2]; 1 is eq. 2.14 as the thesis writes it (see
        the module docstring and :func:`critically_damped_lateral_gain`).
    """

    k1_per_s: float = 2.0
    k2_per_s: float = 4.0
    k_lateral_per_m2: float = 1.0

    def __post_init__(self) -> None:
        positive("k1_per_s", self.k1_per_s)
        positive("k2_per_s", self.k2_per_s)
        positive("k_lateral_per_m2", self.k_lateral_per_m2)


def critically_damped_lateral_gain(k2_per_s: float, cruise_m_s: float) -> float:
    """The lateral gain ``ky = k2^2 / (4 v^2)`` [1/m^2] that critically damps eq. 2.14's lateral error at speed ``v``.

    Examples
    --------
    >>> round(critically_damped_lateral_gain(4.0, 0.3), 1)
    44.4
    """
    positive("k2_per_s", k2_per_s)
    positive("cruise_m_s", cruise_m_s)
    return float(k2_per_s) ** 2 / (4.0 * float(cruise_m_s) ** 2)


@dataclass(frozen=True)
class ParkingGains:
    """Gains of the parking controller, eq. 2.15.

    Parameters
    ----------
    k1_per_s : float
        Gain on the along-track error [1/s].
    k2_per_s : float
        Gain on the heading error [1/s].
    """

    k1_per_s: float = 0.5
    k2_per_s: float = 1.0

    def __post_init__(self) -> None:
        positive("k1_per_s", self.k1_per_s)
        positive("k2_per_s", self.k2_per_s)


@dataclass(frozen=True)
class PolarParkingGains:
    """Gains of the polar-coordinate parking law (Astolfi 1999; Siegwart et al., *Autonomous
    Mobile Robots*, 2nd ed., sec. 3.6.2.4), the converging alternative to eq. 2.15.

    ``v = k_rho rho``, ``omega = k_alpha alpha + k_beta beta``. Locally exponentially stable when
    ``k_rho > 0``, ``k_beta < 0`` and ``k_alpha - k_rho > 0``; Siegwart's strong condition
    ``k_alpha + 5/3 k_beta - 2/pi k_rho > 0`` keeps ``alpha`` from leaving its half-plane, so the
    robot never has to reverse its direction of travel. The defaults meet both.

    Parameters
    ----------
    k_rho_per_s : float
        Distance gain [1/s].
    k_alpha_per_s : float
        Bearing gain [1/s].
    k_beta_per_s : float
        Goal-heading gain [1/s] (negative).
    """

    k_rho_per_s: float = 0.5
    k_alpha_per_s: float = 2.0
    k_beta_per_s: float = -0.5

    def __post_init__(self) -> None:
        positive("k_rho_per_s", self.k_rho_per_s)
        if self.k_beta_per_s >= 0:
            raise InputError(f"k_beta_per_s: expected < 0, got {self.k_beta_per_s}")
        if self.k_alpha_per_s <= self.k_rho_per_s:
            raise InputError(f"k_alpha_per_s: expected > k_rho_per_s = {self.k_rho_per_s}, "
                             f"got {self.k_alpha_per_s}")


@dataclass(frozen=True)
class PurePursuitParams:
    """Pure pursuit: steer onto the arc through a look-ahead point on the path.

    Parameters
    ----------
    lookahead_m : float
        Look-ahead distance along the path [m].
    search_window_m : float
        How far ahead of the last progress point to search for the nearest path point [m].
    """

    lookahead_m: float = 0.15
    search_window_m: float = 0.5

    def __post_init__(self) -> None:
        positive("lookahead_m", self.lookahead_m)
        positive("search_window_m", self.search_window_m)


def robot_frame_error(pose, reference) -> np.ndarray:
    """Eq. 2.13: the pose error (actual minus reference) rotated into the robot frame.

    Parameters
    ----------
    pose, reference : (>=3,) array_like
        ``(x_m, y_m, heading_rad, ...)``; only the first three entries are used.

    Returns
    -------
    (3,) ndarray
        ``(e1_m, e2_m, e3_rad)``: forward, left and heading error, ``e3`` wrapped to (-pi, pi].

    Examples
    --------
    >>> np.round(robot_frame_error([1.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0]), 6).tolist()
    [0.0, -1.0, 1.570796]
    """
    p = as_array("pose", pose, (None,))
    r = as_array("reference", reference, (None,))
    ex, ey = p[0] - r[0], p[1] - r[1]
    c, s = np.cos(p[2]), np.sin(p[2])
    return np.array([c * ex + s * ey, -s * ex + c * ey, wrap_angle(p[2] - r[2])])


def tracking_control(pose, reference, gains: TrackingGains = TrackingGains()) -> tuple[float, float]:
    """Trajectory-tracking law of eq. 2.14.

    Parameters
    ----------
    pose : (3,) array_like
        Measured pose ``(x_m, y_m, heading_rad)``.
    reference : (5,) array_like
        ``(x_m, y_m, heading_rad, u1_ref_m_s, u2_ref_rad_s)``, e.g. from :meth:`Trajectory.sample`.
    gains : TrackingGains

    Returns
    -------
    v_m_s, omega_rad_s : float
        Commanded forward speed ``u1`` and yaw rate ``u2``.

    Examples
    --------
    >>> tracking_control([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.3, 0.1])  # on the reference
    (0.3, 0.1)
    """
    ref = as_array("reference", reference, (5,))
    e1, e2, e3 = robot_frame_error(pose, ref)
    u1_ref, u2_ref = ref[3], ref[4]
    sinc_e3 = np.sinc(e3 / np.pi)  # sin(e3) / e3, equal to 1 at e3 = 0
    u1 = -gains.k1_per_s * e1 + u1_ref * np.cos(e3)
    u2 = -gains.k_lateral_per_m2 * u1_ref * sinc_e3 * e2 - gains.k2_per_s * e3 + u2_ref
    return float(u1), float(u2)


def parking_control(pose, goal_pose, t_s: float, gains: ParkingGains = ParkingGains()) -> tuple[float, float]:
    """Parking law of eq. 2.15, a time-varying feedback towards a fixed goal pose.

    ``u1 = -k1 e1``, ``u2 = -k2 e3 + e2^2 sin(t)``, with the errors of eq. 2.13 taken against the
    goal. The ``e2^2 sin(t)`` term keeps the robot turning while it is beside the goal so that the
    lateral error (which a unicycle cannot remove directly) is converted into along-track error.

    This is a smooth time-varying stabiliser (of the Samson / Pomet kind), and such laws converge
    only algebraically: averaging over the ``sin(t)`` period, the lateral error obeys
    ``de2/dt ~ -c e2^5``, so ``e2 ~ t^(-1/4)``, whatever ``k1`` and ``k2`` (the ``e2^2`` term has
    no gain). From a 0.4 m sideways offset it is at 0.24 m after 600 s and 0.17 m after 3000 s
    (``tests/vehicles/test_ugv.py`` measures the exponent). Use :func:`polar_parking_control` to
    actually park.

    Parameters
    ----------
    pose : (3,) array_like
        Measured pose ``(x_m, y_m, heading_rad)``.
    goal_pose : (3,) array_like
        Parking pose ``(x_m, y_m, heading_rad)``.
    t_s : float
        Time [s] (the law is time-varying).
    gains : ParkingGains

    Returns
    -------
    v_m_s, omega_rad_s : float
    """
    e1, e2, e3 = robot_frame_error(pose, as_array("goal_pose", goal_pose, (3,)))
    return float(-gains.k1_per_s * e1), float(-gains.k2_per_s * e3 + e2 ** 2 * np.sin(t_s))


def polar_parking_control(pose, goal_pose, gains: PolarParkingGains = PolarParkingGains()) -> tuple[float, float]:
    """Polar-coordinate parking law: exponential convergence to the goal pose, also from the side.

    With the goal at ``(x_g, y_g, theta_g)``: ``rho`` is the distance to it, ``alpha`` the bearing
    of the goal from the robot's heading, and ``beta = theta_g - theta - alpha``; then
    ``v = k_rho rho`` and ``omega = k_alpha alpha + k_beta beta``. When the goal lies behind
    (``|alpha| > pi/2``) the robot drives backwards: the same law for the reversed robot
    (heading ``theta + pi`` and goal heading ``theta_g + pi``) with ``v`` negated.

    Parameters
    ----------
    pose : (3,) array_like
        Measured pose ``(x_m, y_m, heading_rad)``.
    goal_pose : (3,) array_like
        Parking pose ``(x_m, y_m, heading_rad)``.
    gains : PolarParkingGains

    Returns
    -------
    v_m_s, omega_rad_s : float

    Examples
    --------
    >>> v, w = polar_parking_control([-1.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # straight ahead
    >>> round(v, 3), round(w, 3)
    (0.5, 0.0)
    """
    p = as_array("pose", pose, (3,))
    g = as_array("goal_pose", goal_pose, (3,))
    dx, dy = g[0] - p[0], g[1] - p[1]
    rho = float(np.hypot(dx, dy))
    if rho < 1e-12:
        return 0.0, 0.0
    bearing = np.arctan2(dy, dx)
    alpha = wrap_angle(bearing - p[2])
    sign = 1.0
    if abs(alpha) > np.pi / 2:  # goal behind: drive backwards
        sign = -1.0
        alpha = wrap_angle(bearing - (p[2] + np.pi))
    beta = wrap_angle(g[2] - p[2] - alpha)
    return (float(sign * gains.k_rho_per_s * rho),
            float(gains.k_alpha_per_s * alpha + gains.k_beta_per_s * beta))


def nearest_path_index(xy_m, path_xy_m: np.ndarray, s_m: np.ndarray, start: int, window_m: float) -> int:
    """Index of the path sample nearest to ``xy_m`` among those within ``window_m`` ahead of ``start``.

    Searching forward from the last progress point keeps a self-crossing path (a figure of eight)
    from jumping to the other branch.
    """
    stop = int(np.searchsorted(s_m, s_m[start] + window_m, side="right"))
    seg = path_xy_m[start:max(stop, start + 1)]
    return start + int(np.argmin(np.sum((seg - np.asarray(xy_m)[:2]) ** 2, axis=1)))


def pure_pursuit_control(pose, path_xy_m: np.ndarray, s_m: np.ndarray, v_ref_m_s: np.ndarray,
                         progress_index: int, params: PurePursuitParams = PurePursuitParams()
                         ) -> tuple[float, float, int]:
    """Pure pursuit on a sampled path.

    Parameters
    ----------
    pose : (3,) array_like
        Measured pose ``(x_m, y_m, heading_rad)``.
    path_xy_m : (N, 2) ndarray
        Path samples [m].
    s_m : (N,) ndarray
        Arc length at each sample [m].
    v_ref_m_s : (N,) ndarray
        Reference speed at each sample [m/s]; the larger of the speeds at the nearest and at the
        look-ahead sample is commanded.
    progress_index : int
        Nearest index found at the previous step (0 at the start).
    params : PurePursuitParams

    Returns
    -------
    v_m_s, omega_rad_s : float
        Commanded twist: ``omega = v * 2 sin(alpha) / l_d`` with ``alpha`` the bearing of the
        look-ahead point in the robot frame and ``l_d`` its distance.
    progress_index : int
        The new nearest index.
    """
    p = as_array("pose", pose, (3,))
    i = nearest_path_index(p, path_xy_m, s_m, progress_index, params.search_window_m)
    j = min(int(np.searchsorted(s_m, s_m[i] + params.lookahead_m)), len(s_m) - 1)
    dx, dy = path_xy_m[j] - p[:2]
    ld = float(np.hypot(dx, dy))
    # The speed at the look-ahead point gets the robot moving from rest; the one at the nearest
    # point brings it to rest at the end (it falls as the square root of the remaining distance).
    v = float(max(v_ref_m_s[i], v_ref_m_s[j]))
    if ld < 1e-9:
        return v, 0.0, i
    alpha = np.arctan2(dy, dx) - p[2]
    # Near the end the look-ahead point approaches the robot; keep the curvature bounded.
    curvature = 2.0 * np.sin(alpha) / max(ld, params.lookahead_m)
    return v, float(v * curvature), i
