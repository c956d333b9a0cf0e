"""The reference planners used by the benchmarks, where installed, and the overlay."""

import numpy as np
import pytest

from heteronav.planning import validate, GridMap, plan
from heteronav.planning import anchors as anc
from heteronav.planning.overlay import PATH_RGB, draw_path


@pytest.fixture()
def small_map():
    b = np.zeros((30, 30), bool)
    b[5:25, 15] = True
    return GridMap.from_blocked(b)


def test_grid_anchors_agree_with_their_rules(small_map):
    pytest.importorskip("skimage", reason="scikit-image not installed (extra: bench)")
    r = anc.run_skimage_mcp(small_map, (15, 2), (15, 28))
    ours = plan(small_map, (15, 2), (15, 28), cut_corners=True)
    # MCP cuts corners with sqrt(2) diagonals: the same optimum as our A* with cut_corners
    assert r.length_cells == pytest.approx(ours.length_cells, abs=1e-6)


def test_pyastar2d_anchor_runs(small_map):
    pytest.importorskip("pyastar2d", reason="pyastar2d not installed (extra: bench)")
    r = anc.run_pyastar2d(small_map, (15, 2), (15, 28))
    assert r.cells is not None and tuple(r.cells[0]) == (15, 2) and tuple(r.cells[-1]) == (15, 28)
    assert r.time_s >= 0 and "corners cut" in r.rules


def test_every_available_anchor_runs_and_is_valid_under_its_rules(small_map):
    """Each installed anchor plans the small map end to end; a missing one is reported as such."""
    available = anc.available_anchors(grid_only=True)
    for fn in available:
        r = fn(small_map, (15, 2), (15, 28))
        assert r.cells is not None and tuple(r.cells[0]) == (15, 2) and tuple(r.cells[-1]) == (15, 28), r.name
        assert validate(r.cells, small_map, count_corner_touches="corners cut" not in r.rules).valid, r.name
    names = {f.__name__ for f in available}
    assert ("run_pyastar2d" in names) != ("pyastar2d" in anc.missing_anchors())


def test_overlay_draws_the_path(small_map):
    p = plan(small_map, (15, 2), (15, 28))
    img = draw_path(small_map, p.cells)
    assert img.shape == (30, 30, 3) and img.dtype == np.uint8
    mid = p.cells[len(p.cells) // 2].astype(int)
    assert tuple(img[mid[0], mid[1]]) == PATH_RGB
    assert tuple(draw_path(small_map, None)[10, 15]) != tuple(draw_path(small_map, None)[0, 0])
