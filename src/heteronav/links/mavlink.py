"""MAVLink ground-station side for an ArduPilot rover (pymavlink, the ``robots`` extra).

The mission protocol (https://mavlink.io/en/services/mission.html), as the ground station:

- **upload**: ``MISSION_COUNT`` -> the vehicle requests each item with ``MISSION_REQUEST_INT``
  (or the old ``MISSION_REQUEST``) -> we answer each request with ``MISSION_ITEM_INT`` -> the
  vehicle ends with ``MISSION_ACK``. We answer whatever item is requested (an out-of-order request
  is served, one past the end is an error), a request that does not come within ``timeout_s``
  makes us resend our last message, up to ``retries`` times; a ``MISSION_ACK`` that says
  *accepted* before every item was requested is a stale reply from an earlier transaction and is
  ignored; an error ACK ends the upload with a :class:`~heteronav.links.errors.LinkError`. The
  vehicle keeps its previous mission unless the upload completes.
- **download**: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT`` per item
  -> ``MISSION_ITEM_INT`` -> our ``MISSION_ACK``, with the same timeouts and retries.
- Positions are ``int32`` degrees x 1e7 (``x`` = latitude, ``y`` = longitude). As ArduPilot does,
  item 0 is the home position; the waypoints follow as ``MAV_CMD_NAV_WAYPOINT`` in
  ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` with ``param2`` the acceptance radius [m].

Driving: AUTO (custom mode 10) after arming, following ``MISSION_CURRENT`` and
``MISSION_ITEM_REACHED``; or GUIDED (custom mode 15), one ``SET_POSITION_TARGET_GLOBAL_INT`` per
waypoint, resent once a second until ``GLOBAL_POSITION_INT`` shows the rover within the acceptance
radius.

Every wait has a timeout; every failure is a one-line :class:`LinkError` that names the step.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from heteronav.checks import as_array, finite, in_range, positive
from heteronav.errors import InputError, MissingExtraError
from heteronav.geometry.geodesy import enu_from_geodetic, geodetic_from_enu
from heteronav.io.exchange import Home
from heteronav.links.errors import LinkError
from heteronav.progress import ProgressHook

#: ArduRover custom modes (``HEARTBEAT.custom_mode``).
ROVER_MODES = {"MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "AUTO": 10, "RTL": 11,
               "GUIDED": 15, "INITIALISING": 16}
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_MISSION_ACCEPTED = 0
#: Scale of MAVLink's integer degrees.
DEG_E7 = 1e7
#: Position-only type mask for SET_POSITION_TARGET_GLOBAL_INT (ignore velocity, acceleration, yaw).
POSITION_ONLY_MASK = 0b0000_1101_1111_1000


def mavutil():
    """pymavlink's ``mavutil``, MAVLink 2, or :class:`MissingExtraError` naming the ``robots`` extra."""
    os.environ.setdefault("MAVLINK20", "1")
    try:
        from pymavlink import mavutil as mu
    except ImportError:
        raise MissingExtraError("pymavlink", "robots") from None
    return mu


@dataclass(frozen=True)
class MissionItem:
    """One ``MISSION_ITEM_INT``.

    Attributes
    ----------
    seq : int
    frame, command : int
        MAV_FRAME and MAV_CMD values.
    current, autocontinue : int
    param1, param2, param3, param4 : float
        For a waypoint: hold [s], acceptance radius [m], pass radius [m], yaw [deg] (NaN: unchanged).
    x, y : int
        Latitude and longitude [deg x 1e7].
    z : float
        Altitude [m] in the item's frame.
    mission_type : int
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    @classmethod
    def from_message(cls, msg) -> "MissionItem":
        """From a pymavlink ``MISSION_ITEM_INT`` message."""
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                   float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), int(msg.x),
                   int(msg.y), float(msg.z), int(getattr(msg, "mission_type", 0)))

    def send(self, mav, target_system: int, target_component: int) -> None:
        """Send as ``MISSION_ITEM_INT`` on a pymavlink ``MAVLink`` object."""
        mav.mission_item_int_send(target_system, target_component, self.seq, self.frame, self.command,
                                  self.current, self.autocontinue, self.param1, self.param2, self.param3,
                                  self.param4, self.x, self.y, self.z, self.mission_type)

    def same_as(self, other: "MissionItem", tol: float = 1e-4) -> bool:
        """Equal fields (floats within ``tol``, NaN equal to NaN)."""
        def close(a, b):
            return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol
        return (self.seq, self.frame, self.command, self.autocontinue, self.x, self.y) == (
            other.seq, other.frame, other.command, other.autocontinue, other.x, other.y) and all(
            close(a, b) for a, b in zip((self.param1, self.param2, self.param3, self.param4, self.z),
                                        (other.param1, other.param2, other.param3, other.param4, other.z)))


def deg_e7(value_deg: float) -> int:
    """Degrees to MAVLink's int32 degrees x 1e7 (rounded to nearest)."""
    v = int(round(float(value_deg) * DEG_E7))
    if not -(2 ** 31) <= v < 2 ** 31:
        raise InputError(f"value_deg: {value_deg} does not fit int32 x 1e7")
    return v


