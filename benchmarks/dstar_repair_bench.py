"""Issue 14: D* Lite repairs against A* from scratch on the lab's drive grid, replayed.

Two sets of typical changes on the lab drive grid (125 x 125 cells of 2 cm, the dynamic bench's
``drive_base``), each replayed through a fresh planner:

* ``drive``: the repairs of real reactive lab drives (5 movers, 2 unseen boxes), recorded as they
  happen (the start cell and the changed cells of every :meth:`DStarLite.repair` call; the
  recording wraps the drive's planner class in this script, the drive itself is unchanged).
* ``disc``: a standing mover's inflated disc (mover radius + robot radius + a cell) appearing on a
  random point near the global path ahead of the robot and disappearing again, the robot moving a
  cell along the path between changes.

Every repair is timed with the A* the project plans with from scratch (``_gridsearch.grid_search``,
compiled, the same grid, costs and start), both including their path extraction; the costs must be
identical. Three timings per set: **warm** (back to back), **evicted** (a 32 MiB buffer written
between two calls, so both start with cold caches, as in the drive's control loop, where depth
rendering, the costmap and the DWA run between two repairs; then what the drive does just before
each call: for the repair, finding the changed cells with ``np.argwhere`` on the grid, for A*, the
copies of the planner's map and costs it searches), and the **first call** of a fresh process
(numba's cache load) for both. Writes benchmarks/results/dstar_repair.{json,md}.
Takes about a minute.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from _common import machine, write_results  # noqa: E402

SQRT2 = float(np.sqrt(2.0))
_FIRST_CALL = r"""
import time, sys
import numpy as np
t0 = time.perf_counter()
from heteronav.planning.dstar_lite import DStarLite
from heteronav.planning._gridsearch import grid_search
t_imp = time.perf_counter() - t0
free = np.ones((125, 125), bool); free[40:80, 60] = False
cost = np.ones((125, 125))
d = DStarLite(free, (5, 5), (120, 120), cost, h_scale=1.0)
t0 = time.perf_counter(); d.plan(); t_plan = time.perf_counter() - t0
t0 = time.perf_counter(); d.repair(np.array([[50, 61]]), np.array([False])); t_rep = time.perf_counter() - t0
t0 = time.perf_counter()
grid_search(free, cost, True, 5, 5, 120, 120, True, False, 1.0, 1.0, float(np.sqrt(2)))
t_a = time.perf_counter() - t0
print(t_imp, t_plan, t_rep, t_a)
"""


def _setup():
    from heteronav.sim import load_scene
    from heteronav.vehicles.dynamic_bench import drive_base

    base = drive_base(load_scene("lab"))
    w = base.world
    g = w.grid
    res = g.resolution_m
    r = w.robot_radius_m
    free = ndimage.distance_transform_edt(~w.map_blocked) * res > r + res
    X, Y = g.xy_mesh()
    free |= (np.hypot(X - w.start_pose[0], Y - w.start_pose[1]) <= r + res) & ~w.map_blocked
    s = tuple(int(v) for v in g.world_to_index(w.start_pose[None, :2])[0])
    gl = tuple(int(v) for v in g.world_to_index(np.asarray(w.goal_xy)[None])[0])
    free[gl] = free[gl] or not w.map_blocked[gl]
    return base, free, np.asarray(w.map_cost, np.float64), s, gl


def record_drives(base, n: int, seed: int):
    """Run ``n`` reactive lab drives with 5 movers; return per drive the planner's construction
    arguments and its calls [("move", start) | ("repair", cells, passable)]."""
    import heteronav.vehicles.dynamic_drive as dd
    from heteronav.vehicles.dynamic_bench import drive_configs, trial_world

    logs = []

    class Recording(dd.DStarLite):
        def __init__(self, passable, start, goal, cost=None, h_scale=None):
            super().__init__(passable, start, goal, cost, h_scale)
            self.log = {"init": (np.array(passable, bool), start, goal,
                                 None if cost is None else np.array(cost, np.float64), h_scale), "calls": []}
            logs.append(self.log)

        def move_start(self, start):
            self.log["calls"].append(("move", (int(start[0]), int(start[1]))))
            return super().move_start(start)

        def repair(self, cells, passable):
            self.log["calls"].append(("repair", np.array(cells, np.int64), np.array(passable, bool)))
            return super().repair(cells, passable)

    cfg, _ = drive_configs(base, compare_astar=False, snapshots=0)
    orig = dd.DStarLite
    dd.DStarLite = Recording
    try:
        for i in range(n):
            w_seed, d_seed = np.random.SeedSequence([seed, 5, i]).spawn(2)
            world = trial_world(base, 5, 2, np.random.default_rng(w_seed))
            dd.drive_dynamic(world, cfg, np.random.default_rng(d_seed))
    finally:
        dd.DStarLite = orig
    return [lg for lg in logs if any(c[0] == "repair" for c in lg["calls"])]


def disc_changes(free, cost, start, goal, n: int, radius_cells: float, rng):
    """Calls for a fresh planner: the robot walks along the global path; every few cells a disc
    appears at a random point near the path ahead of it, and disappears at the next change."""
    from heteronav.planning._gridsearch import grid_search

    path, _, _ = grid_search(free, cost, True, start[0], start[1], goal[0], goal[1], True, False, 1.0, 1.0, SQRT2)
    H, W = free.shape
    rr, cc = np.mgrid[0:H, 0:W]
    calls = []
    k = 0
    shown = None
    for i in range(n):
        k = min(k + int(rng.integers(1, 4)), len(path) - 30)
        calls.append(("move", (int(path[k, 0]), int(path[k, 1]))))
        if shown is not None:
            calls.append(("repair", shown, free[shown[:, 0], shown[:, 1]].copy()))
            shown = None
            continue
        j = min(k + int(rng.integers(10, 40)), len(path) - 1)
        c = path[j] + rng.normal(0.0, radius_cells / 2, 2)
        disc = (np.hypot(rr - c[0], cc - c[1]) <= radius_cells) & free
        disc[tuple(path[k])] = False  # never on the robot itself
        disc[goal] = False
        cells = np.argwhere(disc)
        if len(cells):
            shown = cells
            calls.append(("repair", cells, np.zeros(len(cells), bool)))
    return calls


def replay(init, calls, evict: np.ndarray | None):
    """Time every repair and A* from scratch on the same map; returns arrays of seconds and the
    cost mismatch count."""
    from heteronav.planning._gridsearch import grid_search
    from heteronav.planning.dstar_lite import DStarLite

    passable, start, goal, cost, h_scale = init
    d = DStarLite(passable, start, goal, cost, h_scale)
    d.plan()
    has_cost = cost is not None
    cst_arr = np.empty((1, 1))
    rows, cols = d.shape
    td, ta, mism = [], [], 0
    for call in calls:
        if call[0] == "move":
            d.move_start(call[1])
            continue
        cells, pv = call[1], call[2]
        if evict is not None:
            evict += 1.0
            # What the drive does just before its repair: compare the window, find the changes.
            want = d.passable
            want[cells[:, 0], cells[:, 1]] = pv
            diff = np.argwhere(want != d._free.reshape(rows + 2, cols + 2)[1:-1, 1:-1])
            cells, pv = diff + np.array([0, 0]), want[diff[:, 0], diff[:, 1]]
        t0 = time.perf_counter()
        _, c = d.repair(cells, pv)
        t1 = time.perf_counter()
        sr, sc = d.start
        if not d._free[(sr + 1) * (cols + 2) + sc + 1]:
            continue
        if evict is not None:
            evict += 1.0
        free_now = d.passable  # the drive's copies for its A*, made just before it
        cc = d.cost
        t2 = time.perf_counter()
        _, ca, _ = grid_search(free_now, cc if has_cost else cst_arr, has_cost, sr, sc, goal[0], goal[1], True, False,
                               1.0, 1.0, SQRT2)
        t3 = time.perf_counter()
        td.append(t1 - t0)
        ta.append(t3 - t2)
        if not (c == ca or abs(c - ca) <= 1e-9 * max(1.0, abs(ca))):
            mism += 1
    return np.array(td), np.array(ta), mism


def summary(td, ta, mism):
    return {"repairs": int(len(td)), "dstar_median_s": float(np.median(td)), "astar_median_s": float(np.median(ta)),
            "speedup": float(np.median(ta) / np.median(td)), "ratio_median": float(np.median(ta / td)),
            "dstar_p90_s": float(np.percentile(td, 90)), "astar_p90_s": float(np.percentile(ta, 90)),
            "cost_mismatches": int(mism)}


def first_call() -> dict:
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, check=True,
                         env=dict(os.environ))
    imp, plan, rep, a = (float(v) for v in out.stdout.split())
    return {"import_s": imp, "dstar_first_plan_s": plan, "dstar_first_repair_s": rep, "astar_first_call_s": a}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", type=int, default=3, help="recorded lab drives (5 movers)")
    ap.add_argument("--discs", type=int, default=600, help="disc changes")
    ap.add_argument("--seed", type=int, default=77)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    mach = machine()
    t_start = time.perf_counter()
    base, free, cost, s, gl = _setup()
    res = base.world.grid.resolution_m
    logs = record_drives(base, args.drives, args.seed)
    r_disc = (0.3 * base.world.scale + base.world.robot_radius_m + res) / res
    disc_calls = disc_changes(free, cost, s, gl, args.discs, r_disc, np.random.default_rng(args.seed))
    sets = {"drive": [(lg["init"], lg["calls"]) for lg in logs],
            "disc": [((free, s, gl, cost, 1.0), disc_calls)]}
    evict = np.zeros(4 << 20)
    doc = {"grid": list(free.shape), "resolution_m": res, "disc_radius_cells": r_disc, "sets": {}}
    for name, runs in sets.items():
        for _ in range(2):  # the first pass warms up (compiles / loads numba's cache); the second counts
            warm = [replay(i, c, None) for i, c in runs]
        cold = [replay(i, c, evict) for i, c in runs]
        cat = lambda rs: (np.concatenate([r[0] for r in rs]), np.concatenate([r[1] for r in rs]),  # noqa: E731
                          sum(r[2] for r in rs))
        changed = [len(c[1]) for _, cs in runs for c in cs if c[0] == "repair"]
        doc["sets"][name] = {"warm": summary(*cat(warm)), "evicted": summary(*cat(cold)),
                             "changed_cells_median": float(np.median(changed)), "runs": len(runs)}
    doc["first_call"] = first_call()
    doc["wall_s"] = time.perf_counter() - t_start
    doc["machine"] = mach
    md = markdown(doc)
    print(md)
    if not args.no_write:
        write_results("dstar_repair", doc, md)
    return 0


def markdown(doc) -> str:
    lines = ["# D* Lite repair vs A* from scratch, lab drive grid", "",
             f"Grid {doc['grid'][0]} x {doc['grid'][1]} at {doc['resolution_m']:.3f} m; both timed including "
             "the path; A* = `_gridsearch.grid_search` (compiled, from scratch, same map, costs, start).", "",
             "| changes | timing | repairs | changed cells (median) | D* Lite median | A* median | speedup "
             "(median / median) | median of ratios | D* p90 | A* p90 | cost mismatches |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in doc["sets"].items():
        for how in ("warm", "evicted"):
            v = s[how]
            lines.append(f"| {name} | {how} | {v['repairs']} | {s['changed_cells_median']:.0f} | "
                         f"{1e6 * v['dstar_median_s']:.1f} us | {1e6 * v['astar_median_s']:.1f} us | "
                         f"{v['speedup']:.1f}x | {v['ratio_median']:.1f}x | {1e6 * v['dstar_p90_s']:.1f} us | "
                         f"{1e6 * v['astar_p90_s']:.1f} us | {v['cost_mismatches']} |")
    fc = doc["first_call"]
    lines += ["", "`drive`: repairs recorded from reactive lab drives with 5 movers, replayed; `disc`: a standing "
              f"mover's inflated disc ({doc['disc_radius_cells']:.1f} cells) appearing near the path ahead and "
              "disappearing. `warm`: back to back after a warm-up pass; `evicted`: 32 MiB written before each "
              "call (cold caches, as between two control cycles of the drive), then what the drive does just "
              "before it (the changed cells found by `np.argwhere`; the map copies A* searches).", "",
              f"First call in a fresh process (numba's on-disk cache): import {1e3 * fc['import_s']:.0f} ms, "
              f"D* Lite first plan {1e3 * fc['dstar_first_plan_s']:.1f} ms, first repair "
              f"{1e3 * fc['dstar_first_repair_s']:.2f} ms, A* first call {1e3 * fc['astar_first_call_s']:.1f} ms.", "",
              f"Wall time {doc['wall_s']:.0f} s on a shared, loaded machine (load "
              f"{doc['machine']['load_avg_1m_at_start']} at the start): rerun on a quiet one."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
