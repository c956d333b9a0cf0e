"""The default mission end to end: stage times and its figures against the simulator's truth.

Target (issue "The mission"): the default mission completes in at most 60 s on this 2-core machine.
Run: ``.venv/bin/python benchmarks/mission_bench.py`` (writes results/mission.json and .md). The first
run in a fresh environment also compiles the numba kernels (cached afterwards); the figure reported
is a second, warm run.
"""

from __future__ import annotations

import tempfile
import time

from _common import machine, write_results
from heteronav.mission.run import run_mission

TARGET_S = 60.0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        run_mission("lab", f"{tmp}/warmup")
        cold = time.perf_counter() - t
        t = time.perf_counter()
        res = run_mission("lab", f"{tmp}/run")
        warm = time.perf_counter() - t
    m = res.metrics
    data = {"benchmark": "mission", "scene": m["scene"], "target_s": TARGET_S, "machine": machine(),
            "total_s": round(warm, 2), "first_run_s": round(cold, 2), "meets_target": warm <= TARGET_S,
            "stages": m["stages"], "path": m["path"], "planners": m["planners"], "detection": m["detection"],
            "terrain": m["terrain"], "ugv": m["ugv"], "landing": m["landing"]}
    lines = [f"# The default mission (`{m['scene']}`)", "",
             f"Total {warm:.1f} s (target {TARGET_S:.0f} s: {'met' if warm <= TARGET_S else 'NOT met'}); first run in "
             f"this environment {cold:.1f} s. Load average at start: {data['machine']['load_avg_1m_at_start']}.", "",
             "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in m["stages"].items()]
    lines += ["", "| planner | found | time (s) | length (m) | valid (truth) | hazard cells crossed | min clearance (m) |",
              "|---|---|---|---|---|---|---|"]
    for p in m["planners"]:
        f = lambda v, spec=".3f": "-" if v is None else format(v, spec)  # noqa: E731
        lines.append(f"| {p['planner']} | {p['found']} | {p['time_s']:.4f} | {f(p['length_m'])} | {p['valid']} | "
                     f"{p['hazard_cells_crossed'] if p['hazard_cells_crossed'] is not None else '-'} | "
                     f"{f(p['min_clearance_m'])} |")
    d, te, u, la = m["detection"], m["terrain"], m["ugv"], m["landing"]
    lines += ["", f"- Detection: start {100 * d['start_error_m']:.1f} cm, heading {d['start_heading_error_deg']:.1f} deg, "
              f"goal {100 * d['goal_error_m']:.1f} cm from the truth.",
              f"- Terrain: elevation RMSE {100 * te['rmse_flat_m']:.2f} cm on flat ground, "
              f"{100 * te['rmse_hazard_m']:.2f} cm over hazards; hazard recall {te['hazard_recall']:.2f}, "
              f"precision {te['hazard_precision']:.2f}; pits {te['pits_detected']} found / {te['pits_missed']} missed, "
              f"hills {te['hills_detected']} / {te['hills_missed']}.",
              f"- Driven path ({m['path']['planner']}): {m['path']['length_m']:.3f} m, valid against the truth: "
              f"{m['path']['valid']}.",
              f"- UGV: RMS cross-track {100 * u['rms_cross_track_m']:.2f} cm, reached the goal: {u['reached_goal']}.",
              f"- Landing: {la['status']}, {100 * la['error_m']:.1f} cm from the marker after {la['time_s']:.1f} s, "
              f"UGV at {la['ugv_speed_m_s']:.2f} m/s."]
    write_results("mission", data, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