def mission_items(path_xy_m, home: Home, acceptance_radius_m: float = 0.1) -> list[MissionItem]:
    """The mission for a planned path: item 0 = home (ArduPilot's convention), then one waypoint each.

    Parameters
    ----------
    path_xy_m : (N, 2) array_like
        Waypoints, world ENU [m].
    home : Home
        Geodetic position of the world origin.
    acceptance_radius_m : float
        Each waypoint's ``param2`` [m].

    Returns
    -------
    list of MissionItem
        ``N + 1`` items; the waypoints are in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` at altitude 0, like
        :func:`heteronav.io.exchange.qgc_plan`'s ``SimpleItem``\\ s.
    """
    xy = finite("path_xy_m", as_array("path_xy_m", path_xy_m, (None, 2)))
    if len(xy) < 1:
        raise InputError("path_xy_m: expected at least one waypoint")
    in_range("acceptance_radius_m", acceptance_radius_m, 0.0, low_open=True)
    llh = geodetic_from_enu(np.c_[xy, np.zeros(len(xy))], home.llh())
    items = [MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                         deg_e7(home.lat_deg), deg_e7(home.lon_deg), float(home.height_m))]
    for i, (lat, lon, _) in enumerate(llh, start=1):
        items.append(MissionItem(i, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0,
                                 float(acceptance_radius_m), 0.0, float("nan"), deg_e7(lat), deg_e7(lon), 0.0))
    return items


def mission_items_from_plan(plan: dict) -> list[MissionItem]:
    """The items our uploader sends for a QGroundControl ``.plan`` dict (item 0 = planned home).

    Reads ``mission.plannedHomePosition`` and each ``SimpleItem``'s ``command``, ``frame``,
    ``autoContinue`` and ``params`` (``null`` -> NaN).
    """
    try:
        mission = plan["mission"]
        lat0, lon0, h0 = mission["plannedHomePosition"]
        raw = [it for it in mission["items"] if it.get("type") == "SimpleItem"]
    except (KeyError, TypeError, ValueError):
        raise InputError("plan: expected a QGroundControl plan with mission.plannedHomePosition and items") from None
    items = [MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, deg_e7(lat0),
                         deg_e7(lon0), float(h0))]
    for i, it in enumerate(raw, start=1):
        p = [float("nan") if v is None else float(v) for v in it["params"]]
        items.append(MissionItem(i, int(it["frame"]), int(it["command"]), 0, int(bool(it.get("autoContinue", True))),
                                 p[0], p[1], p[2], p[3], deg_e7(p[4]), deg_e7(p[5]), p[6]))
    return items


def items_to_enu(items: list[MissionItem], home: Home) -> np.ndarray:
    """Waypoint positions of items 1.. (item 0 is home) in world ENU [m], (N, 2)."""
    nav = [it for it in items[1:] if it.command == MAV_CMD_NAV_WAYPOINT]
    if not nav:
        return np.zeros((0, 2))
    llh = np.array([[it.x / DEG_E7, it.y / DEG_E7, home.height_m] for it in nav])
    return enu_from_geodetic(llh, home.llh())[:, :2]


@dataclass
class UploadStats:
    """What one mission transfer took: messages sent, retries, elapsed wall time [s]."""

    sent: int = 0
    retries: int = 0
    ignored: int = 0
    elapsed_s: float = 0.0


@dataclass
class VehicleStatus:
    """Last telemetry from the vehicle.

    Attributes
    ----------
    mode : int or None
        ``HEARTBEAT.custom_mode``.
    armed : bool
    lat_deg, lon_deg : float
        From ``GLOBAL_POSITION_INT`` (NaN before the first one).
    heading_deg : float
    mission_current : int
    reached : list of int
        ``MISSION_ITEM_REACHED`` sequence numbers, in arrival order (duplicates dropped).
    """

    mode: int | None = None
    armed: bool = False
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    heading_deg: float = math.nan
    mission_current: int = -1
    reached: list = field(default_factory=list)


