import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception.postprocess import (RAW, PostProcess, fill_holes, lr_check, median_filter, postprocess,
                                              remove_speckles)


def test_lr_check_keeps_consistent_and_rejects_inconsistent():
    dl = np.full((3, 10), 2.0, np.float32)
    dr = np.full((3, 10), 2.0, np.float32)
    dr[1, 5] = 6.0  # left pixel (u=7, v=1) maps to right u=5, which disagrees
    out = lr_check(dl, dr, 1.0)
    assert out.shape == dl.shape and out.dtype == np.float32
    assert np.isnan(out[:, :2]).all()  # matches fall off the right image
    assert np.isnan(out[1, 7]) and np.isfinite(out[1, 6]) and np.isfinite(out[0, 7])
    assert np.isfinite(out).sum() == 3 * 8 - 1


def test_lr_check_errors():
    with pytest.raises(InputError, match="right_disp"):
        lr_check(np.zeros((3, 4)), np.zeros((3, 5)))
    with pytest.raises(InputError, match="max_diff_px"):
        lr_check(np.zeros((3, 4)), np.zeros((3, 4)), 0.0)
    with pytest.raises(InputError, match="left_disp"):
        lr_check(np.zeros(4), np.zeros(4))


def test_speckles_removes_small_regions_only():
    d = np.full((20, 20), 5.0, np.float32)
    d[2:4, 2:4] = 12.0  # 4 px speckle
    d[10:18, 10:18] = 20.0  # 64 px region
    out = remove_speckles(d, max_size_px=10, max_diff_px=1.0)
    assert np.isnan(out[2:4, 2:4]).all()
    assert np.all(out[10:18, 10:18] == 20.0)
    assert np.isfinite(out).sum() == 400 - 4
    assert np.array_equal(remove_speckles(d, 0), d)
    with pytest.raises(InputError, match="max_size_px"):
        remove_speckles(d, -1)


def test_fill_uses_the_background_and_fills_everything():
    d = np.array([[8, np.nan, np.nan, 3, np.nan], [np.nan] * 5, [1, 2, 3, 4, 5]], np.float32)
    out = fill_holes(d)
    assert out.shape == d.shape and np.isfinite(out).all()
    assert out[0].tolist() == [8, 3, 3, 3, 3]
    assert out[2].tolist() == [1, 2, 3, 4, 5]  # valid pixels unchanged
    assert np.isnan(fill_holes(np.full((2, 2), np.nan))).all()


def test_median_matches_numpy_and_ignores_nan():
    rng = np.random.default_rng(0)
    d = rng.normal(10, 3, (15, 17)).astype(np.float32)
    out = median_filter(d, 5)
    assert out.shape == d.shape
    assert out[7, 8] == pytest.approx(np.median(d[5:10, 6:11]))
    d[7, 8] = np.nan
    d[6, 6] = np.nan
    out = median_filter(d, 5)
    assert np.isnan(out[7, 8])
    assert out[6, 9] == pytest.approx(np.nanmedian(d[4:9, 7:12]))
    with pytest.raises(InputError, match="size_px"):
        median_filter(d, 4)


def test_postprocess_steps_and_validation():
    d = np.full((10, 10), 4.0, np.float32)
    d[5, 5] = np.nan
    assert np.isnan(postprocess(d, None, RAW)[5, 5])
    assert postprocess(d, None, PostProcess(lr_max_diff_px=None, speckle_size_px=10))[5, 5] == 4.0
    assert np.isnan(postprocess(d, None, PostProcess(lr_max_diff_px=None))).all()  # 99 px < 100: one speckle
    with pytest.raises(InputError, match="median_size_px"):
        PostProcess(median_size_px=4)
    with pytest.raises(InputError, match="subpixel_window_px"):
        PostProcess(subpixel_window_px=2)
    with pytest.raises(InputError, match="lr_max_diff_px"):
        PostProcess(lr_max_diff_px=-1)


def test_shape_errors_name_the_argument():
    from heteronav.perception.subpixel import refine_subpixel

    with pytest.raises(InputError, match="disp"):
        fill_holes(np.zeros(3))
    with pytest.raises(InputError, match="disp"):
        median_filter(np.zeros((2, 2, 2)))
    with pytest.raises(InputError, match="left"):
        refine_subpixel(np.zeros((4, 4)), np.zeros((4, 5)), np.zeros((4, 4)))
    with pytest.raises(InputError, match="window_px"):
        refine_subpixel(np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4)), 4)


def test_stride_filters_and_refines_the_kept_pixels_exactly_as_the_full_map():
    """PostProcess.stride_px: on the pixels [::s, ::s] the median and the sub-pixel refinement give
    what they give on the whole map; every other pixel keeps its input value."""
    from heteronav.perception.subpixel import refine_subpixel

    rng = np.random.default_rng(3)
    h, w = 40, 90
    right = (100 + 60 * rng.random((h, w))).astype(np.float32)
    right = (0.5 * right + 0.25 * np.roll(right, 1, 1) + 0.25 * np.roll(right, -1, 1)).astype(np.float32)
    true_d = 6.3
    cols = np.arange(w)[None, :] - true_d
    left = np.stack([np.interp(cols[0], np.arange(w), r) for r in right]).astype(np.float32)
    d = np.full((h, w), 6.0, np.float32) + rng.normal(0, 0.2, (h, w)).astype(np.float32)
    d[rng.random((h, w)) < 0.1] = np.nan
    for s in (2, 3):
        full_m, part_m = median_filter(d, 5), median_filter(d, 5, stride=s)
        np.testing.assert_array_equal(part_m[::s, ::s], full_m[::s, ::s])
        other = np.ones((h, w), bool)
        other[::s, ::s] = False
        np.testing.assert_array_equal(part_m[other], d[other])
        full_r, part_r = refine_subpixel(d, left, right, 7), refine_subpixel(d, left, right, 7, stride=s)
        np.testing.assert_array_equal(part_r[::s, ::s], full_r[::s, ::s])
        np.testing.assert_array_equal(part_r[other], d[other])
    # the refinement does move toward the true shift where the window is inside the image
    inner = full_r[5:-5, 15:-15]
    assert abs(float(np.nanmedian(inner)) - true_d) < 0.05
    a = postprocess(d, None, PostProcess(lr_max_diff_px=None, speckle_size_px=0, fill=False, subpixel_window_px=7),
                    left, right)
    b = postprocess(d, None, PostProcess(lr_max_diff_px=None, speckle_size_px=0, fill=False, subpixel_window_px=7,
                                         stride_px=2), left, right)
    np.testing.assert_array_equal(a[::2, ::2], b[::2, ::2])
    with pytest.raises(InputError, match="stride_px"):
        PostProcess(stride_px=0)
    with pytest.raises(InputError, match="stride"):
        median_filter(d, 5, stride=0)
