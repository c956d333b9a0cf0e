
import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.planning import GridMap, plan, validate
from heteronav.planning.image_planner import (accepted_pairs, detect_borders, disparity_image,
                                              line_intersection_lambdas, merge_endpoints)


def test_eq_4_6_lambdas():
    # crossing segments: (0,0)-(2,2) and (0,2)-(2,0) meet at their midpoints
    l1, l2, ok = line_intersection_lambdas(np.array([0.0, 0.0]), np.array([2.0, 2.0]),
                                           np.array([0.0, 2.0]), np.array([2.0, 0.0]))
    assert ok and l1 == pytest.approx(0.5) and l2 == pytest.approx(0.5)
    # lines meet beyond the second segment: lambda2 outside [0, 1]
    l1, l2, ok = line_intersection_lambdas(np.array([0.0, 0.0]), np.array([4.0, 0.0]),
                                           np.array([1.0, 1.0]), np.array([1.0, 3.0]))
    assert ok and l1 == pytest.approx(0.25) and l2 == pytest.approx(-0.5)
    _, _, ok = line_intersection_lambdas(np.array([0.0, 0.0]), np.array([1.0, 0.0]),
                                         np.array([0.0, 1.0]), np.array([1.0, 1.0]))
    assert not ok  # parallel: the matrix of eq. 4.6 is singular


def test_accepted_pairs_respects_borders_and_clearance():
    nodes = np.array([[0.0, 0.0], [0.0, 10.0], [10.0, 0.0]])
    wall = np.array([[-5.0, 5.0, 5.0, 5.0]])  # vertical border at col 5 for rows -5..5
    pairs = {tuple(p) for p in accepted_pairs(nodes, wall, 0.0)}
    # (0, 1) crosses the wall; (1, 2) passes through its end point (lambda2 = 1, a crossing)
    assert pairs == {(0, 2)}
    # (0, 2) runs 5 px from the wall: kept with a 4 px clearance, dropped with 6 px
    assert {tuple(p) for p in accepted_pairs(nodes, wall, 4.0)} == {(0, 2)}
    assert len(accepted_pairs(nodes, wall, 6.0)) == 0


def test_merge_endpoints_joins_close_ends():
    lines = np.array([[0.0, 0.0, 0.0, 10.0], [0.5, 10.5, 10.0, 10.0]])
    m = merge_endpoints(lines, 2.0)
    np.testing.assert_allclose(m[0, 2:], m[1, :2])
    np.testing.assert_allclose(merge_endpoints(lines, 0.0), lines)


def test_detect_borders_finds_a_drawn_line():
    edges = np.zeros((50, 50), np.uint8)
    cv2.line(edges, (5, 10), (45, 10), 255, 1)
    L = detect_borders(edges, 20, 20.0, 3.0)
    assert len(L) >= 1
    assert np.all(np.abs(L[:, [0, 2]] - 10) <= 1)


def synthetic_top_view(h=200, w=200):
    """Grass-like noise with a dark box, plus a disparity map with a box and a round hill."""
    rng = np.random.default_rng(0)
    base = (110 + 20 * rng.standard_normal((h, w))).clip(0, 255)
    base = cv2.GaussianBlur(base, (0, 0), 1.5)
    img = np.stack([base * 0.6, base, base * 0.5], axis=-1).astype(np.uint8)
    box = np.zeros((h, w), bool)
    box[60:140, 95:110] = True
    img[box] = (200, 40, 40)
    disp = np.full((h, w), 40.0)
    disp[box] += 8.0
    rr, cc = np.indices((h, w))
    hill = (rr - 40) ** 2 + (cc - 150) ** 2 <= 20 ** 2
    disp[hill] += 3.0 * np.cos(np.clip(np.hypot(rr - 40, cc - 150)[hill] / 20, 0, 1) * np.pi / 2)
    # true hazard: the box, and the hill where its slope exceeds 20 deg (depth z = f B / d, 1 cm cells)
    depth = 1000.0 * 0.04 / disp
    gy, gx = np.gradient(depth, 0.01)
    steep = np.degrees(np.arctan(np.hypot(gx, gy))) > 20.0
    truth = box | (steep & hill)
    return img, disp.astype(np.float32), truth


