"""Figures of the mission report. Each helper draws on a matplotlib ``ax`` and returns it.

Only this module and :mod:`heteronav.mission.report` import matplotlib (with the Agg backend).
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from heteronav.geometry.grid import GridSpec  # noqa: E402

PLANNER_COLOURS = ("#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#a65628", "#f781bf", "#17becf",
                   "#bcbd22", "#7f7f7f")


def extent(grid: GridSpec) -> tuple[float, float, float, float]:
    """``imshow`` extent (left, right, bottom, top) in world metres for a north-up raster."""
    x0, x1, y0, y1 = grid.extent_xy
    return (x0, x1, y0, y1)


#: Rasters are drawn at most this many pixels along a side (every k-th cell: a figure is a few hundred
#: pixels wide, and matplotlib's resampling of a field mosaic at full size took about a gigabyte).
MAX_FIGURE_RASTER_PX = 2000


def thinned(image) -> np.ndarray:
    """``image`` with one cell in ``k`` kept along each axis, ``k`` the smallest that brings its
    larger side to :data:`MAX_FIGURE_RASTER_PX` or less (a view; the figure's raster). Thinning the
    inputs of an elementwise picture first gives the picture's thinned cells, without its
    full-size temporaries."""
    step = int(np.ceil(max(np.shape(image)[:2]) / MAX_FIGURE_RASTER_PX))
    return np.asarray(image)[::step, ::step] if step > 1 else np.asarray(image)


def show_map(ax, image, grid: GridSpec, title: str = "", cmap=None, vmin=None, vmax=None, colorbar_label=None):
    """Draw a raster in world metres (x east, y north); one cell in ``k`` along each axis when it is
    larger than :data:`MAX_FIGURE_RASTER_PX` (same extent)."""
    image = thinned(image)
    im = ax.imshow(image, extent=extent(grid), cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    if title:
        ax.set_title(title)
    if colorbar_label:
        plt.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=colorbar_label)
    return ax


def draw_start_goal(ax, footprint_xy=None, start_xy=None, yaw_rad=None, goal_xy=None, goal_radius_m=None,
                    colour="yellow", label_prefix=""):
    """Outline the UGV footprint with a heading arrow, and the goal circle."""
    if footprint_xy is not None:
        fp = np.vstack([footprint_xy, footprint_xy[:1]])
        ax.plot(fp[:, 0], fp[:, 1], "-", color=colour, lw=1.5, label=f"{label_prefix}UGV")
    if start_xy is not None and yaw_rad is not None:
        L = 0.05 * (ax.get_xlim()[1] - ax.get_xlim()[0])
        ax.arrow(start_xy[0], start_xy[1], L * np.cos(yaw_rad), L * np.sin(yaw_rad), color=colour,
                 width=L * 0.08, length_includes_head=True)
    if goal_xy is not None:
        r = goal_radius_m or 0.02 * (ax.get_xlim()[1] - ax.get_xlim()[0])
        ax.add_patch(plt.Circle(goal_xy, r * 1.4, fill=False, color=colour, lw=1.5, label=f"{label_prefix}goal"))
    return ax


def draw_paths(ax, paths: list[tuple[str, np.ndarray, bool]], lw: float = 1.6):
    """Draw (name, (N, 2) xy, valid) polylines; invalid ones dashed."""
    for k, (name, xy, valid) in enumerate(paths):
        ax.plot(xy[:, 0], xy[:, 1], "-" if valid else "--", color=PLANNER_COLOURS[k % len(PLANNER_COLOURS)],
                lw=lw, label=name + ("" if valid else " (invalid)"))
    if paths:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    return ax


def hazard_comparison_rgb(estimated: np.ndarray, truth: np.ndarray, unknown: np.ndarray | None = None) -> np.ndarray:
    """RGB image: true positives dark red, false positives orange, misses magenta, unknown grey."""
    out = np.full(estimated.shape + (3,), 235, np.uint8)
    out[estimated & truth] = (150, 20, 20)
    out[estimated & ~truth] = (255, 160, 40)
    out[~estimated & truth] = (220, 40, 220)
    if unknown is not None:
        out[unknown] = (150, 150, 150)
    return out


def timings(ax, names: list[str], seconds: list[float], statuses: list[str]):
    """Horizontal bar chart of stage times."""
    colours = {"ok": "#4daf4a", "failed": "#e41a1c", "skipped": "#bbbbbb"}
    y = np.arange(len(names))[::-1]
    ax.barh(y, seconds, color=[colours.get(s, "#999999") for s in statuses])
    ax.set_yticks(y, names)
    ax.set_xlabel("seconds")
    for yi, s, st in zip(y, seconds, statuses):
        ax.text(s, yi, f" {s:.2f} s" + ("" if st == "ok" else f" ({st})"), va="center", fontsize=8)
    return ax


def png(fig) -> bytes:
    """Render a figure to PNG bytes and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def figure(ncols: int = 1, width_in: float = 6.0, height_in: float = 5.0):
    """A new figure with ``ncols`` axes side by side."""
    fig, axes = plt.subplots(1, ncols, figsize=(width_in * ncols, height_in), squeeze=False)
    return fig, list(axes[0])
