import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception import RAW, Disparity, PostProcess, disparity
from heteronav.perception.evaluate import disparity_metrics

CPU_METHODS = ("sad", "bm", "sgbm", "sgm")


@pytest.mark.parametrize("method", CPU_METHODS)
def test_every_method_recovers_two_planes(planes_pair, method):
    left, right, gt = planes_pair
    res = disparity(left, right, method, max_disp=16)
    assert isinstance(res, Disparity) and res.method == method
    assert res.disparity_px.shape == left.shape and res.disparity_px.dtype == np.float32
    assert (res.min_disp_px, res.max_disp_px) == (0, 16)
    inner = np.zeros_like(gt, bool)
    inner[8:-8, 20:-8] = True  # away from the borders that no window fully covers
    m = disparity_metrics(np.where(inner, res.disparity_px, np.nan), np.where(inner, gt, np.nan))
    assert m["bad1"] < 0.08, m
    assert m["density"] == 1.0  # the default post-processing fills holes


@pytest.mark.parametrize("method", CPU_METHODS)
def test_raw_output_marks_invalid_as_nan_never_zero(planes_pair, method):
    left, right, _ = planes_pair
    d = disparity(left, right, method, max_disp=16, min_disp=2, post=RAW).disparity_px
    finite = d[np.isfinite(d)]
    assert finite.size > 0.5 * d.size
    assert finite.min() >= 2 - 0.5 and finite.max() <= 16 + 0.5


def test_min_disp_range_is_searched(planes_pair):
    left, right, gt = planes_pair
    d = disparity(left, right, "sgm", max_disp=14, min_disp=4).disparity_px
    assert np.nanmedian(np.abs(d - gt)[10:-10, 25:-10]) < 0.5


def test_thesis_preset_is_sad_omega_50_window_10(planes_pair):
    left, right, gt = planes_pair
    res = disparity(left, right, preset="thesis")
    assert res.method == "sad" and res.max_disp_px == 50
    assert np.nanmedian(np.abs(res.disparity_px - gt)[10:-10, 25:-10]) < 0.5


def test_depth_from_rig(planes_pair):
    left, right, gt = planes_pair
    res = disparity(left, right, "sgbm", 16, focal_px=500.0, baseline_m=0.1)
    z = res.depth_m()
    assert z.shape == left.shape
    assert np.nanmedian(z[10:-10, 70:-10]) == pytest.approx(500 * 0.1 / 11, rel=0.03)
    with pytest.raises(InputError, match="focal_px"):
        disparity(left, right, "sgbm", 16).depth_m()


def test_bad_input_errors(planes_pair):
    left, right, _ = planes_pair
    with pytest.raises(InputError, match="right: expected the same size"):
        disparity(left, right[:, :-1])
    with pytest.raises(InputError, match="max_disp"):
        disparity(left, right, max_disp=0)
    with pytest.raises(InputError, match="max_disp"):
        disparity(left, right, max_disp=-5)
    with pytest.raises(InputError, match="min_disp"):
        disparity(left, right, max_disp=8, min_disp=8)
    with pytest.raises(InputError, match="method"):
        disparity(left, right, "magic")
    with pytest.raises(InputError, match="windw"):
        disparity(left, right, "sad", 16, windw=5)
    with pytest.raises(InputError, match="preset"):
        disparity(left, right, preset="nope")
    with pytest.raises(InputError, match="left"):
        disparity(np.zeros(5), np.zeros(5))
    with pytest.raises(InputError, match="baseline_m"):
        disparity(left, right, max_disp=8, baseline_m=-1.0)


def test_colour_and_grey_inputs_agree(planes_pair):
    left, right, _ = planes_pair
    rgb = disparity(np.dstack([left] * 3), np.dstack([right] * 3), "sgm", 16).disparity_px
    grey = disparity(left, right, "sgm", 16).disparity_px
    assert np.allclose(rgb, grey)


@pytest.mark.parametrize("method,limit", [("sgm", 0.06), ("sgbm", 0.12), ("sad", 0.12)])
def test_tsukuba_crop_against_ground_truth(tsukuba, method, limit):
    rows = slice(100, 220)
    l, r, gt = tsukuba.left[rows], tsukuba.right[rows], tsukuba.gt_px[rows]
    res = disparity(l, r, method, tsukuba.max_disp_px)
    m = disparity_metrics(res.disparity_px, gt)
    assert m["bad2"] < limit, m


