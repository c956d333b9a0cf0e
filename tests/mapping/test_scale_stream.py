"""Issue 15: stitching and terrain in flat memory and in parallel give the same products as the
one-shot, in-memory computations; the footprint candidate pairs and the telemetry check's exact
Jacobian agree with brute-force references."""

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.parallel import PoolExecutor

EXE = shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"
SMALL = {"camera.width_px": 240, "camera.height_px": 180, "survey.overlap": 0.6}


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    from heteronav.sim import load_scene
    from heteronav.sim.survey_tasks import render_survey_folder

    out = tmp_path_factory.mktemp("stream_survey")
    render_survey_folder(load_scene("lab", **SMALL), out, max_shots=6)
    return out


@pytest.fixture(scope="module")
def pool():
    with PoolExecutor(2, threads_per_worker=1) as ex:
        yield ex


def _rig_jobs(survey, disparity="truth"):
    from heteronav.io.survey_folder import read_survey_folder

    sf = read_survey_folder(survey, check_overlap=False)
    by = {r.image: r for r in sf.telemetry}
    jobs = []
    for p in sf.pairs:
        job = {"name": p.name, "focal_px": p.focal_px, "baseline_m": p.baseline_m, "K": sf.cameras[0].K,
               "pose": by[p.left_shot].world_from_camera()}
        if disparity == "truth":
            job["disparity"] = str(survey / "stereo" / f"{p.name}_disparity.npy")
        else:
            job.update(left=str(p.left_image), right=str(p.right_image), max_disp=24)
        jobs.append(job)
    return sf, jobs


def _grid(sf, jobs):
    from heteronav.mapping.terrain_stage import _terrain_grid

    return _terrain_grid({}, [j["pose"] for j in jobs], sf.cameras[0], None)


