"""DJI Tello SDK 2.0/3.0 client: UDP text commands, state, and the H.264 video (standard-library sockets).

Protocol (Tello SDK 2.0 / 3.0 user guides):

- **Commands** go to the drone's UDP port (8889 on the real drone) as ASCII text; the drone replies
  to the sender's address with ``ok``, ``error ...`` or, for read commands (``battery?`` ...), a
  value. ``command`` must come first (it enters SDK mode). :meth:`TelloClient.send` waits
  ``timeout_s`` for a reply and resends up to ``retries`` times; it keeps at least
  ``min_interval_s`` (0.1 s) between commands; replies that arrive late (to an earlier command) are
  drained before each new command, so they cannot be taken for its answer.
- ``rc a b c d`` (each -100..100: right, forward, up, clockwise yaw) sets velocity set points and
  gets no reply.
- **Keep-alive**: the drone lands by itself after 15 s without a command; while flying, the client
  sends ``command`` when ``keepalive_s`` passed without one (rc counts).
- **State**: the drone sends ``key:value;`` text to the client's UDP port (8890) at about 10 Hz.
  :func:`parse_state` reads the SDK 2.0 set and the SDK 3.0 one (which adds ``mid;x;y;z;mpry``).
- **Video**: after ``streamon``, H.264 to the client's UDP port (11111), decoded by
  :class:`heteronav.links.video.H264Decoder`.

The host has no default: the real drone is ``192.168.10.1`` on its own Wi-Fi, and only a user's
explicit ``--uav tello:192.168.10.1`` reaches it. All ports are arguments (0: let the OS choose),
so a client and an emulator can share one machine.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from heteronav.errors import InputError
from heteronav.links.errors import LinkError, check_host, check_port

#: The SDK's ports on the real drone / client side.
TELLO_COMMAND_PORT = 8889
TELLO_STATE_PORT = 8890
TELLO_VIDEO_PORT = 11111
#: The drone lands after this long without a command [s].
TELLO_AUTOLAND_S = 15.0

_INT_FIELDS_20 = ("pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ", "temph", "tof", "h", "bat", "time")
_FLOAT_FIELDS_20 = ("baro", "agx", "agy", "agz")
_INT_FIELDS_30 = ("mid", "x", "y", "z")


@dataclass(frozen=True)
class TelloState:
    """One state packet.

    Attributes
    ----------
    pitch, roll, yaw : int
        Attitude [deg]; yaw clockwise from the take-off heading.
    vgx, vgy, vgz : int
        Speed along x, y, z [dm/s] (the unit the drone reports; the SDK guide names none).
    templ, temph : int
        Lowest and highest board temperature [deg C].
    tof : int
        Time-of-flight distance to the ground [cm].
    h : int
        Height above the take-off point [cm].
    bat : int
        Battery [%].
    baro : float
        Barometric altitude [m].
    time : int
        Motor-on time [s].
    agx, agy, agz : float
        Acceleration [0.001 g].
    mid, x, y, z : int or None
        SDK 3.0 only: mission-pad id (-1, -2: none) and position over it [cm].
    mpry : (int, int, int) or None
        SDK 3.0 only: attitude over the pad [deg].
    sdk : str
        ``"2.0"`` or ``"3.0"``: which field set the packet had.
    """

    pitch: int
    roll: int
    yaw: int
    vgx: int
    vgy: int
    vgz: int
    templ: int
    temph: int
    tof: int
    h: int
    bat: int
    baro: float
    time: int
    agx: float
    agy: float
    agz: float
    mid: int | None = None
    x: int | None = None
    y: int | None = None
    z: int | None = None
    mpry: tuple[int, int, int] | None = None
    sdk: str = "2.0"

    def to_text(self) -> str:
        """The packet as the drone sends it (SDK 3.0 fields first when present)."""
        parts = []
        if self.sdk == "3.0":
            parts += [f"mid:{self.mid}", f"x:{self.x}", f"y:{self.y}", f"z:{self.z}",
                      "mpry:" + ",".join(str(v) for v in self.mpry)]
        for f in _INT_FIELDS_20[:9]:
            parts.append(f"{f}:{getattr(self, f)}")
        parts += [f"h:{self.h}", f"bat:{self.bat}", f"baro:{self.baro:.2f}", f"time:{self.time}",
                  f"agx:{self.agx:.2f}", f"agy:{self.agy:.2f}", f"agz:{self.agz:.2f}"]
        return ";".join(parts) + ";\r\n"


def parse_state(text: str | bytes) -> TelloState:
    """Parse a state packet (SDK 2.0 or 3.0 field set).

    Raises
    ------
    InputError
        ``"state: ..."`` for a packet that is not ``key:value;`` text, lacks a field of the SDK 2.0
        set, has a value that is not a number, or has only part of the SDK 3.0 fields.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("ascii")
        except UnicodeDecodeError:
            raise InputError("state: not ASCII text") from None
    values: dict[str, str] = {}
    for part in text.strip().split(";"):
        part = part.strip()
        if not part:
            continue
        key, sep, value = part.partition(":")
        if not sep or not key:
            raise InputError(f"state: malformed field {part[:30]!r}")
        values[key] = value
    missing = [f for f in (*_INT_FIELDS_20, *_FLOAT_FIELDS_20) if f not in values]
    if missing:
        raise InputError(f"state: missing field(s) {', '.join(missing)}")
    out: dict = {}
    try:
        for f in _INT_FIELDS_20:
            out[f] = int(values[f])
        for f in _FLOAT_FIELDS_20:
            out[f] = float(values[f])
        has30 = [f in values for f in (*_INT_FIELDS_30, "mpry")]
        if any(has30) and not all(has30):
            raise InputError("state: partial SDK 3.0 fields (need mid, x, y, z and mpry)")
        if all(has30):
            for f in _INT_FIELDS_30:
                out[f] = int(values[f])
            mpry = tuple(int(v) for v in values["mpry"].split(","))
            if len(mpry) != 3:
                raise InputError(f"state: mpry needs 3 values, got {values['mpry']!r}")
            out["mpry"] = mpry
            out["sdk"] = "3.0"
    except ValueError as exc:
        raise InputError(f"state: a value is not a number ({exc})") from None
    return TelloState(**out)


