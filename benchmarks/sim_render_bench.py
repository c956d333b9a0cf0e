"""Renderer speed: one 960x720 frame with depth, per scene, on this machine.

Target (issue "Foundation"): at most 0.5 s per frame with depth on 2 cores.
Run: ``.venv/bin/python benchmarks/sim_render_bench.py`` (writes results/sim_render.json and .md).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from _common import machine, write_results
from heteronav.geometry import Camera, world_from_nadir_camera
from heteronav.sim import load_scene
from heteronav.sim.render import render, render_stereo, skip_map
from heteronav.sim.survey import plan_survey, scene_camera

TARGET_S = 0.5
REPEATS = 7


def _time(fn, repeats=REPEATS):
    fn()  # warm-up (JIT compile on first use)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), min(times)


def main() -> None:
    rows = []
    for name in ("lab", "scene1", "field"):
        t = time.perf_counter()
        scene = load_scene(name)
        gen_s = time.perf_counter() - t
        cam = scene_camera(scene)
        assert (cam.width, cam.height) == (960, 720)
        shots = plan_survey(scene, cam, scene.config.survey)
        skip = skip_map(scene)
        pose = shots[len(shots) // 2].world_from_camera()
        med, best = _time(lambda: render(scene, cam, pose, skip=skip))
        tilted = world_from_nadir_camera(pose.translation, np.deg2rad(8), np.deg2rad(-6), 0.3)
        med_tilt, _ = _time(lambda: render(scene, cam, tilted, skip=skip))
        dist_cam = Camera.from_fov(960, 720, cam.hfov_rad * 180 / np.pi, [-0.15, 0.04, 0, 0, 0])
        med_dist, _ = _time(lambda: render(scene, dist_cam, pose, skip=skip))
        med_stereo, _ = _time(lambda: render_stereo(scene, cam, pose, scene.config.survey.baseline_m, skip=skip), 3)
        rows.append({"scene": name, "grid": list(scene.grid.shape), "generate_s": round(gen_s, 3),
                     "frame_s_median": round(med, 4), "frame_s_best": round(best, 4),
                     "tilted_frame_s_median": round(med_tilt, 4), "distorted_frame_s_median": round(med_dist, 4),
                     "stereo_pair_s_median": round(med_stereo, 4), "shots": len(shots),
                     "meets_target": max(med, med_tilt, med_dist) <= TARGET_S})
    data = {"benchmark": "sim_render", "frame": "960x720 RGB + depth", "target_s": TARGET_S, "machine": machine(),
            "results": rows}
    lines = ["# Renderer speed (960x720 RGB + depth per frame)", "",
             f"Target: at most {TARGET_S} s per frame (nadir, tilted and distorted) on 2 cores. Median of {REPEATS} "
             "after a warm-up. "
             f"Load average at start: {data['machine']['load_avg_1m_at_start']}.", "",
             "| scene | grid (rows x cols) | generate (s) | nadir frame (s) | tilted (s) | distorted (s) | stereo pair (s) "
             "| shots | every frame kind within target |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['grid'][0]}x{r['grid'][1]} | {r['generate_s']} | {r['frame_s_median']} | "
                     f"{r['tilted_frame_s_median']} | {r['distorted_frame_s_median']} | {r['stereo_pair_s_median']} | "
                     f"{r['shots']} | {'yes' if r['meets_target'] else 'NO'} |")
    write_results("sim_render", data, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
