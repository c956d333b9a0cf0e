"""Rotations from roll, pitch and yaw, in the Z-Y-X (yaw, then pitch, then roll) convention.

``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` maps vectors from the body frame into the parent (world)
frame: ``v_world = R @ v_body``. Angles are radians. This is the aerospace/ROS convention
(intrinsic Z-Y'-X''), and fixes the typos of the thesis's eq. 4.7 (see ``docs/conventions.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from heteronav.checks import as_array
from heteronav.errors import InputError


def rot_x(angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about x: (3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about y: (3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about z: (3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation matrix ``R_parent_body = Rz(yaw) Ry(pitch) Rx(roll)``.

    Parameters
    ----------
    roll_rad, pitch_rad, yaw_rad : float
        Euler angles in radians.

    Returns
    -------
    (3, 3) ndarray
        Proper rotation mapping body-frame vectors into the parent frame.

    Examples
    --------
    >>> R = rotation_from_rpy(0.0, 0.0, np.pi / 2)
    >>> np.round(R @ [1.0, 0.0, 0.0], 12).tolist()
    [0.0, 1.0, 0.0]
    """
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def rpy_from_rotation(R: ArrayLike) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_rpy`: ``(roll, pitch, yaw)`` in radians.

    Pitch is returned in [-pi/2, pi/2]; roll and yaw in (-pi, pi]. At pitch = +-pi/2 (gimbal lock)
    roll is set to 0 and yaw absorbs the combined rotation.

    Raises
    ------
    InputError
        If ``R`` is not a (3, 3) proper rotation (orthonormal within 1e-6, det +1).
    """
    R = as_array("R", R, (3, 3))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InputError("R: expected a proper rotation matrix (orthonormal, det +1)")
    sp = -R[2, 0]
    pitch = float(np.arcsin(np.clip(sp, -1.0, 1.0)))
    if abs(sp) > 1.0 - 1e-12:
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    else:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def wrap_angle(angle_rad: ArrayLike) -> Any:
    """Wrap angles to (-pi, pi]."""
    a = np.mod(np.asarray(angle_rad) + np.pi, 2 * np.pi) - np.pi
    a = np.where(a == -np.pi, np.pi, a)
    return float(a) if np.ndim(a) == 0 else a
