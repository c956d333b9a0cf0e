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


def mission_metrics(inputs, outputs, scored, records, seconds: float, title: str, truth_note: str) -> dict:
    """``metrics.json``: timings, every planner, the chosen path, detections, terrain, drive, landing.

    The truth fields (``valid``, ``hazard_cells_crossed``, ``min_clearance_m``, the detection and
    terrain errors, the drive against the true track) are present only when ``scored`` is.
    """
    out = outputs
    m: dict = {"mission": title, "survey": str(inputs.survey.root), "survey_kind": inputs.survey.kind,
               "planner": inputs.config.planning.planner, "total_s": round(seconds, 3),
               "stages": {r.name: round(r.seconds, 4) for r in records},
               "stage_status": [r.to_dict() for r in records],
               "scored": scored is not None, "not_scored": None if scored is not None else truth_note}
    paths = scored.paths if scored is not None else {}
    m["planners"] = [{**r.to_dict(), **paths.get(r.planner, {})} for r in out.plans]
    c = out.chosen
    if c is None:
        m["path"] = None
    else:
        m["path"] = {"planner": c.planner, "length_m": c.length_m, "map": out.terrain_source, **paths.get(c.planner, {})}
    d = out.detections
    if d is not None:
        m["detection"] = {"start_xy_m": [float(v) for v in d.start_xy_m], "start_source": d.start_source,
                          "start_frame": d.start_frame, "goal_xy_m": [float(v) for v in d.goal_xy_m],
                          "goal_radius_m": d.goal_radius_m, "goal_source": d.goal_source, "notes": list(d.notes),
                          **(scored.detection if scored is not None and scored.detection else {})}
    if out.mosaic is not None:
        m["stitch"] = {"method": inputs.config.stitch.method, **out.mosaic.counts(),
                       "summary": out.mosaic.summary_line(), "telemetry_flags": out.mosaic.telemetry_flags}
    m["terrain"] = {"source": out.terrain_source, **(scored.terrain or {})} if scored is not None else \
        ({"source": out.terrain_source} if out.terrain is not None else None)
    if getattr(out, "dynamic", None) is not None:
        m["dynamic"] = out.dynamic[0].summary()
    if out.drive is not None:
        est = out.drive_metrics
        m["ugv"] = scored.ugv if scored is not None and scored.ugv else {
            "estimated": None if est is None else {**est.as_dict(), "reached_goal": out.reached_goal_estimated}}
        m["ugv"] = {**m["ugv"], "speed_m_s": out.speed_m_s, "marker_fixes_accepted": out.drive.fixes_accepted,
                    "marker_fixes_refused": out.drive.fixes_refused}
    else:
        m["ugv"] = None
    land = out.landing
    m["landing"] = None if land is None else {"success": bool(land.success), "error_m": float(land.error_m),
                                              "time_s": float(land.time_s), "status": str(land.status.value),
                                              "reason": land.reason, "ugv_speed_m_s": float(land.ugv_speed_m_s)}
    return m


def write_outputs(out: Path, inputs, outputs, metrics: dict, truth=None, true_track=None) -> None:
    """Write every output of a mission into ``out`` (a staging folder)."""
    st = outputs
    if st.mosaic is not None:
        write_image(out / "mosaic.png", st.mosaic.image)
    if st.terrain is not None:
        st.terrain.save_npz(out / "terrain.npz")
        write_image(out / "hazard.png", (st.terrain.hazard * 255).astype(np.uint8))
    for name, content in st.exports.items():
        (write_json if isinstance(content, dict) else write_text)(out / name, content)
    metrics["exports"] = {"geotiff": _geotiffs(st, out)}
    write_json(out / "metrics.json", metrics)
    write_text(out / "report.html", render_html(inputs, outputs, metrics, truth, true_track))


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


