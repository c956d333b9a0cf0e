"""The WHOLE field with one camera (issue 12, field target), side by side with the rig on the same field.

Runs the user's commands, each in its own process under ``/usr/bin/time -v`` (wall time and the
peak resident memory of the largest process, ``Maximum resident set size``):

1. ``heteronav survey field --stereo none --out S`` (the Tello-like camera, the field's forward
   overlap 0.6, lens distortion, the field's telemetry noise);
2. ``heteronav terrain S --eval --out T`` (motion stereo: pairs, five-point poses, block
   adjustment, rectified SGBM, the tie, fusion; ``T/eval.json``, ``T/pairs.json``);
3. ``heteronav mission --survey S --out M`` (stitch, terrain again as the mission builds it,
   detect, plan, drive, land; ``M/metrics.json`` scores the path and the drive against the truth);

and with ``--rig`` the same survey and terrain with the field's rig (``survey field``). The rig's
mission is not rerun: its figures come from the committed ``results/field_mission_field.json``
(the default ``heteronav mission --scene field``).

Each step leaves its folder and its log (the ``time -v`` report) under ``--out``; ``--reuse``
skips a step whose output and log are already there (so an interrupted run goes on where it
stopped). Cost: the single-camera terrain is the long step (324 shots, about 450 pairs: tens of
minutes on the shared 2-core machine); the whole run on a quiet machine about 20-30 minutes.

Run: ``.venv/bin/python benchmarks/mapping_field_whole_single_bench.py [--rig] [--reuse] [--out DIR]``.
Writes ``results/mapping_field_whole_single.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, machine, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "out" / "field_whole_single"
#: The field's hazard target: every pit and hill of at least this size found [m].
BIG_M = 0.15


def _exe() -> str:
    return shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"


def timed(name: str, args: list[str], out: Path, folder: Path, reuse: bool) -> dict:
    """Run ``heteronav ARGS`` under ``/usr/bin/time -v`` (its report in ``out/<name>.log``); the wall
    time, the peak RSS of the largest process and the load average at the start and the end."""
    log = out / f"{name}.log"
    if reuse and log.is_file() and folder.exists() and "Exit status: 0" in log.read_text(errors="replace"):
        return {**parse_time_log(log.read_text(errors="replace")), "reused": True}
    load0 = os.getloadavg()[0]
    cmd = ["/usr/bin/time", "-v", _exe(), *args]
    with open(log, "w") as fh:
        fh.write(f"# load average at start {load0:.2f}\n")
        fh.flush()
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    with open(log, "a") as fh:
        fh.write(f"# load average at end {os.getloadavg()[0]:.2f}\n")
    rec = parse_time_log(log.read_text(errors="replace"))
    if proc.returncode not in (0, 1):  # the mission exits 1 when a step fails: scored below
        raise SystemExit(f"{name} failed ({proc.returncode}); see {log}")
    return rec


def parse_time_log(text: str) -> dict:
    """Wall time [s], peak RSS [MiB], exit status and the load averages from a ``time -v`` log."""
    def grab(pat):
        m = re.search(pat, text)
        return m.group(1) if m else None

    wall = grab(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)")
    secs = None
    if wall:
        parts = [float(p) for p in wall.split(":")]
        secs = sum(p * 60 ** k for k, p in enumerate(reversed(parts)))
    rss = grab(r"Maximum resident set size \(kbytes\): (\d+)")
    cpu = [grab(r"User time \(seconds\): ([\d.]+)"), grab(r"System time \(seconds\): ([\d.]+)")]
    l0, l1 = grab(r"load average at start ([\d.]+)"), grab(r"load average at end ([\d.]+)")
    return {"wall_s": round(secs, 1) if secs is not None else None,
            "peak_rss_mib": round(int(rss) / 1024, 1) if rss else None,
            "cpu_s": round(sum(float(c) for c in cpu if c), 1) if all(cpu) else None,
            "exit": int(grab(r"Exit status: (\d+)") or -1),
            "load_start": float(l0) if l0 else None, "load_end": float(l1) if l1 else None}



def _earlier(rows: dict, out: Path, name: str, marker: str, row_of) -> None:
    """An earlier run kept beside the current one for comparison (optional): ``out/name`` (with its
    ``marker`` file) and its ``out/name.log`` go to ``rows[name]`` and ``rows[name + '_run']``."""
    d = out / name
    if not (d / marker).is_file():
        return
    rows[name] = row_of(d)
    log = out / f"{name}.log"
    rows[f"{name}_run"] = parse_time_log(log.read_text(errors="replace")) if log.is_file() else {}

def terrain_row(folder: Path) -> dict:
    """eval.json's scores plus the pits and hills of BIG_M or more that were missed."""
    ev = json.loads((folder / "eval.json").read_text())
    row = {k: ev.get(k) for k in ("rmse_flat_m", "rmse_hazard_m", "hazard_recall", "hazard_recall_blocked",
                                  "hazard_precision", "known_share", "pits_detected", "pits_missed",
                                  "hills_detected", "hills_missed", "missed_pit_depths_m", "missed_hill_heights_m")}
    row["big_missed"] = (sum(d >= BIG_M for d in ev.get("missed_pit_depths_m") or [])
                         + sum(h >= BIG_M for h in ev.get("missed_hill_heights_m") or []))
    pj = folder / "pairs.json"
    if pj.is_file():
        rep = json.loads(pj.read_text())
        row.update(pairs_used=rep["pairs_used"], pairs_rejected=rep["pairs_rejected"],
                   timing_s={k: round(v, 1) if isinstance(v, float) else v for k, v in rep["timing_s"].items()},
                   tie=rep.get("tie") and {k: rep["tie"][k] for k in ("rms_before_m", "rms_after_m", "links")},
                   adjustment_parts=(rep.get("adjustment") or {}).get("parts"),
                   marker_scale=(rep.get("marker_scale") or {}).get("reason"))
    else:
        row["pairs_used"] = json.loads((folder / "terrain.json").read_text()).get("pairs")
    return row


