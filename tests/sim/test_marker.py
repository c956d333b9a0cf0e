import cv2
import numpy as np

from heteronav.geometry import world_from_nadir_camera, wrap_angle
from heteronav.sim.render import render
from heteronav.sim.survey import scene_camera

#: Tolerances for the marker pose recovered by solvePnP from a nadir render at lab scale.
POSITION_TOL_M = 0.015
YAW_TOL_DEG = 1.5


def test_aruco_marker_is_detected_with_the_true_pose(lab_scene):
    s = lab_scene
    u = s.truth.ugv
    cam = scene_camera(s)
    heading = np.pi / 2
    pose = world_from_nadir_camera([u.x_m + 0.2, u.y_m - 0.15, 1.75], 0.0, 0.0, heading)
    img = render(s, cam, pose).image
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    assert ids is not None and ids.ravel().tolist() == [u.spec.marker_id]
    half = u.spec.marker_size_m / 2
    obj = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]], np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, corners[0].reshape(4, 2).astype(np.float64), cam.K, cam.dist,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert ok
    # truth: marker centre on the roof, in the camera frame
    centre_world = np.array([u.x_m, u.y_m, s.roof_z_m])
    centre_cam = pose.inverse().apply(centre_world)
    assert np.linalg.norm(tvec.ravel() - centre_cam) < POSITION_TOL_M
    # the marker's x axis (its top edge direction) is the UGV's right; its y axis points forward
    R_cam_marker = cv2.Rodrigues(rvec)[0]
    y_world = pose.rotation @ R_cam_marker[:, 1]
    yaw_est = np.arctan2(y_world[1], y_world[0])
    assert abs(np.rad2deg(wrap_angle(yaw_est - u.yaw_rad))) < YAW_TOL_DEG
