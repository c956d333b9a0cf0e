"""The default mission end to end, against the truth, side by side with a baseline revision.

Targets (issue 11):
- ``make demo`` gives the same result as before issue 11 (path valid, 0 hazard cells crossed, goal
  reached, landed) in at most 1.1x its time, measured side by side (``--baseline-rev``, default the
  last revision before issue 11, run from a temporary git worktree with this environment);
- the lab mission with the UGV driving on its *estimated* pose (marker fixes + wheel odometry):
  RMS cross-track error against the truth at most 3 cm and the goal reached in 20 seeded runs (the
  same map and path, 20 seeds of the sensors' noise).

Run: ``.venv/bin/python benchmarks/mission_bench.py [--baseline-rev REV | --no-baseline]``
(writes results/mission.json and .md). Both missions run once to warm up (numba caches), then the
figures are a second, warm run of each.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine, write_results
from heteronav.mission.run import run_mission

TARGET_S = 60.0
TARGET_RATIO = 1.1
BASELINE_REV = "e381b2c"
DRIVE_SEEDS = 20
REPO = Path(__file__).resolve().parents[1]

BASELINE_SNIPPET = """
import json, sys, time
from heteronav.mission.pipeline import MissionConfig, run_mission
run_mission(MissionConfig(), sys.argv[1] + "/warm")
t = time.perf_counter()
res = run_mission(MissionConfig(), sys.argv[1] + "/run")
print(json.dumps({"seconds": time.perf_counter() - t, "metrics": res.metrics}))
"""


def baseline(rev: str) -> dict:
    """The mission of revision ``rev`` (warm run), from a temporary worktree, in this environment."""
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(wt), rev], check=True)
        try:
            env = dict(os.environ, PYTHONPATH=str(wt / "src"))
            out = subprocess.run([sys.executable, "-c", BASELINE_SNIPPET, tmp], env=env, capture_output=True,
                                 text=True, check=True, cwd=tmp).stdout
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=False)
    return json.loads(out.strip().splitlines()[-1])


def drive_trials(out_dir: Path, outputs, n: int) -> list[dict]:
    """The mission's chosen path driven ``n`` times, each with other sensor noise, scored on the truth."""
    from heteronav.mission.inputs import read_mission_inputs
    from heteronav.mission.scoring import load_mission_truth
    from heteronav.mission.pipeline import uav_height_m
    from heteronav.mission.steps import drive_step, estimated_tracking, survey_extent, ugv_speed_m_s
    from heteronav.mission.world import SimWorld
    from heteronav.sim import load_scene
    from heteronav.vehicles.ugv_sim import RunStatus, UgvRun, tracking_metrics

    inputs, truth_dir = read_mission_inputs(out_dir / "survey")
    truth = load_mission_truth(truth_dir)
    scene = load_scene("lab")
    rows = []
    for seed in range(n):
        world = SimWorld(scene, rng=1000 + seed)
        link = world.ugv_link(inputs.config.drive, uav_height_m(inputs))
        rec = drive_step(inputs, link, outputs.chosen.xy_m, outputs.detections,
                         ugv_speed_m_s(inputs, survey_extent(inputs)))
        t, pose = world.truth_track()
        k = rec.pre_rotation_steps
        m = tracking_metrics(UgvRun(t[k:] - t[k], pose[k:], np.zeros((len(t) - k, 2)), RunStatus.OK), rec.trajectory)
        est = estimated_tracking(rec)
        rows.append({"seed": 1000 + seed, "rms_cross_track_m": m.rms_cross_track_m,
                     "rms_cross_track_estimated_m": est.rms_cross_track_m, "status": m.status.value,
                     "reached_goal": bool(np.hypot(*(pose[-1, :2] - truth.goal_xy_m)) <= truth.goal_radius_m)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline-rev", default=BASELINE_REV)
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        run_mission("lab", f"{tmp}/warmup")
        cold = time.perf_counter() - t
        t = time.perf_counter()
        res = run_mission("lab", f"{tmp}/run")
        warm = time.perf_counter() - t
        trials = drive_trials(Path(tmp) / "run", res.outputs, DRIVE_SEEDS)
    base = None if args.no_baseline else baseline(args.baseline_rev)
    m = res.metrics
    ratio = None if base is None else warm / base["seconds"]
    rms = np.array([r["rms_cross_track_m"] for r in trials])
    ok_trials = all(r["reached_goal"] and r["rms_cross_track_m"] <= 0.03 for r in trials)
    data = {"benchmark": "mission", "scene": "lab", "target_s": TARGET_S, "machine": machine(),
            "total_s": round(warm, 2), "first_run_s": round(cold, 2), "meets_target": warm <= TARGET_S,
            "baseline": None if base is None else {"rev": args.baseline_rev, "total_s": round(base["seconds"], 2),
                                                   "stages": base["metrics"]["stages"], "path": base["metrics"]["path"],
                                                   "ugv": base["metrics"]["ugv"], "landing": base["metrics"]["landing"]},
            "time_ratio_vs_baseline": None if ratio is None else round(ratio, 3),
            "meets_ratio_target": None if ratio is None else ratio <= TARGET_RATIO,
            "stages": m["stages"], "path": m["path"], "planners": m["planners"], "detection": m["detection"],
            "terrain": m["terrain"], "ugv": m["ugv"], "landing": m["landing"],
            "estimated_pose_drives": {"runs": trials, "rms_cross_track_m_max": float(rms.max()),
                                      "rms_cross_track_m_median": float(np.median(rms)),
                                      "all_reached_goal": all(r["reached_goal"] for r in trials),
                                      "meets_target": ok_trials}}
    f = lambda v, spec=".3f": "-" if v is None else format(v, spec)  # noqa: E731
    lines = ["# The default mission (`lab`)", "",
             f"Total {warm:.1f} s (target {TARGET_S:.0f} s: {'met' if warm <= TARGET_S else 'NOT met'}); first run in "
             f"this environment {cold:.1f} s. Load average at start: {data['machine']['load_avg_1m_at_start']}."]
    if base is not None:
        lines += ["", f"Side by side with revision `{args.baseline_rev}` (before issue 11, same machine, same run): "
                  f"{base['seconds']:.1f} s, so {ratio:.2f}x (target at most {TARGET_RATIO}x: "
                  f"{'met' if ratio <= TARGET_RATIO else 'NOT met'}). Baseline result: path valid "
                  f"{base['metrics']['path']['valid']}, {base['metrics']['path']['hazard_cells_crossed']} hazard cells, "
                  f"goal reached {base['metrics']['ugv']['reached_goal']}, landed {base['metrics']['landing']['success']}."]
    lines += ["", "| stage | seconds | baseline |", "|---|---|---|"]
    bst = base["metrics"]["stages"] if base else {}
    for k in dict.fromkeys([*m["stages"], *bst]):
        lines.append(f"| {k} | {f(m['stages'].get(k), '.2f')} | {f(bst.get(k), '.2f')} |")
    lines += ["", "| planner | found | time (s) | length (m) | valid (truth) | hazard cells crossed | min clearance (m) |",
              "|---|---|---|---|---|---|---|"]
    for p in m["planners"]:
        lines.append(f"| {p['planner']} | {p['found']} | {p['time_s']:.4f} | {f(p['length_m'])} | {p.get('valid', '-')} | "
                     f"{p.get('hazard_cells_crossed', '-')} | {f(p.get('min_clearance_m'))} |")
    d, te, u, la = m["detection"], m["terrain"], m["ugv"], m["landing"]
    lines += ["", f"- Detection: start {100 * d['start_error_m']:.1f} cm, heading {d['start_heading_error_deg']:.1f} deg, "
              f"goal {100 * d['goal_error_m']:.1f} cm from the truth.",
              f"- Terrain: elevation RMSE {100 * te['rmse_flat_m']:.2f} cm on flat ground, "
              f"{100 * te['rmse_hazard_m']:.2f} cm over hazards; hazard recall {te['hazard_recall']:.2f}, "
              f"precision {te['hazard_precision']:.2f}; pits {te['pits_detected']} found / {te['pits_missed']} missed, "
              f"hills {te['hills_detected']} / {te['hills_missed']}.",
              f"- Driven path ({m['path']['planner']}): {m['path']['length_m']:.3f} m, valid against the truth: "
              f"{m['path']['valid']}, {m['path']['hazard_cells_crossed']} hazard cells crossed.",
              f"- UGV on its estimated pose: RMS cross-track {100 * u['rms_cross_track_m']:.2f} cm against the truth, "
              f"{100 * u['estimated']['rms_cross_track_m']:.2f} cm against the estimate; pose estimate error RMS "
              f"{100 * u['pose_estimate_error_rms_m']:.2f} cm; reached the goal: {u['reached_goal']}.",
              f"- Landing: {la['status']}, {100 * la['error_m']:.1f} cm from the marker after {la['time_s']:.1f} s, "
              f"UGV at {la['ugv_speed_m_s']:.2f} m/s.",
              "", f"## {DRIVE_SEEDS} drives on the estimated pose (same map and path, sensor-noise seeds)", "",
              f"RMS cross-track error against the truth: median {100 * np.median(rms):.2f} cm, max {100 * rms.max():.2f} cm "
              f"(target at most 3 cm); goal reached in {sum(r['reached_goal'] for r in trials)} of {len(trials)} "
              f"({'met' if ok_trials else 'NOT met'})."]
    write_results("mission", data, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
