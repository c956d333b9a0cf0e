"""DEM planning benchmark: every planner on a 4000 x 4000 DEM, through ``run_plan_dem`` (issue 17).

The DEM is matplotlib's Jacksboro fault sample (a real USGS-derived 3-arc-second grid, read from the
installed package), reprojected to UTM and resampled bilinearly to 4000 x 4000 cells (about 8 m),
written as a GeoTIFF in EPSG:32616. Each planner runs through the same stage as
``heteronav plan --dem`` (read, hazard layers, plan, validate, write path.json, GeoJSON and the
overlay), timed end to end and for the planner alone. The numba cold start is measured separately
on the real 438 x 416 DEM first, so the 4000 x 4000 times are warm. A planner that does not apply
says why in the table.

Usage: python benchmarks/dem_plan_bench.py [--quick]   (--quick: 1000 x 1000)
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import machine, write_results
from scipy import ndimage

#: (planner, options): each planner with its defaults, then the sampling and DP planners with budgets
#: scaled to the map (their defaults are sized for the 100-200 cell scene maps).
RUNS = (("dijkstra", {}), ("astar", {}), ("thetastar", {}), ("visibility", {}),
        ("prm", {"rng": 0}), ("prm", {"rng": 0, "n_samples": 20000}),
        ("rrtstar", {"rng": 0}), ("rrtstar", {"rng": 0, "n_iterations": 20000, "step_cells": 60.0}),
        ("dp", {}), ("dp", {"block_cells": 4}), ("image", {}))


def make_dems(folder: Path, size: int):
    import matplotlib.cbook as cbook
    import rasterio
    from rasterio.transform import from_origin

    from heteronav.io.dem import read_dem

    d = np.load(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False))
    z = d["elevation"].astype(np.float32)
    small = folder / "jacksboro.tif"
    with rasterio.open(small, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1, dtype="float32",
                       crs="EPSG:4326", transform=from_origin(float(d["xmin"]), float(d["ymin"]),
                                                              float(d["dx"]), float(d["dy"]))) as ds:
        ds.write(z, 1)
    dem = read_dem(small)
    known = np.isfinite(dem.elevation)
    # Crop to a box with data everywhere (the reprojection leaves NaN wedges at the edges): trim
    # the edge with the most missing cells until none is left.
    r0, r1, c0, c1 = 0, known.shape[0], 0, known.shape[1]
    while not known[r0:r1, c0:c1].all():
        k = known[r0:r1, c0:c1]
        miss = [(~k[0]).sum(), (~k[-1]).sum(), (~k[:, 0]).sum(), (~k[:, -1]).sum()]
        edge = int(np.argmax(miss))
        r0, r1, c0, c1 = r0 + (edge == 0), r1 - (edge == 1), c0 + (edge == 2), c1 - (edge == 3)
    rows, cols = np.arange(r0, r1), np.arange(c0, c1)
    zc = dem.elevation[r0:r1, c0:c1]
    big = ndimage.zoom(zc, (size / zc.shape[0], size / zc.shape[1]), order=1).astype(np.float32)[:size, :size]
    res = dem.grid.resolution_m * zc.shape[1] / size
    x0, y0 = dem.grid.cell_to_world(np.array([[rows[0], cols[0]]], float))[0]
    large = folder / f"jacksboro_{size}.tif"
    with rasterio.open(large, "w", driver="GTiff", height=size, width=size, count=1, dtype="float32",
                       crs="EPSG:32616", transform=from_origin(x0 - 0.5 * dem.grid.resolution_m,
                                                               y0 + 0.5 * dem.grid.resolution_m, res, res)) as ds:
        ds.write(big, 1)
    return small, large


def endpoints(path: Path):
    from heteronav.io.dem import read_dem
    from heteronav.mapping.dem_stage import dem_hazard_rules, terrain_from_dem

    dem = read_dem(path)
    tm = terrain_from_dem(dem, dem_hazard_rules(dem.grid.resolution_m))
    lab, _ = ndimage.label(~tm.blocked)
    big = lab == np.argmax(np.bincount(lab.ravel())[1:]) + 1
    b = 8
    h, w = (s // b * b for s in big.shape)
    blocks = big[:h, :w].reshape(h // b, b, w // b, b).all(axis=(1, 3))
    br, bc = np.nonzero(blocks)
    i, j = np.argmin(br + bc), np.argmax(br + bc)
    return ((int(br[i] * b + b // 2), int(bc[i] * b + b // 2)), (int(br[j] * b + b // 2), int(bc[j] * b + b // 2)),
            float(tm.hazard.mean()), float(big.mean()))


def run_one(dem_path, planner, options, s, g, out):
    from heteronav.errors import InputError
    from heteronav.planning.stages import run_plan_dem

    t0 = time.perf_counter()
    try:
        res = run_plan_dem(dem_path, s, g, planner, out, options=options)
    except InputError as exc:
        return {"planner": planner, "applies": False, "why_not": str(exc), "total_s": time.perf_counter() - t0}
    total = time.perf_counter() - t0
    doc = json.loads((Path(out) / "path.json").read_text())
    row = {"planner": planner, "applies": True, "found": doc["found"], "total_s": total, "plan_s": doc["time_s"],
           "valid": doc.get("validation", {}).get("valid"), "length_m": doc.get("length_m"),
           "fallback": doc["parameters"].get("fallback"), "options": options,
           "stage_timings_s": res.summary["stage_timings_s"]}
    if not doc["found"]:
        row["why_not"] = f"{doc['reason']}: {doc['detail']}"
    return row


def main(quick: bool = False) -> int:
    info = machine()
    size = 1000 if quick else 4000
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        small, large = make_dems(tmp, size)
        s0, g0, _, _ = endpoints(small)
        cold = [dict(run_one(small, p, o, s0, g0, tmp / f"cold_{i}"), map="438x416 real")
                for i, (p, o) in enumerate(RUNS) if not o or o == {"rng": 0}]
        s, g, hazard, component = endpoints(large)
        rows = []
        for i, (p, o) in enumerate(RUNS):
            r = run_one(large, p, o, s, g, tmp / f"run_{i}")
            rows.append(r)
            print(f"{p:10s} {r.get('found')} total {r['total_s']:.2f} s plan {r.get('plan_s') or 0:.2f} s "
                  f"valid {r.get('valid')} {r.get('why_not', '')}", flush=True)
    data = {"machine": info, "grid": [size, size], "start": s, "goal": g, "hazard_fraction": hazard,
            "start_component_fraction": component, "cold_first_calls_real_dem": cold, "planners": rows}

    def f(v, spec=".2f"):
        return "-" if v is None else format(v, spec)

    md = [f"# Planning on a {size} x {size} DEM\n",
          "Jacksboro fault DEM (matplotlib sample data, USGS-derived, 3 arc-seconds), reprojected to UTM 16N "
          f"and resampled to {size} x {size} cells; default DEM hazard rules (20 deg slope); "
          f"{100 * hazard:.1f} % hazard; start {s}, goal {g} (opposite corners of the largest free region). "
          "`total` = the whole `plan --dem` stage (read, layers, plan, validate, write files incl. the "
          "overlay PNG), split into its parts; `plan` = the planner alone, warm (numba compiled on the real DEM first). "
          f"Measured on a loaded shared machine ({info['cpus']} CPUs, load {info['load_avg_1m_at_start']}): "
          "rerun on a quiet one for final figures.\n",
          "| planner | found | valid | plan (s) | total (s) | read / layers / validate / write (s) | length (km) | note |",
          "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        st = r.get("stage_timings_s") or {}
        parts = " / ".join(f(st.get(k)) for k in ("read_s", "layers_s", "validate_s", "write_s")) if st else "-"
        note = r.get("why_not") or (f"fell back to {r['fallback']}" if r.get("fallback") else "")
        if r.get("options"):
            note = (note + "; " if note else "") + "options " + ", ".join(f"{k}={v}" for k, v in r["options"].items())
        md.append(f"| {r['planner']} | {r.get('found', '-')} | {r.get('valid', '-')} | {f(r.get('plan_s'))} | "
                  f"{f(r['total_s'])} | {parts} | {f(None if r.get('length_m') is None else r['length_m'] / 1000, '.2f')} "
                  f"| {note} |")
    md += ["", "First calls in the process, on the real 438 x 416 DEM (numba compiles here unless its on-disk "
           "cache already holds the code, so these are an upper bound of the warm-up, not always a compile):", "",
           "| planner | found | plan (s) | total (s) |", "|---|---|---|---|"]
    for r in cold:
        md.append(f"| {r['planner']} | {r.get('found', '-')} | {f(r.get('plan_s'))} | {f(r['total_s'])} |")
    write_results("dem_plan" + ("_quick" if quick else ""), data, "\n".join(md) + "\n")
    bad = [r["planner"] for r in rows if r["applies"] and r.get("found") and not r.get("valid")]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main("--quick" in sys.argv))
