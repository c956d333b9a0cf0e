"""Disparity from a rectified stereo pair, behind one call: :func:`disparity`.

Methods (``method=``):

``sad``
    Block matching with the sum of absolute differences (numba). Options: ``window``,
    ``uniqueness``. ``preset="thesis"`` gives the thesis's omega = 50, window 10 (section 4.1.1 f).
``bm``, ``sgbm``
    OpenCV's StereoBM and StereoSGBM, in float pixels. Options: see :class:`BMOptions`,
    :class:`SGBMOptions` (defaults tuned on the Middlebury scenes in ``../shared/data/stereo``).
``sgm``
    Our census + SGM matcher (numba), see :class:`SGMOptions`.
``classifier``, ``cnn``
    Learned matching costs (:mod:`heteronav.perception.learned`).

Every method's raw output goes through :class:`PostProcess` (left-right check, speckle removal,
hole filling, 5x5 median); ``post=RAW`` turns it off. Convention: left pixel (u, v) matches right
pixel (u - d, v), d >= 0; depth Z = f B / d (``docs/conventions.md``).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import cv2
import numpy as np

from heteronav.checks import image as check_image
from heteronav.checks import positive
from heteronav.errors import InputError
from heteronav.perception.postprocess import RAW, PostProcess, postprocess
from heteronav.perception.stereo_opencv import BMOptions, SGBMOptions, match_bm, match_sgbm
from heteronav.perception.stereo_sad import THESIS_PRESET, SADOptions, match_sad
from heteronav.perception.stereo_sgm import SGMOptions, match_sgm

#: Methods :func:`disparity` knows.
METHODS = ("sad", "bm", "sgbm", "sgm", "classifier", "cnn")
#: The method used when none is named.
DEFAULT_METHOD = "sgbm"
#: Named presets: settings that fill in whatever the caller did not pass.
PRESETS = {"thesis": {"method": "sad", **THESIS_PRESET},
           "survey": {"method": "sgbm", "post": PostProcess(subpixel_window_px=7)}}

_OPTIONS = {"sad": SADOptions, "bm": BMOptions, "sgbm": SGBMOptions, "sgm": SGMOptions}
#: Default post-processing per method (the learned methods use the thesis's median only).
DEFAULT_POST = {
    "sad": PostProcess(lr_max_diff_px=1.0, speckle_size_px=100, fill=True, median_size_px=5),
    "bm": PostProcess(lr_max_diff_px=1.0, speckle_size_px=100, fill=True, median_size_px=5),
    "sgbm": PostProcess(lr_max_diff_px=1.0, speckle_size_px=100, fill=True, median_size_px=5),
    "sgm": PostProcess(lr_max_diff_px=1.0, speckle_size_px=100, fill=True, median_size_px=5),
    "classifier": PostProcess(lr_max_diff_px=None, speckle_size_px=0, fill=False, median_size_px=5),
    "cnn": PostProcess(lr_max_diff_px=1.0, speckle_size_px=100, fill=True, median_size_px=5),  # FC-DCNN: LR + fill + median
}


@dataclass(frozen=True)
class Disparity:
    """A disparity map of the left view, with the rig when known.

    Attributes
    ----------
    disparity_px : (H, W) float32 ndarray
        Disparity [px]; left (u, v) matches right (u - d, v). NaN where there is no estimate.
    method : str
        The method that made it.
    min_disp_px, max_disp_px : int
        The searched range [px], inclusive.
    focal_px : float or None
        Focal length of the rectified rig [px].
    baseline_m : float or None
        Baseline [m].
    time_s : float
        Wall time of the computation, post-processing included [s].
    """

    disparity_px: np.ndarray
    method: str
    min_disp_px: int
    max_disp_px: int
    focal_px: float | None = None
    baseline_m: float | None = None
    time_s: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.disparity_px.shape

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: where there is an estimate."""
        return np.isfinite(self.disparity_px)

    @property
    def density(self) -> float:
        """Share of pixels with an estimate, in [0, 1]."""
        return float(self.valid.mean())

    def depth_m(self) -> np.ndarray:
        """(H, W) float32 depth Z = f B / d [m] (camera z); NaN where d is missing or <= 0.

        Raises
        ------
        InputError
            If the rig (``focal_px``, ``baseline_m``) is unknown.
        """
        if self.focal_px is None or self.baseline_m is None:
            raise InputError("focal_px: the rig is unknown; pass focal_px and baseline_m to disparity()")
        d = self.disparity_px
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(d > 0, self.focal_px * self.baseline_m / d, np.nan)
        return z.astype(np.float32)