class MavlinkLink:
    """The ground station's end of a MAVLink link to one vehicle.

    Parameters
    ----------
    conn : str
        A pymavlink connection string, e.g. ``"udpout:127.0.0.1:14561"`` (no default: the caller
        names the peer).
    timeout_s : float
        How long to wait for each protocol reply before resending [s].
    retries : int
        Resends of one step before giving up.
    source_system, source_component : int
        Our MAVLink ids (255/190: a ground station).
    clock : callable
        Monotonic wall clock [s] for the timeouts.
    """

    def __init__(self, conn: str, timeout_s: float = 1.5, retries: int = 5, source_system: int = 255,
                 source_component: int = 190, clock: Callable[[], float] = time.monotonic) -> None:
        if not isinstance(conn, str) or ":" not in conn:
            raise InputError(f"conn: expected a pymavlink connection string such as udpout:HOST:PORT, got {conn!r}")
        self.timeout_s = positive("timeout_s", timeout_s)
        if int(retries) < 0:
            raise InputError(f"retries: expected >= 0, got {retries}")
        self.retries = int(retries)
        self.clock = clock
        mu = mavutil()
        self._mu = mu
        try:
            self.master = mu.mavlink_connection(conn, source_system=source_system, source_component=source_component,
                                                autoreconnect=False)
        except (OSError, ValueError) as exc:
            raise LinkError(f"connect: cannot open {conn!r}: {exc}") from None
        self.mav = self.master.mav
        self.target_system = 1
        self.target_component = 1
        self.status = VehicleStatus()
        self._last_heartbeat_sent = -math.inf

    # --- low level ---
    def close(self) -> None:
        """Close the socket."""
        try:
            self.master.close()
        except OSError:
            pass

    def __enter__(self) -> "MavlinkLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _gcs_heartbeat(self, force: bool = False) -> None:
        now = self.clock()
        if force or now - self._last_heartbeat_sent >= 1.0:
            m = self._mu.mavlink
            self.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_heartbeat_sent = now

    def _track(self, msg) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT" and msg.get_srcSystem() == self.target_system:
            self.status.mode = int(msg.custom_mode)
            self.status.armed = bool(msg.base_mode & self._mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "GLOBAL_POSITION_INT":
            self.status.lat_deg, self.status.lon_deg = msg.lat / DEG_E7, msg.lon / DEG_E7
            self.status.heading_deg = msg.hdg / 100.0 if msg.hdg != 65535 else math.nan
        elif t == "MISSION_CURRENT":
            self.status.mission_current = int(msg.seq)
        elif t == "MISSION_ITEM_REACHED":
            if int(msg.seq) not in self.status.reached:
                self.status.reached.append(int(msg.seq))

    def recv(self, types: tuple[str, ...], timeout_s: float):
        """The next message of one of ``types`` from the target vehicle, or None after ``timeout_s``.

        Every message received meanwhile updates :attr:`status`.
        """
        deadline = self.clock() + timeout_s
        while True:
            self._gcs_heartbeat()
            left = deadline - self.clock()
            if left <= 0:
                return None
            try:
                msg = self.master.recv_match(blocking=True, timeout=min(left, 0.05))
            except OSError as exc:  # e.g. ICMP port unreachable surfaced as ConnectionRefusedError
                if isinstance(exc, ConnectionRefusedError):
                    continue
                raise LinkError(f"receive: {exc}") from None
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            self._track(msg)
            if msg.get_type() in types and msg.get_srcSystem() == self.target_system:
                return msg

    def connect(self, timeout_s: float = 5.0) -> VehicleStatus:
        """Send ground-station heartbeats until the vehicle's heartbeat arrives.

        Raises
        ------
        LinkError
            ``"connect: no HEARTBEAT ..."`` after ``timeout_s``.
        """
        deadline = self.clock() + positive("timeout_s", timeout_s)
        while self.clock() < deadline:
            self._gcs_heartbeat(force=True)
            msg = self.master.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.type != self._mu.mavlink.MAV_TYPE_GCS:
                self.target_system, self.target_component = msg.get_srcSystem(), msg.get_srcComponent()
                self._track(msg)
                return self.status
        raise LinkError(f"connect: no HEARTBEAT from a vehicle within {timeout_s:g} s")

    # --- mission protocol ---
    def upload_mission(self, items: list[MissionItem], progress: ProgressHook | None = None) -> UploadStats:
        """Upload ``items`` with the mission protocol (see the module docstring).

        Raises
        ------
        LinkError
            ``"mission upload: ..."`` for a step that ran out of retries, a rejection (NACK) or an
            out-of-range request. The vehicle then keeps its previous mission.
        """
        n = len(items)
        if n == 0:
            raise InputError("items: expected at least one mission item (item 0 is home)")
        for i, it in enumerate(items):
            if it.seq != i:
                raise InputError(f"items: item {i} has seq {it.seq}")
        ts, tc = self.target_system, self.target_component
        stats = UploadStats()
        t0 = self.clock()
        requested: set[int] = set()
        last: int | None = None  # None: MISSION_COUNT is our last message

        def send_last() -> None:
            stats.sent += 1
            if last is None:
                self.mav.mission_count_send(ts, tc, n, 0)
            else:
                items[last].send(self.mav, ts, tc)

        send_last()
        tries = 0
        while True:
            msg = self.recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), self.timeout_s)
            if msg is None:
                tries += 1
                stats.retries += 1
                if tries > self.retries:
                    what = "MISSION_REQUEST for item 0" if last is None else (
                        f"reply after item {last}" if len(requested) == n else f"MISSION_REQUEST after item {last}")
                    raise LinkError(f"mission upload: no {what} after {self.retries} retries "
                                    f"({self.timeout_s:g} s each)")
                send_last()
                continue
            if getattr(msg, "mission_type", 0) != 0 or getattr(msg, "target_system", self.master.source_system) not in (
                    self.master.source_system, 0):
                stats.ignored += 1
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == MAV_MISSION_ACCEPTED:
                    if len(requested) == n:
                        stats.elapsed_s = self.clock() - t0
                        return stats
                    stats.ignored += 1  # a stale ACK from an earlier transaction
                    continue
                name = _enum_name(self._mu, "MAV_MISSION_RESULT", msg.type)
                where = "MISSION_COUNT" if last is None else f"item {last}"
                raise LinkError(f"mission upload: the vehicle rejected the mission ({name}) after {where}")
            seq = int(msg.seq)
            if not 0 <= seq < n:
                raise LinkError(f"mission upload: the vehicle requested item {seq} of a {n}-item mission")
            last = seq
            requested.add(seq)
            tries = 0
            send_last()
            if progress is not None:
                progress(len(requested), n, "mission upload")

    def download_mission(self) -> list[MissionItem]:
        """Read the vehicle's mission back (``MISSION_REQUEST_LIST``).

        Raises
        ------
        LinkError
            ``"mission download: ..."`` when a step runs out of retries.
        """
        ts, tc = self.target_system, self.target_component
        count = None
        for _ in range(self.retries + 1):
            self.mav.mission_request_list_send(ts, tc, 0)
            msg = self.recv(("MISSION_COUNT",), self.timeout_s)
            if msg is not None and getattr(msg, "mission_type", 0) == 0:
                count = int(msg.count)
                break
        if count is None:
            raise LinkError(f"mission download: no MISSION_COUNT after {self.retries} retries")
        items: list[MissionItem] = []
        for seq in range(count):
            got = None
            for _ in range(self.retries + 1):
                self.mav.mission_request_int_send(ts, tc, seq, 0)
                deadline = self.clock() + self.timeout_s
                while got is None and self.clock() < deadline:
                    msg = self.recv(("MISSION_ITEM_INT",), max(deadline - self.clock(), 1e-3))
                    if msg is not None and int(msg.seq) == seq:
                        got = MissionItem.from_message(msg)
                if got is not None:
                    break
            if got is None:
                raise LinkError(f"mission download: no MISSION_ITEM_INT for item {seq} after {self.retries} retries")
            items.append(got)
        self.mav.mission_ack_send(ts, tc, MAV_MISSION_ACCEPTED, 0)
        return items

    # --- commands ---
    def command(self, command: int, *params: float, step: str) -> None:
        """``COMMAND_LONG`` with retries (``confirmation`` counts up), waiting for its ``COMMAND_ACK``.

        An ACK for another command (a stale reply) is ignored.

        Raises
        ------
        LinkError
            ``"<step>: ..."`` on a refusal or when no ACK comes after the retries.
        """
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(self.retries + 1):
            self.mav.command_long_send(self.target_system, self.target_component, command, attempt, *p)
            deadline = self.clock() + self.timeout_s
            while self.clock() < deadline:
                msg = self.recv(("COMMAND_ACK",), max(deadline - self.clock(), 1e-3))
                if msg is None or msg.command != command:
                    continue
                if msg.result == self._mu.mavlink.MAV_RESULT_ACCEPTED:
                    return
                if msg.result == self._mu.mavlink.MAV_RESULT_IN_PROGRESS:
                    continue
                name = _enum_name(self._mu, "MAV_RESULT", msg.result)
                raise LinkError(f"{step}: the vehicle refused command {command} ({name})")
        raise LinkError(f"{step}: no COMMAND_ACK for command {command} after {self.retries} retries")

    def set_mode(self, mode: str) -> None:
        """Switch to an ArduRover mode by name (``AUTO``, ``GUIDED``, ``HOLD`` ...)."""
        if mode not in ROVER_MODES:
            raise InputError(f"mode: expected one of {', '.join(ROVER_MODES)}, got {mode!r}")
        flag = self._mu.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.command(MAV_CMD_DO_SET_MODE, flag, ROVER_MODES[mode], step=f"set mode {mode}")

    def arm(self, arm: bool = True) -> None:
        """Arm (or disarm) the vehicle."""
        self.command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, step="arm" if arm else "disarm")

    def set_speed(self, speed_m_s: float) -> None:
        """``MAV_CMD_DO_CHANGE_SPEED`` (ground speed) [m/s]."""
        self.command(MAV_CMD_DO_CHANGE_SPEED, 1.0, positive("speed_m_s", speed_m_s), -1.0, step="set speed")

    def goto(self, lat_deg: float, lon_deg: float) -> None:
        """One ``SET_POSITION_TARGET_GLOBAL_INT`` (GUIDED mode; no reply in the protocol)."""
        self.mav.set_position_target_global_int_send(
            0, self.target_system, self.target_component, self._mu.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            POSITION_ONLY_MASK, deg_e7(lat_deg), deg_e7(lon_deg), 0.0, 0, 0, 0, 0, 0, 0, 0, 0)


