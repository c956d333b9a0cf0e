"""A Tello emulator: the simulator's quadrotor and downward camera behind the Tello SDK's UDP protocol.

It answers the SDK's commands with the real drone's replies (``ok``, ``error ...``, values for the
read commands, ``unknown command: ...``) to the sender's address, sends state (SDK 3.0 field set,
:func:`heteronav.links.tello.TelloState.to_text`) to the sender's host at ``state_port`` at 10 Hz,
and after ``streamon`` streams the rendered downward view as H.264 to the sender's host at
``video_port``. Limits as the SDK states them: ``go x y z speed`` with x, y, z in -500..500 cm
(not all within -20..20) and speed 10..100 cm/s; moves 20..500 cm; turns 1..360 deg; ``rc``
channels -100..100; ``error`` on bad arguments; commands before ``command`` are ignored; the drone
lands by itself after 15 s (wall clock) without a command.

The flight: the 6-DoF quadrotor model (:mod:`heteronav.vehicles.quadrotor`, RK4) under the
cascaded PID, whose position set point is a carrot that the SDK commands move: toward a ``go``
target at its speed, or at the ``rc`` velocity (100 = :data:`RC_FULL_SPEED_M_S`, yaw
:data:`RC_FULL_YAW_RATE_RAD_S`; the velocity set point follows a command at most at
:data:`RC_MAX_ACCEL_M_S2`) with the PID's velocity feed-forward. Frames: the world is ENU;
``go``/moves are in the body frame (x forward, y left, z up), as FLU in ``docs/conventions.md``.

Time: the model steps at ``rate_hz`` in simulated time, which runs ``time_scale`` times as fast
as ``clock`` (injectable). The protocol's own timers (auto-land) are wall-clock.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from heteronav.checks import positive
from heteronav.errors import InputError
from heteronav.geometry import world_from_nadir_camera
from heteronav.links._serving import ServingLoop
from heteronav.links.errors import LinkError, check_host, check_port
from heteronav.links.tello import TELLO_AUTOLAND_S, TelloState, check_rc
from heteronav.sim.scene import Scene, UGVState
from heteronav.vehicles.control.pid import CascadedPid, CascadedPidGains, PidAxisGains
from heteronav.vehicles.quadrotor import QuadrotorParams, _rk4_step, hover_state

#: rc 100 on a, b or c commands this speed [m/s]; on d this yaw rate [rad/s].
RC_FULL_SPEED_M_S = 1.0
RC_FULL_YAW_RATE_RAD_S = math.radians(100.0)
#: The drone's velocity set point follows an rc command at most this fast [m/s^2] (about 12 deg of tilt).
RC_MAX_ACCEL_M_S2 = 2.0
#: Under rc the position set point stays within this of the drone [m]: the loop acts as a velocity
#: loop (no overshoot from a set point that ran ahead) that holds its position when the sticks are centred.
RC_LEASH_M = 0.05
#: Take-off height above the ground [m], landing sink rate [m/s].
TAKEOFF_HEIGHT_M = 0.8
LAND_SPEED_M_S = 0.5
#: A move is done when within this distance of its target, and slower than this [m, m/s].
ARRIVE_M = 0.03
ARRIVE_SPEED_M_S = 0.1
EMULATOR_GAINS = CascadedPidGains(
    x=PidAxisGains(kp=16.0, ki=0.0, kd=8.0),
    y=PidAxisGains(kp=16.0, ki=0.0, kd=8.0),
    z=PidAxisGains(kp=16.0, ki=1.0, kd=8.0),
)


@dataclass(frozen=True)
class TelloSimConfig:
    """The emulated drone.

    Parameters
    ----------
    start_xy_m : (float, float), optional
        Where it sits before take-off, world ENU [m]; default 0.6 m east of the scene's UGV.
    start_yaw_rad : float
        Heading at start (ENU; 0 = east) [rad].
    rate_hz : float
        Model and controller rate [Hz].
    time_scale : float
        Simulated seconds per wall second.
    video_fps : float
        Frames per simulated second while streaming.
    width_px, height_px, hfov_deg : int, int, float
        The downward camera.
    battery_start : int
        Battery at start [%].
    noise_sigma : float
        Sensor noise of the rendered frames [grey levels].
    start_xyz : (float, float, float), optional
        Start hovering here instead (world ENU [m]), as a UAV back from its survey; heights (``h``)
        are then above the ground under this point.
    lockstep : bool
        While streaming and no move is in progress, advance the model by one video frame period per
        ``rc`` command received, then send state and that frame (a test bench's faster-than-real-time
        mode; the protocol is unchanged, only its pacing).
    """

    start_xy_m: tuple[float, float] | None = None
    start_yaw_rad: float = 0.0
    rate_hz: float = 200.0
    time_scale: float = 1.0
    video_fps: float = 30.0
    width_px: int = 320
    height_px: int = 240
    hfov_deg: float = 70.0
    battery_start: int = 87
    noise_sigma: float = 2.0
    start_xyz: tuple[float, float, float] | None = None
    lockstep: bool = False

    def __post_init__(self) -> None:
        for name in ("rate_hz", "time_scale", "video_fps", "width_px", "height_px", "hfov_deg"):
            positive(name, getattr(self, name))


def _int_args(args: list[str], n: int) -> list[int] | None:
    if len(args) != n:
        return None
    try:
        vals = [float(a) for a in args]
    except ValueError:
        return None
    if not all(v.is_integer() for v in vals):
        return None
    return [int(v) for v in vals]


class TelloEmulator(ServingLoop):
    """A Tello on UDP, flying the simulator's quadrotor over a scene.

    Parameters
    ----------
    scene : Scene
        The world the camera sees; the UGV stands where the scene put it (or :attr:`ugv_pose`).
    host : str
        Address to listen on (e.g. ``"127.0.0.1"``).
    port : int
        Command port (0: any free port; see :attr:`port`).
    state_port, video_port : int
        Where state and video go on the sender's host.
    config : TelloSimConfig
    rng : numpy.random.Generator or int, optional
        Sensor noise of the frames.
    clock : callable
        Wall clock [s].
    """

    _thread_name = "tello-sim"

    def __init__(self, scene: Scene, host: str, port: int, state_port: int, video_port: int = 11111,
                 config: TelloSimConfig = TelloSimConfig(), rng=None,
                 clock: Callable[[], float] = time.monotonic, ugv_motion=None) -> None:
        self.scene = scene
        self.ugv_motion = ugv_motion
        self.touchdown: dict | None = None
        self.config = config
        self.host = check_host("host", host)
        self.state_port = check_port("state_port", state_port)
        self.video_port = check_port("video_port", video_port)
        self.clock = clock
        self.rng = np.random.default_rng(rng)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((self.host, check_port("port", port)))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"tello-sim: cannot listen on {self.host}:{port}: {exc.strerror or exc}") from None
        self.sock.settimeout(0.002)
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u = scene.truth.ugv
        self.ugv_pose = np.array([u.x_m, u.y_m, u.yaw_rad])
        self._ground_z = scene.truth.terrain.elevation
        self.params = QuadrotorParams()
        self._packed = self.params.packed()
        self.dt = 1.0 / config.rate_hz
        self.pid = CascadedPid(self.params, EMULATOR_GAINS, self.dt)
        if ugv_motion is not None:
            self.ugv_pose = np.asarray(ugv_motion.pose_at(0.0), float)
        sx, sy = config.start_xy_m if config.start_xy_m is not None else (u.x_m + 0.6, u.y_m)
        if config.start_xyz is not None:
            sx, sy = config.start_xyz[:2]
        self.x = hover_state(self.params, (sx, sy, self.ground_height(sx, sy)), config.start_yaw_rad)
        self.yaw0 = config.start_yaw_rad
        self.takeoff_z = float(self.x[2])
        self.flying = False
        if config.start_xyz is not None:
            self.x = hover_state(self.params, config.start_xyz, config.start_yaw_rad)
            self.flying = True
            self.pid.reset(self.x)
        self.ref = np.array([*self.x[:3], config.start_yaw_rad])
        self._lock_budget = 0.0
        self.v_ref = np.zeros(3)  # the rc velocity set point, slew-limited
        self.rc_wall: list[float] = []
        self.sdk_mode = False
        self.streaming = False
        self.mode = "hover" if self.flying else "landed"  # landed | takeoff | hover | move | rc | land
        self.rc_cmd = (0, 0, 0, 0)
        self.target = None
        self.move_speed = 0.5
        self.speed_cm_s = 100
        self.pending_reply = None  # (address, text) sent when the move is done
        self.peer = None
        self.t_sim = 0.0
        self.motor_time_s = 0.0
        self.last_command_wall = self.clock()
        self.commands: list[str] = []
        self.autolanded = False
        self._next_state = 0.0
        self._next_frame = 0.0
        self._wall0: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._encoder = None
        self._skip = None
        self.frames_sent = 0
        self.kff = EMULATOR_GAINS.x.kd / EMULATOR_GAINS.x.kp

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def ground_height(self, x: float, y: float) -> float:
        """Height of what is under (x, y): the ground, or the UGV's roof [m]."""
        g = self.scene.grid
        r = min(max(int(math.floor((g.origin_xy[1] - y) / g.resolution_m + 0.5)), 0), g.rows - 1)
        c = min(max(int(math.floor((x - g.origin_xy[0]) / g.resolution_m + 0.5)), 0), g.cols - 1)
        z = float(self._ground_z[r, c]) if np.isfinite(self._ground_z[r, c]) else 0.0
        spec = self.scene.truth.ugv.spec
        cy, sy = math.cos(self.ugv_pose[2]), math.sin(self.ugv_pose[2])
        dx, dy = x - self.ugv_pose[0], y - self.ugv_pose[1]
        if abs(dx * cy + dy * sy) <= spec.length_m / 2 and abs(-dx * sy + dy * cy) <= spec.width_m / 2:
            ux, uy = self.ugv_pose[:2]
            r = min(max(int(math.floor((g.origin_xy[1] - uy) / g.resolution_m + 0.5)), 0), g.rows - 1)
            c = min(max(int(math.floor((ux - g.origin_xy[0]) / g.resolution_m + 0.5)), 0), g.cols - 1)
            zu = float(self._ground_z[r, c]) if np.isfinite(self._ground_z[r, c]) else 0.0
            return zu + spec.height_m
        return z

    # --- serving ---
    def _close(self) -> None:
        self.sock.close()
        self.out.close()

    def poll(self) -> None:
        """Handle arrived commands, step the model up to the scaled clock, send state and video."""
        if self._wall0 is None:
            self._wall0 = self.clock()
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except (socket.timeout, BlockingIOError):
                break
            except OSError:
                return
            self._on_datagram(data, addr)
        if self.config.lockstep and self.streaming and self.pending_reply is None:
            self._wall0 = self.clock() - self.t_sim / self.config.time_scale  # the free clock waits
            if self._lock_budget > 1e-9:
                n = int(round(self._lock_budget / self.dt))
                self._lock_budget = 0.0
                for _ in range(n):
                    self._step()
                self._next_state = self.t_sim  # state, then the frame, at the end of every period
                self._next_frame = self.t_sim
                self._emit()
            return
        target = (self.clock() - self._wall0) * self.config.time_scale
        steps = 0
        while self.t_sim + self.dt <= target and steps < 400:
            self._step()
            steps += 1
            self._emit()
        if self.flying and self.clock() - self.last_command_wall > TELLO_AUTOLAND_S and self.mode != "land":
            self.autolanded = True
            self.mode = "land"

    def _reply(self, addr, text: str) -> None:
        try:
            self.sock.sendto(text.encode("ascii"), addr)
        except OSError:
            pass

    # --- commands ---
    def _on_datagram(self, data: bytes, addr) -> None:
        try:
            text = data.decode("ascii").strip()
        except UnicodeDecodeError:
            self._reply(addr, "error")
            return
        self.peer = addr
        self.commands.append(text)
        if text == "command":
            self.sdk_mode = True
            self.last_command_wall = self.clock()
            self._reply(addr, "ok")
            return
        if not self.sdk_mode:
            return  # the drone ignores everything before "command"
        self.last_command_wall = self.clock()
        words = text.split()
        if not words:
            self._reply(addr, "error")
            return
        cmd, args = words[0], words[1:]
        reply = self._command(cmd, args, addr)
        if reply is not None:
            self._reply(addr, reply)

    def _command(self, cmd: str, args: list[str], addr) -> str | None:
        busy = self.pending_reply is not None
        if cmd == "rc":
            vals = _int_args(args, 4)
            try:
                vals = check_rc(*vals) if vals is not None else None
            except InputError:
                vals = None
            if vals is None:
                return "error"
            self.rc_cmd = vals
            if self.flying and self.mode in ("hover", "rc"):
                self.mode = "rc"
            if self.config.lockstep:
                self._lock_budget += 1.0 / self.config.video_fps
                self.rc_wall.append(self.clock())
            return None  # no reply
        if cmd == "emergency":
            self.flying = False
            self.mode = "landed"
            self.pending_reply = None
            return "ok"
        if cmd.endswith("?"):
            return self._query(cmd[:-1])
        if cmd == "streamon":
            self.streaming = True
            return "ok"
        if cmd == "streamoff":
            self.streaming = False
            return "ok"
        if cmd == "speed":
            v = _int_args(args, 1)
            if v is None or not 10 <= v[0] <= 100:
                return "error"
            self.speed_cm_s = v[0]
            return "ok"
        if cmd == "stop":
            if self.flying:
                self._hold()
            return "ok"
        if busy:
            return "error Not joystick"
        if cmd == "takeoff":
            if args:
                return "error"
            if self.flying:
                return "error"
            self.flying = True
            self.mode = "takeoff"
            self.pid.reset(self.x)
            self.takeoff_z = float(self.x[2])
            self.ref = np.array([self.x[0], self.x[1], self.ground_height(self.x[0], self.x[1]) + TAKEOFF_HEIGHT_M,
                                 self.x[8]])
            self.pending_reply = (addr, "ok")
            return None
        if cmd == "land":
            if args:
                return "error"
            if not self.flying:
                return "error"
            self.mode = "land"
            self.pending_reply = (addr, "ok")
            return None
        moves = {"up": (0, 0, 1), "down": (0, 0, -1), "left": (0, 1, 0), "right": (0, -1, 0),
                 "forward": (1, 0, 0), "back": (-1, 0, 0)}
        if cmd in moves or cmd in ("cw", "ccw", "go"):
            if cmd in moves:
                v = _int_args(args, 1)
                if v is None or not 20 <= v[0] <= 500:
                    return "error"
                body = np.array(moves[cmd], float) * v[0] / 100.0
                speed, dyaw = self.speed_cm_s / 100.0, 0.0
            elif cmd in ("cw", "ccw"):
                v = _int_args(args, 1)
                if v is None or not 1 <= v[0] <= 360:
                    return "error"
                body, speed = np.zeros(3), self.speed_cm_s / 100.0
                dyaw = math.radians(v[0]) * (-1 if cmd == "cw" else 1)
            else:
                v = _int_args(args, 4)
                if v is None or not all(-500 <= c <= 500 for c in v[:3]) or not 10 <= v[3] <= 100:
                    return "error"
                if all(-20 <= c <= 20 for c in v[:3]):
                    return "error"
                body = np.array(v[:3], float) / 100.0
                speed, dyaw = v[3] / 100.0, 0.0
            if not self.flying:
                return "error Motor stop"
            yaw = self.x[8]
            c, s = math.cos(yaw), math.sin(yaw)
            world = np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])
            self._hold()
            self.target = np.array([*(self.ref[:3] + world), self.ref[3] + dyaw])
            self.move_speed = speed
            self.mode = "move"
            self.pending_reply = (addr, "ok")
            return None
        if cmd in ("command",):
            return "ok"
        return f"unknown command: {cmd}"

    def _query(self, what: str) -> str:
        st = self.state_packet()
        answers = {"battery": str(st.bat), "speed": f"{float(self.speed_cm_s):.1f}", "time": f"{st.time}s",
                   "height": f"{round(st.h / 10)}dm", "temp": f"{st.templ}~{st.temph}C", "attitude":
                   f"pitch:{st.pitch};roll:{st.roll};yaw:{st.yaw};", "baro": f"{st.baro:.2f}",
                   "tof": f"{st.tof * 10}mm", "wifi": "90", "sdk": "30", "sn": "0TQDHEMU00SIM1"}
        return answers.get(what, f"unknown command: {what}?")

    def _hold(self) -> None:
        self.v_ref = np.zeros(3)
        self.ref = np.array([self.x[0], self.x[1], self.x[2], self.ref[3]])
        self.mode = "hover"
        self.rc_cmd = (0, 0, 0, 0)

    # --- model ---
    def _step(self) -> None:
        dt = self.dt
        self.t_sim += dt
        if self.ugv_motion is not None:
            self.ugv_pose = np.asarray(self.ugv_motion.pose_at(self.t_sim), float)
        x = self.x
        if not self.flying:
            return
        self.motor_time_s += dt
        ff = np.zeros(3)
        if self.mode == "rc":
            a, b, c, d = self.rc_cmd
            yaw = x[8]
            fwd, left = b / 100 * RC_FULL_SPEED_M_S, -a / 100 * RC_FULL_SPEED_M_S
            v_cmd = np.array([math.cos(yaw) * fwd - math.sin(yaw) * left, math.sin(yaw) * fwd + math.cos(yaw) * left,
                              c / 100 * RC_FULL_SPEED_M_S])
            dv = v_cmd - self.v_ref
            n_dv = float(np.linalg.norm(dv))
            if n_dv > RC_MAX_ACCEL_M_S2 * dt:
                dv *= RC_MAX_ACCEL_M_S2 * dt / n_dv
            self.v_ref = self.v_ref + dv
            v = self.v_ref
            self.ref[:3] += v * dt
            self.ref[3] -= d / 100 * RC_FULL_YAW_RATE_RAD_S * dt
            lag = self.ref[:3] - x[:3]  # a short leash: a velocity loop that still holds its position at rest
            n = float(np.linalg.norm(lag))
            if n > RC_LEASH_M:
                self.ref[:3] = x[:3] + lag * RC_LEASH_M / n
            ff = self.kff * v
        elif self.mode == "move":
            d = self.target[:3] - self.ref[:3]
            n = float(np.linalg.norm(d))
            step = self.move_speed * dt
            if n > step:
                self.ref[:3] += d / n * step
                ff = self.kff * d / n * self.move_speed
            else:
                self.ref[:3] = self.target[:3]
            dyaw = self.target[3] - self.ref[3]
            self.ref[3] += math.copysign(min(abs(dyaw), math.radians(90) * dt), dyaw)
            if (n <= step and abs(dyaw) < 1e-6 and np.linalg.norm(x[:3] - self.target[:3]) < ARRIVE_M
                    and np.linalg.norm(x[3:6]) < ARRIVE_SPEED_M_S):
                self._done()
        elif self.mode == "takeoff":
            if abs(x[2] - self.ref[2]) < ARRIVE_M and abs(x[5]) < ARRIVE_SPEED_M_S:
                self._done()
        elif self.mode == "land":
            self.ref[2] -= LAND_SPEED_M_S * dt
            ff = np.array([0.0, 0.0, -self.kff * LAND_SPEED_M_S])
        ref = self.ref.copy()
        ref[:3] += ff
        w = self.pid(self.t_sim, x, ref)
        nx = _rk4_step(x, w, self._packed, dt)
        if self.mode == "rc" and self._contact(nx):
            return
        floor = self.ground_height(nx[0], nx[1])
        if nx[2] <= floor and (self.mode in ("land",) or nx[5] < 0):
            nx = hover_state(self.params, (nx[0], nx[1], floor), nx[8])
            if self.mode == "land":
                self.flying = False
                self.mode = "landed"
                self._done()
        self.x = nx

    def _contact(self, nx: np.ndarray) -> bool:
        """Touchdown under rc (a descent onto the roof or the ground): motors off, the truth recorded."""
        from heteronav.mission.landing.loop import LandingStatus, TouchdownConfig

        tc = TouchdownConfig()
        spec = self.scene.truth.ugv.spec
        bottom = nx[2] - tc.bottom_offset_m
        g = self.scene.grid
        ux, uy, uyaw = self.ugv_pose
        r_ = min(max(int(math.floor((g.origin_xy[1] - uy) / g.resolution_m + 0.5)), 0), g.rows - 1)
        c_ = min(max(int(math.floor((ux - g.origin_xy[0]) / g.resolution_m + 0.5)), 0), g.cols - 1)
        zu = float(self._ground_z[r_, c_]) if np.isfinite(self._ground_z[r_, c_]) else 0.0
        roof = zu + spec.height_m
        d = nx[0:2] - self.ugv_pose[:2]
        cy, sy = math.cos(uyaw), math.sin(uyaw)
        fwd, left = d[0] * cy + d[1] * sy, -d[0] * sy + d[1] * cy
        r = tc.radius_m
        hl, hw = spec.length_m / 2, spec.width_m / 2
        over = abs(fwd) <= hl + r and abs(left) <= hw + r
        ground = self.ground_height(nx[0], nx[1]) if not over else roof
        if not ((over and bottom <= roof) or (not over and bottom <= ground)):
            return False
        v_ugv = np.zeros(2)
        if self.ugv_motion is not None:
            v_ugv = np.asarray(self.ugv_motion.velocity_at(self.t_sim), float)
        err = float(np.hypot(*d))
        sink, slide = float(-nx[5]), float(np.hypot(*(nx[3:5] - v_ugv)))
        tilt = max(abs(nx[6]), abs(nx[7]))
        if not over:
            status = LandingStatus.MISSED
        elif not (abs(fwd) <= hl - r and abs(left) <= hw - r):
            status = LandingStatus.MISSED
        elif sink > tc.max_vertical_speed_m_s or slide > tc.max_horizontal_speed_m_s or tilt > tc.max_tilt_rad:
            status = LandingStatus.HARD
        else:
            status = LandingStatus.LANDED
        self.touchdown = {"status": status.value, "success": status is LandingStatus.LANDED,
                          "error_m": err if over else math.nan, "time_s": self.t_sim, "sink_m_s": sink,
                          "slide_m_s": slide, "ugv_speed_m_s": float(np.hypot(*v_ugv))}
        self.x = hover_state(self.params, (nx[0], nx[1], (roof if over else ground) + tc.bottom_offset_m), nx[8])
        self.flying = False
        self.mode = "landed"
        return True

    def _done(self) -> None:
        if self.mode != "landed":
            self.mode = "hover"
        if self.pending_reply is not None:
            addr, text = self.pending_reply
            self.pending_reply = None
            self._reply(addr, text)

    # --- state and video ---
    def state_packet(self) -> TelloState:
        """The state packet for the current true state (SDK 3.0 fields; no mission pad: mid -1)."""
        x = self.x
        yaw_cw = -math.degrees(x[8] - self.yaw0)
        c, s = math.cos(self.yaw0), math.sin(self.yaw0)
        vf, vl = c * x[3] + s * x[4], -s * x[3] + c * x[4]
        h = x[2] - self.takeoff_z
        bat = max(int(round(self.config.battery_start - 100 * self.motor_time_s / (13 * 60))), 0)
        return TelloState(
            pitch=int(round(math.degrees(x[7]))), roll=int(round(math.degrees(x[6]))),
            yaw=int(round((yaw_cw + 180) % 360 - 180)), vgx=int(round(vf * 10)), vgy=int(round(vl * 10)),
            vgz=int(round(x[5] * 10)), templ=60, temph=63,
            tof=int(round(100 * (x[2] - self.ground_height(x[0], x[1])))) if self.flying else 10,
            h=int(round(100 * h)), bat=bat, baro=float(round(x[2] + 100.0, 2)), time=int(self.motor_time_s),
            agx=0.0, agy=0.0, agz=-1000.0, mid=-1, x=-100, y=-100, z=-100, mpry=(0, 0, 0), sdk="3.0")

    def _emit(self) -> None:
        if self.peer is None:
            return
        if self.t_sim >= self._next_state:
            self._next_state += 0.1
            try:
                self.out.sendto(self.state_packet().to_text().encode("ascii"), (self.peer[0], self.state_port))
            except OSError:
                pass
        if self.streaming and self.t_sim >= self._next_frame:
            self._next_frame += 1.0 / self.config.video_fps
            self.send_frame()

    def render_frame(self) -> np.ndarray:
        """The downward camera's view now, (H, W, 3) uint8 RGB."""
        from heteronav.geometry import Camera
        from heteronav.sim.render import render, skip_map

        if self._skip is None:
            self._skip = skip_map(self.scene, ground_only=True)
        cam = Camera.from_fov(self.config.width_px, self.config.height_px, self.config.hfov_deg)
        x = self.x
        wfc = world_from_nadir_camera(x[0:3], x[6], x[7], x[8])
        ugv = UGVState(float(self.ugv_pose[0]), float(self.ugv_pose[1]), float(self.ugv_pose[2]),
                       self.scene.truth.ugv.spec)
        return render(self.scene, cam, wfc, noise_sigma=self.config.noise_sigma, rng=self.rng, skip=self._skip,
                      ugv=ugv).image

    def send_frame(self) -> None:
        """Render, encode and send one video frame to the peer's video port."""
        from heteronav.links.video import H264Encoder, packetize

        if self._encoder is None:
            self._encoder = H264Encoder(self.config.width_px, self.config.height_px, self.config.video_fps)
        if self.x[2] - self.ground_height(self.x[0], self.x[1]) < 0.05:
            img = np.zeros((self.config.height_px, self.config.width_px, 3), np.uint8)  # the lens is on the roof
        else:
            img = self.render_frame()
        data = self._encoder.encode(img) + b"\x00\x00\x00\x01\x09\xf0"  # an access-unit delimiter ends the frame
        for chunk in packetize(data):
            try:
                self.out.sendto(chunk, (self.peer[0], self.video_port))
            except OSError:
                pass
        self.frames_sent += 1


def serve_tello(scene: Scene, host: str, port: int, state_port: int, video_port: int = 11111,
                config: TelloSimConfig = TelloSimConfig(), duration_s: float | None = None,
                on_ready: Callable[[TelloEmulator], None] | None = None) -> TelloEmulator:
    """Serve one emulated Tello in the foreground (the ``tello-sim`` command)."""
    emu = TelloEmulator(scene, host, port, state_port, video_port, config)
    if on_ready is not None:
        on_ready(emu)
    try:
        emu.serve_forever(duration_s)
    finally:
        emu.stop()
    return emu


__all__ = ["RC_FULL_SPEED_M_S", "RC_FULL_YAW_RATE_RAD_S", "TelloEmulator", "TelloSimConfig", "serve_tello"]