def _grey_float(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        img = cv2.cvtColor(_as_uint8(img), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(img, dtype=np.float32)


def _as_uint8(img: np.ndarray) -> np.ndarray:
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    return np.ascontiguousarray(np.clip(np.round(img), 0, 255).astype(np.uint8))


def make_options(method: str, options: dict):
    """Build the options dataclass of ``method`` from keyword options; unknown keys are an error."""
    cls = _OPTIONS.get(method)
    if cls is None:
        if options:
            raise InputError(f"options: method {method!r} takes no options, got {sorted(options)}")
        return None
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InputError(f"{unknown[0]}: not an option of method {method!r} (options: {', '.join(sorted(names))})")
    return cls(**options)


def disparity(left, right, method: str | None = None, max_disp: int | None = None, *, min_disp: int = 0,
              post: PostProcess | str | None = None, focal_px: float | None = None,
              baseline_m: float | None = None, preset: str | None = None, **options) -> Disparity:
    """Disparity of the left view of a rectified pair.

    Parameters
    ----------
    left, right : (H, W) or (H, W, 3) ndarray
        Rectified images, grey or RGB, uint8 (or float grey levels 0..255), the same size.
    method : str, optional
        One of :data:`METHODS`; default :data:`DEFAULT_METHOD` (or the preset's).
    max_disp : int, optional
        Largest disparity searched [px], inclusive (default 64, or the preset's).
    min_disp : int
        Smallest disparity searched [px] (default 0).
    post : PostProcess or "raw", optional
        Post-processing; default the method's entry in :data:`DEFAULT_POST`.
    focal_px, baseline_m : float, optional
        The rig, kept on the result for :meth:`Disparity.depth_m`.
    preset : str, optional
        A name in :data:`PRESETS`: ``"thesis"`` (SAD, omega = 50, window 10) or ``"survey"`` (SGBM
        with sub-pixel refinement, for elevation); its values fill in what is not passed.
    **options
        Method options (fields of the method's options dataclass, or of the learned model).

    Returns
    -------
    Disparity

    Raises
    ------
    InputError
        For images of different sizes, an unknown method or option, or an empty disparity range.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> right = rng.integers(0, 255, (40, 60)).astype(np.uint8)
    >>> left = np.roll(right, 4, axis=1)
    >>> d = disparity(left, right, "sad", max_disp=8)
    >>> round(float(np.nanmedian(d.disparity_px[:, 10:])), 2)
    4.0
    """
    if preset is not None:
        if preset not in PRESETS:
            raise InputError(f"preset: expected one of {sorted(PRESETS)}, got {preset!r}")
        p = dict(PRESETS[preset])
        method = method or p.pop("method")
        p.pop("method", None)
        max_disp = max_disp if max_disp is not None else p.pop("max_disp", None)
        p.pop("max_disp", None)
        post = post if post is not None else p.pop("post", None)
        p.pop("post", None)
        options = {**p, **options}
    method = DEFAULT_METHOD if method is None else method
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    max_disp = 64 if max_disp is None else max_disp
    if not float(max_disp).is_integer() or int(max_disp) <= 0:
        raise InputError(f"max_disp: expected a positive integer number of pixels, got {max_disp!r}")
    if not float(min_disp).is_integer() or int(min_disp) < 0 or int(min_disp) >= int(max_disp):
        raise InputError(f"min_disp: expected an integer in [0, max_disp), got {min_disp!r}")
    min_disp, max_disp = int(min_disp), int(max_disp)
    lim = check_image("left", left)
    rim = check_image("right", right)
    if lim.shape != rim.shape:
        raise InputError(f"right: expected the same size as left {lim.shape}, got {rim.shape}")
    if lim.ndim == 3 and lim.shape[2] not in (1, 3):
        raise InputError(f"left: expected 1 or 3 channels, got {lim.shape[2]}")
    if lim.ndim == 3 and lim.shape[2] == 1:
        lim, rim = lim[..., 0], rim[..., 0]
    if max_disp >= lim.shape[1]:
        raise InputError(f"max_disp: expected less than the image width {lim.shape[1]}, got {max_disp}")
    if focal_px is not None:
        positive("focal_px", focal_px)
    if baseline_m is not None:
        positive("baseline_m", baseline_m)
    if isinstance(post, str):
        if post != "raw":
            raise InputError(f"post: expected a PostProcess or 'raw', got {post!r}")
        post = RAW
    steps = DEFAULT_POST[method] if post is None else post

    t0 = time.perf_counter()
    want_right = steps.lr_max_diff_px is not None
    if method in ("classifier", "cnn"):
        from heteronav.perception import learned

        dl, dr = learned.match_learned(method, _grey_float(lim), _grey_float(rim), min_disp, max_disp,
                                       want_right, **options)
    else:
        opts = make_options(method, options)
        if method == "sad":
            dl, dr = match_sad(_grey_float(lim), _grey_float(rim), min_disp, max_disp, opts, want_right)
        elif method == "sgm":
            dl, dr = match_sgm(_grey_float(lim), _grey_float(rim), min_disp, max_disp, opts, want_right)
        elif method == "bm":
            dl, dr = match_bm(_as_uint8(lim), _as_uint8(rim), min_disp, max_disp, opts, want_right)
        else:
            dl, dr = match_sgbm(_as_uint8(lim), _as_uint8(rim), min_disp, max_disp, opts, want_right)
    grey = (_grey_float(lim), _grey_float(rim)) if steps.subpixel_window_px else (None, None)
    d = postprocess(dl, dr, steps, *grey)
    return Disparity(d, method, min_disp, max_disp, None if focal_px is None else float(focal_px),
                     None if baseline_m is None else float(baseline_m), time.perf_counter() - t0)
