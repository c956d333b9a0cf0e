"""Motion stereo in flat memory (issue 12, the whole field with one camera): each pair's points on disk,
the tie from their summaries, the fusion per tile; against the one-shot build on the same points."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import HazardRules
from heteronav.mapping.terrain_build import TerrainBuildConfig, build_terrain_from_points, tie_pairs
from heteronav.mapping.terrain_stream import fuse_point_files, tie_grid, tie_summary

GRID = GridSpec((90, 110), 0.02, (0.01, 1.79))


def _pairs(rng, k: int, n: int = 4000):
    """k overlapping patches of a gentle surface with a box, each with its own height error and noise."""
    out, var = [], []
    for i in range(k):
        cx, cy = rng.uniform(0.5, 1.7), rng.uniform(0.4, 1.4)
        xy = np.c_[rng.uniform(cx - 0.5, cx + 0.5, n), rng.uniform(cy - 0.4, cy + 0.4, n)]
        z = 0.02 * np.sin(3 * xy[:, 0]) + 0.1 * ((np.abs(xy[:, 0] - 1.1) < 0.1) & (np.abs(xy[:, 1] - 0.9) < 0.1))
        z = z + rng.normal(0, 0.003, n) + rng.normal(0, 0.01)
        out.append(np.c_[xy, z])
        var.append(np.full(n, 0.003 ** 2) * rng.uniform(0.5, 2.0, n))
    return out, var


def _write(tmp_path, pts, var):
    from heteronav.mapping.motion_stereo import _bbox

    entries = []
    for k, (p, v) in enumerate(zip(pts, var)):
        f = tmp_path / f"p{k}.npz"
        np.savez(f, points=p, var=v)
        entries.append((str(f), _bbox(p), 0.0, (0.0, 0.0), (0.0, 0.0), None))
    return entries


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 5), st.sampled_from([7, 32, 384]))
def test_fused_point_files_equal_the_one_shot_build(tmp_path_factory, seed, k, tile):
    rng = np.random.default_rng(seed)
    pts, var = _pairs(rng, k)
    cfg = TerrainBuildConfig(ground_window_m=0.3)
    rules = HazardRules()
    ref = build_terrain_from_points(pts, var, GRID, rules, cfg)
    wd = tmp_path_factory.mktemp("fuse")
    got = fuse_point_files(_write(wd, pts, var), GRID, rules, cfg, work_dir=wd, tile_cells=tile)
    for name in ("elevation", "variance_m2", "hazard", "unknown", "step_m", "slope_rad"):
        a, b = getattr(ref, name), getattr(got, name)
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert not list((wd / "tiles").iterdir())  # each tile's file removed once read


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 6))
def test_tie_on_the_summaries_equals_the_tie_on_every_point(seed, k):
    rng = np.random.default_rng(seed)
    pts, _ = _pairs(rng, k)
    piv = rng.uniform(0.4, 1.6, (k, 2))
    full = tie_pairs(pts, piv, GRID, 0.02, 0.01)
    tg = tie_grid(GRID)
    summary = []
    for p in pts:
        c, z = tie_summary(p, tg)
        summary.append(np.c_[tg.cell_to_world(np.stack([c // tg.cols, c % tg.cols], 1).astype(float)), z])
    short = tie_pairs(summary, piv, GRID, 0.02, 0.01, min_points=1)
    np.testing.assert_allclose(short.offset_m, full.offset_m, atol=1e-12)
    np.testing.assert_allclose(short.slope_xy, full.slope_xy, atol=1e-12)
    assert short.links == full.links


@pytest.mark.slow
def test_motion_stereo_streamed_map_is_the_one_shot_build_of_its_tied_points(tmp_path):
    """The pairs' files left in ``work_dir`` hold the tied points; their one-shot build is the map."""
    from heteronav.geometry.camera import Camera
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.mapping.motion_stereo import terrain_from_shots
    from heteronav.sim import load_config, load_scene
    from heteronav.sim.render import render

    from .test_motion_stereo import SMALL

    (tmp_path / "small.yaml").write_text(SMALL)
    scene = load_scene(load_config(tmp_path / "small.yaml"))
    cam = Camera.from_fov(320, 240, 70.0)
    poses = [world_from_nadir_camera(np.array([0.7 + 0.25 * i, 0.9 + 0.3 * j, 1.2]), 0, 0, np.pi / 2)
             for j in range(2) for i in range(3)]
    images = [render(scene, cam, p).image for p in poses]
    grid = GridSpec((130, 170), 0.01, (0.2, 1.6))
    cfg = TerrainBuildConfig(ground_window_m=0.3)
    tm, rep = terrain_from_shots(images, cam, poses, grid, sigma=None, build=cfg, rng=0, work_dir=tmp_path / "w")
    files = sorted((tmp_path / "w").glob("pair_*.npz"))
    assert rep["pairs_used"] == len(files) >= 3 and rep["tie"] is not None
    pts, var = [], []
    for f in files:
        with np.load(f) as z:
            pts.append(z["points"])
            var.append(z["var"])
    # motion stereo's maps use its config's rim rule (MotionStereoConfig.rim_percentile)
    from heteronav.mapping.motion_stereo import MotionStereoConfig

    ref = build_terrain_from_points(pts, var, grid, None,
                                    dataclasses.replace(cfg, rim_percentile=MotionStereoConfig().rim_percentile))
    np.testing.assert_array_equal(ref.elevation, tm.elevation)
    np.testing.assert_array_equal(ref.hazard, tm.hazard)
    assert rep["timing_s"]["tie_fuse"] > 0 and rep["timing_s"]["shots"] == 6