def _same_map(a, b):
    for name in ("elevation", "variance_m2", "hazard", "unknown", "cost"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


@pytest.mark.parametrize("tile_cells", [384, 17])
def test_streamed_terrain_equals_the_one_shot_build(survey, tile_cells, tmp_path):
    """Per-pair points on disk, the tie from summaries and per-tile fusion give build_terrain_map's
    map cell for cell, for one tile or many small ones."""
    from heteronav.mapping.terrain_build import build_terrain_map
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs

    sf, jobs = _rig_jobs(survey)
    grid = _grid(sf, jobs)
    ref = build_terrain_map([np.load(j["disparity"]) for j in jobs], [j["K"] for j in jobs],
                            [j["baseline_m"] for j in jobs], [j["pose"] for j in jobs], grid)
    tm, kept = terrain_from_rig_pairs(jobs, grid, tile_cells=tile_cells, keep_disparity=2, work_dir=tmp_path)
    _same_map(ref, tm)
    assert np.array_equal(kept, np.load(jobs[2]["disparity"]), equal_nan=True)
    assert len(list(tmp_path.glob("*.npz"))) == len(jobs)  # one points file per pair, where it was told


def test_streamed_terrain_on_two_workers_equals_one(survey, pool):
    from heteronav.mapping.motion_stereo import MATCH_POST
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs

    sf, jobs = _rig_jobs(survey, "stereo")
    grid = _grid(sf, jobs)
    a, _ = terrain_from_rig_pairs(jobs, grid, post=MATCH_POST, tile_cells=40)
    b, _ = terrain_from_rig_pairs(jobs, grid, post=MATCH_POST, tile_cells=40, executor=pool)
    _same_map(a, b)
    assert (~a.unknown).mean() > 0.5


def test_streamed_terrain_bad_input(survey):
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs

    sf, jobs = _rig_jobs(survey)
    with pytest.raises(InputError, match="^pairs"):
        terrain_from_rig_pairs([], _grid(sf, jobs))
    with pytest.raises(InputError, match="^tile_cells"):
        terrain_from_rig_pairs(jobs, _grid(sf, jobs), tile_cells=0)


def _frames(survey, lazy: bool):
    from heteronav.mapping.stitch_stage import load_sim_survey

    frames = load_sim_survey(survey).frames
    assert all(f.image is None and f.source is not None for f in frames)  # nothing decoded by the loader
    if lazy:
        return frames
    import dataclasses

    return [dataclasses.replace(f, image=f.pixels(), source=None) for f in frames]


def test_lazy_frames_on_two_workers_stitch_the_in_memory_mosaic(survey, pool):
    """Lazy frames (paths sent to the workers, features in files, pairs matched in parallel) give
    the mosaic and placements of frames held in memory and matched in this process."""
    from heteronav.mapping.stitch import stitch

    ref = stitch(_frames(survey, lazy=False), "hybrid", rng=3)
    got = stitch(_frames(survey, lazy=True), "hybrid", rng=3, executor=pool)
    assert ref.n_placed == len(ref.frames) == 6
    assert np.array_equal(ref.image, got.image) and np.array_equal(ref.coverage, got.coverage)
    for p, q in zip(ref.frames, got.frames):
        assert p.source == q.source and np.array_equal(p.ground_from_image, q.ground_from_image)


@pytest.mark.slow
def test_warping_on_the_workers_in_rounds_gives_the_serial_mosaic(survey, pool, monkeypatch, tmp_path):
    """Frames decoded and warped on two workers, in rounds of 4 (6 frames: 2 rounds), and blended
    here in frame order: the mosaic of the serial warping loop, byte for byte; no tile file left."""
    import heteronav.mapping.stitch as st_mod
    from heteronav.mapping.register import register_frames
    from heteronav.mapping.stitch import stitch

    frames = _frames(survey, lazy=True)
    calls = []
    orig = st_mod._warp_on_executor
    monkeypatch.setattr(st_mod, "_warp_on_executor", lambda *a: calls.append(1) or orig(*a))
    monkeypatch.setattr(st_mod, "WARP_ROUND_FRAMES", 1)
    reg = register_frames(frames, "hybrid", rng=3)
    grid = st_mod.mosaic_grid(frames, reg.placements)
    # the multi-band blender is not per pixel: its frames are fed here (feather and none: per tile)
    ref = stitch(frames, "hybrid", rng=3, grid=grid, blend="multiband")  # no executor: warped in this process
    got = stitch(frames, "hybrid", rng=3, grid=grid, executor=pool, work_dir=tmp_path / "work", blend="multiband")
    assert calls == [1]
    assert np.array_equal(ref.image, got.image) and np.array_equal(ref.coverage, got.coverage)
    assert not list((tmp_path / "work").glob("*_tile_*.npy"))


@pytest.mark.slow
@pytest.mark.parametrize("blend,png_rows", [("feather", 64), ("none", 64), ("feather", 16)])
def test_tiles_blended_on_the_workers_give_the_whole_canvas_mosaic(survey, pool, monkeypatch, tmp_path, blend,
                                                                   png_rows):
    """Warped and blended band by band on two workers (bands of 64 rows, rounds of 2 frames:
    several rounds, frames kept across them): the mosaic of the serial loop's one blender, byte for
    byte, and the same PNG file (its bands deflated on the workers) that decodes to it; every warped
    file removed."""
    import heteronav.mapping.stitch as st_mod
    from heteronav.mapping.register import register_frames
    from heteronav.mapping.stitch import stitch

    frames = _frames(survey, lazy=True)
    rounds = []
    orig = st_mod._blend_on_executor
    monkeypatch.setattr(st_mod, "_blend_on_executor", lambda *a: rounds.append(1) or orig(*a))
    monkeypatch.setattr("heteronav.io.png_bands.BAND_ROWS", png_rows)
    monkeypatch.setattr(st_mod, "BLEND_ROUND_FRAMES", 2)
    grid = st_mod.mosaic_grid(frames, register_frames(frames, "hybrid", rng=3).placements)
    assert grid.rows > 3 * 64  # several bands of tiles
    # bands of 16 rows: a blend band takes several PNG bands (each still deflated on its own)
    assert st_mod.blend_band_rows(grid.rows, 2) == (png_rows if png_rows == 64 else 16 * (grid.rows // 16 // 8))
    assert st_mod.blend_band_rows(grid.rows, 2) // png_rows == (1 if png_rows == 64 else 2)
    ref = stitch(frames, "hybrid", rng=3, grid=grid, blend=blend, png=True)
    got = stitch(frames, "hybrid", rng=3, grid=grid, blend=blend, executor=pool, work_dir=tmp_path / "work", png=True)
    assert rounds == [1] and ref.coverage.mean() > 0.5
    assert np.array_equal(ref.image, got.image) and np.array_equal(ref.coverage, got.coverage)
    assert got.png == ref.png
    assert np.array_equal(cv2.cvtColor(cv2.imdecode(np.frombuffer(got.png, np.uint8), cv2.IMREAD_COLOR),
                                       cv2.COLOR_BGR2RGB), ref.image)
    assert not list((tmp_path / "work").glob("*_tile_*.npy"))


def _random_pieces(rng, grid, n):
    """``n`` frames of random texture warped onto ``grid`` by random homographies (quads inside it)."""
    from heteronav.mapping.blend import warp_to_grid

    pieces = []
    rows, cols = grid.shape
    for _ in range(n):
        w, h = int(rng.integers(20, 60)), int(rng.integers(20, 60))
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        src = np.float32([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])
        c = rng.uniform([-10, -10], [cols - 30, rows - 30])
        dst = np.float32(c + rng.uniform(0, 80, (4, 2)) * [[0, 0], [1, 0], [1, 1], [0, 1]] + rng.uniform(-5, 5, (4, 2)))
        H_px = cv2.getPerspectiveTransform(src, dst)
        t = warp_to_grid(img, grid.world_from_pixel_matrix() @ H_px, grid)  # ground = world of those mosaic px
        if t is not None:
            pieces.append(t)
    return pieces


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), tile=st.integers(8, 70),
       blend=st.sampled_from(["feather", "none"]))
def test_a_tile_blended_alone_equals_the_whole_canvas(seed, n, tile, blend):
    """blend_region of any tile equals the whole-canvas TileBlender's pixels there, for random
    overlapping frames (property test); without the halo the feather weights would differ."""
    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.blend import TileBlender, blend_region

    rng = np.random.default_rng(seed)
    grid = GridSpec((int(rng.integers(60, 140)), int(rng.integers(60, 140))), 0.01, (0.0, 0.0))
    pieces = _random_pieces(rng, grid, n)
    tb = TileBlender(grid, blend)
    for p in pieces:
        tb.add(p)
    ref, cov = tb.result()
    for ty in range(0, grid.rows, tile):
        for tx in range(0, grid.cols, tile):
            w, h = min(tile, grid.cols - tx), min(tile, grid.rows - ty)
            img, c = blend_region(pieces, (tx, ty, w, h), grid, blend)
            assert np.array_equal(img, ref[ty:ty + h, tx:tx + w]) and np.array_equal(c, cov[ty:ty + h, tx:tx + w])


def test_blend_region_needs_a_per_pixel_blender():
    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.blend import blend_region

    with pytest.raises(InputError, match="^blend"):
        blend_region([], (0, 0, 4, 4), GridSpec((8, 8), 0.01, (0.0, 0.0)), "multiband")


def test_frame_needs_pixels_or_a_source_of_its_size(survey):
    from heteronav.mapping.frames import Frame, ImageSource

    f = _frames(survey, lazy=True)[0]
    with pytest.raises(InputError, match="^image"):
        Frame(None, f.camera, f.world_from_camera, "x")
    with pytest.raises(InputError, match="^image"):
        Frame(None, f.camera, f.world_from_camera, "x", source=ImageSource(f.source.path, 10, 10))
    img = f.pixels()
    assert img.shape == (f.camera.height, f.camera.width, 3) and img.dtype == np.uint8


def _brute_force_pairs(frames, polys, min_overlap, k):
    """All pairs' footprint overlaps; each frame's k best on each side of its image (the side from
    projecting the other footprint's centre through the camera model, not the homography)."""
    from heteronav.geometry.camera import project_points

    n = len(polys)
    ov = {}
    for i in range(n):
        for j in range(n):
            if i != j:
                area, _ = cv2.intersectConvexConvex(polys[i], polys[j])
                small = min(cv2.contourArea(polys[i]), cv2.contourArea(polys[j]))
                if area / small >= min_overlap:
                    ov[(i, j)] = area / small
    keep = set()
    for i in range(n):
        cam = frames[i].camera
        by_side = {}
        for (a, j), v in ov.items():
            if a != i:
                continue
            c = np.r_[polys[j].mean(0), 0.0]  # a rectangle's centre is its corners' mean
            uv, _ = project_points(cam.K, cam.dist, frames[i].world_from_camera.inverse(), c[None])
            du = (uv[0, 0] - (cam.width - 1) / 2) / cam.width
            dv = (uv[0, 1] - (cam.height - 1) / 2) / cam.height
            side = ("r" if du >= 0 else "l") if abs(du) >= abs(dv) else ("d" if dv >= 0 else "u")
            by_side.setdefault(side, []).append((-v, j))
        for lst in by_side.values():
            keep.update((min(i, j), max(i, j)) for _, j in sorted(lst)[:k])
    return sorted(keep), ov


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 40), st.integers(0, 2**31 - 1), st.floats(0.05, 0.6), st.integers(1, 3))
def test_candidate_pairs_equal_the_all_pairs_test(n, seed, min_overlap, k):
    """The box prefilter and the per-side choice give the all-pairs reference: every pair overlaps
    by at least min_overlap, and a frame keeps at most k neighbours on each side of its image."""
    from heteronav.geometry.camera import Camera
    from heteronav.geometry.homography import apply_homography
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.mapping.frames import Frame, ImageSource
    from heteronav.mapping.priors import candidate_pairs, control_points, prior_ground_from_image
    from heteronav.mapping.register_config import RegistrationConfig

    rng = np.random.default_rng(seed)
    cam = Camera.from_fov(64, 48, 60.0)
    frames, priors = [], {}
    for k_ in range(n):
        pose = world_from_nadir_camera([*rng.uniform(0, 12, 2), rng.uniform(1.5, 4.0)], 0, 0, rng.uniform(-np.pi, np.pi))
        frames.append(Frame(None, cam, pose, f"f{k_}", source=ImageSource("unused.png", 64, 48)))
        priors[k_] = prior_ground_from_image(frames[k_])
    cfg = RegistrationConfig(min_overlap=min_overlap, neighbours_per_side=k)
    got = candidate_pairs(frames, priors, "hybrid", cfg)
    polys = [apply_homography(priors[f], control_points(frames[f])[:4]).astype(np.float32) for f in range(n)]
    want, ov = _brute_force_pairs(frames, polys, min_overlap, k)
    assert got == want
    assert all(ov[p] >= min_overlap for p in got)
    everything = candidate_pairs(frames, priors, "hybrid", RegistrationConfig(min_overlap=min_overlap, neighbours_per_side=0))
    assert everything == sorted((i, j) for (i, j) in ov if i < j)
    assert set(got) <= set(everything) and len(got) <= 4 * k * n


