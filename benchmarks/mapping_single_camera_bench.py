"""Terrain from one moving camera (motion stereo) side by side with the rig, on the lab scene.

Rows (each a survey rendered here, then ``run_terrain(..., evaluate=True)``):

- ``rig``: the default lab survey (60 deg camera, 6 cm rig, telemetry 2 cm / 0.2 deg);
- ``single, tello``: ``survey --stereo none`` with the Tello-like camera (960x720, 82.6 deg
  diagonal, lens distortion on), attitude jitter 1 deg, telemetry attitude sigma 1 deg, GPS 2 cm,
  on lab layouts 0-2 (the ones the method was developed on) and fresh layouts 3-5;
- ``single, tello, no block adjustment``: the baseline, layout 0 again with each pair placed by
  its own telemetry (``MotionStereoConfig(adjust=False)``), side by side in the same run.

Per-pair time, measured in this one run on the same 960x720 frames of the rig survey: the rig
pipeline's disparity of a rig pair (survey preset, as the terrain stage calls it) against motion
stereo's whole pair (features of both shots, five-point pose, rectification, disparity, points).
Warm times: one warm-up call of each first. Writes ``results/mapping_single_camera.json`` / ``.md``.
The single camera's height gauge and its lateral placement are one draw of the telemetry's mean
error per survey, hence several layouts. Takes about 8 minutes on a quiet 2-core machine (seven
surveys are rendered; the rig survey is the slow one).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.io.atomic import read_image  # noqa: E402
from heteronav.io.telemetry import read_telemetry_csv  # noqa: E402
from heteronav.mapping.frames import TelemetrySigma  # noqa: E402
from heteronav.mapping.motion_stereo import pair_depth, select_pairs  # noqa: E402
from heteronav.mapping.stitch_stage import read_camera_json  # noqa: E402
from heteronav.mapping.terrain_stage import run_terrain  # noqa: E402
from heteronav.perception.stereo import disparity  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.stage import survey_overrides, write_survey  # noqa: E402

#: Lab layouts (scene seeds) flown with the single camera: 0-2 were used while developing the method,
#: 3-5 were not (fresh).
SEEDS = (0, 1, 2, 3, 4, 5)
FRESH = (3, 4, 5)

KEYS = ("rmse_flat_m", "rmse_hazard_m", "hazard_recall", "hazard_precision", "known_share", "pits_missed",
        "hills_missed", "shallowest_pit_detected_m", "lowest_hill_detected_m")


def per_pair_times(survey: Path, n: int = 3) -> dict:
    """Warm per-pair seconds: rig disparity vs motion stereo, on the same frames."""
    cam = read_camera_json(survey)
    rig = json.loads((survey / "stereo" / "rig.json").read_text())
    recs = read_telemetry_csv(survey / "telemetry.csv")
    poses = [r.world_from_camera() for r in recs]
    rig_s = []
    for k, p in enumerate(rig["pairs"][: n + 1]):
        left = read_image(survey / "stereo" / f"{p['name']}_left.png")
        right = read_image(survey / "stereo" / f"{p['name']}_right.png")
        dmax = int(np.ceil(rig["focal_px"] * p["baseline_m"] / (0.5 * recs[0].z_m)))
        t0 = time.perf_counter()
        disparity(left, right, preset="survey", max_disp=dmax)
        if k:  # the first call is the warm-up
            rig_s.append(time.perf_counter() - t0)
    sigma = TelemetrySigma()
    chosen = [c for c in select_pairs(cam, poses) if c.reason is None][: n + 1]
    ms_s = []
    for k, c in enumerate(chosen):
        a, b = read_image(survey / "images" / recs[c.i].image), read_image(survey / "images" / recs[c.j].image)
        t0 = time.perf_counter()
        pair_depth(a, b, cam, poses[c.i], poses[c.j], sigma, rng=0)
        if k:
            ms_s.append(time.perf_counter() - t0)
    return {"rig_pair_s": float(np.median(rig_s)), "motion_pair_s": float(np.median(ms_s)),
            "ratio": float(np.median(ms_s) / np.median(rig_s)), "pairs_timed": len(ms_s),
            "size": f"{cam.width}x{cam.height}"}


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


def _marker(row: dict) -> str:
    m = row.get("marker_scale")
    return f"{m['scale']:.4f} ({m['views']} shots)" if m and m.get("reason") == "used" else "-"


def main() -> int:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        write_survey(load_scene("lab"), tmp / "rig")
        render_rig = time.perf_counter() - t0
        ov = survey_overrides(stereo="none", camera="tello", attitude_sigma_deg=1.0, gps_sigma_m=0.02,
                              attitude_jitter_deg=1.0)
        render_single = []
        for seed in SEEDS:
            t0 = time.perf_counter()
            write_survey(load_scene("lab", seed, **ov), tmp / f"single_{seed}")
            render_single.append(time.perf_counter() - t0)
        jobs = [("rig", None, lambda: run_terrain(tmp / "rig", tmp / "t_rig", evaluate=True))]
        for seed in SEEDS:
            label = f"single, tello, lab layout {seed}" + (" (fresh)" if seed in FRESH else "")
            jobs.append((label, seed, lambda seed=seed: run_terrain(tmp / f"single_{seed}", tmp / f"t_single_{seed}",
                                                                  evaluate=True)))
        jobs.append(("single, tello, lab layout 0, each pair on its own telemetry (no block adjustment)", 0,
                     lambda: _single_without_adjustment(tmp / "single_0")))
        for label, seed, fn in jobs:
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
            row.update(label=label, seed=seed, fresh=seed in FRESH, pairs=pairs, seconds=secs, resolution_m=resol)
            if rep is not None:
                row.update(pairs_rejected=rep["pairs_rejected"], tie=rep["tie"], adjustment=rep.get("adjustment"),
                           marker_scale=rep.get("marker_scale"))
            rows.append(row)
            print(row, flush=True)
        timing = per_pair_times(tmp / "rig")
        print(timing, flush=True)
    cm = lambda v: "-" if v is None else f"{100 * v:.2f} cm"  # noqa: E731
    md = ["# Terrain from one moving camera vs the rig (lab scene)", "",
          "Timings on the shared 2-core machine while other jobs ran (load average "
          f"{machine()['load_avg_1m_at_start']} at start): rerun on a quiet machine for final figures.", "",
          "Single camera: shots block-adjusted on their feature tracks, the block's scale from the UGV marker's "
          "known size ('marker scale': the factor applied, '-' when not used).", "",
          "| survey | pairs | RMSE flat | RMSE hazards | hazard recall | precision | known | pits / hills missed | "
          "shallowest pit found | lowest hill found | marker scale | map time |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['label']} | {r['pairs']} | {cm(r['rmse_flat_m'])} | {cm(r['rmse_hazard_m'])} | "
                  f"{r['hazard_recall']:.3f} | {r['hazard_precision']:.3f} | {100 * r['known_share']:.0f} % | "
                  f"{r['pits_missed']} / {r['hills_missed']} | {cm(r['shallowest_pit_detected_m'])} | "
                  f"{cm(r['lowest_hill_detected_m'])} | {_marker(r)} | {r['seconds']:.0f} s |")
    adj = [r["adjustment"] for r in rows if r.get("adjustment")]
    adj_pp = float(np.median([a["seconds"] / max(r["pairs"], 1) for a, r in zip(adj, [r for r in rows if r.get("adjustment")])])) if adj else 0.0
    md += ["", f"Per pair at {timing['size']} on the same frames (warm, median of {timing['pairs_timed']}): rig "
           f"disparity {timing['rig_pair_s']:.2f} s, motion stereo {timing['motion_pair_s']:.2f} s "
           f"(ratio {timing['ratio']:.2f}; target <= 1.5); with the block adjustment's share per pair "
           f"({adj_pp:.2f} s, median over the single-camera surveys) "
           f"{timing['motion_pair_s'] + adj_pp:.2f} s (ratio {(timing['motion_pair_s'] + adj_pp) / timing['rig_pair_s']:.2f}).", "",
           f"Rendering (not in the map times): rig survey {render_rig:.0f} s, single-camera surveys "
           f"{np.mean(render_single):.0f} s each.",
           "", "Targets (issue 12): single camera flat RMSE <= 1.5 cm, every pit and hill >= 6 cm found; hazard "
           "recall >= 0.95 and precision >= 0.8 on both."]
    timing["adjustment_s_per_pair"] = adj_pp
    write_results("mapping_single_camera", {"machine": machine(), "rows": rows, "per_pair": timing},
                  "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
