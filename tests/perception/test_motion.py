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
