"""Scaling: time, peak memory and frames/s per stage, on 1 and 2 workers (process pool and Dask).

Surveys: the lab (12 shots) and the first 24, 48 and 96 shots of the ``field`` scene's survey
(rendered once with the executor and cached under ``out/scale_bench/``; the smaller ones are
subsets of the 96-shot folder, hard-linked). Stages, each in a fresh subprocess so its peak memory
is its own:

- ``render``: the survey's shots and rig pairs written by :func:`heteronav.sim.survey_tasks.render_survey_folder`
  (field 24 and lab), with the renderer's ray cache on and off (per-frame time, side by side);
- ``features``: SIFT per frame to ``.npz`` (:func:`heteronav.mapping.parallel_tasks.frame_features_task`);
- ``disparity``: the survey preset per rig pair (:func:`heteronav.mapping.parallel_tasks.pair_disparity_task`);
- ``stitch``: ``run_stitch`` (hybrid) as ``heteronav stitch`` runs it, on 24/48/96 field shots, for the
  growth exponent;
- ``terrain``: ``run_terrain`` as ``heteronav terrain`` runs it.

Executors: ``pool1`` / ``pool2`` (spawn process pool, 1 thread per worker), ``dask1`` / ``dask2``
(``LocalCluster`` on 127.0.0.1), each worker with one numba / OpenCV thread, so that one worker is one
core and the efficiency T1 / (2 T2) compares one core with two. Each case starts its executor and runs one tiny warm-up map
(worker start and imports: the *cold* cost, reported apart), then times the stage (*warm*).
Peak RSS is the largest sum of the resident memory of the case's process and all its children
(psutil, sampled every 50 ms), else ``getrusage`` (self + largest child).

Run: ``.venv/bin/python benchmarks/scale_bench.py`` (about 10 minutes on a loaded 2-core machine;
``--quick`` skips the 96-shot features and disparity). Writes ``results/scale.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from _common import machine, write_results

HERE = Path(__file__).resolve().parent
CACHE = HERE.parent / "out" / "scale_bench"
FIELD_SIZES = (24, 48, 96)


# --- surveys --------------------------------------------------------------------------------------

def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def subset_survey(src: Path, dst: Path, n: int) -> Path:
    """The first ``n`` shots of survey folder ``src`` (and their rig pairs) as folder ``dst``."""
    if (dst / "stereo" / "rig.json").is_file():
        return dst
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    lines = (src / "telemetry.csv").read_text().splitlines()
    keep = [ln.split(",")[0] for ln in lines[1: n + 1]]
    (tmp / "truth").mkdir(parents=True)
    (tmp / "telemetry.csv").write_text("\n".join(lines[: n + 1]) + "\n")
    poses = (src / "truth" / "poses.csv").read_text().splitlines()
    (tmp / "truth" / "poses.csv").write_text("\n".join(poses[: n + 1]) + "\n")
    for f in (src / "truth").iterdir():
        if f.name != "poses.csv":
            _link(f, tmp / "truth" / f.name)
    _link(src / "camera.json", tmp / "camera.json")
    if (src / "team.json").is_file():  # the team's stated sigmas (the mission's 0.5 m GNSS on the field)
        _link(src / "team.json", tmp / "team.json")
    for name in keep:
        _link(src / "images" / name, tmp / "images" / name)
    rig = json.loads((src / "stereo" / "rig.json").read_text())
    rig["pairs"] = [p for p in rig["pairs"] if p["left_shot"] in set(keep)]
    for p in rig["pairs"]:
        for suffix in ("_left.png", "_right.png", "_disparity.npy"):
            _link(src / "stereo" / f"{p['name']}{suffix}", tmp / "stereo" / f"{p['name']}{suffix}")
    (tmp / "stereo" / "rig.json").write_text(json.dumps(rig, indent=1))
    tmp.rename(dst)
    return dst


def prepare(workers: int = 2) -> dict[str, Path]:
    """Render (once) the lab survey and the 96-shot field survey; hard-link the 24 / 48 subsets."""
    from heteronav.parallel import make_executor
    from heteronav.sim import load_scene
    from heteronav.sim.survey_tasks import render_survey_folder

    out = {}
    for name, n in (("lab", None), ("field", max(FIELD_SIZES))):
        folder = CACHE / (name if n is None else f"{name}_{n}")
        if not (folder / "stereo" / "rig.json").is_file():
            print(f"rendering {folder} (once; cached) ...", flush=True)
            with make_executor(workers=workers, backend="pool") as ex:
                render_survey_folder(load_scene(name), folder, executor=ex, max_shots=n)
        out[name if n is None else f"field_{n}"] = folder
    for n in FIELD_SIZES[:-1]:
        out[f"field_{n}"] = subset_survey(out[f"field_{max(FIELD_SIZES)}"], CACHE / f"field_{n}", n)
    return out


# --- one case (run in a subprocess) ----------------------------------------------------------------

class PeakRSS:
    """Largest total RSS [bytes] of this process and its children while the block runs."""

    def __init__(self) -> None:
        self.peak = 0
        self.peak_self = 0  # this process alone
        self._stop = threading.Event()
        try:
            import psutil

            self._proc = psutil.Process()
        except ImportError:
            self._proc = None

    def _total(self) -> int:
        # the process tree is listed every 10th sample (0.5 s): listing it reads every process's
        # /proc entry, about 1 ms of CPU, which at 20 Hz took 2 % of a core from the workers
        self._n = getattr(self, "_n", -1) + 1
        if self._n % 10 == 0:
            self._kids = self._proc.children(recursive=True)
        total = 0
        for p in [self._proc, *self._kids]:
            try:
                rss = p.memory_info().rss
            except Exception:  # noqa: BLE001 (a child that just exited)
                continue
            total += rss
            if p is self._proc:
                self.peak_self = max(self.peak_self, rss)
        return total

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.peak = max(self.peak, self._total())

    def __enter__(self):
        if self._proc is not None:
            self.peak = self._total()
            self._t = threading.Thread(target=self._run, daemon=True)
            self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._proc is not None:
            self._stop.set()
            self._t.join()
            self.peak = max(self.peak, self._total())
        else:
            self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            self.peak = (self_kb + child_kb) * 1024
            self.peak_self = self_kb * 1024

    @property
    def method(self) -> str:
        return "psutil tree sum" if self._proc is not None else "getrusage self + largest child"


def _warm(_):
    """Tiny warm-up task: imports what the stages use in the worker."""
    import cv2  # noqa: F401

    import heteronav.mapping.pair_match  # noqa: F401
    import heteronav.mapping.parallel_tasks  # noqa: F401
    import heteronav.mapping.terrain_stream  # noqa: F401
    import heteronav.perception.stereo  # noqa: F401
    import heteronav.sim.render  # noqa: F401
    return os.getpid()


def _warm_parent() -> None:
    """The stitcher's serial numba kernels (the pose refinement) loaded in this process: a two-frame
    refinement, so that the timed stitch is warm like its workers (the load is part of *cold*)."""
    from heteronav.geometry.camera import Camera
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.mapping.frames import TelemetrySigma
    from heteronav.mapping.pair_match import PairMatch
    from heteronav.mapping.pose_refine import ground_from_pose, refine_poses

    cam = Camera.from_fov(96, 72, 60.0)
    poses = {k: world_from_nadir_camera([k * 1.0, 0.0, 5.0], 0.0, 0.0, 0.0) for k in range(2)}
    G = {k: ground_from_pose(cam.K, p.rotation, p.translation, 0.0) for k, p in poses.items()}
    uv = np.random.default_rng(0).uniform([10, 10], [60, 60], (20, 2))
    q = np.c_[uv, np.ones(len(uv))] @ (np.linalg.inv(G[1]) @ G[0]).T
    refine_poses({0: cam.K, 1: cam.K}, poses, [PairMatch(0, 1, np.eye(3), uv, q[:, :2] / q[:, 2:], len(uv))],
                 TelemetrySigma(), rng=0)


def _executor(name: str):
    """``pool1`` / ``pool2`` / ``dask1`` / ``dask2``: 1 or 2 workers of one thread each (so 1 worker = 1 core)."""
    from heteronav.parallel import DaskExecutor, PoolExecutor

    backend, workers = name[:-1], int(name[-1])
    if backend == "pool":
        return PoolExecutor(workers, threads_per_worker=1)
    return DaskExecutor(workers=workers, threads_per_worker=1)


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's live children (the workers), 0 without psutil."""
    try:
        import psutil
    except ImportError:
        return 0.0
    total = 0.0
    for p in psutil.Process().children(recursive=True):
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except Exception:  # noqa: BLE001 (a child that just exited)
            pass
    return total