def _report(msg) -> tuple[float, float, float, float]:
    """(lat_deg, lon_deg, ENU yaw rad or NaN, time_boot s) of a GLOBAL_POSITION_INT."""
    yaw = math.nan if msg.hdg == 65535 else math.radians(90.0 - msg.hdg / 100.0)
    return msg.lat / DEG_E7, msg.lon / DEG_E7, yaw, msg.time_boot_ms / 1000.0


def _enum_name(mu, enum: str, value: int) -> str:
    entry = mu.mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {value}"


@dataclass(frozen=True)
class MavlinkDriveResult:
    """Outcome of :func:`drive_over_mavlink`.

    Attributes
    ----------
    mode : str
        ``"auto"`` or ``"guided"``.
    reached : tuple of int
        Mission items reported reached (AUTO) or waypoint indices reached (GUIDED, 1-based like
        the mission items).
    track_xy_m : (N, 2) ndarray
        Positions from ``GLOBAL_POSITION_INT``, world ENU [m].
    track_yaw_rad : (N,) ndarray
        Headings from the same reports as ENU yaw (0 = east, counter-clockwise) [rad]; NaN where
        the report has none.
    track_t_s : (N,) ndarray
        The reports' ``time_boot_ms`` [s] (the vehicle's clock).
    final_xy_m : (2,) ndarray
        The last reported position [m].
    goal_error_m : float
        Distance from ``final_xy_m`` to the path's last waypoint [m].
    upload : UploadStats or None
        The mission upload (AUTO only).
    elapsed_s : float
        Wall time [s].
    """

    mode: str
    reached: tuple[int, ...]
    track_xy_m: np.ndarray
    track_yaw_rad: np.ndarray
    track_t_s: np.ndarray
    final_xy_m: np.ndarray
    goal_error_m: float
    upload: UploadStats | None
    elapsed_s: float


