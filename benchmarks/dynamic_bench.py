"""Issue 14 benchmark: the drive in a moving world, D* Lite vs A*, UAV motion detection, cycle time.

Writes benchmarks/results/dynamic_{lab,scene1}.{json,md} (seeded trials: reactive drive against
today's global-path-only drive on the same worlds, with the D* Lite / A* repair timings),
dynamic_motion.{json,md} (moving objects from two UAV frames) and dynamic_cycle.{json,md} (the
local planner's cycle at lab scale, one core, warm after a warm-up, and the first call).

``--trials`` per mover count (default 100, as the issue asks), in ``--workers`` forked processes
(default 2); ``--edges reflect`` reruns the trials with movers bouncing off the scene's edges
(written to dynamic_{scene}_reflect.*). Measure only on a quiet machine; figures are wall times.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the cycle target says

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from _common import machine, write_results  # noqa: E402
from heteronav.perception.motion_eval import evaluate_motion  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.depth_sensor import frame_points, render_depth  # noqa: E402
from heteronav.vehicles.costmap import LocalCostmap  # noqa: E402
from heteronav.vehicles.dynamic_bench import (  # noqa: E402
    DEFAULT_MOVERS, bench_dynamic, drive_base, drive_configs, dynamic_markdown, trial_world,
)
from heteronav.vehicles.local_planner import DwaParams, MoverPrediction, dwa_command  # noqa: E402


def trials(n: int, scenes, seed: int, workers: int, edges: str | None, suffix: str = "", movers=None) -> None:
    for name in scenes:
        t0 = time.perf_counter()
        def report(done, total, _what, t0=t0, name=name):
            if done % 20 == 0:
                print(f"{name}: {done}/{total} trials, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)

        kw = {} if movers is None else {"movers": movers}
        doc = bench_dynamic(load_scene(name), n, seed=seed, workers=workers, edges=edges, progress=report, **kw)
        doc["wall_s"] = time.perf_counter() - t0
        doc["machine"] = machine()
        per = doc["wall_s"] * workers / (n * len(doc["settings"]))
        md = dynamic_markdown(doc) + (
            f"\nMovers at the scene's edge: {doc['mover_edges']}"
            f"{' (each one that leaves is replaced by a new one entering at the edge, so the count in the scene stays constant)' if doc.get('mover_respawn') else ''}"
            f". Wall time {doc['wall_s']:.0f} s with {workers} "
            f"worker process(es), {per:.2f} s of one core per trial (reactive drive + baseline), on a shared, "
            f"loaded machine (load {doc['machine']['load_avg_1m_at_start']} at the start); the repair and cycle "
            f"timings share the cores with the other worker. Rerun on a quiet one.\n")
        write_results(f"dynamic_{name}{suffix}", doc, md)
        print(md, flush=True)


def motion(pairs: int, seed: int) -> None:
    rows = []
    for name in ("lab", "scene1"):
        t0 = time.perf_counter()
        r = evaluate_motion(load_scene(name), n_pairs=pairs, n_movers=4, rng=seed)
        r["wall_s"] = time.perf_counter() - t0
        rows.append(r)
    doc = {"machine": machine(), "scenes": rows, "target": {"recall": 0.9, "velocity_rel_error": 0.2}}
    lines = ["# Moving objects from two UAV frames", "",
             "Ego-motion homography from the images (LK + RANSAC), residual Farneback flow for the components "
             "(at least a 10 px disc's area), LK on their corners checked forward-backward, the densest "
             "displacement cluster per motion; half-resolution scene camera, frames 0.2 s apart at survey "
             f"altitude and speed; {pairs} pairs x 4 movers per scene (rng {seed}; the detector was developed on "
             "rng 7); components with too few trackable corners: the patch matched by normalised cross-correlation.",
             "",
             "| scene | pairs | movers (> 10 px) | width [px] | recall | false detections | "
             "velocity error median | p90 | max |", "|---|---:|---:|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['pairs']} | {r['movers']} | {r['width_px'][0]:.0f}-{r['width_px'][1]:.0f} | "
                     f"{r['recall']:.2f} | {r['false_detections']} | {100 * r['velocity_rel_error_median']:.0f} % | "
                     f"{100 * r['velocity_rel_error_p90']:.0f} % | {100 * r['velocity_rel_error_max']:.0f} % |")
    lines += ["", "Targets: recall >= 0.9 for movers wider than 10 px, ground velocity error <= 20 %.",
              "Timed on a shared, loaded machine.", ""]
    md = "\n".join(lines)
    write_results("dynamic_motion", doc, md)
    print(md, flush=True)


def cycle(repeats: int = 200) -> None:
    """Time the parts of one reactive cycle at lab scale with 5 movers, on one core."""
    scene = load_scene("lab")
    base = drive_base(scene)
    reactive, _ = drive_configs(base)
    world = trial_world(base, 5, 2, np.random.default_rng(3))
    g = world.grid
    sensor = reactive.sensor
    pose = np.array([*world.start_pose[:2], world.start_pose[2]])
    t = 1.0
    mxy = np.array([m.position(t) for m in world.movers])
    mr = np.array([m.radius_m for m in world.movers])
    mh = np.array([m.height_m for m in world.movers])
    mv = np.array([m.velocity(t) for m in world.movers])
    r = world.robot_radius_m
    cm = LocalCostmap(g, world.map_ground_m, world.map_blocked, 2 * sensor.max_range_m + 4 * r, r, 3 * g.resolution_m,
                      g.resolution_m)
    dwa = DwaParams.for_robot(base.speed_m_s, r)
    pred = MoverPrediction(mxy, mv, mr, t)
    carrot = base.path_xy[min(40, len(base.path_xy) - 1)]

    def one():
        f = render_depth(sensor, pose, g, world.true_height_m, mxy, mr, mh, 0, t)
        cm.recentre(pose[:2])
        cm.update(*frame_points(sensor, f), f.origin_m[:2])
        return dwa_command(pose, 0.2, 0.0, 0.1, carrot, base.path_xy[:80], cm.clearance_at, pred, t, r, dwa)

    t0 = time.perf_counter()
    one()
    first = time.perf_counter() - t0
    for _ in range(10):
        one()
    parts = {"depth": [], "costmap": [], "dwa": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        f = render_depth(sensor, pose, g, world.true_height_m, mxy, mr, mh, 0, t)
        t1 = time.perf_counter()
        cm.recentre(pose[:2])
        cm.update(*frame_points(sensor, f), f.origin_m[:2])
        _ = cm.distance_m
        t2 = time.perf_counter()
        dwa_command(pose, 0.2, 0.0, 0.1, carrot, base.path_xy[:80], cm.clearance_at, pred, t, r, dwa)
        t3 = time.perf_counter()
        parts["depth"].append(t1 - t0)
        parts["costmap"].append(t2 - t1)
        parts["dwa"].append(t3 - t2)
        cm._dist = None  # recompute the distance layer each cycle, as the drive does
    med = {k: float(np.median(v)) for k, v in parts.items()}
    total = sum(med.values())
    doc = {"machine": machine(), "scene": "lab", "movers": 5, "repeats": repeats, "first_call_s": first,
           "median_s": med, "sum_of_medians_s": total, "rate_hz": 1.0 / total,
           "dwa_samples": dwa.n_v * dwa.n_omega, "dwa_steps": dwa.n_steps,
           "depth_px": [sensor.width_px, sensor.height_px]}
    md = "\n".join([
        "# Local planner cycle at lab scale (one core)", "",
        f"Depth frame {sensor.width_px} x {sensor.height_px}, rolling costmap {cm.n} x {cm.n} cells, DWA "
        f"{dwa.n_v} x {dwa.n_omega} arcs x {dwa.n_steps} instants ({dwa.mover_horizon:.0f} s against 5 predicted "
        f"movers, standing at the arc's end after {dwa.horizon_s:.0f} s); median of "
        f"{repeats} warm cycles after 10 warm-up cycles.", "",
        "| part | median [ms] |", "|---|---:|",
        *[f"| {k} | {1e3 * v:.2f} |" for k, v in med.items()],
        f"| **cycle** | **{1e3 * total:.2f}** ({1.0 / total:.0f} Hz) |", "",
        f"First call in this process (numba functions loaded from the on-disk cache or compiled): {first:.3f} s.",
        "Target: >= 20 Hz. Timed on a shared, loaded machine.", ""])
    write_results("dynamic_cycle", doc, md)
    print(md, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--pairs", type=int, default=16)
    ap.add_argument("--motion-seed", type=int, default=11,
                    help="rng of the motion pairs (7 was used to develop the detector)")
    ap.add_argument("--parts", default="cycle,motion,trials")
    ap.add_argument("--scenes", default="lab,scene1")
    ap.add_argument("--seed", type=int, default=7,
                    help="trial seeds (0 gave the first session's figures, 7 the second's; 100 and 200, then "
                         "99, 101, 202 and 303 were used to diagnose)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--edges", default=None, help="movers at the scene's edge: leave (the scenes' default) or reflect")
    ap.add_argument("--movers", default=None,
                    help="comma-separated mover counts (default 0,2,5,10); other than the default, the results "
                         "are written to dynamic_{scene}_movers{K1-K2..}.*")
    a = ap.parse_args()
    parts = a.parts.split(",")
    if "cycle" in parts:
        cycle()
    if "motion" in parts:
        motion(a.pairs, a.motion_seed)
    if "trials" in parts:
        try:
            movers = None if a.movers is None else [int(k) for k in a.movers.split(",")]
        except ValueError:
            raise SystemExit(f"error: --movers: expected comma-separated whole numbers, got {a.movers!r}") from None
        suffix = "" if a.edges in (None, "leave") else f"_{a.edges}"
        if movers is not None and movers != list(DEFAULT_MOVERS):
            suffix += "_movers" + "-".join(str(k) for k in movers)
        trials(a.trials, a.scenes.split(","), a.seed, a.workers, a.edges, suffix, movers)


if __name__ == "__main__":
    main()
