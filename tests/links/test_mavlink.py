"""MAVLink rover link against the rover emulator: upload, read-back, faults, AUTO and GUIDED."""

from __future__ import annotations

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.io.exchange import Home, qgc_plan
from heteronav.links.errors import LinkError
from heteronav.links.mavlink import (
    DEG_E7, MavlinkLink, deg_e7, drive_over_mavlink, items_to_enu, mission_items, mission_items_from_plan,
)
from heteronav.links.rover_sim import RoverEmulator, RoverFaults, RoverSimConfig

from .conftest import CONFIGURED_HOSTS, LINK_HOST

pymavlink_module = pytest.importorskip("pymavlink", reason="the robots extra (pymavlink) is not installed")

HOME = Home()
FAST = dict(protocol_timeout_s=0.08, protocol_retries=5)


def path(n=12, length=3.0):
    s = np.linspace(0.0, length, n)
    return np.c_[s, 0.3 * np.sin(s)]


def emulator(faults=RoverFaults(), rng=0, **cfg):
    conf = RoverSimConfig(home=HOME, **{"time_scale": 50.0, **FAST, **cfg})
    CONFIGURED_HOSTS.append(LINK_HOST)
    return RoverEmulator(f"udpin:{LINK_HOST}:0", conf, faults=faults, rng=rng).start()


def link(emu, **kw):
    lk = MavlinkLink(f"udpout:{LINK_HOST}:{emu.port}", **{"timeout_s": 0.1, "retries": 5, **kw})
    lk.connect(timeout_s=5.0)
    return lk


def test_items_are_int_degrees_with_home_first():
    xy = path(5)
    items = mission_items(xy, HOME, 0.2)
    assert items[0].seq == 0 and items[0].x == deg_e7(HOME.lat_deg) and items[0].y == deg_e7(HOME.lon_deg)
    assert [it.seq for it in items] == list(range(6))
    assert all(isinstance(it.x, int) and isinstance(it.y, int) for it in items)
    # independent check: back to ENU through the geodesy inverse, within the 1e-7 deg quantisation (~1 cm)
    np.testing.assert_allclose(items_to_enu(items, HOME), xy, atol=0.012)
    assert all(it.param2 == 0.2 for it in items[1:])


def test_plan_export_gives_the_same_items_as_the_uploader():
    xy = path(7)
    a = mission_items(xy, HOME, 0.1)
    b = mission_items_from_plan(qgc_plan(xy, HOME, acceptance_radius_m=0.1))
    assert len(a) == len(b) and all(x.same_as(y) for x, y in zip(a, b))


def test_upload_then_read_back_matches():
    xy = path(20)
    items = mission_items(xy, HOME)
    emu = emulator()
    try:
        with link(emu, timeout_s=2.0) as lk:  # a loaded CI machine must not turn a slow reply into a retry
            stats = lk.upload_mission(items)
            back = lk.download_mission()
        assert stats.retries == 0
        assert len(back) == len(items) and all(x.same_as(y) for x, y in zip(back, items))
        assert emu.uploads_completed == 1
    finally:
        emu.stop()


def test_upload_with_loss_is_retried():
    items = mission_items(path(30), HOME)
    # The emulator's own re-request (its protocol timeout) would race the link's timeout and recover
    # some losses before the link notices, so how many retries the link counts would depend on the
    # machine's load. With the emulator's timeout out of the way, every lost request or item is the
    # link's to recover: about 12 of the ~62 upload messages are lost, so retries > 0 fails with
    # probability 0.8**62 ~ 1e-6, and 10 retries make a failed step ~0.36**11 ~ 1e-5.
    emu = emulator(RoverFaults(loss=0.2), rng=3, protocol_timeout_s=30.0)
    try:
        with link(emu, timeout_s=0.2, retries=10) as lk:
            stats = lk.upload_mission(items)
        assert stats.retries > 0
        assert len(emu.mission) == len(items) and all(x.same_as(y) for x, y in zip(emu.mission, items))
    finally:
        emu.stop()


def test_silent_peer_fails_naming_the_step_and_keeps_old_mission():
    old = mission_items(path(4), HOME)
    emu = emulator()
    try:
        with link(emu, retries=2, timeout_s=0.05) as lk:
            lk.upload_mission(old)
            emu.faults = RoverFaults(silent=True)
            with pytest.raises(LinkError, match=r"^mission upload: no MISSION_REQUEST for item 0 after 2 retries"):
                lk.upload_mission(mission_items(path(9), HOME))
            emu.faults = RoverFaults()
            back = lk.download_mission()
        assert len(back) == len(old) and all(x.same_as(y) for x, y in zip(back, old))
    finally:
        emu.stop()


