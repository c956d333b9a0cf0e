"""Peak memory and time of the terrain tie (``tie_pairs`` with the horizontal shifts, as
``terrain_from_rig_pairs`` calls it) against the number of rig pairs: the field's 288 and field4's
1188 (the 4x-area scene).

The pairs' tie summaries (one median height per 6-cell tie cell their points reach) are built from
each pair's telemetry footprint on the scene's true surface (no images, so it runs in seconds):
the cells the left shot's ground footprint covers, at the truth's height plus the pair's offset,
tilt and a horizontal shift (the telemetry's stated sigmas) and 1 cm of noise. The surveys come from
``benchmarks/scale_growth_bench.py``'s cache (``out/scale_growth/<scene>/survey``). Peak: Python's
allocations during the tie (``tracemalloc``: NumPy's and SciPy's arrays). Memory does not depend on
the load; the seconds do.

Run: ``.venv/bin/python benchmarks/terrain_tie_memory_bench.py [field,field4]`` (field: about a minute
on a quiet machine; field4 several). Writes
``results/terrain_tie_memory.json`` and ``.md``.
"""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import numpy as np

from _common import machine, write_results

CACHE = Path(__file__).resolve().parent.parent / "out" / "scale_growth"
TRUTH_RES_M = 0.05


def summaries(scene: str, rng):
    from heteronav.io.survey_folder import ground_footprint, read_survey_folder
    from heteronav.mapping.terrain_stage import _team_info, _telemetry_sigma, _terrain_grid
    from heteronav.mapping.terrain_stream import tie_grid

    folder = CACHE / scene / "survey"
    sf = read_survey_folder(folder, check_overlap=False)
    cam = sf.cameras[0]
    tel = {t.image: t for t in sf.telemetry}
    poses = [tel[p.left_shot].world_from_camera() for p in sf.pairs]
    grid = _terrain_grid({}, poses, cam, None)
    tg = tie_grid(grid)
    truth = np.load(folder / "truth" / "elevation.npy", mmap_mode="r")
    sigma = _telemetry_sigma(_team_info(folder))
    X, Y = [a.ravel() for a in tg.xy_mesh()]
    out, piv = [], []
    from matplotlib.path import Path as Poly

    for q in poses:
        fp = ground_footprint(cam, q)
        inside = Poly(fp).contains_points(np.c_[X, Y])
        xy = np.c_[X[inside], Y[inside]]
        # the truth's grid: 5 cm cells (the field scenes'), row 0 at the north edge
        r = np.clip((truth.shape[0] - 1 - xy[:, 1] / TRUTH_RES_M).astype(int), 0, truth.shape[0] - 1)
        c = np.clip((xy[:, 0] / TRUTH_RES_M).astype(int), 0, truth.shape[1] - 1)
        p0 = np.asarray(q.translation[:2], float)
        z = (np.asarray(truth[r, c], float) + rng.normal(0, sigma.altitude_sigma_m)
             + (xy - p0) @ rng.normal(0, np.tan(np.deg2rad(sigma.attitude_sigma_deg)), 2) + rng.normal(0, 0.01, len(xy)))
        out.append(np.c_[xy + rng.normal(0, sigma.gps_sigma_m, 2), z])
        piv.append(p0)
    return out, np.array(piv), grid, sigma, float(np.median([q.translation[2] for q in poses]))


def run(scene: str) -> dict:
    from heteronav.mapping.terrain_build import tie_config, tie_pairs

    pts, piv, grid, sigma, height = summaries(scene, np.random.default_rng(3))
    cfg = tie_config(sigma, height)
    tracemalloc.start()
    t0 = time.perf_counter()
    tie = tie_pairs(pts, piv, grid, cfg.tie_offset_sigma_m, cfg.tie_slope_sigma, min_points=1,
                    shift_sigma_m=cfg.tie_shift_sigma_m)
    seconds = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"scene": scene, "pairs": len(pts), "observations": int(sum(len(p) for p in pts)),
            "grid_cells": grid.rows * grid.cols, "peak_mb": round(peak / 2**20, 1), "seconds": round(seconds, 2),
            "links": tie.links, "iterations": tie.iterations if hasattr(tie, "iterations") else None}


def main(scenes) -> None:
    m = machine()
    rows = []
    for scene in scenes:
        if not (CACHE / scene / "survey" / "telemetry.csv").is_file():
            print(f"{scene}: no cached survey (run benchmarks/scale_growth_bench.py --stages render first)")
            continue
        rows.append(run(scene))
        print(rows[-1], flush=True)
    lines = ["# The terrain tie's memory against the number of pairs", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start (memory does not depend "
             "on the load; the seconds are pessimistic). Rerun: `.venv/bin/python benchmarks/terrain_tie_memory_bench.py`.",
             "", "`tie_pairs` with horizontal shifts (as `terrain_from_rig_pairs` calls it) on tie summaries built "
             "from each pair's footprint on the true surface, with the telemetry's stated errors; peak = "
             "tracemalloc's during the tie.", "",
             "| scene | pairs | tie observations | peak (MB) | seconds | links |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['pairs']} | {r['observations']} | {r['peak_mb']} | {r['seconds']} | {r['links']} |")
    if len(rows) == 2:
        lines += ["", f"Growth field -> field4: pairs {rows[1]['pairs'] / rows[0]['pairs']:.2f}x, "
                  f"peak {rows[1]['peak_mb'] / rows[0]['peak_mb']:.2f}x."]
    write_results("terrain_tie_memory", {"benchmark": "terrain_tie_memory", "machine": m, "cases": rows},
                  "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    import sys

    main(sys.argv[1].split(",") if len(sys.argv) > 1 else ("field", "field4"))
