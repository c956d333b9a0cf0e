"""OpenCV's StereoBM and StereoSGBM, returning float pixels with NaN where OpenCV gives no match.

OpenCV returns 16x fixed point with ``minDisparity - 1`` (times 16) for "no match"; we divide by 16
and map those to NaN. The right view's disparity (for the left-right check) comes from matching
the mirrored pair, so both maps use the same matcher and parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: OpenCV's fixed-point disparity scale.
CV_DISP_SCALE = 16


@dataclass(frozen=True)
class BMOptions:
    """StereoBM parameters (OpenCV names). ``block_size`` is odd, 5..255."""

    block_size: int = 15
    prefilter_cap: int = 31
    texture_threshold: int = 10
    uniqueness_ratio: int = 10


@dataclass(frozen=True)
class SGBMOptions:
    """StereoSGBM parameters (OpenCV names); P1 and P2 are per channel and per window pixel.

    ``p1``/``p2`` multiply ``channels * block_size**2`` as in OpenCV's samples. Defaults from a grid
    over block size (3, 5, 7), p1 (4, 8), p2 (32, 64, 128) and uniqueness (5, 10) on the 8 shared
    Middlebury scenes with the default post-processing (mean bad-2 3.07 % at block 3 vs 3.28 % at 5).
    """

    block_size: int = 3
    p1: int = 8
    p2: int = 32
    uniqueness_ratio: int = 10
    prefilter_cap: int = 63
    mode: str = "sgbm"  # "sgbm" (5 paths), "hh" (8 paths), "3way"
    colour: bool = True


_MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "hh": cv2.STEREO_SGBM_MODE_HH,
          "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY}


def _num_disp(min_disp: int, max_disp: int) -> int:
    n = max_disp - min_disp + 1
    return int(np.ceil(n / 16.0) * 16)


def _to_float(raw: np.ndarray, min_disp: int, max_disp: int) -> np.ndarray:
    d = raw.astype(np.float32) / CV_DISP_SCALE
    d[(raw < min_disp * CV_DISP_SCALE) | (d > max_disp)] = np.nan
    return d


def _grey(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _pad(img: np.ndarray, n: int) -> np.ndarray:
    # OpenCV leaves the first numDisparities columns empty; pad on the left so they are matched too.
    return cv2.copyMakeBorder(img, 0, 0, n, 0, cv2.BORDER_REPLICATE)


def _run(matcher, left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int, pad: int, want_right: bool):
    raw = matcher.compute(_pad(left, pad), _pad(right, pad))[:, pad:]
    dl = _to_float(raw, min_disp, max_disp)
    dr = None
    if want_right:
        # Mirror: right view matched against the left one. Disparities keep their sign in the mirror.
        rm = np.ascontiguousarray(right[:, ::-1])
        lm = np.ascontiguousarray(left[:, ::-1])
        raw_r = matcher.compute(_pad(rm, pad), _pad(lm, pad))[:, pad:]
        dr = np.ascontiguousarray(_to_float(raw_r, min_disp, max_disp)[:, ::-1])
    return dl, dr


def match_bm(left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int, options: BMOptions,
             want_right: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """OpenCV StereoBM on grey images; returns (left, right or None) disparity [px], NaN invalid."""
    n = _num_disp(min_disp, max_disp)
    m = cv2.StereoBM_create(numDisparities=n, blockSize=int(options.block_size))
    m.setMinDisparity(int(min_disp))
    m.setPreFilterCap(int(options.prefilter_cap))
    m.setTextureThreshold(int(options.texture_threshold))
    m.setUniquenessRatio(int(options.uniqueness_ratio))
    m.setSpeckleWindowSize(0)
    return _run(m, _grey(left), _grey(right), min_disp, max_disp, n + max(min_disp, 0), want_right)


def match_sgbm(left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int, options: SGBMOptions,
               want_right: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """OpenCV StereoSGBM; returns (left, right or None) disparity [px], NaN invalid."""
    if not options.colour:
        left, right = _grey(left), _grey(right)
    cn = 1 if left.ndim == 2 else left.shape[2]
    bs = int(options.block_size)
    n = _num_disp(min_disp, max_disp)
    m = cv2.StereoSGBM_create(minDisparity=int(min_disp), numDisparities=n, blockSize=bs,
                              P1=int(options.p1) * cn * bs * bs, P2=int(options.p2) * cn * bs * bs,
                              disp12MaxDiff=-1, preFilterCap=int(options.prefilter_cap),
                              uniquenessRatio=int(options.uniqueness_ratio), speckleWindowSize=0,
                              speckleRange=0, mode=_MODES[options.mode])
    return _run(m, left, right, min_disp, max_disp, n + max(min_disp, 0), want_right)
