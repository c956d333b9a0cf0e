"""Post-processing of disparity maps, usable with every matcher.

All functions take and return (H, W) float32 disparity maps in pixels with NaN where invalid, and
never write zero for "unknown". The usual order is: left-right check, speckle removal, hole filling,
then the 5x5 median of the thesis (:func:`postprocess` applies it).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba as nb
import numpy as np

from heteronav.checks import positive
from heteronav.errors import InputError

#: Thesis's median window (section 3.1.2.2).
MEDIAN_SIZE_PX = 5


@dataclass(frozen=True)
class PostProcess:
    """Which post-processing steps to run, and their parameters.

    Attributes
    ----------
    lr_max_diff_px : float or None
        Left-right check tolerance [px]; None skips the check.
    speckle_size_px : int
        Connected regions of fewer pixels than this are removed (0 = off).
    speckle_max_diff_px : float
        Neighbours closer than this [px] belong to the same region.
    fill : bool
        Fill holes along each row with the smaller (background) of the nearest valid neighbours.
    median_size_px : int
        Odd window of the NaN-aware median filter (0 = off; the thesis uses 5).
    subpixel_window_px : int
        Odd window of the Lucas-Kanade sub-pixel refinement (0 = off), run last; see
        :func:`heteronav.perception.subpixel.refine_subpixel`.
    stride_px : int
        The median and the sub-pixel refinement run only on the pixels ``[::stride_px, ::stride_px]``
        (default 1: all), for a caller that keeps only those (motion stereo's points are every
        ``stride``-th pixel of a 960x720 pair: at stride 2 this saves three quarters of the two
        steps, with the same values on the kept pixels). The LR check and speckle removal always
        see the whole map.
    """

    lr_max_diff_px: float | None = 1.0
    speckle_size_px: int = 100
    speckle_max_diff_px: float = 1.0
    fill: bool = True
    median_size_px: int = MEDIAN_SIZE_PX
    subpixel_window_px: int = 0
    stride_px: int = 1

    def __post_init__(self) -> None:
        if int(self.stride_px) < 1:
            raise InputError(f"stride_px: expected an integer >= 1, got {self.stride_px}")
        if self.lr_max_diff_px is not None:
            positive("lr_max_diff_px", self.lr_max_diff_px)
        if self.speckle_size_px < 0:
            raise InputError(f"speckle_size_px: expected >= 0, got {self.speckle_size_px}")
        positive("speckle_max_diff_px", self.speckle_max_diff_px)
        if self.median_size_px < 0 or (self.median_size_px and self.median_size_px % 2 == 0):
            raise InputError(f"median_size_px: expected 0 or an odd size, got {self.median_size_px}")
        if self.subpixel_window_px < 0 or (self.subpixel_window_px and (self.subpixel_window_px % 2 == 0
                                                                       or self.subpixel_window_px < 3)):
            raise InputError(f"subpixel_window_px: expected 0 or an odd size >= 3, got {self.subpixel_window_px}")


#: No post-processing at all: the matcher's raw output.
RAW = PostProcess(lr_max_diff_px=None, speckle_size_px=0, fill=False, median_size_px=0)


@nb.njit(cache=True)
def _lr_check(dl, dr, tol):
    h, w = dl.shape
    out = dl.copy()
    for r in range(h):
        for c in range(w):
            d = dl[r, c]
            if not np.isfinite(d):
                continue
            cr = int(np.floor(c - d + 0.5))
            if cr < 0 or cr >= w:
                out[r, c] = np.nan
                continue
            e = dr[r, cr]
            if not np.isfinite(e) or abs(e - d) > tol:
                out[r, c] = np.nan
    return out


def lr_check(left_disp: np.ndarray, right_disp: np.ndarray, max_diff_px: float = 1.0) -> np.ndarray:
    """Invalidate left disparities that the right view's disparity does not confirm.

    Parameters
    ----------
    left_disp : (H, W) float ndarray
        Disparity of the left view [px]; left (u, v) matches right (u - d, v).
    right_disp : (H, W) float ndarray
        Disparity of the right view [px]; right (u, v) matches left (u + d, v).
    max_diff_px : float
        Largest accepted ``|d_left(u) - d_right(u - d_left(u))|`` [px].

    Returns
    -------
    (H, W) float32 ndarray
        ``left_disp`` with NaN where the check fails.

    Raises
    ------
    InputError
        If the maps differ in shape or ``max_diff_px`` is not positive.

    Examples
    --------
    >>> d = np.full((2, 4), 1.0, np.float32)
    >>> lr_check(d, d)[0].tolist()
    [nan, 1.0, 1.0, 1.0]
    """
    dl = _as_disp("left_disp", left_disp)
    dr = _as_disp("right_disp", right_disp)
    if dl.shape != dr.shape:
        raise InputError(f"right_disp: expected shape {dl.shape} like left_disp, got {dr.shape}")
    return _lr_check(dl, dr, np.float32(positive("max_diff_px", max_diff_px)))


@nb.njit(cache=True)
def _speckles(d, max_size, max_diff):
    h, w = d.shape
    out = d.copy()
    label = np.zeros((h, w), np.int32)
    stack = np.empty(h * w, np.int64)
    members = np.empty(h * w, np.int64)
    cur = 0
    for r0 in range(h):
        for c0 in range(w):
            if label[r0, c0] != 0 or not np.isfinite(d[r0, c0]):
                continue
            cur += 1
            label[r0, c0] = cur
            top = 0
            stack[0] = r0 * w + c0
            top = 1
            n = 0
            while top > 0:
                top -= 1
                idx = stack[top]
                members[n] = idx
                n += 1
                r = idx // w
                c = idx - r * w
                v = d[r, c]
                for k in range(4):
                    rr = r + (1 if k == 0 else -1 if k == 1 else 0)
                    cc = c + (1 if k == 2 else -1 if k == 3 else 0)
                    if rr < 0 or rr >= h or cc < 0 or cc >= w or label[rr, cc] != 0:
                        continue
                    u = d[rr, cc]
                    if np.isfinite(u) and abs(u - v) <= max_diff:
                        label[rr, cc] = cur
                        stack[top] = rr * w + cc
                        top += 1
            if n < max_size:
                for i in range(n):
                    idx = members[i]
                    out[idx // w, idx % w] = np.nan
    return out


def remove_speckles(disp: np.ndarray, max_size_px: int = 100, max_diff_px: float = 1.0) -> np.ndarray:
    """Invalidate small connected regions (speckles) of a disparity map.

    Two 4-neighbours belong to one region when their disparities differ by at most ``max_diff_px``.

    Parameters
    ----------
    disp : (H, W) float ndarray
        Disparity [px], NaN invalid.
    max_size_px : int
        Regions with fewer pixels than this become NaN.
    max_diff_px : float
        Connectivity threshold [px].

    Returns
    -------
    (H, W) float32 ndarray

    Examples
    --------
    >>> d = np.zeros((5, 5), np.float32); d[2, 2] = 9
    >>> bool(np.isnan(remove_speckles(d, 4)[2, 2]))
    True
    """
    d = _as_disp("disp", disp)
    if int(max_size_px) < 0:
        raise InputError(f"max_size_px: expected >= 0, got {max_size_px}")
    if max_size_px == 0:
        return d.copy()
    return _speckles(d, int(max_size_px), np.float32(positive("max_diff_px", max_diff_px)))


@nb.njit(cache=True)
def _fill_rows(d):
    h, w = d.shape
    out = d.copy()
    for r in range(h):
        last = np.nan
        left = np.empty(w, np.float32)
        for c in range(w):
            if np.isfinite(d[r, c]):
                last = d[r, c]
            left[c] = last
        last = np.nan
        for c in range(w - 1, -1, -1):
            if np.isfinite(d[r, c]):
                last = d[r, c]
                continue
            a = left[c]
            if np.isfinite(a) and np.isfinite(last):
                out[r, c] = min(a, last)
            elif np.isfinite(a):
                out[r, c] = a
            elif np.isfinite(last):
                out[r, c] = last
    return out


def fill_holes(disp: np.ndarray) -> np.ndarray:
    """Fill invalid pixels along each row with the smaller of the nearest valid neighbours.

    Occlusions belong to the background, whose disparity is the smaller one, so this is the usual
    background fill. Rows with no valid pixel stay NaN; a second pass down the columns fills them.

    Parameters
    ----------
    disp : (H, W) float ndarray
        Disparity [px], NaN invalid.

    Returns
    -------
    (H, W) float32 ndarray

    Examples
    --------
    >>> fill_holes(np.array([[3, np.nan, 1, np.nan]], np.float32)).tolist()
    [[3.0, 1.0, 1.0, 1.0]]
    """
    d = _as_disp("disp", disp)
    out = _fill_rows(d)
    if np.isnan(out).any():
        out = _fill_rows(np.ascontiguousarray(out.T)).T.copy()
    return out


@nb.njit(cache=True, parallel=True)
def _nanmedian(d, size, stride):
    h, w = d.shape
    k = size // 2
    out = d.copy()
    for ru in nb.prange((h + stride - 1) // stride):
        r = ru * stride
        buf = np.empty(size * size, np.float32)
        for c in range(0, w, stride):
            if not np.isfinite(d[r, c]):
                out[r, c] = np.nan
                continue
            n = 0
            for rr in range(max(r - k, 0), min(r + k + 1, h)):
                for cc in range(max(c - k, 0), min(c + k + 1, w)):
                    v = d[rr, cc]
                    if np.isfinite(v):
                        # insertion into the sorted prefix buf[:n]
                        j = n
                        while j > 0 and buf[j - 1] > v:
                            buf[j] = buf[j - 1]
                            j -= 1
                        buf[j] = v
                        n += 1
            out[r, c] = buf[n // 2] if n % 2 == 1 else 0.5 * (buf[n // 2 - 1] + buf[n // 2])
    return out


def median_filter(disp: np.ndarray, size_px: int = MEDIAN_SIZE_PX, stride: int = 1) -> np.ndarray:
    """NaN-aware median filter: each valid pixel gets the median of the valid pixels around it.

    Invalid pixels stay invalid (the filter never invents values).

    Parameters
    ----------
    disp : (H, W) float ndarray
        Disparity [px], NaN invalid.
    size_px : int
        Odd window side (5 in the thesis).
    stride : int
        Filter only the pixels ``[::stride, ::stride]``; the others keep their input value
        (default 1: every pixel).

    Returns
    -------
    (H, W) float32 ndarray

    Examples
    --------
    >>> d = np.ones((5, 5), np.float32); d[2, 2] = 50
    >>> float(median_filter(d, 3)[2, 2])
    1.0
    """
    d = _as_disp("disp", disp)
    if int(size_px) <= 0 or int(size_px) % 2 == 0:
        raise InputError(f"size_px: expected an odd positive size, got {size_px}")
    if int(stride) < 1:
        raise InputError(f"stride: expected an integer >= 1, got {stride}")
    if int(size_px) in (3, 5) and np.isfinite(d).all():
        return cv2.medianBlur(d, int(size_px))  # OpenCV float median (3, 5 only); it replicates the edge, so the outer 2 px may differ
    return _nanmedian(d, int(size_px), int(stride))


def postprocess(left_disp: np.ndarray, right_disp: np.ndarray | None, steps: PostProcess,
                left: np.ndarray | None = None, right: np.ndarray | None = None) -> np.ndarray:
    """Apply the steps of ``steps`` in order: LR check, speckles, fill, median, sub-pixel refinement.

    The LR check is skipped when ``right_disp`` is None; the refinement needs the grey images
    ``left`` and ``right`` (H, W) and is skipped without them.
    """
    d = _as_disp("left_disp", left_disp)
    if steps.lr_max_diff_px is not None and right_disp is not None:
        d = lr_check(d, right_disp, steps.lr_max_diff_px)
    if steps.speckle_size_px:
        d = remove_speckles(d, steps.speckle_size_px, steps.speckle_max_diff_px)
    if steps.fill:
        d = fill_holes(d)
    if steps.median_size_px:
        d = median_filter(d, steps.median_size_px, steps.stride_px)
    if steps.subpixel_window_px and left is not None and right is not None:
        from heteronav.perception.subpixel import refine_subpixel

        d = refine_subpixel(d, left, right, steps.subpixel_window_px, stride=steps.stride_px)
    return d


def _as_disp(name: str, value) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 2:
        raise InputError(f"{name}: expected a disparity map of shape (H, W), got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float32)