def test_textureless_marks_uniform_patches_only():
    from heteronav.mapping.motion_stereo import textureless

    rng = np.random.default_rng(3)
    img = np.full((60, 80, 3), 30, np.uint8)
    img[:, 40:] = rng.integers(60, 200, (60, 40, 3), dtype=np.uint8)  # textured right half
    m = textureless(img, 1.0, 7)
    assert m[:, :37].all()  # every 7x7 window wholly in the uniform half
    assert not m[:, 40:].any()  # a window touching texture, or wholly in it, is not textureless
    # a faint texture of about 2 grey levels (the field's grass at its faintest) is kept
    faint = (30 + rng.normal(0, 2.0, (60, 80))).clip(0, 255).astype(np.uint8)
    assert textureless(faint, 1.0, 7).mean() < 0.01
    with pytest.raises(InputError, match="^texture_window_px"):
        from heteronav.mapping.motion_stereo import MotionStereoConfig

        MotionStereoConfig(texture_window_px=4)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="^tie_gate_sigma"):
            from heteronav.mapping.motion_stereo import MotionStereoConfig

            MotionStereoConfig(tie_gate_sigma=bad)


@pytest.mark.slow
def test_no_depth_from_a_textureless_region_of_a_pair():
    """Two shots of a textured ground whose western half is uniform (the dark beyond a scene's edge):
    with the texture gate no point lands there; without it SGBM fills it."""
    from heteronav.geometry.camera import Camera
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.mapping.frames import TelemetrySigma
    from heteronav.mapping.motion_stereo import MotionStereoConfig, pair_depth
    from heteronav.sim import load_config, load_scene
    from heteronav.sim.render import render

    from .test_motion_stereo import SMALL

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "s.yaml").write_text(SMALL)
        scene = load_scene(load_config(Path(d) / "s.yaml"))
    cam = Camera.from_fov(320, 240, 70.0)
    # at x = 0.3 the shots see the scene's western edge (x = 0) a third of the way in, the rest beyond it
    p1 = world_from_nadir_camera(np.array([0.3, 1.0, 1.2]), 0, 0, np.pi / 2)
    p2 = world_from_nadir_camera(np.array([0.6, 1.0, 1.2]), 0, 0, np.pi / 2)
    a, b = render(scene, cam, p1).image, render(scene, cam, p2).image
    sig = TelemetrySigma(1e-4, 1e-4, 0.01)
    on = pair_depth(a, b, cam, p1, p2, sig, rng=0)
    off = pair_depth(a, b, cam, p1, p2, sig, rng=0, config=MotionStereoConfig(min_texture=0))
    beyond = lambda q: int((q.points[:, 0] < -0.05).sum())  # noqa: E731
    # without the gate SGBM fills the uniform dark with disparities propagated from the scene's edge
    # (measured: 8601 points beyond x = -0.05 m); with it about 1 % of those are left (windows that
    # reach across the edge), and the textured ground keeps its points
    assert beyond(off) > 2000
    assert beyond(on) <= 0.02 * beyond(off)
    assert len(on.points) > 0.8 * (len(off.points) - beyond(off))