def drive_over_mavlink(conn: str, path_xy_m, home: Home, mode: str = "auto", speed_m_s: float | None = None,
                       acceptance_radius_m: float = 0.1, timeout_s: float = 1.5, retries: int = 5,
                       drive_timeout_s: float = 600.0, progress: ProgressHook | None = None) -> MavlinkDriveResult:
    """Drive a planned path on a MAVLink rover: upload + AUTO, or GUIDED waypoint by waypoint.

    Parameters
    ----------
    conn : str
        pymavlink connection string of the rover, e.g. ``"udpout:127.0.0.1:14561"``.
    path_xy_m : (N, 2) array_like
        Waypoints, world ENU [m].
    home : Home
        Geodetic position of the world origin (the rover's EKF origin).
    mode : {"auto", "guided"}
    speed_m_s : float, optional
        Sent as ``MAV_CMD_DO_CHANGE_SPEED`` first.
    acceptance_radius_m : float
        Waypoint acceptance radius [m].
    timeout_s, retries : float, int
        Per-step protocol timeout [s] and resends.
    drive_timeout_s : float
        Give up the drive after this long without reaching the last waypoint [s, wall].
    progress : ProgressHook, optional
        Called per uploaded item and per reached waypoint.

    Returns
    -------
    MavlinkDriveResult

    Raises
    ------
    LinkError
        A step failed (connect, upload, mode, arm, drive timeout).
    """
    if mode not in ("auto", "guided"):
        raise InputError(f"mode: expected 'auto' or 'guided', got {mode!r}")
    xy = finite("path_xy_m", as_array("path_xy_m", path_xy_m, (None, 2)))
    items = mission_items(xy, home, acceptance_radius_m)
    positive("drive_timeout_s", drive_timeout_s)
    link = MavlinkLink(conn, timeout_s=timeout_s, retries=retries)
    t0 = time.monotonic()
    track: list[tuple[float, float]] = []
    upload = None
    try:
        link.connect(timeout_s=max(5.0, timeout_s * (retries + 1)))
        if speed_m_s is not None:
            link.set_speed(speed_m_s)
        n = len(xy)
        if mode == "auto":
            upload = link.upload_mission(items, progress)
            link.set_mode("HOLD")
            link.arm()
            link.set_mode("AUTO")
            done = lambda: n in link.status.reached  # noqa: E731
        else:
            link.set_mode("GUIDED")
            link.arm()
            link.status.reached.clear()
        wp = 0
        last_goto = -math.inf
        deadline = time.monotonic() + drive_timeout_s
        while time.monotonic() < deadline:
            msg = link.recv(("GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED"), 0.2)
            if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
                track.append(_report(msg))
            if mode == "auto":
                if progress is not None and msg is not None and msg.get_type() == "MISSION_ITEM_REACHED":
                    progress(len(link.status.reached), n, "drive")
                if done():
                    break
                continue
            # GUIDED: one target at a time
            if track:
                lat, lon = track[-1][:2]
                pos = enu_from_geodetic(np.array([[lat, lon, home.height_m]]), home.llh())[0, :2]
                if np.hypot(*(pos - xy[wp])) <= acceptance_radius_m:
                    link.status.reached.append(wp + 1)
                    if progress is not None:
                        progress(wp + 1, n, "drive")
                    wp += 1
                    last_goto = -math.inf
                    if wp == n:
                        break
            if time.monotonic() - last_goto >= 1.0:
                lat, lon, _ = geodetic_from_enu(np.array([[*xy[wp], 0.0]]), home.llh())[0]
                link.goto(lat, lon)
                last_goto = time.monotonic()
        else:
            raise LinkError(f"drive: the rover did not reach waypoint {n} within {drive_timeout_s:g} s "
                            f"(reached {len(link.status.reached)})")
        if mode == "guided":
            link.set_mode("HOLD")
        # the position that came with the last waypoint may predate it: take two fresh reports
        for _ in range(2):
            msg = link.recv(("GLOBAL_POSITION_INT",), max(2.0, timeout_s))
            if msg is not None:
                track.append(_report(msg))
    finally:
        link.close()
    rep = np.array(track, float).reshape(-1, 4)
    if len(rep):
        llh = np.c_[rep[:, :2], np.full(len(rep), home.height_m)]
        track_xy = enu_from_geodetic(llh, home.llh())[:, :2]
    else:
        track_xy = np.zeros((0, 2))
    final = track_xy[-1] if len(track_xy) else np.full(2, np.nan)
    return MavlinkDriveResult(mode=mode, reached=tuple(link.status.reached), track_xy_m=track_xy,
                              track_yaw_rad=rep[:, 2], track_t_s=rep[:, 3], final_xy_m=final,
                              goal_error_m=float(np.hypot(*(final - xy[-1]))), upload=upload,
                              elapsed_s=time.monotonic() - t0)


__all__ = ["DEG_E7", "MavlinkDriveResult", "MavlinkLink", "MissionItem", "ROVER_MODES", "UploadStats",
           "VehicleStatus", "deg_e7", "drive_over_mavlink", "items_to_enu", "mission_items", "mission_items_from_plan",
           "mavutil"]
