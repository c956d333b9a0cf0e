"""Fixed-rate closed-loop simulation of a UGV following a trajectory, and tracking metrics.

Each control period the controller sees the pose measurement (true pose plus optional Gaussian
noise), computes a twist command, and the command reaches the wheels after an optional delay (a
FIFO of whole control periods). The wheels saturate, slip scales the achieved twist, and the pose
is advanced by the exact arc of eq. 2.9 over the period.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from heteronav.checks import as_array, in_range, positive
from heteronav.errors import InputError
from heteronav.geometry import wrap_angle
from heteronav.vehicles.trajectory import Trajectory
from heteronav.vehicles.ugv import DiffDriveParams, apply_drive, unicycle_step
from heteronav.vehicles.ugv_control import (
    ParkingGains, PolarParkingGains, PurePursuitParams, TrackingGains, nearest_path_index, parking_control,
    polar_parking_control,
    pure_pursuit_control, tracking_control,
)

#: Look-ahead window when matching the driven track to the path for the metrics [m].
METRIC_SEARCH_WINDOW_M = 0.5

#: A run that got less than this fraction of the way along the path is reported ``incomplete``.
MIN_PROGRESS_FRACTION = 0.99


class RunStatus(str, Enum):
    """How a simulation ended."""

    OK = "ok"
    DIVERGED = "diverged"
    #: Only in :class:`TrackingMetrics`: the run ended without reaching the end of the path.
    INCOMPLETE = "incomplete"


@dataclass(frozen=True)
class UgvSimConfig:
    """Simulation settings.

    Parameters
    ----------
    rate_hz : float
        Control and integration rate [Hz].
    pose_noise_m : float
        Standard deviation of the position measurement noise, per axis [m].
    heading_noise_rad : float
        Standard deviation of the heading measurement noise [rad].
    delay_s : float
        Delay between computing a command and its reaching the wheels [s], rounded to whole
        control periods.
    extra_time_s : float
        How long to keep simulating after the trajectory ends [s].
    divergence_m : float
        The run stops with status ``diverged`` when the robot is farther than this from the
        reference [m] (the time reference for tracking, the progress point for pure pursuit).
    """

    rate_hz: float = 50.0
    pose_noise_m: float = 0.0
    heading_noise_rad: float = 0.0
    delay_s: float = 0.0
    extra_time_s: float = 2.0
    divergence_m: float = 1.0

    def __post_init__(self) -> None:
        positive("rate_hz", self.rate_hz)
        in_range("pose_noise_m", self.pose_noise_m, 0.0)
        in_range("heading_noise_rad", self.heading_noise_rad, 0.0)
        in_range("delay_s", self.delay_s, 0.0)
        in_range("extra_time_s", self.extra_time_s, 0.0)
        positive("divergence_m", self.divergence_m)


@dataclass(frozen=True)
class UgvRun:
    """Result of :func:`simulate_ugv`.

    Attributes
    ----------
    t_s : (N,) ndarray
        Sample times [s].
    pose : (N, 3) ndarray
        True poses ``(x_m, y_m, heading_rad)``, world frame; heading continuous.
    command : (N, 2) ndarray
        Twist commanded at each sample ``(v_m_s, omega_rad_s)`` (before delay and slip).
    status : RunStatus
    """

    t_s: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    status: RunStatus


@dataclass(frozen=True)
class TrackingMetrics:
    """Path-following errors of a run, measured against the path (not the time reference).

    Attributes
    ----------
    rms_cross_track_m, max_cross_track_m : float
        RMS and maximum distance from the robot to the path: to the polyline segments on either side
        of the nearest path sample ahead of its progress [m].
    rms_heading_error_rad, max_heading_error_rad : float
        Heading error against the path tangent at that sample [rad].
    final_error_m : float
        Distance from the final pose to the path's end point [m].
    final_heading_error_rad : float
        Heading error at the end, against the path's final tangent [rad].
    status : RunStatus
        The run's status, or ``incomplete`` for a run that did not diverge but whose
        ``progress_fraction`` is below ``MIN_PROGRESS_FRACTION``.
    progress_fraction : float
        Furthest arc length matched along the path, as a fraction of the path's length, in
        ``[0, 1]``. The match only advances (within ``METRIC_SEARCH_WINDOW_M`` of the previous
        one), so on a closed path a robot that stays at the start scores 0, not 1.
    """

    rms_cross_track_m: float
    max_cross_track_m: float
    rms_heading_error_rad: float
    max_heading_error_rad: float
    final_error_m: float
    final_heading_error_rad: float
    status: RunStatus
    progress_fraction: float = 1.0

    def as_dict(self) -> dict:
        """JSON-ready dict, heading errors also in degrees."""
        return {
            "rms_cross_track_m": self.rms_cross_track_m,
            "max_cross_track_m": self.max_cross_track_m,
            "rms_heading_error_deg": float(np.degrees(self.rms_heading_error_rad)),
            "max_heading_error_deg": float(np.degrees(self.max_heading_error_rad)),
            "final_error_m": self.final_error_m,
            "final_heading_error_deg": float(np.degrees(self.final_heading_error_rad)),
            "status": self.status.value,
            "progress_fraction": self.progress_fraction,
        }


Controller = TrackingGains | PurePursuitParams


def simulate_ugv(trajectory: Trajectory, controller: Controller = TrackingGains(),
                 params: DiffDriveParams = DiffDriveParams(), config: UgvSimConfig = UgvSimConfig(),
                 initial_pose=None, rng=None) -> UgvRun:
    """Drive a trajectory in closed loop.

    Parameters
    ----------
    trajectory : Trajectory
        The reference.
    controller : TrackingGains or PurePursuitParams
        Which controller to use, with its settings (eq. 2.14 or pure pursuit).
    params : DiffDriveParams
        The true robot (its slip and saturation act on the commands).
    config : UgvSimConfig
    initial_pose : (3,) array_like, optional
        Start pose; default the trajectory's first pose.
    rng : numpy.random.Generator or int, optional
        Source of measurement noise.

    Returns
    -------
    UgvRun
        With ``status`` ``diverged`` (and the samples so far) if the robot left the reference by
        more than ``config.divergence_m``.

    Raises
    ------
    InputError
        For an unknown controller type or a bad initial pose.
    """
    if not isinstance(controller, (TrackingGains, PurePursuitParams)):
        raise InputError(f"controller: expected TrackingGains or PurePursuitParams, got {type(controller).__name__}")
    rng = np.random.default_rng(rng)
    dt = 1.0 / config.rate_hz
    n = int(np.ceil((trajectory.duration_s + config.extra_time_s) / dt)) + 1
    pose = (np.array([*trajectory.xy_m[0], trajectory.heading_rad[0]]) if initial_pose is None
            else as_array("initial_pose", initial_pose, (3,)).copy())
    delay_steps = min(int(round(config.delay_s / dt)), n)  # a longer delay is the same as never acting
    queue: deque[tuple[float, float]] = deque([(0.0, 0.0)] * delay_steps)
    poses = np.empty((n, 3))
    cmds = np.empty((n, 2))
    progress = 0
    status = RunStatus.OK
    for k in range(n):
        t = k * dt
        poses[k] = pose
        ref = trajectory.sample(t)
        meas = pose.copy()
        if config.pose_noise_m > 0:
            meas[:2] += rng.normal(0.0, config.pose_noise_m, 2)
        if config.heading_noise_rad > 0:
            meas[2] += rng.normal(0.0, config.heading_noise_rad)
        if isinstance(controller, TrackingGains):
            v, w = tracking_control(meas, ref, controller)
        else:
            v, w, progress = pure_pursuit_control(meas, trajectory.xy_m, trajectory.s_m, trajectory.v_m_s,
                                                  progress, controller)
        cmds[k] = (v, w)
        queue.append((v, w))
        v_app, w_app = queue.popleft()
        # Tracking follows the time reference; pure pursuit only the path (its progress point).
        target = ref[:2] if isinstance(controller, TrackingGains) else trajectory.xy_m[progress]
        if np.hypot(*(pose[:2] - target)) > config.divergence_m or not np.all(np.isfinite(pose)):
            status = RunStatus.DIVERGED
            n = k + 1
            break
        v_real, w_real = apply_drive(v_app, w_app, params)
        pose = unicycle_step(pose, v_real, w_real, dt)
    return UgvRun(t_s=np.arange(n) * dt, pose=poses[:n], command=cmds[:n], status=status)


def simulate_parking(goal_pose, initial_pose, gains: ParkingGains | PolarParkingGains = ParkingGains(),
                     params: DiffDriveParams = DiffDriveParams(), duration_s: float = 30.0,
                     rate_hz: float = 50.0) -> UgvRun:
    """Drive to a parking pose (no noise, no delay).

    Parameters
    ----------
    goal_pose, initial_pose : (3,) array_like
        ``(x_m, y_m, heading_rad)``.
    gains : ParkingGains or PolarParkingGains
        :class:`ParkingGains` drive the law of eq. 2.15 (converges as ``t^(-1/4)`` from a sideways
        offset); :class:`PolarParkingGains` the polar-coordinate law (exponential).
    params : DiffDriveParams
    duration_s, rate_hz : float
        Length of the run [s] and control rate [Hz].

    Returns
    -------
    UgvRun
    """
    goal = as_array("goal_pose", goal_pose, (3,))
    pose = as_array("initial_pose", initial_pose, (3,)).copy()
    positive("duration_s", duration_s)
    dt = 1.0 / positive("rate_hz", rate_hz)
    n = int(np.ceil(duration_s / dt)) + 1
    poses = np.empty((n, 3))
    cmds = np.empty((n, 2))
    for k in range(n):
        poses[k] = pose
        if isinstance(gains, PolarParkingGains):
            v, w = polar_parking_control(pose, goal, gains)
        else:
            v, w = parking_control(pose, goal, k * dt, gains)
        cmds[k] = (v, w)
        pose = unicycle_step(pose, *apply_drive(v, w, params), dt)
    return UgvRun(t_s=np.arange(n) * dt, pose=poses, command=cmds, status=RunStatus.OK)


def tracking_metrics(run: UgvRun, trajectory: Trajectory) -> TrackingMetrics:
    """Cross-track, heading and final errors of a run against the trajectory's path.

    The nearest path sample is searched forward from the previous one (within
    ``METRIC_SEARCH_WINDOW_M``), so a self-crossing path is matched branch by branch. Cross-track
    error is the distance to the two polyline segments that meet at that sample. Because the match
    never moves back, the last matched sample is also the furthest one: its arc length over the
    path's length is ``progress_fraction``, and a run that did not diverge but got less than
    ``MIN_PROGRESS_FRACTION`` of the way is reported ``incomplete``.
    """
    path, s = trajectory.xy_m, trajectory.s_m
    cross = np.empty(len(run.t_s))
    head = np.empty(len(run.t_s))
    idx = 0
    for k, p in enumerate(run.pose):
        idx = nearest_path_index(p, path, s, idx, METRIC_SEARCH_WINDOW_M)
        j = min(idx, len(path) - 2)
        seg = path[j + 1] - path[j]
        d = p[:2] - path[j]
        # Distance to the segment starting at the nearest sample (or ending there).
        a = np.clip(np.dot(d, seg) / np.dot(seg, seg), 0.0, 1.0)
        dist_fwd = np.hypot(*(d - a * seg))
        if j > 0:
            seg_b = path[j] - path[j - 1]
            d_b = p[:2] - path[j - 1]
            b = np.clip(np.dot(d_b, seg_b) / np.dot(seg_b, seg_b), 0.0, 1.0)
            dist_fwd = min(dist_fwd, np.hypot(*(d_b - b * seg_b)))
        cross[k] = dist_fwd
        head[k] = abs(wrap_angle(p[2] - trajectory.heading_rad[idx]))
    final = run.pose[-1]
    progress = float(s[idx] / s[-1]) if s[-1] > 0 else 1.0
    status = run.status
    if status is RunStatus.OK and progress < MIN_PROGRESS_FRACTION:
        status = RunStatus.INCOMPLETE
    return TrackingMetrics(
        rms_cross_track_m=float(np.sqrt(np.mean(cross ** 2))),
        max_cross_track_m=float(np.max(cross)),
        rms_heading_error_rad=float(np.sqrt(np.mean(head ** 2))),
        max_heading_error_rad=float(np.max(head)),
        final_error_m=float(np.hypot(*(final[:2] - path[-1]))),
        final_heading_error_rad=float(abs(wrap_angle(final[2] - trajectory.heading_rad[-1]))),
        status=status,
        progress_fraction=progress,
    )
