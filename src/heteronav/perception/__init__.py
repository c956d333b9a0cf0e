"""Perception: stereo disparity (SAD, OpenCV BM/SGBM, census-SGM, learned costs) and its evaluation;
markers (start and goal detection); calibration and structure from motion."""

from heteronav.perception.postprocess import RAW, PostProcess, fill_holes, lr_check, median_filter, remove_speckles
from heteronav.perception.stereo import DEFAULT_METHOD, METHODS, PRESETS, Disparity, disparity

__all__ = ["DEFAULT_METHOD", "METHODS", "PRESETS", "RAW", "Disparity", "PostProcess", "disparity", "fill_holes",
           "lr_check", "median_filter", "remove_speckles"]
