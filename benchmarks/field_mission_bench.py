"""The field mission end to end: ``heteronav mission --scene field`` with its time per stage and peak memory.

One subprocess runs the command as a user would (``--workers`` as given, default every core); the
stage times come from the mission's own ``metrics.json`` (``stage_status``), the peak memory is
the largest resident-memory sum of the command and all its children (psutil, every 0.2 s), the
frames per second are the survey's 288 shots (and 288 rig pairs) over each stage's time.

Run: ``.venv/bin/python benchmarks/field_mission_bench.py [--workers N] [--scene field]`` (about 8-15
minutes on a 2-core machine: the survey's simulation alone is about 5). Writes
``results/field_mission.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from _common import machine, write_results

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "out" / "field_mission_bench"


def _tree_rss(proc) -> int:
    total = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except Exception:  # noqa: BLE001 (a child that just exited)
            pass
    return total


def _stage_peak(samples: list, stage: dict) -> float | None:
    """The largest tree RSS [MB] sampled while ``stage`` ran (its ``started_unix`` and ``seconds``)."""
    t = stage.get("started_unix")
    if not t:
        return None
    inside = [r for u, r in samples if t <= u <= t + float(stage["seconds"])]
    return round(max(inside) / 2**20, 1) if inside else None


def run(scene: str, workers: int | None, survey: Path | None = None) -> dict:
    """Run the mission on ``scene`` (simulation included) or, with ``survey``, on that survey folder
    (the processing stages only, as on a real flight; the folder's truth scores it)."""
    import psutil

    shutil.rmtree(OUT, ignore_errors=True)
    exe = shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"
    source = ["--survey", str(survey)] if survey is not None else ["--scene", scene]
    cmd = [exe, "mission", *source, "--out", str(OUT)] + (["--workers", str(workers)] if workers else [])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ps = psutil.Process(proc.pid)
    t0_unix = time.time()
    peak = [0]
    timeline = []  # (t [s], tree RSS [MB]) every 5 s
    samples = []  # (unix time [s], tree RSS [B]) every 0.2 s: the peak of each stage

    def sample() -> None:
        last = -5.0
        while proc.poll() is None:
            rss = _tree_rss(ps)
            peak[0] = max(peak[0], rss)
            samples.append((time.time(), rss))
            t = time.perf_counter() - t0
            if t - last >= 5.0:
                timeline.append((round(t, 1), round(rss / 2**20, 1)))
                last = t
            time.sleep(0.2)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, err = proc.communicate()
    th.join()
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"mission failed ({proc.returncode}): {err.strip().splitlines()[-1:]}")
    metrics = json.loads((OUT / "metrics.json").read_text())
    stages = [{"stage": s["name"], "status": s["status"], "seconds": round(float(s["seconds"]), 2),
               "message": s.get("message", ""), "peak_rss_mb": _stage_peak(samples, s)} for s in metrics["stage_status"]]
    before = [r for u, r in samples if u < min((s["started_unix"] for s in metrics["stage_status"]
                                                if s.get("started_unix")), default=t0_unix)]
    ends = [s["started_unix"] + float(s["seconds"]) for s in metrics["stage_status"] if s.get("started_unix")]
    after = [r for u, r in samples if ends and u > max(ends)]  # scoring and writing the outputs
    shots = sum(1 for _ in ((OUT / "survey") if survey is None else survey).joinpath("images").iterdir())
    return {"scene": scene if survey is None else f"{scene}_survey", "workers": workers or "every core", "command": " ".join(["heteronav", *cmd[1:]]),
            "wall_s": round(wall, 1),
            "peak_rss_mb": round(peak[0] / 2**20, 1),
            "peak_rss_mb_before_stages": round(max(before, default=0) / 2**20, 1),
            "peak_rss_mb_after_stages": round(max(after, default=0) / 2**20, 1), "shots": shots, "stages": stages, "rss_timeline": timeline,
            "returncode": proc.returncode, "stdout_tail": out.strip().splitlines()[-20:]}


def report(row: dict, m: dict) -> None:
    lines = [f"# The mission end to end (`{row['command'].split(' --out')[0]}`)", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start ("
             + ("a quiet machine" if m["load_avg_1m_at_start"] < 2.5 else
                "**shared with other jobs while measured: timings are pessimistic**; rerun on a quiet machine")
             + "; run: `.venv/bin/python benchmarks/field_mission_bench.py`).", "",
             f"Command: `{row['command']}` (workers: {row['workers']}); "
             f"{row['shots']} shots. Wall time {row['wall_s']} s; peak RSS {row['peak_rss_mb']} MB (sum over the "
             "command and its workers, psutil, every 0.2 s)"
             + (f"; before the first stage (reading the folder and its truth) {row['peak_rss_mb_before_stages']} MB"
                if row.get("peak_rss_mb_before_stages") else "")
             + (f"; after the last stage (scoring against the truth and writing the outputs) "
                f"{row['peak_rss_mb_after_stages']} MB" if row.get("peak_rss_mb_after_stages") else "") + ".", "",
             "| stage | status | seconds | frames/s | peak RSS (MB) |", "|---|---|---|---|---|"]
    for s in row["stages"]:
        fps = round(row["shots"] / s["seconds"], 2) if s["stage"] in ("survey", "stitch", "terrain") and s["seconds"] > 0 else ""
        pk = s.get("peak_rss_mb")
        lines.append(f"| {s['stage']} | {s['status']} | {s['seconds']} | {fps} | {'' if pk is None else pk} |")
    said = [ln.strip() for ln in row.get("stdout_tail", []) if "valid against the truth" in ln]
    lines += ["", f"Target: at most 300 s end to end, peak at most 2 GB. The mission's own verdict: {said[-1]}."
              if said else "", "Stage times, the scores against the truth (terrain, path, drive, landing): the "
              "mission's `metrics.json` in the `--out` folder."]
    write_results(f"field_mission_{row['scene']}", {"benchmark": "field_mission", "machine": m, **row},
                  "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="field")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--survey", type=Path, default=None,
                    help="run on this survey folder of --scene (processing stages only); written to "
                         "field_mission_{scene}_survey.*")
    ap.add_argument("--report-only", action="store_true", help="rewrite the .md from the saved .json")
    a = ap.parse_args()
    if a.report_only:
        saved = json.loads((HERE / "results" / f"field_mission_{a.scene}.json").read_text())
        saved["command"] = saved["command"] if saved["command"].startswith("heteronav") else "heteronav mission " + saved["command"].split(" ", 1)[1]
        report({k: v for k, v in saved.items() if k not in ("benchmark", "machine")}, saved["machine"])
    else:
        report(run(a.scene, a.workers, a.survey), machine())