def _import_stage(stage: str) -> None:
    """The stage's modules imported in this process before the clock starts (part of *cold*)."""
    import heteronav.mapping.parallel_tasks  # noqa: F401

    if stage == "stitch":
        import heteronav.mapping.stitch_stage  # noqa: F401
    elif stage == "terrain":
        import heteronav.mapping.terrain_stage  # noqa: F401
    elif stage == "render":
        import heteronav.sim.stage  # noqa: F401
        import heteronav.sim.survey_tasks  # noqa: F401


def _run_stage(case: dict, ex, survey: Path, work: Path, scene=None) -> int:
    """One timed run of the case's stage into ``work``; returns the frames (pairs, shots) done."""
    from heteronav.parallel import run_map

    stage = case["stage"]
    if stage == "features":
        from heteronav.mapping.parallel_tasks import frame_features_task

        imgs = sorted(str(p) for p in (survey / "images").glob("*.png"))
        run_map(ex, frame_features_task, imgs, label="features", out_dir=str(work))
        return len(imgs)
    if stage == "disparity":
        from heteronav.mapping.parallel_tasks import pair_disparity_task

        rig = json.loads((survey / "stereo" / "rig.json").read_text())
        tel = {ln.split(",")[0]: float(ln.split(",")[4]) for ln in (survey / "telemetry.csv").read_text().splitlines()[1:]}
        items = [(str(survey / "stereo" / f"{p['name']}_left.png"), str(survey / "stereo" / f"{p['name']}_right.png"),
                  int(np.ceil(rig["focal_px"] * p["baseline_m"] / (0.5 * tel[p["left_shot"]]))), rig["focal_px"],
                  p["baseline_m"]) for p in rig["pairs"]]
        run_map(ex, pair_disparity_task, items, label="disparity", out_dir=str(work))
        return len(items)
    if stage == "stitch":
        from heteronav.mapping.stitch_stage import run_stitch

        return run_stitch(survey, work, "hybrid", executor=ex).frames
    if stage == "terrain":
        from heteronav.mapping.terrain_stage import run_terrain

        return run_terrain(survey, work, executor=ex).pairs
    if stage == "render":
        from heteronav.sim.survey_tasks import render_survey_folder

        return render_survey_folder(scene, work, executor=ex, max_shots=case.get("max_shots")).n_shots
    raise SystemExit(f"unknown stage {stage}")


