"""Issue 14: moving objects seen from the UAV, on rendered frame pairs of lab and scene1.

Writes benchmarks/results/dynamic_motion.{json,md}: for each scene, ``--pairs`` pairs with 4
movers each (the scene's persons and vehicles at its scale, frames 0.2 s apart at survey altitude
and speed, the half-resolution scene camera), drawn from rng 11 (the draw the earlier reports
used) and from ``--fresh`` (default 2027 and 31, not used while the detector was changed), scored against
the truth by :func:`heteronav.perception.motion_eval.evaluate_motion`: recall over movers wider
than 10 px, false detections, ground-velocity error, and every miss. The detector was developed on
rng 7 (first sessions) and on rngs 7 and 11 (fifth session). Takes about two minutes.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cv2  # noqa: E402

cv2.setNumThreads(1)

from _common import machine, write_results  # noqa: E402
from heteronav.perception.motion_eval import MERGE_RADII, evaluate_motion  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=11, help="the earlier reports' draw")
    ap.add_argument("--fresh", type=int, nargs="+", default=[2027, 31],
                    help="draws not used to develop the detector")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    mach = machine()
    rows = []
    for seed, role in [(args.seed, "reported before")] + [(f, "fresh") for f in args.fresh]:
        for name in ("lab", "scene1"):
            t0 = time.perf_counter()
            r = evaluate_motion(load_scene(name), n_pairs=args.pairs, n_movers=4, rng=seed)
            r["wall_s"] = time.perf_counter() - t0
            r["rng"] = seed
            r["draw"] = role
            rows.append(r)
    doc = {"machine": mach, "scenes": [r for r in rows if r["rng"] == args.seed],
           "fresh": [r for r in rows if r["rng"] in args.fresh],
           "target": {"recall": 0.9, "velocity_rel_error": 0.2}}
    md = markdown(rows, args.pairs, mach)
    print(md)
    if not args.no_write:
        write_results("dynamic_motion", doc, md)
    return 0


def markdown(rows, pairs: int, mach: dict) -> str:
    lines = ["# Moving objects from two UAV frames", "",
             "Ego-motion homography from the images (LK + RANSAC); components where Farneback's residual flow "
             "and the registered frames' difference agree (at least a 10 px disc's area); per component, the "
             "motions of its LK corner tracks (checked forward-backward, densest displacement clusters) and then "
             "the motions that explain its changed pixels those do not (shift matching); speeds above 1.5 x the "
             f"fastest kind dropped; detections closer than {MERGE_RADII} person radii merged (the largest kept). "
             f"Half-resolution scene camera, frames 0.2 s apart at survey altitude and speed; {pairs} pairs x 4 "
             "movers per scene and draw.", "",
             "| scene | rng | draw | movers (> 10 px) | width [px] | recall | false detections | "
             "velocity error median | p90 | max | misses (person / vehicle) | wall [s] |",
             "|---|---:|---|---:|---|---:|---:|---:|---:|---:|---|---:|"]
    for r in rows:
        per = sum(m["kind"] == "person" for m in r["misses"])
        veh = sum(m["kind"] == "vehicle" for m in r["misses"])
        lines.append(f"| {r['scene']} | {r['rng']} | {r['draw']} | {r['movers']} | "
                     f"{r['width_px'][0]:.0f}-{r['width_px'][1]:.0f} | {r['recall']:.3f} | {r['false_detections']} | "
                     f"{100 * r['velocity_rel_error_median']:.0f} % | {100 * r['velocity_rel_error_p90']:.0f} % | "
                     f"{100 * r['velocity_rel_error_max']:.0f} % | {per} / {veh} | {r['wall_s']:.0f} |")
    lines += ["", "Targets: recall >= 0.9 for movers wider than 10 px, ground velocity error <= 20 % (read as the "
              "90th percentile). A mover is found when a detection lies within its radius plus 4 ground sampling "
              "distances of it; every other detection is false (pieces of a mover beside the matched one "
              "included).",
              f"Recall and errors do not depend on the load; wall times are from a shared, loaded machine (load "
              f"{mach['load_avg_1m_at_start']} at the start).", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
