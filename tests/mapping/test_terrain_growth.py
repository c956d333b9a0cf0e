"""Issue 15 (terrain's growth): the rig pairs' disparity range from the flight height, and the layers
built from the fused grid without a point per cell."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.geometry.grid import GridSpec
from heteronav.mapping.parallel_tasks import min_disparity

SMALL = {"camera.width_px": 240, "camera.height_px": 180, "survey.overlap": 0.6}


@given(f=st.floats(100, 5000), b=st.floats(0.01, 2.0), h=st.floats(0.5, 200.0), r=st.floats(0.05, 0.9),
       rel=st.floats(-1.0, 1.0))
@settings(max_examples=200, deadline=None)
def test_min_disparity_keeps_the_ground_within_the_relief(f, b, h, r, rel):
    """Every depth from (1 - r) h to (1 + r) h is within [min_disparity, ceil(f b / ((1 - r) h))]."""
    lo = min_disparity(f, b, h, r)
    hi = int(np.ceil(f * b / ((1 - r) * h)))
    assert isinstance(lo, int) and 0 <= lo <= hi
    depth = h * (1 + r * rel)  # anywhere from the top of an obstacle to the bottom of a pit
    assert lo <= f * b / depth <= hi + 1e-9
    assert lo >= int(np.floor(f * b / ((1 + r) * h)))  # and no lower than the deepest ground needs


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    from heteronav.sim import load_scene
    from heteronav.sim.survey_tasks import render_survey_folder

    out = tmp_path_factory.mktemp("growth_survey")
    render_survey_folder(load_scene("lab", **SMALL), out, max_shots=2)
    return out


@pytest.mark.slow
def test_min_disparity_leaves_the_matches_of_the_ground(survey):
    """The terrain stage's range (half the height above and below the ground) holds every true
    disparity of a lab pair, and the survey preset's disparities there are those of the full range
    (within a tenth of a pixel on all but a few pixels) and as close to the simulator's."""
    from heteronav.io.survey_folder import read_survey_folder
    from heteronav.mapping.motion_stereo import MATCH_POST
    from heteronav.mapping.parallel_tasks import pair_disparity_task
    from heteronav.mapping.terrain_stage import RELIEF_FRACTION

    sf = read_survey_folder(survey, check_overlap=False)
    pair = sf.pairs[0]
    z = {r.image: r for r in sf.telemetry}[pair.left_shot].z_m
    hi = int(np.ceil(pair.focal_px * pair.baseline_m / ((1 - RELIEF_FRACTION) * z)))
    lo = min_disparity(pair.focal_px, pair.baseline_m, z, RELIEF_FRACTION)
    assert lo > 0
    truth = np.load(survey / "stereo" / f"{pair.name}_disparity.npy")
    t = truth[np.isfinite(truth)]
    assert lo <= t.min() and t.max() <= hi
    base = (str(pair.left_image), str(pair.right_image), hi, pair.focal_px, pair.baseline_m)
    full = pair_disparity_task(base, post=MATCH_POST)
    cut = pair_disparity_task(base + (lo,), post=MATCH_POST)
    both = np.isfinite(full) & np.isfinite(cut)
    assert both.sum() >= 0.98 * np.isfinite(full).sum()
    assert np.mean(np.abs(full[both] - cut[both]) > 0.1) < 0.01
    ok = both & np.isfinite(truth)
    err_full = np.median(np.abs(full[ok] - truth[ok]))
    err_cut = np.median(np.abs(cut[ok] - truth[ok]))
    assert err_cut <= err_full + 0.02 and err_cut < 0.5


@given(seed=st.integers(0, 2**32 - 1), unknown=st.floats(0.0, 0.9))
@settings(max_examples=40, deadline=None)
def test_one_point_fusion_is_fuse_weighted_of_one_point_per_cell(seed, unknown):
    """The grid arithmetic gives fuse_weighted's floats for one point per known cell."""
    from heteronav.mapping.terrain_build import fuse_weighted
    from heteronav.mapping.terrain_stream import _one_point_fusion

    rng = np.random.default_rng(seed)
    grid = GridSpec((13, 17), 0.07, (1.3, 5.1))
    elev = rng.normal(0.0, 3.0, grid.shape).astype(np.float32)
    var = np.exp(rng.uniform(-14, 2, grid.shape)).astype(np.float32)
    elev[rng.random(grid.shape) < unknown] = np.nan
    var[~np.isfinite(elev)] = np.nan
    known = np.isfinite(elev)
    if not known.any():
        return
    rc = np.argwhere(known)
    pts = np.c_[grid.cell_to_world(rc.astype(float)), elev[known].astype(float)]
    e_ref, v_ref, _ = fuse_weighted([pts], [var[known].astype(float)], grid, 1)
    e, v = _one_point_fusion(elev.copy(), var.copy())
    assert np.array_equal(e, e_ref, equal_nan=True) and np.array_equal(v, v_ref, equal_nan=True)


@given(seed=st.integers(0, 2**32 - 1), band=st.integers(1, 60), unknown=st.floats(0.0, 0.5),
       with_extra=st.booleans(), slope_w=st.floats(0.01, 0.3), step_w=st.floats(0.02, 0.5))
@settings(max_examples=30, deadline=None)
def test_terrain_map_in_bands_is_the_whole_grids_map(seed, band, unknown, with_extra, slope_w, step_w):
    """Bands of rows with a halo give terrain_map_from_elevation's layers (the roughness to 1e-6 m:
    its running mean starts elsewhere), with unknown patches, pits and steps."""
    from heteronav.mapping.terrain import HazardRules, terrain_map_from_elevation
    from heteronav.mapping.terrain_build import terrain_map_in_bands

    rng = np.random.default_rng(seed)
    grid = GridSpec((int(rng.integers(20, 90)), int(rng.integers(5, 40))), 0.05, (0.0, 10.0))
    z = np.cumsum(rng.normal(0, 0.02, grid.shape), 0).astype(np.float32)
    z[rng.random(grid.shape) < 0.05] += 0.4  # steps
    z[rng.random(grid.shape) < unknown] = np.nan
    if np.isnan(z).all():
        z[0, 0] = 0.0
    var = np.where(np.isnan(z), np.nan, rng.uniform(1e-5, 1e-3, grid.shape)).astype(np.float32)
    extra = rng.random(grid.shape) < 0.03 if with_extra else None
    rules = HazardRules(max_slope_deg=20.0, max_step_m=0.15, step_window_m=step_w, slope_window_m=slope_w)
    ref = terrain_map_from_elevation(z, grid, rules, extra_hazard=extra, variance_m2=var)
    got = terrain_map_in_bands(z, grid, rules, extra_hazard=extra, variance_m2=var, band_rows=band)
    for k in ("elevation", "slope_rad", "step_m", "hazard", "unknown", "cost", "variance_m2"):
        assert np.array_equal(getattr(got, k), getattr(ref, k), equal_nan=True), k
    assert np.allclose(got.roughness_m, ref.roughness_m, atol=1e-6, rtol=0)