def run_case(case: dict) -> dict:
    """One case in this process: the executor started and warmed up (*cold*), then the stage run
    ``case["repeats"]`` times (default 1) back to back on the same warm executor: *warm* is the
    median, every run's time is kept (``seconds_all``), the CPU seconds are per run (the mean)."""
    import statistics

    stage, survey, exname = case["stage"], Path(case["survey"]), case["executor"]
    repeats = max(int(case.get("repeats", 1)), 1)
    work = CACHE / "work" / f"{stage}_{survey.name}_{exname}"
    shutil.rmtree(work, ignore_errors=True)
    with PeakRSS() as mem:
        t0 = time.perf_counter()
        ex = _executor(exname)
        ex.map(_warm, list(range(2 * ex.workers)), label="warm-up")
        if stage == "stitch":
            _warm_parent()
        _import_stage(stage)
        cold_s = time.perf_counter() - t0
        scene = None
        if stage == "render":
            from heteronav.sim import load_scene

            scene = load_scene(case["scene"])  # the scene's generation is not the renderer's
        times, cpu_self, cpu_kids, n = [], 0.0, 0.0, 0
        for _ in range(repeats):
            shutil.rmtree(work, ignore_errors=True)
            cpu0, kids0 = time.process_time(), _children_cpu()
            t1 = time.perf_counter()
            n = _run_stage(case, ex, survey, work, scene)
            times.append(time.perf_counter() - t1)
            cpu_self += time.process_time() - cpu0
            cpu_kids += _children_cpu() - kids0
        ex.close()
    shutil.rmtree(work, ignore_errors=True)
    warm_s = statistics.median(times)
    return {**case, "survey": survey.name, "frames": n, "cold_start_s": round(cold_s, 3), "seconds": round(warm_s, 3),
            "seconds_all": [round(t, 3) for t in times], "frames_per_s": round(n / warm_s, 3),
            "peak_rss_mb": round(mem.peak / 2**20, 1), "rss_method": mem.method,
            "cpu_self_s": round(cpu_self / repeats, 3), "cpu_workers_s": round(cpu_kids / repeats, 3)}