def test_image_planner_avoids_what_it_sees():
    img, disp, truth = synthetic_top_view()
    res = 0.01
    blind = GridMap.from_blocked(np.zeros(truth.shape, bool), res).inflate(0.03)
    p = plan(blind, (100, 20), (100, 180), planner="image", image=img, disparity=disp, focal_px=1000.0,
             baseline_m=0.04)
    assert p, p
    v = validate(p, GridMap.from_blocked(truth, res), robot_radius_m=0.0)
    assert v.hazard_cells_crossed == 0
    assert p.length_cells > 160.0  # it had to go round the box
    assert p.parameters["border_lines"] > 0 and p.parameters["corners"] > 0


def test_alternative_detectors_also_avoid():
    img, disp, truth = synthetic_top_view()
    blind = GridMap.from_blocked(np.zeros(truth.shape, bool), 0.01).inflate(0.03)
    found = 0
    for opts in ({"corner_method": "harris"}, {"corner_method": "shi-tomasi", "prefilter": "sobel"},
                 {"prefilter": "prewitt"}, {"prefilter": "log"}):
        p = plan(blind, (100, 20), (100, 180), planner="image", image=img, disparity=disp, focal_px=1000.0,
                 baseline_m=0.04, **opts)
        if p:  # a variant may find no chain of waypoints, but a path it returns must not cross
            found += 1
            assert validate(p, GridMap.from_blocked(truth, 0.01)).hazard_cells_crossed == 0, opts
        else:
            assert p.reason.value == "not_found"
    assert found >= 2


def test_thesis_colormap_mode_misses_a_small_disparity_jump():
    """With omega = 50 px, an 8 px box maps to ~40 grey levels: too weak for Canny 60/180, so the
    thesis's colour-map mode sees no border and goes straight through; the slope mode does not."""
    img, disp, truth = synthetic_top_view()
    blind = GridMap.from_blocked(np.zeros(truth.shape, bool), 0.01)
    p = plan(blind, (100, 20), (100, 180), planner="image", image=img, disparity=disp, disparity_mode="colormap")
    assert p and p.parameters["border_lines"] == 0
    assert validate(p, GridMap.from_blocked(truth, 0.01)).hazard_cells_crossed > 0


def test_disparity_image_modes():
    d = np.full((20, 20), 40.0)
    d[5:10, 5:10] = 45.0
    cm = disparity_image(d, "colormap", 50.0, 1, None, None, 0.01, 20.0)
    assert cm[7, 7] > cm[0, 0]
    sl = disparity_image(d, "slope", 50.0, 1, 1000.0, 0.04, 0.01, 20.0)
    assert sl[0, 0] == 0 and sl[5, 7] == 255


def test_image_planner_errors():
    img, disp, truth = synthetic_top_view(40, 40)
    blind = GridMap.from_blocked(np.zeros(truth.shape, bool))
    with pytest.raises(ValueError, match="image"):
        plan(blind, (0, 0), (39, 39), planner="image")
    with pytest.raises(ValueError, match="focal_px"):
        plan(blind, (0, 0), (39, 39), planner="image", image=img, disparity=disp)
    with pytest.raises(ValueError, match="prefilter"):
        plan(blind, (0, 0), (39, 39), planner="image", image=img, disparity=disp, prefilter="x",
             focal_px=1.0, baseline_m=1.0)
    with pytest.raises(ValueError, match="disparity: expected shape"):
        plan(blind, (0, 0), (39, 39), planner="image", image=img, disparity=disp[:10], focal_px=1.0, baseline_m=1.0)