def test_nack_fails_and_keeps_old_mission():
    old = mission_items(path(4), HOME)
    emu = emulator()
    try:
        with link(emu) as lk:
            lk.upload_mission(old)
            emu.faults = RoverFaults(nack_at_seq=3)
            with pytest.raises(LinkError, match=r"^mission upload: the vehicle rejected the mission "
                                                r"\(MAV_MISSION_INVALID_SEQUENCE\) after item 3"):
                lk.upload_mission(mission_items(path(9), HOME))
            emu.faults = RoverFaults()
            back = lk.download_mission()
        assert len(back) == len(old) and all(x.same_as(y) for x, y in zip(back, old))
        assert emu.uploads_failed == 1
    finally:
        emu.stop()


def test_stale_ack_is_ignored():
    items = mission_items(path(10), HOME)
    emu = emulator(RoverFaults(stale_ack=True))
    try:
        with link(emu) as lk:
            stats = lk.upload_mission(items)
            lk.arm()  # the stale COMMAND_ACK for DO_SET_MODE must not answer ARM
        assert stats.ignored >= 1
        assert len(emu.mission) == len(items) and all(x.same_as(y) for x, y in zip(emu.mission, items))
    finally:
        emu.stop()


def test_out_of_order_requests_are_served():
    items = mission_items(path(15), HOME)
    emu = emulator(RoverFaults(out_of_order=True), rng=5)
    try:
        with link(emu) as lk:
            lk.upload_mission(items)
        assert all(x.same_as(y) for x, y in zip(emu.mission, items))
    finally:
        emu.stop()


def test_request_beyond_the_end_is_an_error():
    emu = emulator(RoverFaults(request_beyond=True))
    try:
        with link(emu) as lk, pytest.raises(LinkError, match=r"^mission upload: the vehicle requested item 6 "
                                                             r"of a 6-item mission"):
            lk.upload_mission(mission_items(path(5), HOME))
    finally:
        emu.stop()


def test_no_vehicle_connect_times_out():
    from .conftest import free_udp_port

    lk = MavlinkLink(f"udpout:{LINK_HOST}:{free_udp_port()}", timeout_s=0.05, retries=1)
    try:
        with pytest.raises(LinkError, match=r"^connect: no HEARTBEAT"):
            lk.connect(timeout_s=0.3)
    finally:
        lk.close()


def test_bad_connection_string():
    with pytest.raises(InputError, match=r"^conn:"):
        MavlinkLink("nonsense")


@pytest.mark.parametrize("mode", ["auto", "guided"])
def test_drive_reaches_the_goal(mode):
    xy = path(8, 2.0)
    emu = emulator(start_pose=(0.0, 0.0, 0.0))
    try:
        res = drive_over_mavlink(f"udpout:{LINK_HOST}:{emu.port}", xy, HOME, mode=mode, speed_m_s=0.4,
                                 acceptance_radius_m=0.1, timeout_s=0.1, drive_timeout_s=30.0)
    finally:
        emu.stop()
    assert res.reached[-1] == len(xy)
    if mode == "auto":
        assert list(res.reached) == list(range(1, len(xy) + 1))
    # independent of the link: the emulator's own true pose at the end
    assert np.hypot(*(emu.pose[:2] - xy[-1])) <= 0.15
    assert res.goal_error_m <= 0.2


def test_deg_e7_quantisation():
    assert deg_e7(41.0347606) == 410347606
    assert abs(deg_e7(-83.3054654) / DEG_E7 + 83.3054654) < 1e-7


def test_mission_world_drives_and_returns_a_drive_record():
    from heteronav.links.mission_world import parse_ugv_spec, ugv_world
    from heteronav.mission.steps import StepSkipped

    with pytest.raises(InputError, match=r"^--ugv:"):
        parse_ugv_spec("tello:1")
    xy = path(6, 1.5)
    emu = emulator(start_pose=(0.0, 0.0, 0.5))
    try:
        world = ugv_world(f"mavlink:udpout:{LINK_HOST}:{emu.port}", timeout_s=0.1, drive_timeout_s=30.0)
        rec = world.drive_path(xy, 0.4, HOME)
    finally:
        emu.stop()
    assert rec.status == "ok" and np.all(np.diff(rec.t_s) >= 0)
    assert np.hypot(*(rec.estimated_pose[-1, :2] - xy[-1])) <= 0.05
    # the reported heading is the emulator's own (ENU yaw), within the report's 0.01 deg
    assert abs(np.angle(np.exp(1j * (rec.estimated_pose[-1, 2] - emu.pose[2])))) < 1e-3
    with pytest.raises(StepSkipped, match=r"^land:"):
        world.land()