def _subprocess_case(case: dict) -> dict:
    print(f"  {case['stage']:9s} {Path(case['survey']).name:9s} {case['executor']} ...", end=" ", flush=True)
    res = subprocess.run([sys.executable, __file__, "--case", json.dumps(case)], capture_output=True, text=True,
                         cwd=HERE, timeout=1800)
    if res.returncode != 0:
        print("FAILED")
        return {**case, "survey": Path(case["survey"]).name, "error": res.stderr.strip().splitlines()[-1:]}
    row = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"{row['seconds']:.1f} s, {row['frames_per_s']:.2f} frames/s, {row['peak_rss_mb']:.0f} MB", flush=True)
    return row


# --- the ray cache, in-process ---------------------------------------------------------------------

def ray_cache_rows(repeats: int = 5) -> list[dict]:
    """Median per-frame render time [s] with and without the ray cache, same frames, same process."""
    import statistics

    from heteronav.geometry import Camera
    from heteronav.sim import load_scene
    from heteronav.sim.render import camera_rays, clear_ray_cache, render, skip_map
    from heteronav.sim.survey import plan_survey, scene_camera

    rows = []
    for name in ("lab", "field"):
        scene = load_scene(name)
        cam = scene_camera(scene)
        skip = skip_map(scene)
        shots = plan_survey(scene, cam, scene.config.survey)
        poses = [s.world_from_camera() for s in shots[:repeats]]
        for label, c in (("ideal", cam), ("distorted", Camera.from_fov(cam.width, cam.height,
                                                                       np.rad2deg(cam.hfov_rad), [-0.15, 0.04, 0, 0, 0]))):
            render(scene, c, poses[0], skip=skip)  # warm-up: JIT and the cache's first fill
            times = {}
            for cached in (False, True):
                t = []
                for p in poses:
                    if not cached:
                        clear_ray_cache()
                    t0 = time.perf_counter()
                    render(scene, c, p, skip=skip, cache_rays=cached)
                    t.append(time.perf_counter() - t0)
                times[cached] = statistics.median(t)
            rays_t = []
            for _ in range(3):
                t0 = time.perf_counter()
                camera_rays(c, cache=False)
                rays_t.append(time.perf_counter() - t0)
            rows.append({"scene": name, "camera": label, "size": f"{c.width}x{c.height}",
                         "uncached_s": round(times[False], 4), "cached_s": round(times[True], 4),
                         "speedup": round(times[False] / times[True], 3),
                         "rays_alone_s": round(statistics.median(rays_t), 4)})
            print(f"  rays {name} {label}: {times[False]:.3f} s -> {times[True]:.3f} s", flush=True)
    return rows


# --- report ----------------------------------------------------------------------------------------

def _efficiency(rows, stage, survey, a, b):
    r = {x["executor"]: x for x in rows if x["stage"] == stage and x["survey"] == survey and "seconds" in x}
    if a in r and b in r:
        return round(r[a]["seconds"] / (2 * r[b]["seconds"]), 3)
    return None


