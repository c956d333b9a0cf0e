"""Issue 14 benchmark: the drive in a moving world, D* Lite vs A*, UAV motion detection, cycle time.

Writes benchmarks/results/dynamic_{lab,scene1}.{json,md} (seeded trials: reactive drive against
today's global-path-only drive on the same worlds, with the D* Lite / A* repair timings),
dynamic_motion.{json,md} (moving objects from two UAV frames) and dynamic_cycle.{json,md} (the
reactive control cycle at lab scale as the drive runs it, one core, warm and the first cycle).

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
from heteronav.vehicles.dynamic_bench import (  # noqa: E402
    DEFAULT_MOVERS, bench_dynamic, drive_base, drive_configs, dynamic_markdown, trial_world,
)
from heteronav.vehicles.dynamic_drive import drive_dynamic  # noqa: E402


def trials(n: int, scenes, seed: int, workers: int, edges: str | None, suffix: str = "", movers=None,
           mover_speed: str | None = None) -> None:
    for name in scenes:
        t0 = time.perf_counter()
        def report(done, total, _what, t0=t0, name=name):
            if done % 20 == 0:
                print(f"{name}: {done}/{total} trials, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)

        kw = ({} if movers is None else {"movers": movers}) | {"mover_speed": mover_speed}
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


def cycle(drives: int = 3, seed: int = 3) -> None:
    """Time the reactive control cycle as the drive runs it (lab, 5 movers, one core).

    Each cycle of :func:`drive_dynamic` is timed inside the drive (``DriveResult.cycle_s``: the
    UAV reports, the depth frame, the costmap, the unknown-cell guard, the D* Lite repair, the
    path-ahead check and the tracker or the DWA with the drive's guard, reverse check, footprint
    and scene bounds), over ``drives`` seeded lab drives with 5 movers and 2 unseen boxes. The first
    cycle of the first drive in this process is reported apart (cold: numba's code loaded from its
    cache, first touches); the warm figures skip the first drive's first 10 cycles.
    """
    if int(drives) < 1:
        raise SystemExit(f"drives: expected at least 1, got {drives}")
    scene = load_scene("lab")
    base = drive_base(scene)
    reactive, _ = drive_configs(base, snapshots=0)
    runs, cpu_s = [], 0.0
    for i in range(int(drives)):
        w_seed, d_seed = np.random.SeedSequence([int(seed), 5, i]).spawn(2)
        world = trial_world(base, 5, 2, np.random.default_rng(w_seed))
        c0 = time.process_time()
        r = drive_dynamic(world, reactive, np.random.default_rng(d_seed))
        cpu_s += time.process_time() - c0
        runs.append((r.cycle_s, r.status.value, np.asarray(r.mode)))
    # The process's CPU time per cycle (the whole drive: also the physics and the truth checks
    # between cycles, so an upper bound on the cycle's), which a loaded machine does not inflate.
    cpu_per_cycle = cpu_s / sum(len(c) for c, _, _ in runs)
    first = float(runs[0][0][0])
    warm = np.concatenate([runs[0][0][10:]] + [c for c, _, _ in runs[1:]])
    modes = np.concatenate([m for _, _, m in runs])
    share = {m: float(np.mean(modes == m)) for m in ("track", "dwa", "turn", "back", "stop")}
    med, p95 = float(np.median(warm)), float(np.percentile(warm, 95))
    doc = {"machine": machine(), "scene": "lab", "movers": 5, "drives": int(drives), "seed": int(seed),
           "first_call_s": first, "cpu_per_cycle_s": cpu_per_cycle, "median_s": med, "p95_s": p95, "rate_hz": 1.0 / med, "cycles": int(warm.size),
           "statuses": [st for _, st, _ in runs], "mode_share": share}
    md = "\n".join([
        "# Reactive control cycle at lab scale (one core, as the drive runs it)", "",
        f"{drives} seeded lab drives with 5 movers and 2 unseen boxes (seed {seed}); every cycle timed inside "
        "`drive_dynamic` (UAV reports, depth frame, costmap, unknown-cell guard, D* Lite repair, path-ahead "
        "check, tracker or DWA with the drive's guard and reverse check); warm = all cycles but the first "
        "drive's first 10.", "",
        "| | |", "|---|---:|",
        f"| median | {1e3 * med:.1f} ms ({1.0 / med:.0f} Hz) |",
        f"| 95th percentile | {1e3 * p95:.1f} ms |",
        f"| cycles | {warm.size} |",
        f"| first cycle (cold) | {1e3 * first:.1f} ms |",
        f"| CPU time per cycle (the drives' process CPU time over their cycles: an upper bound, "
        f"not inflated by the load) | {1e3 * cpu_per_cycle:.1f} ms ({1.0 / cpu_per_cycle:.0f} Hz) |", "",
        "Modes over the drives' cycles: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in share.items()) + ".",
        f"Target: >= 20 Hz. Timed on a shared machine (load {doc['machine']['load_avg_1m_at_start']} at the start).",
        ""])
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
    ap.add_argument("--mover-speed", default=None, choices=("walking", "kind"),
                    help="walking (every mover, the scenes' default and the issue's setting) or kind (vehicles "
                         "at their own speed; written to dynamic_{scene}_kindspeed*)")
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
        if a.mover_speed == "kind":
            suffix += "_kindspeed"
        trials(a.trials, a.scenes.split(","), a.seed, a.workers, a.edges, suffix, movers, a.mover_speed)


if __name__ == "__main__":
    main()