def mission_row(folder: Path) -> dict:
    """metrics.json: the stages, the chosen path against the truth, the drive, the mission's terrain scores."""
    m = json.loads((folder / "metrics.json").read_text())
    path = m.get("path") or {}
    ugv = m.get("ugv") or {}
    terr = m.get("terrain") or {}
    return {"stages": [{k: s.get(k) for k in ("name", "status", "seconds", "message")} for s in m["stage_status"]],
            "planner": m.get("planner"), "path": path, "ugv": ugv,
            "landing": m.get("landing"),
            "terrain": {k: terr.get(k) for k in ("source", "rmse_flat_m", "hazard_recall", "hazard_precision",
                                                 "known_share", "pits_missed", "hills_missed")},
            "planners": [{k: p.get(k) for k in ("planner", "found", "valid", "hazard_cells_crossed")}
                         for p in (m.get("planners") or []) if isinstance(p, dict)]}


#: Planners checked on a map with the mission's planning map (the mission's chosen one first).
PLAN_CHECK = ("visibility", "thetastar", "astar", "dijkstra")


def plan_rows(survey: Path, terrain: Path, mission: Path) -> list[dict]:
    """The mission's plan step on a terrain map without rerunning the mission: its planning map
    (``mission.steps.planning_map``: the UGV's footprint and own body freed, the goal known, inflated)
    between the start and goal the mission detected (its ``metrics.json``), each path checked
    against the true hazards at the UGV's radius as the mission's scoring checks it."""
    import numpy as np

    from heteronav.mapping.stitch_stage import load_truth
    from heteronav.mapping.terrain import TerrainMap
    from heteronav.mission.inputs import read_mission_inputs
    from heteronav.mission.scoring import _slope
    from heteronav.mission.steps import Detections, planning_map
    from heteronav.planning import Validator, WorldXY, plan

    d = json.loads((mission / "metrics.json").read_text())["detection"]
    inputs, _ = read_mission_inputs(survey)
    det = Detections(np.array(d["start_xy_m"]), 0.0, False, d["start_source"], d["start_frame"], None,
                     np.array(d["goal_xy_m"]), float(d["goal_radius_m"]), d["goal_source"])
    truth = load_truth(survey / "truth")
    res_m = truth.grid.resolution_m
    v = Validator(np.asarray(truth.hazard, bool), res_m, inputs.config.ugv.radius_m, truth.elevation,
                  _slope(truth.elevation, res_m))
    gm = planning_map(inputs, TerrainMap.load_npz(terrain / "terrain.npz"), det)
    rows = []
    for name in PLAN_CHECK:
        r = plan(gm, WorldXY(*det.start_xy_m), WorldXY(*det.goal_xy_m), planner=name)
        row = {"planner": name, "found": bool(r)}
        if r:
            chk = v.check(truth.grid.world_to_cell(r.xy_m))
            row.update(length_m=round(float(r.length_m), 2), valid=bool(chk.valid),
                       hazard_cells_crossed=int(chk.hazard_cells_crossed),
                       min_clearance_m=round(float(chk.min_clearance_m), 3))
        else:
            row["reason"] = f"{r.reason.value}: {r.detail}"
        rows.append(row)
    return rows