def _cpu_estimate(rows, stage, survey, kind):
    """T1 / (2 T2) predicted from the CPU seconds of the 1- and 2-worker rows: T = this process's CPU
    + the workers' CPU / workers (each row's own seconds; None without them)."""
    r = {x["executor"]: x for x in rows if x["stage"] == stage and x["survey"] == survey and "cpu_self_s" in x}
    a, b = r.get(f"{kind}1"), r.get(f"{kind}2")
    if a is None or b is None:
        return None
    t1 = a["cpu_self_s"] + a["cpu_workers_s"]
    t2 = b["cpu_self_s"] + b["cpu_workers_s"] / 2
    return round(t1 / (2 * t2), 3) if t2 > 0 else None


def _exponent(rows, stage, executor):
    pts = [(x["frames"], x["seconds"]) for x in rows
           if x["stage"] == stage and x["executor"] == executor and x["survey"].startswith("field_") and "seconds" in x]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts, float)).T
    return round(float(np.polyfit(n, t, 1)[0]), 3)


def candidate_pair_counts() -> dict[str, int]:
    """Hybrid stitching's candidate pairs of each cached field survey (its footprint overlaps)."""
    from heteronav.mapping.priors import candidate_pairs, prior_ground_from_image
    from heteronav.mapping.register_config import RegistrationConfig
    from heteronav.mapping.stitch_stage import load_sim_survey

    cfg, out = RegistrationConfig(), {}
    for n in FIELD_SIZES:
        folder = CACHE / f"field_{n}"
        if not (folder / "telemetry.csv").is_file():
            continue
        sv = load_sim_survey(folder)
        pri = {k: prior_ground_from_image(f) for k, f in enumerate(sv.frames)}
        out[f"field_{n}"] = len(candidate_pairs(sv.frames, pri, "hybrid", cfg))
    return out


def _exponent_vs(rows, stage, executor, size: dict) -> float | None:
    pts = [(size[x["survey"]], x["seconds"]) for x in rows
           if x["stage"] == stage and x["executor"] == executor and x["survey"] in size and "seconds" in x]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts, float)).T
    return round(float(np.polyfit(n, t, 1)[0]), 3)


def main(quick: bool, resume: bool = False) -> None:
    t_all = time.perf_counter()
    t_all_wall = time.time()
    m = machine()
    surveys = prepare()
    F = {n: str(surveys[f"field_{n}"]) for n in FIELD_SIZES}
    cases = []
    for ex in ("pool1", "pool2"):
        cases.append({"stage": "render", "survey": str(CACHE / "field_24"), "scene": "field", "max_shots": 24, "executor": ex})
    for ex in ("pool1", "pool2", "dask1"):
        for st in ("features", "disparity"):
            if ex == "dask1" and st == "disparity":
                continue
            cases.append({"stage": st, "survey": F[24], "executor": ex})
    # (the order puts the figures the issue asks for first: a run cut short still has them)
    # growth with the survey on 2 workers: 24, 48, 96 shots; then the whole stages on 1 worker
    for n in FIELD_SIZES:
        for st in ("stitch", "terrain"):
            cases.append({"stage": st, "survey": F[n], "executor": "pool2"})
    for ex in ("pool1", "dask1", "dask2"):
        for st in ("stitch", "terrain"):
            cases.append({"stage": st, "survey": F[48], "executor": ex})
    for ex in ("dask1", "dask2"):
        cases.append({"stage": "disparity", "survey": F[24], "executor": ex})
    cases.append({"stage": "features", "survey": F[24], "executor": "dask2"})
    for n in FIELD_SIZES[1:]:
        if not (quick and n == max(FIELD_SIZES)):
            for st in ("features", "disparity"):
                cases.append({"stage": st, "survey": F[n], "executor": "pool2"})
    for st in ("stitch", "terrain"):
        cases.append({"stage": st, "survey": str(surveys["lab"]), "executor": "pool2"})
    partial = CACHE / "partial.json"
    if resume and partial.is_file():
        saved = json.loads(partial.read_text())
        rays, rows = saved["ray_cache"], saved["cases"]
    else:
        print("ray cache:", flush=True)
        rays, rows = ray_cache_rows(), []
    print("stages:", flush=True)
    for c in cases[len(rows):]:
        rows.append(_subprocess_case(c))
        partial.write_text(json.dumps({"ray_cache": rays, "cases": rows, "planned": len(cases),
                                       "started": t_all_wall}))  # a crash loses nothing measured
    report(rays, rows, quick, round(time.perf_counter() - t_all, 1), m, len(cases))