def test_telemetry_checks_exact_jacobian_solves_as_finite_differences(monkeypatch):
    """The linear robust solve with its exact (sparse or dense) Jacobian lands where scipy's finite
    differences land, on a random graph of pair measurements."""
    from scipy.optimize import least_squares

    import heteronav.mapping.telemetry_check as tc
    from heteronav.mapping.telemetry_check import PairEvidence

    rng = np.random.default_rng(4)
    nodes = list(range(12))
    truth = rng.normal(0, 1, (12, 2))
    ev = []
    for i in range(12):
        for j in (i + 1, i + 3):
            if j < 12:
                m = truth[j] - truth[i] + rng.normal(0, 0.05, 2)
                if rng.random() < 0.1:
                    m = m + 5.0  # a gross outlier: soft-L1 territory
                ev.append((i, j, m))
    sigma = {k: 10.0 for k in nodes}
    psig = {k: 0.05 for k in nodes}
    evidence = [PairEvidence(i, j, 1.0, 0.0, m, 0.0) for i, j, m in ev]
    value = lambda e: e.shift_m  # noqa: E731
    def res(x):
        X = x.reshape(12, 2)
        r = [(X[j] - X[i] - m) / np.hypot(0.05, 0.05) for i, j, m in ev]
        return np.concatenate(r + [(X / 10.0).ravel()])

    def cost(x):
        return float(np.sum(np.sqrt(1 + res(x) ** 2) - 1))  # soft-L1

    ref = least_squares(res, np.zeros(24), loss="soft_l1", f_scale=1.0, method="trf").x
    monkeypatch.setattr(tc, "DENSE_MAX_PARAMS", 10_000)  # dense: the exact step, as finite differences
    got = np.array([v for _, v in sorted(tc._solve_linear(nodes, evidence, value, 2, sigma, psig).items())])
    assert np.allclose(got, ref.reshape(12, 2), atol=1e-5)
    monkeypatch.setattr(tc, "DENSE_MAX_PARAMS", 0)  # sparse (LSMR): as good an optimum, less tightly converged
    got = np.array([v for _, v in sorted(tc._solve_linear(nodes, evidence, value, 2, sigma, psig).items())])
    assert cost(got.ravel()) <= cost(ref) * (1 + 1e-6) and np.allclose(got, ref.reshape(12, 2), atol=1e-2)