def shots_of(survey: Path) -> int:
    return sum(1 for _ in (survey / "images").iterdir())


def run(out: Path, rig: bool, reuse: bool, mission: bool) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    res: dict = {"single": {}, "rig": {}}
    s = out / "survey"
    res["single"]["survey"] = timed("survey", ["survey", "field", "--stereo", "none", "--out", str(s), "--force"],
                                    out, s, reuse)
    res["single"]["shots"] = shots_of(s)
    res["single"]["terrain_run"] = timed("terrain", ["terrain", str(s), "--eval", "--out", str(out / "terrain"),
                                                     "--force"], out, out / "terrain", reuse)
    res["single"]["terrain"] = terrain_row(out / "terrain")
    _earlier(res["single"], out, "terrain_before", "eval.json", terrain_row)  # an earlier map of the same survey
    if mission:
        res["single"]["mission_run"] = timed("mission", ["mission", "--survey", str(s), "--out", str(out / "mission"),
                                                         "--force"], out, out / "mission", reuse)
        res["single"]["mission"] = mission_row(out / "mission")
        res["single"]["plan_check"] = plan_rows(s, out / "terrain", out / "mission")
        _earlier(res["single"], out, "mission_before", "metrics.json", mission_row)  # an earlier mission on it
    if rig:
        r = out / "rig_survey"
        res["rig"]["survey"] = timed("rig_survey", ["survey", "field", "--out", str(r), "--force"], out, r, reuse)
        res["rig"]["shots"] = shots_of(r)
        res["rig"]["terrain_run"] = timed("rig_terrain", ["terrain", str(r), "--eval", "--out",
                                                          str(out / "rig_terrain"), "--force"],
                                          out, out / "rig_terrain", reuse)
        res["rig"]["terrain"] = terrain_row(out / "rig_terrain")
    carry_previous(res, rig)
    committed = RESULTS / "field_mission_field.json"
    if committed.is_file():
        c = json.loads(committed.read_text())
        res["rig"]["mission_committed"] = {k: c.get(k) for k in ("command", "wall_s", "peak_rss_mb", "stages",
                                                                 "stdout_tail", "machine")}
    return res


def carry_previous(res: dict, rig: bool) -> None:
    """Keep the committed results' maps that this run did not make: the rig's (without ``--rig``) and
    the previous single-camera map (``single.previous``, listed under the new one for comparison),
    each marked ``carried`` so the report says it was not rerun."""
    saved = RESULTS / "mapping_field_whole_single.json"
    if not saved.is_file():
        return
    old = json.loads(saved.read_text()).get("results", {})
    if not rig and old.get("rig", {}).get("terrain"):
        res["rig"].update({k: old["rig"][k] for k in ("survey", "shots", "terrain_run", "terrain") if k in old["rig"]},
                          carried=True)
    prev = old.get("single", {})
    if prev.get("terrain") and prev.get("shots") != res["single"].get("shots"):
        res["single"]["previous"] = {k: prev.get(k) for k in ("shots", "terrain", "terrain_run")}


def _q(v):
    return "?" if v is None else v


def _cm(v):
    return "-" if v is None else f"{100 * v:.2f} cm"


def _f(v, nd=3):
    return "-" if v is None else f"{v:.{nd}f}"


