"""Landing benchmark: Monte Carlo of the vision-based landing on the moving UGV (thesis 4.3).

Scene ``lab``; straight and curved UGV paths; UGV speeds 0-0.5 m/s. Writes
benchmarks/results/landing.{json,md}. Targets (issue 7): at least 98 % success over 50 trials at
0.3 m/s and a median landing error of at most 3 cm; this script asserts them.

The camera runs at 15 frames/s (not 30) so that the 250 trials fit on the shared 2-core machine:
rendering dominates the runtime, and the number of trials is not reduced.

Usage: python benchmarks/landing_bench.py [--quick]
"""

from __future__ import annotations

import dataclasses
import sys
import time

from _common import machine, write_results

from heteronav.mission.landing import LandingConfig
from heteronav.mission.landing.measurement import LandingCameraConfig
from heteronav.mission.landing.trials import run_trials
from heteronav.sim.scenes import load_scene

SEED = 2026
#: (speed [m/s], trials); 50 at the target speed.
CELLS = ((0.0, 25), (0.1, 25), (0.3, 50), (0.5, 25))
PATHS = ("straight", "curved")
FRAME_RATE_HZ = 15.0
MAX_TIME_S = 30.0
TARGET_SPEED_M_S = 0.3
TARGET_SUCCESS = 0.98
TARGET_MEDIAN_ERROR_M = 0.03


def main(quick: bool = False) -> int:
    info = machine()
    scene = load_scene("lab")
    config = LandingConfig(camera=LandingCameraConfig(frame_rate_hz=FRAME_RATE_HZ), max_time_s=MAX_TIME_S)
    cells = ((0.3, 2),) if quick else CELLS
    rows, per_trial = [], []
    t0 = time.perf_counter()
    for path in PATHS:
        for speed, n in cells:
            study = run_trials(scene, n, speed, path, rng=SEED, config=config)
            st = study.stats()
            rows.append(st)
            per_trial += study.as_dict()["per_trial"]
            print(f"{path:8s} {speed:.1f} m/s: {100 * st['success_rate']:.0f} % of {n}, median error "
                  f"{100 * (st['median_error_m'] or float('nan')):.2f} cm, {st['runtime_per_trial_s']:.1f} s/trial",
                  flush=True)
    total = time.perf_counter() - t0
    data = {"machine": info, "scene": "lab", "seed": SEED, "frame_rate_hz": FRAME_RATE_HZ,
            "camera": dataclasses.asdict(config.camera), "fsm": dataclasses.asdict(config.fsm),
            "max_time_s": MAX_TIME_S, "total_runtime_s": total, "cells": rows, "per_trial": per_trial}
    md = ["# Landing on the moving UGV: Monte Carlo (scene `lab`)\n",
          f"Camera {config.camera.width_px}x{config.camera.height_px} px, {config.camera.hfov_deg:g} deg, "
          f"{FRAME_RATE_HZ:g} frames/s with a region of interest, {100 * config.camera.dropout_prob:g} % random "
          f"frame loss, {config.camera.noise_sigma:g} grey levels of noise; quadrotor RK4 at "
          f"{config.control_rate_hz:g} Hz; seed {SEED}. Errors over successful trials: marker centre to the "
          "UAV's touchdown point. Time: from the start (hovering 1.5 m up, within 0.5 m of the UGV) to touchdown.\n",
          "| path | UGV speed [m/s] | trials | success | median error [cm] | p95 [cm] | max [cm] | "
          "median time [s] | max time [s] | aborts | runtime/trial [s] |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]

    def cm(v):
        return "-" if v is None else f"{100 * v:.2f}"

    for r in rows:
        md.append(f"| {r['path']} | {r['ugv_speed_m_s']:.1f} | {r['trials']} | {100 * r['success_rate']:.0f} % | "
                  f"{cm(r['median_error_m'])} | {cm(r['p95_error_m'])} | {cm(r['max_error_m'])} | "
                  f"{r['median_time_s'] or float('nan'):.2f} | {r['max_time_s'] or float('nan'):.2f} | {r['aborts']} | "
                  f"{r['runtime_per_trial_s']:.1f} |")
    md.append(f"\nTotal {total / 60:.1f} min on {info['cpus']} CPUs (load {info['load_avg_1m_at_start']} at start), "
              f"Python {info['python']}.\n")
    if not quick:
        write_results("landing", data, "\n".join(md))
    ok = True
    for r in rows:
        if r["ugv_speed_m_s"] == TARGET_SPEED_M_S and r["trials"] >= 50:
            if r["success_rate"] < TARGET_SUCCESS or (r["median_error_m"] or 1.0) > TARGET_MEDIAN_ERROR_M:
                print(f"target missed on {r['path']}: {r['success_rate']:.2f}, {r['median_error_m']}")
                ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main("--quick" in sys.argv))
