"""Peak memory of the terrain's map layers against the grid's size (the calling process's part of
``heteronav terrain``, which grows with the survey's area).

A synthetic fused grid (a smooth surface, pits, boxes, a tenth of the cells unknown in patches) of
the field's map size (1664 x 1660 cells, 2.8 M) and of field4's (2x the side, 11 M), each in a fresh
subprocess: the layers built the way ``terrain_from_rig_pairs`` did before (one point per known
cell through ``build_terrain_from_points``: the points built, sorted and grouped) and now
(``terrain_from_fused`` on the grid, after the same one-point fusion done on the grid). Peak = the
process's largest RSS (``getrusage``) less its RSS before the call, in bytes per cell and MB;
the output map itself (``TerrainMap``'s layers) is given apart.

Run: ``.venv/bin/python benchmarks/terrain_layers_memory_bench.py [--methods grid]`` (about a minute;
``--methods`` measures only those and keeps the other rows of the last results; memory does not
depend on the machine's load). Writes ``results/terrain_layers_memory.json`` and ``.md``.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from _common import RESULTS, machine, write_results

SIZES = {"field": (1664, 1660), "field4": (3328, 3320)}
#: points: one point per known cell through build_terrain_from_points (before); grid_whole: the grid's
#: one-point fusion and terrain_from_fused with terrain_map_from_elevation on the whole grid; grid: the
#: same in bands of BAND_ROWS rows (now)
METHODS = ("points", "grid_whole", "grid")


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def synthetic(shape, rng) -> tuple[np.ndarray, np.ndarray]:
    """(elevation [m], variance [m^2]) float32 (H, W): undulation, pits, boxes, unknown patches."""
    import cv2

    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    z = 0.3 * np.sin(xx / 517.0) * np.cos(yy / 433.0) + rng.normal(0, 0.01, shape).astype(np.float32)
    for _ in range(int(H * W / 550_000)):  # the field's density of pits and boxes per cell
        r, c = rng.integers(0, H), rng.integers(0, W)
        cv2.circle(z, (int(c), int(r)), int(rng.integers(25, 50)), float(-rng.uniform(0.6, 1.2)), -1)
        r, c = rng.integers(0, H - 60), rng.integers(0, W - 60)
        z[r:r + int(rng.integers(15, 50)), c:c + int(rng.integers(15, 50))] += rng.uniform(0.8, 2.5)
    unknown = cv2.dilate((rng.random(shape) < 0.004).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    z = z.astype(np.float32)
    z[unknown] = np.nan
    var = np.where(unknown, np.nan, rng.uniform(1e-5, 1e-3, shape)).astype(np.float32)
    return z, var


def run_case(scene: str, method: str) -> dict:
    from dataclasses import replace

    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.terrain_build import TerrainBuildConfig, build_terrain_from_points, terrain_from_fused
    from heteronav.mapping.terrain_stream import _one_point_fusion

    shape = SIZES[scene]
    grid = GridSpec(shape, 0.0584, (0.0, shape[0] * 0.0584))
    elev, var = synthetic(shape, np.random.default_rng(5))
    cfg = replace(TerrainBuildConfig(ground_window_m=24.0, fill_holes_cells=2), min_points=1)
    base = _rss_mb()
    t0 = time.perf_counter()
    if method == "points":  # what terrain_from_rig_pairs did
        known = np.isfinite(elev)
        rc = np.argwhere(known)
        one = np.c_[grid.cell_to_world(rc.astype(float)), elev[known].astype(float)]
        v = var[known].astype(float)
        del rc, known
        tm = build_terrain_from_points([one], [v], grid, None, cfg)
        del one, v
    else:
        tm = terrain_from_fused(*_one_point_fusion(elev, var), grid, None, cfg,
                                band_rows=shape[0] if method == "grid_whole" else None,
                                overwrite=method == "grid")  # as terrain_from_rig_pairs calls it
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out_mb = sum(a.nbytes for a in (tm.elevation, tm.slope_rad, tm.step_m, tm.roughness_m, tm.hazard, tm.unknown,
                                    tm.cost, tm.variance_m2) if a is not None) / 2**20
    cells = shape[0] * shape[1]
    return {"scene": scene, "method": method, "cells": cells, "peak_above_start_mb": round(peak - base, 1),
            "bytes_per_cell": round((peak - base) * 2**20 / cells, 1), "output_map_mb": round(out_mb, 1),
            "seconds": round(seconds, 2), "hazard_share": round(float(tm.hazard.mean()), 4)}


def main(methods=METHODS) -> None:
    """Measure ``methods``; the other methods' rows are kept from the last results (marked so)."""
    m = machine()
    rows = []
    last = RESULTS / "terrain_layers_memory.json"
    earlier = {(r["scene"], r["method"]): r for r in json.loads(last.read_text())["cases"]} if last.is_file() else {}
    for scene in SIZES:
        for method in METHODS:
            if method not in methods and (scene, method) in earlier:
                rows.append(dict(earlier[(scene, method)], earlier_run=True))
                continue
            res = subprocess.run([sys.executable, __file__, "--case", scene, method], capture_output=True, text=True,
                                 cwd=Path(__file__).parent, timeout=1200)
            if res.returncode != 0:
                raise SystemExit(res.stderr.strip().splitlines()[-1:])
            rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
            print(rows[-1], flush=True)
    same = all(r["hazard_share"] == rows[0 if r["scene"] == "field" else len(METHODS)]["hazard_share"] for r in rows)
    lines = ["# The terrain's map layers: peak memory against the grid", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start (memory does not depend on "
             "the load; the seconds do: pessimistic on a shared machine). Rerun: "
             "`.venv/bin/python benchmarks/terrain_layers_memory_bench.py`.", "",
             "A synthetic fused grid of the field's map size and of field4's (twice the side), the layers built "
             "from one point per known cell (`points`: `build_terrain_from_points`, what `terrain_from_rig_pairs` "
             "did), from the grid with `terrain_map_from_elevation` on the whole grid (`grid_whole`) and in bands "
             "of 512 rows with their halo (`grid`: `terrain_from_fused`, now). Peak = the process's largest RSS less its RSS before "
             "the call; the output map (its layers) is part of it.", "",
             "| grid | cells | layers from | peak above start (MB) | bytes a cell | output map (MB) | seconds |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['cells']} | {r['method']}{' (earlier run)' if r.get('earlier_run') else ''} | "
                     f"{r['peak_above_start_mb']} | "
                     f"{r['bytes_per_cell']} | {r['output_map_mb']} | {r['seconds']} |")
    lines += ["", f"Both give the same hazard share on each grid: {same}."]
    write_results("terrain_layers_memory", {"benchmark": "terrain_layers_memory", "machine": m, "cases": rows},
                  "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--case":
        print(json.dumps(run_case(sys.argv[2], sys.argv[3])))
    else:
        main(sys.argv[2].split(",") if len(sys.argv) == 3 and sys.argv[1] == "--methods" else METHODS)