def render_html(inputs, outputs, metrics: dict, truth=None, true_track=None) -> str:
    """The report page as one HTML string with embedded PNG figures; ``truth`` (a
    :class:`~heteronav.mission.scoring.MissionTruth`) adds the true UGV, goal and hazards."""
    from heteronav.mission import figures as F

    st, cfg = outputs, inputs.config
    parts = [f"<h1>heteronav mission: {html.escape(metrics['mission'])}</h1>"]
    ok = sum(r["status"] == "ok" for r in metrics["stage_status"])
    parts.append(f"<p>{ok} of {len(metrics['stage_status'])} stages succeeded in {metrics['total_s']:.1f} s. "
                 f"Chosen planner: <b>{html.escape(cfg.planning.planner)}</b>. Survey: "
                 f"<code>{html.escape(metrics['survey'])}</code> ({html.escape(metrics['survey_kind'])}, "
                 f"{len(inputs.survey)} shots, {len(inputs.survey.pairs)} stereo pairs).</p>")
    if metrics.get("not_scored"):
        parts.append(f"<p class='note'>Not scored: {html.escape(metrics['not_scored'])}</p>")
    parts.append("<h2>Stages</h2>" + _table(["stage", "status", "seconds", "message"], [
        [html.escape(r["name"]), f"<span class='{r['status']}'>{r['status']}</span>", f"{r['seconds']:.2f}",
         html.escape(r["message"])] for r in metrics["stage_status"]]))
    recs = metrics["stage_status"]
    fig, (ax,) = F.figure(1, 7, 0.45 * len(recs) + 1)
    F.timings(ax, [r["name"] for r in recs], [r["seconds"] for r in recs], [r["status"] for r in recs])
    parts.append(_figure(F.png(fig), "Time per stage.", "stage timings"))

    parts.append("<h2>Mosaic, start and goal</h2>")
    d = st.detections
    if st.mosaic is not None:
        fig, axes = F.figure(1, 8, 7)
        F.show_map(axes[0], st.mosaic.image, st.mosaic.grid, f"{cfg.stitch.method} mosaic")
        if d is not None:
            F.draw_start_goal(axes[0], d.start_footprint_xy_m, d.start_xy_m, d.start_yaw_rad if d.start_yaw_known
                              else None, d.goal_xy_m, d.goal_radius_m, colour="yellow", label_prefix="detected ")
        if truth is not None:
            from heteronav.perception.markers import ugv_footprint

            fp = ugv_footprint(truth.ugv_xy_m, truth.ugv_yaw_rad, cfg.ugv.length_m, cfg.ugv.width_m)
            F.draw_start_goal(axes[0], fp, None, None, truth.goal_xy_m, truth.goal_radius_m, colour="cyan",
                              label_prefix="true ")
        axes[0].legend(loc="upper right", fontsize=7)
        parts.append(_figure(F.png(fig), "The stitched mosaic with the detected UGV and goal (yellow) and, where the "
                             "truth exists, the true ones (cyan).", "mosaic"))
        parts.append(f"<p>Stitching: {html.escape(st.mosaic.summary_line())}.</p>")
        flags = st.mosaic.telemetry_flags
        if flags:
            parts.append("<p class='note'>Telemetry that contradicts the images:</p>" + _table(
                ["frame", "flags"], [[html.escape(k), html.escape("; ".join(v))] for k, v in flags.items()]))
        if d is not None:
            md = metrics.get("detection", {})
            parts.append(f"<p>Start from the {html.escape(d.start_source)}, goal from the {html.escape(d.goal_source)}."
                         + (f" Start error {_fmt(md.get('start_error_m'))} m, heading error "
                            f"{_fmt(md.get('start_heading_error_deg'), '.1f')}°, goal error "
                            f"{_fmt(md.get('goal_error_m'))} m." if "start_error_m" in md else "") + "</p>")
            for n in d.notes:
                parts.append(f"<p class='note'>{html.escape(n)}</p>")
    else:
        parts.append(_missing("mosaic", outputs.records, "stitch"))

    parts.append("<h2>Disparity and elevation</h2>")
    if st.terrain is not None and st.terrain_source in ("rig stereo", "motion stereo"):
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

            _, true_hz = truth_on_grid(st.terrain.grid, truth.grid, truth.surface, truth.hazard)
            fig, axes = F.figure(3, 5, 4.5)
            # thinned before the pictures are made (a field-size map's int and RGB copies: hundreds of MB)
            F.show_map(axes[0], np.where(F.thinned(st.terrain.hazard), 0, 1), st.terrain.grid, "estimated hazards",
                       cmap="gray")
            F.show_map(axes[1], np.where(F.thinned(truth.hazard), 0, 1), truth.grid, "true hazards", cmap="gray")
            F.show_map(axes[2], F.hazard_comparison_rgb(F.thinned(st.terrain.hazard), F.thinned(true_hz),
                                                        F.thinned(st.terrain.unknown)), st.terrain.grid, "agreement")
            parts.append(_figure(F.png(fig), "Hazards: estimated, true, and their agreement (dark red = both, "
                                 "orange = false alarm, magenta = missed, grey = unknown).", "hazards"))
        te = metrics.get("terrain") or {}
        if len(te) > 1:
            parts.append("<p>Terrain map against the truth:</p>" + _table(
                ["measure", "value"], [[html.escape(k), _fmt(v, ".4f") if not isinstance(v, str) else html.escape(v)]
                                       for k, v in te.items()]))
    else:
        parts.append(_missing("terrain map", outputs.records, "terrain"))

    parts.append("<h2>Planners</h2>")
    if st.plans:
        by = {p["planner"]: p for p in metrics["planners"]}
        rows = [[html.escape(r.planner) + (" (driven)" if r.planner == cfg.planning.planner else ""), _fmt(r.found),
                 _fmt(r.time_s, ".4f"), _fmt(r.length_m), _fmt(by[r.planner].get("valid")) if r.found else "-",
                 _fmt(by[r.planner].get("hazard_cells_crossed")), _fmt(by[r.planner].get("min_clearance_m")),
                 html.escape(r.input), html.escape(r.reason)] for r in st.plans]
        parts.append(f"<p>Planning map: {html.escape(st.terrain_source)}.</p>")
        parts.append(_table(["planner", "found", "time (s)", "length (m)", "valid (truth)", "hazard cells crossed",
                             "min clearance (m)", "input", "reason"], rows))
        if st.mosaic is not None:
            fig, axes = F.figure(1, 8, 7)
            F.show_map(axes[0], st.mosaic.image, st.mosaic.grid, "paths on the mosaic")
            if truth is not None:
                t_hz = F.thinned(truth.hazard)
                hz = np.ma.masked_where(~t_hz, t_hz)
                axes[0].imshow(hz, extent=F.extent(truth.grid), cmap="autumn", alpha=0.35)
            F.draw_paths(axes[0], [(r.planner, r.xy_m, by[r.planner].get("valid", True)) for r in st.plans if r.found])
            parts.append(_figure(F.png(fig), "Every planner's path over the mosaic, true hazards tinted where the truth "
                                 "exists; dashed = crosses a true hazard at the UGV's radius.", "paths"))
    else:
        parts.append(_missing("plans", outputs.records, "plan"))

    parts.append("<h2>UGV drive</h2>")
    if st.drive is not None:
        um = metrics["ugv"] or {}
        est = um.get("estimated") or {}
        if "rms_cross_track_m" in um:
            parts.append(f"<p>Against the truth: RMS cross-track error {_fmt(um['rms_cross_track_m'], '.4f')} m, max "
                         f"{_fmt(um['max_cross_track_m'], '.4f')} m; final error {_fmt(um['final_error_m'], '.3f')} m; "
                         f"reached the goal: {_fmt(um['reached_goal'])}. Pose estimate error RMS "
                         f"{_fmt(um['pose_estimate_error_rms_m'], '.4f')} m.</p>")
        parts.append(f"<p>As estimated (marker fixes and wheel odometry): RMS cross-track error "
                     f"{_fmt(est.get('rms_cross_track_m'), '.4f')} m; reached the goal: "
                     f"{_fmt(est.get('reached_goal'))}.</p>")
        fig, axes = F.figure(1, 7, 6)
        ax = axes[0]
        traj = st.drive.trajectory
        ax.plot(traj.xy_m[:, 0], traj.xy_m[:, 1], "k--", lw=1, label="plan")
        ax.plot(st.drive.estimated_pose[:, 0], st.drive.estimated_pose[:, 1], "-", color="#377eb8", lw=1.2,
                label="estimated")
        if true_track is not None:
            tt = true_track
            ax.plot(tt[:, 0], tt[:, 1], "-", color="#e41a1c", lw=1.2, label="true")
        import matplotlib.pyplot as plt

        ax.add_patch(plt.Circle(d.goal_xy_m, d.goal_radius_m, fill=False, color="g", label="goal (detected)"))
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=8)
        parts.append(_figure(F.png(fig), "The UGV's track against the plan: as estimated and, where the truth exists, "
                             "as driven.", "ugv track"))
    else:
        parts.append(_missing("drive", outputs.records, "drive"))

    if getattr(st, "dynamic", None) is not None:
        from heteronav.mission.dynamic_report import dynamic_section

        parts.append(dynamic_section(*st.dynamic))

    parts.append("<h2>Landing</h2>")
    if st.landing is not None:
        import cv2

        from heteronav.mission.landing.plot import plot_landing

        lm = metrics["landing"]
        parts.append(f"<p>Landed: {_fmt(lm['success'])} ({html.escape(st.landing.reason)}), error "
                     f"{_fmt(lm['error_m'], '.3f')} m after {_fmt(lm['time_s'], '.1f')} s, UGV speed at contact "
                     f"{_fmt(st.landing.ugv_speed_m_s, '.2f')} m/s.</p>")
        ok, buf = cv2.imencode(".png", cv2.cvtColor(plot_landing(st.landing), cv2.COLOR_RGB2BGR))
        parts.append(_figure(buf.tobytes(), "The UAV's landing on the UGV: tracks and altitude over time.", "landing"))
    else:
        parts.append(_missing("landing", outputs.records, "land"))
    body = "\n".join(parts)
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>heteronav mission report</title>"
            f"<style>{CSS}</style></head><body>{body}<script>{COUNT_FIGURES_JS}</script></body></html>\n")


__all__ = ["mission_metrics", "render_html", "write_outputs"]
