"""Independent check with MAVSDK (its own C++ mission protocol and its QGroundControl plan import)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from heteronav.io.exchange import Home, qgc_plan
from heteronav.links.mavlink import MavlinkLink, mission_items, mission_items_from_plan
from heteronav.links.rover_sim import RoverEmulator, RoverSimConfig

from .conftest import LINK_HOST

pymavlink_module = pytest.importorskip("pymavlink", reason="the robots extra (pymavlink) is not installed")

mavsdk = pytest.importorskip("mavsdk", reason="mavsdk (the robots-test extra) is not installed")

HOME = Home()


@pytest.fixture()
def rover():
    emu = RoverEmulator(f"udpin:{LINK_HOST}:0", RoverSimConfig(home=HOME, time_scale=20.0)).start()
    yield emu
    emu.stop()


def _system(port):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpout://{LINK_HOST}:{port}")
    system = m.first_autopilot(10.0)
    assert system is not None, "MAVSDK did not discover the rover emulator"
    return m, MissionRaw(system)


#: MAV_FRAME_GLOBAL_INT (5) and GLOBAL_RELATIVE_ALT_INT (6) mean the same as GLOBAL (0) and
#: GLOBAL_RELATIVE_ALT (3) in a MISSION_ITEM_INT (MAVLink deprecates the _INT variants).
SAME_FRAME = {5: 0, 6: 3}


def _same(ours, theirs):
    assert len(ours) == len(theirs)
    for a, b in zip(ours, theirs):
        fa, fb = SAME_FRAME.get(a.frame, a.frame), SAME_FRAME.get(b.frame, b.frame)
        assert (a.seq, fa, a.command, a.x, a.y) == (b.seq, fb, b.command, b.x, b.y)
        assert a.param2 == pytest.approx(b.param2) and a.z == pytest.approx(b.z)


@pytest.mark.slow
def test_mavsdk_reads_our_upload_and_we_read_theirs(rover, tmp_path):
    xy = np.c_[np.linspace(0, 3, 10), np.linspace(0, 1, 10)]
    ours = mission_items(xy, HOME, 0.2)
    with MavlinkLink(f"udpout:{LINK_HOST}:{rover.port}", timeout_s=0.2) as lk:
        lk.connect()
        lk.upload_mission(ours)
    m, mr = _system(rover.port)
    try:
        theirs = mr.download_mission()
        _same(ours, theirs)
        # MAVSDK's import of our .plan export against our own reading of it
        plan_path = tmp_path / "path.plan"
        plan_path.write_text(json.dumps(qgc_plan(xy, HOME, acceptance_radius_m=0.2)))
        imported = mr.import_qgroundcontrol_mission(str(plan_path)).mission_items
        ours_plan = mission_items_from_plan(json.loads(plan_path.read_text()))
        # for an ArduPilot plan MAVSDK puts the planned home first as item 0, as our uploader does
        _same(ours_plan, imported)
        # MAVSDK uploads; our download reads it back
        mr.upload_mission(imported)
    finally:
        m.destroy()
    with MavlinkLink(f"udpout:{LINK_HOST}:{rover.port}", timeout_s=0.2) as lk:
        lk.connect()
        back = lk.download_mission()
    _same(back, imported)
