"""Terrain maps at the thesis's outdoor scale: a crop of the field scene, rig and single camera (issue 12).

The whole field mission takes tens of minutes; this flies a **crop** of the field
(``survey field --area 45,75,35,65``: 30 m x 30 m across the UGV-goal line, with a hill, two pits,
a box and two walls in it; the field's telemetry: GNSS 0.5 m, altitude 0.2 m, attitude 0.5 deg) and
maps it with the terrain stage, side by side with the tie it replaced:

- rig (the field's 0.5 m rig at 10 m), the same disparities (SGBM, the survey preset) fused with
  ``no tie``; ``heights, lab priors`` (the mission's tie before: 2 cm / 0.2 deg priors whatever the
  telemetry; no hole filling); ``heights only, stated priors, holes filled`` (the terrain stage's
  tie before, without the left shots' block adjustment, with the sampling holes filled);
  ``heights + horizontal`` (the tie now, :func:`heteronav.mapping.terrain_build.tie_config`, the
  stage's and the mission's); and ``true poses`` for reference;
- single camera (``--stereo none``: the Tello-like camera, motion stereo, its own tie), at the
  field's forward overlap 0.6 and at 0.75.

Each map is also planned on as the mission plans (the UGV's circumscribed radius + 3 cells of
margin, the visibility planner, unknown cells blocked) between four pairs of free points across
the crop, and each path is checked against the **true** hazards at the UGV's radius
(:class:`heteronav.planning.Validator`, as ``mission/scoring.py`` does).

Then (``--no-mission`` skips it) the mission itself on a second crop, around the UGV
(``--area 20,50,64,92``, the goal given at (26, 74) so that the straight line crosses a pit):
``run_mission_on_survey`` with the default config, and, as the baseline in the same run, with the
plan step's freeing of the UGV's own blob (``mission.steps.clear_own_body``) switched off.

Writes ``results/mapping_field.json`` and ``.md``. 8 minutes on the shared 2-core machine at load
5-6 (13 at load 10): four surveys rendered, eight maps, two missions; ``--no-single --no-mission``
keeps the rig rows (about half of it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.mapping.terrain_build import TerrainBuildConfig, tie_config  # noqa: E402
from heteronav.mapping.terrain_stage import evaluate_terrain, run_terrain  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.stage import survey_overrides, write_survey  # noqa: E402

AREA = (45.0, 75.0, 35.0, 65.0)
#: The mission's crop: around the UGV (36.1, 82.6); the goal given, 0.8 m from a pit's centre on the way.
MISSION_AREA = (20.0, 50.0, 64.0, 92.0)
MISSION_GOAL = (26.0, 74.0)
#: Forward overlap of the second single-camera survey: at the field's 0.6 consecutive shots are
#: 0.57 flying heights apart, beyond motion stereo's 0.45 (``MotionStereoConfig``).
SINGLE_OVERLAP = 0.75
#: The mission's planning margin beyond the UGV's radius, in terrain cells (PlanningSettings.margin_cells).
MARGIN_CELLS = 3.0
KEYS = ("rmse_flat_m", "rmse_hazard_m", "hazard_recall", "hazard_recall_blocked", "hazard_precision", "known_share",
        "pits_detected", "pits_missed", "hills_detected", "hills_missed", "missed_pit_depths_m", "missed_hill_heights_m")


def rig_jobs(survey: Path, poses: str):
    """The terrain stage's rig jobs (SGBM, telemetry or true poses) and what the tie needs."""
    from heteronav.io.survey_folder import read_survey_folder
    from heteronav.io.telemetry import read_telemetry_csv
    from heteronav.mapping.terrain_stage import _team_info, _telemetry_sigma

    sf = read_survey_folder(survey, check_overlap=False)
    recs = sf.telemetry if poses == "telemetry" else read_telemetry_csv(survey / "truth" / "poses.csv")
    by = {r.image: r for r in recs}
    cam = sf.cameras[0]
    jobs = []
    for p in sf.pairs:
        t = by[p.left_shot]
        jobs.append({"name": p.name, "focal_px": p.focal_px, "baseline_m": p.baseline_m, "K": cam.K,
                     "pose": t.world_from_camera(), "left": str(p.left_image), "right": str(p.right_image),
                     "max_disp": int(np.ceil(p.focal_px * p.baseline_m / max(t.z_m * 0.5, 1e-6)))})
    info = _team_info(sf)
    return sf, jobs, info, _telemetry_sigma(info)


