"""The mission report: ``report.html`` (one self-contained page), ``metrics.json`` and the exports.

Every figure is drawn only from what the stages produced; a stage that failed or was skipped is
shown as such, with its message, and the rest of the page still renders.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from heteronav.io.atomic import write_image, write_json, write_text


def _b64(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _metrics(mission, records, seconds: float) -> dict:
    st, cfg = mission.state, mission.config
    m: dict = {
        "scene": cfg.scene, "seed": None if st.scene is None else st.scene.config.seed,
        "planner": cfg.planner, "total_s": round(seconds, 3),
        "stages": {r.name: round(r.seconds, 4) for r in records},
        "stage_status": [r.to_dict() for r in records],
    }
    m["planners"] = [r.to_dict() for r in st.plans]
    chosen = st.chosen
    m["path"] = None if chosen is None else {"planner": chosen.planner, "valid": chosen.valid,
                                             "hazard_cells_crossed": chosen.hazard_cells_crossed,
                                             "length_m": chosen.length_m, "min_clearance_m": chosen.min_clearance_m}
    if st.start is not None and st.scene is not None:
        t = st.scene.truth
        m["detection"] = {"start_error_m": float(np.hypot(*(st.start.xy_m - t.ugv.xy))),
                          "start_heading_error_deg": float(np.rad2deg(abs(np.angle(np.exp(1j * (st.start.yaw_rad - t.ugv.yaw_rad)))))),
                          "goal_error_m": None if st.goal_xy is None else float(np.hypot(*(st.goal_xy - t.goal.xy)))}
    if st.mosaic is not None:
        m["stitch"] = {"method": cfg.stitch_method, "frames": len(st.frames),
                       "placed": int(sum(1 for p in st.mosaic.frames if getattr(p, "placed", True)))}
    if st.terrain_eval:
        m["terrain"] = st.terrain_eval
    m["ugv"] = None if st.ugv_metrics is None else {**st.ugv_metrics.as_dict(), "reached_goal": st.reached_goal,
                                                    "duration_s": float(st.ugv_run.t_s[-1])}
    land = st.landing
    m["landing"] = None if land is None else {"success": bool(land.success), "error_m": float(land.error_m),
                                              "time_s": float(land.time_s), "status": str(land.status.value),
                                              "reason": land.reason, "ugv_speed_m_s": float(land.ugv_speed_m_s)}
    return m


def write_outputs(mission, records, out: Path, seconds: float) -> dict:
    """Write every output into ``out`` (a staging folder); return the metrics."""
    from heteronav.io.exchange import path_csv, path_geojson, qgc_plan

    st = mission.state
    metrics = _metrics(mission, records, seconds)
    if st.frames:
        for fr in st.frames:
            write_image(out / "survey" / "images" / fr.shot.name, fr.view.image)
        from heteronav.io.telemetry import telemetry_csv

        write_text(out / "survey" / "telemetry.csv", telemetry_csv(st.telemetry))
    if st.mosaic is not None:
        write_image(out / "mosaic.png", st.mosaic.image)
    if st.terrain is not None:
        st.terrain.save_npz(out / "terrain.npz")
        write_image(out / "hazard.png", (st.terrain.hazard * 255).astype(np.uint8))
    if st.chosen is not None:
        home = mission.config.home
        props = {"planner": st.chosen.planner, "length_m": st.chosen.length_m, "valid": st.chosen.valid}
        write_json(out / "path.geojson", path_geojson(st.chosen.xy_m, home, props))
        write_text(out / "path.csv", path_csv(st.chosen.xy_m, home))
        write_json(out / "path.plan", qgc_plan(st.chosen.xy_m, home, speed_m_s=mission._ugv_speed()))
    metrics["exports"] = {"geotiff": _geotiffs(st, out)}
    write_json(out / "metrics.json", metrics)
    write_text(out / "report.html", render_html(mission, records, metrics))
    return metrics


def _geotiffs(st, out: Path) -> str:
    """Write ``terrain.tif`` and ``mosaic.tif`` when the ``geo`` extra is installed; say what happened."""
    from heteronav.errors import MissingExtraError
    from heteronav.io.geotiff import write_rgb_geotiff
    from heteronav.mapping.terrain_stage import write_geotiff

    written = []
    try:
        if st.terrain is not None:
            write_geotiff(st.terrain, out / "terrain.tif")
            written.append("terrain.tif")
        if st.mosaic is not None:
            write_rgb_geotiff(st.mosaic.image, st.mosaic.grid, out / "mosaic.tif")
            written.append("mosaic.tif")
    except MissingExtraError as exc:
        return f"skipped: {exc}"
    return ", ".join(written) if written else "nothing to write"


# --- the page -----------------------------------------------------------------------------------

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1200px;color:#222}
h1{font-size:1.6em} h2{font-size:1.25em;border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.9em;margin:.6em 0} td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3} td:first-child,th:first-child{text-align:left}
.ok{color:#1a7f37;font-weight:600}.failed{color:#c62828;font-weight:600}.skipped{color:#888}
figure{margin:.8em 0} figure img{max-width:100%;border:1px solid #ddd} figcaption{font-size:.85em;color:#555}
.note{background:#fff8e1;border-left:4px solid #f9a825;padding:.4em .8em}
"""


