"""Telemetry that contradicts the images: per-frame flags against exact synthetic pairs, and a simulated
survey whose telemetry yaw is flipped by 180 deg on one leg."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.graph import components, spanning_order
from heteronav.mapping.priors import frame_gsd_m as _frame_gsd_m
from heteronav.mapping.priors import prior_ground_from_image
from heteronav.mapping.priors import stated_sigma_m as _stated_sigma_m
from heteronav.mapping.register import RegistrationConfig, register_frames
from heteronav.mapping.telemetry_check import check_telemetry

CAM = Camera.from_fov(64, 48, 60.0)
SIGMA = TelemetrySigma(0.02, 0.01, 0.5)


def _grid_survey(rows=3, cols=4, spacing=0.5, h=2.0):
    """True poses of a rows x cols grid of nadir shots, heading north."""
    return [world_from_nadir_camera([c * spacing, -r * spacing, h], 0, 0, np.pi / 2)
            for r in range(rows) for c in range(cols)]


def _check(truth, tel):
    """The check on exact feature pairs (the true relative homographies) of every neighbouring pair."""
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    frames_true = [Frame(img, CAM, p) for p in truth]
    frames = [Frame(img, CAM, p) for p in tel]
    G_true = [prior_ground_from_image(f) for f in frames_true]
    priors = {k: prior_ground_from_image(f) for k, f in enumerate(frames)}
    n = len(truth)
    pairs = []
    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(truth[i].translation[:2] - truth[j].translation[:2]) < 0.75:
                pairs.append((i, j, np.linalg.inv(G_true[i]) @ G_true[j], 100))
    stated = {k: _stated_sigma_m(frames[k], SIGMA, 0.0) for k in priors}
    gsd = {k: _frame_gsd_m(frames[k], priors[k]) for k in priors}
    return check_telemetry(frames, priors, pairs, stated, gsd, SIGMA)


def _moved(p, dyaw=0.0, dxy=(0.0, 0.0), dz=0.0):
    from heteronav.mapping.telemetry_check import corrected_pose

    q = corrected_pose(p, yaw_rad=dyaw, shift_xy_m=dxy)
    return replace(q, translation=q.translation + [0, 0, dz])


def test_consistent_telemetry_raises_no_flag():
    truth = _grid_survey()
    chk = _check(truth, truth)
    assert chk.n_pairs > 10 and not chk.flagged
    assert max(abs(v) for v in chk.yaw_rad.values()) < 1e-9


def test_each_kind_of_contradiction_is_flagged_on_its_frame_only():
    truth = _grid_survey()
    tel = list(truth)
    tel[1] = _moved(truth[1], dyaw=np.pi)           # flipped yaw
    tel[6] = _moved(truth[6], dyaw=np.deg2rad(35))  # a 35 deg yaw error
    tel[9] = _moved(truth[9], dxy=(0.4, 0.0))       # a 40 cm GPS jump (gate: 5 x ~4 cm)
    tel[11] = _moved(truth[11], dz=0.5)             # 25 % too high
    chk = _check(truth, tel)
    assert chk.flagged == {1, 6, 9, 11}, chk.flags
    assert chk.flipped == {1}
    assert any("yaw" in f and "180" in f for f in chk.flags[1])
    assert any("yaw" in f and "+35" in f for f in chk.flags[6]) and 6 not in chk.flipped
    assert [f.split(":")[0] for f in chk.flags[9]] == ["gps"]
    assert np.allclose(chk.shift_m[9], [-0.4, 0.0], atol=0.02)      # the correction the images ask for
    assert [f.split(":")[0] for f in chk.flags[11]] == ["altitude"]
    assert np.expm1(chk.log_scale[11]) == pytest.approx(2.0 / 2.5 - 1, abs=0.02)


@settings(max_examples=25, deadline=None)
@given(st.sets(st.integers(0, 11), max_size=4))
def test_any_minority_of_flipped_frames_is_found(flipped):
    truth = _grid_survey()
    tel = [(_moved(p, dyaw=np.pi) if k in flipped else p) for k, p in enumerate(truth)]
    chk = _check(truth, tel)
    assert chk.flipped == set(flipped)
    assert {k for k, f in chk.flags.items() if any("yaw" in x for x in f)} == set(flipped)


def test_graph_components_and_spanning_order():
    assert components(5, [(0, 1), (3, 4), (1, 0)]) == [[0, 1], [3, 4], [2]]
    order = list(spanning_order([0, 1, 2], [(5.0, 0, 1, "a"), (1.0, 1, 2, "b"), (3.0, 2, 0, "c")]))
    assert order[0][1] is None and order[0][2] == 0                  # the strongest node first
    assert [(o[1], o[2], o[3], o[4]) for o in order[1:]] == [(0, 1, "a", False), (0, 2, "c", True)]


@pytest.mark.slow
def test_survey_with_one_leg_flipped_is_flagged_and_hybrid_corrects_it():
    from heteronav.mapping.evaluate import LAB_TOLERANCE_M, flat_ground_points, registration_errors
    from heteronav.sim import load_scene
    from heteronav.sim.survey import noisy_telemetry, plan_survey, render_shots, scene_camera

    s = load_scene("lab", **{"camera.width_px": 320, "camera.height_px": 240})
    cam = scene_camera(s)
    gen = np.random.default_rng(3)
    shots = plan_survey(s, cam, s.config.survey, rng=gen)
    tel = noisy_telemetry(shots, s.config.noise, rng=gen)
    leg = 1
    flipped = [replace(t, yaw_rad=t.yaw_rad + np.pi) if sh.strip == leg else t for t, sh in zip(tel, shots)]
    imgs = [f.view.image for f in render_shots(s, cam, shots, tel, rng=gen)]
    n = s.config.noise
    sigma = TelemetrySigma(n.gps_sigma_m, n.altitude_sigma_m, n.attitude_sigma_deg)
    t = s.truth
    pts = flat_ground_points(s.surface_m, t.terrain.elevation, t.terrain.hazard, s.grid, 0.05)
    cfg = RegistrationConfig(max_features=1000)
    rms = {}
    for label, tl in (("clean", tel), ("flipped", flipped)):
        frames = [Frame(im, cam, r.world_from_camera(), sh.name) for im, r, sh in zip(imgs, tl, shots)]
        reg = register_frames(frames, "hybrid", config=cfg, sigma=sigma, rng=0)
        e = registration_errors(reg.placements, [sh.world_from_camera() for sh in shots], [cam] * len(frames), pts,
                                s.config.survey.altitude_m / cam.fx, LAB_TOLERANCE_M, 0.0)
        rms[label] = e.rms_m
        yaw_flagged = {k for k, p in enumerate(reg.placements) if any("yaw" in f for f in p.flags)}
        on_leg = {k for k, sh in enumerate(shots) if sh.strip == leg}
        assert yaw_flagged == (on_leg if label == "flipped" else set())
        assert all(p.width == 320 and p.height == 240 for p in reg.placements)
        c = reg.counts()
        assert c["refined_by_features"] + c["telemetry_only"] == c["placed"] == len(frames)
    assert rms["flipped"] <= 1.2 * rms["clean"]