def check_rc(a, b, c, d) -> tuple[int, int, int, int]:
    """Validate rc channels: integers in -100..100."""
    out = []
    for name, v in zip("abcd", (a, b, c, d)):
        if isinstance(v, bool) or not float(v).is_integer() or not -100 <= v <= 100:
            raise InputError(f"rc {name}: expected an integer in -100..100, got {v!r}")
        out.append(int(v))
    return tuple(out)


class TelloClient:
    """The ground side of the Tello SDK.

    Parameters
    ----------
    host : str
        The drone's address (no default; ``192.168.10.1`` for a real Tello on its own Wi-Fi).
    port : int
        The drone's command port (8889 on the real drone).
    state_port : int
        Local port that receives state (8890 for the real drone; 0: any free port).
    video_port : int or None
        Local port that receives video (11111 for the real drone; 0: any free port; None: no video).
    local_host : str
        Local address to bind (``"0.0.0.0"`` for a real drone, ``"127.0.0.1"`` for an emulator).
    timeout_s : float
        Reply timeout per try [s].
    retries : int
        Resends of a command that got no reply.
    min_interval_s : float
        Least time between two commands [s].
    keepalive_s : float
        While flying, send ``command`` after this long without a command [s] (< 15).
    clock, sleep : callable
        Wall clock and sleep (injectable for tests).
    """

    def __init__(self, host: str, port: int = TELLO_COMMAND_PORT, state_port: int = TELLO_STATE_PORT,
                 video_port: int | None = TELLO_VIDEO_PORT, local_host: str = "0.0.0.0", timeout_s: float = 7.0,
                 retries: int = 3, min_interval_s: float = 0.1, keepalive_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.host = check_host("host", host)
        self.port = check_port("port", port)
        if self.port == 0:
            raise InputError("port: the drone's command port cannot be 0")
        if not 0 < keepalive_s < TELLO_AUTOLAND_S:
            raise InputError(f"keepalive_s: expected in (0, {TELLO_AUTOLAND_S:g}) s, got {keepalive_s}")
        if timeout_s <= 0 or retries < 0 or min_interval_s < 0:
            raise InputError("timeout_s, retries, min_interval_s: expected > 0, >= 0, >= 0")
        self.timeout_s, self.retries, self.min_interval_s, self.keepalive_s = timeout_s, int(retries), min_interval_s, \
            keepalive_s
        self.clock, self.sleep = clock, sleep
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._last_cmd = -math.inf
        self.flying = False
        self.state: TelloState | None = None
        self.state_time = -math.inf
        self.state_count = 0
        self.state_errors = 0
        self.stale_replies = 0
        self.frame: np.ndarray | None = None
        self.frame_count = 0
        self.frame_time = -math.inf
        self.decoder = None
        self.video_error: Exception | None = None
        self._frame_cond = threading.Condition()
        self._sockets: list[socket.socket] = []
        try:
            self.cmd_sock = self._bind(local_host, 0)
            self.state_sock = self._bind(local_host, check_port("state_port", state_port))
            self.video_sock = None if video_port is None else self._bind(local_host, check_port("video_port",
                                                                                                  video_port))
            if self.video_sock is not None:  # room for a few key frames while the decoder is busy
                self.video_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError as exc:
            self.close()
            raise LinkError(f"tello connect: cannot bind a local UDP port: {exc.strerror or exc}") from None
        self._threads = [threading.Thread(target=self._state_loop, daemon=True, name="tello-state"),
                         threading.Thread(target=self._keepalive_loop, daemon=True, name="tello-keepalive")]
        if self.video_sock is not None:
            self._threads.append(threading.Thread(target=self._video_loop, daemon=True, name="tello-video"))
        for t in self._threads:
            t.start()

    # --- sockets ---
    def _bind(self, host: str, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sockets.append(s)
        s.bind((host, port))
        s.settimeout(0.05)
        return s

    @property
    def local_ports(self) -> dict:
        """The bound local ports: ``{"command", "state", "video"}``."""
        return {"command": self.cmd_sock.getsockname()[1], "state": self.state_sock.getsockname()[1],
                "video": None if self.video_sock is None else self.video_sock.getsockname()[1]}

    def close(self) -> None:
        """Stop the threads and close the sockets (does not land the drone)."""
        self._stop.set()
        for t in getattr(self, "_threads", []):
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        for s in self._sockets:
            s.close()

    def __enter__(self) -> "TelloClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- commands ---
    def _drain(self) -> None:
        self.cmd_sock.setblocking(False)
        try:
            while True:
                self.cmd_sock.recvfrom(2048)
                self.stale_replies += 1
        except (BlockingIOError, OSError):
            pass
        finally:
            self.cmd_sock.settimeout(0.05)

    def _pace(self) -> None:
        wait = self._last_cmd + self.min_interval_s - self.clock()
        if wait > 0:
            self.sleep(wait)

    def send(self, command: str, timeout_s: float | None = None, retries: int | None = None) -> str:
        """Send a command and return the drone's reply (``ok``, a value, ...).

        Raises
        ------
        LinkError
            ``"tello <command>: ..."`` when no reply came after the retries, the drone answered
            ``error ...``, or the reply is not text.
        """
        if not isinstance(command, str) or not command.strip() or len(command) > 200:
            raise InputError(f"command: expected a non-empty SDK command, got {command!r}")
        command = command.strip()
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        with self._lock:
            for _attempt in range(retries + 1):
                self._drain()
                self._pace()
                self._transmit(command)
                reply = self._await_reply(timeout_s)
                if reply is None:
                    continue
                if reply.lower().startswith("error") or reply.lower().startswith("unknown command"):
                    raise LinkError(f"tello {command}: the drone answered {reply!r}")
                return reply
        raise LinkError(f"tello {command}: no reply from {self.host}:{self.port} after {retries} retries "
                        f"({timeout_s:g} s each)")

    def _transmit(self, text: str) -> None:
        try:
            self.cmd_sock.sendto(text.encode("ascii"), (self.host, self.port))
        except OSError as exc:
            raise LinkError(f"tello {text}: cannot send to {self.host}:{self.port}: {exc.strerror or exc}") from None
        self._last_cmd = self.clock()

    def _await_reply(self, timeout_s: float) -> str | None:
        deadline = self.clock() + timeout_s
        while self.clock() < deadline and not self._stop.is_set():
            try:
                data, addr = self.cmd_sock.recvfrom(2048)
            except (socket.timeout, BlockingIOError):
                continue
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from an earlier send: nobody there yet
            if addr[1] != self.port:
                continue
            try:
                return data.decode("ascii").strip()
            except UnicodeDecodeError:
                raise LinkError(f"tello: unknown reply {data[:20]!r} (not text)") from None
        return None

    def rc(self, a: int, b: int, c: int, d: int) -> None:
        """Velocity set points: a right, b forward, c up, d clockwise yaw, each -100..100 (no reply)."""
        a, b, c, d = check_rc(a, b, c, d)
        with self._lock:
            self._transmit(f"rc {a} {b} {c} {d}")

    def connect(self) -> None:
        """Enter SDK mode (``command``)."""
        self.send("command")

    def takeoff(self) -> None:
        self.send("takeoff", timeout_s=max(self.timeout_s, 20.0))
        self.flying = True

    def land(self) -> None:
        self.send("land", timeout_s=max(self.timeout_s, 20.0))
        self.flying = False

    def emergency(self) -> None:
        with self._lock:
            self._transmit("emergency")
        self.flying = False

    def streamon(self) -> None:
        self.send("streamon")

    def streamoff(self) -> None:
        self.send("streamoff")

    def go(self, x_cm: int, y_cm: int, z_cm: int, speed_cm_s: int) -> None:
        """``go x y z speed``: fly to (x forward, y left, z up) [cm] relative to the drone, 10-100 cm/s."""
        for name, v, lo, hi in (("x_cm", x_cm, -500, 500), ("y_cm", y_cm, -500, 500), ("z_cm", z_cm, -500, 500),
                                ("speed_cm_s", speed_cm_s, 10, 100)):
            if isinstance(v, bool) or not float(v).is_integer() or not lo <= v <= hi:
                raise InputError(f"{name}: expected an integer in {lo}..{hi}, got {v!r}")
        if max(abs(x_cm), abs(y_cm), abs(z_cm)) < 20:
            raise InputError("x_cm, y_cm, z_cm: at least one must be 20 cm or more in size")
        self.send(f"go {int(x_cm)} {int(y_cm)} {int(z_cm)} {int(speed_cm_s)}", timeout_s=max(self.timeout_s, 20.0))

    def query(self, what: str) -> str:
        """A read command (``battery``, ``speed``, ``time``, ``height``, ``sdk`` ...) without the ``?``."""
        return self.send(f"{what}?")

    # --- background loops ---
    def _keepalive_loop(self) -> None:
        while not self._stop.wait(0.1):
            if self.flying and self.clock() - self._last_cmd >= self.keepalive_s:
                try:
                    self.send("command", retries=1)
                except LinkError:
                    pass

    def _state_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.state_sock.recvfrom(2048)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                return
            try:
                st = parse_state(data)
            except InputError:
                self.state_errors += 1
                continue
            self.state, self.state_time = st, self.clock()
            self.state_count += 1

    def _video_loop(self) -> None:
        from heteronav.links.video import H264Decoder, VideoError

        self.decoder = H264Decoder()
        while not self._stop.is_set():
            try:
                data, _ = self.video_sock.recvfrom(65536)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                return
            try:
                frames = self.decoder.feed(data)
            except VideoError as exc:
                self.video_error = exc
                self.decoder = H264Decoder()  # reconnect: wait for the next SPS/PPS
                continue
            if frames:
                with self._frame_cond:
                    self.frame, self.frame_time = frames[-1], self.clock()
                    self.frame_count += len(frames)
                    self._frame_cond.notify_all()

    def wait_frame(self, after: int, timeout_s: float) -> np.ndarray | None:
        """The newest frame once more than ``after`` frames were decoded, or None after ``timeout_s``."""
        with self._frame_cond:
            self._frame_cond.wait_for(lambda: self.frame_count > after or self._stop.is_set(), timeout=timeout_s)
            return self.frame if self.frame_count > after else None

    def wait_state(self, timeout_s: float) -> TelloState:
        """The next state packet.

        Raises
        ------
        LinkError
            ``"tello state: ..."`` when none arrives within ``timeout_s``.
        """
        n0 = self.state_count
        deadline = self.clock() + timeout_s
        while self.clock() < deadline:
            if self.state_count > n0:
                return self.state
            time.sleep(0.005)
        raise LinkError(f"tello state: no state packet within {timeout_s:g} s on port {self.local_ports['state']}")


def state_fields() -> tuple[str, ...]:
    """The names of :class:`TelloState`'s fields."""
    return tuple(f.name for f in fields(TelloState))


__all__ = ["TELLO_AUTOLAND_S", "TELLO_COMMAND_PORT", "TELLO_STATE_PORT", "TELLO_VIDEO_PORT", "TelloClient",
           "TelloState", "check_rc", "parse_state", "state_fields"]
