"""The 4x-area field (issue 15's scaling benchmark): the field's statistics over twice its side."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from heteronav.geometry.grid import GridSpec
from heteronav.sim.scenes import BUILTIN_SCENES, TEXTURE_SUPERSAMPLE, area_scaled, scene_config
from heteronav.sim.survey import plan_survey, scene_camera


def _flat_stand_in(cfg):
    """What plan_survey reads of a scene (its grid, its surface, its elevation), for a flat scene of
    ``cfg``'s size: the flight plan without generating the terrain (field4's takes a minute)."""
    grid = GridSpec.covering(cfg.width_m, cfg.height_m, cfg.resolution_m)
    return SimpleNamespace(config=cfg, grid=grid, surface_m=np.zeros((2, 2), np.float32),
                           truth=SimpleNamespace(terrain=SimpleNamespace(elevation=np.zeros((2, 2)))))


def test_field4_is_the_field_over_four_times_the_area():
    f, f4 = scene_config("field"), scene_config("field4")
    assert "field4" in BUILTIN_SCENES
    assert f4.width_m * f4.height_m == pytest.approx(4 * f.width_m * f.height_m)
    assert f4.width_m == pytest.approx(2 * f.width_m) and f4.height_m == pytest.approx(2 * f.height_m)
    for k in ("n_hills", "n_pits", "n_boxes", "n_walls"):  # the same density of hazards
        assert getattr(f4, k) == 4 * getattr(f, k), k
    same = [x.name for x in dataclasses.fields(f)
            if x.name not in ("name", "width_m", "height_m", "n_hills", "n_pits", "n_boxes", "n_walls",
                              "min_start_goal_m")]
    for k in same:  # sizes, heights, texture, camera, flight, noise and hazard rules unchanged
        assert getattr(f4, k) == getattr(f, k), k
    assert f4.min_start_goal_m == pytest.approx(2 * f.min_start_goal_m)
    assert TEXTURE_SUPERSAMPLE["field4"] == TEXTURE_SUPERSAMPLE["field"]
    assert f4.grid_shape == (2 * f.grid_shape[0], 2 * f.grid_shape[1])


def test_field4_flies_about_four_times_the_shots():
    counts = {}
    for name in ("field", "field4"):
        cfg = scene_config(name)
        stand_in = _flat_stand_in(cfg)
        counts[name] = len(plan_survey(stand_in, scene_camera(stand_in), cfg.survey))
    assert counts["field"] == 288  # the field's survey (benchmarks/results/field_mission_field.md)
    # four times the area; the lawnmower's end shots make it a little more than 4x
    assert 4.0 <= counts["field4"] / counts["field"] <= 4.3


@pytest.mark.parametrize("scene, factor", [("field", 1), ("field", 4), ("lab", 9)])
def test_area_scaled_keeps_the_density(scene, factor):
    f = scene_config(scene)
    s = area_scaled(f, factor, f"f{factor}")
    assert s.width_m * s.height_m / (s.n_pits + s.n_hills) == pytest.approx(f.width_m * f.height_m / (f.n_pits + f.n_hills))
    assert s.name == f"f{factor}" and s.camera == f.camera and s.survey == f.survey
