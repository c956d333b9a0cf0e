import cv2
import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry import world_from_nadir_camera, wrap_angle
from heteronav.perception.markers import DetectionError, detect_goal, detect_marker, goal_on_map, ugv_on_map
from heteronav.sim import load_scene
from heteronav.sim.render import render
from heteronav.sim.survey import scene_camera


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_start_and_goal_found_on_the_top_view_match_the_truth(seed):
    s = load_scene("random", seed=seed)
    ortho, g = s.truth.orthophoto, s.grid
    det = detect_marker(ortho, s.config.ugv.marker_id)
    start = ugv_on_map(det, g, s.config.ugv.length_m, s.config.ugv.width_m)
    assert np.linalg.norm(start.xy_m - s.truth.ugv.xy) < 2 * g.resolution_m
    assert abs(np.rad2deg(wrap_angle(start.yaw_rad - s.truth.ugv.yaw_rad))) < 1.0
    assert np.allclose(np.sort(start.footprint_xy, axis=0), np.sort(s.truth.ugv.footprint(), axis=0), atol=0.005)
    xy, r = goal_on_map(detect_goal(ortho), g)
    assert np.linalg.norm(xy - s.truth.goal.xy) < 3 * g.resolution_m
    assert 0.6 * s.truth.goal.radius_m < r < 1.2 * s.truth.goal.radius_m


def test_marker_pose_in_a_single_frame(lab_scene):
    s, u = lab_scene, lab_scene.truth.ugv
    cam = scene_camera(s)
    pose = world_from_nadir_camera([u.x_m - 0.1, u.y_m + 0.2, 1.6], 0.02, -0.03, 0.4)
    det = detect_marker(render(s, cam, pose).image, u.spec.marker_id, camera=cam, marker_size_m=u.spec.marker_size_m)
    truth_cam = pose.inverse().apply(np.array([u.x_m, u.y_m, s.roof_z_m]))
    assert np.linalg.norm(det.camera_from_marker.translation - truth_cam) < 0.015


def test_missing_and_ambiguous_markers_are_errors(lab_scene):
    grass = lab_scene.truth.orthophoto[:300, :300].copy()
    with pytest.raises(DetectionError, match="no marker id 7 found"):
        detect_marker(grass, 7)
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    two = np.full((300, 600), 255, np.uint8)
    two[50:170, 50:170] = cv2.aruco.generateImageMarker(d, 7, 120)
    two[50:170, 350:470] = cv2.aruco.generateImageMarker(d, 7, 120)
    with pytest.raises(DetectionError, match="ambiguous, 2 candidates"):
        detect_marker(two, 7)
    with pytest.raises(InputError, match="dictionary"):
        detect_marker(two, 7, dictionary="DICT_9X9")


def test_missing_and_ambiguous_goals_are_errors(lab_scene):
    grass = lab_scene.truth.orthophoto[:400, :400].copy()
    with pytest.raises(DetectionError, match="goal: no circle"):
        detect_goal(grass)
    for centre in ((100, 100), (300, 250)):
        cv2.circle(grass, centre, 30, (215, 30, 30), -1)
        cv2.circle(grass, centre, 22, (250, 250, 245), -1)
    with pytest.raises(DetectionError, match="ambiguous, 2 candidate"):
        detect_goal(grass)
    with pytest.raises(InputError, match="radius_px"):
        detect_goal(grass, radius_px=(40, 10))
