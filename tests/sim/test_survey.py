import numpy as np
import pytest
import cv2
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.sim import TelemetryNoise
from heteronav.sim.pictures import footprint_xy
from heteronav.sim.survey import Shot, noisy_telemetry, plan_survey, scene_camera, stereo_pairs


def test_telemetry_noise_has_the_configured_sigma():
    shots = [Shot(i, float(i), 0, np.array([1.0, 2.0, 10.0]), np.array([0.0, 0.0, 1.0])) for i in range(4000)]
    noise = TelemetryNoise(gps_sigma_m=0.5, altitude_sigma_m=0.2, attitude_sigma_deg=2.0, bias_xyz_m=(0.3, 0, 0))
    tel = noisy_telemetry(shots, noise, rng=4)
    xyz = np.array([t.xyz for t in tel]) - [1.0, 2.0, 10.0]
    rpy = np.rad2deg(np.array([[t.roll_rad, t.pitch_rad, t.yaw_rad] for t in tel]) - [0.0, 0.0, 1.0])
    sd = xyz.std(axis=0)
    assert np.allclose(sd, [0.5, 0.5, 0.2], rtol=0.05)
    assert np.allclose(rpy.std(axis=0), 2.0, rtol=0.05)
    assert abs(xyz[:, 0].mean() - 0.3) < 0.03 and abs(xyz[:, 1].mean()) < 0.03
    assert noisy_telemetry(shots[:5], noise, rng=4) == tel[:5]


def test_survey_footprints_cover_the_scene(lab_scene):
    s = lab_scene
    cam = scene_camera(s)
    shots = plan_survey(s, cam, s.config.survey)
    polys = [footprint_xy(cam, sh.world_from_camera()).astype(np.float32) for sh in shots]
    X, Y = s.grid.xy_mesh()
    pts = np.c_[X[::25, ::25].ravel(), Y[::25, ::25].ravel()]
    covered = np.zeros(len(pts), int)
    for p in polys:
        covered += np.array([cv2.pointPolygonTest(p, (float(x), float(y)), False) >= 0 for x, y in pts])
    assert covered.min() >= 1
    assert np.median(covered) >= 4  # 80 % forward and 70 % side overlap see most points several times


def test_consecutive_shots_overlap_as_requested(lab_scene):
    s = lab_scene
    cam = scene_camera(s)
    spec = s.config.survey.__class__(altitude_m=1.6, overlap=0.6, side_overlap=0.3)
    shots = plan_survey(s, cam, spec)
    w = 2 * 1.6 * np.tan(cam.hfov_rad / 2)
    for a, b in zip(shots[:-1], shots[1:]):
        if a.strip == b.strip:
            assert np.linalg.norm(b.xyz_m - a.xyz_m) <= w * (1 - 0.6) + 1e-9


def test_shot_pairs_are_rectified_along_camera_x(lab_scene):
    s = lab_scene
    spec = s.config.survey.__class__(stereo="shots")
    shots = plan_survey(s, scene_camera(s), spec)
    pairs = stereo_pairs(shots, spec)
    assert pairs
    for p in pairs:
        L, R = shots[p.left].world_from_camera(), shots[p.right].world_from_camera()
        d = L.inverse().apply(R.translation)
        assert d[0] == pytest.approx(p.baseline_m) and abs(d[1]) < 1e-9 and abs(d[2]) < 1e-9


@pytest.mark.parametrize("change, match", [
    (dict(overlap=1.0), "overlap"),
    (dict(side_overlap=0.0), "side_overlap"),
    (dict(altitude_m=0.1), "altitude_m: .* below the terrain"),
    (dict(speed_m_s=-1.0), "speed_m_s"),
])
def test_bad_survey_specs_are_errors(lab_scene, change, match):
    spec = lab_scene.config.survey.__class__(**change)
    with pytest.raises(InputError, match=match):
        plan_survey(lab_scene, scene_camera(lab_scene), spec)


def test_rig_pairs_reusing_the_survey_shots_are_identical():
    """A distortion-free, noise-free shot is the rig's left view: reusing it changes nothing."""
    from heteronav.sim import load_scene
    from heteronav.sim.survey import plan_survey, render_pairs, render_shots, scene_camera, stereo_pairs
    from heteronav.sim.survey import noisy_telemetry

    s = load_scene("lab", **{"camera.width_px": 160, "camera.height_px": 120})
    cam = scene_camera(s)
    shots = plan_survey(s, cam, s.config.survey, rng=0)[:3]
    frames = list(render_shots(s, cam, shots, noisy_telemetry(shots, s.config.noise, rng=0), rng=0))
    pairs = stereo_pairs(shots, s.config.survey)
    fresh = list(render_pairs(s, cam, shots, pairs, rng=0))
    reused = list(render_pairs(s, cam, shots, pairs, rng=0, left_views={f.shot.index: f.view for f in frames}))
    for (_, a), (_, b) in zip(fresh, reused):
        assert np.array_equal(a.left.image, b.left.image) and np.array_equal(a.right.image, b.right.image)
        assert np.array_equal(a.disparity_px, b.disparity_px)


