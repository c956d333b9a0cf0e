"""Pinhole camera with OpenCV's lens-distortion model.

Pixel coordinates are ``(u, v) = (col, row)`` with the origin at the centre of the top-left pixel
(OpenCV's convention). The camera frame is OpenCV's: x right, y down, z forward along the optical
axis. Depth means the z coordinate in the camera frame [m], not the range along the ray.

The pure functions :func:`project_points` and :func:`unproject_pixels` do the work; :class:`Camera`
is a thin typed layer over them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from heteronav.checks import as_array, finite, in_range, positive, whole_number
from heteronav.errors import InputError
from heteronav.geometry.pose import Pose


#: Largest image side accepted for a camera [px].
MAX_SIDE_PX = 100_000


def _distort_normalized(xn: np.ndarray, yn: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply OpenCV's radial-tangential model (k1, k2, p1, p2, k3) to normalised coordinates."""
    k1, k2, p1, p2, k3 = dist
    r2 = xn * xn + yn * yn
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
    return xd, yd


def project_points(K: np.ndarray, dist: np.ndarray, camera_from_world: Pose, points_world: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to pixels.

    Parameters
    ----------
    K : (3, 3) ndarray
        Intrinsic matrix [px].
    dist : (5,) ndarray
        Distortion (k1, k2, p1, p2, k3), OpenCV order.
    camera_from_world : Pose
        Extrinsics (``to_frame`` should be the camera).
    points_world : (N, 3) array_like
        Points in the world frame [m].

    Returns
    -------
    uv : (N, 2) ndarray
        Pixel coordinates (u, v) = (col, row). NaN for points at or behind the camera.
    depth : (N,) ndarray
        z in the camera frame [m].
    """
    pts = as_array("points_world", points_world, (None, 3))
    pc = camera_from_world.apply(pts)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = np.where(z > 0, pc[:, 0] / z, np.nan)
        yn = np.where(z > 0, pc[:, 1] / z, np.nan)
    if np.any(dist):
        xn, yn = _distort_normalized(xn, yn, dist)
    u = K[0, 0] * xn + K[0, 1] * yn + K[0, 2]
    v = K[1, 1] * yn + K[1, 2]
    return np.stack([u, v], axis=1), z


def unproject_pixels(K: np.ndarray, dist: np.ndarray, uv: ArrayLike, depth: ArrayLike) -> np.ndarray:
    """Back-project pixels with known depth into the camera frame.

    Parameters
    ----------
    K : (3, 3) ndarray
    dist : (5,) ndarray
    uv : (N, 2) array_like
        Pixel coordinates (u, v) = (col, row).
    depth : (N,) or scalar
        z in the camera frame [m].

    Returns
    -------
    (N, 3) ndarray
        Points in the camera frame [m].
    """
    uv = as_array("uv", uv, (None, 2))
    depth = np.broadcast_to(np.asarray(depth, float), (uv.shape[0],))
    rays = normalized_rays(K, dist, uv)
    return rays * depth[:, None]


def normalized_rays(K: np.ndarray, dist: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Rays (x/z, y/z, 1) in the camera frame for (N, 2) pixels, undistorting if needed."""
    if np.any(dist):
        # iterate to convergence: OpenCV's default is a fixed 5 iterations
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        und = cv2.undistortPoints(uv.reshape(-1, 1, 2).astype(np.float64), K, dist, None, None, None, crit)
        xy = und.reshape(-1, 2)
    else:
        Kinv = np.linalg.inv(K)
        xy = (np.c_[uv, np.ones(len(uv))] @ Kinv.T)[:, :2]
    return np.c_[xy, np.ones(len(xy))]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Parameters
    ----------
    width, height : int
        Image size [px].
    K : (3, 3) ndarray
        Intrinsics: fx, fy, cx, cy [px] (skew allowed).
    dist : (5,) ndarray
        OpenCV distortion (k1, k2, p1, p2, k3); zeros for an ideal pinhole.
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray

    def __post_init__(self) -> None:
        width = whole_number("size", self.width, 1, MAX_SIDE_PX)
        height = whole_number("size", self.height, 1, MAX_SIDE_PX)
        K = finite("K", as_array("K", self.K, (3, 3)))
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            raise InputError("K: expected fx > 0, fy > 0 and last row (0, 0, 1)")
        dist = np.zeros(5)
        try:
            d = np.asarray(self.dist, float).ravel()
        except (TypeError, ValueError):
            raise InputError(f"dist: expected up to 5 numbers (k1, k2, p1, p2, k3), got {self.dist!r}") from None
        if d.size > 5:
            raise InputError(f"dist: expected up to 5 coefficients (k1, k2, p1, p2, k3), got {d.size}")
        dist[: d.size] = finite("dist", d)
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "height", height)
        for a in (K, dist):
            a.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, dist: ArrayLike | None = None) -> "Camera":
        """Square-pixel camera with horizontal field of view ``hfov_deg`` and centred principal point.

        Examples
        --------
        >>> cam = Camera.from_fov(960, 720, 90.0)
        >>> round(cam.fx, 6)
        480.0
        """
        hfov = np.deg2rad(in_range("hfov_deg", hfov_deg, 0.0, 180.0, low_open=True, high_open=True))
        f = (width / 2.0) / np.tan(hfov / 2.0)
        K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        return cls(width, height, K, np.zeros(5) if dist is None else np.asarray(dist, float))

    @classmethod
    def from_calibration(cls, K: ArrayLike, dist: ArrayLike, size: tuple[int, int]) -> "Camera":
        """Camera from a calibration: ``K`` (3, 3), ``dist`` (<= 5,), ``size`` = (width, height)."""
        w, h = size
        return cls(int(w), int(h), np.asarray(K, float), np.asarray(dist, float))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def hfov_rad(self) -> float:
        return float(2 * np.arctan2(self.width / 2.0, self.fx))

    @property
    def vfov_rad(self) -> float:
        return float(2 * np.arctan2(self.height / 2.0, self.fy))

    def project(self, world_from_camera: Pose, points_world: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points; returns (N, 2) pixels (u, v) and (N,) depth [m]."""
        return project_points(self.K, self.dist, world_from_camera.inverse(), points_world)

    def unproject(self, world_from_camera: Pose, uv: ArrayLike, depth: ArrayLike) -> np.ndarray:
        """Back-project (N, 2) pixels with depth [m] to (N, 3) world points."""
        return world_from_camera.apply(unproject_pixels(self.K, self.dist, uv, depth))

    def pixel_grid(self) -> np.ndarray:
        """(H*W, 2) pixel centres (u, v) in row-major order."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        return np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)

    def with_size(self, width: int, height: int) -> "Camera":
        """The same optics on a resized sensor (scales K; distortion is unchanged)."""
        positive("width", width)
        positive("height", height)
        sx, sy = width / self.width, height / self.height
        S = np.diag([sx, sy, 1.0])
        K = S @ self.K
        K[0, 2] = (self.K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * sy - 0.5
        return Camera(width, height, K, self.dist)

    def to_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "K": self.K.tolist(), "dist": self.dist.tolist(),
                "hfov_deg": float(np.rad2deg(self.hfov_rad))}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Camera":
        """The camera of a ``camera.json`` document: ``width``, ``height`` [px], ``K`` (3 x 3) and
        optional ``dist``. Every field is checked (whole sizes, finite K and dist).

        Raises
        ------
        InputError
            Naming ``camera`` and the field.
        """
        if not isinstance(d, dict):
            raise InputError(f"camera: expected a JSON object, got {type(d).__name__}")
        try:
            return cls(d["width"], d["height"], d["K"], d.get("dist", [0] * 5))
        except KeyError as exc:
            raise InputError(f"camera: missing key {exc.args[0]!r}") from None
        except InputError as exc:
            raise InputError(f"camera: {exc}") from None