def endpoints(truth, rng_seed: int = 0):
    """Four start-goal pairs across the crop: free points (2.5 m from any true hazard, 5 m inside the
    crop's edge) nearest each corner."""
    from scipy import ndimage

    g = truth.grid
    clear = ndimage.distance_transform_edt(~truth.hazard) * g.resolution_m
    X, Y = g.xy_mesh()
    x0, x1, y0, y1 = AREA
    inner = (X > x0 + 5) & (X < x1 - 5) & (Y > y0 + 5) & (Y < y1 - 5) & (clear > 2.5)
    corners = {"sw": (x0, y0), "se": (x1, y0), "ne": (x1, y1), "nw": (x0, y1)}
    pts = {}
    for k, (cx, cy) in corners.items():
        d = np.where(inner, np.hypot(X - cx, Y - cy), np.inf)
        r, c = np.unravel_index(np.argmin(d), d.shape)
        pts[k] = (float(X[r, c]), float(Y[r, c]))
    return [("sw", "ne"), ("nw", "se"), ("sw", "se"), ("nw", "ne")], pts


def plan_checks(tm, truth, ugv_radius_m: float) -> list[dict]:
    """Plan on the estimated map as the mission does (the robot's own disc at the start, and the
    goal's, cleared: ``mission.steps.clear_footprint``); check each path against the true hazards."""
    from heteronav.mission.steps import clear_footprint
    from heteronav.planning import GridMap, Validator, WorldXY, plan

    slope = np.zeros(truth.grid.shape)
    v = Validator(np.asarray(truth.hazard, bool), truth.grid.resolution_m, ugv_radius_m, truth.surface, slope)
    routes, pts = endpoints(truth)
    out = []
    for a, b in routes:
        t = clear_footprint(clear_footprint(tm, np.array(pts[a]), ugv_radius_m + 0.05), np.array(pts[b]),
                            ugv_radius_m + 0.05)
        gmap = GridMap.from_terrain(t).inflate(ugv_radius_m + MARGIN_CELLS * tm.grid.resolution_m)
        res = plan(gmap, WorldXY(*pts[a]), WorldXY(*pts[b]), planner="visibility")
        row = {"route": f"{a}-{b}", "start": pts[a], "goal": pts[b], "found": bool(res)}
        if res:
            chk = v.check(truth.grid.world_to_cell(res.xy_m))
            row.update(valid=bool(chk.valid), hazard_cells_crossed=int(chk.hazard_cells_crossed),
                       collisions=int(chk.collisions), min_clearance_m=float(chk.min_clearance_m),
                       length_m=float(res.length_m))
        else:
            row["reason"] = f"{res.reason.value}: {res.detail}"
        out.append(row)
    return out


def error_picture(tm, truth, path: Path) -> None:
    """Elevation error (blue -20 cm .. red +20 cm), false hazards white, missed hazards black."""
    import cv2

    from heteronav.io.atomic import write_image
    from heteronav.mapping.terrain_stage import truth_on_grid

    et, ht = truth_on_grid(tm.grid, truth.grid, truth.surface, truth.hazard)
    err = tm.elevation - et
    e = np.clip((np.nan_to_num(err) + 0.2) / 0.4 * 255, 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(e, cv2.COLORMAP_JET)[..., ::-1].copy()
    img[~np.isfinite(err)] = (90, 90, 90)
    img[tm.hazard & ~ht] = (255, 255, 255)
    img[ht & ~tm.hazard] = (0, 0, 0)
    write_image(path, cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_NEAREST))


