"""Moving objects from two rendered UAV frames, against the movers' true positions and velocities."""

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.perception.motion import detect_moving_objects
from heteronav.sim.movers import scene_with_movers
from heteronav.sim.render import render


@pytest.mark.slow
def test_two_movers_found_with_their_ground_velocity(lab_scene):
    cam = Camera.from_fov(480, 360, 60.0)
    z = float(np.nanmedian(lab_scene.truth.terrain.elevation))
    alt = 1.75
    # The UAV flies north 0.1 m between the frames (0.5 m/s, 0.2 s apart).
    p1 = world_from_nadir_camera([1.25, 1.2, z + alt], 0, 0, np.pi / 2)
    p2 = world_from_nadir_camera([1.25, 1.3, z + alt], 0, 0, np.pi / 2)
    xy1 = np.array([[1.0, 1.2], [1.5, 1.4]])
    vel = np.array([[0.2, 0.0], [0.0, -0.2]])
    xy2 = xy1 + vel * 0.2
    rad, hei = np.array([0.05, 0.05]), np.array([0.28, 0.28])
    f1 = render(scene_with_movers(lab_scene, xy1, rad, hei, 1), cam, p1).image
    f2 = render(scene_with_movers(lab_scene, xy2, rad, hei, 1), cam, p2).image
    dets = detect_moving_objects(f1, f2, cam.K, p2, 0.2, ground_z_m=z, object_height_m=0.28,
                                 world_from_camera1=p1, max_static_height_m=0.25, min_speed_m_s=0.08)
    for xy, v in zip(xy2, vel):
        d = min(dets, key=lambda o: np.hypot(*(o.xy_m - xy)))
        assert np.hypot(*(d.xy_m - xy)) <= 0.05 + 0.02
        assert np.hypot(*(d.velocity_m_s - v)) / np.hypot(*v) <= 0.2


def test_static_frames_give_no_movers_and_bad_input(lab_scene):
    cam = Camera.from_fov(320, 240, 60.0)
    z = float(np.nanmedian(lab_scene.truth.terrain.elevation))
    p1 = world_from_nadir_camera([1.25, 1.2, z + 1.75], 0, 0, np.pi / 2)
    p2 = world_from_nadir_camera([1.25, 1.25, z + 1.75], 0, 0, np.pi / 2)
    f1 = render(lab_scene, cam, p1).image
    f2 = render(lab_scene, cam, p2).image
    dets = detect_moving_objects(f1, f2, cam.K, p2, 0.2, ground_z_m=z, world_from_camera1=p1,
                                 max_static_height_m=0.25, min_speed_m_s=0.08)
    # Nothing moves; the relief's parallax (hills, boxes up to 0.25 m) is explained away.
    assert dets == []
    with pytest.raises(InputError, match="^frame2"):
        detect_moving_objects(f1, f2[:10], cam.K, p2, 0.2)
    with pytest.raises(InputError, match="^dt_s"):
        detect_moving_objects(f1, f2, cam.K, p2, 0.0)
    with pytest.raises(InputError, match="^frame1"):
        detect_moving_objects(np.zeros((240, 320, 3), np.uint8), f2, cam.K, p2, 0.2)


def _textured(rng, h=240, w=320):
    import cv2

    g = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2.0)
    g = (g - g.min()) / (g.max() - g.min())
    return (40 + 170 * g).astype(np.uint8)


def _disc(img, c, r, value, checker=False):
    """A disc of grey ``value`` (with ``checker``: its quarters alternately value and value + 60,
    like the simulator's squares on a mover's top, with few corners of their own)."""
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    out = img.copy()
    inside = np.hypot(xx - c[0], yy - c[1]) <= r
    out[inside] = value
    if checker:
        q = inside & ((xx >= c[0]) ^ (yy >= c[1]))
        out[q] = value + 60
    return out


