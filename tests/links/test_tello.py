"""Tello client and emulator: state parsing, command policy, djitellopy against the emulator, video."""

from __future__ import annotations

import logging
import socket
import threading
import time

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.links.errors import LinkError
from heteronav.links.tello import TelloClient, TelloState, check_rc, parse_state
from heteronav.links.tello_sim import TelloEmulator, TelloSimConfig

from .conftest import CONFIGURED_HOSTS, LINK_HOST, free_udp_port

av_module = pytest.importorskip("av", reason="the robots extra (av) is not installed")

SDK20 = ("pitch:1;roll:-2;yaw:45;vgx:3;vgy:0;vgz:-1;templ:60;temph:62;tof:85;h:80;bat:87;baro:101.23;"
         "time:12;agx:-3.00;agy:4.00;agz:-998.00;\r\n")
SDK30 = "mid:-1;x:-100;y:-100;z:-100;mpry:0,0,0;" + SDK20


def test_parse_sdk20_and_sdk30():
    a = parse_state(SDK20.encode())
    assert a.sdk == "2.0" and a.mid is None and (a.pitch, a.roll, a.yaw, a.h, a.bat) == (1, -2, 45, 80, 87)
    assert a.baro == pytest.approx(101.23) and a.agz == pytest.approx(-998.0)
    b = parse_state(SDK30)
    assert b.sdk == "3.0" and (b.mid, b.x, b.mpry) == (-1, -100, (0, 0, 0))
    # round trip through the emulator's writer
    assert parse_state(b.to_text()) == b


@pytest.mark.parametrize("bad, what", [
    ("hello", "malformed"), (SDK20.replace("bat:87;", ""), "missing field"), (SDK20.replace("h:80", "h:xx"), "number"),
    ("mid:1;" + SDK20, "partial SDK 3.0"), (b"\xff\xfe", "ASCII")])
def test_malformed_state_is_a_named_error(bad, what):
    with pytest.raises(InputError, match=rf"^state: .*{what}"):
        parse_state(bad)


def test_rc_ranges():
    assert check_rc(-100, 0, 100, 5) == (-100, 0, 100, 5)
    for bad in [(101, 0, 0, 0), (0, 0.5, 0, 0), (0, 0, 0, True)]:
        with pytest.raises(InputError, match=r"^rc [abcd]:"):
            check_rc(*bad)


def test_client_has_no_default_host():
    with pytest.raises(TypeError):
        TelloClient()  # type: ignore[call-arg]


