"""How the mission's stages grow with the survey: lab, field and field4 (the field over 4x the area).

Three surveys, each flown as the mission flies it (:func:`heteronav.mission.world.simulate_survey`'s
``write_survey`` with the team's ``team.json``): ``lab`` (12 shots), ``field`` (288) and ``field4``
(1152; :data:`heteronav.sim.scenes.FIELD4`: the field's terrain statistics, hazards, camera and
overlaps over twice its side). Stages, each in a fresh subprocess so that its peak memory is its own,
each on a spawn pool of 2 workers (``pool2``, one OpenCV / numba / BLAS thread each, as the
mission's ``--workers 2``):

- ``render``: the survey itself (the simulator; its scene generation is not timed);
- ``stitch``: ``run_stitch(..., "hybrid")`` as ``heteronav stitch DIR --workers 2`` runs it;
- ``terrain``: ``run_terrain`` as ``heteronav terrain DIR --workers 2`` runs it.

Per row: wall seconds (after the pool's start and a warm-up map: *cold*, apart), CPU seconds (the
case process and its joined workers, ``getrusage``), frames per second, the peak resident memory
(largest psutil sum over the process and its workers, every 50 ms) and the calling process's own
peak. Then the growth exponent b of time ~ frames^b (least squares on log-log, lab / field / field4;
wall and CPU) and the peak-memory growth from field to field4 (target <= 1.2x), as a table and a
plot (``results/scale_growth.png``).

Resumable: the surveys are cached under ``out/scale_growth/<scene>/survey`` (rendered once, by the
``render`` row), each measured row is saved to ``out/scale_growth/rows/`` as it comes, and
``--resume`` skips the rows already measured (two runs on other scenes or stages may run at once). ``--scenes lab,field`` runs fewer; ``--report-only``
rewrites the report. About 35 minutes on a quiet 2-core machine (the field4 survey's render ~4,
stitch ~6, terrain ~7 minutes; twice that under load).

Run: ``.venv/bin/python benchmarks/scale_growth_bench.py [--resume]``. Writes
``results/scale_growth.json``, ``.md`` and ``.png``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from _common import machine, write_results
from scale_bench import PeakRSS, _executor, _warm

HERE = Path(__file__).resolve().parent
CACHE = HERE.parent / "out" / "scale_growth"
SCENES = ("lab", "field", "field4")
STAGES = ("render", "stitch", "terrain")
EXECUTOR = "pool2"


def survey_dir(scene: str) -> Path:
    return CACHE / scene / "survey"


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its children that have been waited for."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def run_case(case: dict) -> dict:
    """One (scene, stage) row, in this (fresh) process."""
    scene_name, stage = case["scene"], case["stage"]
    survey = survey_dir(scene_name)
    work = CACHE / "work" / f"{stage}_{scene_name}"
    shutil.rmtree(work, ignore_errors=True)
    scene = None
    if stage == "render":
        from heteronav.sim import load_scene

        if (survey / "telemetry.csv").is_file():
            raise SystemExit(f"{survey} is already rendered (delete it to measure the render again)")
        scene = load_scene(scene_name)  # its generation is not the renderer's
    with PeakRSS() as mem:
        t0 = time.perf_counter()
        ex = _executor(EXECUTOR)
        ex.map(_warm, list(range(2 * ex.workers)), label="warm-up")
        cold_s = time.perf_counter() - t0
        cpu0 = _cpu_s()
        t1 = time.perf_counter()
        if stage == "render":
            from heteronav.mission.world import team_of
            from heteronav.sim.stage import write_survey

            n = write_survey(scene, survey, team=team_of(scene), executor=ex).n_shots
        elif stage == "stitch":
            from heteronav.mapping.stitch_stage import run_stitch

            n = run_stitch(survey, work, "hybrid", executor=ex).frames
        elif stage == "terrain":
            from heteronav.mapping.terrain_stage import run_terrain

            n = run_terrain(survey, work, executor=ex).pairs
        else:
            raise SystemExit(f"unknown stage {stage}")
        wall = time.perf_counter() - t1
        ex.close()  # the workers joined: their CPU time is in RUSAGE_CHILDREN
        cpu = _cpu_s() - cpu0
    shutil.rmtree(work, ignore_errors=True)
    return {**case, "frames": int(n), "cold_start_s": round(cold_s, 3), "seconds": round(wall, 2),
            "cpu_s": round(cpu, 2), "frames_per_s": round(n / wall, 3), "peak_rss_mb": round(mem.peak / 2**20, 1),
            "parent_peak_rss_mb": round(mem.peak_self / 2**20, 1), "rss_method": mem.method}


def _subprocess_case(case: dict) -> dict:
    print(f"  {case['stage']:8s} {case['scene']:7s} ...", end=" ", flush=True)
    load0 = round(os.getloadavg()[0], 2)
    res = subprocess.run([sys.executable, __file__, "--case", json.dumps(case)], capture_output=True, text=True,
                         cwd=HERE, timeout=3600)
    load = (load0, round(os.getloadavg()[0], 2))
    if res.returncode != 0:
        print("FAILED")
        return {**case, "error": res.stderr.strip().splitlines()[-1:], "load_avg_1m": load}
    row = json.loads(res.stdout.strip().splitlines()[-1])
    row["load_avg_1m"] = load
    print(f"{row['seconds']:.1f} s wall, {row['cpu_s']:.0f} CPU s, {row['frames_per_s']:.2f} frames/s, "
          f"{row['peak_rss_mb']:.0f} MB (load {load[0]} -> {load[1]})", flush=True)
    return row


# --- the figures ------------------------------------------------------------------------------------

def exponent(rows: list[dict], stage: str, key: str = "seconds") -> float | None:
    """b of a least-squares fit ``key ~ frames^b`` over the scenes measured for ``stage``."""
    pts = [(r["frames"], r[key]) for r in rows if r["stage"] == stage and key in r and r[key] > 0]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts, float)).T
    return round(float(np.polyfit(n, t, 1)[0]), 3)


def growth(rows: list[dict], stage: str, key: str, a: str = "field", b: str = "field4") -> float | None:
    r = {x["scene"]: x for x in rows if x["stage"] == stage and key in x}
    if a in r and b in r and r[a][key] > 0:
        return round(r[b][key] / r[a][key], 3)
    return None


def plot(rows: list[dict]) -> bytes:
    """PNG: wall time, CPU time and peak RSS against the frames, per stage (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for stage, colour in zip(STAGES, ("tab:green", "tab:blue", "tab:orange")):
        rs = sorted((r for r in rows if r["stage"] == stage and "seconds" in r), key=lambda r: r["frames"])
        if not rs:
            continue
        n = np.array([r["frames"] for r in rs], float)
        for ax, key, label in ((axes[0], "seconds", "wall"), (axes[1], "cpu_s", "CPU")):
            y = np.array([r[key] for r in rs], float)
            b = exponent(rs, stage, key)
            ax.loglog(n, y, "o-", color=colour, label=f"{stage} (b = {b})" if b is not None else stage)
            for r, yy in zip(rs, y):
                ax.annotate(r["scene"], (r["frames"], yy), fontsize=7, textcoords="offset points", xytext=(3, 3))
            ax.set_title(f"{label} time [s] vs frames (b: time ~ frames^b)", fontsize=9)
        axes[2].semilogx(n, [r["peak_rss_mb"] for r in rs], "o-", color=colour, label=f"{stage} (tree)")
        axes[2].semilogx(n, [r["parent_peak_rss_mb"] for r in rs], "x--", color=colour, label=f"{stage} (parent)")
    n_ref = np.array([10, 1500], float)
    for ax in axes[:2]:
        ax.loglog(n_ref, 0.3 * n_ref, ":", color="grey", label="linear")
        ax.set_xlabel("frames (lab, field, field4)")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    axes[2].set_title("peak RSS [MB] (pool of 2; parent alone dashed)", fontsize=9)
    axes[2].set_xlabel("frames")
    axes[2].legend(fontsize=7)
    axes[2].grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def report(rows: list[dict], m: dict, total_s: float | None) -> None:
    from heteronav.io.atomic import write_bytes

    ok = [r for r in rows if "seconds" in r and r["stage"] in STAGES]
    loads = [x for r in rows for x in r.get("load_avg_1m", ())]
    expo = {st: {"wall": exponent(ok, st, "seconds"), "cpu": exponent(ok, st, "cpu_s")} for st in STAGES}
    mem = {st: {"tree": growth(ok, st, "peak_rss_mb"), "parent": growth(ok, st, "parent_peak_rss_mb")}
           for st in STAGES}
    data = {"benchmark": "scale_growth", "machine": m, "executor": EXECUTOR, "total_s": total_s, "cases": rows,
            "exponent_vs_frames": expo, "peak_rss_growth_field_to_field4": mem,
            "load_avg_1m_range": [min(loads), max(loads)] if loads else None}
    lines = ["# Growth with the survey: lab, field, field4 (4x the field's area)", "",
             f"Machine: {m['cpus']} CPUs; load average {m['load_avg_1m_at_start']} at start, "
             + (f"{min(loads)}-{max(loads)} over the rows" if loads else "")
             + " (**shared with other agents' jobs while measured: the timings are pessimistic, the memory figures "
             "are not affected by load**; rerun on a quiet machine: `.venv/bin/python benchmarks/scale_growth_bench.py`, "
             "`--resume` to keep the rows already measured and the cached surveys).", "",
             "Each row: one subprocess, a spawn pool of 2 workers with one thread each (`heteronav stitch|terrain "
             "--workers 2`); *cold* = the pool's start and a warm-up map; wall and CPU seconds = the stage itself "
             "(CPU: the process and its joined workers, getrusage); peak RSS = the largest psutil sum over the "
             "process and its workers, and the calling process alone. Frames are 960x720; a field shot's "
             "rig pair is one terrain frame.", "",
             "| stage | scene | frames | cold (s) | wall (s) | CPU (s) | frames/s | peak RSS (MB) | parent peak (MB) | load start / end |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for st in STAGES + tuple(sorted({r["stage"] for r in rows} - set(STAGES))):  # then e.g. "terrain-before"
        for r in rows:
            if r["stage"] != st:
                continue
            ld = r.get("load_avg_1m", ("", ""))
            if "error" in r:
                lines.append(f"| {st} | {r['scene']} | failed: {r['error']} | | | | | | | {ld[0]} / {ld[1]} |")
            else:
                lines.append(f"| {st} | {r['scene']} | {r['frames']} | {r['cold_start_s']} | {r['seconds']} | "
                             f"{r['cpu_s']} | {r['frames_per_s']} | {r['peak_rss_mb']} | {r['parent_peak_rss_mb']} | "
                             f"{ld[0]} / {ld[1]} |")
    notes = [f"`{r['stage']}` {r['scene']}: {r['note']}" for r in rows if r.get("note")]
    if notes:
        lines += [""] + notes
    lines += ["", "## Growth exponent b (time ~ frames^b, least squares over lab, field, field4; 1 = linear)", "",
              "| stage | b (wall) | b (CPU) |", "|---|---|---|"]
    lines += [f"| {st} | {'n/a' if e['wall'] is None else e['wall']} | {'n/a' if e['cpu'] is None else e['cpu']} |"
              for st, e in expo.items()]
    lines += ["", "## Peak memory, field -> field4 (4x the area; target <= 1.2x)", "",
              "| stage | growth (process + workers) | growth (calling process) |", "|---|---|---|"]
    fx = lambda g: "n/a" if g is None else f"{g}x"  # noqa: E731
    lines += [f"| {st} | {fx(g['tree'])} | {fx(g['parent'])} |" for st, g in mem.items()]
    missing = [f"{st} {sc}" for sc in SCENES for st in STAGES if not any(r["scene"] == sc and r["stage"] == st for r in ok)]
    if missing:
        lines += ["", "Not measured in this run: " + ", ".join(missing) + " (rerun with `--resume` to add them; the "
                  "exponents above are then fitted on the scenes measured, the growth needs field and field4)."]
    lines += ["", "![time and memory against the frames](scale_growth.png)", ""]
    write_results("scale_growth", data, "\n".join(lines))
    if ok:
        write_bytes(HERE / "results" / "scale_growth.png", plot(ok))
    print("\n".join(lines))


def saved_rows() -> list[dict]:
    """The rows measured so far: one file per (scene, stage) under ``out/scale_growth/rows/`` (so two
    runs of this script, on other scenes or stages, can measure at once), in scene and stage order."""
    rows = {}
    legacy = CACHE / "partial.json"  # the first run's single file
    if legacy.is_file():
        for r in json.loads(legacy.read_text())["cases"]:
            rows[(r["scene"], r["stage"])] = r
    for f in sorted((CACHE / "rows").glob("*.json")):
        r = json.loads(f.read_text())
        rows[(r["scene"], r["stage"])] = r
    order = {(sc, st): k for k, (sc, st) in enumerate((sc, st) for sc in SCENES for st in STAGES)}
    return [rows[k] for k in sorted(rows, key=lambda k: order.get(k, len(order)))]


def main(scenes: list[str], stages: list[str], resume: bool) -> None:
    t0 = time.time()
    m = machine()
    done = {(r["scene"], r["stage"]) for r in saved_rows() if "seconds" in r} if resume else set()
    for scene in scenes:
        for stage in stages:
            if (scene, stage) in done:
                continue
            if stage == "render" and (survey_dir(scene) / "telemetry.csv").is_file():
                print(f"  render   {scene:7s} cached in {survey_dir(scene)} (not measured again)")
                continue
            if stage != "render" and not (survey_dir(scene) / "telemetry.csv").is_file():
                print(f"  {stage:8s} {scene:7s} skipped: no survey (run its render first)")
                continue
            row = _subprocess_case({"scene": scene, "stage": stage})
            (CACHE / "rows").mkdir(parents=True, exist_ok=True)
            # one file a row: a crash loses nothing measured
            (CACHE / "rows" / f"{scene}_{stage}.json").write_text(json.dumps(dict(row, machine=m)))
    rows = saved_rows()
    report(rows, rows[0].get("machine", m) if rows else m, round(time.time() - t0, 1))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--stages", default=",".join(STAGES))
    ap.add_argument("--resume", action="store_true", help="keep the rows already measured (out/scale_growth/rows/)")
    ap.add_argument("--report-only", action="store_true", help="write the report from the rows measured")
    a = ap.parse_args()
    if a.case:
        print(json.dumps(run_case(json.loads(a.case))))
    elif a.report_only:
        rows = saved_rows()
        report(rows, rows[0].get("machine", machine()) if rows else machine(), None)
    else:
        main(a.scenes.split(","), a.stages.split(","), a.resume)
