"""Closed-loop landings in the lab scene, judged against the simulator's truth."""

import dataclasses

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.mission.landing import LandingConfig, LandingStatus, UgvMotion, simulate_landing
from heteronav.mission.landing.measurement import LandingCameraConfig
from heteronav.mission.landing.trials import run_trials
from heteronav.mission.landing.fsm import STATE_CODES, FlightState
from heteronav.mission.landing.plot import plot_landing
from heteronav.mission.landing.stage import land_stage
from heteronav.sim.render import skip_map
from heteronav.vehicles.control.pid import CascadedPidGains, PidAxisGains

FAST = LandingConfig(camera=LandingCameraConfig(frame_rate_hz=15.0), max_time_s=20.0)
SAFETY = FAST.fsm.safety_height_m
LAND = STATE_CODES[FlightState.LAND]


def straight(speed, start=(0.5, 0.45), heading=0.6, duration=30.0):
    t = np.linspace(0.0, duration, 301)
    d = np.array([np.cos(heading), np.sin(heading)])
    xy = np.asarray(start) + speed * t[:, None] * d
    return UgvMotion(t, np.column_stack([xy, np.full_like(t, heading)]))


@pytest.fixture(scope="module")
def skip(lab_scene):
    return skip_map(lab_scene, ground_only=True)


@pytest.fixture(scope="module")
def moving(lab_scene, skip):
    return simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=4, config=FAST, skip=skip)


def _true_height(res):
    return res.column("uav_z_m") - res.column("roof_z_m")


def test_lands_on_the_moving_ugv(moving):
    assert moving.status is LandingStatus.LANDED and moving.success, moving.reason
    assert moving.error_m < 0.03
    # Independent check of the error: the touchdown point against the true UGV pose at that time.
    ugv = straight(0.3).pose_at(moving.time_s)
    assert np.hypot(*(moving.touchdown_uav_xy_m - ugv[:2])) == pytest.approx(moving.error_m, abs=1e-9)
    assert moving.ugv_speed_m_s == pytest.approx(0.3, abs=1e-6)
    states = [tr.target for tr in moving.transitions]
    assert states[-3:] == [FlightState.DESCEND, FlightState.LAND, FlightState.LANDED]
    assert moving.sink_speed_m_s < FAST.touchdown.max_vertical_speed_m_s
    assert moving.log.shape[1] == 21 and np.all(np.diff(moving.column("t_s")) > 0)


def _after_land_abort(state):
    """Rows of an abort that began during the final descent (the UAV is still below the safety
    height while it reverses its sink)."""
    out = np.zeros(len(state), bool)
    for k in range(1, len(state)):
        if state[k] == STATE_CODES[FlightState.ABORT] and (state[k - 1] == LAND or out[k - 1]):
            out[k] = True
    return out


def test_never_below_the_safety_height_outside_the_final_descent(moving):
    state = moving.column("state")
    not_land = state != LAND
    assert np.all(moving.column("height_ref_m")[not_land] >= SAFETY - 1e-9)
    # The true height follows within a few centimetres (PID lag, roof estimate).
    ok = not_land & ~_after_land_abort(state)
    assert np.all(_true_height(moving)[ok] >= SAFETY - 0.06)


def test_marker_loss_aborts_then_reacquires_and_lands(lab_scene, skip):
    cfg = dataclasses.replace(FAST, occlusions_s=((2.6, 4.2),))
    res = simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=4, config=cfg, skip=skip)
    assert res.aborts >= 1
    assert res.success, res.reason
    t = res.column("t_s")
    t_hold = 2.6 + FAST.fsm.max_blind_s + FAST.camera.latency_s
    blind = (t >= t_hold) & (t < 4.2)
    h = _true_height(res)
    # Once the detection is stale the set point freezes: the UAV stops sinking (within the
    # controller's settling), then aborts and climbs; it never goes below the safety height.
    assert h[blind].min() >= h[np.searchsorted(t, t_hold)] - 0.05
    assert h[blind].min() >= SAFETY - 0.06
    reasons = [tr.reason for tr in res.transitions]
    assert any("lost" in r for r in reasons)
    assert res.transitions[-1].target is FlightState.LANDED


