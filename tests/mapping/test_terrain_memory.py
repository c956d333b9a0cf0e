"""Issue 15, terrain memory: the grid-wide steps done with less memory give the same floats."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import HazardRules
from heteronav.mapping.terrain_build import fill_small_holes, local_ground, pit_mask, raised_mask
from heteronav.mapping.terrain_stream import _one_point_fusion


def _grid_heights(rng, shape, unknown_share):
    """float32 heights: undulation, a pit and a box, unknown patches."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    z = (0.2 * np.sin(xx / 13.0) * np.cos(yy / 11.0) + rng.normal(0, 0.01, shape)).astype(np.float32)
    r, c = rng.integers(5, H - 15), rng.integers(5, W - 15)
    z[r:r + 8, c:c + 8] -= 0.5
    r, c = rng.integers(5, H - 15), rng.integers(5, W - 15)
    z[r:r + 6, c:c + 9] += 0.8
    z[ndimage.binary_dilation(rng.random(shape) < unknown_share)] = np.nan
    return z


def _reference_local_ground(z64, known, grid, window_m):
    """local_ground as it was: the whole grid filled in float64, then subsampled."""
    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    filled = z64[tuple(idx)]
    win = max(int(round(window_m / grid.resolution_m)) | 1, 3)
    step = max(win // 15, 1)
    coarse = ndimage.median_filter(filled[::step, ::step], size=max(win // step, 3), mode="nearest")
    g = ndimage.zoom(coarse, (z64.shape[0] / coarse.shape[0], z64.shape[1] / coarse.shape[1]), order=1)
    return g[: z64.shape[0], : z64.shape[1]]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.integers(40, 300), st.integers(40, 300), st.sampled_from([0.5, 1.5, 4.0]),
       st.sampled_from([0.0, 0.01, 0.05]))
def test_ground_and_masks_from_float32_equal_the_float64_reference(seed, H, W, window_m, unknown):
    rng = np.random.default_rng(seed)
    z = _grid_heights(rng, (H, W), unknown)
    if not np.isfinite(z).any():
        return
    grid = GridSpec((H, W), 0.05, (0.025, H * 0.05 - 0.025))
    rules = HazardRules()
    z64 = z.astype(np.float64)
    known = np.isfinite(z64)
    ref = _reference_local_ground(z64, known, grid, window_m)
    g = local_ground(z, np.isfinite(z), grid, window_m)
    assert g.dtype == np.float64
    assert np.array_equal(g, ref)
    assert np.array_equal(local_ground(z64, known, grid, window_m), ref)
    assert np.array_equal(pit_mask(z, grid, rules, window_m, ground=g), known & (ref - z64 > rules.pit_depth_m))
    assert np.array_equal(raised_mask(z, grid, rules, window_m), known & (z64 - ref > rules.max_step_m))
    assert np.array_equal(pit_mask(z, grid, rules, window_m), pit_mask(z64, grid, rules, window_m))


def test_hole_filling_in_place_equals_the_copy():
    rng = np.random.default_rng(5)
    z = _grid_heights(rng, (120, 90), 0.02)
    v = np.where(np.isfinite(z), rng.uniform(1e-5, 1e-3, z.shape), np.nan).astype(np.float32)
    ez, ev = fill_small_holes(z, v, 4, 0.15)
    assert np.isfinite(ez).sum() > np.isfinite(z).sum()  # something was filled
    iz, iv = fill_small_holes(z, v, 4, 0.15, copy=False)
    assert iz is z and iv is v
    assert np.array_equal(iz, ez, equal_nan=True) and np.array_equal(iv, ev, equal_nan=True)


def test_one_point_fusion_in_blocks_equals_the_whole_grid(monkeypatch):
    import heteronav.mapping.terrain_stream as ts

    rng = np.random.default_rng(2)
    z = _grid_heights(rng, (70, 50), 0.03)
    v = np.where(np.isfinite(z), rng.uniform(1e-6, 1e-2, z.shape), np.nan).astype(np.float32)
    whole = _one_point_fusion(z.copy(), v.copy())
    monkeypatch.setattr(ts, "BLOCK_ROWS", 7)
    blocks = _one_point_fusion(z.copy(), v.copy())
    for a, b in zip(whole, blocks):
        assert np.array_equal(a, b, equal_nan=True)


def test_layers_overwriting_the_fused_grid_equal_the_copying_ones():
    """terrain_from_fused(overwrite=True), as the stream calls it (hole filling and the variance in
    place), gives the map of the copying call, and leaves the caller nothing it needs."""
    from dataclasses import replace

    from heteronav.mapping.terrain_build import TerrainBuildConfig, band_rows_for, terrain_from_fused

    rng = np.random.default_rng(9)
    z = _grid_heights(rng, (150, 110), 0.02)
    v = np.where(np.isfinite(z), rng.uniform(1e-5, 1e-3, z.shape), np.nan).astype(np.float32)
    grid = GridSpec(z.shape, 0.05, (0.025, 150 * 0.05 - 0.025))
    cfg = replace(TerrainBuildConfig(ground_window_m=2.0, fill_holes_cells=3), min_points=1)
    ref = terrain_from_fused(z.copy(), v.copy(), grid, None, cfg, band_rows=40)
    got = terrain_from_fused(z.copy(), v.copy(), grid, None, cfg, band_rows=40, overwrite=True)
    for k in ("elevation", "slope_rad", "step_m", "roughness_m", "hazard", "unknown", "cost", "variance_m2"):
        assert np.array_equal(getattr(got, k), getattr(ref, k), equal_nan=True), k
    assert ref.hazard.any() and ref.unknown.any()
    assert band_rows_for(1660) == 512 and band_rows_for(3320) == 256 and band_rows_for(10**6) == 64


def _reference_truth_on_grid(grid, truth_grid, e, h):
    """truth_on_grid as it was: every cell's world coordinates, then its truth cell."""
    import cv2

    xy = grid.xy_mesh()
    rc = truth_grid.world_to_cell(np.stack([xy[0].ravel(), xy[1].ravel()], 1))
    k = max(int(round(grid.resolution_m / truth_grid.resolution_m)), 1)
    se = cv2.blur(e, (k, k)) if k > 1 else e
    sh = cv2.blur(h.astype(np.float32), (k, k)) if k > 1 else h.astype(np.float32)
    r = np.clip(np.round(rc[:, 0]).astype(int), 0, truth_grid.rows - 1)
    c = np.clip(np.round(rc[:, 1]).astype(int), 0, truth_grid.cols - 1)
    return se[r, c].reshape(grid.shape), (sh[r, c] >= 0.5).reshape(grid.shape)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.sampled_from([0.05, 0.0584, 0.1, 0.13]), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_truth_on_grid_and_discs_per_axis_equal_the_per_cell_reference(seed, res, dx, dy):
    """The evaluation's truth sampling, scene mask and discs from the grid's axes (no per-cell
    coordinate grids) give the per-cell computation's arrays exactly."""
    from heteronav.mapping.terrain_stage import _disc, truth_on_grid, ugv_disc

    rng = np.random.default_rng(seed)
    tg = GridSpec((120, 140), 0.05, (0.025, 5.975))
    e = rng.normal(0, 0.1, tg.shape).astype(np.float32)
    h = rng.random(tg.shape) < 0.2
    grid = GridSpec((int(rng.integers(20, 90)), int(rng.integers(20, 90))), res, (dx, 6.0 + dy))
    got = truth_on_grid(grid, tg, e, h)
    ref = _reference_truth_on_grid(grid, tg, e, h)
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    X, Y = grid.xy_mesh()
    for cx, cy, rad in ((dx + 1.0, 5.0 + dy, 0.4), (dx - 5.0, dy, 0.3), (dx + 2.0, 3.0, 2.0)):
        win, disc = _disc(grid, cx, cy, rad)
        full = np.zeros(grid.shape, bool)
        full[win] = disc
        assert np.array_equal(full, np.hypot(X - cx, Y - cy) <= rad)
    ugv = {"x_m": dx + 1.5, "y_m": 4.0 + dy, "length_m": 0.5, "width_m": 0.4}
    from heteronav.mapping.terrain_stage import UGV_MARGIN_M

    r = 0.5 * float(np.hypot(0.5, 0.4)) + UGV_MARGIN_M
    assert np.array_equal(ugv_disc(grid, ugv), np.hypot(X - ugv["x_m"], Y - ugv["y_m"]) <= r)
