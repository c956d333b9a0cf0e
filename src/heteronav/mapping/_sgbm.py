"""Stand-in disparity for the terrain stage: OpenCV's semi-global matcher.

The project's stereo module (``heteronav.perception.stereo``) replaces this at merge time; the
terrain builder itself only takes disparity arrays, so this is the one function to swap.
"""

from __future__ import annotations

import cv2
import numpy as np

#: SGBM block size [px] and the P1/P2 smoothness weights per channel and block pixel.
SGBM_BLOCK = 5
SGBM_P1, SGBM_P2 = 8, 32


def sgbm_disparity(left: np.ndarray, right: np.ndarray, max_disp: int) -> np.ndarray:
    """Left disparity of a rectified pair by StereoSGBM.

    Parameters
    ----------
    left, right : (H, W, 3) or (H, W) uint8 ndarray
        Rectified images; left pixel (u, v) matches right pixel (u - d, v).
    max_disp : int
        Largest disparity searched [px] (rounded up to a multiple of 16).

    Returns
    -------
    (H, W) float32 ndarray
        Disparity [px]; NaN where SGBM found none.
    """
    gl = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY) if left.ndim == 3 else left
    gr = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY) if right.ndim == 3 else right
    n = int(np.ceil(max(max_disp, 16) / 16.0)) * 16
    m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=n, blockSize=SGBM_BLOCK, P1=SGBM_P1 * SGBM_BLOCK ** 2,
                              P2=SGBM_P2 * SGBM_BLOCK ** 2, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                              disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_SGBM)
    d = m.compute(gl, gr).astype(np.float32) / 16.0
    d[d <= 0] = np.nan
    return d