def test_mission_workers_bad_input_is_a_one_line_error(tmp_path):
    res = subprocess.run([EXE, "mission", "--workers", "0", "--out", str(tmp_path / "m")], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("error: --workers")


@pytest.mark.slow
def test_unguided_rematch_only_for_frames_without_an_accepted_pair(monkeypatch):
    """Consistent telemetry: no pair is matched without its prior. One leg's yaw flipped: only pairs
    of that leg's frames (none of which a guided match places) are, and only without the prior
    (the guided match is not repeated); the leg is still found and corrected."""
    from dataclasses import replace

    import heteronav.mapping.parallel_tasks as pt
    from heteronav.mapping.frames import Frame, TelemetrySigma
    from heteronav.mapping.register import RegistrationConfig, register_frames
    from heteronav.sim import load_scene
    from heteronav.sim.survey import noisy_telemetry, plan_survey, render_shots, scene_camera

    s = load_scene("lab", **{"camera.width_px": 320, "camera.height_px": 240})
    cam = scene_camera(s)
    gen = np.random.default_rng(3)
    shots = plan_survey(s, cam, s.config.survey, rng=gen)
    tel = noisy_telemetry(shots, s.config.noise, rng=gen)
    flipped = [replace(t, yaw_rad=t.yaw_rad + np.pi) if sh.strip == 1 else t for t, sh in zip(tel, shots)]
    imgs = [f.view.image for f in render_shots(s, cam, shots, tel, rng=gen)]
    n = s.config.noise
    sigma = TelemetrySigma(n.gps_sigma_m, n.altitude_sigma_m, n.attitude_sigma_deg)
    calls = []
    real = pt.pair_match_task

    def recording(item, **kw):
        i, j = (int(Path(p).stem) for p in item[:2])
        calls.append((i, j, item[7]))
        return real(item, **kw)

    monkeypatch.setattr(pt, "pair_match_task", recording)
    leg = {k for k, sh in enumerate(shots) if sh.strip == 1}
    for label, tl in (("clean", tel), ("flipped", flipped)):
        calls.clear()
        frames = [Frame(im, cam, r.world_from_camera(), sh.name) for im, r, sh in zip(imgs, tl, shots)]
        reg = register_frames(frames, "hybrid", config=RegistrationConfig(max_features=1000), sigma=sigma, rng=0)
        unguided = [(i, j) for i, j, mode in calls if mode]
        if label == "clean":
            assert not unguided and not any(p.flags for p in reg.placements)
            continue
        assert unguided and all(i in leg or j in leg for i, j in unguided)
        assert all(mode == "free" for _, _, mode in calls if mode)
        assert {k for k, p in enumerate(reg.placements) if any("yaw" in f for f in p.flags)} == leg
