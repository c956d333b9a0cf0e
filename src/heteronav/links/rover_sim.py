"""A MAVLink peer that behaves as an ArduPilot rover, with the UGV simulator behind it.

It heartbeats as ``MAV_TYPE_GROUND_ROVER`` / ``MAV_AUTOPILOT_ARDUPILOTMEGA`` and serves the vehicle
side of the mission protocol (upload with ``MISSION_REQUEST_INT`` per item, its own timeout and
retries, ``MISSION_ACK``; read-back through ``MISSION_REQUEST_LIST``). A mission replaces the stored
one only when its upload completes; item 0 is the home, as in ArduPilot, and the rover navigates
items 1.. . Modes (``COMMAND_LONG`` ``MAV_CMD_DO_SET_MODE`` or ``SET_MODE``): HOLD, AUTO (follows
the mission, sends ``MISSION_CURRENT`` and ``MISSION_ITEM_REACHED``) and GUIDED (drives to each
``SET_POSITION_TARGET_GLOBAL_INT``). Telemetry: ``HEARTBEAT`` at 1 Hz and ``GLOBAL_POSITION_INT``
at 10 Hz of simulated time.

The model is the UGV simulator's: skid-steer drive limits and slip (:func:`apply_drive`), the exact
arc of eq. 2.9 (:func:`unicycle_step`), a turn in place toward the first leg, then the tracking
controller of eq. 2.14 on a time-parameterised trajectory through the waypoints, as
:func:`heteronav.mission.integration.drive_path` drives in process.

Time: the model steps at ``rate_hz`` in simulated time, which advances ``time_scale`` times as fast
as the wall clock (``clock`` is injectable); the mission protocol's own timeouts are wall-clock.
Faults for tests (:class:`RoverFaults`): packet loss both ways, silence, a NACK at one item, a stale
ACK, out-of-order and out-of-range requests.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from heteronav.checks import as_array, in_range, positive
from heteronav.errors import InputError
from heteronav.geometry import wrap_angle
from heteronav.geometry.geodesy import enu_from_geodetic, geodetic_from_enu
from heteronav.io.exchange import Home
from heteronav.links._serving import ServingLoop
from heteronav.links.errors import LinkError
from heteronav.links.mavlink import (
    DEG_E7, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_DO_SET_MODE, MAV_CMD_NAV_WAYPOINT,
    ROVER_MODES, MissionItem, mavutil,
)
from heteronav.vehicles.trajectory import SpeedLimits, time_parameterise
from heteronav.vehicles.ugv import DiffDriveParams, apply_drive, unicycle_step
from heteronav.vehicles.ugv_control import TrackingGains, tracking_control

MAV_CMD_MISSION_START = 300
MAV_CMD_REQUEST_MESSAGE = 512
MSG_ID_AUTOPILOT_VERSION = 148
#: Turn in place until the heading error is below this (as the in-process drive) [rad].
PRE_ROTATION_TOL_RAD = math.radians(3.0)
PRE_ROTATION_RATE_RAD_S = 1.0


@dataclass(frozen=True)
class RoverFaults:
    """Link faults the emulator injects (all off by default).

    Parameters
    ----------
    loss : float
        Probability that each message, received or sent, is dropped (drawn from the emulator's rng).
    silent : bool
        Receive nothing and send nothing (a peer that stopped answering).
    nack_at_seq : int, optional
        Answer the upload of this item with ``MISSION_ACK`` ``nack_result`` and abort the upload.
    nack_result : int
        The MAV_MISSION_RESULT of that NACK (default ``MAV_MISSION_INVALID_SEQUENCE``, 13).
    stale_ack : bool
        Right after each ``MISSION_COUNT``, send a ``MISSION_ACK`` accepted and a ``COMMAND_ACK`` for
        an unrelated command, as replies left over from earlier transactions.
    out_of_order : bool
        Request the items in a shuffled order (drawn from the rng), home first.
    request_beyond : bool
        Request item ``count`` (one past the end) instead of the last item.
    """

    loss: float = 0.0
    silent: bool = False
    nack_at_seq: int | None = None
    nack_result: int = 13
    stale_ack: bool = False
    out_of_order: bool = False
    request_beyond: bool = False

    def __post_init__(self) -> None:
        in_range("loss", self.loss, 0.0, 1.0, high_open=True)


@dataclass(frozen=True)
class RoverSimConfig:
    """The emulated rover.

    Parameters
    ----------
    home : Home
        Geodetic position of the world origin.
    start_pose : (3,) tuple
        ``(x_m, y_m, heading_rad)`` at start, world ENU.
    speed_m_s : float
        Cruise speed (``WP_SPEED``) [m/s]; ``MAV_CMD_DO_CHANGE_SPEED`` changes it.
    rate_hz : float
        Model and controller rate [Hz].
    time_scale : float
        Simulated seconds per wall second (``inf``: as fast as the loop runs).
    protocol_timeout_s : float
        The vehicle's mission-protocol timeout per request [s, wall].
    protocol_retries : int
        Re-requests before the vehicle abandons an upload (and keeps its old mission).
    system_id : int
    """

    home: Home = Home()
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed_m_s: float = 0.3
    rate_hz: float = 50.0
    time_scale: float = 1.0
    protocol_timeout_s: float = 1.5
    protocol_retries: int = 5
    system_id: int = 1

    def __post_init__(self) -> None:
        as_array("start_pose", self.start_pose, (3,))
        positive("speed_m_s", self.speed_m_s)
        positive("rate_hz", self.rate_hz)
        positive("time_scale", self.time_scale)
        positive("protocol_timeout_s", self.protocol_timeout_s)


class _Upload:
    def __init__(self, count: int, order: list[int]) -> None:
        self.count = count
        self.order = order
        self.pos = 0
        self.items: dict[int, MissionItem] = {}
        self.last_request = -math.inf
        self.tries = 0

    @property
    def expected(self) -> int:
        return self.order[self.pos]


class RoverEmulator(ServingLoop):
    """An ArduPilot-like rover on a MAVLink connection.

    Parameters
    ----------
    conn : str
        pymavlink connection string to listen on, e.g. ``"udpin:127.0.0.1:14561"`` (port 0: any
        free port; see :attr:`port`).
    config : RoverSimConfig
    faults : RoverFaults
    rng : numpy.random.Generator or int, optional
        Source of packet loss and the out-of-order permutation.
    clock : callable
        Wall clock [s].
    params : DiffDriveParams
        The simulated UGV.
    """

    _thread_name = "rover-sim"

    def __init__(self, conn: str, config: RoverSimConfig = RoverSimConfig(), faults: RoverFaults = RoverFaults(),
                 rng=None, clock: Callable[[], float] = time.monotonic,
                 params: DiffDriveParams = DiffDriveParams()) -> None:
        if not isinstance(conn, str) or ":" not in conn:
            raise InputError(f"mavlink: expected a pymavlink connection string such as udpin:HOST:PORT, got {conn!r}")
        mu = mavutil()
        self._mu = mu
        try:
            self.master = mu.mavlink_connection(conn, source_system=config.system_id, source_component=1,
                                                autoreconnect=False)
        except (OSError, ValueError) as exc:
            raise LinkError(f"rover-sim: cannot open {conn!r}: {exc}") from None
        self.mav = self.master.mav
        self.config = config
        self.faults = faults
        self.rng = np.random.default_rng(rng)
        self.clock = clock
        self.params = params
        self.mission: list[MissionItem] = []
        self.pose = np.array(config.start_pose, dtype=float)
        self.speed_m_s = config.speed_m_s
        self.mode = ROVER_MODES["HOLD"]
        self.armed = False
        self.t_sim = 0.0
        self.received: list[str] = []
        self.uploads_completed = 0
        self.uploads_failed = 0
        self._upload: _Upload | None = None
        self._gcs = (255, 0)  # the ground station that sent the last MISSION_COUNT
        self._last_done_count: int | None = None
        self._plan = None  # the drive in progress
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_hb = 0.0
        self._next_pos = 0.0
        self._next_current = 0.0
        self._current = 0
        self._reached_sent: set[int] = set()
        self._wall0: float | None = None

    # --- plumbing ---
    @property
    def port(self) -> int:
        """The local UDP port (for ``udpin:HOST:0``)."""
        return int(self.master.port.getsockname()[1])

    def _lost(self) -> bool:
        return self.faults.loss > 0 and self.rng.random() < self.faults.loss

    def _send(self, fn: str, *args) -> None:
        if self.faults.silent or self._lost() or not self._can_send():
            return
        try:
            getattr(self.mav, fn)(*args)
        except OSError:
            pass  # nobody listening yet

    def _can_send(self) -> bool:
        # udpin knows its peers only after their first packet
        return bool(getattr(self.master, "clients", True))

    def _close(self) -> None:
        try:
            self.master.close()
        except OSError:
            pass

    def poll(self) -> None:
        """One loop iteration: handle what arrived, step the model up to the scaled clock, send telemetry."""
        if self._wall0 is None:
            self._wall0 = self.clock()
        try:
            msg = self.master.recv_match(blocking=True, timeout=0.002)
        except OSError:
            msg = None
        while msg is not None:
            if msg.get_type() != "BAD_DATA" and not self.faults.silent and not self._lost():
                with self._lock:
                    self._handle(msg)
            try:
                msg = self.master.recv_match(blocking=False)
            except OSError:
                msg = None
        with self._lock:
            self._protocol_timeouts()
            target = (self.clock() - self._wall0) * self.config.time_scale
            dt = 1.0 / self.config.rate_hz
            steps = 0
            while self.t_sim + dt <= target and steps < 200:
                self._step(dt)
                steps += 1
            if not math.isfinite(self.config.time_scale) and steps == 0:
                self._step(dt)
            self._telemetry()

    # --- telemetry ---
    def _base_mode(self) -> int:
        m = self._mu.mavlink
        return m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)

    def _telemetry(self) -> None:
        if not self._can_send():
            return
        m = self._mu.mavlink
        if self.t_sim >= self._next_hb:
            self._next_hb = self.t_sim + 1.0
            self._send("heartbeat_send", m.MAV_TYPE_GROUND_ROVER, m.MAV_AUTOPILOT_ARDUPILOTMEGA, self._base_mode(),
                       self.mode, m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY)
        if self.t_sim >= self._next_pos:
            self._next_pos = self.t_sim + 0.1
            lat, lon, _ = geodetic_from_enu(np.array([[self.pose[0], self.pose[1], 0.0]]), self.config.home.llh())[0]
            v, _ = self._last_twist if hasattr(self, "_last_twist") else (0.0, 0.0)
            vx_n = v * math.sin(self.pose[2])  # north
            vy_e = v * math.cos(self.pose[2])  # east
            hdg = (90.0 - math.degrees(self.pose[2])) % 360.0  # compass heading from ENU yaw
            self._send("global_position_int_send", int(self.t_sim * 1000) & 0xFFFFFFFF, int(round(lat * DEG_E7)),
                       int(round(lon * DEG_E7)), int(round(self.config.home.height_m * 1000)), 0,
                       int(round(vx_n * 100)), int(round(vy_e * 100)), 0, int(round(hdg * 100)) % 36000)
        if self.t_sim >= self._next_current and self.mission:
            self._next_current = self.t_sim + 1.0
            self._send("mission_current_send", self._current, len(self.mission))

    # --- message handling ---
    def _handle(self, msg) -> None:
        t = msg.get_type()
        self.received.append(t)
        if t in ("HEARTBEAT",):
            return
        tgt = getattr(msg, "target_system", None)
        if tgt is not None and tgt not in (0, self.config.system_id):
            return
        handler = getattr(self, f"_on_{t.lower()}", None)
        if handler is not None:
            handler(msg)

    def _ack(self, result: int) -> None:
        self._send("mission_ack_send", *self._gcs, result, 0)

    def _on_mission_count(self, msg) -> None:
        if getattr(msg, "mission_type", 0) != 0:
            self._send("mission_ack_send", msg.get_srcSystem(), msg.get_srcComponent(),
                       self._mu.mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        n = int(msg.count)
        self._gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and self._upload.count == n and self._upload.pos == 0:
            self._request()  # a resent MISSION_COUNT: request the first item again
            return
        if n == 0:
            self.mission = []
            self._ack(0)
            return
        order = list(range(n))
        if self.faults.out_of_order and n > 2:
            rest = order[1:]
            self.rng.shuffle(rest)
            order = [0, *rest]
        self._upload = _Upload(n, order)
        self._last_done_count = None
        if self.faults.stale_ack:
            self._ack(0)
            self._send("command_ack_send", MAV_CMD_DO_SET_MODE, 0)
        self._request()

    def _request(self) -> None:
        up = self._upload
        seq = up.expected
        if self.faults.request_beyond and up.pos == up.count - 1:
            seq = up.count
        up.last_request = self.clock()
        self._send("mission_request_int_send", *self._gcs, seq, 0)

    def _on_mission_item_int(self, msg) -> None:
        up = self._upload
        seq = int(msg.seq)
        if up is None:
            if self._last_done_count is not None and seq == self._last_done_count - 1:
                self._ack(0)  # our final ACK was lost: the ground station resent the last item
            return
        if self.faults.nack_at_seq is not None and seq == self.faults.nack_at_seq:
            self._upload = None
            self.uploads_failed += 1
            self._ack(self.faults.nack_result)
            return
        if seq != up.expected:
            self._request()  # a duplicate or stray item: ask again for the one we need
            return
        up.items[seq] = MissionItem.from_message(msg)
        up.pos += 1
        up.tries = 0
        if up.pos == up.count:
            self.mission = [up.items[i] for i in range(up.count)]
            self._upload = None
            self._last_done_count = up.count
            self.uploads_completed += 1
            self._current = 1 if up.count > 1 else 0
            self._reached_sent.clear()
            self._ack(0)
        else:
            self._request()

    def _on_mission_item(self, msg) -> None:  # the float variant: refuse, as newer ArduPilot does for uploads
        self._ack(self._mu.mavlink.MAV_MISSION_UNSUPPORTED)

    def _protocol_timeouts(self) -> None:
        up = self._upload
        if up is None or self.clock() - up.last_request < self.config.protocol_timeout_s:
            return
        up.tries += 1
        if up.tries > self.config.protocol_retries:
            self._upload = None
            self.uploads_failed += 1
            self._ack(self._mu.mavlink.MAV_MISSION_OPERATION_CANCELLED)
            return
        self._request()

    def _on_mission_request_list(self, msg) -> None:
        if getattr(msg, "mission_type", 0) != 0:
            self._send("mission_count_send", msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)
            return
        self._send("mission_count_send", msg.get_srcSystem(), msg.get_srcComponent(), len(self.mission), 0)

    def _on_mission_request_int(self, msg) -> None:
        seq = int(msg.seq)
        if 0 <= seq < len(self.mission):
            it = replace(self.mission[seq], current=int(seq == self._current))
            if not self.faults.silent and not self._lost() and self._can_send():
                it.send(self.mav, msg.get_srcSystem(), msg.get_srcComponent())
        else:
            self._send("mission_ack_send", msg.get_srcSystem(), msg.get_srcComponent(),
                       self._mu.mavlink.MAV_MISSION_INVALID_SEQUENCE, 0)

    _on_mission_request = _on_mission_request_int

    def _on_mission_ack(self, msg) -> None:
        pass  # the end of a download

    def _on_mission_clear_all(self, msg) -> None:
        self._gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        self.mission = []
        self._ack(0)

    def _on_mission_set_current(self, msg) -> None:
        if 0 < int(msg.seq) < len(self.mission):
            self._current = int(msg.seq)
            self._plan = None
            self._send("mission_current_send", self._current, len(self.mission))

    def _on_set_mode(self, msg) -> None:
        self._set_mode(int(msg.custom_mode))

    def _set_mode(self, mode: int) -> bool:
        if mode not in ROVER_MODES.values():
            return False
        if mode != self.mode:
            self._plan = None
        self.mode = mode
        if mode == ROVER_MODES["AUTO"] and self._current == 0 and len(self.mission) > 1:
            self._current = 1
        return True

    def _on_command_long(self, msg) -> None:
        m = self._mu.mavlink
        cmd = int(msg.command)
        result = m.MAV_RESULT_ACCEPTED
        if cmd == MAV_CMD_DO_SET_MODE:
            if not self._set_mode(int(msg.param2)):
                result = m.MAV_RESULT_DENIED
        elif cmd == MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 >= 0.5
            if not self.armed:
                self._plan = None
        elif cmd == MAV_CMD_DO_CHANGE_SPEED:
            if msg.param2 > 0:
                self.speed_m_s = float(msg.param2)
                self._plan = None
            else:
                result = m.MAV_RESULT_DENIED
        elif cmd == MAV_CMD_MISSION_START:
            if len(self.mission) < 2:
                result = m.MAV_RESULT_DENIED
            else:
                self._set_mode(ROVER_MODES["AUTO"])
        elif cmd == MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == MSG_ID_AUTOPILOT_VERSION:
            self._send("autopilot_version_send", m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                       | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)
        else:
            result = m.MAV_RESULT_UNSUPPORTED
        self._send("command_ack_send", cmd, result)

    def _on_set_position_target_global_int(self, msg) -> None:
        if self.mode != ROVER_MODES["GUIDED"]:
            return
        xy = self._enu(msg.lat_int, msg.lon_int)
        if self._plan is None or self._plan.get("kind") != "guided" or np.hypot(*(self._plan["goal"] - xy)) > 1e-3:
            self._plan = self._make_plan(np.array([self.pose[:2], xy]), kind="guided")

    # --- navigation ---
    def _enu(self, lat_e7: int, lon_e7: int) -> np.ndarray:
        llh = np.array([[lat_e7 / DEG_E7, lon_e7 / DEG_E7, self.config.home.height_m]])
        return enu_from_geodetic(llh, self.config.home.llh())[0, :2]

    def _make_plan(self, pts: np.ndarray, kind: str, seqs=(), radii=()) -> dict | None:
        keep = [0]
        for i in range(1, len(pts)):
            if np.hypot(*(pts[i] - pts[keep[-1]])) > 1e-3:
                keep.append(i)
        if len(keep) < 2:
            return {"kind": kind, "goal": pts[-1], "traj": None, "seqs": list(seqs), "radii": list(radii),
                    "wps": pts[1:], "t0": None}
        traj = time_parameterise(pts[keep], SpeedLimits(v_max_m_s=self.speed_m_s))
        return {"kind": kind, "goal": pts[-1], "traj": traj, "seqs": list(seqs), "radii": list(radii),
                "wps": pts[1:], "t0": None}

    def _auto_plan(self) -> dict | None:
        nav = [it for it in self.mission[self._current:] if it.command == MAV_CMD_NAV_WAYPOINT and it.seq > 0]
        if not nav:
            return None
        pts = np.array([self.pose[:2], *[self._enu(it.x, it.y) for it in nav]])
        return self._make_plan(pts, "auto", [it.seq for it in nav], [max(it.param2, 0.01) for it in nav])

    def _step(self, dt: float) -> None:
        self.t_sim += dt
        v = w = 0.0
        driving = self.armed and self.mode in (ROVER_MODES["AUTO"], ROVER_MODES["GUIDED"])
        if driving and self.mode == ROVER_MODES["AUTO"] and self._plan is None and len(self.mission) > 1:
            self._plan = self._auto_plan()
        p = self._plan if driving else None
        if p is not None and p["traj"] is not None and p.get("done") is not True:
            traj = p["traj"]
            if p["t0"] is None:  # turn in place toward the first leg
                err = wrap_angle(traj.heading_rad[0] - self.pose[2])
                if abs(err) < PRE_ROTATION_TOL_RAD:
                    p["t0"] = self.t_sim
                else:
                    w = math.copysign(min(PRE_ROTATION_RATE_RAD_S, abs(err) / dt), err)
            if p["t0"] is not None:
                tau = self.t_sim - p["t0"]
                v, w = tracking_control(self.pose, traj.sample(tau), TrackingGains())
                if tau > traj.duration_s + 2.0:
                    v = w = 0.0
                    p["done"] = True
        elif p is not None and p["traj"] is None:
            p["done"] = True
        v_real, w_real = apply_drive(v, w, self.params)
        self.pose = unicycle_step(self.pose, v_real, w_real, dt)
        self._last_twist = (v_real, w_real)
        if p is not None and p["kind"] == "auto":
            self._check_reached(p)

    def _check_reached(self, p: dict) -> None:
        wps, seqs, radii = p["wps"], p["seqs"], p["radii"]
        prev = p.get("prev", np.array(p["traj"].xy_m[0]) if p["traj"] is not None else self.pose[:2])
        k = p.setdefault("k", 0)
        while k < len(seqs):
            wp = wps[k]
            d = wp - prev
            close = np.hypot(*(self.pose[:2] - wp)) <= radii[k]
            last = k == len(seqs) - 1
            passed = (not last and float(np.dot(self.pose[:2] - wp, d)) >= 0.0) or (last and p.get("done") is True)
            if not (close or passed):
                break
            seq = seqs[k]
            if seq not in self._reached_sent:
                self._reached_sent.add(seq)
                self._send("mission_item_reached_send", seq)
            prev = wp
            k += 1
            self._current = seqs[k] if k < len(seqs) else seq
            self._send("mission_current_send", self._current, len(self.mission))
            if last:
                p["done"] = True
        p["k"], p["prev"] = k, prev


def serve_rover(conn: str, config: RoverSimConfig = RoverSimConfig(), duration_s: float | None = None,
                on_ready: Callable[[RoverEmulator], None] | None = None) -> RoverEmulator:
    """Serve one emulated rover in the foreground (the ``rover-sim`` command).

    Parameters
    ----------
    conn : str
        Connection string to listen on, e.g. ``"udpin:127.0.0.1:14561"``.
    config : RoverSimConfig
    duration_s : float, optional
        Stop after this long [s, wall]; default until interrupted.
    on_ready : callable, optional
        Called once with the emulator before serving (e.g. to print its port).
    """
    emu = RoverEmulator(conn, config)
    if on_ready is not None:
        on_ready(emu)
    try:
        emu.serve_forever(duration_s)
    finally:
        emu.stop()
    return emu





def rover_config_for_scene(scene: str, **overrides) -> RoverSimConfig:
    """A :class:`RoverSimConfig` with the rover at the built-in scene's UGV start pose.

    Parameters
    ----------
    scene : str
        Built-in scene name (``heteronav scene list``).
    **overrides
        Other :class:`RoverSimConfig` fields.
    """
    from heteronav.sim.scenes import load_scene

    u = load_scene(scene).truth.ugv
    return RoverSimConfig(start_pose=(float(u.x_m), float(u.y_m), float(u.yaw_rad)), **overrides)
__all__ = ["RoverEmulator", "RoverFaults", "RoverSimConfig", "rover_config_for_scene", "serve_rover"]
