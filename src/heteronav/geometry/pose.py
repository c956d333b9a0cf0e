"""Rigid transforms named by their frames.

A :class:`Pose` ``a_from_b`` maps coordinates of a point in frame ``b`` into frame ``a``:
``p_a = R @ p_b + t``. Composition checks frame names, so ``world_from_body @ body_from_camera``
gives ``world_from_camera`` and a mismatched product raises.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from heteronav.checks import as_array
from heteronav.errors import InputError
from heteronav.geometry.rotations import rotation_from_rpy, rpy_from_rotation


@dataclass(frozen=True)
class Pose:
    """Rigid transform ``to_frame <- from_frame``.

    Parameters
    ----------
    rotation : (3, 3) ndarray
        Rotation ``R_to_from``.
    translation : (3,) ndarray
        Origin of ``from_frame`` expressed in ``to_frame`` [m].
    to_frame, from_frame : str
        Frame names, e.g. ``"world"`` and ``"camera"`` for ``world_from_camera``.
    """

    rotation: np.ndarray
    translation: np.ndarray
    to_frame: str = "world"
    from_frame: str = "body"

    def __post_init__(self) -> None:
        R = as_array("rotation", self.rotation, (3, 3))
        t = as_array("translation", self.translation, (3,))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError("rotation: expected a proper rotation matrix (orthonormal, det +1)")
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @property
    def name(self) -> str:
        """``"<to>_from_<from>"``, e.g. ``"world_from_camera"``."""
        return f"{self.to_frame}_from_{self.from_frame}"

    @classmethod
    def from_rpy(cls, xyz_m: ArrayLike, roll_rad: float, pitch_rad: float, yaw_rad: float,
                 to_frame: str = "world", from_frame: str = "body") -> "Pose":
        """Pose from a position [m] and Z-Y-X Euler angles [rad]."""
        return cls(rotation_from_rpy(roll_rad, pitch_rad, yaw_rad), np.asarray(xyz_m, float),
                   to_frame, from_frame)

    def rpy(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw [rad] of the rotation (Z-Y-X)."""
        return rpy_from_rotation(self.rotation)

    def matrix(self) -> np.ndarray:
        """Homogeneous (4, 4) matrix."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.translation
        return T

    def inverse(self) -> "Pose":
        """``from_frame <- to_frame``."""
        Rt = self.rotation.T
        return Pose(Rt, -Rt @ self.translation, self.from_frame, self.to_frame)

    def __matmul__(self, other: "Pose") -> "Pose":
        if not isinstance(other, Pose):
            return NotImplemented
        if self.from_frame != other.to_frame:
            raise InputError(f"pose: cannot compose {self.name} with {other.name} (frames do not chain)")
        return Pose(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation,
                    self.to_frame, other.from_frame)

    def apply(self, points: ArrayLike) -> np.ndarray:
        """Map (N, 3) or (3,) points from ``from_frame`` into ``to_frame``."""
        p = np.asarray(points, float)
        if p.shape[-1] != 3:
            raise InputError(f"points: expected shape (N, 3) or (3,), got {p.shape}")
        return p @ self.rotation.T + self.translation


# Downward-looking camera on a FLU body: camera x = body right (-y), camera y = body backward (-x),
# camera z (optical axis) = body down (-z). Image "up" therefore points along the body's forward axis.
R_BODY_CAMERA_NADIR = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def body_from_nadir_camera() -> Pose:
    """Mounting of the UAV's nadir camera: ``body_from_camera`` with zero lever arm."""
    return Pose(R_BODY_CAMERA_NADIR, np.zeros(3), "body", "camera")


def world_from_nadir_camera(xyz_m: ArrayLike, roll_rad: float, pitch_rad: float, yaw_rad: float) -> Pose:
    """``world_from_camera`` for a nadir camera on a UAV at ``xyz_m`` with attitude (roll, pitch, yaw).

    Examples
    --------
    >>> pose = world_from_nadir_camera([0, 0, 10], 0, 0, np.pi / 2)
    >>> np.round(pose.rotation[:, 2], 12).tolist()   # optical axis points down
    [0.0, 0.0, -1.0]
    """
    world_from_body = Pose.from_rpy(xyz_m, roll_rad, pitch_rad, yaw_rad, "world", "body")
    return world_from_body @ body_from_nadir_camera()