def test_two_plain_movers_in_one_component():
    """Two discs of two greys each (quarters, like the simulator's squares) on a textured static
    ground, one next to the other so that their changes merge into one component: both found
    at their new place with their displacement (truth: the drawn discs)."""
    rng = np.random.default_rng(4)
    ground = _textured(rng)
    cam = Camera.from_fov(320, 240, 60.0)
    pose = world_from_nadir_camera([0.0, 0.0, 2.0], 0, 0, np.pi / 2)
    gsd = 2.0 / cam.fx
    c1 = [np.array([120.0, 120.0]), np.array([150.0, 128.0])]
    d = [np.array([8.0, 3.0]), np.array([-2.0, 9.0])]
    f1, f2 = ground, ground
    for c, v in zip(c1, [40, 140]):
        f1 = _disc(f1, c, 11, v, True)
    for c, dd, v in zip(c1, d, [40, 140]):
        f2 = _disc(f2, c + dd, 11, v, True)
    dets = detect_moving_objects(f1, f2, cam.K, pose, 0.2, min_area_px=79, max_disp_px=16)
    assert len(dets) == 2
    for c, dd in zip(c1, d):
        o = min(dets, key=lambda o: np.hypot(*(o.centroid_uv - (c + dd))))
        assert np.hypot(*(o.centroid_uv - (c + dd))) <= 0.5 * 11  # half its radius
        # Image right = world east, image down = world south (north-up nadir camera).
        v_true = np.array([dd[0], -dd[1]]) * gsd / 0.2
        assert np.hypot(*(o.velocity_m_s - v_true)) <= 0.1 * np.hypot(*v_true)


def test_pieces_of_one_object_merged_and_implausible_speeds_dropped():
    rng = np.random.default_rng(5)
    ground = _textured(rng)
    cam = Camera.from_fov(320, 240, 60.0)
    pose = world_from_nadir_camera([0.0, 0.0, 2.0], 0, 0, np.pi / 2)
    gsd = 2.0 / cam.fx
    c = np.array([160.0, 120.0])
    f1 = _disc(ground, c, 11, 60)
    f2 = _disc(ground, c + [8.0, 0.0], 11, 60)
    speed = 8.0 * gsd / 0.2
    base = detect_moving_objects(f1, f2, cam.K, pose, 0.2, min_area_px=79, max_disp_px=16)
    assert len(base) == 1
    assert detect_moving_objects(f1, f2, cam.K, pose, 0.2, min_area_px=79, max_disp_px=16,
                                 max_speed_m_s=0.5 * speed) == []
    # Two pieces of one object (a second disc 1.5 radii away moving the same way) become one.
    f1b = _disc(f1, c + [0.0, 40.0], 11, 200)
    f2b = _disc(f2, c + [8.0, 40.0], 11, 200)
    two = detect_moving_objects(f1b, f2b, cam.K, pose, 0.2, min_area_px=79, max_disp_px=16)
    assert len(two) == 2
    one = detect_moving_objects(f1b, f2b, cam.K, pose, 0.2, min_area_px=79, max_disp_px=16,
                                merge_radius_m=45 * gsd)
    assert len(one) == 1


