"""Each rule of the landing state machine, on synthetic inputs."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.mission.landing.fsm import HEIGHT_TOLERANCE_M, FlightState, FsmConfig, FsmInputs, LandingFsm

C = FsmConfig()
DT = 0.01


def inputs(t, h, age=0.0, err=0.005, rel=0.01, speed=0.0, yaw_rate=0.0, std=0.005, battery=0.1):
    return FsmInputs(t, h, age, err, rel, speed, yaw_rate, std, battery)


def fly(fsm, t0, t1, **kw):
    """Step the FSM from t0 to t1, integrating the height set point as the simulation does."""
    h = kw.pop("h")
    outs = []
    t = t0
    while t < t1 - 1e-9:
        out = fsm.step(inputs(t, h, **kw))
        if not out.hold:
            step = out.rate_m_s * DT
            h = max(h - step, out.target_height_m) if out.target_height_m < h else min(h + step, out.target_height_m)
        outs.append((t, out, h))
        t += DT
    return outs, h


def test_search_to_track_on_detection_only():
    fsm = LandingFsm()
    assert fsm.step(inputs(0.0, 1.3, age=math.inf, err=math.nan)).state is FlightState.SEARCH
    assert fsm.step(inputs(0.1, 1.3, age=C.max_blind_s + 0.01)).state is FlightState.SEARCH
    assert fsm.step(inputs(0.2, 1.3, age=0.0)).state is FlightState.TRACK


def test_moving_ugv_with_a_full_battery_is_tracked_not_landed_on():
    fsm = LandingFsm()
    outs, _ = fly(fsm, 0.0, 10.0, h=C.track_height_m, speed=0.3, battery=0.9)
    assert {o.state for _, o, _ in outs} == {FlightState.TRACK}


def test_low_battery_lands_on_the_moving_platform():
    fsm = LandingFsm()
    fly(fsm, 0.0, 3.0, h=C.track_height_m, speed=0.3, battery=0.9)
    assert fsm.state is FlightState.TRACK
    outs, _ = fly(fsm, 3.0, 4.0, h=C.track_height_m, speed=0.3, battery=C.battery_low_fraction - 0.01)
    assert fsm.state is FlightState.DESCEND
    assert "battery low" in fsm.transitions[-1].reason
    # Stable for far longer than the window already: it descends as soon as the battery is low.
    assert fsm.transitions[-1].t_s == pytest.approx(3.0, abs=DT / 2)


def test_stationary_ugv_is_landed_on_with_a_full_battery():
    fsm = LandingFsm()
    fly(fsm, 0.0, 1.0, h=C.track_height_m, speed=0.0, battery=0.9)
    assert fsm.state is FlightState.DESCEND
    assert "UGV stationary" in fsm.transitions[-1].reason


@pytest.mark.parametrize("bad", [dict(err=0.05), dict(rel=0.2), dict(std=0.05), dict(age=0.3)])
def test_no_descent_unless_the_relative_motion_is_stable(bad):
    fsm = LandingFsm()
    outs, _ = fly(fsm, 0.0, 5.0, h=C.track_height_m, speed=0.0, **bad)
    assert fsm.state in (FlightState.TRACK, FlightState.SEARCH)
    assert all(o.target_height_m >= C.track_height_m for _, o, _ in outs)


def test_unstable_moment_restarts_the_stability_window():
    fsm = LandingFsm()
    fly(fsm, 0.0, 0.7, h=C.track_height_m, speed=0.0)
    fsm.step(inputs(0.7, C.track_height_m, err=0.05, speed=0.0))
    fly(fsm, 0.71, 1.4, h=C.track_height_m, speed=0.0)
    assert fsm.state is FlightState.TRACK
    fly(fsm, 1.4, 1.6, h=C.track_height_m, speed=0.0)
    assert fsm.state is FlightState.DESCEND


def _descending(speed=0.0):
    fsm = LandingFsm()
    _, h = fly(fsm, 0.0, 1.0, h=C.track_height_m, speed=speed, battery=0.1)
    assert fsm.state is FlightState.DESCEND
    return fsm, h


def test_no_blind_descent_holds_then_aborts_and_climbs_back():
    fsm, h = _descending()
    outs, h = fly(fsm, 1.0, 1.5, h=h)
    h_seen = h
    # Marker unseen: the set point freezes (hold), the UAV does not sink further.
    outs, h = fly(fsm, 1.5, 1.5 + C.lost_timeout_s, h=h, age=C.max_blind_s + 0.05)
    assert all(o.hold for _, o, _ in outs if o.state is FlightState.DESCEND)
    assert h == pytest.approx(h_seen)
    outs, h = fly(fsm, 2.5, 2.6, h=h, age=C.lost_timeout_s + 0.1)
    assert fsm.state is FlightState.ABORT and fsm.aborts == 1
    # Re-acquire: climbs to the track height; marker unseen there -> search, seen -> track.
    outs, h = fly(fsm, 2.6, 5.0, h=h, age=C.lost_timeout_s + 0.1)
    assert fsm.state is FlightState.SEARCH
    assert h >= C.track_height_m - HEIGHT_TOLERANCE_M
    fly(fsm, 5.0, 5.1, h=h, age=0.0)
    assert fsm.state is FlightState.TRACK


def test_abort_climbs_back_to_track_when_the_marker_is_seen_again():
    fsm, h = _descending()
    fly(fsm, 1.0, 1.1, h=h, err=C.abort_error_m + 0.01)
    assert fsm.state is FlightState.ABORT
    fly(fsm, 1.1, 3.0, h=h, age=0.0)
    back = [tr for tr in fsm.transitions if tr.source is FlightState.ABORT]
    assert back and back[0].target is FlightState.TRACK and "marker seen" in back[0].reason


def test_descent_stops_at_the_safety_height_until_locked():
    fsm, h = _descending()
    outs, h = fly(fsm, 1.0, 4.0, h=h, err=0.04)  # stable enough to descend, not to commit
    assert min(hh for _, _, hh in outs) >= C.safety_height_m - 1e-9
    assert fsm.state is FlightState.ABORT
    assert "no lock at the safety height" in fsm.transitions[-1].reason


def test_land_is_entered_only_locked_at_the_safety_height_and_commits_below_the_visible_height():
    fsm, h = _descending()
    outs, h = fly(fsm, 1.0, 3.0, h=h)
    land = [tr for tr in fsm.transitions if tr.target is FlightState.LAND]
    assert land and fsm.state is FlightState.LAND
    # Below the visible height the marker cannot be fully seen: no abort for a stale detection.
    outs, h = fly(fsm, 3.0, 3.2, h=C.marker_visible_height_m - 0.05, age=0.5)
    assert fsm.state is FlightState.LAND


def test_land_aborts_when_the_marker_is_lost_above_the_visible_height():
    fsm, h = _descending()
    fly(fsm, 1.0, 3.0, h=h)
    assert fsm.state is FlightState.LAND
    fsm.step(inputs(3.0, C.marker_visible_height_m + 0.05, age=C.max_blind_s + 0.05))
    assert fsm.state is FlightState.ABORT


def test_moving_ugv_with_full_battery_aborts_a_descent_begun_while_it_stood():
    fsm, h = _descending(speed=0.0)
    fsm.step(inputs(1.0, h, speed=0.3, battery=0.9))
    assert fsm.state is FlightState.ABORT


@given(st.lists(st.tuples(st.floats(0.0, 0.5), st.floats(0.0, 0.1), st.booleans(), st.floats(0.0, 0.4),
                          st.floats(0.05, 0.5)), min_size=1, max_size=40))
@settings(max_examples=150, deadline=None)
def test_never_below_the_safety_height_outside_land_and_land_only_with_a_fresh_lock(segments):
    """Random input histories: the set point never drops below the safety height except in land,
    land is entered only with a detection younger than max_blind_s, and never lowered blind."""
    fsm = LandingFsm()
    h, t = C.search_height_m, 0.0
    for age, err, moving, battery_drop, dur in segments:
        kw = dict(age=age, err=err, speed=0.3 if moving else 0.0, battery=0.25 - battery_drop)
        outs, h_new = fly(fsm, t, t + dur, h=h, **kw)
        for (_, o, hh) in outs:
            if o.state is not FlightState.LAND:
                assert hh >= C.safety_height_m - 1e-9
            if age > C.max_blind_s and o.state is not FlightState.LAND:
                assert o.hold or o.target_height_m >= C.track_height_m or o.state is FlightState.DESCEND and o.hold
        h, t = h_new, t + dur
    for tr in fsm.transitions:
        if tr.target is FlightState.LAND:
            assert tr.reason == "locked at the safety height"


def test_config_checks_ordering_and_hysteresis():
    with pytest.raises(InputError, match="safety_height_m"):
        FsmConfig(safety_height_m=1.0)
    with pytest.raises(InputError, match="abort_error_m"):
        FsmConfig(abort_error_m=0.01)
    with pytest.raises(InputError, match="descend_rate_m_s"):
        FsmConfig(descend_rate_m_s=0.0)
    with pytest.raises(InputError, match="config: expected an FsmConfig"):
        LandingFsm(config={})