def test_sgm_beats_plain_opencv_sgbm_on_tsukuba(tsukuba):
    raw_sgbm = disparity(tsukuba.left, tsukuba.right, "sgbm", tsukuba.max_disp_px, post=RAW, colour=False,
                         uniqueness_ratio=0)
    ours = disparity(tsukuba.left, tsukuba.right, "sgm", tsukuba.max_disp_px)
    assert disparity_metrics(ours.disparity_px, tsukuba.gt_px)["bad2"] < \
        0.75 * disparity_metrics(raw_sgbm.disparity_px, tsukuba.gt_px)["bad2"]


def test_subpixel_refinement_improves_a_fractional_shift():
    import cv2

    rng = np.random.default_rng(3)
    tex = cv2.GaussianBlur(rng.normal(128, 50, (50, 200)).astype(np.float32), (0, 0), 1.2)
    shift = 7.3
    xs = np.arange(150, dtype=np.float32)
    right = np.stack([np.interp(xs, np.arange(200), row) for row in tex])
    left = np.stack([np.interp(xs - shift, np.arange(200), row) for row in tex])
    plain = disparity(left, right, "sgbm", 16).disparity_px
    fine = disparity(left, right, "sgbm", 16, post=PostProcess(subpixel_window_px=7)).disparity_px
    core = (slice(10, -10), slice(30, -10))
    err_plain = np.abs(plain[core] - shift).mean()
    err_fine = np.abs(fine[core] - shift).mean()
    assert err_fine < 0.05 and err_fine < err_plain


def _refine_reference(disp, left, right, half, iters=5, max_shift=1.0):
    """The Gauss-Newton refinement written plainly, pixel by pixel and sample by sample."""
    h, w = disp.shape
    gx = np.zeros_like(right)
    gx[:, 1:-1] = 0.5 * (right[:, 2:] - right[:, :-2])
    sigma = max(half / 1.5, 0.5)
    out = disp.copy()
    for r in range(h):
        for c in range(w):
            d0 = float(disp[r, c])
            if not np.isfinite(d0):
                continue
            d, ok = d0, True
            for _ in range(iters):
                num = den = 0.0
                for rr in range(max(r - half, 0), min(r + half, h - 1) + 1):
                    for cc in range(max(c - half, 0), min(c + half, w - 1) + 1):
                        x = cc - d
                        if x < 0 or x > w - 1:
                            continue
                        x0 = min(int(np.floor(x)), w - 2)
                        f = x - x0
                        rv = right[rr, x0] * (1 - f) + right[rr, x0 + 1] * f
                        g = gx[rr, x0] * (1 - f) + gx[rr, x0 + 1] * f
                        wt = np.exp(-((rr - r) ** 2 + (cc - c) ** 2) / (2 * sigma * sigma))
                        num += wt * (left[rr, cc] - rv) * g
                        den += wt * g * g
                if den < 1e-6:
                    ok = False
                    break
                step = num / den
                d -= step
                if abs(d - d0) > max_shift:
                    ok = False
                    break
                if abs(step) < 1e-3:
                    break
            if ok:
                out[r, c] = d
    return out


def test_subpixel_kernel_matches_a_plain_reference_at_borders_and_nans():
    import cv2

    from heteronav.perception.subpixel import refine_subpixel

    rng = np.random.default_rng(11)
    right = cv2.GaussianBlur(rng.uniform(0, 255, (14, 40)).astype(np.float32), (0, 0), 1.5)
    left = np.roll(right, 3, axis=1) + rng.normal(0, 2, right.shape).astype(np.float32)
    disp = (3 + rng.uniform(-0.8, 0.8, right.shape)).astype(np.float32)
    disp[rng.random(right.shape) < 0.1] = np.nan
    disp[:, :2] = 0.0  # whole-pixel starts hit the f == 0 branch
    ours = refine_subpixel(disp, left, right, 5)
    ref = _refine_reference(disp, left, right, 2)
    assert np.array_equal(np.isnan(ours), np.isnan(ref))
    np.testing.assert_allclose(ours, ref, atol=2e-3, equal_nan=True)
    assert np.mean(np.abs(ours - disp) > 1e-3) > 0.3  # the refinement moved most pixels