class FakeDrone:
    """A scripted UDP peer on loopback: replies with ``script(command)`` (None: silent)."""

    def __init__(self, script):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LINK_HOST, 0))
        self.sock.settimeout(0.02)
        self.script = script
        self.got: list[tuple[float, str]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    @property
    def port(self):
        return self.sock.getsockname()[1]

    def run(self):
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(2048)
            except socket.timeout:
                continue
            text = data.decode()
            self.got.append((time.monotonic(), text))
            for reply in self.script(text, len(self.got)) or ():
                self.sock.sendto(reply.encode(), addr)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.sock.close()


def client(port, **kw):
    CONFIGURED_HOSTS.append(LINK_HOST)
    return TelloClient(LINK_HOST, port, state_port=0, video_port=None, local_host=LINK_HOST,
                       **{"timeout_s": 0.1, "retries": 2, **kw})


def test_retry_then_reply_and_min_interval():
    drone = FakeDrone(lambda text, n: None if n == 1 else ["ok"])  # drops the first try
    try:
        with client(drone.port, timeout_s=0.5) as c:
            c.connect()
        assert [t for _, t in drone.got] == ["command", "command"]
    finally:
        drone.close()
    drone = FakeDrone(lambda text, n: ["ok"])
    try:
        with client(drone.port, min_interval_s=0.1) as c:
            for _ in range(4):
                c.send("command")
        gaps = np.diff([t for t, _ in drone.got])
        # paced at the sender: 0.1 s apart (unpaced they would be ~0.1 ms); arrival times add a few ms of jitter
        assert np.all(gaps >= 0.09)
    finally:
        drone.close()


def test_silent_drone_and_error_reply_are_named():
    drone = FakeDrone(lambda text, n: None)
    try:
        with client(drone.port) as c, pytest.raises(LinkError, match=r"^tello command: no reply .* after 2 retries"):
            c.connect()
        assert len(drone.got) == 3
    finally:
        drone.close()
    drone = FakeDrone(lambda text, n: ["error Not joystick"])
    try:
        with client(drone.port) as c, pytest.raises(LinkError, match=r"^tello takeoff: the drone answered 'error"):
            c.send("takeoff")
    finally:
        drone.close()


def test_stale_reply_is_not_taken_for_the_next_answer():
    # the first command's reply comes late (after our timeout), the second gets "42"
    def script(text, n):
        if text == "speed?":
            time.sleep(0.15)
            return ["100.0"]
        return ["42"]

    drone = FakeDrone(script)
    try:
        with client(drone.port, retries=0) as c:
            with pytest.raises(LinkError):
                c.send("speed?")
            time.sleep(0.1)
            assert c.send("battery?") == "42"
            assert c.stale_replies == 1
    finally:
        drone.close()


def test_keepalive_while_flying():
    drone = FakeDrone(lambda text, n: ["ok"])
    try:
        with client(drone.port, keepalive_s=0.2) as c:
            c.connect()
            c.flying = True
            time.sleep(0.7)
            c.flying = False
        keep = [t for _, t in drone.got[1:]]
        assert 2 <= len(keep) <= 4 and set(keep) == {"command"}
    finally:
        drone.close()


@pytest.fixture()
def djitello_ports():
    """djitellopy with its ports moved to free ephemeral ones (and restored afterwards)."""
    djitellopy = pytest.importorskip("djitellopy", reason="djitellopy (the robots-test extra) is not installed")
    tello_cls = djitellopy.Tello
    saved = tello_cls.CONTROL_UDP_PORT, tello_cls.STATE_UDP_PORT
    tello_cls.CONTROL_UDP_PORT, tello_cls.STATE_UDP_PORT = free_udp_port(), free_udp_port()
    tello_cls.LOGGER.setLevel(logging.WARNING)
    yield tello_cls
    tello_cls.CONTROL_UDP_PORT, tello_cls.STATE_UDP_PORT = saved


@pytest.mark.slow
def test_djitellopy_flies_the_emulator(lab_scene, djitello_ports):
    tello_cls = djitello_ports
    emu = TelloEmulator(lab_scene, LINK_HOST, 0, tello_cls.STATE_UDP_PORT, 0, TelloSimConfig(time_scale=5.0)).start()
    CONFIGURED_HOSTS.append(LINK_HOST)
    try:
        t = tello_cls(host=LINK_HOST)
        t.address = (LINK_HOST, emu.port)  # the emulator's command port (djitellopy's own is taken by it)
        t.connect()
        assert t.get_battery() == 87
        start = emu.x[:3].copy()
        t.takeoff()
        assert 70 <= t.get_height() <= 90
        moves = [(50, 0, 0, 50), (0, 50, 0, 50), (-50, 0, 0, 60), (0, -50, 30, 60), (30, 0, -30, 40)]
        expected = emu.x[:3].copy()
        yaw = emu.x[8]
        for x, y, z, v in moves:
            t.go_xyz_speed(x, y, z, v)
            c, s = np.cos(yaw), np.sin(yaw)
            expected += np.array([c * x - s * y, s * x + c * y, z]) / 100
            np.testing.assert_allclose(emu.x[:3], expected, atol=0.05)
        st = t.get_current_state()
        assert st["h"] == pytest.approx(100 * (emu.x[2] - start[2]), abs=3)
        t.land()
        assert not emu.flying and emu.x[2] == pytest.approx(start[2], abs=0.02)
        t.end()
    finally:
        emu.stop()


def test_emulator_limits_and_replies(lab_scene):
    port = free_udp_port()
    emu = TelloEmulator(lab_scene, LINK_HOST, 0, port, 0, TelloSimConfig(time_scale=10.0)).start()
    try:
        with TelloClient(LINK_HOST, emu.port, state_port=port, video_port=None, local_host=LINK_HOST,
                         timeout_s=0.3, retries=0) as c:
            with pytest.raises(LinkError, match="no reply"):
                c.send("takeoff")  # before "command": ignored, as the drone does
            c.connect()
            st = c.wait_state(2.0)
            assert isinstance(st, TelloState) and st.sdk == "3.0"
            for bad in ("go 10 10 10 50", "go 100 0 0 5", "forward 600", "cw 0", "speed 200", "rc 0 0 0"):
                with pytest.raises(LinkError, match=r"answered 'error"):
                    c.send(bad)
            with pytest.raises(LinkError, match=r"answered 'error Motor stop'"):
                c.send("forward 50")
            with pytest.raises(LinkError, match=r"answered 'unknown command: flip'"):
                c.send("flip")
            assert c.query("sdk") == "30"
    finally:
        emu.stop()


@pytest.mark.slow
def test_autoland_after_15_s_without_commands(lab_scene, monkeypatch):
    now = [0.0]
    port = free_udp_port()
    emu = TelloEmulator(lab_scene, LINK_HOST, 0, port, 0, TelloSimConfig(), clock=lambda: now[0])
    with TelloClient(LINK_HOST, emu.port, state_port=port, video_port=None, local_host=LINK_HOST,
                     timeout_s=5.0, retries=0, keepalive_s=14.0) as c:
        def call(cmd):
            out = {}
            th = threading.Thread(target=lambda: out.setdefault("r", c.send(cmd)))
            th.start()
            while th.is_alive():
                now[0] += 0.01
                emu.poll()
            return out.get("r")
        call("command")
        assert call("takeoff") == "ok"
        for _ in range(int(14.0 / 0.01)):  # 14 s of emulator time: still flying
            now[0] += 0.01
            emu.poll()
        assert emu.flying
        for _ in range(int(4.0 / 0.01)):
            now[0] += 0.01
            emu.poll()
        assert emu.autolanded and not emu.flying
    emu.stop()


@pytest.mark.slow
def test_video_through_the_client(lab_scene, monkeypatch):
    # the drone lands by itself 15 s (wall) after the last command; on a loaded machine the wait for
    # the first frames can take that long, and the check below renders at the final pose: keep it
    # flying here (the auto-landing has its own test above)
    import heteronav.links.tello_sim as tello_sim

    monkeypatch.setattr(tello_sim, "TELLO_AUTOLAND_S", 600.0)
    vport, sport = free_udp_port(), free_udp_port()
    emu = TelloEmulator(lab_scene, LINK_HOST, 0, sport, vport, TelloSimConfig(time_scale=2.0, noise_sigma=0.0,
                                                                             width_px=160, height_px=120))
    with TelloClient(LINK_HOST, emu.port, state_port=sport, video_port=vport, local_host=LINK_HOST,
                     timeout_s=2.0, retries=0) as c:
        emu.start()
        try:
            c.connect()
            c.takeoff()
            c.streamon()
            frame = c.wait_frame(2, 30.0)
            assert frame is not None and frame.shape == (120, 160, 3)
        finally:
            emu.stop()
        # independent check: the decoded frame against a render at the emulator's final pose
        truth = emu.render_frame()
        assert np.abs(frame.astype(int) - truth.astype(int)).mean() < 12
        assert c.decoder.corrupt == 0


def test_broken_video_stream():
    from heteronav.links.video import H264Decoder, H264Encoder, VideoError, nal_types, packetize

    rng = np.random.default_rng(0)
    enc = H264Encoder(64, 48, gop=5)
    ys, xs = np.mgrid[0:48, 0:64]
    frames = [np.dstack([(xs * 4 + 3 * k) % 256, ys * 5, np.full_like(xs, 80)]).astype(np.uint8) for k in range(12)]
    chunks = [enc.encode(f) for f in frames]
    # missing SPS/PPS: drop the parameter sets from the stream
    dec = H264Decoder(max_bytes_without_sps=500)
    with pytest.raises(VideoError, match=r"^video: no SPS/PPS"):
        for ch in chunks[1:]:
            if {7, 8} & set(nal_types(ch)):
                ch = ch[:0]
            dec.feed(ch + bytes(rng.integers(0, 255, 200, dtype=np.uint8)))
    # a cut packet: half of frame 2 lost; decoding carries on and frames still come
    dec = H264Decoder()
    got = []
    for k, ch in enumerate(chunks):
        parts = packetize(ch, 100)
        if k == 2:
            parts = parts[: len(parts) // 2]
        for p in parts:
            got += dec.feed(p)
    assert len(got) >= 8
    np.testing.assert_allclose(got[-1].astype(float).mean(), frames[-2].astype(float).mean(), atol=8)


def test_wrong_host_or_port_is_named():
    with pytest.raises(InputError, match=r"^host:"):
        TelloClient("", 8889)
    with pytest.raises(InputError, match=r"^port:"):
        TelloClient(LINK_HOST, 70000, state_port=0, video_port=None, local_host=LINK_HOST)


@pytest.mark.slow
def test_landing_loop_over_the_link_closes_on_the_marker(lab_scene):
    """Over the link (lockstep emulator, H.264 frames, rc set points) the UAV closes on the marker.

    The truth is the emulator's own state; the loop only sees frames and state packets.
    """
    from heteronav.links.tello_landing import land_over_tello
    from heteronav.mission.landing import LandingConfig, UgvMotion
    from heteronav.mission.landing.measurement import LandingCameraConfig

    u = lab_scene.truth.ugv
    motion = UgvMotion.stationary([u.x_m, u.y_m, u.yaw_rad], 10.0)
    start = (u.x_m + 0.25, u.y_m - 0.1, 1.5)
    vport, sport = free_udp_port(), free_udp_port()
    emu = TelloEmulator(lab_scene, LINK_HOST, 0, sport, vport,
                        TelloSimConfig(start_xyz=start, lockstep=True, video_fps=15.0, battery_start=19),
                        rng=1, ugv_motion=motion)
    cfg = LandingConfig(camera=LandingCameraConfig(frame_rate_hz=15.0), max_time_s=2.0)
    with TelloClient(LINK_HOST, emu.port, state_port=sport, video_port=vport, local_host=LINK_HOST,
                     timeout_s=5.0, retries=2) as c:
        emu.start()
        try:
            c.connect()
            c.streamon()
            res = land_over_tello(c, u.spec, cfg, lockstep=True)
            # rc is fire-and-forget UDP: give the emulator's thread time to take the last one in
            # before it stops (CI once counted 30 of 31 when it stopped first).
            deadline = time.monotonic() + 2.0
            while len(emu.rc_wall) < res.frames + 1 and time.monotonic() < deadline:
                time.sleep(0.01)
        finally:
            emu.stop()
    assert res.frames == 30 and res.detections >= 15
    assert np.hypot(*(emu.x[:2] - [u.x_m, u.y_m])) < 0.10  # from 27 cm away
    assert len(emu.rc_wall) == res.frames + 1  # lockstep: a frame per rc command (and the first rc)
