"""The terrain stage's calling process, step by step: resident memory (RSS) at each step's start and
its peak during the step, on the cached field and field4 surveys.

``run_terrain`` (as ``heteronav terrain DIR --workers 2`` runs it, pool of 2 workers) on a survey
of ``benchmarks/scale_growth_bench.py``'s cache (``out/scale_growth/<scene>/survey``), with the
simulator's exact disparities (``--disparity truth``: no SGBM, so it runs in minutes; the pairs'
points, the tie, the grid and the layers have the sizes of the stereo run's). A thread samples the
calling process's RSS (psutil) every 10 ms; the steps are timed by wrapping the library's
functions (the pair tasks' map, the tie, the tile fusion's map, the grid's assembly, the hole
filling, the median, the pits' local ground, the layers in bands, the shadows, the evaluation, the
writing). Nested steps (inside ``terrain_from_fused``) are indented. RSS counts every resident page,
so a step's peak includes what the steps before it left.

Run: ``.venv/bin/python benchmarks/terrain_memory_bench.py [field,field4]`` (field about 2 minutes on
a quiet machine, field4 about 8). Writes ``results/terrain_memory.json`` and ``.md``. Memory does
not depend on the load; the seconds do.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

from _common import machine, write_results

HERE = Path(__file__).resolve().parent
CACHE = HERE.parent / "out" / "scale_growth"


class Sampler:
    """RSS of this process every ``period`` seconds, with step intervals marked by :meth:`wrap`."""

    def __init__(self, period: float = 0.01) -> None:
        try:
            import psutil
        except ImportError:
            raise SystemExit("terrain_memory_bench needs psutil (the dask extra brings it: pip install psutil)") from None

        self.proc = psutil.Process()
        self.period = period
        self.samples: list[tuple[float, int]] = []
        self.steps: list[dict] = []
        self.depth = 0
        self._stop = threading.Event()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.samples.append((time.perf_counter(), self.proc.memory_info().rss))

    def __enter__(self):
        self.samples.append((time.perf_counter(), self.proc.memory_info().rss))
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()

    def wrap(self, name, fn):
        @functools.wraps(fn)
        def inner(*a, **k):
            step = {"step": name, "depth": self.depth, "t0": time.perf_counter(),
                    "rss_start": self.proc.memory_info().rss}
            self.steps.append(step)
            self.depth += 1
            try:
                return fn(*a, **k)
            finally:
                self.depth -= 1
                step["t1"] = time.perf_counter()
                step["rss_end"] = self.proc.memory_info().rss
        return inner

    def table(self) -> list[dict]:
        out = []
        for s in self.steps:
            inside = [r for t, r in self.samples if s["t0"] <= t <= s["t1"]] + [s["rss_start"], s["rss_end"]]
            out.append({"step": s["step"], "depth": s["depth"], "seconds": round(s["t1"] - s["t0"], 2),
                        "rss_start_mb": round(s["rss_start"] / 2**20, 1), "peak_mb": round(max(inside) / 2**20, 1),
                        "rise_mb": round((max(inside) - s["rss_start"]) / 2**20, 1),
                        "rss_end_mb": round(s["rss_end"] / 2**20, 1)})
        return out


def run_case(scene: str) -> dict:
    """One scene in this (fresh) process."""
    import shutil

    import heteronav.parallel as par
    from heteronav.mapping import terrain_build as tb
    from heteronav.mapping import terrain_stage as ts
    from heteronav.mapping import terrain_stream as tst
    from heteronav.mapping.terrain import TerrainMap
    from scale_bench import _executor

    out = CACHE / "work" / f"terrain_memory_{scene}"
    shutil.rmtree(out, ignore_errors=True)
    ex = _executor("pool2")
    ex.map(len, [[1]] * 4, label="warm-up")
    s = Sampler()
    run_map = par.run_map

    def named_run_map(executor, fn, items, **k):
        name = {"pair_points_task": "pair tasks (disparity, points to disk)",
                "fuse_tile_task": "tile fusion tasks (results back)"}.get(fn.__name__, fn.__name__)
        return s.wrap(name, run_map)(executor, fn, items, **k)

    par.run_map = named_run_map
    for mod, name, label in ((tb, "tie_pairs", "tie (tie_pairs)"), (tst, "_one_point_fusion", "grid assembled: one-point fusion"),
                             (tb, "terrain_from_fused", "layers (terrain_from_fused)"),
                             (tb, "fill_small_holes", "hole filling"), (tb, "local_ground", "pits' local ground"),
                             (tb, "pit_mask", "pit mask"), (tb, "raised_mask", "raised mask"),
                             (tb, "terrain_map_in_bands", "slope, step, roughness in bands"),
                             (tb, "shadow_mask", "shadows"), (ts, "evaluate_terrain", "evaluation (truth)"),
                             (ts, "hazard_picture", "hazard.png picture")):
        setattr(mod, name, s.wrap(label, getattr(mod, name)))
    TerrainMap.save_npz = s.wrap("terrain.npz written", TerrainMap.save_npz)
    with s:
        t0 = time.perf_counter()
        res = s.wrap("run_terrain (all)", ts.run_terrain)(CACHE / scene / "survey", out, executor=ex,
                                                          disparity="truth", evaluate=True)
        wall = time.perf_counter() - t0
    ex.close()
    grid = res.terrain.grid
    shutil.rmtree(out, ignore_errors=True)
    return {"scene": scene, "pairs": res.pairs, "grid": [grid.rows, grid.cols], "seconds": round(wall, 1),
            "peak_mb": round(max(r for _, r in s.samples) / 2**20, 1), "steps": s.table(),
            "evaluation": {k: res.evaluation.get(k) for k in ("rmse_flat_m", "hazard_precision", "hazard_recall",
                                                              "pits_missed", "hills_missed")}}


BEFORE = HERE.parent / "out" / "terrain_memory" / "before.json"


def main(scenes, before: bool = False) -> None:
    """``before``: save the rows to ``out/terrain_memory/before.json`` (run on the code before a change)
    for the *before* column of the next runs, instead of writing the results."""
    import os

    m = machine()
    rows = []
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()  # of the worktree; a --before run names its own code's
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                           cwd=HERE).stdout.strip()
    for scene in scenes:
        if not (CACHE / scene / "survey" / "telemetry.csv").is_file():
            print(f"{scene}: no cached survey (benchmarks/scale_growth_bench.py --stages render)")
            continue
        load0 = round(os.getloadavg()[0], 2)
        r = subprocess.run([sys.executable, __file__, "--case", scene], capture_output=True, text=True, cwd=HERE,
                           timeout=3600)
        if r.returncode != 0:
            print(r.stderr[-3000:])
            raise SystemExit(f"{scene} failed")
        row = json.loads(r.stdout.strip().splitlines()[-1])
        row["load_avg_1m"] = [load0, round(os.getloadavg()[0], 2)]
        row["commit"] = commit + (" + uncommitted changes" if dirty else "")
        rows.append(row)
        print(scene, row["seconds"], "s", row["peak_mb"], "MB", flush=True)
    if before:
        old = json.loads(BEFORE.read_text()) if BEFORE.is_file() else {}
        old.update({r["scene"]: r for r in rows})
        BEFORE.parent.mkdir(parents=True, exist_ok=True)
        BEFORE.write_text(json.dumps(old))
        return
    ref = json.loads(BEFORE.read_text()) if BEFORE.is_file() else {}
    lines = ["# The terrain stage's calling process, step by step", "",
             f"Machine: {m['cpus']} CPUs; load average "
             + ", ".join(f"{r['scene']} {r['load_avg_1m'][0]} -> {r['load_avg_1m'][1]}" for r in rows)
             + " (shared with other agents' jobs: the seconds are pessimistic; memory does not depend on the load). "
             "Rerun: `.venv/bin/python benchmarks/terrain_memory_bench.py`.", "",
             "`run_terrain` on the cached survey with the simulator's exact disparities (`--disparity truth`), a pool "
             "of 2 workers, `--eval`; the calling process's RSS (psutil, every 10 ms) at each step's start and its "
             "peak during the step (*rise* = peak - start). Nested steps are indented; RSS includes what earlier "
             "steps left resident. *Before*: the same run on the code before this round's change "
             "(`--before`, the commit named in the heading), its peak and rise by step.", ""]
    for r in rows:
        b = ref.get(r["scene"])
        bsteps = {}
        if b:
            seen: dict = {}
            for st in b["steps"]:
                key = (st["step"], seen.get(st["step"], 0))
                seen[st["step"]] = key[1] + 1
                bsteps[key] = st
        lines += [f"## {r['scene']}: {r['pairs']} pairs, grid {r['grid'][0]} x {r['grid'][1]} "
                  f"({r['grid'][0] * r['grid'][1] / 1e6:.2f} M cells); {r['seconds']} s, calling process peak "
                  f"{r['peak_mb']} MB at {r.get('commit', '?')}" + (f" (before: {b['peak_mb']} MB, {b['seconds']} s, at {b.get('commit', '?')})"
                                          if b else ""), "",
                  f"Map: {r['evaluation']}" + (f"; before: {b['evaluation']}" if b else ""), "",
                  "| step | seconds | RSS at start (MB) | peak (MB) | rise (MB) | RSS at end (MB) | before: peak / rise (MB) |",
                  "|---|---|---|---|---|---|---|"]
        seen = {}
        for st in r["steps"]:
            key = (st["step"], seen.get(st["step"], 0))
            seen[st["step"]] = key[1] + 1
            o = bsteps.get(key)
            ind = "&nbsp;&nbsp;" * st["depth"]
            lines.append(f"| {ind}{st['step']} | {st['seconds']} | {st['rss_start_mb']} | {st['peak_mb']} | "
                         f"{st['rise_mb']} | {st['rss_end_mb']} | "
                         + (f"{o['peak_mb']} / {o['rise_mb']}" if o else "n/a") + " |")
        lines.append("")
    write_results("terrain_memory", {"benchmark": "terrain_memory", "machine": m, "cases": rows}, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--case":
        print(json.dumps(run_case(sys.argv[2])))
    else:
        args = [a for a in sys.argv[1:] if a != "--before"]
        main(args[0].split(",") if args else ("field", "field4"), before="--before" in sys.argv)
