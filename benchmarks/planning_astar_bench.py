"""A* speed on 1500 x 1500 maps, side by side with pyastar2d and scikit-image's MCP.

Writes ``benchmarks/results/planning_astar_speed.json`` and ``.md``. After one warm-up call each,
the planners run in turn ``REPEATS`` times per map (interleaved, so that load from other processes
on this shared machine hits them alike); the minimum and the median wall time are reported. The
anchors play by other rules (stated per row); our A* is also run under pyastar2d's rules
(corner cutting, diagonal cost 1) for a like-for-like time.

Run: ``.venv/bin/python benchmarks/planning_astar_bench.py``
"""

from __future__ import annotations

import platform
import statistics
import time
from pathlib import Path

import numpy as np

from heteronav.io.atomic import write_json, write_text
from heteronav.planning import GridMap, plan, validate
from heteronav.planning import anchors as anc

REPEATS = 7
RESULTS = Path(__file__).resolve().parent / "results"


def maps():
    """(name, GridMap, start, goal) for each 1500 x 1500 test map."""
    out = []
    rng = np.random.default_rng(0)
    b = rng.random((1500, 1500)) < 0.25
    b[:3, :3] = b[-3:, -3:] = False
    out.append(("random 25 % obstacles, corner to corner", GridMap.from_blocked(b), (0, 0), (1499, 1499)))
    w = np.zeros((1500, 1500), bool)
    w[100:1400, 700:720] = True
    w[300:320, 200:1300] = True
    out.append(("open map with two long walls", GridMap.from_blocked(w), (50, 50), (1450, 1450)))
    from heteronav.planning.bench import scene_maps
    from heteronav.sim import load_scene

    sm = scene_maps(load_scene("lab"))
    t = sm.terrain
    out.append(("lab scene terrain (inflated by the UGV radius)", t.with_cost(None), t.cell_of(sm.start, "s"),
                t.cell_of(sm.goal, "g")))
    return out


def runners(gmap, s, g):
    """(name, rules, callable returning (cells, length_cells, nodes or None)) for one map."""
    def ours(**opts):
        def run():
            p = plan(gmap, s, g, **opts)
            return p.cells, p.length_cells, p.nodes_expanded, p.time_s
        return run

    out = [("heteronav astar", "8-connected, octile, no corner cutting", ours(planner="astar")),
           ("heteronav astar (pyastar2d rules)", "8-connected, diagonal cost 1, corners cut",
            ours(planner="astar", cut_corners=True, diagonal_cost=1.0)),
           ("heteronav dijkstra", "8-connected, octile, no corner cutting", ours(planner="dijkstra"))]
    for fn in anc.available_anchors(grid_only=True):
        def run(fn=fn):
            r = fn(gmap, s, g)
            return r.cells, r.length_cells, None, r.time_s
        probe = fn(gmap, s, g)
        out.append((probe.name, probe.rules, run))
    return out


def main() -> dict:
    rows = []
    for name, gmap, s, g in maps():
        runs = runners(gmap, s, g)
        times = {n: [] for n, _, _ in runs}
        inner = {n: [] for n, _, _ in runs}
        last = {}
        for n, _, fn in runs:
            fn()  # warm-up
        for _ in range(REPEATS):
            for n, _, fn in runs:
                t0 = time.perf_counter()
                last[n] = fn()
                times[n].append(time.perf_counter() - t0)
                inner[n].append(last[n][3])
        entry = {"map": name, "shape": list(gmap.shape), "start": list(s), "goal": list(g), "results": []}
        for n, rules, _ in runs:
            cells, length, nodes, _ = last[n]
            cut = "corners cut" in rules
            v = validate(cells, gmap, count_corner_touches=not cut) if cells is not None else None
            entry["results"].append({"planner": n, "rules": rules, "min_time_s": min(times[n]),
                                     "median_time_s": statistics.median(times[n]),
                                     "min_search_time_s": min(inner[n]), "length_cells": length,
                                     "nodes_expanded": nodes, "valid_under_its_rules": None if v is None else v.valid})
        rows.append(entry)
    doc = {"benchmark": "astar_speed", "repeats": REPEATS, "machine": f"{platform.machine()}, "
           f"{platform.python_implementation()} {platform.python_version()}", "missing_anchors": anc.missing_anchors(),
           "target": "heteronav astar <= 0.5 s on 1500 x 1500 and no slower than pyastar2d", "maps": rows}
    RESULTS.mkdir(exist_ok=True)
    write_json(RESULTS / "planning_astar_speed.json", doc)
    lines = ["# A* on 1500 x 1500 maps", "", f"Minimum and median of {REPEATS} interleaved runs after a warm-up; "
             f"{doc['machine']}, 2 cores; where other jobs run, the minimum is the better estimate of each "
             "planner's own speed. Every time is of the whole call a user makes: ours is `plan()` (checks, "
             "search, the final line-of-sight check of the path); pyastar2d's includes building its float32 "
             "weight array from the map (about 7 ms on these maps), skimage's its cost array. 'Search only' is each "
             "planner's own timer: ours around the compiled search, the anchors' around their library call.", ""]
    for e in rows:
        lines += [f"## {e['map']}", "", "| planner | rules | min time (s) | median time (s) | min search only (s) | "
                  "length (cells) | valid |", "|---|---|---|---|---|---|---|"]
        for r in e["results"]:
            lines.append(f"| {r['planner']} | {r['rules']} | {r['min_time_s']:.3f} | {r['median_time_s']:.3f} | "
                         f"{r['min_search_time_s']:.3f} | {r['length_cells']:.2f} | {r['valid_under_its_rules']} |")
        lines.append("")
    write_text(RESULTS / "planning_astar_speed.md", "\n".join(lines))
    return doc


if __name__ == "__main__":
    main()