def _fuse_synthetic(tmp_path, gate_sigma: float):
    """Eight good pairs over a flat floor with a 10 cm box, and one pair with a gross pose error: its
    points 0.3 m too high and its box 25 cm east of the true one, dense enough to win every cell's
    median. Fused by motion stereo's tie and fusion (``_fuse_pairs``) with the given tie gate."""
    from heteronav.mapping.frames import TelemetrySigma
    from heteronav.mapping.motion_stereo import MotionStereoConfig, _fuse_pairs, _write_pair_points

    rng = np.random.default_rng(11)
    tg = tie_grid(GRID)

    def box(xy, x0):
        return 0.1 * ((xy[:, 0] >= x0) & (xy[:, 0] < x0 + 0.2) & (xy[:, 1] >= 0.7) & (xy[:, 1] < 0.9))

    clouds = []
    for _ in range(8):
        xy = np.c_[rng.uniform(0.02, 2.18, 8000), rng.uniform(0.02, 1.78, 8000)]
        clouds.append((np.c_[xy, box(xy, 1.0) + rng.normal(0, 0.002, len(xy))], (1.1, 0.9, 1.75)))
    xy = np.c_[rng.uniform(0.85, 1.85, 30000), rng.uniform(0.4, 1.2, 30000)]
    clouds.append((np.c_[xy, box(xy, 1.25) + 0.3 + rng.normal(0, 0.002, len(xy))], (1.35, 0.8, 1.75)))
    files, pivots, centres, heights, entries = [], [], [], [], []
    for k, (p, c) in enumerate(clouds):
        entry = {"i": k, "j": k + 1, "reason": None, "baseline_m": 0.4}
        f = _write_pair_points(tmp_path / f"pair_{k:05d}.npz", p, np.full(len(p), 0.002 ** 2), tg)
        f["entry"] = entry
        files.append(f)
        entries.append(entry)
        pivots.append(np.array(c[:2]))
        centres.append(np.array(c))
        heights.append(1.75)
    sigma = TelemetrySigma(0.001, 0.01, 0.2)
    cfg = MotionStereoConfig(tie_gate_sigma=gate_sigma)
    return _fuse_pairs(files, pivots, centres, heights, entries, [0.0] * len(files), {}, None, None, None, None,
                       None, [], [], GRID, HazardRules(), sigma, TerrainBuildConfig(ground_window_m=0.3), tmp_path,
                       None, cfg)


def test_tie_gate_leaves_out_a_pair_the_tie_had_to_lift_far(tmp_path):
    """The pair with the gross error is left out with ``tie_outlier`` and the box is where it is; with
    the gate off (an unbounded sigma) the tie lifts it into place in height only, and its box, 25 cm
    east, outvotes the true one."""
    def at(tm, x, y):
        r, c = np.round(GRID.world_to_cell(np.array([[x, y]]))[0]).astype(int)
        return bool(tm.hazard[r, c])

    tm, rep = _fuse_synthetic(tmp_path / "gated", 5.0)
    assert rep["pairs_rejected"] == {"tie_outlier": 1} and rep["pairs_used"] == 8
    assert [e["reason"] for e in rep["pairs"]] == [None] * 8 + ["tie_outlier"]
    assert abs(rep["tie"]["offsets_m"][8] + 0.3) < 0.05  # the tie did lift it ~0.3 m
    assert at(tm, 1.1, 0.8) and not at(tm, 1.35, 0.8)  # the box where it is, nothing 25 cm east
    tm, rep = _fuse_synthetic(tmp_path / "open", 1e9)
    assert rep["pairs_rejected"] == {} and rep["pairs_used"] == 9
    assert at(tm, 1.35, 0.8) and not at(tm, 1.1, 0.8)  # without the gate: the box in the wrong place
