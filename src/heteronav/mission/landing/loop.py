"""Vision-based landing of the quadrotor on the moving UGV, simulated in closed loop (thesis 4.3).

Each control period (``control_rate_hz``, 500 Hz by default) the quadrotor model
(:mod:`heteronav.vehicles.quadrotor`, RK4) is flown by the cascaded PID
(:class:`heteronav.vehicles.control.CascadedPid`) on the UAV's own navigation estimate. At the
camera's frame rate the simulator renders the true downward view from the true pose, the marker
is detected, and eq. 4.33's image error becomes a measurement of the marker in the navigation
frame (:mod:`~heteronav.mission.landing.measurement`). The unicycle EKF (:mod:`~heteronav.estimation.ekf`)
filters the detections and predicts through dropouts; the state machine
(:mod:`~heteronav.mission.landing.fsm`) decides the height. The horizontal set point is the
predicted marker, shifted by the PID's own velocity and acceleration gains so that the loop tracks
a moving target without lag::

    r_xy = p_marker + (k_d / k_p) v_marker + a_marker / k_p

which turns the PID's ``k_p (r - p) - k_d v`` into ``k_p (p_marker - p) + k_d (v_marker - v) +
a_marker``. The vertical set point is the estimated marker height plus the state machine's height,
with the same rate feed-forward.

The UAV's navigation estimate is GNSS-free odometry: the true state plus a drifting position
error (a random walk in velocity) and an attitude bias with white noise. The marker is measured
through that estimate, so the common drift cancels in the relative control.

The run ends at touchdown (the UAV's underside reaches the roof or the ground), at
``max_time_s``, or when the model diverges; each is a :class:`LandingStatus`, never an exception.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from enum import Enum

import numpy as np

from heteronav.checks import as_array, finite, in_range, positive
from heteronav.errors import InputError
from heteronav.geometry import world_from_nadir_camera
from heteronav.estimation.ekf import OMEGA, PZ, V, EkfConfig, UnicycleEkf, target_kinematics
from heteronav.mission.landing.guidance import fuse_marker_fix, height_setpoint, lead_setpoint, spiral_setpoint
from heteronav.mission.landing.fsm import STATE_CODES, FlightState, FsmConfig, FsmInputs, LandingFsm, Transition
from heteronav.mission.landing.measurement import (
    LandingCameraConfig, detection_downscale, marker_measurement, predict_roi,
)
from heteronav.progress import ProgressHook
from heteronav.vehicles.control.pid import CascadedPid, CascadedPidGains, PidAxisGains
from heteronav.vehicles.quadrotor import MAX_TILT_RAD, QuadrotorParams, _diverged, _rk4_step, hover_state
from heteronav.vehicles.trajectory import Trajectory
from heteronav.vehicles.ugv_sim import UgvRun

#: Outer-loop gains for the landing: natural frequency 4 rad/s, critically damped, no x-y integrator
#: (the set point's feed-forward removes the lag on a moving target; an integrator would wind up
#: on the feed-forward offset). The inner loops are the vehicles' defaults (about 20 rad/s).
LANDING_GAINS = CascadedPidGains(
    x=PidAxisGains(kp=16.0, ki=0.0, kd=8.0),
    y=PidAxisGains(kp=16.0, ki=0.0, kd=8.0),
    z=PidAxisGains(kp=16.0, ki=1.0, kd=8.0),
)
#: Side of the roof marker the landing's defaults are tuned for: the lab UGV's [m].
REFERENCE_MARKER_SIZE_M = 0.16
#: DJI Tello battery: about 13 min of hover per charge [fraction per s].
TELLO_DRAIN_PER_S = 1.0 / (13 * 60)
#: DJI Tello footprint without guards: 98 mm x 92.5 mm (half-sizes, body x and y) [m].
TELLO_HALF_SIZE_M = (0.049, 0.046)

#: Columns of :attr:`LandingResult.log`.
LOG_COLUMNS = (
    "t_s", "uav_x_m", "uav_y_m", "uav_z_m", "uav_roll_rad", "uav_pitch_rad", "uav_yaw_rad",
    "ugv_x_m", "ugv_y_m", "ugv_yaw_rad", "roof_z_m",
    "est_x_m", "est_y_m", "est_z_m", "est_heading_rad", "est_speed_m_s", "est_yaw_rate_rad_s",
    "state", "detection_age_s", "battery", "height_ref_m",
)
COL = {name: i for i, name in enumerate(LOG_COLUMNS)}


@dataclass(frozen=True)
class NavNoiseConfig:
    """Error of the UAV's own navigation estimate (visual-inertial odometry, no GNSS).

    Parameters
    ----------
    drift_accel_sigma : float
        Velocity random walk of the position error [m/s per sqrt(s)]; 0.003 gives about 1 cm of
        drift after 10 s.
    attitude_bias_sigma_rad : float
        Per-run constant attitude bias, each axis (IMU misalignment) [rad].
    attitude_noise_sigma_rad : float
        White attitude noise per control period [rad].
    """

    drift_accel_sigma: float = 0.003
    attitude_bias_sigma_rad: float = float(np.radians(0.3))
    attitude_noise_sigma_rad: float = float(np.radians(0.05))

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            in_range(name, value, 0.0)


@dataclass(frozen=True)
class BatteryConfig:
    """Battery model: ``fraction(t) = start_fraction - drain_per_s t``.

    Parameters
    ----------
    start_fraction : float
        Charge at the start of the landing, 0-1. The default is just under the state machine's
        ``battery_low_fraction`` (0.2): the UAV returns from the survey low on charge and lands on
        the platform even if it moves.
    drain_per_s : float
        Fraction used per second (Tello: 13 min per charge).
    """

    start_fraction: float = 0.19
    drain_per_s: float = TELLO_DRAIN_PER_S

    def __post_init__(self) -> None:
        in_range("start_fraction", self.start_fraction, 0.0, 1.0)
        in_range("drain_per_s", self.drain_per_s, 0.0)


@dataclass(frozen=True)
class TouchdownConfig:
    """When a touchdown counts as a landing.

    Parameters
    ----------
    uav_half_size_m : (float, float)
        Half the UAV's footprint along its body x and y [m]. The whole footprint must lie on the
        roof (checked with the footprint's bounding circle).
    bottom_offset_m : float
        From the UAV's centre of mass down to its underside [m].
    max_vertical_speed_m_s : float
        Largest relative sink speed at contact [m/s].
    max_horizontal_speed_m_s : float
        Largest horizontal speed relative to the roof at contact [m/s].
    max_tilt_rad : float
        Largest roll or pitch at contact [rad].
    """

    uav_half_size_m: tuple[float, float] = TELLO_HALF_SIZE_M
    bottom_offset_m: float = 0.02
    max_vertical_speed_m_s: float = 1.0
    max_horizontal_speed_m_s: float = 0.5
    max_tilt_rad: float = float(np.radians(20.0))

    def __post_init__(self) -> None:
        for name in ("bottom_offset_m", "max_vertical_speed_m_s", "max_horizontal_speed_m_s", "max_tilt_rad"):
            positive(name, getattr(self, name))
        for v in self.uav_half_size_m:
            positive("uav_half_size_m", v)

    @property
    def radius_m(self) -> float:
        """Bounding-circle radius of the footprint [m]."""
        return float(np.hypot(*self.uav_half_size_m))


@dataclass(frozen=True)
class LandingConfig:
    """Everything a landing run depends on besides the scene, the UGV's motion and the seed.

    Parameters
    ----------
    fsm : FsmConfig
    ekf : EkfConfig
    camera : LandingCameraConfig
    gains : CascadedPidGains
    params : QuadrotorParams
        The true quadrotor (the controller uses the same model).
    nav : NavNoiseConfig
    battery : BatteryConfig
    touchdown : TouchdownConfig
    control_rate_hz : float
        Controller and RK4 rate [Hz].
    max_time_s : float
        Give up (status ``timeout``) after this long [s].
    log_rate_hz : float
        Rate of :attr:`LandingResult.log` [Hz].
    occlusions_s : tuple of (float, float)
        Intervals ``[t0, t1)`` [s] during which no frame arrives (scripted marker loss).
    search_follow_s : float
        In search, fly to the filter's prediction for this long after the last detection [s];
        then fly an expanding spiral around where the prediction stood.
    spiral_pitch_m : float
        Radial gain of the search spiral per turn [m].
    spiral_speed_m_s : float
        Ground speed along the spiral [m/s].
    """

    fsm: FsmConfig = field(default_factory=FsmConfig)
    ekf: EkfConfig = field(default_factory=EkfConfig)
    camera: LandingCameraConfig = field(default_factory=LandingCameraConfig)
    gains: CascadedPidGains = LANDING_GAINS
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    nav: NavNoiseConfig = field(default_factory=NavNoiseConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    touchdown: TouchdownConfig = field(default_factory=TouchdownConfig)
    control_rate_hz: float = 500.0
    max_time_s: float = 40.0
    log_rate_hz: float = 50.0
    occlusions_s: tuple[tuple[float, float], ...] = ()
    search_follow_s: float = 2.0
    spiral_pitch_m: float = 0.4
    spiral_speed_m_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("control_rate_hz", "max_time_s", "log_rate_hz", "search_follow_s", "spiral_pitch_m",
                     "spiral_speed_m_s"):
            positive(name, getattr(self, name))
        if self.camera.frame_rate_hz > self.control_rate_hz:
            raise InputError("camera.frame_rate_hz: expected at most control_rate_hz")
        for iv in self.occlusions_s:
            if len(iv) != 2 or not iv[0] < iv[1]:
                raise InputError(f"occlusions_s: expected (t0, t1) pairs with t0 < t1, got {iv!r}")

    def scaled_to_marker(self, marker_size_m: float) -> LandingConfig:
        """This configuration for a roof marker of side ``marker_size_m`` [m].

        The defaults are tuned for the lab's marker (:data:`REFERENCE_MARKER_SIZE_M`). A marker
        ``k`` times larger is seen from ``k`` times higher at the same size in pixels, so every
        length scales by ``k``: the state machine's heights, error thresholds and speed thresholds,
        the filter's position noise and acceleration spread, the search spiral, the lowest render
        height and the time limit. The descent rate scales by at most 2; the final land and climb
        rates stay as they are, since the touchdown's sink-speed limit belongs to the drone, not
        to the marker. The vehicle, its gains and the camera stay the same. ``k = 1`` returns this
        configuration.

        Parameters
        ----------
        marker_size_m : float
            Side of the UGV's roof marker [m].

        Returns
        -------
        LandingConfig
        """
        k = positive("marker_size_m", marker_size_m) / REFERENCE_MARKER_SIZE_M
        if k == 1.0:
            return self
        f, e = self.fsm, self.ekf
        lengths = ("search_height_m", "track_height_m", "safety_height_m", "marker_visible_height_m",
                   "stable_error_m", "stable_rel_speed_m_s", "max_ekf_std_m", "abort_error_m", "land_error_m",
                   "land_rel_speed_m_s", "stationary_speed_m_s")
        fsm = replace(f, descend_rate_m_s=f.descend_rate_m_s * min(k, 2.0),
                      **{name: getattr(f, name) * k for name in lengths})
        ekf = replace(e, **{name: getattr(e, name) * k for name in ("accel_sigma_m_s2", "position_sigma_m",
                                                                   "height_sigma_m", "init_speed_sigma_m_s")})
        camera = replace(self.camera, min_render_height_m=self.camera.min_render_height_m * k)
        return replace(self, fsm=fsm, ekf=ekf, camera=camera, max_time_s=self.max_time_s * k,
                       spiral_pitch_m=self.spiral_pitch_m * k, spiral_speed_m_s=self.spiral_speed_m_s * k)


class LandingStatus(str, Enum):
    """How a landing run ended."""

    LANDED = "landed"        # on the roof, whole footprint, within speed and tilt limits
    HARD = "hard"            # on the roof, but too fast or too tilted
    MISSED = "missed"        # touched the roof's edge or the ground
    TIMEOUT = "timeout"      # no touchdown within max_time_s
    DIVERGED = "diverged"    # the quadrotor model left its valid range


@dataclass(frozen=True)
class UgvMotion:
    """The UGV's true motion: poses sampled in time, interpolated linearly, held after the end.

    Attributes
    ----------
    t_s : (N,) ndarray
        Strictly increasing times [s], from 0.
    pose : (N, 3) ndarray
        ``(x_m, y_m, heading_rad)``, world ENU; heading continuous.
    """

    t_s: np.ndarray
    pose: np.ndarray

    def __post_init__(self) -> None:
        t = finite("t_s", as_array("t_s", self.t_s, (None,)))
        p = finite("pose", as_array("pose", self.pose, (len(t), 3)))
        if len(t) < 2 or np.any(np.diff(t) <= 0):
            raise InputError("t_s: expected at least 2 strictly increasing times")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "pose", p)

    @classmethod
    def from_trajectory(cls, trajectory: Trajectory) -> "UgvMotion":
        """The reference motion of a :class:`~heteronav.vehicles.trajectory.Trajectory`."""
        return cls(trajectory.t_s, np.column_stack([trajectory.xy_m, trajectory.heading_rad]))

    @classmethod
    def from_run(cls, run: UgvRun) -> "UgvMotion":
        """The driven track of a :class:`~heteronav.vehicles.ugv_sim.UgvRun`."""
        return cls(run.t_s, run.pose)

    @classmethod
    def stationary(cls, pose, duration_s: float = 1.0) -> "UgvMotion":
        """A UGV parked at ``pose`` ``(x_m, y_m, heading_rad)``."""
        p = as_array("pose", pose, (3,))
        return cls(np.array([0.0, positive("duration_s", duration_s)]), np.vstack([p, p]))

    @classmethod
    def coerce(cls, motion) -> "UgvMotion":
        """Accept a UgvMotion, a Trajectory or a UgvRun."""
        if isinstance(motion, UgvMotion):
            return motion
        if isinstance(motion, Trajectory):
            return cls.from_trajectory(motion)
        if isinstance(motion, UgvRun):
            return cls.from_run(motion)
        raise InputError(f"ugv_motion: expected a UgvMotion, Trajectory or UgvRun, got {type(motion).__name__}")

    def pose_at(self, t_s: float) -> np.ndarray:
        """Pose at ``t_s`` (clamped to the ends), (3,)."""
        t = min(max(t_s, self.t_s[0]), self.t_s[-1])
        i = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2))
        a = (t - self.t_s[i]) / (self.t_s[i + 1] - self.t_s[i])
        return (1.0 - a) * self.pose[i] + a * self.pose[i + 1]

    def velocity_at(self, t_s: float) -> np.ndarray:
        """Planar velocity (2,) [m/s] at ``t_s``; zero after the end."""
        if t_s >= self.t_s[-1]:
            return np.zeros(2)
        i = int(np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, len(self.t_s) - 2))
        return (self.pose[i + 1, :2] - self.pose[i, :2]) / (self.t_s[i + 1] - self.t_s[i])


@dataclass(frozen=True)
class LandingResult:
    """Outcome of :func:`simulate_landing`.

    Attributes
    ----------
    success : bool
        ``status == landed``.
    status : LandingStatus
    reason : str
        One line: why it ended.
    error_m : float
        Horizontal distance between the marker centre and the UAV's touchdown point (its centre)
        [m]; NaN without a touchdown.
    time_s : float
        Time of touchdown, or of the end of the run [s].
    touchdown_uav_xy_m, touchdown_marker_xy_m : (2,) ndarray
        World positions at contact [m] (NaN without a touchdown).
    sink_speed_m_s, slide_speed_m_s : float
        Vertical and horizontal speed relative to the roof at contact [m/s].
    ugv_speed_m_s : float
        The UGV's true speed at contact [m/s].
    aborts : int
        Times the state machine aborted a descent.
    frames, detections, rejected : int
        Frames captured, marker detections, detections the filter gated out.
    pixels_rendered : int
        Pixels ray-cast over the run.
    runtime_s : float
        Wall-clock time of the simulation [s].
    log : (N, len(LOG_COLUMNS)) ndarray
        State log at ``log_rate_hz``; columns :data:`LOG_COLUMNS` (state as the index in
        :data:`~heteronav.mission.landing.fsm.STATE_CODES`).
    transitions : tuple of Transition
    """

    success: bool
    status: LandingStatus
    reason: str
    error_m: float
    time_s: float
    touchdown_uav_xy_m: np.ndarray
    touchdown_marker_xy_m: np.ndarray
    sink_speed_m_s: float
    slide_speed_m_s: float
    ugv_speed_m_s: float
    aborts: int
    frames: int
    detections: int
    rejected: int
    pixels_rendered: int
    runtime_s: float
    log: np.ndarray
    transitions: tuple[Transition, ...]

    def column(self, name: str) -> np.ndarray:
        """One log column by name, (N,)."""
        if name not in COL:
            raise InputError(f"name: unknown log column {name!r}; one of {', '.join(LOG_COLUMNS)}")
        return self.log[:, COL[name]]

    def summary(self) -> dict:
        """JSON-ready scalars (no log)."""
        return {
            "success": self.success, "status": self.status.value, "reason": self.reason,
            "error_m": None if not math.isfinite(self.error_m) else self.error_m, "time_s": self.time_s,
            "sink_speed_m_s": self.sink_speed_m_s, "slide_speed_m_s": self.slide_speed_m_s,
            "ugv_speed_at_touchdown_m_s": self.ugv_speed_m_s, "aborts": self.aborts, "frames": self.frames,
            "detections": self.detections, "rejected": self.rejected, "pixels_rendered": self.pixels_rendered,
            "runtime_s": self.runtime_s,
            "transitions": [{"t_s": tr.t_s, "from": tr.source.value, "to": tr.target.value, "reason": tr.reason}
                            for tr in self.transitions],
        }


def _in_roof(d_xy: np.ndarray, yaw: float, half_l: float, half_w: float) -> bool:
    c, s = math.cos(yaw), math.sin(yaw)
    fwd = d_xy[0] * c + d_xy[1] * s
    left = -d_xy[0] * s + d_xy[1] * c
    return abs(fwd) <= half_l and abs(left) <= half_w


def _occluded(t: float, intervals) -> bool:
    return any(a <= t < b for a, b in intervals)


def fly_landing(world, ugv_motion, uav_start_xyz, rng=None, config: LandingConfig = LandingConfig(),
                uav_start_yaw_rad: float = 0.0, progress: ProgressHook | None = None) -> LandingResult:
    """Fly one vision-based landing on the (possibly moving) UGV, in whatever world ``world`` is.

    The loop sees the world only through three members, so the same loop serves the simulator
    (:class:`heteronav.mission.landing.world.SimLandingWorld`) and a robot link:

    - ``world.ugv_spec``: the UGV's body and marker (``length_m``, ``width_m``, ``height_m``,
      ``marker_id``, ``marker_size_m``);
    - ``world.ground(x, y) -> float``: ground height under a point [m, world];
    - ``world.observe(camera, world_from_camera, ugv_pose, roi, rng, downscale, camera_config)``
      ``-> (MarkerObservation or None, pixels)``: one camera frame from the UAV's true pose.

    Parameters
    ----------
    world : object
        See above.
    ugv_motion : UgvMotion, Trajectory or UgvRun
        The UGV's true motion from ``t = 0``; it stays at its last pose after the end.
    uav_start_xyz : (3,) array_like
        The UAV's start position, hovering [m, world ENU].
    rng : numpy.random.Generator or int, optional
        Source of every random draw (image noise, dropouts, navigation errors).
    config : LandingConfig
    uav_start_yaw_rad : float
        The UAV's heading, held through the landing [rad].
    progress : ProgressHook, optional
        Called with the simulated time in whole seconds.

    Returns
    -------
    LandingResult

    Raises
    ------
    InputError
        For a bad start position (not finite, or not above the ground) or a bad motion.
    """
    if not isinstance(config, LandingConfig):
        raise InputError(f"config: expected a LandingConfig, got {type(config).__name__}")
    motion = UgvMotion.coerce(ugv_motion)
    start = finite("uav_start_xyz", as_array("uav_start_xyz", uav_start_xyz, (3,)))
    yaw0 = in_range("uav_start_yaw_rad", uav_start_yaw_rad, -4 * np.pi, 4 * np.pi)
    ground = world.ground
    spec = world.ugv_spec
    if start[2] <= ground(start[0], start[1]) + spec.height_m + config.fsm.safety_height_m:
        raise InputError(f"uav_start_xyz: z = {start[2]:.3f} m must be above the UGV roof plus the safety height")
    rng = np.random.default_rng(rng)
    wall0 = time.perf_counter()

    c, fc, tc = config, config.fsm, config.touchdown
    params = c.params
    dt = 1.0 / c.control_rate_hz
    n_steps = int(math.ceil(c.max_time_s / dt))
    frame_period = 1.0 / c.camera.frame_rate_hz
    log_every = max(int(round(c.control_rate_hz / c.log_rate_hz)), 1)
    camera = c.camera.camera()
    packed = params.packed()
    pid = CascadedPid(params, c.gains, dt)
    ekf = UnicycleEkf(c.ekf)
    fsm = LandingFsm(fc)
    kx = c.gains.x.kd / c.gains.x.kp
    ky = c.gains.y.kd / c.gains.y.kp
    kz = c.gains.z.kd / c.gains.z.kp

    x = hover_state(params, start, yaw0)
    att_bias = rng.normal(0.0, c.nav.attitude_bias_sigma_rad, 3)
    drift_p, drift_v = np.zeros(3), np.zeros(3)
    meas = x.copy()
    pid.reset(meas)
    marker_z_prior = spec.height_m  # the UAV knows the UGV's height above the take-off ground (z = 0)
    h_ref = start[2] - marker_z_prior
    anchor = start[:2].copy()
    pending: deque = deque()
    last_det = -math.inf
    frames = detections = rejected = pixels = 0
    next_frame = 0.0
    log_rows: list[np.ndarray] = []
    status, reason = LandingStatus.TIMEOUT, f"no touchdown within {c.max_time_s:g} s"
    td_uav = td_marker = np.full(2, np.nan)
    error = sink = slide = ugv_speed = math.nan
    t = 0.0
    spiral_t0 = None
    half_l, half_w = spec.length_m / 2, spec.width_m / 2
    last_second = -1

    for k in range(n_steps + 1):
        t = k * dt
        ugv_pose = motion.pose_at(t)
        roof_z = ground(ugv_pose[0], ugv_pose[1]) + spec.height_m
        # --- navigation estimate (odometry) ---
        drift_v += rng.normal(0.0, c.nav.drift_accel_sigma * math.sqrt(dt), 3)
        drift_p += drift_v * dt
        meas = x.copy()
        meas[0:3] += drift_p
        meas[3:6] += drift_v
        meas[6:9] += att_bias + rng.normal(0.0, c.nav.attitude_noise_sigma_rad, 3)
        # --- camera frame ---
        if t >= next_frame - 1e-12:
            next_frame += frame_period
            frames += 1
            dropped = rng.random() < c.camera.dropout_prob
            if not dropped and not _occluded(t, c.occlusions_s) and x[2] - roof_z > c.camera.min_render_height_m:
                wfc_true = world_from_nadir_camera(x[0:3], x[6], x[7], x[8])
                wfc_nav = world_from_nadir_camera(meas[0:3], meas[6], meas[7], meas[8])
                roi = None
                if c.camera.roi and ekf.initialized and t - last_det <= c.camera.roi_max_age_s:
                    s_pred = ekf.extrapolate(t)
                    roi = predict_roi(camera, wfc_nav, s_pred[:3], ekf.position_std_m, spec, c.camera)
                depth_pred = meas[2] - (ekf.state[PZ] if ekf.initialized else marker_z_prior)
                try:
                    obs, npx = world.observe(camera, wfc_true, ugv_pose, roi, rng,
                                             detection_downscale(camera, spec, depth_pred), c.camera)
                except InputError:  # the camera is at the UGV's roof: nothing to render
                    obs, npx = None, 0
                pixels += npx
                if obs is not None:
                    detections += 1
                    z, R = marker_measurement(obs, camera, wfc_nav)
                    pending.append((t + c.camera.latency_s, t, z, R))
        while pending and pending[0][0] <= t + 1e-12:
            _, t_cap, z, R = pending.popleft()
            if fuse_marker_fix(ekf, t_cap, z, R):
                last_det = t_cap
            else:
                rejected += 1
        # --- state machine ---
        if ekf.initialized:
            s_now = ekf.extrapolate(t)
            p_m, v_m, a_m = target_kinematics(s_now)
            marker_z = s_now[PZ]
            err = math.hypot(meas[0] - p_m[0], meas[1] - p_m[1])
            rel = math.hypot(meas[3] - v_m[0], meas[4] - v_m[1])
            fin = FsmInputs(t, meas[2] - marker_z, t - last_det, err, rel, abs(s_now[V]), abs(s_now[OMEGA]),
                            ekf.position_std_m, c.battery.start_fraction - c.battery.drain_per_s * t)
        else:
            marker_z = marker_z_prior
            fin = FsmInputs(t, meas[2] - marker_z, math.inf, math.nan, math.nan, math.nan, math.nan, math.inf,
                            c.battery.start_fraction - c.battery.drain_per_s * t)
        out = fsm.step(fin)
        h_ref, h_rate = height_setpoint(h_ref, out, dt, fc.safety_height_m)
        # --- horizontal set point ---
        if out.state is FlightState.SEARCH or not ekf.initialized:
            if ekf.initialized and t - last_det <= c.search_follow_s:
                anchor = p_m[:2].copy()
                ref_xy = lead_setpoint(anchor, v_m, a_m, kx, ky, c.gains.x.kp, c.gains.y.kp)
                spiral_t0 = None
            else:
                if spiral_t0 is None:
                    spiral_t0 = t
                ref_xy = spiral_setpoint(anchor, t - spiral_t0, c.spiral_pitch_m, c.spiral_speed_m_s)
        else:
            spiral_t0 = None
            ref_xy = lead_setpoint(p_m, v_m, a_m, kx, ky, c.gains.x.kp, c.gains.y.kp)
        ref = np.array([ref_xy[0], ref_xy[1], marker_z + h_ref + kz * h_rate, yaw0])
        if k % log_every == 0:
            est = s_now if ekf.initialized else np.full(6, np.nan)
            log_rows.append(np.array([
                t, *x[0:3], *x[6:9], *ugv_pose, roof_z, *est[:4], est[V], est[OMEGA], STATE_CODES[out.state],
                t - last_det, fin.battery_fraction, h_ref]))
        if progress is not None and int(t) != last_second:
            last_second = int(t)
            progress(last_second, int(c.max_time_s), "landing")
        w = pid(t, meas, ref)
        x = _rk4_step(x, w, packed, dt)
        if _diverged(x, MAX_TILT_RAD):
            status, reason = LandingStatus.DIVERGED, f"quadrotor diverged at t = {t:.2f} s"
            break
        # --- contact ---
        bottom = x[2] - tc.bottom_offset_m
        t1 = t + dt
        ugv1 = motion.pose_at(t1)
        roof1 = ground(ugv1[0], ugv1[1]) + spec.height_m
        d = x[0:2] - ugv1[:2]
        r = tc.radius_m
        over_roof = _in_roof(d, ugv1[2], half_l + r, half_w + r)
        if over_roof and bottom <= roof1:
            v_ugv = motion.velocity_at(t1)
            sink = float(-x[5])
            slide = float(np.hypot(*(x[3:5] - v_ugv)))
            ugv_speed = float(np.hypot(*v_ugv))
            td_uav, td_marker = x[0:2].copy(), ugv1[:2].copy()
            error = float(np.hypot(*d))
            tilt = max(abs(x[6]), abs(x[7]))
            t = t1
            if not _in_roof(d, ugv1[2], half_l - r, half_w - r):
                status, reason = LandingStatus.MISSED, f"touched the roof's edge, {100 * error:.1f} cm from the marker"
            elif sink > tc.max_vertical_speed_m_s or slide > tc.max_horizontal_speed_m_s or tilt > tc.max_tilt_rad:
                status, reason = LandingStatus.HARD, (f"hard contact: sink {sink:.2f} m/s, slide {slide:.2f} m/s, "
                                                      f"tilt {np.degrees(tilt):.1f} deg")
            else:
                status, reason = LandingStatus.LANDED, f"landed {100 * error:.1f} cm from the marker"
            fsm.touchdown(t, status.value)
            break
        if bottom <= ground(x[0], x[1]):
            t = t1
            td_uav = x[0:2].copy()
            status, reason = LandingStatus.MISSED, "touched the ground beside the UGV"
            fsm.touchdown(t, status.value)
            break
    log = np.vstack(log_rows) if log_rows else np.zeros((0, len(LOG_COLUMNS)))
    return LandingResult(
        success=status is LandingStatus.LANDED, status=status, reason=reason, error_m=error, time_s=float(t),
        touchdown_uav_xy_m=td_uav, touchdown_marker_xy_m=td_marker, sink_speed_m_s=sink, slide_speed_m_s=slide,
        ugv_speed_m_s=ugv_speed, aborts=fsm.aborts, frames=frames, detections=detections, rejected=rejected,
        pixels_rendered=pixels, runtime_s=time.perf_counter() - wall0, log=log, transitions=tuple(fsm.transitions))


def config_dict(config: LandingConfig) -> dict:
    """The configuration as a JSON-ready nested dict."""
    return asdict(config)


__all__ = ["BatteryConfig", "COL", "LANDING_GAINS", "LOG_COLUMNS", "LandingConfig", "LandingResult", "LandingStatus",
           "NavNoiseConfig", "REFERENCE_MARKER_SIZE_M", "TouchdownConfig", "UgvMotion", "config_dict", "fly_landing"]