def mission_rows(root: Path) -> list[dict]:
    """The mission on the crop around the UGV, with and without freeing the UGV's own blob."""
    from unittest import mock

    import heteronav.mission.steps as steps
    from heteronav.mission.run import run_mission_on_survey

    survey = root / "survey_mission"
    res = write_survey(load_scene("field", **{"survey.area_m": MISSION_AREA}), survey)
    out = []
    for name, patch in (("now (the UGV's blob freed)", None),
                        ("before (only the disc around the detected start)", lambda t, *a, **k: t)):
        t0 = time.perf_counter()
        ctx = mock.patch.object(steps, "clear_own_body", patch) if patch else contextlib.nullcontext()
        with ctx:
            r = run_mission_on_survey(survey, root / f"mission_{len(out)}", options={"landing": {"enabled": False}},
                                      goal_m=MISSION_GOAL)
        m = r.metrics
        plans = m.get("planners") or []
        found = [p for p in plans if p.get("found")]
        chosen = m.get("path") or {}
        status = {s["name"]: s["status"] for s in m["stage_status"]}
        out.append({"variant": name, "shots": res.n_shots, "seconds": time.perf_counter() - t0,
                    "start_error_m": m["detection"]["start_error_m"], "stages": status,
                    "plan_message": next((s["message"] for s in m["stage_status"] if s["name"] == "plan"), ""),
                    "rmse_flat_m": m["terrain"]["rmse_flat_m"], "hazard_recall": m["terrain"]["hazard_recall"],
                    "hazard_precision": m["terrain"]["hazard_precision"], "planners": len(plans), "found": len(found),
                    "valid": sum(bool(p.get("valid")) for p in found),
                    "crossed": sum(int(p.get("hazard_cells_crossed", 0)) for p in found),
                    "chosen": (f"{chosen.get('planner', '?')}: valid {chosen.get('valid')}" if chosen
                               else f"none ({status.get('plan')})"), "planner_rows": plans})
        print(json.dumps({k: out[-1][k] for k in ("variant", "found", "valid", "crossed", "chosen")}), flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="Keep the surveys and maps in this folder.")
    ap.add_argument("--no-single", action="store_true", help="Skip the single-camera survey.")
    ap.add_argument("--no-mission", action="store_true", help="Skip the mission on the crop around the UGV.")
    args = ap.parse_args()
    from heteronav.mapping.stitch_stage import load_truth
    from heteronav.mapping.terrain_stage import _ground_window, _terrain_grid, _rules
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs
    from heteronav.mapping.motion_stereo import MATCH_POST

    rows, surveys = [], {}
    start_load = machine()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        for kind, over in (("rig", {}), ("single", survey_overrides(stereo="none")),
                           ("single_075", survey_overrides(stereo="none", overlap=SINGLE_OVERLAP))):
            if kind.startswith("single") and args.no_single:
                continue
            scene = load_scene("field", **over, **{"survey.area_m": AREA})
            t0 = time.perf_counter()
            res = write_survey(scene, root / f"survey_{kind}")
            surveys[kind] = {"shots": res.n_shots, "pairs": res.n_pairs, "render_s": time.perf_counter() - t0,
                             "camera": f"{scene.config.camera.width_px}x{scene.config.camera.height_px}, "
                                       f"{scene.config.camera.hfov_deg:.1f} deg horizontal"}
            print(kind, surveys[kind], flush=True)
        survey = root / "survey_rig"
        truth = load_truth(survey / "truth")
        ugv_r = 0.5 * float(np.hypot(truth.info["ugv"]["length_m"], truth.info["ugv"]["width_m"]))
        sf, jobs, info, sigma = rig_jobs(survey, "telemetry")
        rules = _rules(info, None)
        grid = _terrain_grid(info, [j["pose"] for j in jobs], sf.cameras[0], None)
        height = float(np.median([j["pose"].translation[2] for j in jobs]))
        window = _ground_window(info)
        variants = [
            ("rig", "no tie", jobs, TerrainBuildConfig(ground_window_m=window, tie=False)),
            ("rig", "heights, lab priors (mission before)", jobs, TerrainBuildConfig(ground_window_m=window)),
            ("rig", "heights only, stated priors, holes filled", jobs,
             tie_config(sigma, height, shift=False, ground_window_m=window)),
            ("rig", "heights + horizontal (now)", jobs, tie_config(sigma, height, ground_window_m=window)),
            ("rig", "true poses, heights + horizontal", rig_jobs(survey, "truth")[1],
             tie_config(sigma, height, ground_window_m=window)),
        ]
        for kind, name, jb, cfg in variants:
            t0 = time.perf_counter()
            tie: dict = {}
            tm, _ = terrain_from_rig_pairs(jb, grid, rules, cfg, post=MATCH_POST, tie_report=tie,
                                           work_dir=None)
            secs = time.perf_counter() - t0
            ev = evaluate_terrain(tm, survey / "truth", truth)
            row = {"survey": kind, "variant": name, "seconds": secs, "tie": tie or None,
                   "resolution_m": grid.resolution_m, **{k: ev[k] for k in KEYS},
                   "paths": plan_checks(tm, truth, ugv_r)}
            rows.append(row)
            if name.endswith("(now)"):
                error_picture(tm, truth, Path(__file__).resolve().parent / "results" / "mapping_field_rig_error.png")
            print(json.dumps({k: row[k] for k in ("variant", "rmse_flat_m", "hazard_recall", "hazard_precision")}),
                  flush=True)
        # the stage end to end (what `heteronav terrain --eval` writes), to check it is the "now" row
        t0 = time.perf_counter()
        st = run_terrain(survey, root / "terrain_rig", evaluate=True)
        rows.append({"survey": "rig", "variant": "heteronav terrain (the stage)", "seconds": time.perf_counter() - t0,
                     "resolution_m": st.terrain.grid.resolution_m, **{k: st.evaluation[k] for k in KEYS},
                     "tie": json.loads((root / "terrain_rig" / "terrain.json").read_text()).get("tie"),
                     "paths": plan_checks(st.terrain, truth, ugv_r)})
        for kind, label in (("single", "overlap 0.6 (the field's)"), ("single_075", f"overlap {SINGLE_OVERLAP:g}")):
            if kind not in surveys:
                continue
            one = root / f"survey_{kind}"
            t0 = time.perf_counter()
            st = run_terrain(one, root / f"terrain_{kind}", evaluate=True)
            t1 = load_truth(one / "truth")
            pairs = json.loads((root / f"terrain_{kind}" / "pairs.json").read_text())
            rows.append({"survey": "single", "variant": f"motion stereo, {label}",
                         "seconds": time.perf_counter() - t0, "resolution_m": st.terrain.grid.resolution_m,
                         **{k: st.evaluation[k] for k in KEYS}, "tie": pairs.get("tie"),
                         "pairs_used": pairs.get("pairs_used"), "pairs_rejected": pairs.get("pairs_rejected"),
                         "paths": plan_checks(st.terrain, t1, ugv_r)})
            if kind == "single":  # the field's own overlap: the target's row
                error_picture(st.terrain, t1,
                              Path(__file__).resolve().parent / "results" / "mapping_field_single_error.png")
        missions = [] if args.no_mission else mission_rows(root)
    end_load = machine()["load_avg_1m_at_start"]
    cm = lambda v: "-" if v is None else f"{100 * v:.2f} cm"  # noqa: E731
    md = ["# Terrain maps on a crop of the field scene (issue 12, field)", "",
          f"A **crop** of the field (`heteronav survey field --area {','.join(f'{v:g}' for v in AREA)}`: 30 m x 30 m "
          "across the UGV-goal line with a hill, two pits, a box and two walls; telemetry GNSS 0.5 m, altitude "
          "0.2 m, attitude 0.5 deg), flown at 10 m. Rig: "
          f"{surveys['rig']['shots']} shots, {surveys['rig']['pairs']} rig pairs (0.5 m baseline, "
          f"{surveys['rig']['camera']})" + (f"; single camera: {surveys['single']['shots']} shots at the field's "
                                            f"forward overlap 0.6 and {surveys['single_075']['shots']} at "
                                            f"{SINGLE_OVERLAP:g} ({surveys['single']['camera']}, lens distortion "
                                            "on, the Tello-like camera)" if "single" in surveys else "")
          + f". Map cells {100 * rows[0]['resolution_m']:.2f} cm; hazard limits of the field (20 deg, 15 cm step "
          "over 30 cm, 15 cm pit). Recall counts unknown cells as missed. The rig rows fuse the same SGBM "
          "disparities with different ties; the first two leave the sampling holes unknown (as before this "
          "work), the others fill them (`fill_small_holes`). Paths: the visibility planner on each map inflated by the UGV's "
          f"radius ({ugv_r:.3f} m) + {MARGIN_CELLS:g} cells, unknown cells blocked, between four pairs of free "
          "points across the crop, checked against the true hazards at the UGV's radius.", "",
          f"Measured on the shared 2-core machine (load average {start_load['load_avg_1m_at_start']} at the start, "
          f"{end_load} at the end): the times are pessimistic; rerun with "
          "`.venv/bin/python benchmarks/mapping_field_bench.py`.", "",
          "| survey | tie | RMSE flat | RMSE hazards | recall | (blocked) | precision | pits / hills found | "
          "missed | paths valid | true hazard cells crossed | time |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        found = [p for p in r["paths"] if p["found"]]
        valid = sum(p["valid"] for p in found)
        crossed = sum(p["hazard_cells_crossed"] for p in found)
        missed = ", ".join([f"pit {v:.2f} m" for v in r["missed_pit_depths_m"]]
                           + [f"hill {v:.2f} m" for v in r["missed_hill_heights_m"]]) or "none"
        md.append(f"| {r['survey']} | {r['variant']} | {cm(r['rmse_flat_m'])} | {cm(r['rmse_hazard_m'])} | "
                  f"{r['hazard_recall']:.3f} | {r['hazard_recall_blocked']:.3f} | {r['hazard_precision']:.3f} | "
                  f"{r['pits_detected']} / {r['hills_detected']} | {missed} | {valid} / {len(r['paths'])} "
                  f"({len(r['paths']) - len(found)} not found) | {crossed} | {r['seconds']:.0f} s |")
    md += ["", "The tie per row (RMS disagreement of overlapping pairs on shared tie cells before -> after; the "
           "largest corrections):", ""]
    for r in rows:
        t = r.get("tie") or {}
        if "residual_before_m" in t:
            md.append(f"- {r['survey']}, {r['variant']}: {100 * t['residual_before_m']:.1f} -> "
                      f"{100 * t['residual_after_m']:.2f} cm over {t['links']} links; offsets up to "
                      f"{100 * t['offset_max_m']:.0f} cm, tilts up to {t['tilt_max_deg']:.2f} deg, shifts up to "
                      f"{100 * t['shift_max_m']:.0f} cm (RMS {100 * t['shift_rms_m']:.0f} cm), "
                      f"{t['iterations']} Gauss-Newton iterations")
    if missions:
        md += ["", f"The mission on a second crop, around the UGV (`survey field --area "
               f"{','.join(f'{v:g}' for v in MISSION_AREA)}`, {missions[0]['shots']} rig shots; `mission --survey DIR "
               f"--goal-m {MISSION_GOAL[0]:g},{MISSION_GOAL[1]:g} --no-land`): the start from the UGV's marker "
               "(through one shot's telemetry), every compared planner's path checked against the true hazards at "
               "the UGV's radius.", "",
               "| plan step | start error | terrain flat RMSE / recall / precision | planners with a path | "
               "valid | true hazard cells crossed | chosen planner | time |", "|---|---|---|---|---|---|---|---|"]
        for m in missions:
            md.append(f"| {m['variant']} | {m['start_error_m']:.2f} m | {cm(m['rmse_flat_m'])} / "
                      f"{m['hazard_recall']:.3f} / {m['hazard_precision']:.3f} | {m['found']} / {m['planners']} | "
                      f"{m['valid']} | {m['crossed']} | {m['chosen']} | {m['seconds']:.0f} s |")
    if "single" in surveys:
        md += ["", "Single camera: every line flies one shot beyond each end of the area (motion stereo needs every "
               "ground point in two shots; before, the last quarter footprint at each end of a line was in one shot "
               "only and the 0.76 m pit in the crop's south-east corner never got depth), and the pair gates allow "
               "for the stated GNSS error (the two shots that see that pit came out of the telemetry at overlap "
               "0.498 and B/H 0.703 against 0.6 and 0.56 true, and were refused). 'pairs' in the .json: "
               + ", ".join(f"{r['variant']}: {r['pairs_used']} used, rejected {r['pairs_rejected']}"
                           for r in rows if r["survey"] == "single") + "."]
    md += ["", "Error maps of the 'now' rig map and the single camera's (overlap 0.6): `mapping_field_rig_error.png`, "
           "`mapping_field_single_error.png` (elevation error from blue -20 cm to red +20 cm, grey unknown, "
           "white false hazard, black missed hazard; half resolution)."]
    write_results("mapping_field", {"machine": start_load, "load_avg_1m_at_end": end_load, "area_m": AREA,
                                    "surveys": surveys, "rows": rows, "mission_area_m": MISSION_AREA,
                                    "mission_goal_m": MISSION_GOAL, "missions": missions}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