#: Marks the body with how many figures decoded, for a browser test (the page works without it).
COUNT_FIGURES_JS = """
const imgs = Array.from(document.images);
document.body.dataset.figuresTotal = imgs.length;
document.body.dataset.figuresLoaded = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
"""


def _table(headers: list[str], rows: list[list]) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def _fmt(v, spec=".3f"):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "<span class='failed'>no</span>"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return format(float(v), spec)


def _figure(png: bytes, caption: str, alt: str) -> str:
    return f"<figure><img alt='{html.escape(alt)}' src='{_b64(png)}'><figcaption>{html.escape(caption)}</figcaption></figure>"


def _missing(what: str, records, needed: str) -> str:
    rec = next((r for r in records if r.name == needed), None)
    why = "not run" if rec is None else f"stage '{needed}' {rec.status}: {rec.message}"
    return f"<p class='note'>No {html.escape(what)}: {html.escape(why)}</p>"


def render_html(mission, records, metrics: dict) -> str:
    """The report page as one HTML string with embedded PNG figures."""
    from heteronav.mission import figures as F

    st, cfg = mission.state, mission.config
    parts = [f"<h1>heteronav mission: scene <code>{html.escape(cfg.scene)}</code></h1>"]
    ok = sum(r.status == "ok" for r in records)
    parts.append(f"<p>{ok} of {len(records)} stages succeeded in {metrics['total_s']:.1f} s. "
                 f"Chosen planner: <b>{html.escape(cfg.planner)}</b>.</p>")
    parts.append("<h2>Stages</h2>" + _table(["stage", "status", "seconds", "message"], [
        [r.name, f"<span class='{r.status}'>{r.status}</span>", f"{r.seconds:.2f}", html.escape(r.message)]
        for r in records]))
    fig, (ax,) = F.figure(1, 7, 0.45 * len(records) + 1)
    F.timings(ax, [r.name for r in records], [r.seconds for r in records], [r.status for r in records])
    parts.append(_figure(F.png(fig), "Time per stage.", "stage timings"))

    truth = st.scene.truth if st.scene is not None else None
    parts.append("<h2>Mosaic, start and goal</h2>")
    if st.mosaic is not None:
        fig, axes = F.figure(1, 8, 7)
        F.show_map(axes[0], st.mosaic.image, st.mosaic.grid, f"{cfg.stitch_method} mosaic")
        if st.start is not None:
            F.draw_start_goal(axes[0], st.start.footprint_xy, st.start.xy_m, st.start.yaw_rad, st.goal_xy,
                              st.goal_radius_m, colour="yellow", label_prefix="detected ")
        if truth is not None:
            F.draw_start_goal(axes[0], truth.ugv.footprint(), None, None, truth.goal.xy, truth.goal.radius_m,
                              colour="cyan", label_prefix="true ")
        axes[0].legend(loc="upper right", fontsize=7)
        parts.append(_figure(F.png(fig), "The stitched mosaic with the detected UGV and goal (yellow) and the true "
                             "ones (cyan).", "mosaic"))
        if "detection" in metrics:
            d = metrics["detection"]
            parts.append(f"<p>Start error {_fmt(d['start_error_m'])} m, heading error "
                         f"{_fmt(d['start_heading_error_deg'], '.1f')}°, goal error {_fmt(d['goal_error_m'])} m.</p>")
    else:
        parts.append(_missing("mosaic", records, "stitch"))

    parts.append("<h2>Disparity and elevation</h2>")
    if st.terrain is not None:
        fig, axes = F.figure(2, 6, 5)
        if st.disparity_preview is not None:
            axes[0].imshow(st.disparity_preview, cmap="viridis")
            axes[0].set_title("disparity of one stereo pair [px]")
            axes[0].axis("off")
        z = st.terrain.elevation
        lim = np.nanpercentile(z, [1, 99]) if np.isfinite(z).any() else (0, 1)
        F.show_map(axes[1], z, st.terrain.grid, "estimated elevation [m]", cmap="terrain", vmin=lim[0], vmax=lim[1],
                   colorbar_label="m")
        parts.append(_figure(F.png(fig), "Left: disparity of one pair. Right: the fused elevation map.", "elevation"))
        if truth is not None:
            from heteronav.mapping.terrain_stage import truth_on_grid

            _, true_hz = truth_on_grid(st.terrain.grid, truth.terrain.grid, st.scene.surface_m, truth.terrain.blocked)
            fig, axes = F.figure(3, 5, 4.5)
            F.show_map(axes[0], np.where(st.terrain.hazard, 0, 1), st.terrain.grid, "estimated hazards", cmap="gray")
            F.show_map(axes[1], np.where(truth.terrain.blocked, 0, 1), truth.terrain.grid, "true hazards", cmap="gray")
            F.show_map(axes[2], F.hazard_comparison_rgb(st.terrain.hazard, true_hz, st.terrain.unknown),
                       st.terrain.grid, "agreement")
            parts.append(_figure(F.png(fig), "Hazards: estimated, true, and their agreement (dark red = both, "
                                 "orange = false alarm, magenta = missed, grey = unknown).", "hazards"))
        if st.terrain_eval:
            parts.append("<p>Terrain map against the truth:</p>" + _table(
                ["measure", "value"], [[html.escape(k), _fmt(v, ".4f")] for k, v in st.terrain_eval.items()]))
    else:
        parts.append(_missing("terrain map", records, "terrain"))

    parts.append("<h2>Planners</h2>")
    if st.plans:
        rows = [[html.escape(r.planner) + (" (driven)" if r.planner == cfg.planner else ""), _fmt(r.found),
                 _fmt(r.time_s, ".4f"), _fmt(r.length_m), _fmt(r.valid) if r.found else "-",
                 _fmt(r.hazard_cells_crossed), _fmt(r.min_clearance_m), html.escape(r.reason)] for r in st.plans]
        parts.append(_table(["planner", "found", "time (s)", "length (m)", "valid (truth)", "hazard cells crossed",
                             "min clearance (m)", "reason"], rows))
        if st.mosaic is not None:
            fig, axes = F.figure(1, 8, 7)
            F.show_map(axes[0], st.mosaic.image, st.mosaic.grid, "paths on the mosaic")
            if truth is not None:
                hz = np.ma.masked_where(~truth.terrain.blocked, truth.terrain.blocked)
                axes[0].imshow(hz, extent=F.extent(truth.terrain.grid), cmap="autumn", alpha=0.35)
            F.draw_paths(axes[0], [(r.planner, r.xy_m, r.valid) for r in st.plans if r.found])
            parts.append(_figure(F.png(fig), "Every planner's path over the mosaic, true hazards tinted; dashed = "
                                 "crosses a true hazard at the UGV's radius.", "paths"))
    else:
        parts.append(_missing("plans", records, "plan"))

    parts.append("<h2>UGV drive</h2>")
    if st.ugv_run is not None:
        um = metrics["ugv"]
        parts.append(f"<p>RMS cross-track error {_fmt(um['rms_cross_track_m'], '.4f')} m, max "
                     f"{_fmt(um['max_cross_track_m'], '.4f')} m; final error {_fmt(um['final_error_m'], '.3f')} m; "
                     f"reached the goal: {_fmt(um['reached_goal'])}.</p>")
        fig, axes = F.figure(1, 7, 6)
        ax = axes[0]
        ax.plot(st.ugv_trajectory.xy_m[:, 0], st.ugv_trajectory.xy_m[:, 1], "k--", lw=1, label="plan")
        ax.plot(st.ugv_run.pose[:, 0], st.ugv_run.pose[:, 1], "-", color="#e41a1c", lw=1.5, label="driven")
        if truth is not None:
            import matplotlib.pyplot as plt

            ax.add_patch(plt.Circle(truth.goal.xy, truth.goal.radius_m, fill=False, color="g", label="goal"))
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=8)
        parts.append(_figure(F.png(fig), "The UGV's driven track against the plan.", "ugv track"))
    else:
        parts.append(_missing("drive", records, "drive"))

    parts.append("<h2>Landing</h2>")
    if st.landing is not None:
        import cv2

        from heteronav.mission.landing_plot import plot_landing

        lm = metrics["landing"]
        parts.append(f"<p>Landed: {_fmt(lm['success'])} ({html.escape(st.landing.reason)}), error "
                     f"{_fmt(lm['error_m'], '.3f')} m after {_fmt(lm['time_s'], '.1f')} s, UGV speed at contact "
                     f"{_fmt(st.landing.ugv_speed_m_s, '.2f')} m/s.</p>")
        ok, buf = cv2.imencode(".png", cv2.cvtColor(plot_landing(st.landing), cv2.COLOR_RGB2BGR))
        parts.append(_figure(buf.tobytes(), "The UAV's landing on the UGV: tracks and altitude over time.", "landing"))
    else:
        parts.append(_missing("landing", records, "land"))
    body = "\n".join(parts)
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>heteronav mission report</title>"
            f"<style>{CSS}</style></head><body>{body}<script>{COUNT_FIGURES_JS}</script></body></html>\n")


__all__ = ["render_html", "write_outputs"]
