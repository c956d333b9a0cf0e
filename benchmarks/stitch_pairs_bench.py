"""Hybrid stitching's candidate pairs and its growth on the field survey (issue 15).

1. Candidate pairs per frame on 24 / 48 / 96 / 288 shots of the ``field`` survey (the telemetry of
   the planned flight; no rendering), side by side: the rule before this change (footprints grown
   by ``search_sigmas`` x the stated error, the team's 0.5 m GNSS sigma, kept above 5 % overlap;
   re-implemented here as the baseline) and today's (:func:`heteronav.mapping.priors.candidate_pairs`:
   footprints as they are, at least ``min_overlap``, ``neighbours_per_side`` best per image side).
2. ``run_stitch`` (hybrid) on the cached 24 / 48 / 96-shot field surveys of ``scale_bench.py``
   (``out/scale_bench/``, rendered there first if missing), a pool of 2 workers: wall time, the CPU
   seconds of the process and its workers (``getrusage``, self + children: far less sensitive to
   other jobs on a shared machine than the wall time), frames/s, accepted pairs, and the growth
   exponents of both times in the frames.

Run: ``.venv/bin/python benchmarks/stitch_pairs_bench.py`` (about 3 minutes on a quiet 2-core
machine, 10 on a loaded one). Writes ``results/stitch_pairs.json`` and ``.md``.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from _common import machine, write_results

HERE = Path(__file__).resolve().parent
SIZES = (24, 48, 96)


def _frames_of_field():
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.mapping.frames import Frame, ImageSource, TelemetrySigma
    from heteronav.sim import load_scene
    from heteronav.sim.survey import noisy_telemetry, plan_survey, scene_camera

    s = load_scene("field")
    cam = scene_camera(s)
    gen = np.random.default_rng(s.config.seed)
    shots = plan_survey(s, cam, s.config.survey, rng=gen)
    tel = noisy_telemetry(shots, s.config.noise, rng=gen)
    frames = [Frame(None, cam, world_from_nadir_camera([t.x_m, t.y_m, t.z_m], t.roll_rad, t.pitch_rad, t.yaw_rad),
                    sh.name, source=ImageSource(sh.name, cam.width, cam.height)) for t, sh in zip(tel, shots)]
    n = s.config.noise
    return frames, TelemetrySigma(n.gps_sigma_m, n.altitude_sigma_m, n.attitude_sigma_deg)


def _inflated_rule(frames, priors, inflate_m) -> int:
    """The earlier rule's pair count: footprints grown by ``inflate_m``, overlapping > 5 % (all pairs)."""
    import cv2

    from heteronav.geometry.homography import apply_homography
    from heteronav.mapping.priors import control_points

    polys = []
    for k in sorted(priors):
        c = apply_homography(priors[k], control_points(frames[k])[:4]).astype(np.float32)
        centre = c.mean(0)
        d = c - centre
        polys.append(centre + d * (1.0 + inflate_m[k] / max(np.linalg.norm(d, axis=1).min(), 1e-9)))
    box = np.array([[p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()] for p in polys])
    n = 0
    for a in range(len(polys)):
        near = np.flatnonzero((box[a + 1:, 0] <= box[a, 1]) & (box[a + 1:, 1] >= box[a, 0])
                              & (box[a + 1:, 2] <= box[a, 3]) & (box[a + 1:, 3] >= box[a, 2])) + a + 1
        for b in near:
            area, _ = cv2.intersectConvexConvex(polys[a], polys[b])
            n += area > 0.05 * min(cv2.contourArea(polys[a]), cv2.contourArea(polys[b]))
    return int(n)


def candidate_rows() -> list[dict]:
    from heteronav.mapping.priors import candidate_pairs, prior_ground_from_image, stated_sigma_m
    from heteronav.mapping.register_config import RegistrationConfig

    frames, sigma = _frames_of_field()
    cfg = RegistrationConfig()
    rows = []
    for n in (*SIZES, len(frames)):
        fr = frames[:n]
        pri = {k: prior_ground_from_image(f) for k, f in enumerate(fr)}
        old = _inflated_rule(fr, pri, {k: cfg.search_sigmas * stated_sigma_m(fr[k], sigma, 0.0) for k in pri})
        new = len(candidate_pairs(fr, pri, "hybrid", cfg))
        rows.append({"shots": n, "pairs_before": old, "pairs": new, "per_frame_before": round(old / n, 2),
                     "per_frame": round(new / n, 2)})
    return rows


