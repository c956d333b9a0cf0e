"""Where a single-camera lab map misses true hazards, and where its false alarms lie (issue 12).

A diagnostic, not a speed benchmark: each lab layout (scene seed) is flown with the single camera
(``survey --stereo none``, the Tello-like camera, attitude jitter and sigma 1 deg, GPS 2 cm: the
settings of ``mapping_single_camera_bench.py``), its terrain built by ``run_terrain(..., evaluate=True)``,
and every scored cell compared with the truth:

- **missed** (a true hazard the map does not flag), by the obstacle it belongs to (the truth's label
  at the cell, else the nearest labelled obstacle) and by part: ``top`` (inside the obstacle, more
  than 2 cells from its outline), ``rim`` (within 2 cells of the outline, on either side), ``outer``
  (outside it, further than 2 cells: the truth's hazard margin around a box or wall, a hill's slope), and
  whether the map cell is ``unknown``; apart, the cells within ``--border-m`` of the scene's edge;
- **false alarms** (a map hazard where the truth has none): ``next to hazard`` (within 3 cells of a
  true hazard: a rim drawn a cell or two wide or shifted), ``unknown`` (a stereo shadow the map
  keeps unknown), ``border`` (within ``--border-m`` of the scene's edge) and ``elsewhere``.

For rim misses the side of the obstacle (north / east / south / west of its centre) is counted too:
misses on one side with false alarms on the other are one shift of the whole map.

``--plan`` picks the single camera's across-track flight plan (``SurveySpec.cross_track``):
``cover`` (the lines' footprints cover the area, the default before issue 12's continuation) or
``beyond`` (a line beyond each side, as along the track). ``--poses truth`` maps with the true poses,
``--rim-off`` without the rim rule (``MotionStereoConfig.rim_percentile``).
Surveys and maps are kept under ``--work`` (default ``out/hazard_misses``) and reused when present.
Writes ``results/mapping_hazard_misses[_<tag>].json`` / ``.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, seed_list, write_results  # noqa: E402

from heteronav.mapping.stitch_stage import load_truth  # noqa: E402
from heteronav.mapping.terrain import TerrainMap  # noqa: E402
from heteronav.mapping.terrain_stage import run_terrain, truth_on_grid, ugv_disc  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.stage import survey_overrides, write_survey  # noqa: E402

RIM_CELLS = 2
NEXT_TO_CELLS = 3


def _labels_on_grid(grid, truth, truth_dir: Path):
    """The truth's label at each map cell's centre (nearest truth cell), (H, W) uint8."""
    x, y = grid.xy_mesh()
    rc = truth.grid.world_to_cell(np.c_[x[0], np.full(grid.cols, y[0, 0])])
    cols = np.clip(np.round(rc[:, 1]).astype(int), 0, truth.grid.cols - 1)
    rc = truth.grid.world_to_cell(np.c_[np.full(grid.rows, x[0, 0]), y[:, 0]])
    rows = np.clip(np.round(rc[:, 0]).astype(int), 0, truth.grid.rows - 1)
    from heteronav.io.atomic import read_image

    labels = read_image(truth_dir / "labels.png", "truth/labels.png", grey=True)
    return labels[rows[:, None], cols[None, :]]


def classify(tm: TerrainMap, survey: Path, border_m: float) -> dict:
    """Missed hazard cells and false alarms of ``tm`` against ``survey``'s truth, by kind (see the module
    docstring)."""
    import cv2

    truth = load_truth(survey / "truth")
    _, ht = truth_on_grid(tm.grid, truth.grid, truth.surface.astype(np.float32), truth.hazard)
    x, y = tm.grid.xy_mesh()
    x0, x1, y0, y1 = truth.grid.extent_xy
    inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    scored = inside & ~ugv_disc(tm.grid, truth.info.get("ugv"))
    edge = np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y])
    border = inside & (edge < border_m)
    lab = _labels_on_grid(tm.grid, truth, survey / "truth")
    names = {v: k for k, v in truth.info["labels"].items()}
    obst = (lab != truth.info["labels"]["ground"]) & (lab != truth.info["labels"].get("goal", 6))
    # each cell's nearest obstacle cell (its label) and the distance to the obstacle outline [cells]
    dist_out, idx = cv2.distanceTransformWithLabels((~obst).astype(np.uint8), cv2.DIST_L2, 5,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
    flat_lab = np.zeros(idx.max() + 1, np.uint8)
    flat_lab[idx[obst]] = lab[obst]
    near_lab = flat_lab[idx]
    dist_in = cv2.distanceTransform(obst.astype(np.uint8), cv2.DIST_L2, 5)
    depth = np.where(obst, dist_in, dist_out)  # distance to the outline, inside or out
    missed = ht & ~tm.hazard & scored
    false = tm.hazard & ~ht & scored
    # side of each cell against its obstacle's centre: the nearest obstacle from scene.json
    obs = [o for o in truth.info.get("obstacles", [])]
    centres = np.array([[o["x_m"], o["y_m"]] for o in obs]) if obs else np.zeros((0, 2))

    def side(mask):
        out = {"north": 0, "east": 0, "south": 0, "west": 0}
        if not len(centres) or not mask.any():
            return out
        px, py = x[mask], y[mask]
        d = np.hypot(px[:, None] - centres[None, :, 0], py[:, None] - centres[None, :, 1])
        k = d.argmin(1)
        dx, dy = px - centres[k, 0], py - centres[k, 1]
        for a, b in ((dx, dy),):
            horiz = np.abs(a) >= np.abs(b)
            out["east"] = int((horiz & (a > 0)).sum())
            out["west"] = int((horiz & (a <= 0)).sum())
            out["north"] = int((~horiz & (b > 0)).sum())
            out["south"] = int((~horiz & (b <= 0)).sum())
        return out

    miss = {}
    for kind_id in np.unique(near_lab[missed]):
        m = missed & (near_lab == kind_id)
        kind = names.get(int(kind_id), str(kind_id))
        rim = m & (depth <= RIM_CELLS)
        top = m & ~rim & obst
        outer = m & ~rim & ~obst
        miss[kind] = {"cells": int(m.sum()), "rim": int(rim.sum()), "top": int(top.sum()), "outer": int(outer.sum()),
                      "unknown": int((m & tm.unknown).sum()), "border": int((m & border).sum()),
                      "rim_sides": side(rim)}
    near_ht = cv2.dilate(ht.astype(np.uint8), np.ones((2 * NEXT_TO_CELLS + 1,) * 2, np.uint8)) > 0
    fa_unknown = false & tm.unknown
    fa_border = false & ~fa_unknown & border
    fa_next = false & ~fa_unknown & ~fa_border & near_ht
    fa_else = false & ~fa_unknown & ~fa_border & ~near_ht
    n_true = int((ht & scored).sum())
    return {"true_hazard_cells": n_true, "missed_cells": int(missed.sum()),
            "missed_unknown": int((missed & tm.unknown).sum()), "missed_border": int((missed & border).sum()),
            "missed_by_kind": miss,
            "false_alarm_cells": int(false.sum()),
            "false_alarms": {"next_to_hazard": int(fa_next.sum()), "unknown": int(fa_unknown.sum()),
                             "border": int(fa_border.sum()), "elsewhere": int(fa_else.sum())},
            "false_next_sides": side(fa_next),
            "unknown_share_scored": float((tm.unknown & scored).sum() / max(int(scored.sum()), 1))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-11", help="lab layouts, e.g. 0-11 or 0,5,8")
    ap.add_argument("--plan", default=None, choices=("cover", "beyond"),
                    help="the single camera's across-track plan (default: the simulator's default)")
    ap.add_argument("--poses", default="telemetry", choices=("telemetry", "truth"))
    ap.add_argument("--rim-off", action="store_true", help="map with the rim rule off (the default before it)")
    ap.add_argument("--border-m", type=float, default=0.15, help="width of the scene-edge band [m]")
    ap.add_argument("--work", default="out/hazard_misses", help="where surveys and maps are kept")
    ap.add_argument("--tag", default="", help="suffix of the results' name")
    args = ap.parse_args(argv)
    work = Path(args.work)
    rows = []
    ov = survey_overrides(stereo="none", camera="tello", attitude_sigma_deg=1.0, gps_sigma_m=0.02,
                          attitude_jitter_deg=1.0)
    if args.plan is not None:
        ov["survey.cross_track"] = args.plan
    plan = args.plan or "default"
    for seed in seed_list(args.seeds):
        survey = work / f"{plan}_{seed}"
        if not (survey / "telemetry.csv").is_file():
            write_survey(load_scene("lab", seed, **ov), survey)
        out = work / f"{plan}_{seed}_{args.poses}{'_rimoff' if args.rim_off else ''}_map"
        t0 = time.perf_counter()
        if (out / "eval.json").is_file():
            ev = json.loads((out / "eval.json").read_text())
        elif args.rim_off:
            from heteronav.mapping.motion_stereo import MotionStereoConfig
            from heteronav.mapping.terrain_stage import _run_single_camera

            ev = _run_single_camera(survey, out, evaluate=True, poses=args.poses, resolution_m=None, rules=None,
                                    geotiff=False, motion=MotionStereoConfig(rim_percentile=None)).evaluation
        else:
            ev = run_terrain(survey, out, evaluate=True, poses=args.poses).evaluation
        secs = time.perf_counter() - t0
        tm = TerrainMap.load_npz(out / "terrain.npz")
        c = classify(tm, survey, args.border_m)
        shots = sum(1 for _ in (survey / "images").iterdir())
        row = {"seed": seed, "plan": plan, "poses": args.poses, "shots": shots, "seconds": secs,
               **{k: ev[k] for k in ("hazard_recall", "hazard_precision", "rmse_flat_m", "known_share",
                                     "pits_missed", "hills_missed")}, **c}
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("seed", "shots", "hazard_recall", "hazard_precision",
                                               "missed_cells", "missed_unknown", "missed_border",
                                               "false_alarm_cells", "false_alarms")}), flush=True)
    load = machine()["load_avg_1m_at_start"]
    md = ["# Where the single camera's lab maps miss hazards (issue 12)", "",
          f"Load average {load} at start (counts and scores do not depend on it). Run: "
          f"`python benchmarks/mapping_hazard_misses.py --seeds {args.seeds}"
          f"{f' --plan {args.plan}' if args.plan else ''}{' --poses truth' if args.poses == 'truth' else ''}"
          f"{' --rim-off' if args.rim_off else ''}`. "
          f"Across-track plan: {plan}; poses: {args.poses}; rim rule {'off' if args.rim_off else 'on'}. Border band: {100 * args.border_m:.0f} cm of the "
          "scene's edge. Rim: within 2 cells of the obstacle's outline; top: further inside; outer: further "
          "outside.", "",
          "| layout | shots | recall | precision | flat RMSE | true hazard cells | missed | of them unknown | "
          "in the border band | missed by obstacle (rim / top / outer, unknown) | rim misses N/E/S/W | false alarms | "
          "next to a hazard / unknown / border / elsewhere | next-to false alarms N/E/S/W |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        by = "; ".join(f"{k} {v['rim']} / {v['top']} / {v['outer']}, {v['unknown']}" for k, v in
                       sorted(r["missed_by_kind"].items(), key=lambda kv: -kv[1]["cells"]))
        rs = {s: sum(v["rim_sides"][s] for v in r["missed_by_kind"].values()) for s in ("north", "east", "south", "west")}
        fa, fs = r["false_alarms"], r["false_next_sides"]
        md.append(f"| {r['seed']} | {r['shots']} | {r['hazard_recall']:.3f} | {r['hazard_precision']:.3f} | "
                  f"{100 * r['rmse_flat_m']:.2f} cm | {r['true_hazard_cells']} | {r['missed_cells']} | "
                  f"{r['missed_unknown']} | {r['missed_border']} | {by} | "
                  f"{rs['north']}/{rs['east']}/{rs['south']}/{rs['west']} | {r['false_alarm_cells']} | "
                  f"{fa['next_to_hazard']} / {fa['unknown']} / {fa['border']} / {fa['elsewhere']} | "
                  f"{fs['north']}/{fs['east']}/{fs['south']}/{fs['west']} |")
    ok = sum(r["hazard_recall"] >= 0.95 and r["hazard_precision"] >= 0.8 for r in rows)
    tot = lambda k: sum(r[k] for r in rows)  # noqa: E731
    md += ["", f"Both hazard targets (recall >= 0.95, precision >= 0.8) on {ok} of {len(rows)} layouts. "
           f"Missed cells over all layouts: {tot('missed_cells')}, of them {tot('missed_unknown')} unknown and "
           f"{tot('missed_border')} in the border band; false alarms {tot('false_alarm_cells')}."]
    name = "mapping_hazard_misses" + (f"_{args.tag}" if args.tag else "")
    write_results(name, {"machine": machine(), "args": vars(args), "rows": rows}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
