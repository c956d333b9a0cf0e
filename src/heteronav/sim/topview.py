"""A top view of the whole scene with its stereo disparity: the input of the image-based planner.

A nadir camera over the scene centre, north-up, with focal length ``altitude / resolution`` and the
grid's size, so the ground plane z = 0 maps exactly onto the scene grid's cells; elevated points
shift by their parallax, as in a real top-view photograph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.sim.render import render_stereo
from heteronav.sim.scene import Scene

#: Default disparity of the ground plane in the top view [px].
GROUND_DISPARITY_PX = 40.0


@dataclass(frozen=True)
class TopView:
    """Top-view image and left disparity on (approximately) the scene grid.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray
        RGB left image; pixel (col, row) sees the ground point of grid cell (row, col) at z = 0.
    right : (H, W, 3) uint8 ndarray
        RGB right image of the rectified pair.
    disparity : (H, W) float32 ndarray
        Exact left disparity [px]; larger means closer to the camera (higher terrain).
    focal_px, baseline_m, altitude_m : float
    camera : Camera
    """

    image: np.ndarray
    right: np.ndarray
    disparity: np.ndarray
    focal_px: float
    baseline_m: float
    altitude_m: float
    camera: Camera

    def elevation_from_disparity(self, disparity: np.ndarray) -> np.ndarray:
        """Elevation [m] = altitude - f B / d."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.altitude_m - self.focal_px * self.baseline_m / disparity


def render_top_view(scene: Scene, altitude_m: float | None = None, baseline_m: float | None = None,
                    rng=None, noise_sigma: float = 0.0) -> TopView:
    """Render the scene's top view and its exact disparity.

    Parameters
    ----------
    scene : Scene
    altitude_m : float, optional
        Camera height; default gives a 60 deg horizontal field of view over the scene width.
    baseline_m : float, optional
        Stereo baseline; default makes the ground disparity :data:`GROUND_DISPARITY_PX`.
    """
    g = scene.grid
    width_m = g.cols * g.resolution_m
    if altitude_m is None:
        altitude_m = width_m / (2 * np.tan(np.deg2rad(30.0)))
    f = altitude_m / g.resolution_m
    if baseline_m is None:
        baseline_m = GROUND_DISPARITY_PX * g.resolution_m
    K = np.array([[f, 0, (g.cols - 1) / 2], [0, f, (g.rows - 1) / 2], [0, 0, 1.0]])
    cam = Camera(g.cols, g.rows, K, np.zeros(5))
    centre = g.cell_to_world(np.array([[(g.rows - 1) / 2, (g.cols - 1) / 2]]))[0]
    # the left camera sits over the grid centre, so the left image is aligned with the grid
    pose = world_from_nadir_camera([centre[0], centre[1], altitude_m], 0.0, 0.0, np.pi / 2)
    st = render_stereo(scene, cam, pose, baseline_m, rng=rng, noise_sigma=noise_sigma)
    return TopView(st.left.image, st.right.image, st.disparity_px, f, float(baseline_m), float(altitude_m), cam)
