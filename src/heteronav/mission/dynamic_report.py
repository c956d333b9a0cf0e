"""The report's section on the drive among movers (issue 14): replans, the local costmap, tracks."""

from __future__ import annotations

import html

import numpy as np


def dynamic_figure(result, world):
    """Figure: true obstacles (grey), the UAV map's (light), the sensed obstacle cells of the last
    costmap snapshot (red), the movers' true tracks, every replanned path and the UGV's track."""
    import matplotlib.pyplot as plt

    from heteronav.mission import figures as F

    fig, axes = F.figure(1, 7, 6)
    ax = axes[0]
    g = world.grid
    img = np.ones((*g.shape, 3))
    img[world.map_blocked] = (0.75, 0.75, 0.75)
    img[world.true_blocked & ~world.map_blocked] = (0.35, 0.35, 0.35)
    for snap in result.costmaps[-1:]:
        rr, cc = np.nonzero(snap["occupied"])
        rr, cc = rr + snap["r0"], cc + snap["c0"]
        ok = (rr >= 0) & (rr < g.rows) & (cc >= 0) & (cc < g.cols)
        img[rr[ok], cc[ok]] = (0.9, 0.1, 0.1)
    ax.imshow(img, extent=F.extent(g), origin="upper")
    for k, p in enumerate(result.paths):
        ax.plot(p[:, 0], p[:, 1], "--", color="#4daf4a", lw=0.8, alpha=0.4 + 0.6 * (k == 0),
                label="global path (first, then replans)" if k == 0 else None)
    m = result.movers_xy
    for j in range(m.shape[1]):
        ax.plot(m[:, j, 0], m[:, j, 1], "-", color="#ff7f00", lw=1.0, label="movers (true)" if j == 0 else None)
        ax.add_patch(plt.Circle(m[-1, j], world.movers[j].radius_m, color="#ff7f00", alpha=0.5))
    ax.plot(result.pose[:, 0], result.pose[:, 1], "-", color="#377eb8", lw=1.5, label="UGV (true)")
    ax.add_patch(plt.Circle(world.goal_xy, world.goal_radius_m, fill=False, color="g"))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best")
    return F.png(fig)


def dynamic_section(result, world) -> str:
    """HTML: status and reason, replans, modes, and :func:`dynamic_figure`."""
    import base64

    s = result.summary()
    modes = {k: int(np.sum(result.mode == k)) for k in ("track", "dwa", "turn", "back", "stop")}
    rp = result.replans
    med = f"{1e3 * float(np.median([r.dstar_s for r in rp])):.2f} ms" if rp else "-"
    png = base64.b64encode(dynamic_figure(result, world)).decode("ascii")
    return (f"<h2>UGV drive among movers</h2><p>{len(world.movers)} movers, {len(world.unseen_boxes)} boxes the survey "
            f"missed. Status: <b>{html.escape(s['status'])}</b> ({html.escape(s['reason'])}) after "
            f"{s['time_s']:.1f} s; {len(rp)} D* Lite repairs (median {med}); control cycles: "
            f"{modes['track']} eq. 2.14 tracker, {modes['dwa']} DWA, {modes['turn']} turning, {modes['back']} backing off, {modes['stop']} stopped; "
            f"closest approach to a mover {s['min_mover_gap_m']:.3f} m.</p>"
            f"<figure><img alt='dynamic drive' src='data:image/png;base64,{png}'><figcaption>True obstacles (dark: "
            "missed by the survey), the UAV map's (light), the depth sensor's occupied cells at the last replan "
            "(red), the movers' tracks and the UGV's; dashed: the global path and its replans.</figcaption></figure>")
