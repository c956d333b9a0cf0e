"""Terrain from one moving camera (motion stereo) side by side with the rig, on the lab scene.

Rows (each a survey rendered here, then ``run_terrain(..., evaluate=True)``):

- ``rig``: the default lab survey (60 deg camera, 6 cm rig, telemetry 2 cm / 0.2 deg);
- ``single, tello``: ``survey --stereo none`` with the Tello-like camera (960x720, 82.6 deg
  diagonal, lens distortion on), attitude jitter 1 deg, telemetry attitude sigma 1 deg, GPS 2 cm,
  on lab layouts (scene seeds) 0-2 (the method was developed on them) and fresh layouts 6-8 by
  default (``--seeds 0-8`` for all; 3-5 were fresh in an earlier run);
- ``single, tello, no block adjustment``: the ablation, layout 0 again with each pair placed by its
  own telemetry (``MotionStereoConfig(adjust=False)``), in the same run (``--no-baseline``: skip).

Each single-camera row also gives the **block's shift**: the mean ground displacement, over the
shots, of image points placed with the poses motion stereo used (``pairs.json``'s ``poses``)
against the true poses (``truth/poses.csv``): the part of the map's error common to the whole
block (the telemetry's mean attitude and GPS errors, which no image sees).

Per-pair time, in this one run on the same 960x720 frames (the rig survey's left shots and its
rig pairs), warm (one warm-up call of each first, the cold first call reported apart):

- **rig pipeline**: what the terrain stage runs per rig pair (``pair_points_task``: both images
  read, survey-preset disparity with the stage's ``match_post`` (median and sub-pixel refinement on
  the kept pixels only, as for motion stereo), points, variances, the npz written, the tie
  summary), median over the pairs; plus its share of the left shots' pose refinement
  (``refine_poses_from_images``: SIFT of every left shot, five-point poses, block adjustment),
  which the stage also runs;
- **motion stereo**: ``terrain_from_shots`` on the same left shots with their telemetry, its
  ``timing_s`` (SIFT once per shot, matching and five-point poses of every candidate pair, the
  block adjustment, then rectification, disparity and points per pair) divided by the pairs that
  gave depth.

The single-camera rows run the terrain stage as a user would: the lab's ``team.json`` states
``ground_level``, so the level-ground prior is on in them (since issue 12's continuation).

``--level``: instead of all the above, each layout's single-camera terrain with the level-ground prior
off and on, side by side, with the shifts the telemetry's mean errors, the mean GPS error alone and the
true floor's tilt predict (``results/mapping_single_camera_level.json`` / ``.md``; no rig row, no
per-pair timing: the prior changes neither; about 2 minutes a layout on the loaded 2-core machine).
``--level --level-floor``: the same on the same layouts with the floor's undulation off (exactly level:
the prior's assumption holds; ``results/mapping_single_camera_level_floor``).

``--gcp N``: each layout also flown with N ground control targets (``write_survey(..., gcp=N)``: ArUco
targets painted into the floor, found in the rendered shots, surveyed with 3 mm error; the same
telemetry as the survey without them) and its terrain built with them (the folder's ``gcp_list.txt``),
a row beside the default's; the summary compares the two per layout (flat RMSE, recall, precision,
block shift) and counts the layouts meeting both hazard targets. Writes
``results/mapping_single_camera_gcp.json`` / ``.md`` instead (so the default run's quiet figures stay).

Writes ``results/mapping_single_camera.json`` / ``.md``. Takes about 5 minutes on a quiet 2-core
machine with the default layouts (the rig survey is the slow one to render).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, seed_list, write_results  # noqa: E402

from heteronav.io.atomic import read_image  # noqa: E402
from heteronav.io.telemetry import read_telemetry_csv  # noqa: E402
from heteronav.mapping.stitch_stage import read_camera_json  # noqa: E402
from heteronav.mapping.terrain_stage import run_terrain  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.stage import survey_overrides, write_survey  # noqa: E402

#: Lab layouts (scene seeds) flown with the single camera by default: 0-2 were used while developing
#: the method; 3-5 were fresh in the previous run and looked at since (the block's shift, the recall
#: maps); 6-8 were first flown by this run.
SEEDS = (0, 1, 2, 6, 7, 8)
FRESH = (6, 7, 8)

KEYS = ("rmse_flat_m", "rmse_hazard_m", "hazard_recall", "hazard_precision", "known_share", "pits_missed",
        "hills_missed", "shallowest_pit_detected_m", "lowest_hill_detected_m")


def per_pair_times(survey: Path, n: int = 4) -> dict:
    """Warm per-pair seconds of the rig pipeline and of motion stereo on the same frames (see the
    module docstring for what each includes)."""
    from heteronav.mapping import terrain_stage as ts
    from heteronav.mapping.motion_stereo import match_post, refine_poses_from_images, terrain_from_shots
    from heteronav.mapping.terrain_build import TerrainBuildConfig
    from heteronav.mapping.terrain_stream import pair_points_task
    from heteronav.geometry.camera import Camera

    cam = read_camera_json(survey)
    rig = json.loads((survey / "stereo" / "rig.json").read_text())
    recs = read_telemetry_csv(survey / "telemetry.csv")
    by_name = {r.image: r for r in recs}
    info = ts._team_info(survey)
    sigma = ts._telemetry_sigma(info)
    poses = [r.world_from_camera() for r in recs]
    grid_info = ts._terrain_grid(info, poses, cam, None).to_dict()
    post = match_post((cam.height, cam.width), TerrainBuildConfig().max_points_per_pair)

    def rig_pair_times(pairs, work) -> list[float]:
        out = []
        for p in pairs:
            tel = by_name[p["left_shot"]]
            item = {"name": p["name"], "focal_px": rig["focal_px"], "baseline_m": p["baseline_m"], "K": cam.K,
                    "pose": tel.world_from_camera(), "left": str(survey / "stereo" / f"{p['name']}_left.png"),
                    "right": str(survey / "stereo" / f"{p['name']}_right.png"),
                    "max_disp": int(np.ceil(rig["focal_px"] * p["baseline_m"] / max(0.5 * tel.z_m, 1e-6)))}
            t0 = time.perf_counter()
            pair_points_task(item, out_dir=work, grid=grid_info, config=ts._build_config(info, 0.3), post=post)
            out.append(time.perf_counter() - t0)
        return out

    lefts = [survey / "stereo" / f"{p['name']}_left.png" for p in rig["pairs"]]
    left_poses = [by_name[p["left_shot"]].world_from_camera() for p in rig["pairs"]]
    plain = Camera(cam.width, cam.height, cam.K, np.zeros(5))
    grid = ts._terrain_grid(info, left_poses, plain, None)
    with tempfile.TemporaryDirectory() as work:
        rig_cold = rig_pair_times(rig["pairs"][:1], work)[0]  # the warm-up
        rig_s = rig_pair_times(rig["pairs"][1: n + 1], work)  # before motion stereo ...
        t0 = time.perf_counter()
        _, rep_r = refine_poses_from_images(lambda k: read_image(lefts[k]), plain, left_poses, sigma, rng=0)
        refine_s = time.perf_counter() - t0
        # motion stereo on the same left shots with their telemetry; the first run is the warm-up
        t0 = time.perf_counter()
        terrain_from_shots(lambda k: read_image(lefts[k]), plain, left_poses, grid, sigma=sigma, rng=0)
        first_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        tm, rep = terrain_from_shots(lambda k: read_image(lefts[k]), plain, left_poses, grid, sigma=sigma, rng=0)
        ms_wall = time.perf_counter() - t0
        rig_s += rig_pair_times(rig["pairs"][n + 1: 2 * n + 1], work)  # ... and after it (the load drifts)
    rig_pairs = len(rig["pairs"])
    tim = rep["timing_s"]
    used = max(rep["pairs_used"], 1)
    ms_pair = (tim["features"] + tim["match_pose"] + tim["adjust"] + tim["depth"]) / used
    rig_pair = float(np.median(rig_s))
    rig_total = rig_pair + refine_s / rig_pairs
    return {"size": f"{cam.width}x{cam.height}", "rig_pairs_timed": len(rig_s), "rig_pair_s": rig_pair,
            "rig_pair_cold_s": rig_cold, "rig_pose_refinement_s": refine_s, "rig_pairs": rig_pairs,
            "rig_pipeline_pair_s": rig_total, "motion_pairs": rep["pairs_used"], "motion_timing_s": tim,
            "motion_wall_s": ms_wall, "motion_first_run_s": first_s, "motion_pair_s": ms_pair,
            "motion_depth_pair_s": tim["depth"] / used, "ratio": ms_pair / rig_total,
            "ratio_vs_rig_disparity_only": ms_pair / rig_pair,
            "ratio_depth_vs_rig_disparity": (tim["depth"] / used) / rig_pair,
            "disparity_ranges_px": [e.get("disparity_range_px") for e in rep["pairs"] if e["reason"] is None]}


def block_shift(survey: Path, report: dict) -> dict | None:
    """The block's common ground shift: image points placed with the poses motion stereo used
    (``report["poses"]``) against the true poses, on the plane z = 0, averaged over the shots [m]."""
    from heteronav.geometry.camera import normalized_rays
    from heteronav.geometry.pose import Pose

    if not report or not report.get("poses"):
        return None
    cam = read_camera_json(survey)
    truth = {t.image: t.world_from_camera() for t in read_telemetry_csv(survey / "truth" / "poses.csv")}
    w, h = cam.width - 1, cam.height - 1
    uv = np.array([[w / 2, h / 2], [0.1 * w, 0.1 * h], [0.9 * w, 0.1 * h], [0.1 * w, 0.9 * h], [0.9 * w, 0.9 * h]])
    rays = normalized_rays(cam.K, cam.dist, uv).T

    def ground(pose):
        r = pose.rotation @ rays
        return (pose.translation[:2, None] - r[:2] * pose.translation[2] / r[2]).T

    d = []
    for e in report["poses"]:
        M = np.asarray(e["world_from_camera"], float)
        d.append((ground(Pose(M[:3, :3], M[:3, 3], "world", "camera")) - ground(truth[e["shot"]])).mean(0))
    m = np.mean(d, 0)
    return {"x_m": float(m[0]), "y_m": float(m[1]), "norm_m": float(np.hypot(*m))}


def telemetry_mean_shift(survey: Path, report: dict, attitude: bool = True, floor: dict | None = None) -> dict | None:
    """The ground shift that the telemetry's mean errors alone predict for the block (benchmark only:
    it reads the survey's truth).

    Over the shots motion stereo placed (``report["poses"]``), the mean GPS error ``mean(c_tel - c_true)``
    and the mean world-frame attitude error ``mean(log(R_tel R_true^T))`` (a rotation vector); each
    true pose moved by exactly those two and the same image points placed as in :func:`block_shift`.
    If the block adjustment kept only the telemetry's mean error (what no image sees), this equals the
    block shift; a scale applied about a wrong centre, a gauge left to the tracks or a mis-weighted prior
    would show as a difference. Also returns the mean errors themselves and the flying height.
    ``attitude=False``: the mean GPS error alone (what should remain once the level-ground prior has
    removed the block's common tilt; the mean yaw error's share stays in it, small near the centre).
    ``floor`` (:func:`true_ground_tilt`'s result) with ``attitude=False``: the true poses also rotated, about
    their centroid, by the rotation that levels the true floor's plane: what levelling the block on a floor
    that is itself tilted leaves (the prior's own error).
    """
    from scipy.spatial.transform import Rotation

    if not report or not report.get("poses"):
        return None
    tel = {t.image: t.world_from_camera() for t in read_telemetry_csv(survey / "telemetry.csv")}
    tru = {t.image: t.world_from_camera() for t in read_telemetry_csv(survey / "truth" / "poses.csv")}
    used = [e["shot"] for e in report["poses"]]
    dc = np.mean([tel[s].translation - tru[s].translation for s in used], 0)
    rv = np.mean([Rotation.from_matrix(tel[s].rotation @ tru[s].rotation.T).as_rotvec() for s in used], 0)
    if not attitude:
        rv = np.zeros(3)
    F, m = np.eye(3), np.mean([tru[s].translation for s in used], 0)
    if floor is not None:
        n = np.array([-floor["slope_east"], -floor["slope_north"], 1.0])
        n /= np.linalg.norm(n)
        axis = np.array([n[1], -n[0], 0.0])
        F = Rotation.from_rotvec(axis / max(np.linalg.norm(axis), 1e-15) * np.arccos(n[2])).as_matrix()
    Q = Rotation.from_rotvec(rv).as_matrix()
    moved = []
    for s in used:
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = F @ Q @ tru[s].rotation, m + F @ (tru[s].translation - m) + dc
        moved.append({"shot": s, "world_from_camera": M.tolist()})
    out = block_shift(survey, {"poses": moved})
    out.update(gps_mean_m=[float(v) for v in dc], attitude_mean_deg=[float(v) for v in np.rad2deg(rv)],
               height_m=float(np.mean([tru[s].translation[2] for s in used])), shots=len(used))
    return out


def true_ground_tilt(survey: Path, extent=None) -> dict:
    """The truth's ground plane (benchmark only): :func:`heteronav.mapping.shot_adjust.fit_ground_plane`
    on the true elevation of the cells that are no hazard (every 4th row and column; within ``extent``
    ``(x0, x1, y0, y1)`` [m], the map's, when given): how far the 'level on the whole' that the lab's team
    file states is from its realised floor."""
    from heteronav.mapping.shot_adjust import fit_ground_plane
    from heteronav.mapping.stitch_stage import load_truth

    t = load_truth(survey / "truth")
    rr, cc = np.mgrid[0:t.grid.rows:4, 0:t.grid.cols:4]
    keep = ~t.hazard[rr, cc]
    if extent is not None:
        w = t.grid.cell_to_world(np.c_[rr.ravel(), cc.ravel()]).reshape(rr.shape + (2,))
        keep &= ((w[..., 0] >= extent[0]) & (w[..., 0] <= extent[1]) & (w[..., 1] >= extent[2])
                 & (w[..., 1] <= extent[3]))
    xy = t.grid.cell_to_world(np.c_[rr[keep], cc[keep]])
    coef, _, _, scatter, _ = fit_ground_plane(np.c_[xy, t.elevation[rr, cc][keep]])
    return {"slope_east": float(coef[0]), "slope_north": float(coef[1]),
            "tilt_deg": float(np.rad2deg(np.arctan(np.hypot(coef[0], coef[1])))), "scatter_m": scatter}


def _single_level(survey: Path, out: Path, level: bool):
    """The terrain stage on a single-camera survey with the level-ground prior on or off."""
    return run_terrain(survey, out, evaluate=True, level_ground=level)


def level_main(seeds, fresh, args) -> int:
    """``--level``: each layout's single-camera terrain with the level-ground prior off and on, side by side
    (no rig row and no per-pair timing: the prior changes neither). Writes ``results/mapping_single_camera_level``."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ov = survey_overrides(stereo="none", camera="tello", attitude_sigma_deg=1.0, gps_sigma_m=0.02,
                              attitude_jitter_deg=1.0)
        if args.level_floor:
            ov["undulation_m"] = 0.0  # the same layouts (hazards, texture, flight) on an exactly level floor
        for seed in seeds:
            folder = tmp / f"single_{seed}"
            write_survey(load_scene("lab", seed, **ov), folder)
            for level in (False, True):
                t0 = time.perf_counter()
                res = _single_level(folder, tmp / f"t_{seed}_{int(level)}", level)
                secs = time.perf_counter() - t0
                tilt = true_ground_tilt(folder, res.terrain.grid.extent_xy)  # the floor the map covers
                rep = json.loads((res.out_dir / "pairs.json").read_text())
                row = {k: res.evaluation[k] for k in KEYS}
                row.update(seed=seed, fresh=seed in fresh, level_ground=level, pairs=res.pairs, seconds=secs,
                           levelling=rep.get("level_ground"), adjustment=rep.get("adjustment"),
                           marker_scale=rep.get("marker_scale"), true_ground=tilt,
                           block_shift=block_shift(folder, rep), predicted_shift=telemetry_mean_shift(folder, rep),
                           gps_shift=telemetry_mean_shift(folder, rep, attitude=False),
                           gps_floor_shift=telemetry_mean_shift(folder, rep, attitude=False, floor=tilt))
                rows.append(row)
                print({k: v for k, v in row.items() if k not in ("adjustment",)}, flush=True)
    cm = lambda v: f"{100 * v:.2f}"  # noqa: E731

    def sh(b):
        return "-" if not b else f"{100 * b['norm_m']:.2f} ({100 * b['x_m']:+.2f}, {100 * b['y_m']:+.2f})"

    load = machine()["load_avg_1m_at_start"]
    name = "mapping_single_camera_level" + ("_floor" if args.level_floor else "")
    floor = (" on an exactly level floor (the lab's 1 cm undulation off: the prior's assumption holds, so what "
             "the prior leaves should be the GPS mean's shift)" if args.level_floor else "")
    md = [f"# Single camera, lab{floor}: the level-ground prior off and on", "",
          f"Load average {load} at start (the shared 2-core machine; the map times are indicative only, the accuracy "
          "figures do not depend on the load). Run: "
          f"`python benchmarks/mapping_single_camera_bench.py --level{' --level-floor' if args.level_floor else ''} "
          f"--seeds {args.seeds} --fresh {args.fresh}`.", "",
          "Each layout: one single-camera survey (Tello-like camera, distortion on, attitude jitter and sigma 1 deg, "
          "GPS 2 cm), its terrain with the prior off (the default without `ground_level` in team.json) and on "
          "(`run_terrain(..., level_ground=True)`). 'Fitted tilt': the ground plane fitted to the adjusted block's "
          "tracks (+- its statistical 1-sigma), removed when on. 'True floor tilt': the truth's non-hazard ground "
          "within the map's extent fitted the same way (the prior's own error: the lab floor's 1 cm undulation is not exactly level "
          "on the whole). Shifts [cm] (east, north): 'block' measured against the true poses; 'telemetry mean' "
          "predicted by the shots' mean GPS and attitude errors; 'GPS mean' by the mean GPS error alone; 'GPS mean + "
          "true floor' by the mean GPS error with the true poses rotated as levelling the true floor's plane would "
          "(what the prior should leave: its own error is the floor's tilt).", "",
          "| layout | prior | recall | precision | RMSE flat | RMSE hazards | pits / hills missed | fitted tilt | "
          "true floor tilt | block shift | telemetry mean's shift | GPS mean's shift | GPS mean + true floor's shift | "
          "map time |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lv, tg = r["levelling"], r["true_ground"]
        fit = (f"{lv['tilt_deg']:.3f} +- {lv['tilt_sigma_deg']:.3f} deg" + ("" if lv["applied"] else " (not applied)")
               if lv else "-")
        md.append(f"| {r['seed']}{' (fresh)' if r['fresh'] else ''} | {'on' if r['level_ground'] else 'off'} | "
                  f"{r['hazard_recall']:.3f} | {r['hazard_precision']:.3f} | {cm(r['rmse_flat_m'])} cm | "
                  f"{cm(r['rmse_hazard_m'])} cm | {r['pits_missed']} / {r['hills_missed']} | {fit} | "
                  f"{tg['tilt_deg']:.3f} deg | {sh(r['block_shift'])} | {sh(r['predicted_shift'])} | "
                  f"{sh(r['gps_shift'])} | {sh(r['gps_floor_shift'])} | {r['seconds']:.0f} s |")
    for level in (False, True):
        rs = [r for r in rows if r["level_ground"] is level]
        if not rs:
            continue
        ok = sum(r["hazard_recall"] >= 0.95 and r["hazard_precision"] >= 0.8 for r in rs)
        shifts = [100 * r["block_shift"]["norm_m"] for r in rs]
        md += ["", f"Prior {'on' if level else 'off'}: recall >= 0.95 with precision >= 0.8 on {ok} of {len(rs)} "
               f"layouts; recall {min(r['hazard_recall'] for r in rs):.3f}-{max(r['hazard_recall'] for r in rs):.3f}, "
               f"precision {min(r['hazard_precision'] for r in rs):.3f}-{max(r['hazard_precision'] for r in rs):.3f}; "
               f"flat RMSE <= 1.5 cm on {sum(r['rmse_flat_m'] <= 0.015 for r in rs)} of {len(rs)}; block shift "
               f"{min(shifts):.2f}-{max(shifts):.2f} cm (mean {np.mean(shifts):.2f})."]
        for key, what in ((("gps_shift", "GPS mean"), ("gps_floor_shift", "GPS mean + true floor")) if level
                          else (("predicted_shift", "telemetry mean"),)):
            d = [100 * np.hypot(r["block_shift"]["x_m"] - r[key]["x_m"], r["block_shift"]["y_m"] - r[key]["y_m"])
                 for r in rs]
            md[-1] += f" Block shift against the {what}'s shift: {np.median(d):.2f} cm apart (median), at most {max(d):.2f} cm."
    write_results(name, {"machine": machine(), "rows": rows, "level_floor": bool(args.level_floor)},
                  "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


def _single_without_adjustment(survey: Path) -> dict:
    """The baseline: motion stereo with each pair on its own telemetry (no block adjustment); its evaluation."""
    import dataclasses

    from heteronav.mapping import terrain_stage as ts
    from heteronav.mapping.motion_stereo import MotionStereoConfig, terrain_from_shots

    info = ts._team_info(survey)
    recs = read_telemetry_csv(survey / "telemetry.csv")
    cam = read_camera_json(survey)
    poses = [r.world_from_camera() for r in recs]
    names = [r.image for r in recs]
    tm, rep = terrain_from_shots(lambda i: read_image(survey / "images" / names[i]), cam, poses,
                                 ts._terrain_grid(info, poses, cam, None), ts._rules(info, None),
                                 sigma=ts._telemetry_sigma(info), names=names,
                                 build=ts._build_config(info, ts._ground_window(info)),
                                 config=dataclasses.replace(MotionStereoConfig(), adjust=False),
                                 rng=info.get("config", {}).get("seed", 0))
    return {"evaluation": ts.evaluate_terrain(tm, survey / "truth"), "pairs": rep["pairs_used"], "report": rep,
            "resolution_m": tm.grid.resolution_m}


def _single_rim_off(survey: Path, out: Path):
    """The default single-camera terrain stage with the rim rule off (the ablation)."""
    from heteronav.mapping import terrain_stage as ts
    from heteronav.mapping.motion_stereo import MotionStereoConfig

    return ts._run_single_camera(survey, out, evaluate=True, poses="telemetry", resolution_m=None, rules=None,
                                 geotiff=False, motion=MotionStereoConfig(rim_percentile=None))


def gcp_summary(rows: list, n: int) -> list[str]:
    """Markdown: per layout the default single camera beside the same layout with ``n`` GCPs."""
    cm = lambda v: "-" if v is None else f"{100 * v:.2f}"  # noqa: E731
    ok = lambda r: r["hazard_recall"] >= 0.95 and r["hazard_precision"] >= 0.8  # noqa: E731
    by = {}
    for r in rows:
        if r["seed"] is not None and "no block" not in r["label"]:
            by.setdefault(r["seed"], {})["gcp" if r.get("gcp") else "default"] = r
    md = ["", f"## Ground control: {n} GCPs against the default, per layout", "",
          f"The same layout and telemetry flown with {n} ground control targets (ArUco, 16 cm, on flat floor away from "
          "the hazards; found in the rendered shots by the detector; surveyed with 3 mm error per coordinate); the "
          "terrain stage reads the folder's gcp_list.txt. With >= 3 well-spread GCPs the level-ground prior is not "
          "applied (the control fixes the tilt). 'GCP residual': the largest over the GCPs after the fit, in px and "
          "on the ground (the GCP where the fitted block's rays place it against its surveyed position).", "",
          "| layout | flat RMSE cm (default / GCP) | recall | precision | block shift cm | both targets | "
          "GCPs used (observations) | flagged | GCP residual max px / ground cm |", "|---|---|---|---|---|---|---|---|---|"]
    counts = {"default": 0, "gcp": 0}
    for seed in sorted(by):
        d, g = by[seed].get("default"), by[seed].get("gcp")
        if d is None or g is None:
            continue
        counts["default"] += ok(d)
        counts["gcp"] += ok(g)
        gc = g.get("ground_control") or {}
        res = [q for q in gc.get("gcps", []) if q.get("residual_px") is not None]
        px = max((q["residual_px"] for q in res), default=None)
        gm = max((q["residual_ground_m"] for q in res), default=None)
        bs = lambda r: cm(r["block_shift"]["norm_m"]) if r.get("block_shift") else "-"  # noqa: E731
        md.append(f"| {seed}{' (fresh)' if d['fresh'] else ''} | {cm(d['rmse_flat_m'])} / {cm(g['rmse_flat_m'])} | "
                  f"{d['hazard_recall']:.3f} / {g['hazard_recall']:.3f} | {d['hazard_precision']:.3f} / "
                  f"{g['hazard_precision']:.3f} | {bs(d)} / {bs(g)} | {'yes' if ok(d) else 'no'} / "
                  f"{'yes' if ok(g) else 'no'} | {len(res)} ({gc.get('observations', 0)}) | {gc.get('flagged', 0)} | "
                  f"{'-' if px is None else f'{px:.2f}'} / {cm(gm)} |")
    pairs = [(v["default"], v["gcp"]) for v in by.values() if "default" in v and "gcp" in v]
    if pairs:
        md += ["", f"Both hazard targets (recall >= 0.95, precision >= 0.8): default on {counts['default']} of "
               f"{len(pairs)} layouts, with {n} GCPs on {counts['gcp']} of {len(pairs)}. Recall "
               f"{min(g['hazard_recall'] for _, g in pairs):.3f}-{max(g['hazard_recall'] for _, g in pairs):.3f} with "
               f"GCPs ({min(d['hazard_recall'] for d, _ in pairs):.3f}-{max(d['hazard_recall'] for d, _ in pairs):.3f} "
               f"default), precision {min(g['hazard_precision'] for _, g in pairs):.3f}-"
               f"{max(g['hazard_precision'] for _, g in pairs):.3f}; flat RMSE {cm(min(g['rmse_flat_m'] for _, g in pairs))}-"
               f"{cm(max(g['rmse_flat_m'] for _, g in pairs))} cm; block shift "
               f"{cm(min(g['block_shift']['norm_m'] for _, g in pairs))}-{cm(max(g['block_shift']['norm_m'] for _, g in pairs))}"
               f" cm (default {cm(min(d['block_shift']['norm_m'] for d, _ in pairs))}-"
               f"{cm(max(d['block_shift']['norm_m'] for d, _ in pairs))} cm); pits / hills missed with GCPs: "
               f"{sum(g['pits_missed'] for _, g in pairs)} / {sum(g['hills_missed'] for _, g in pairs)}."]
    return md


def _marker(row: dict) -> str:
    m = row.get("marker_scale")
    return f"{m['scale']:.4f} ({m['views']} shots)" if m and m.get("reason") == "used" else "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="lab layouts, e.g. 0-8 or 0,1,6")
    ap.add_argument("--fresh", default=",".join(map(str, FRESH)), help="which of them are fresh (labels only)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the no-block-adjustment row")
    ap.add_argument("--level", action="store_true",
                    help="the level-ground prior off and on per layout (writes mapping_single_camera_level)")
    ap.add_argument("--level-floor", action="store_true",
                    help="with --level: the lab's floor undulation off (writes mapping_single_camera_level_floor)")
    ap.add_argument("--plan", default=None, choices=("cover", "beyond"),
                    help="the single camera's across-track flight plan (SurveySpec.cross_track; default: the "
                         "simulator's, 'beyond' since issue 12's continuation; 'cover' is the plan before)")
    ap.add_argument("--rim-off", action="store_true",
                    help="also map each layout with the rim rule off (MotionStereoConfig(rim_percentile=None)), "
                         "a row beside the default's")
    ap.add_argument("--gcp", type=int, default=0,
                    help="also fly each layout with N ground control targets and map it with them "
                         "(writes mapping_single_camera_gcp)")
    args = ap.parse_args(argv)
    seeds, fresh = seed_list(args.seeds), set(seed_list(args.fresh)) if args.fresh else set()
    if args.level:
        return level_main(seeds, fresh, args)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        write_survey(load_scene("lab"), tmp / "rig")
        render_rig = time.perf_counter() - t0
        ov = survey_overrides(stereo="none", camera="tello", attitude_sigma_deg=1.0, gps_sigma_m=0.02,
                              attitude_jitter_deg=1.0)
        if args.plan is not None:
            ov["survey.cross_track"] = args.plan
        render_single = []
        for seed in seeds:
            t0 = time.perf_counter()
            write_survey(load_scene("lab", seed, **ov), tmp / f"single_{seed}")
            render_single.append(time.perf_counter() - t0)
            if args.gcp:
                write_survey(load_scene("lab", seed, **ov), tmp / f"gcp_{seed}", gcp=args.gcp)
        jobs = [("rig", None, None, lambda: run_terrain(tmp / "rig", tmp / "t_rig", evaluate=True))]
        for seed in seeds:
            label = f"single, tello, lab layout {seed}" + (" (fresh)" if seed in fresh else "")
            jobs.append((label, seed, tmp / f"single_{seed}",
                         lambda seed=seed: run_terrain(tmp / f"single_{seed}", tmp / f"t_single_{seed}", evaluate=True)))
            if args.rim_off:
                jobs.append((f"single, tello, lab layout {seed}, rim rule off" + (" (fresh)" if seed in fresh else ""),
                             seed, tmp / f"single_{seed}", lambda seed=seed: _single_rim_off(tmp / f"single_{seed}",
                                                                                             tmp / f"t_rim_{seed}")))
            if args.gcp:
                jobs.append((f"single, tello, lab layout {seed}, {args.gcp} GCPs" + (" (fresh)" if seed in fresh else ""),
                             seed, tmp / f"gcp_{seed}",
                             lambda seed=seed: run_terrain(tmp / f"gcp_{seed}", tmp / f"t_gcp_{seed}", evaluate=True)))
        if not args.no_baseline and seeds:
            s0 = seeds[0]
            jobs.append((f"single, tello, lab layout {s0}, each pair on its own telemetry (no block adjustment)", s0,
                         tmp / f"single_{s0}", lambda s0=s0: _single_without_adjustment(tmp / f"single_{s0}")))
        for label, seed, folder, fn in jobs:
            t0 = time.perf_counter()
            res = fn()
            secs = time.perf_counter() - t0
            if isinstance(res, dict):
                ev, pairs, resol, rep = res["evaluation"], res["pairs"], res["resolution_m"], res["report"]
            else:
                ev, pairs, resol = res.evaluation, res.pairs, res.terrain.grid.resolution_m
                pj = res.out_dir / "pairs.json"
                rep = json.loads(pj.read_text()) if pj.is_file() else None
            row = {k: ev[k] for k in KEYS}
            row.update(label=label, seed=seed, fresh=seed in fresh, pairs=pairs, seconds=secs, resolution_m=resol)
            if folder is not None:
                recs = read_telemetry_csv(folder / "telemetry.csv")
                row.update(shots=len(recs), flight_s=float(recs[-1].t_s - recs[0].t_s))
            if rep is not None:
                row.update(pairs_rejected=rep["pairs_rejected"], tie=rep["tie"], adjustment=rep.get("adjustment"),
                           marker_scale=rep.get("marker_scale"), timing_s=rep.get("timing_s"),
                           block_shift=block_shift(folder, rep) if folder is not None else None,
                           predicted_shift=telemetry_mean_shift(folder, rep) if folder is not None else None,
                           ground_control=rep.get("ground_control"), level_ground=rep.get("level_ground"),
                           gcp=bool(rep.get("ground_control")))
            rows.append(row)
            print({k: v for k, v in row.items() if k not in ("tie", "adjustment")}, flush=True)
        timing = per_pair_times(tmp / "rig")
        print(timing, flush=True)
    cm = lambda v: "-" if v is None else f"{100 * v:.2f} cm"  # noqa: E731

    def shift(r, key="block_shift"):
        b = r.get(key)
        return "-" if not b else f"{100 * b['norm_m']:.2f} cm ({100 * b['x_m']:+.2f}, {100 * b['y_m']:+.2f})"

    single = [r for r in rows if r["seed"] is not None and "no block" not in r["label"] and not r.get("gcp")
              and "rim rule off" not in r["label"]]
    rim_off = [r for r in rows if "rim rule off" in r["label"]]
    load = machine()["load_avg_1m_at_start"]
    where = ("on a quiet 2-core machine" if load < 2.5 else
             "on the shared 2-core machine while other jobs ran (rerun on a quiet machine for final figures)")
    md = ["# Terrain from one moving camera vs the rig (lab scene)", "",
          f"Timings {where}; load average {load} at start. Run: "
          f"`python benchmarks/mapping_single_camera_bench.py --seeds {args.seeds} --fresh {args.fresh}"
          f"{f' --plan {args.plan}' if args.plan else ''}{' --rim-off' if args.rim_off else ''}"
          f"{f' --gcp {args.gcp}' if args.gcp else ''}{' --no-baseline' if args.no_baseline else ''}`.", "",
          "Single camera: shots block-adjusted on their feature tracks, the block's scale from the UGV marker's "
          "known size ('marker scale': the factor applied, '-' when not used). 'Block shift': the mean ground "
          "displacement of image points placed with the poses motion stereo used against the true poses (x, y "
          "east and north): the block's common error. 'Telemetry mean's shift': the same displacement with each "
          "true pose moved by the shots' mean GPS error and mean attitude error only (read from the truth, here "
          "only): what the telemetry's mean error alone predicts.", "",
          "| survey | pairs | RMSE flat | RMSE hazards | hazard recall | precision | known | pits / hills missed | "
          "shallowest pit found | lowest hill found | marker scale | block shift | telemetry mean's shift | map time |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['label']} | {r['pairs']} | {cm(r['rmse_flat_m'])} | {cm(r['rmse_hazard_m'])} | "
                  f"{r['hazard_recall']:.3f} | {r['hazard_precision']:.3f} | {100 * r['known_share']:.0f} % | "
                  f"{r['pits_missed']} / {r['hills_missed']} | {cm(r['shallowest_pit_detected_m'])} | "
                  f"{cm(r['lowest_hill_detected_m'])} | {_marker(r)} | {shift(r)} | {shift(r, 'predicted_shift')} | "
                  f"{r['seconds']:.0f} s |")
    if single:
        ok = [r for r in single if r["hazard_recall"] >= 0.95 and r["hazard_precision"] >= 0.8]
        sh = [r["block_shift"]["norm_m"] for r in single if r.get("block_shift")]
        md += ["", f"Single camera{' (the default rows, without GCPs)' if args.gcp else ''}: hazard recall >= 0.95 "
               f"with precision >= 0.8 on {len(ok)} of {len(single)} layouts; "
               f"flat RMSE <= 1.5 cm on {sum(r['rmse_flat_m'] <= 0.015 for r in single)} of {len(single)}; "
               f"block shift {100 * min(sh):.2f}-{100 * max(sh):.2f} cm." if sh else ""]
        if len(sh) >= 3:
            rec = [r["hazard_recall"] for r in single if r.get("block_shift")]
            md[-1] += f" Correlation of recall with the block shift over the layouts: {np.corrcoef(sh, rec)[0, 1]:.2f}."
        pairs_ = [(r["block_shift"], r["predicted_shift"]) for r in single if r.get("block_shift") and r.get("predicted_shift")]
        if pairs_:
            diff = max(100 * np.hypot(b["x_m"] - q["x_m"], b["y_m"] - q["y_m"]) for b, q in pairs_)
            sig = [(100 * q["height_m"] * np.tan(np.deg2rad(1.0)) / np.sqrt(q["shots"]), 2.0 / np.sqrt(q["shots"]),
                    q["shots"]) for _, q in pairs_]
            md += ["", f"Block shift against the telemetry mean's shift: at most {diff:.2f} cm apart on every layout "
                   f"(without the level-ground prior they agreed to 0.01 cm: the block keeps the telemetry's mean error; "
                   "the prior, which the lab's team file states, replaces the attitude mean's tilt by the fitted "
                   f"floor's). With {sig[0][2]} shots at "
                   f"{pairs_[0][1]['height_m']:.2f} m the expected common error per axis is "
                   f"sqrt(({sig[0][1]:.2f} cm)^2 + ({sig[0][0]:.2f} cm)^2) = {np.hypot(sig[0][0], sig[0][1]):.2f} cm "
                   "(GPS 2 cm / sqrt(S); height x tan(1 deg) / sqrt(S))."]
            fl = [r["flight_s"] for r in single if r.get("flight_s") is not None]
            if fl:
                md[-1] += (f" A single-camera survey: {single[0]['shots']} shots, {np.mean(fl):.1f} s of flight "
                           "(a shot beyond each end of a line; across the track: "
                           f"{args.plan or 'the default plan'}).")
    t = timing
    tm_ = t["motion_timing_s"]
    md += ["", f"Per pair at {t['size']} on the same frames (the rig survey's left shots; warm, cold first calls apart):",
           "",
           "| | seconds per pair |", "|---|---|",
           f"| rig: images read, disparity, points, npz written (`pair_points_task`, median of {t['rig_pairs_timed']} "
           f"timed before and after motion stereo; cold first call {t['rig_pair_cold_s']:.2f} s) | {t['rig_pair_s']:.2f} |",
           f"| rig: + its share of the left shots' pose refinement ({t['rig_pose_refinement_s']:.1f} s over "
           f"{t['rig_pairs']} pairs) = **rig pipeline** | {t['rig_pipeline_pair_s']:.2f} |",
           f"| motion stereo: rectification + disparity + points ({t['motion_pairs']} pairs) | {t['motion_depth_pair_s']:.2f} |",
           f"| motion stereo: + each shot read and its SIFT, once ({tm_['features']:.1f} s, {tm_['shots']} shots), "
           f"matching + five-point "
           f"poses ({tm_['match_pose']:.1f} s, {tm_['pairs']} pairs), block adjustment ({tm_['adjust']:.2f} s) = "
           f"**motion stereo** | {t['motion_pair_s']:.2f} |", "",
           f"Ratio motion stereo / rig pipeline: **{t['ratio']:.2f}** (target <= 1.5); against the rig's disparity "
           f"and points alone {t['ratio_vs_rig_disparity_only']:.2f}; depth step against depth step "
           f"{t['ratio_depth_vs_rig_disparity']:.2f}. Motion stereo's first run (numba compiled, features cold) "
           f"{t['motion_first_run_s']:.1f} s, the warm run {t['motion_wall_s']:.1f} s.", "",
           f"Rendering (not in the map times): rig survey {render_rig:.0f} s, single-camera surveys "
           f"{np.mean(render_single):.0f} s each.",
           "", "Targets (issue 12): single camera flat RMSE <= 1.5 cm, every pit and hill >= 6 cm found; hazard "
           "recall >= 0.95 and precision >= 0.8 on both."]
    if rim_off:
        both = lambda r: r["hazard_recall"] >= 0.95 and r["hazard_precision"] >= 0.8  # noqa: E731
        on = {r["seed"]: r for r in single}
        md += ["", f"The rim rule (a known cell beside a hazard whose step exceeds the 99.9th percentile of the open "
               f"ground's is a hazard too; `MotionStereoConfig.rim_percentile`): both hazard targets on "
               f"{sum(both(on[r['seed']]) for r in rim_off if r['seed'] in on)} of {len(rim_off)} layouts with it, "
               f"{sum(both(r) for r in rim_off)} without; recall "
               f"{np.mean([on[r['seed']]['hazard_recall'] - r['hazard_recall'] for r in rim_off if r['seed'] in on]):+.3f}, "
               f"precision "
               f"{np.mean([on[r['seed']]['hazard_precision'] - r['hazard_precision'] for r in rim_off if r['seed'] in on]):+.3f} "
               "on average (the same surveys, in this run)."]
    if args.gcp:
        md += gcp_summary(rows, args.gcp)
    write_results("mapping_single_camera" + ("_gcp" if args.gcp else ""),
                  {"machine": machine(), "rows": rows, "per_pair": timing, "gcp": args.gcp}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