def test_shift_matching_finds_the_motion_of_the_changed_pixels():
    """_shift_flows on two textured discs whose changes form one region: alone it finds a motion
    of one of them; told the first's displacement, it finds the other's from the changed pixels
    that the first does not explain (truth: the drawn displacements and places)."""
    import cv2

    from heteronav.perception.motion import _shift_flows

    rng = np.random.default_rng(8)
    ground = _textured(rng)
    # The discs' tops: squares of 3 px in two greys (the simulator paints squares on a mover's top).
    tex = [np.kron(np.random.default_rng(s).integers(0, 2, (80, 107)), np.ones((3, 3), int))[:240, :320] * 90 + 20
           for s in (1, 2)]
    yy, xx = np.mgrid[0:240, 0:320]
    c1 = [np.array([120.0, 120.0]), np.array([148.0, 126.0])]
    d = [np.array([6, -4]), np.array([-3, 7])]
    f1, f2 = ground.copy(), ground.copy()
    for c, dd, t in zip(c1, d, tex):
        m1 = np.hypot(xx - c[0], yy - c[1]) <= 11
        f1[m1] = t[m1] + 100
        m2 = np.hypot(xx - c[0] - dd[0], yy - c[1] - dd[1]) <= 11
        f2[m2] = np.roll(t, (dd[1], dd[0]), (0, 1))[m2] + 100  # the same texture, moved
    changed = cv2.absdiff(f1, f2) > 12
    sel = cv2.dilate(changed.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    S, pad = 12, 13
    wp = cv2.copyMakeBorder(f1.astype(np.float32), pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    gp = cv2.copyMakeBorder(f2.astype(np.float32), pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    alone = _shift_flows(wp, gp, pad, sel, changed, 1.5, S, 40, [], 0.6, 12.0)
    assert alone
    f, c, _ = alone[0]
    k = int(np.argmin([np.hypot(*(f - dd)) for dd in d]))
    assert np.hypot(*(f - d[k])) <= 0.5
    assert np.hypot(*(c - c1[k])) <= 0.5 * 11  # where it was, within half its radius
    told = _shift_flows(wp, gp, pad, sel, changed, 1.5, S, 40, [d[k].astype(float)], 0.6, 12.0)
    assert told
    f, c, _ = told[0]
    assert np.hypot(*(f - d[1 - k])) <= 0.5
    assert np.hypot(*(c - c1[1 - k])) <= 0.5 * 11


def test_score_pair_matches_within_radius_plus_tolerance():
    from heteronav.perception.motion import MovingObject
    from heteronav.perception.motion_eval import MotionPair, score_pair

    z = np.zeros((4, 4, 3), np.uint8)
    pair = MotionPair(z, z, None, None, np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
                      np.array([[0.2, 0.0], [0.0, 0.2], [0.1, 0.0]]), np.array([0.05, 0.05, 0.001]),
                      np.array([0.2, 0.2, 0.1]), ("person", "person", "person"))
    gsd = 0.005  # movers 20 px wide, the third 0.4 px (left out); tolerance 4 gsd = 2 cm

    def det(xy, v):
        return MovingObject(np.zeros(2), np.array(xy, float), np.array(v, float), 100, 11.0)

    # The first within 5 + 2 cm (velocity 10 % off), the second 8 cm away; one far detection.
    dets = [det([0.06, 0.0], [0.22, 0.0]), det([1.0, 0.08], [0.0, 0.2]), det([5.0, 5.0], [0.0, 0.0])]
    movers, false = score_pair(pair, dets, gsd)
    assert [m[0] for m in movers] == [0, 1]
    assert [m[2] for m in movers] == [True, False]
    assert movers[0][3] == pytest.approx(0.1)
    assert movers[1][4] == pytest.approx(0.08)
    assert false == 2


def test_score_pair_matches_one_detection_to_one_mover_at_most():
    """Two touching movers and one detection between them: one is found (the nearer), one missed."""
    from heteronav.perception.motion import MovingObject
    from heteronav.perception.motion_eval import MotionPair, score_pair

    z = np.zeros((4, 4, 3), np.uint8)
    pair = MotionPair(z, z, None, None, np.array([[0.0, 0.0], [0.1, 0.0]]), np.array([[0.2, 0.0], [0.2, 0.0]]),
                      np.array([0.05, 0.05]), np.array([0.2, 0.2]), ("person", "person"))
    det = MovingObject(np.zeros(2), np.array([0.06, 0.0]), np.array([0.2, 0.0]), 100, 11.0)
    movers, false = score_pair(pair, [det], 0.005)
    assert [m[2] for m in movers] == [False, True] and false == 0
    assert movers[0][4] == pytest.approx(0.06) and movers[1][4] == pytest.approx(0.04)


@pytest.mark.parametrize("kw", [{"max_disp_px": -3}, {"max_disp_px": float("nan")}, {"merge_radius_m": -1.0},
                                {"max_speed_m_s": float("nan")}, {"max_speed_m_s": 0.0}])
def test_bad_detector_limits_are_named_errors(kw):
    from heteronav.errors import InputError
    from heteronav.geometry.pose import Pose
    from heteronav.perception.motion import detect_moving_objects

    z = np.zeros((40, 40, 3), np.uint8)
    K = np.array([[50, 0, 20], [0, 50, 20], [0, 0, 1.0]])
    pose = Pose(np.diag([1.0, -1, -1]), np.array([0, 0, 3.0]), "world", "camera")
    with pytest.raises(InputError, match="^" + next(iter(kw))):
        detect_moving_objects(z, z, K, pose, 0.2, **kw)