# ---------------------------------------------------------------- memory-bounded steps (issue 15)
def _disparity_image_whole(disparity, mode, omega_px, window_px, focal_px, baseline_m, resolution_m, max_slope_deg):
    """The step (f) formula on whole arrays, as first written (the reference for the banded one)."""
    d = np.asarray(disparity, np.float64)
    valid = np.isfinite(d) & (d > 0)
    fill = float(np.median(d[valid]))
    d = np.where(valid, d, fill)
    if window_px > 1:
        d = cv2.blur(d, (int(window_px), int(window_px)))
    if mode == "colormap":
        return np.clip(((d - fill) / omega_px + 0.5) * 255.0, 0, 255).astype(np.uint8)
    gy, gx = np.gradient(focal_px * baseline_m / d, resolution_m)
    return np.clip(np.degrees(np.arctan(np.hypot(gx, gy))) / max_slope_deg * 255.0, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("shape", [(61, 47), (2, 30), (9, 2)])
def test_disparity_image_in_bands_gives_the_whole_arrays_bytes(monkeypatch, shape):
    import heteronav.planning.image_planner as ip

    rng = np.random.default_rng(4)
    d = 40.0 + 3.0 * rng.random(shape)
    d[rng.random(shape) < 0.1] = np.nan
    d[rng.random(shape) < 0.05] = -1.0
    args = (50.0, 5, 1000.0, 0.04, 0.01, 20.0)
    for band in (1, 3 * shape[1] + 1, 10 ** 7):  # one row, a few rows, the whole map at once
        monkeypatch.setattr(ip, "_BAND_ELEMENTS", band)
        for mode in ("slope", "colormap"):
            assert np.array_equal(disparity_image(d.astype(np.float32), mode, *args),
                                  _disparity_image_whole(d.astype(np.float32), mode, *args)), (band, mode)


def test_waypoints_pushed_in_blocks_are_those_pushed_at_once(monkeypatch):
    import heteronav.planning.image_planner as ip

    rng = np.random.default_rng(8)
    pts = rng.uniform(0, 100, (57, 2))
    lines = np.hstack([rng.uniform(0, 100, (23, 2)), rng.uniform(0, 100, (23, 2))])
    whole = ip._push_away(pts, lines, 4.0, (100, 100))
    monkeypatch.setattr(ip, "_PUSH_BLOCK_ELEMENTS", 5 * len(lines))
    blocks = ip._push_away(pts, lines, 4.0, (100, 100))
    assert len(whole) > 10 and np.array_equal(blocks, whole)


def _accepted_pairs_brute(nodes, lines, clearance):
    """Every node pair against every line (eq. 4.6 and the point-segment distances), no pruning."""
    def seg_dist(p, a, b):
        ab = b - a
        t = 0.0 if not ab.any() else min(max(float(np.dot(p - a, ab) / np.dot(ab, ab)), 0.0), 1.0)
        return float(np.hypot(*(a + t * ab - p)))

    out = []
    for i in range(len(nodes)):
        for j in range(i + 1, len(nodes)):
            p, q = nodes[i], nodes[j]
            ok = True
            for a, b in zip(lines[:, :2], lines[:, 2:]):
                l1, l2, inv = line_intersection_lambdas(p, q, a, b)
                if inv and 0 <= l1 <= 1 and 0 <= l2 <= 1:
                    ok = False
                elif clearance > 0 and min(seg_dist(p, a, b), seg_dist(q, a, b), seg_dist(a, p, q),
                                           seg_dist(b, p, q)) < clearance:
                    ok = False
                if not ok:
                    break
            if ok:
                out.append((i, j))
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), clearance=st.sampled_from([0.0, 0.5, 3.0, 8.0]))
def test_accepted_pairs_prune_by_boxes_without_changing_the_answer(seed, clearance):
    """The bounding-box test skips only lines that cannot cross a segment nor come within the
    clearance: the pairs are those of the test against every line."""
    rng = np.random.default_rng(seed)
    nodes = np.round(rng.uniform(0, 60, (int(rng.integers(2, 14)), 2)), 1)
    starts = np.round(rng.uniform(0, 60, (int(rng.integers(0, 25)), 2)), 1)
    lines = np.hstack([starts, np.round(starts + rng.normal(0, 6, starts.shape), 1)])
    got = [tuple(p) for p in accepted_pairs(nodes, lines.reshape(-1, 4), clearance)]
    assert got == _accepted_pairs_brute(nodes, lines.reshape(-1, 4), clearance)
