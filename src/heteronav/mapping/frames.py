"""Inputs of stitching: a frame (image, camera, telemetry pose) and the telemetry's stated error.

A frame holds its pixels (``image``) or only says where they are (``source``, an
:class:`ImageSource`): a survey of hundreds of shots is then stitched without ever holding all its
images; each is decoded when a step needs it (feature detection in a worker, warping) and dropped.
"""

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
class ImageSource:
    """Where a frame's pixels are, decoded on demand (small and picklable: a task argument).

    Attributes
    ----------
    path : str
        The image file (PNG or JPEG, RGB).
    width, height : int
        The decoded size [px]; a file of another size is resized to it (``INTER_AREA``), as
        :meth:`heteronav.io.survey_folder.SurveyFolder.image` does.
    K : tuple of tuple of float, optional
        (3, 3) intrinsics at the decoded size, with ``dist``: the image is undistorted with them
        (``cv2.undistort``) when any distortion coefficient is non-zero.
    dist : tuple of float
        The five OpenCV distortion coefficients (zeros: nothing to undistort).
    """

    path: str
    width: int
    height: int
    K: tuple | None = None
    dist: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)

    def load(self) -> np.ndarray:
        """The (height, width, 3) uint8 RGB image, undistorted when ``dist`` is non-zero."""
        import cv2

        from heteronav.io.atomic import read_image

        img = read_image(self.path, "image")
        if img.shape[1] != self.width or img.shape[0] != self.height:
            img = cv2.resize(img, (self.width, self.height), interpolation=cv2.INTER_AREA)
        if self.K is not None and np.any(np.asarray(self.dist, float)):
            img = cv2.undistort(img, np.asarray(self.K, float), np.asarray(self.dist, float))
        return img


@dataclass(frozen=True)
class Frame:
    """One image to stitch.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray or None
        RGB image, already undistorted (a homography cannot model lens distortion); None when
        ``source`` says where it is (decoded lazily, see :meth:`pixels`).
    camera : Camera
        Intrinsics of ``image`` (its size must match).
    world_from_camera : Pose or None
        The telemetry's camera pose in the world frame (ENU, OpenCV camera axes); None if the
        frame has no telemetry.
    name : str
        Identifier used in reports (e.g. the file name).
    source : ImageSource, optional
        Where the pixels are when ``image`` is None; its size must be the camera's.
    """

    image: np.ndarray | None
    camera: Camera
    world_from_camera: Pose | None = None
    name: str = ""
    source: ImageSource | None = None

    def pixels(self) -> np.ndarray:
        """The image: ``image`` when held, else decoded from ``source`` (not kept)."""
        return self.image if self.image is not None else self.source.load()  # type: ignore[union-attr]

    def __post_init__(self) -> None:
        if self.image is None:
            if self.source is None:
                raise InputError(f"image: {self.name or 'frame'} has neither an image nor a source")
            if (self.source.width, self.source.height) != (self.camera.width, self.camera.height):
                raise InputError(f"image: {self.name or 'frame'} is {self.source.width}x{self.source.height} but its "
                                 f"camera is {self.camera.width}x{self.camera.height}")
        else:
            self._check_image()
        if self.world_from_camera is not None and self.world_from_camera.from_frame != "camera":
            raise InputError(f"world_from_camera: expected a pose of frame 'camera', got {self.world_from_camera.name}")

    def _check_image(self) -> None:
        img = check_image("image", self.image, 3)
        if img.dtype != np.uint8:
            raise InputError(f"image: expected uint8, got {img.dtype}")
        if img.shape[1] != self.camera.width or img.shape[0] != self.camera.height:
            raise InputError(f"image: {self.name or 'frame'} is {img.shape[1]}x{img.shape[0]} but its camera is "
                             f"{self.camera.width}x{self.camera.height}")


__all__ = ["Frame", "ImageSource", "TelemetrySigma"]
