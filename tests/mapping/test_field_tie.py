"""Issue 12, field: pairs tied in height, tilt and horizontal position (DEM matching), the survey crop,
and the streamed build with the horizontal tie."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.mapping.frames import TelemetrySigma
from heteronav.mapping.terrain_build import tie_config, tie_pairs

#: A 6 m x 4 m patch at 5 cm cells, overlapped by six "pairs" of 3 m x 2.6 m.
GRID = GridSpec((80, 120), 0.05, (0.025, 3.975))
CENTRES = np.array([[1.5, 1.3], [3.0, 1.3], [4.5, 1.3], [1.5, 2.7], [3.0, 2.7], [4.5, 2.7]])


def ground(x, y):
    """Smooth relief with slopes up to about 0.5 (bumps of 0.4 m over 1 m): what the shift sees."""
    z = 0.05 * np.sin(1.3 * x) * np.cos(0.9 * y)
    for (cx, cy, h, r) in ((1.8, 1.9, 0.4, 0.7), (3.6, 1.1, -0.3, 0.6), (4.4, 2.9, 0.35, 0.8), (2.7, 3.1, 0.25, 0.5)):
        z = z + h * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * r * r))
    return z


def clouds(rng, shift, offset, tilt, n=30000):
    """Each pair's points: the true surface seen through the pair's errors (its cloud moved by
    ``shift``, raised by ``offset``, tilted by ``tilt`` about its centre)."""
    pts = []
    for k, c in enumerate(CENTRES):
        xy = c + rng.uniform([-1.5, -1.3], [1.5, 1.3], (n, 2))
        z = ground(*xy.T) + offset[k] + (xy - c) @ tilt[k] + rng.normal(0, 0.002, n)
        pts.append(np.c_[xy + shift[k], z])
    return pts


def _height_error(tie, pts):
    """RMS height error of each tied pair against the truth, after the one common plane (the gauge)."""
    fixed = [tie.apply(k, p, CENTRES[k]) for k, p in enumerate(pts)]
    allp = np.concatenate(fixed)
    A = np.c_[np.ones(len(allp)), allp[:, :2]]
    coef, *_ = np.linalg.lstsq(A, allp[:, 2] - ground(*allp[:, :2].T), rcond=None)
    return [float(np.sqrt(np.mean((p[:, 2] - ground(*p[:, :2].T) - np.c_[np.ones(len(p)), p[:, :2]] @ coef) ** 2)))
            for p in fixed]


def test_tie_recovers_known_horizontal_shifts_and_the_heights():
    rng = np.random.default_rng(7)
    shift = rng.normal(0, 0.15, (6, 2))
    offset = rng.normal(0, 0.1, 6)
    tilt = rng.normal(0, 0.005, (6, 2))
    pts = clouds(rng, shift, offset, tilt)
    heights_only = tie_pairs(pts, CENTRES, GRID, 0.1, 0.005)
    tie = tie_pairs(pts, CENTRES, GRID, 0.1, 0.005, shift_sigma_m=0.15)
    # the overlaps see every shift relative to the others; the common one is the gauge the priors
    # hold at the telemetry's mean (equal priors: the mean of the errors)
    rel = tie.shift_xy + (shift - shift.mean(0))
    assert np.abs(rel).max() < 0.04, rel
    assert np.sqrt(np.mean(rel ** 2)) < 0.2 * np.sqrt(np.mean((shift - shift.mean(0)) ** 2))
    assert np.abs(tie.shift_xy.mean(0)).max() < 0.02
    assert tie.iterations >= 2
    err = _height_error(tie, pts)
    err_heights_only = _height_error(heights_only, pts)
    assert max(err) < 0.01
    assert max(err_heights_only) > 2 * max(err)  # shifted relief reads as height error without it
    assert tie.residual_after_m < 0.2 * tie.residual_before_m
    d = tie.to_dict()
    assert d["shift_max_m"] == pytest.approx(float(np.hypot(*tie.shift_xy.T).max()))


def test_tie_without_errors_changes_nothing_and_heights_only_has_no_shift():
    rng = np.random.default_rng(1)
    pts = clouds(rng, np.zeros((6, 2)), np.zeros(6), np.zeros((6, 2)))
    tie = tie_pairs(pts, CENTRES, GRID, 0.1, 0.005, shift_sigma_m=0.2)
    assert np.abs(tie.shift_xy).max() < 0.015  # a twentieth of a tie cell
    assert np.abs(tie.offset_m).max() < 0.003
    assert tie_pairs(pts, CENTRES, GRID, 0.1, 0.005).shift_xy is None


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_tie_shifts_move_with_the_world(seed, dx, dy):
    """Moving the whole world (points, pivots, grid) moves nothing in the corrections; permuting the
    pairs permutes them."""
    rng = np.random.default_rng(seed)
    shift = rng.normal(0, 0.1, (6, 2))
    pts = clouds(rng, shift, rng.normal(0, 0.05, 6), np.zeros((6, 2)), n=8000)
    a = tie_pairs(pts, CENTRES, GRID, 0.1, 0.005, shift_sigma_m=0.1)
    d = np.array([dx, dy])
    moved = GridSpec(GRID.shape, GRID.resolution_m, (GRID.origin_xy[0] + dx, GRID.origin_xy[1] + dy))
    b = tie_pairs([np.c_[p[:, :2] + d, p[:, 2]] for p in pts], CENTRES + d, moved, 0.1, 0.005, shift_sigma_m=0.1)
    assert np.allclose(a.shift_xy, b.shift_xy, atol=2e-3)
    assert np.allclose(a.offset_m, b.offset_m, atol=2e-3)
    perm = rng.permutation(6)
    c = tie_pairs([pts[k] for k in perm], CENTRES[perm], GRID, 0.1, 0.005, shift_sigma_m=0.1)
    assert np.allclose(c.shift_xy, a.shift_xy[perm], atol=2e-3)
    # (How near the truth the shifts come is tested on a fixed world with more points,
    # test_tie_recovers_known_horizontal_shifts_and_the_heights: with 8000 points a pair and a
    # random world, a 7 cm bound held for most seeds but not all; CI drew seed 4322: 7.08 cm.)


def test_tie_bad_input():
    rng = np.random.default_rng(0)
    pts = clouds(rng, np.zeros((6, 2)), np.zeros(6), np.zeros((6, 2)), n=2000)
    with pytest.raises(InputError, match="^shift_sigma_m"):
        tie_pairs(pts, CENTRES, GRID, 0.1, 0.005, shift_sigma_m=0.0)
    with pytest.raises(InputError, match="^height_m"):
        tie_config(TelemetrySigma(0.5, 0.2, 0.5), 0.0)


def test_tie_config_takes_its_priors_from_the_stated_telemetry():
    cfg = tie_config(TelemetrySigma(0.5, 0.2, 0.5), 10.0, ground_window_m=2.0)
    assert cfg.tie_offset_sigma_m == 0.2
    assert cfg.tie_slope_sigma == pytest.approx(np.tan(np.deg2rad(0.5)))
    assert cfg.tie_shift_sigma_m == pytest.approx(np.hypot(0.5, 10 * np.tan(np.deg2rad(0.5))))
    assert cfg.ground_window_m == 2.0
    assert tie_config(TelemetrySigma(0.5, 0.2, 0.5), 10.0, shift=False).tie_shift_sigma_m is None


# --- the streamed build with the horizontal tie -------------------------------------------------

@pytest.fixture(scope="module")
def field_like_survey(tmp_path_factory):
    """Six small rig shots of the lab with field-like telemetry errors (5 cm GNSS, 1 deg)."""
    from heteronav.sim import load_scene
    from heteronav.sim.survey_tasks import render_survey_folder

    out = tmp_path_factory.mktemp("tie_survey")
    scene = load_scene("lab", **{"camera.width_px": 240, "camera.height_px": 180, "survey.overlap": 0.6,
                                 "noise.gps_sigma_m": 0.05, "noise.attitude_sigma_deg": 1.0})
    render_survey_folder(scene, out, max_shots=6)
    return out


def test_streamed_terrain_with_the_horizontal_tie_equals_the_one_shot_build(field_like_survey, tmp_path):
    from heteronav.io.survey_folder import read_survey_folder
    from heteronav.mapping.terrain_build import build_terrain_map
    from heteronav.mapping.terrain_stage import _terrain_grid
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs

    sf = read_survey_folder(field_like_survey, check_overlap=False)
    by = {r.image: r for r in sf.telemetry}
    jobs = [{"name": p.name, "focal_px": p.focal_px, "baseline_m": p.baseline_m, "K": sf.cameras[0].K,
             "pose": by[p.left_shot].world_from_camera(),
             "disparity": str(field_like_survey / "stereo" / f"{p.name}_disparity.npy")} for p in sf.pairs]
    grid = _terrain_grid({}, [j["pose"] for j in jobs], sf.cameras[0], None)
    cfg = tie_config(TelemetrySigma(0.05, 0.01, 1.0), 1.75)
    ref = build_terrain_map([np.load(j["disparity"]) for j in jobs], [j["K"] for j in jobs],
                            [j["baseline_m"] for j in jobs], [j["pose"] for j in jobs], grid, config=cfg)
    report: dict = {}
    tm, _ = terrain_from_rig_pairs(jobs, grid, config=cfg, tile_cells=37, work_dir=tmp_path, tie_report=report)
    for name in ("elevation", "variance_m2", "hazard", "unknown", "cost"):
        assert np.array_equal(getattr(ref, name), getattr(tm, name), equal_nan=True), name
    assert report["shift_max_m"] > 0 and report["iterations"] >= 1


# --- the survey crop ----------------------------------------------------------------------------

def test_survey_area_flies_only_that_part_of_the_scene():
    from heteronav.sim import load_scene
    from heteronav.sim.survey import plan_survey, scene_camera

    scene = load_scene("lab")
    full = plan_survey(scene, scene_camera(scene), scene.config.survey)
    spec = scene.config.replace(**{"survey.area_m": (0.0, 1.2, 0.0, 1.2)}).survey
    part = plan_survey(scene, scene_camera(scene), spec)
    assert 0 < len(part) < len(full)
    xy = np.array([s.xyz_m[:2] for s in part])
    assert xy.min() >= 0.0 and xy.max() <= 1.2


def test_survey_area_bad_input(tmp_path):
    from typer.testing import CliRunner

    from heteronav.cli import app
    from heteronav.sim.scenes import scene_config

    with pytest.raises(InputError, match="^survey.area_m"):
        scene_config("lab").replace(**{"survey.area_m": (1.0, 0.5, 0.0, 1.0)})
    with pytest.raises(InputError, match="^survey.area_m"):
        scene_config("lab").replace(**{"survey.area_m": (10.0, 12.0, 0.0, 1.0)})
    r = CliRunner().invoke(app, ["survey", "lab", "--area", "1,0,0,1", "--out", str(tmp_path / "s")])
    assert r.exit_code != 0 and r.output.strip().startswith("error: --area") and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["survey", "lab", "--area", "1,2", "--out", str(tmp_path / "s")])
    assert r.exit_code != 0 and "--area" in r.output and "Traceback" not in r.output


# --- sampling holes -----------------------------------------------------------------------------

def test_sampling_holes_on_flat_ground_are_filled_and_shadows_and_edges_stay_unknown():
    from heteronav.mapping.terrain_build import fill_small_holes

    rng = np.random.default_rng(4)
    z = (0.01 * rng.standard_normal((40, 40))).astype(np.float32)
    z[10:20, 25:35] = 1.0  # a box top
    holes = np.zeros(z.shape, bool)
    holes[5:15:3, 3:20:3] = True      # a lattice of single cells on flat ground
    holes[30, 5:25] = True            # a one-cell line between known ground
    shadow = np.zeros(z.shape, bool)
    shadow[10:20, 23:25] = True       # a 2-cell gap between the ground and the box top
    big = np.zeros(z.shape, bool)
    big[24:29, 28:36] = True          # 40 cells of unseen ground
    edge = np.zeros(z.shape, bool)
    edge[0, 10:14] = True             # unknown on the grid's edge
    est = z.copy()
    est[holes | shadow | big | edge] = np.nan
    var = np.full(z.shape, 1e-4, np.float32)
    var[np.isnan(est)] = np.nan
    f, v = fill_small_holes(est, var, 2, max_range_m=0.15)
    assert np.isfinite(f[holes]).all() and np.abs(f[holes] - z[holes]).max() < 0.05
    assert np.all(v[holes] == np.float32(1e-4))
    assert np.isnan(f[shadow]).all() and np.isnan(f[big]).all() and np.isnan(f[edge]).all()
    known = ~(holes | shadow | big | edge)
    assert np.array_equal(f[known], est[known])
    # without the height check the shadow would be filled: the check is what keeps it
    f2, _ = fill_small_holes(est, var, 2)
    assert np.isfinite(f2[shadow]).all()


def test_terrain_stage_ties_rig_pairs_horizontally_and_says_so(field_like_survey, tmp_path):
    """On a survey whose telemetry is off by 5 cm / 1 deg, the stage's map (horizontal tie) is
    closer to the truth than the same pairs tied in height only; terrain.json carries the tie."""
    import json

    from heteronav.io.survey_folder import read_survey_folder
    from heteronav.mapping.stitch_stage import load_truth
    from heteronav.mapping.terrain_build import build_terrain_map
    from heteronav.mapping.terrain_stage import evaluate_terrain, run_terrain

    res = run_terrain(field_like_survey, tmp_path / "t", evaluate=True, disparity="truth")
    tie = json.loads((tmp_path / "t" / "terrain.json").read_text())["tie"]
    assert tie["shift_max_m"] > 0.005 and tie["residual_after_m"] < tie["residual_before_m"]
    sf = read_survey_folder(field_like_survey, check_overlap=False)
    by = {r.image: r for r in sf.telemetry}
    pairs = list(sf.pairs)
    cfg = tie_config(TelemetrySigma(0.05, 0.01, 1.0), 1.75, shift=False, ground_window_m=0.6)
    heights_only = build_terrain_map([np.load(field_like_survey / "stereo" / f"{p.name}_disparity.npy") for p in pairs],
                                     [sf.cameras[0].K] * len(pairs), [p.baseline_m for p in pairs],
                                     [by[p.left_shot].world_from_camera() for p in pairs], res.terrain.grid,
                                     res.terrain.rules, cfg)
    ev = evaluate_terrain(heights_only, field_like_survey / "truth", load_truth(field_like_survey / "truth"))
    # measured: flat RMSE 1.19 cm against 1.51 cm, precision 0.76 against 0.63
    assert res.evaluation["rmse_flat_m"] < 0.9 * ev["rmse_flat_m"], (res.evaluation["rmse_flat_m"], ev["rmse_flat_m"])
    assert res.evaluation["hazard_precision"] > ev["hazard_precision"]
