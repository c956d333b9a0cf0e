"""Ground-plane homographies between a camera and a top-down map.

For the plane ``z = ground_z`` in the world, a world point ``(x, y, ground_z)`` projects to
``p ~ K [r1 r2 (ground_z r3 + t)] (x, y, 1)``, where ``[r1 r2 r3 | t]`` is ``camera_from_world``.
Composed with the map's affine (:meth:`GridSpec.world_from_pixel_matrix`) it maps map pixels to
image pixels. Lens distortion is not part of a homography: undistort first.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from heteronav.checks import as_array
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.pose import Pose


def image_from_ground(K: ArrayLike, world_from_camera: Pose, ground_z_m: float = 0.0) -> np.ndarray:
    """(3, 3) homography from world ground coordinates (x, y, 1) [m] to image pixels (u, v, 1).

    Examples
    --------
    >>> from heteronav.geometry.pose import world_from_nadir_camera
    >>> K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    >>> H = image_from_ground(K, world_from_nadir_camera([0, 0, 10], 0, 0, np.pi / 2))
    >>> p = H @ [1.0, 0.0, 1.0]          # 1 m east of the point below the camera
    >>> np.round(p[:2] / p[2], 9).tolist()   # 10 px to the right of the centre
    [60.0, 50.0]
    """
    K = as_array("K", K, (3, 3))
    cfw = world_from_camera.inverse()
    R, t = cfw.rotation, cfw.translation
    M = np.column_stack([R[:, 0], R[:, 1], ground_z_m * R[:, 2] + t])
    return K @ M


def image_from_map(K: ArrayLike, world_from_camera: Pose, grid: GridSpec, ground_z_m: float = 0.0) -> np.ndarray:
    """(3, 3) homography from map pixels (col, row, 1) of ``grid`` to image pixels (u, v, 1)."""
    return image_from_ground(K, world_from_camera, ground_z_m) @ grid.world_from_pixel_matrix()


def apply_homography(H: ArrayLike, uv: ArrayLike) -> np.ndarray:
    """Apply a (3, 3) homography to (N, 2) points."""
    H = as_array("H", H, (3, 3))
    uv = as_array("uv", uv, (None, 2))
    p = np.c_[uv, np.ones(len(uv))] @ H.T
    return p[:, :2] / p[:, 2:3]
