"""Time-parameterise a planned path into a UGV trajectory.

A path is an ``(N, 2)`` array of waypoints in world metres (ENU x, y). It is resampled at a fixed
arc-length spacing, its curvature is estimated from the heading change between samples, and a speed
profile is chosen that respects

* ``v <= v_max``,
* ``|omega| = |kappa| v <= omega_max`` (curvature-limited speed),
* ``|kappa| v**2 <= a_lat_max`` (lateral acceleration),
* ``|dv/dt| <= a_max`` (forward/backward passes over arc length),

starting and ending at rest. Heading steps at polyline vertices are spread over a short arc
(``turn_smoothing_m``), so a sharp corner is driven slowly, turning at about ``omega_max``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import as_array, finite, in_range, positive
from heteronav.errors import InputError

#: Default arc-length spacing of trajectory samples [m].
DEFAULT_SPACING_M = 0.01
#: Most samples a resampled path may have (bounds memory: a waypoint at 1e12 m is an error).
MAX_PATH_SAMPLES = 10_000_000
#: Arc length over which heading steps at polyline vertices are spread [m].
DEFAULT_TURN_SMOOTHING_M = 0.05
#: Floor on the speed while integrating time over a sample [m/s] (avoids 0/0 at rest ends).
MIN_INTEGRATION_SPEED_M_S = 1e-3


@dataclass(frozen=True)
class SpeedLimits:
    """Limits for time parameterisation.

    Parameters
    ----------
    v_max_m_s : float
        Top forward speed [m/s].
    a_max_m_s2 : float
        Forward acceleration and deceleration limit [m/s^2].
    omega_max_rad_s : float
        Yaw-rate limit [rad/s].
    a_lat_max_m_s2 : float
        Lateral (centripetal) acceleration limit [m/s^2].
    """

    v_max_m_s: float = 0.3
    a_max_m_s2: float = 0.5
    omega_max_rad_s: float = 1.5
    a_lat_max_m_s2: float = 1.0

    def __post_init__(self) -> None:
        for name in ("v_max_m_s", "a_max_m_s2", "omega_max_rad_s", "a_lat_max_m_s2"):
            positive(name, getattr(self, name))


@dataclass(frozen=True)
class Trajectory:
    """A time-parameterised reference for a differential-drive robot.

    All arrays have length ``N`` and are indexed by sample.

    Attributes
    ----------
    t_s : (N,) ndarray
        Time [s], starting at 0, strictly increasing.
    xy_m : (N, 2) ndarray
        Reference position, world frame [m].
    heading_rad : (N,) ndarray
        Reference heading (continuous, not wrapped) [rad].
    v_m_s : (N,) ndarray
        Reference forward speed ``u1_ref`` [m/s].
    omega_rad_s : (N,) ndarray
        Reference yaw rate ``u2_ref`` [rad/s].
    s_m : (N,) ndarray
        Arc length along the path [m].
    """

    t_s: np.ndarray
    xy_m: np.ndarray
    heading_rad: np.ndarray
    v_m_s: np.ndarray
    omega_rad_s: np.ndarray
    s_m: np.ndarray

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return float(self.t_s[-1])

    @property
    def length_m(self) -> float:
        """Path length [m]."""
        return float(self.s_m[-1])

    def sample(self, t_s: float) -> np.ndarray:
        """Reference at time ``t_s`` (clamped to the ends), linearly interpolated.

        Returns
        -------
        (5,) ndarray
            ``(x_m, y_m, heading_rad, v_m_s, omega_rad_s)``. After the end the reference stays at
            the last pose with zero speed.
        """
        t = float(np.clip(t_s, 0.0, self.t_s[-1]))
        i = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2))
        a = (t - self.t_s[i]) / (self.t_s[i + 1] - self.t_s[i])
        out = np.empty(5)
        out[0:2] = (1 - a) * self.xy_m[i] + a * self.xy_m[i + 1]
        out[2] = (1 - a) * self.heading_rad[i] + a * self.heading_rad[i + 1]
        out[3] = (1 - a) * self.v_m_s[i] + a * self.v_m_s[i + 1]
        out[4] = (1 - a) * self.omega_rad_s[i] + a * self.omega_rad_s[i + 1]
        if t_s >= self.t_s[-1]:
            out[3] = out[4] = 0.0
        return out


def resample_path(path_xy_m, spacing_m: float = DEFAULT_SPACING_M) -> np.ndarray:
    """Resample a polyline at (nearly) uniform arc-length spacing, keeping its end points.

    Parameters
    ----------
    path_xy_m : (N, 2) array_like
        Waypoints [m], N >= 2. Repeated consecutive points are dropped.
    spacing_m : float
        Target spacing [m].

    Returns
    -------
    (M, 2) ndarray
    """
    pts = finite("path_xy_m", as_array("path_xy_m", path_xy_m, (None, 2)))
    positive("spacing_m", spacing_m)
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12]
    pts = pts[keep]
    if len(pts) < 2:
        raise InputError("path_xy_m: expected at least 2 distinct waypoints")
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    n_samples = float(np.sum(np.ceil(seg / spacing_m)))
    if not n_samples <= MAX_PATH_SAMPLES:
        raise InputError(f"path_xy_m: the path is {seg.sum():.4g} m long; at {spacing_m:g} m spacing that is "
                         f"{n_samples:.3g} samples, over the limit of {MAX_PATH_SAMPLES}")
    # Split every segment into equal parts no longer than ``spacing_m``: vertices are kept (corners
    # are not cut) and no two samples are closer than half a spacing unless the segment is shorter.
    parts = np.maximum(np.ceil(seg / spacing_m).astype(int), 1)
    out = [pts[i] + (pts[i + 1] - pts[i]) * (np.arange(m) / m)[:, None] for i, m in enumerate(parts)]
    return np.vstack([*out, pts[-1:]])


def time_parameterise(path_xy_m, limits: SpeedLimits = SpeedLimits(),
                      spacing_m: float = DEFAULT_SPACING_M,
                      turn_smoothing_m: float = DEFAULT_TURN_SMOOTHING_M) -> Trajectory:
    """Turn a path into a trajectory that respects speed, acceleration and turn-rate limits.

    Parameters
    ----------
    path_xy_m : (N, 2) array_like
        Waypoints in world metres, N >= 2.
    limits : SpeedLimits
    spacing_m : float
        Arc-length spacing of the trajectory samples [m].
    turn_smoothing_m : float
        Arc length over which the heading is averaged [m]; 0 keeps the raw polyline turns.

    Returns
    -------
    Trajectory
        Starts and ends at rest. Its heading is the path tangent, its yaw rate ``kappa v``.

    Raises
    ------
    InputError
        For a path of the wrong shape, with NaN, or with fewer than 2 distinct points.

    Examples
    --------
    >>> traj = time_parameterise([[0.0, 0.0], [1.0, 0.0]], SpeedLimits(v_max_m_s=0.5, a_max_m_s2=0.5))
    >>> round(traj.duration_s, 2)  # 1 s accelerating, 1 s at 0.5 m/s, 1 s braking
    3.0
    """
    pts = resample_path(path_xy_m, spacing_m)
    in_range("turn_smoothing_m", turn_smoothing_m, 0.0)
    d = np.diff(pts, axis=0)
    ds = np.linalg.norm(d, axis=1)
    s = np.r_[0.0, np.cumsum(ds)]
    seg_heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    # Heading at samples: segment heading, with vertices at the mean of the two adjacent segments.
    heading = np.r_[seg_heading[0], 0.5 * (seg_heading[:-1] + seg_heading[1:]), seg_heading[-1]]
    # A polyline turns in steps at its vertices; spread each step over ``turn_smoothing_m`` of arc
    # (a moving average, which keeps the total turn) so that curvature and yaw rate stay finite.
    width = max(int(round(turn_smoothing_m / spacing_m)) | 1, 1)
    if width > 1:
        pad = width // 2
        padded = np.r_[np.full(pad, heading[0]), heading, np.full(pad, heading[-1])]
        heading = np.convolve(padded, np.ones(width) / width, mode="valid")
    kappa = np.gradient(heading, s)
    ak = np.abs(kappa)
    with np.errstate(divide="ignore"):
        v_lim = np.minimum.reduce([
            np.full_like(ak, limits.v_max_m_s),
            np.where(ak > 0, limits.omega_max_rad_s / ak, np.inf),
            np.where(ak > 0, np.sqrt(limits.a_lat_max_m_s2 / ak), np.inf),
        ])
    v_lim[0] = v_lim[-1] = 0.0
    v = v_lim.copy()
    for i in range(1, len(v)):  # forward pass: acceleration
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2.0 * limits.a_max_m_s2 * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):  # backward pass: braking
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2.0 * limits.a_max_m_s2 * ds[i]))
    # Time over each sample interval with the mean speed (exact for constant acceleration).
    v_mean = np.maximum(0.5 * (v[:-1] + v[1:]), MIN_INTEGRATION_SPEED_M_S)
    t = np.r_[0.0, np.cumsum(ds / v_mean)]
    omega = kappa * v
    return Trajectory(t_s=t, xy_m=pts, heading_rad=heading, v_m_s=v, omega_rad_s=omega, s_m=s)


def figure_eight_path(width_m: float = 2.0, height_m: float = 1.0, n_points: int = 400) -> np.ndarray:
    """A figure-of-eight (lemniscate of Gerono) starting and ending at the origin.

    ``x = (w/2) sin(u)``, ``y = (h/2) sin(u) cos(u)``, ``u`` in [0, 2 pi]. Minimum radius of
    curvature for the defaults is about 0.25 m.

    Returns
    -------
    (n_points, 2) ndarray
        Waypoints [m].
    """
    positive("width_m", width_m)
    positive("height_m", height_m)
    if n_points < 8:
        raise InputError(f"n_points: expected at least 8, got {n_points}")
    u = np.linspace(0.0, 2.0 * np.pi, n_points)
    return np.column_stack([0.5 * width_m * np.sin(u), 0.5 * height_m * np.sin(u) * np.cos(u)])
