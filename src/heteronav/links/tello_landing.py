"""The vision landing flown through the Tello client: frames from the H.264 stream, ``rc`` set points.

The loop is :func:`heteronav.mission.landing.loop.fly_landing`'s guidance, with what a Tello gives
in place of the simulator: each decoded frame is searched for the UGV's marker, eq. 4.33's
measurement goes through the UAV's navigation estimate into the same unicycle EKF and state machine
(:mod:`heteronav.mission.landing.fsm`), and the set point becomes an ``rc`` velocity command, held
until the next frame:

    v_xy = ff(v_marker) + k (p_marker - p_uav)        (ff: a soft dead band, 5-10 cm/s)
    v_z  = h_rate + k (z_marker + h_ref - z_uav)          (k = gain_per_s, 1 /s)

The navigation estimate is what the link provides: attitude from the state packets (whole
degrees), height ``h`` (whole cm), and horizontal dead reckoning on a velocity estimate: the
``rc`` velocity sent, followed at the drone's acceleration limit, and kept within the state's
``vgx, vgy`` (whole dm/s, too coarse alone for the state machine's 8 cm/s relative-speed test). The marker is measured through the same estimate,
so a common drift cancels in the relative control, as in process. The state machine's relative
speed is the slope of the measured marker offsets over the last 0.5 s (:func:`_relative_speed`),
which no navigation error enters.

Pacing: with ``lockstep`` (the emulator's test-bench mode) the time is the frame count over the
frame rate; otherwise the wall clock. The landing ends when the state machine is in ``land`` and
the height stops changing (the motors stopped on contact), or at ``max_time_s``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from heteronav.errors import InputError
from heteronav.geometry import world_from_nadir_camera
from heteronav.links.errors import LinkError
from heteronav.links.tello_sim import RC_FULL_SPEED_M_S, RC_MAX_ACCEL_M_S2
from heteronav.mission.landing.fsm import FlightState, FsmInputs, LandingFsm
from heteronav.mission.landing.guidance import fuse_marker_fix, height_setpoint, spiral_setpoint
from heteronav.mission.landing.loop import LandingConfig
from heteronav.mission.landing.measurement import MarkerObservation, marker_measurement
from heteronav.perception.markers import DetectionError, detect_marker

#: The landing is over when the height changed by less than this over ``SETTLE_FRAMES`` frames in ``land`` [m].
SETTLE_M = 0.005
SETTLE_FRAMES = 5
#: The drone's velocity follows its set point with about this time constant [s] (the emulator's
#: velocity loop and attitude response; a real Tello's is of the same order).
VELOCITY_LAG_S = 0.2
#: Window of the relative-speed fit [s].
REL_WINDOW_S = 0.5
#: Soft dead band of the velocity feed-forward [m/s].
FF_DEADBAND_M_S = 0.05
#: The state packets give roll, pitch and yaw in whole degrees.
ATTITUDE_QUANTUM_RAD = math.radians(1.0)


@dataclass
class TelloLandingResult:
    """What the UAV's side saw of a landing over the link.

    Attributes
    ----------
    ended : str
        ``"settled"`` (in ``land``, height constant: on the roof) or ``"timeout"``.
    time_s : float
        Landing time on the loop's clock [s].
    frames, detections, rejected : int
    states : list of str
        State machine states, one per frame.
    step_wall_s : list of float
        Wall time from sending one rc command to having the next frame and state decoded [s]
        (the link's round trip, emulator step included).
    transitions : list
    """

    ended: str
    time_s: float
    frames: int
    detections: int
    rejected: int
    states: list = field(default_factory=list)
    step_wall_s: list = field(default_factory=list)
    transitions: list = field(default_factory=list)


def _relative_speed(hist, t: float) -> float:
    """Speed of the marker relative to the UAV [m/s]: the slope of a least-squares line through the
    marker's measured offsets (marker minus UAV, navigation frame) of the last ``REL_WINDOW_S``.

    The offset comes from the camera and the attitude alone, so neither the dead reckoning's error
    nor the filter's velocity noise enters; NaN with fewer than 4 detections in the window.
    """
    pts = [(a, x, y) for a, x, y in hist if t - a <= REL_WINDOW_S]
    if len(pts) < 4:
        return math.nan
    a = np.array(pts)
    tt = a[:, 0] - a[:, 0].mean()
    den = float(tt @ tt)
    if den <= 0:
        return math.nan
    return float(math.hypot(tt @ a[:, 1] / den, tt @ a[:, 2] / den))


def _feed_forward(v_m: np.ndarray) -> np.ndarray:
    """The marker's estimated velocity through a soft dead band: none below ``FF_DEADBAND_M_S``, all
    of it above twice that, linear between.

    Over the link the filter's velocity carries the noise of whole-degree attitudes and of the dead
    reckoning; fed forward in full it shakes the UAV at the frame rate. A parked UGV then gets no
    feed-forward, a moving one (0.1 m/s and faster) all of it.
    """
    n = float(np.hypot(*v_m))
    return v_m * min(max((n - FF_DEADBAND_M_S) / FF_DEADBAND_M_S, 0.0), 1.0)


def _observe(image: np.ndarray, camera, spec) -> MarkerObservation | None:
    try:
        det = detect_marker(image, spec.marker_id, camera=camera, marker_size_m=spec.marker_size_m)
    except DetectionError:
        return None
    depth = float(det.camera_from_marker.translation[2])
    if not np.isfinite(depth) or depth <= 0:
        return None
    centre = np.asarray(det.centre_uv, float)
    return MarkerObservation(centre, centre - camera.K[:2, 2], depth, det.camera_from_marker,
                             camera.width * camera.height)


def land_over_tello(client, ugv_spec, config: LandingConfig = LandingConfig(), lockstep: bool = False,
                    frame_timeout_s: float = 5.0, progress=None, log: list | None = None,
                    gain_per_s: float = 1.0) -> TelloLandingResult:
    """Fly the landing through a connected, flying, streaming :class:`~heteronav.links.tello.TelloClient`.

    Parameters
    ----------
    client : TelloClient
        Connected (``command``), flying, with ``streamon`` sent.
    ugv_spec : UGVSpec
        The UGV's body and marker (the team knows its UGV).
    config : LandingConfig
        The same settings as the in-process landing: its camera (size, field of view, frame rate),
        filter, state machine, gains (``k_p / k_d``), battery and ``max_time_s``.
    lockstep : bool
        Time from the frame count (the emulator's lockstep mode) instead of the wall clock.
    frame_timeout_s : float
        Longest wait for a frame [s]; then a :class:`LinkError`.
    gain_per_s : float
        Position-to-velocity gain [1/s]. The in-process PID's ratio ``k_p / k_d`` is 2 /s; over the
        link the command is held for a frame and the drone's velocity follows it with its own lag,
        and 2 /s oscillates there (measured), so the default is 1 /s.
    progress : ProgressHook, optional
    log : list, optional
        Gets one ``(t_s, nav_xyz, marker_xyz or None, v_cmd, state)`` tuple per frame.

    Returns
    -------
    TelloLandingResult

    Raises
    ------
    LinkError
        ``"tello landing: ..."`` when frames or state stop coming.
    """
    from heteronav.estimation.ekf import OMEGA, PZ, V, UnicycleEkf, target_kinematics

    if not isinstance(config, LandingConfig):
        raise InputError(f"config: expected a LandingConfig, got {type(config).__name__}")
    c, fc = config, config.fsm
    camera = c.camera.camera()
    period = 1.0 / c.camera.frame_rate_hz
    k_xy = k_z = gain_per_s
    ekf = UnicycleEkf(c.ekf)
    fsm = LandingFsm(fc)
    vmax = RC_FULL_SPEED_M_S
    marker_z_prior = ugv_spec.height_m
    nav_xy = np.zeros(2)
    v_cmd = np.zeros(3)
    v_est = np.zeros(2)
    v_sp = np.zeros(2)
    rel_hist: deque = deque(maxlen=64)
    last_det = -math.inf
    anchor = np.zeros(2)
    spiral_t0 = None
    h_ref = None
    frames = detections = rejected = 0
    states: list[str] = []
    walls: list[float] = []
    heights: list[float] = []
    t0_wall = time.monotonic()
    t_prev = 0.0
    n_frames = client.frame_count
    n_states = client.state_count
    client.rc(0, 0, 0, 0)
    sent_at = time.monotonic()
    ended = "timeout"
    t = 0.0
    k = 0
    while t < c.max_time_s:
        frame = client.wait_frame(n_frames, frame_timeout_s)
        if frame is None:
            raise LinkError(f"tello landing: no video frame within {frame_timeout_s:g} s (frame {frames})")
        deadline = time.monotonic() + frame_timeout_s
        while client.state_count <= n_states and lockstep:
            if time.monotonic() > deadline:
                raise LinkError(f"tello landing: no state packet within {frame_timeout_s:g} s")
            time.sleep(0.0005)
        walls.append(time.monotonic() - sent_at)
        n_frames, n_states = client.frame_count, client.state_count
        st = client.state
        k += 1
        t = k * period if lockstep else time.monotonic() - t0_wall
        dt = t - t_prev
        t_prev = t
        frames += 1
        # --- navigation estimate ---
        # velocity: the commanded one, slew-limited as the drone follows it, kept within the
        # quantisation of the reported velocity (whole dm/s: +-0.05 m/s)
        dv = v_cmd[:2] - v_sp
        n_dv = float(np.hypot(*dv))
        if n_dv > RC_MAX_ACCEL_M_S2 * dt > 0:
            dv = dv * RC_MAX_ACCEL_M_S2 * dt / n_dv
        v_sp = v_sp + dv  # the drone's slew-limited set point
        v_new = v_est + (v_sp - v_est) * (1.0 - math.exp(-dt / VELOCITY_LAG_S))
        v_rep = np.array([st.vgx, st.vgy], float) / 10.0
        v_new = np.clip(v_new, v_rep - 0.05, v_rep + 0.05)
        nav_xy = nav_xy + 0.5 * (v_est + v_new) * dt
        v_est = v_new
        z_nav = st.h / 100.0
        roll, pitch, yaw = math.radians(st.roll), math.radians(st.pitch), -math.radians(st.yaw)
        meas_v = np.array([v_est[0], v_est[1], st.vgz / 10.0])
        heights.append(z_nav)
        if h_ref is None:
            h_ref = z_nav - marker_z_prior
        # --- marker ---
        obs = _observe(frame, camera, ugv_spec)
        if obs is not None:
            detections += 1
            wfc_nav = world_from_nadir_camera(np.array([nav_xy[0], nav_xy[1], z_nav]), roll, pitch, yaw)
            zm, R = marker_measurement(obs, camera, wfc_nav)
            rel_hist.append((t, zm[0] - nav_xy[0], zm[1] - nav_xy[1]))
            # the state's whole-degree attitude: a uniform error of +-0.5 deg, seen at the marker's depth
            R = R.copy()
            R[:2, :2] += np.eye(2) * (obs.depth_m * ATTITUDE_QUANTUM_RAD / math.sqrt(12.0)) ** 2
            if fuse_marker_fix(ekf, t, zm, R):
                last_det = t
            else:
                rejected += 1
        # --- state machine ---
        battery = st.bat / 100.0
        if ekf.initialized:
            s_now = ekf.extrapolate(t)
            p_m, v_m, _a_m = target_kinematics(s_now)
            marker_z = s_now[PZ]
            err = math.hypot(nav_xy[0] - p_m[0], nav_xy[1] - p_m[1])
            rel = _relative_speed(rel_hist, t)
            if not math.isfinite(rel):
                rel = math.hypot(meas_v[0] - v_m[0], meas_v[1] - v_m[1])
            fin = FsmInputs(t, z_nav - marker_z, t - last_det, err, rel, abs(s_now[V]), abs(s_now[OMEGA]),
                            ekf.position_std_m, battery)
        else:
            marker_z = marker_z_prior
            fin = FsmInputs(t, z_nav - marker_z, math.inf, math.nan, math.nan, math.nan, math.nan, math.inf, battery)
        out = fsm.step(fin)
        states.append(out.state.value)
        h_ref, h_rate = height_setpoint(h_ref, out, dt, fc.safety_height_m)
        # --- horizontal set point, as a velocity ---
        if out.state is FlightState.SEARCH or not ekf.initialized:
            if ekf.initialized and t - last_det <= c.search_follow_s:
                anchor = p_m[:2].copy()
                v_xy = _feed_forward(v_m[:2]) + k_xy * (anchor - nav_xy)
                spiral_t0 = None
            else:
                if spiral_t0 is None:
                    spiral_t0 = t
                    if not ekf.initialized:
                        anchor = nav_xy.copy()
                ref_xy = spiral_setpoint(anchor, t - spiral_t0, c.spiral_pitch_m, c.spiral_speed_m_s)
                v_xy = k_xy * (ref_xy - nav_xy)
        else:
            spiral_t0 = None
            v_xy = _feed_forward(v_m[:2]) + k_xy * (p_m[:2] - nav_xy)
        v_z = h_rate + k_z * (marker_z + h_ref - z_nav)
        v_cmd = np.clip(np.array([v_xy[0], v_xy[1], v_z]), -vmax, vmax)
        # --- ended? ---
        if (out.state is FlightState.LAND and len(heights) > SETTLE_FRAMES
                and max(heights[-SETTLE_FRAMES:]) - min(heights[-SETTLE_FRAMES:]) < SETTLE_M):
            ended = "settled"
            client.rc(0, 0, 0, 0)
            break
        # --- rc (body frame: a right, b forward, c up) ---
        cy, sy = math.cos(yaw), math.sin(yaw)
        fwd = cy * v_cmd[0] + sy * v_cmd[1]
        left = -sy * v_cmd[0] + cy * v_cmd[1]
        scale = 100.0 / vmax
        a, b, cc = (int(round(np.clip(-left * scale, -100, 100))), int(round(np.clip(fwd * scale, -100, 100))),
                    int(round(np.clip(v_cmd[2] * scale, -100, 100))))
        v_cmd = np.array([cy * b - sy * -a, sy * b + cy * -a, cc]) / scale  # what the drone is told, in nav
        if log is not None:
            log.append((t, np.array([*nav_xy, z_nav]), np.array([*p_m[:2], marker_z]) if ekf.initialized else None,
                        v_cmd.copy(), out.state.value, obs is not None, (fin.error_m, fin.rel_speed_m_s, fin.ekf_std_m, fin.ugv_speed_m_s, fin.height_m), v_est.copy(), (v_m[:2].copy() if ekf.initialized else None)))
        client.rc(a, b, cc, 0)
        sent_at = time.monotonic()
        if progress is not None and frames % 15 == 0:
            progress(min(int(t), int(c.max_time_s)), int(c.max_time_s), "landing over the link")
    return TelloLandingResult(ended, t, frames, detections, rejected, states, walls, list(fsm.transitions))


def parse_uav_spec(spec: str) -> tuple[str, int]:
    """``"tello:HOST[:PORT]"`` -> ``(HOST, PORT)`` (port 8889 by default).

    Raises
    ------
    InputError
        ``"--uav: ..."`` for anything else.
    """
    kind, sep, rest = (spec or "").partition(":")
    if kind != "tello" or not sep or not rest:
        raise InputError(f"--uav: expected tello:HOST[:PORT], got {spec!r}")
    host, _, port = rest.partition(":")
    try:
        p = int(port) if port else 8889
    except ValueError:
        raise InputError(f"--uav: the port must be a number, got {port!r}") from None
    if not host or not 0 < p < 65536:
        raise InputError(f"--uav: expected tello:HOST[:PORT], got {spec!r}")
    return host, p


def land_tello(spec: str, state_port: int = 8890, video_port: int = 11111, local_host: str = "0.0.0.0",
               scene: str = "lab", config: LandingConfig | None = None, progress=None) -> TelloLandingResult:
    """``heteronav land --uav tello:HOST[:PORT]``: connect, start the video, take off, land on the UGV.

    Parameters
    ----------
    spec : str
        ``tello:HOST[:PORT]``, e.g. ``tello:127.0.0.1:9000`` for ``heteronav tello-sim --port 9000``.
    state_port, video_port : int
        Local ports the drone sends state and video to.
    local_host : str
        Local address to bind.
    scene : str
        Built-in scene whose UGV (body, marker) the UAV lands on.
    config : LandingConfig, optional
        Default: the landing's defaults at the camera's 30 frames/s.
    """
    from heteronav.links.tello import TelloClient
    from heteronav.sim.scenes import load_scene

    host, port = parse_uav_spec(spec)
    spec_ugv = load_scene(scene).truth.ugv.spec
    cfg = LandingConfig() if config is None else config
    with TelloClient(host, port, state_port=state_port, video_port=video_port, local_host=local_host) as client:
        client.connect()
        client.streamon()
        client.takeoff()
        res = land_over_tello(client, spec_ugv, cfg, lockstep=False, progress=progress)
        if res.ended != "settled":
            client.land()
    return res


__all__ = ["TelloLandingResult", "land_over_tello", "land_tello", "parse_uav_spec"]