def report(res: dict, m: dict, mission_note: str = "") -> str:
    si, rg = res["single"], res["rig"]
    lines = ["# The whole field with one camera (issue 12, field target)", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} when the report was written; "
             "each step's load at its start and end is in its row. **Shared with other jobs while measured: the "
             "times are pessimistic**; rerun `.venv/bin/python benchmarks/mapping_field_whole_single_bench.py --rig` "
             "on a quiet machine. Memory and the scores do not depend on the load.", "",
             "Each step is the user's command in its own process under `/usr/bin/time -v` (peak: the largest "
             "process's resident memory).", "",
             "## Maps (`heteronav terrain DIR --eval`)", "",
             "| survey | shots | pairs | flat RMSE | RMSE hazards | recall | (blocked) | precision | known | pits / hills "
             "found | missed >= 15 cm | terrain time | peak |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    prev = si.get("previous") or {}
    rows = [("single camera (tello, overlap 0.6)", si.get("terrain"), si.get("terrain_run"), si.get("shots")),
            (f"single camera, the previous flight plan ({prev.get('shots')} shots; not rerun)", prev.get("terrain"),
             prev.get("terrain_run"), prev.get("shots")),
            ("single camera, before the texture and tie-outlier gates", si.get("terrain_before"),
             si.get("terrain_before_run"), si.get("shots")),
            ("rig (0.5 m)" + ("; not rerun, from the committed results" if rg.get("carried") else ""),
             rg.get("terrain"), rg.get("terrain_run"), rg.get("shots"))]
    for name, t, run_, shots in rows:
        if not t:
            continue
        run_ = run_ or {}
        lines.append(f"| {name} | {shots} | {t.get('pairs_used')} | {_cm(t['rmse_flat_m'])} | "
                     f"{_cm(t['rmse_hazard_m'])} | {_f(t['hazard_recall'])} | {_f(t['hazard_recall_blocked'])} | "
                     f"{_f(t['hazard_precision'])} | {_f(t['known_share'], 2)} | {t['pits_detected']} / "
                     f"{t['hills_detected']} (missed {t['pits_missed']} / {t['hills_missed']}) | {t['big_missed']} | "
                     f"{run_.get('wall_s')} s (load {_q(run_.get('load_start'))}-{_q(run_.get('load_end'))}) | "
                     f"{run_.get('peak_rss_mib')} MiB |")
    if si.get("terrain", {}).get("timing_s"):
        ts = si["terrain"]["timing_s"]
        lines += ["", f"Single camera, by step (pairs.json `timing_s`): features {ts.get('features')} s for "
                  f"{ts.get('shots')} shots, matching + five-point poses {ts.get('match_pose')} s for {ts.get('pairs')} "
                  f"candidate pairs, block adjustment {ts.get('adjust')} s, depth {ts.get('depth')} s, tie + fusion "
                  f"{ts.get('tie_fuse')} s. Pairs rejected: {si['terrain'].get('pairs_rejected')}; tie "
                  f"{si['terrain'].get('tie')}; block parts {si['terrain'].get('adjustment_parts')}; marker scale "
                  f"{si['terrain'].get('marker_scale')}. Missed pit depths {si['terrain'].get('missed_pit_depths_m')}, "
                  f"hill heights {si['terrain'].get('missed_hill_heights_m')} m."]
    verdict = []
    for name, t, limit in (("single camera", si.get("terrain"), 0.10), ("rig", rg.get("terrain"), 0.05)):
        if t:
            verdict.append(f"{name}: flat RMSE {_cm(t['rmse_flat_m'])} (target {limit * 100:.0f} cm: "
                           f"{'met' if t['rmse_flat_m'] <= limit else 'not met'}), precision "
                           f"{_f(t['hazard_precision'])} (target 0.8: {'met' if t['hazard_precision'] >= 0.8 else 'not met'}), "
                           f"pits / hills of 15 cm or more missed: {t['big_missed']} "
                           f"({'met' if t['big_missed'] == 0 else 'not met'})")
    if verdict:
        lines += ["", "Targets (issue 12, field): " + "; ".join(verdict) + ". Recall counts unknown cells as "
                  "missed; the field has no recall target."]
    lines += ["", "## Surveys", "", "| survey | shots | time | peak |", "|---|---|---|---|"]
    for name, d in (("single camera", si), ("rig", rg)):
        if d.get("survey"):
            lines.append(f"| {name} | {d['shots']} | {d['survey']['wall_s']} s | {d['survey']['peak_rss_mib']} MiB |")
    if si.get("mission"):
        mi, mr = si["mission"], si["mission_run"]
        p, u = mi["path"], mi["ugv"]
        lines += ["", "## The mission on the single-camera survey (`heteronav mission --survey S`)", "",
                  mission_note, "",
                  f"{mr['wall_s']} s end to end (load {_q(mr['load_start'])}-{_q(mr['load_end'])}), peak {mr['peak_rss_mib']} MiB "
                  "(largest process).", "", "| stage | status | seconds | message |", "|---|---|---|---|"]
        for st in mi["stages"]:
            lines.append(f"| {st['name']} | {st['status']} | {round(st['seconds'] or 0, 1)} | {st.get('message') or ''} |")
        lines += ["", f"Chosen planner {mi['planner']}: path {json.dumps(p)}; drive {json.dumps(u)}; the mission's "
                  f"terrain {json.dumps(mi['terrain'])}.", "",
                  "Every compared planner against the truth: " + ", ".join(
                      f"{r['planner']} {'valid' if r.get('valid') else 'INVALID' if r.get('found') else 'no path'}"
                      f" ({r.get('hazard_cells_crossed')} crossed)" for r in mi["planners"]) + "."]
    if si.get("mission_before"):
        mi, mr = si["mission_before"], si["mission_before_run"]
        lines += ["", "An earlier mission on the same survey, before the texture and tie-outlier gates: "
                  f"{mr.get('wall_s')} s (load {_q(mr.get('load_start'))}-{_q(mr.get('load_end'))}), peak "
                  f"{mr.get('peak_rss_mib')} MiB; stages "
                  + ", ".join(f"{st['name']} {st['status']} {round(st['seconds'] or 0, 1)} s" for st in mi["stages"])
                  + f"; path {json.dumps(mi['path'])}; goal reached {mi['ugv'].get('reached_goal')}; landing "
                  f"{(mi.get('landing') or {}).get('reason')}; its terrain {json.dumps(mi['terrain'])}."]
    if si.get("plan_check"):
        lines += ["", "The mission's plan step rebuilt by this benchmark on the map of the first row (a check that needs "
                  "no mission run once its detections exist): its planning map between the start and goal the mission "
                  "detected, each path checked "
                  f"against the true hazards at the UGV's radius ({', '.join(PLAN_CHECK)}; the mission drives the "
                  "first):", "", "| planner | found | length | valid | true hazard cells crossed | closest approach |",
                  "|---|---|---|---|---|---|"]
        for r in si["plan_check"]:
            lines.append(f"| {r['planner']} | {r['found']} | {r.get('length_m', '-')} m | {r.get('valid', '-')} | "
                         f"{r.get('hazard_cells_crossed', '-')} | {r.get('min_clearance_m', '-')} m |")
    if rg.get("mission_committed"):
        c = rg["mission_committed"]
        lines += ["", f"Rig mission (not rerun here: `results/field_mission_field.json`, load "
                  f"{c['machine']['load_avg_1m_at_start']}): `{c['command']}`, {c['wall_s']} s, peak {c['peak_rss_mb']} "
                  f"MB; {'; '.join(x.strip() for x in c['stdout_tail'][-2:-1])}."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--rig", action="store_true", help="also survey and map the field with the rig")
    ap.add_argument("--reuse", action="store_true", help="skip steps whose output and log are already there")
    ap.add_argument("--no-mission", action="store_true")
    ap.add_argument("--report-only", action="store_true", help="rewrite the .md from the saved .json")
    ap.add_argument("--mission-note", default="", help="a line on the mission row (e.g. which code it ran)")
    a = ap.parse_args()
    if a.report_only:
        saved = json.loads((RESULTS / "mapping_field_whole_single.json").read_text())
        md = report(saved["results"], saved["machine"], a.mission_note or saved.get("mission_note", ""))
        write_results("mapping_field_whole_single", saved, md)
    else:
        t0 = time.perf_counter()
        res = run(a.out, a.rig, a.reuse, not a.no_mission)
        mach = machine()
        md = report(res, mach, a.mission_note)
        write_results("mapping_field_whole_single", {"benchmark": "mapping_field_whole_single", "machine": mach,
                                                      "results": res, "mission_note": a.mission_note,
                                                      "wall_s": round(time.perf_counter() - t0, 1)}, md)
    print(md)
