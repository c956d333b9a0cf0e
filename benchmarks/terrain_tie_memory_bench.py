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

import json
import time
import tracemalloc
from pathlib import Path

import numpy as np

from _common import machine, write_results

CACHE = Path(__file__).resolve().parent.parent / "out" / "scale_growth"
TRUTH_RES_M = 0.05
#: Each run's tie (offsets, tilts, shifts) is saved here; ``--tag reference`` saves the reference's.
SAVED = CACHE.parent / "terrain_tie"
TAG = "current"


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
    SAVED.mkdir(parents=True, exist_ok=True)
    ref = SAVED / f"{scene}_reference.npz"
    arrays = {"offset": tie.offset_m, "slope": tie.slope_xy, "shift": tie.shift_xy}
    np.savez(SAVED / f"{scene}_{TAG}.npz", **arrays)
    diff = None
    if ref.is_file() and TAG != "reference":  # the same tie solved by the reference code (see main)
        with np.load(ref) as z:
            diff = {k: float(np.max(np.abs(arrays[k] - z[k]))) for k in arrays}
    return {"scene": scene, "pairs": len(pts), "observations": int(sum(len(p) for p in pts)),
            "max_abs_diff_vs_reference": diff,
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
    if TAG == "reference":  # kept for the later runs' table, not a result of its own
        SAVED.mkdir(parents=True, exist_ok=True)
        (SAVED / "reference_rows.json").write_text(json.dumps({"machine": m, "cases": rows}))
        print(rows)
        return
    ref_file = SAVED / "reference_rows.json"
    ref = {r["scene"]: r for r in json.loads(ref_file.read_text())["cases"]} if ref_file.is_file() else {}
    lines = ["# The terrain tie's memory against the number of pairs", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start (memory does not depend "
             "on the load; the seconds are pessimistic). Rerun: `.venv/bin/python benchmarks/terrain_tie_memory_bench.py` "
             "(first with `--tag reference` on the code to compare with, for the *before* columns).",
             "", "`tie_pairs` with horizontal shifts (as `terrain_from_rig_pairs` calls it) on tie summaries built "
             "from each pair's footprint on the true surface, with the telemetry's stated errors; peak = "
             "tracemalloc's during the tie. *Before*: the reference run (the whole sparse Jacobian, 10 entries "
             "an equation, and its products); *now*: the normal equations summed per block of equations "
             "(`terrain_build._tie_normal`). Difference: the largest absolute difference of the two runs' "
             "offsets [m], tilts [m/m] and shifts [m].", "",
             "| scene | pairs | tie observations | links | peak before (MB) | peak now (MB) | seconds before | seconds now "
             "| max diff offset / tilt / shift |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        b = ref.get(r["scene"], {})
        d = r.get("max_abs_diff_vs_reference")
        dd = "n/a" if not d else f"{d['offset']:.1e} m / {d['slope']:.1e} / {d['shift']:.1e} m"
        lines.append(f"| {r['scene']} | {r['pairs']} | {r['observations']} | {r['links']} | {b.get('peak_mb', 'n/a')} | "
                     f"{r['peak_mb']} | {b.get('seconds', 'n/a')} | {r['seconds']} | {dd} |")
    if len(rows) == 2:
        lines += ["", f"Growth field -> field4: pairs {rows[1]['pairs'] / rows[0]['pairs']:.2f}x, "
                  f"peak {rows[1]['peak_mb'] / rows[0]['peak_mb']:.2f}x"
                  + (f" (before: {ref['field4']['peak_mb'] / ref['field']['peak_mb']:.2f}x)"
                     if "field" in ref and "field4" in ref else "") + "."]
    write_results("terrain_tie_memory", {"benchmark": "terrain_tie_memory", "machine": m, "cases": rows,
                                         "reference": list(ref.values())},
                  "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("scenes", nargs="?", default="field,field4")
    ap.add_argument("--tag", default="current", help="'reference': save this run's tie as the one later runs are "
                    "compared with (run it on the code before a change)")
    a = ap.parse_args()
    TAG = a.tag
    main(a.scenes.split(","))