def test_full_battery_and_moving_ugv_never_descends(lab_scene, skip):
    cfg = dataclasses.replace(FAST, max_time_s=5.0, battery=dataclasses.replace(FAST.battery, start_fraction=0.9))
    res = simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=5, config=cfg, skip=skip)
    assert res.status is LandingStatus.TIMEOUT and not res.success
    assert np.isnan(res.error_m)
    assert FlightState.DESCEND not in [tr.target for tr in res.transitions]
    assert FlightState.TRACK in [tr.target for tr in res.transitions]


def test_diverging_controller_is_a_status_not_an_exception(lab_scene, skip):
    wild = CascadedPidGains(roll=PidAxisGains(kp=4e5, kd=0.0), pitch=PidAxisGains(kp=4e5, kd=0.0))
    cfg = dataclasses.replace(FAST, gains=wild, max_time_s=3.0)
    res = simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=0, config=cfg, skip=skip)
    assert res.status is LandingStatus.DIVERGED and "diverged" in res.reason


def test_same_seed_same_run(lab_scene, skip):
    cfg = dataclasses.replace(FAST, max_time_s=0.6)
    a = simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=9, config=cfg, skip=skip)
    b = simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=9, config=cfg, skip=skip)
    assert np.array_equal(a.log, b.log, equal_nan=True)


def test_bad_inputs_name_the_argument(lab_scene, skip):
    with pytest.raises(InputError, match="uav_start_xyz"):
        simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 0.3], rng=0, config=FAST, skip=skip)
    with pytest.raises(InputError, match="uav_start_xyz: expected shape"):
        simulate_landing(lab_scene, straight(0.3), [0.8, 0.3], rng=0, config=FAST, skip=skip)
    with pytest.raises(InputError, match="ugv_motion"):
        simulate_landing(lab_scene, [[0, 0, 0]], [0.8, 0.3, 1.5], rng=0, config=FAST, skip=skip)
    with pytest.raises(InputError, match="config"):
        simulate_landing(lab_scene, straight(0.3), [0.8, 0.3, 1.5], rng=0, config={}, skip=skip)
    with pytest.raises(InputError, match="t_s"):
        UgvMotion([0.0, 0.0], np.zeros((2, 3)))
    with pytest.raises(InputError, match="occlusions_s"):
        LandingConfig(occlusions_s=((2.0, 1.0),))


def test_landing_plot_draws_both_tracks(moving):
    img = plot_landing(moving, "test")
    assert img.shape == (580, 1110, 3) and img.dtype == np.uint8
    blue = np.all(img == (30, 90, 220), axis=2).sum()
    red = np.all(img == (210, 40, 40), axis=2).sum()
    assert blue > 200 and red > 200


def test_monte_carlo_study_reports_its_statistics(lab_scene):
    cfg = dataclasses.replace(FAST, camera=LandingCameraConfig(frame_rate_hz=15.0))
    study = run_trials(lab_scene, 1, 0.1, "curved", rng=3, config=cfg)
    d = study.as_dict()
    assert d["trials"] == 1 and len(d["per_trial"]) == 1
    assert d["success_rate"] == 1.0 and d["median_error_m"] < 0.03
    assert d["per_trial"][0]["ugv_speed_m_s"] == 0.1
    assert d["per_trial"][0]["ugv_speed_at_touchdown_m_s"] == pytest.approx(0.1, abs=1e-6)
    with pytest.raises(InputError, match="n_trials"):
        run_trials(lab_scene, 0, 0.1, "curved", rng=3, config=cfg)


def test_latency_longer_than_a_frame_still_lands(lab_scene, skip):
    # 0.1 s latency at 15 frames/s (a 67 ms period): two detections in flight, each applied at its
    # capture time. (Latency plus a frame period must stay under the FSM's max_blind_s, 0.2 s.)
    cfg = dataclasses.replace(FAST, camera=LandingCameraConfig(frame_rate_hz=15.0, latency_s=0.1))
    res = simulate_landing(lab_scene, straight(0.0), [0.8, 0.3, 1.5], rng=4, config=cfg, skip=skip)
    assert res.status is LandingStatus.LANDED, res.reason


def test_land_stage_runs_at_60_frames_per_second(tmp_path):
    # Used to fail: the default 30 ms latency exceeds the 16.7 ms frame period.
    out = land_stage(1, 0.0, seed=1, frame_rate_hz=60.0, json_out=tmp_path / "l.json")
    d = out.study.as_dict()
    assert d["success_rate"] == 1.0 and d["median_error_m"] < 0.03
    assert out.json_path.is_file()
