"""Inputs of stitching: a frame (image, camera, telemetry pose) and the telemetry's stated error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import image as check_image
from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import Pose


@dataclass(frozen=True)
class TelemetrySigma:
    """The error the telemetry source states for itself (1 sigma), used by hybrid stitching.

    Parameters
    ----------
    gps_sigma_m : float
        Horizontal position error [m].
    altitude_sigma_m : float
        Height error [m].
    attitude_sigma_deg : float
        Error of each of roll, pitch and yaw [deg].
    """

    gps_sigma_m: float = 0.02
    altitude_sigma_m: float = 0.01
    attitude_sigma_deg: float = 0.2

    def __post_init__(self) -> None:
        for name in ("gps_sigma_m", "altitude_sigma_m", "attitude_sigma_deg"):
            in_range(name, getattr(self, name), 0.0)

    def ground_sigma_m(self, height_m: float, radius_m: float) -> float:
        """1-sigma ground displacement [m] of a point ``radius_m`` from the nadir of a camera ``height_m`` up.

        Sums in quadrature: GPS, the tilt error ``H tan(d_theta)`` (eq. in SYSTEM.md, 3.2.1), the
        yaw error at the radius, and the scale error ``radius * d_H / H`` of the altitude.
        """
        a = np.deg2rad(self.attitude_sigma_deg)
        h = max(height_m, 1e-9)
        return float(np.sqrt(self.gps_sigma_m ** 2 + (h * np.tan(a)) ** 2 + (radius_m * a) ** 2
                             + (radius_m * self.altitude_sigma_m / h) ** 2))


@dataclass(frozen=True)
class Frame:
    """One image to stitch.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray
        RGB image, already undistorted (a homography cannot model lens distortion).
    camera : Camera
        Intrinsics of ``image`` (its size must match).
    world_from_camera : Pose or None
        The telemetry's camera pose in the world frame (ENU, OpenCV camera axes); None if the
        frame has no telemetry.
    name : str
        Identifier used in reports (e.g. the file name).
    """

    image: np.ndarray
    camera: Camera
    world_from_camera: Pose | None = None
    name: str = ""

    def __post_init__(self) -> None:
        img = check_image("image", self.image, 3)
        if img.dtype != np.uint8:
            raise InputError(f"image: expected uint8, got {img.dtype}")
        if img.shape[1] != self.camera.width or img.shape[0] != self.camera.height:
            raise InputError(f"image: {self.name or 'frame'} is {img.shape[1]}x{img.shape[0]} but its camera is "
                             f"{self.camera.width}x{self.camera.height}")
        if self.world_from_camera is not None and self.world_from_camera.from_frame != "camera":
            raise InputError(f"world_from_camera: expected a pose of frame 'camera', got {self.world_from_camera.name}")


__all__ = ["Frame", "TelemetrySigma"]
