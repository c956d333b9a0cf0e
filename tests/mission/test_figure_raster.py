"""Issue 15: a large raster is drawn decimated (memory), over the same world extent, and a small one
as it is."""

import numpy as np

import heteronav.mission.figures as F
from heteronav.geometry.grid import GridSpec


def test_large_raster_is_decimated_over_the_same_extent():
    fig, ax = F.figure(2, 8.0, 4.0)
    big = np.arange(4500 * 300, dtype=np.float32).reshape(4500, 300)
    g = GridSpec((4500, 300), 0.02, (10.0, 100.0))
    F.show_map(ax[0], big, g, "big")
    im = ax[0].get_images()[0]
    step = int(np.ceil(4500 / F.MAX_FIGURE_RASTER_PX))
    assert im.get_array().shape == big[::step, ::step].shape
    assert np.array_equal(np.asarray(im.get_array()), big[::step, ::step])
    assert tuple(im.get_extent()) == F.extent(g)
    small = np.ones((40, 50))
    F.show_map(ax[1], small, GridSpec((40, 50), 0.1, (0.0, 4.0)), "small")
    assert ax[1].get_images()[0].get_array().shape == (40, 50)
