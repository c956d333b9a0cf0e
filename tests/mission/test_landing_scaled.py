"""The landing scaled to the UGV's marker: outdoor UGVs carry markers 2-3x the lab's."""

import dataclasses

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.mission.landing import LandingConfig, LandingStatus, simulate_landing
from heteronav.mission.landing.loop import REFERENCE_MARKER_SIZE_M
from heteronav.mission.landing.world import random_ugv_motion


def test_the_reference_marker_keeps_the_configuration():
    c = LandingConfig()
    assert c.scaled_to_marker(REFERENCE_MARKER_SIZE_M) is c


def test_lengths_scale_with_the_marker_and_the_touchdown_limits_do_not():
    c = LandingConfig()
    s = c.scaled_to_marker(3 * REFERENCE_MARKER_SIZE_M)
    for name in ("search_height_m", "track_height_m", "safety_height_m", "marker_visible_height_m",
                 "stable_error_m", "land_error_m", "abort_error_m"):
        assert getattr(s.fsm, name) == pytest.approx(3 * getattr(c.fsm, name)), name
    assert s.max_time_s == pytest.approx(3 * c.max_time_s)
    assert s.fsm.land_rate_m_s == c.fsm.land_rate_m_s and s.touchdown == c.touchdown and s.params == c.params
    assert s.fsm.descend_rate_m_s == pytest.approx(2 * c.fsm.descend_rate_m_s)  # bounded at 2x
    # the same picture: the marker's side in pixels at the tracking height does not change
    assert s.fsm.track_height_m / (3 * REFERENCE_MARKER_SIZE_M) == pytest.approx(c.fsm.track_height_m / REFERENCE_MARKER_SIZE_M)
    # still a valid configuration (its own checks ran on construction)
    assert dataclasses.replace(s) == s


@pytest.mark.parametrize("bad", [0.0, -0.1, np.nan])
def test_a_bad_marker_size_is_named(bad):
    with pytest.raises(InputError, match="^marker_size_m"):
        LandingConfig().scaled_to_marker(bad)


@pytest.mark.slow
def test_lands_on_an_outdoor_ugv_at_its_mission_speed():
    """scene1's UGV carries a 0.30 m marker and the mission drives it at 1 m/s (3x the lab's)."""
    from heteronav.sim import load_scene
    from heteronav.sim.render import skip_map

    scene = load_scene("scene1", 0)
    spec = scene.truth.ugv.spec
    cfg = LandingConfig().scaled_to_marker(spec.marker_size_m)
    motion = random_ugv_motion(scene, "straight", 1.0, cfg.max_time_s, 1)
    x, y = motion.pose[0, :2]
    start = [x + 0.4, y, cfg.fsm.search_height_m + spec.height_m]
    res = simulate_landing(scene, motion, start, rng=2, config=cfg, skip=skip_map(scene, ground_only=True))
    assert res.status is LandingStatus.LANDED, res.reason
    # independent check: the touchdown point against the true UGV pose at that time, on the roof
    ugv = motion.pose_at(res.time_s)
    err = float(np.hypot(*(res.touchdown_uav_xy_m - ugv[:2])))
    assert err == pytest.approx(res.error_m, abs=1e-9)
    assert err < 0.5 * spec.marker_size_m
    assert res.ugv_speed_m_s == pytest.approx(1.0, abs=1e-6)
