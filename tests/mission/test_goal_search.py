"""Issue 15: the goal circle searched on a downscaled mosaic, then fitted at full resolution, lands
where the painted disc is (ground truth of a synthetic map image), and equals the direct search
when no downscaling applies."""

import cv2
import numpy as np
import pytest

from heteronav.mission.steps import find_goal_circle, goal_radius_range_px, goal_search_factor
from heteronav.perception.markers import DetectionError, detect_goal


def _map_image(rng, shape, centre, r_px):
    """Grass-like texture with the goal painted on it: a white disc in a red ring."""
    img = rng.normal(90, 25, (*shape, 3)).clip(0, 255).astype(np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    c = (int(round(centre[0] * 16)), int(round(centre[1] * 16)))
    cv2.circle(img, c, int(round(1.3 * r_px * 16)), (200, 30, 30), -1, cv2.LINE_AA, shift=4)
    cv2.circle(img, c, int(round(r_px * 16)), (245, 245, 245), -1, cv2.LINE_AA, shift=4)
    return img


@pytest.mark.parametrize(("seed", "res", "factor"), [(0, 0.016, 4), (1, 0.016, 4), (2, 0.0317, 2)])
def test_downscaled_search_finds_the_painted_goal(seed, res, factor):
    rng = np.random.default_rng(seed)
    # m/px: a 1 m goal is 62.5 px across its radius at 0.016 (searched 4x smaller), 31.5 px at a
    # 4x field's mosaic resolution (searched 2x smaller)
    r_px = 1.0 / res
    centre = rng.uniform([300, 300], [1700, 900])
    img = _map_image(rng, (1200, 2000), centre, r_px)
    assert goal_search_factor(r_px) == factor
    got = find_goal_circle(img, 1.0, res)
    assert np.hypot(*(got.centre_uv - centre)) < 2.5  # the Hough accumulator's cells are 1.5 px (dp = 1.5)
    assert got.radius_px == pytest.approx(1.3 * r_px, rel=0.1) or got.radius_px == pytest.approx(r_px, rel=0.1)


def test_no_downscaling_is_the_direct_search():
    rng = np.random.default_rng(3)
    res = 0.05  # a 1 m goal is 20 px: searched as it is
    img = _map_image(rng, (400, 500), (230.0, 170.0), 20.0)
    a = find_goal_circle(img, 1.0, res)
    b = detect_goal(img, goal_radius_range_px(1.0, res))
    assert np.array_equal(a.centre_uv, b.centre_uv) and a.radius_px == b.radius_px


def test_no_goal_is_a_detection_error():
    rng = np.random.default_rng(4)
    img = rng.normal(90, 25, (900, 1200, 3)).clip(0, 255).astype(np.uint8)
    with pytest.raises(DetectionError, match="^goal"):
        find_goal_circle(img, 1.0, 0.016)