def test_single_camera_survey_sees_every_point_of_the_area_from_two_consecutive_shots(lab_scene):
    """Motion stereo needs two shots of every ground point: at the field's overlap 0.6 a line placed
    to cover the area with one footprint each left its end quarters to one shot (a pit there never
    got depth). Checked at 0.6 and 0.8 forward overlap, on the true footprints."""
    import dataclasses

    s = lab_scene
    cam = scene_camera(s)
    X, Y = s.grid.xy_mesh()
    pts = np.c_[X[::20, ::20].ravel(), Y[::20, ::20].ravel()]
    for overlap in (0.6, 0.8):
        spec = dataclasses.replace(s.config.survey, stereo="none", overlap=overlap, attitude_jitter_deg=0.0)
        shots = plan_survey(s, cam, spec)
        polys = [footprint_xy(cam, sh.world_from_camera()).astype(np.float32) for sh in shots]
        inside = [np.array([cv2.pointPolygonTest(q, (float(x), float(y)), False) >= 0 for x, y in pts]) for q in polys]
        pair = np.zeros(len(pts), bool)
        for k in range(len(shots) - 1):
            if shots[k].strip == shots[k + 1].strip:
                pair |= inside[k] & inside[k + 1]
        assert pair.all(), f"overlap {overlap}: {int((~pair).sum())} of {len(pts)} points in no consecutive pair"


@given(lo=st.floats(-50, 50), length=st.floats(0.1, 100), footprint=st.floats(0.5, 40), overlap=st.floats(0.5, 0.9))
@settings(max_examples=200, deadline=None)
def test_single_camera_line_covers_its_range_twice_with_the_requested_spacing(lo, length, footprint, overlap):
    from heteronav.sim.survey import MIN_SHOTS_PER_LINE, _motion_centres

    hi = lo + length
    c = _motion_centres(lo, hi, footprint, overlap)
    assert len(c) >= MIN_SHOTS_PER_LINE
    step = np.diff(c)
    assert np.all(step > 0) and np.all(step <= footprint * (1 - overlap) * (1 + 1e-9))
    # every point of [lo, hi] lies in the footprints of two consecutive shots (at forward overlap >= 0.5:
    # below it consecutive pairs leave gaps between them, whatever the line)
    both_lo, both_hi = c[1:] - footprint / 2, c[:-1] + footprint / 2
    assert both_lo.min() <= lo + 1e-9 and both_hi.max() >= hi - 1e-9
    assert np.all(both_lo[1:] <= both_hi[:-1] + 1e-9)  # consecutive pairs' common parts leave no gap


def test_single_camera_lines_see_the_area_edges_from_two_lines_up_to_box_height(lab_scene):
    """Across the track a single-camera survey flies a line beyond each side (``cross_track="beyond"``,
    the default for ``stereo="none"``): every point of the area, on the ground and at the height of a
    25 cm box top, lies in shots of two different lines. With the covering plan (``cover``: the rig's)
    the strips along the outer lines' far edges are in one line only (lab layouts 5 and 8: a box top and
    a wall's far side at the northern edge never got two views)."""
    import dataclasses

    s = lab_scene
    cam = scene_camera(s)
    X, Y = s.grid.xy_mesh()
    pts = np.c_[X[::15, ::15].ravel(), Y[::15, ::15].ravel()]

    def lines_seeing(spec, z):
        shots = plan_survey(s, cam, spec)
        seen = {}
        for sh in shots:
            q = footprint_xy(cam, sh.world_from_camera(), z).astype(np.float32)
            inside = np.array([cv2.pointPolygonTest(q, (float(x), float(y)), False) >= 0 for x, y in pts])
            seen.setdefault(sh.strip, np.zeros(len(pts), bool))
            seen[sh.strip] |= inside
        return np.sum(list(seen.values()), axis=0), len(shots), len(seen)

    base = dataclasses.replace(s.config.survey, stereo="none", attitude_jitter_deg=0.0)
    assert base.cross_track == "auto"
    for z in (0.0, 0.25):
        n, shots, lines = lines_seeing(base, z)
        assert n.min() >= 2, f"z = {z}: {int((n < 2).sum())} of {len(pts)} points in fewer than two lines"
    n_cover, shots_cover, lines_cover = lines_seeing(dataclasses.replace(base, cross_track="cover"), 0.25)
    assert (n_cover < 2).any() and lines_cover < lines and shots_cover < shots
    # the rig's plan is unchanged by the single camera's
    rig = dataclasses.replace(s.config.survey, attitude_jitter_deg=0.0)
    assert [sh.xyz_m.tolist() for sh in plan_survey(s, cam, rig)] == \
        [sh.xyz_m.tolist() for sh in plan_survey(s, cam, dataclasses.replace(rig, cross_track="cover"))]
    with pytest.raises(InputError, match="^cross_track"):
        plan_survey(s, cam, dataclasses.replace(base, cross_track="diagonal"))