def _stage_row(r: dict) -> str:
    """One case as a row of the stages table."""
    if "error" in r:
        return f"| {r['stage']} | {r['survey']} | {r['executor']} | failed: {r['error']} | | | | |"
    return (f"| {r['stage']} | {r['survey']} | {r['executor']} | {r['frames']} | {r['cold_start_s']} | "
            f"{r['seconds']} | {r['frames_per_s']} | {r['peak_rss_mb']} |")


def report(rays: list, rows: list, quick: bool, total_s: float, m: dict, planned: int) -> None:
    """Write results/scale.json and .md from the measured rows."""
    eff = {f"{st}/{sv}/{kind}": _efficiency(rows, st, sv, f"{kind}1", f"{kind}2")
           for st in ("render", "features", "disparity", "terrain", "stitch") for sv in ("field_24", "field_48", "lab")
           for kind in ("pool", "dask")}
    eff = {k: v for k, v in eff.items() if v is not None}
    expo = {st: _exponent(rows, st, "pool2") for st in ("features", "disparity", "terrain", "stitch")}
    data = {"benchmark": "scale", "machine": m, "quick": quick, "total_s": total_s, "cases_planned": planned,
            "ray_cache": rays, "cases": rows, "parallel_efficiency": eff, "growth_exponent_pool2": expo}
    lines = ["# Scaling: time, peak memory and frames/s per stage, 1 and 2 workers", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start "
             "(**shared with other jobs while measured: timings are noisy and pessimistic**; rerun on a quiet "
             "machine with `.venv/bin/python benchmarks/scale_bench.py`). "
             f"Whole run: {data['total_s']} s; {len(rows)} of {planned} planned cases measured. "
             "Frames are 960x720 (lab and field cameras).", "",
             "Each row is one subprocess: *cold* = executor start + a warm-up map (worker spawn, imports); "
             "*warm* = the stage itself. Peak RSS = largest sum over the process and its workers "
             f"({rows[0].get('rss_method', '?') if rows else '?'}). `pool1`/`pool2`: spawn process pool with 1 or 2 "
             "worker processes, 1 OpenCV/numba thread each; `dask1`/`dask2`: Dask LocalCluster on 127.0.0.1.", "",
             "## Renderer ray cache (per-frame render time, same process, median of 5 frames)", "",
             "| scene | camera | size | rays recomputed (s) | rays cached (s) | speed-up | the rays alone (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in rays:
        lines.append(f"| {r['scene']} | {r['camera']} | {r['size']} | {r['uncached_s']} | {r['cached_s']} | "
                     f"{r['speedup']}x | {r.get('rays_alone_s', 'n/a')} |")
    lines += ["", "The saving per frame is the time of the rays alone (undistorting every pixel); the whole-frame "
              "columns are noisy on a shared machine."]
    lines += ["", "## Stages", "",
              "| stage | survey | executor | frames | cold (s) | warm (s) | frames/s | peak RSS (MB) |",
              "|---|---|---|---|---|---|---|---|"]
    lines += [_stage_row(r) for r in rows]
    lines += ["", "## Parallel efficiency on 2 workers (T1 / (2 T2), warm times; target 0.8)", "",
              "| stage / survey / executor | efficiency |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in eff.items()]
    pairs = candidate_pair_counts()
    data["candidate_pairs"] = pairs
    per_pair = _exponent_vs(rows, "stitch", "pool2", pairs)
    data["stitch_exponent_vs_candidate_pairs"] = per_pair
    lines += ["", "## Growth with the number of frames (field 24 / 48 / 96 shots, pool2)", "",
              "Exponent b of a least-squares fit time ~ frames^b (1 = linear).", "",
              "| stage | exponent |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in expo.items()]
    lines += ["", "Hybrid stitching's candidate pairs (footprints overlapping by >= 10 %, the 2 best per image side): "
              + ", ".join(f"{k}: {v}" for k, v in pairs.items())
              + f". Stitch time against the candidate pairs: exponent {per_pair}."]
    mem = {}
    for st in ("features", "disparity", "terrain", "stitch"):
        r = {x["survey"]: x for x in rows if x["stage"] == st and x["executor"] == "pool2" and "peak_rss_mb" in x}
        if "field_24" in r and "field_96" in r:
            mem[st] = (r["field_24"]["peak_rss_mb"], r["field_96"]["peak_rss_mb"],
                       round(r["field_96"]["peak_rss_mb"] / r["field_24"]["peak_rss_mb"], 3))
    data["memory_growth_24_to_96"] = mem
    lines += ["", "## Peak memory when the survey grows 4x (field 24 -> 96 shots, pool2; target <= 1.2x)", "",
              "| stage | 24 shots (MB) | 96 shots (MB) | growth |", "|---|---|---|---|"]
    lines += [f"| {k} | {a} | {b} | {g}x |" for k, (a, b, g) in mem.items()]
    lines += ["", "The 24/48/96-shot subsets of the field survey (its first flight lines) stand in for a survey "
              "whose area grows 4x; the full 288-shot field mission is `benchmarks/field_mission_bench.py` "
              "(`results/field_mission_field.md`)."]
    write_results("scale", data, "\n".join(lines) + "\n")
    print("\n".join(lines))


#: The stages of ``--efficiency`` measured on a 2-worker Dask LocalCluster too (after the pool rows).
DASK_EFFICIENCY_STAGES = ("features", "stitch", "disparity")
#: Timed runs per ``--efficiency`` row (the median is the row's time): the short stages (3-12 s) are
#: run 3 times on the same warm executor; terrain and disparity (10-20 s) once.
EFFICIENCY_REPEATS = {"render": 3, "features": 3, "stitch": 3}


def efficiency(survey_n: int = 24, render_shots: int = 12, dask: bool = True) -> None:
    """A short run: each stage on 1 and then 2 pool workers back to back (so both see the same load),
    then features, stitch and disparity on a 1- and a 2-worker Dask LocalCluster, with the load
    average beside each row; writes ``results/scale_efficiency.json`` and ``.md``."""
    m = machine()
    t0 = time.perf_counter()
    prepare()
    sv = str(CACHE / f"field_{survey_n}")
    runs = [(st, ex) for st in ("render", "features", "stitch", "terrain", "disparity") for ex in ("pool1", "pool2")]
    if dask:
        runs += [(st, ex) for st in DASK_EFFICIENCY_STAGES for ex in ("dask1", "dask2")]
    rows = []
    for st, ex in runs:
        case = {"stage": st, "survey": sv, "executor": ex, "repeats": EFFICIENCY_REPEATS.get(st, 1)}
        if st == "render":
            case.update(scene="field", max_shots=render_shots)
        load0 = round(os.getloadavg()[0], 2)
        row = _subprocess_case(case)
        row["load_avg_1m"] = (load0, round(os.getloadavg()[0], 2))
        rows.append(row)
    eff = {st: _efficiency(rows, st, f"field_{survey_n}", "pool1", "pool2")
           for st in ("render", "features", "stitch", "terrain", "disparity")}
    eff_dask = {st: _efficiency(rows, st, f"field_{survey_n}", "dask1", "dask2") for st in DASK_EFFICIENCY_STAGES}
    eff_dask = {k: v for k, v in eff_dask.items() if v is not None}
    est = {f"{st}/{kind}": _cpu_estimate(rows, st, f"field_{survey_n}", kind)
           for st in ("render", "features", "stitch", "terrain", "disparity") for kind in ("pool", "dask")}
    est = {k: v for k, v in est.items() if v is not None}
    data = {"benchmark": "scale_efficiency", "machine": m, "cases": rows, "parallel_efficiency_pool": eff,
            "parallel_efficiency_dask": eff_dask, "cpu_estimate_efficiency": est,
            "total_s": round(time.perf_counter() - t0, 1)}
    loads = [x for r in rows for x in r.get("load_avg_1m", ())]
    lines = ["# Parallel efficiency on 2 workers (pool and Dask LocalCluster), stage by stage, back to back", "",
             f"Machine: {m['cpus']} CPUs, load average {m['load_avg_1m_at_start']} at start, "
             f"{min(loads, default=0)} to {max(loads, default=0)} during the run (**shared with other "
             "jobs: each row's load average at its start and end is beside it; with other jobs on both cores a "
             "second worker cannot get a second core, so these efficiencies are lower bounds**). Rerun: "
             "`.venv/bin/python benchmarks/scale_bench.py --efficiency`. "
             f"Survey: the first {survey_n} field shots (render: {render_shots} shots); 1 OpenCV / numba / BLAS "
             "thread per worker; `dask1` / `dask2`: a LocalCluster of 1 / 2 worker processes of one thread on "
             f"127.0.0.1. Each row is a fresh process: *cold* = executor start and a warm-up map, the stage's "
             f"imports in this process (and, for stitch, its numba kernels); *warm* = the stage, run "
             + ", ".join(f"{st} {k} times" for st, k in EFFICIENCY_REPEATS.items())
             + " back to back on the same warm executor (the median; every run in the last column), the others once; "
             "the 1- and 2-worker rows of a stage run one after the other. CPU seconds are per run. "
             f"Whole run {data['total_s']} s.", "",
             "| stage | survey | executor | frames | cold (s) | warm (s) | frames/s | peak RSS (MB) | load at start / end "
             "| CPU s: this process / workers | runs (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [_stage_row(r) + f" {r['load_avg_1m'][0]} / {r['load_avg_1m'][1]} | "
              f"{r.get('cpu_self_s', '')} / {r.get('cpu_workers_s', '')} | "
              f"{', '.join(str(t) for t in r.get('seconds_all', []))} |" for r in rows]
    lines += ["", "Efficiency T1 / (2 T2) (target 0.8), pool: " + ", ".join(f"{k} {v}" for k, v in eff.items())]
    if eff_dask:
        lines += ["", "Dask LocalCluster: " + ", ".join(f"{k} {v}" for k, v in eff_dask.items())]
    if est:
        lines += ["", "What the CPU seconds predict for a machine with two free cores (a model, not a measurement: "
                  "T = this process's CPU + the workers' CPU / workers, i.e. no time lost waiting for the slowest "
                  "task; it does not depend on the load the way wall times do): "
                  + ", ".join(f"{k} {v}" for k, v in est.items())]
    lines.append("")
    write_results("scale_efficiency", data, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--efficiency", action="store_true",
                    help="only the 1- and 2-worker rows of each stage on 24 field shots, pool and Dask (a few minutes)")
    ap.add_argument("--no-dask", action="store_true", help="with --efficiency: the pool rows only")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="skip the 96-shot features and disparity")
    ap.add_argument("--resume", action="store_true", help="keep the rows of an interrupted run (out/scale_bench/partial.json)")
    ap.add_argument("--report-only", action="store_true", help="write the report from out/scale_bench/partial.json")
    ap.add_argument("--prepare-only", action="store_true", help="render the cached surveys and stop")
    a = ap.parse_args()
    if a.case:
        print(json.dumps(run_case(json.loads(a.case))))
    elif a.report_only:
        saved = json.loads((CACHE / "partial.json").read_text())
        report(saved["ray_cache"], saved["cases"], a.quick, round(time.time() - saved.get("started", time.time()), 1),
               machine(), saved.get("planned", len(saved["cases"])))
    elif a.prepare_only:
        print(prepare())
    elif a.efficiency:
        efficiency(dask=not a.no_dask)
    else:
        main(a.quick, a.resume)