def _cpu_s() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def stitch_case(survey: str) -> dict:
    """One stitch on a pool of 2 (run in a fresh subprocess)."""
    import shutil

    from heteronav.mapping.stitch_stage import run_stitch
    from heteronav.parallel import PoolExecutor

    out = HERE.parent / "out" / "stitch_pairs_bench" / Path(survey).name
    shutil.rmtree(out, ignore_errors=True)
    ex = PoolExecutor(2, threads_per_worker=1)
    ex.map(abs, [1, 2, 3, 4], label="warm-up")  # worker start, apart
    c0, t0 = _cpu_s(), time.perf_counter()
    res = run_stitch(survey, out, "hybrid", executor=ex)
    wall = time.perf_counter() - t0
    ex.close()  # the workers are waited for: their CPU time is in RUSAGE_CHILDREN
    cpu = _cpu_s() - c0
    info = json.loads((out / "mosaic.json").read_text())
    accepted = sum(f.get("n_pairs", 0) for f in info["frames"]) // 2
    shutil.rmtree(out, ignore_errors=True)
    return {"survey": Path(survey).name, "frames": res.frames, "placed": info["frames_placed"], "seconds": round(wall, 2),
            "cpu_s": round(cpu, 2), "frames_per_s": round(res.frames / wall, 3), "cpu_s_per_frame": round(cpu / res.frames, 3),
            "accepted_pairs": accepted}


def _exponent(rows, key) -> float | None:
    pts = [(r["frames"], r[key]) for r in rows if key in r]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts, float)).T
    return round(float(np.polyfit(n, t, 1)[0]), 3)


def main() -> None:
    from scale_bench import prepare

    m = machine()
    t_all = time.perf_counter()
    cand = candidate_rows()
    print("candidates:", cand, flush=True)
    surveys = prepare()
    rows = []
    for n in SIZES:
        res = subprocess.run([sys.executable, __file__, "--case", str(surveys[f"field_{n}"])], capture_output=True,
                             text=True, cwd=HERE, timeout=1800)
        if res.returncode != 0:
            rows.append({"survey": f"field_{n}", "error": res.stderr.strip().splitlines()[-1:]})
            continue
        rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
        print(rows[-1], flush=True)
    import os

    load_end = round(os.getloadavg()[0], 2)
    data = {"benchmark": "stitch_pairs", "machine": m, "load_avg_1m_at_end": load_end, "candidates": cand,
            "stitch_pool2": rows, "exponent_wall": _exponent(rows, "seconds"), "exponent_cpu": _exponent(rows, "cpu_s"),
            "total_s": round(time.perf_counter() - t_all, 1)}
    lines = ["# Hybrid stitching: candidate pairs and growth on the field survey", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start and {load_end} at the end "
             "(**shared with other jobs: wall times are pessimistic**; the CPU seconds are less sensitive). "
             "Rerun: `.venv/bin/python benchmarks/stitch_pairs_bench.py`.", "",
             "## Candidate pairs (the field's planned flight, telemetry with its noise)", "",
             "| shots | before: grown footprints | per frame | now: overlap, best per side | per frame |",
             "|---|---|---|---|---|"]
    for r in cand:
        lines.append(f"| {r['shots']} | {r['pairs_before']} | {r['per_frame_before']} | {r['pairs']} | {r['per_frame']} |")
    lines += ["", "## `run_stitch` (hybrid), pool of 2 workers, cached field surveys", "",
              "| survey | frames | placed | accepted pairs | wall (s) | CPU (s) | CPU s / frame | frames/s |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['survey']} | failed: {r['error']} | | | | | | |")
            continue
        lines.append(f"| {r['survey']} | {r['frames']} | {r['placed']} | {r['accepted_pairs']} | {r['seconds']} | "
                     f"{r['cpu_s']} | {r['cpu_s_per_frame']} | {r['frames_per_s']} |")
    lines += ["", f"Growth exponent b of time ~ frames^b (1 = linear), 24 -> 96 shots: wall {data['exponent_wall']}, "
              f"CPU {data['exponent_cpu']}.", ""]
    write_results("stitch_pairs", data, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--case":
        print(json.dumps(stitch_case(sys.argv[2])))
    else:
        main()
