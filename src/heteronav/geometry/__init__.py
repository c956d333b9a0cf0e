"""Cameras, frames and poses, projections and ground-plane homographies."""

from heteronav.geometry.camera import Camera, normalized_rays, project_points, unproject_pixels
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.homography import apply_homography, image_from_ground, image_from_map
from heteronav.geometry.pose import Pose, body_from_nadir_camera, world_from_nadir_camera
from heteronav.geometry.rotations import rot_x, rot_y, rot_z, rotation_from_rpy, rpy_from_rotation, wrap_angle

__all__ = [
    "Camera", "GridSpec", "Pose", "apply_homography", "body_from_nadir_camera", "image_from_ground",
    "image_from_map", "normalized_rays", "project_points", "rot_x", "rot_y", "rot_z", "rotation_from_rpy",
    "rpy_from_rotation", "unproject_pixels", "world_from_nadir_camera", "wrap_angle",
]
