"""Rectification of two views of one moving camera, with the real lens model.

Two shots of a single camera are neither parallel nor distortion-free. :func:`rectify_pair` takes
the two cameras (intrinsics and OpenCV distortion) and the relative pose, and returns OpenCV's
rectification (``cv2.stereoRectify``) with the undistort-and-rectify maps
(``cv2.initUndistortRectifyMap``): after :meth:`Rectification.remap`, the pair is a standard
rectified pair for :func:`heteronav.perception.stereo.disparity` (left pixel ``(u, v)`` matches
right pixel ``(u - d, v)``, ``d = f B / Z``), whatever the direction of the baseline:

- the views are ordered so that the second camera lies toward +x (or +y) of the first: the
  **reference** view (whose disparity is computed) is the one that comes first (``reference``);
- a mostly vertical baseline (along the image's rows, e.g. two shots of neighbouring flight lines)
  gives vertical stereo; its rectified images are **transposed** so that the epipolar lines are rows
  again, and :meth:`Rectification.points_from_disparity` transposes the disparity back.

Frames: camera frames are OpenCV's (x right, y down, z forward). ``R1`` rotates the reference
camera's frame into its rectified frame: ``p_rect = R1 @ p_camera``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from heteronav.checks import as_array, positive
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import Pose


@dataclass(frozen=True)
class Rectification:
    """A rectified pair's geometry and remap tables.

    Attributes
    ----------
    reference : int
        0 if the first camera given to :func:`rectify_pair` is the reference (left) view, else 1.
    vertical : bool
        True for vertical stereo: the rectified images are transposed before matching.
    R1, R2 : (3, 3) ndarray
        Rectifying rotations of the reference and the other camera (``p_rect = R @ p_camera``).
    focal_px : float
        Focal length of the rectified views [px].
    cx, cy : float
        Principal point of the rectified views, in the *un-transposed* rectified image [px].
    baseline_m : float
        Distance between the two camera centres [m].
    size : (int, int)
        (width, height) of the rectified images before any transpose [px].
    maps : tuple of four (H, W) float32 ndarray
        ``(x1, y1, x2, y2)`` for ``cv2.remap`` of the reference and the other view.
    """

    reference: int
    vertical: bool
    R1: np.ndarray
    R2: np.ndarray
    focal_px: float
    cx: float
    cy: float
    baseline_m: float
    size: tuple[int, int]
    maps: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    def remap(self, image_ref: np.ndarray, image_other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectified (left, right) images ready for the stereo module (transposed if vertical).

        Parameters
        ----------
        image_ref, image_other : (H, W) or (H, W, 3) uint8 ndarray
            The reference view and the other view, as captured (distorted).
        """
        x1, y1, x2, y2 = self.maps
        left = cv2.remap(image_ref, x1, y1, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        right = cv2.remap(image_other, x2, y2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if self.vertical:
            left, right = np.ascontiguousarray(np.swapaxes(left, 0, 1)), np.ascontiguousarray(np.swapaxes(right, 0, 1))
        return left, right

    def valid_mask(self) -> np.ndarray:
        """(H, W) bool: rectified reference pixels that come from inside both source images
        (un-transposed layout)."""
        x1, y1, x2, y2 = self.maps
        w, h = self.size
        return (x1 >= 0) & (x1 <= w - 1) & (y1 >= 0) & (y1 <= h - 1)

    def untranspose(self, disparity_px: np.ndarray) -> np.ndarray:
        """A disparity computed on :meth:`remap`'s images, back in the rectified reference layout."""
        d = np.asarray(disparity_px)
        return np.ascontiguousarray(d.T) if self.vertical else d

    def points_from_disparity(self, disparity_px: np.ndarray, min_disparity_px: float = 0.5,
                              stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Reference-camera points of a disparity in the rectified reference layout.

        Parameters
        ----------
        disparity_px : (H, W) ndarray
            Disparity of the rectified reference view [px], NaN = none, **un-transposed** (pass a
            disparity of :meth:`remap`'s images through :meth:`untranspose` first).
        min_disparity_px : float
            Smaller disparities are dropped.
        stride : int
            Every ``stride``-th rectified pixel in each direction.

        Returns
        -------
        points : (N, 3) ndarray
            Points in the reference camera's frame (OpenCV axes, not rectified) [m].
        disparity : (N,) ndarray
            Their disparities [px] (for the error model ``sigma_Z = Z^2 sigma_d / (f B)``).
        """
        d = np.asarray(disparity_px)
        v, u = np.mgrid[0:d.shape[0]:stride, 0:d.shape[1]:stride]
        dd = d[::stride, ::stride]
        ok = np.isfinite(dd) & (dd > min_disparity_px)
        u, v, dd = u[ok].astype(float), v[ok].astype(float), dd[ok].astype(float)
        z = self.focal_px * self.baseline_m / dd
        rect = np.stack([(u - self.cx) * z / self.focal_px, (v - self.cy) * z / self.focal_px, z], axis=1)
        return rect @ self.R1, dd  # R1^T p_rect for every row


def order_pair(second_from_first: Pose) -> tuple[bool, bool]:
    """(swap, vertical) for a pair: whether to swap the views so the second camera lies toward +x
    (horizontal stereo) or +y (vertical stereo) of the first, and whether the stereo is vertical."""
    c = second_from_first.inverse().translation  # second camera's centre in the first's frame
    vertical = abs(c[1]) > abs(c[0])
    return bool((c[1] if vertical else c[0]) < 0), vertical


def rectify_pair(camera1: Camera, camera2: Camera, second_from_first: Pose, alpha: float = 0.0) -> Rectification:
    """Rectify two views with their lens models.

    Parameters
    ----------
    camera1, camera2 : Camera
        Intrinsics and distortion of the two views (the same size).
    second_from_first : Pose
        ``camera2_from_camera1``: ``p_2 = R p_1 + t`` [m] (its translation sets the baseline and the scale).
    alpha : float
        ``cv2.stereoRectify``'s free scaling (its rotations do not depend on it; the new camera
        matrix is ours: the sensor's mean focal length, the optical axes centred).

    Returns
    -------
    Rectification

    Raises
    ------
    InputError
        For cameras of different sizes or a zero baseline.
    """
    if (camera1.width, camera1.height) != (camera2.width, camera2.height):
        raise InputError(f"camera2: expected the size of camera1 {camera1.width}x{camera1.height}, "
                         f"got {camera2.width}x{camera2.height}")
    baseline = float(np.linalg.norm(second_from_first.translation))
    positive("baseline_m", baseline)
    swap, vertical = order_pair(second_from_first)
    if swap:
        cam_a, cam_b, pose = camera2, camera1, second_from_first.inverse()
    else:
        cam_a, cam_b, pose = camera1, camera2, second_from_first
    size = (camera1.width, camera1.height)
    R = as_array("rotation", pose.rotation, (3, 3)).astype(np.float64)
    t = pose.translation.astype(np.float64).reshape(3, 1)
    R1, R2, _P1, _P2, _Q, _roi1, _roi2 = cv2.stereoRectify(
        cam_a.K, cam_a.dist, cam_b.K, cam_b.dist, size, R, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=float(alpha))
    # OpenCV's own new camera matrix shrinks to its valid rectangle, which for a baseline at an
    # angle to the image axes (a diagonal pair) collapses (focal lengths of 10^4-10^5 px). Keep the
    # sensor's focal length instead, and centre the two views' optical axes in the rectified image.
    f = 0.25 * (cam_a.fx + cam_a.fy + cam_b.fx + cam_b.fy)
    axes = []
    for cam, Rk in ((cam_a, R1), (cam_b, R2)):
        ray = Rk @ np.linalg.solve(cam.K, np.array([cam.K[0, 2], cam.K[1, 2], 1.0]))
        axes.append(ray[:2] / ray[2])
    mx, my = np.mean(axes, axis=0)
    K_new = np.array([[f, 0.0, (size[0] - 1) / 2 - f * mx], [0.0, f, (size[1] - 1) / 2 - f * my], [0.0, 0.0, 1.0]])
    t_rect = R2 @ t.ravel()  # the baseline in the rectified frame: along x, or along y when vertical
    vertical = bool(abs(t_rect[1]) > abs(t_rect[0]))
    x1, y1 = cv2.initUndistortRectifyMap(cam_a.K, cam_a.dist, R1, K_new, size, cv2.CV_32FC1)
    x2, y2 = cv2.initUndistortRectifyMap(cam_b.K, cam_b.dist, R2, K_new, size, cv2.CV_32FC1)
    P1 = K_new
    return Rectification(1 if swap else 0, vertical, R1, R2, float(P1[0, 0]), float(P1[0, 2]), float(P1[1, 2]),
                         baseline, size, (x1, y1, x2, y2))


__all__ = ["Rectification", "order_pair", "rectify_pair"]
