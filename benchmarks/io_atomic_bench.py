"""Old vs new output paths of ``heteronav.io.atomic``, side by side in one run (issue 16).

The old path (before issue 16, reproduced below from the project's own history): a temporary file
per write (``mkstemp``, ``cv2.imwrite`` / ``np.save`` / ``write_text``, ``os.replace``), and
``atomic_dir`` staging inside ``--out`` and moving files one by one. The new path: bytes encoded in
memory and written with checked ``os.write`` calls, straight into a sibling staging folder
published with one rename; single files through one descriptor (temporary file, ``fstat`` size
check, rename). ``fsync`` is opt-in (``HETERONAV_FSYNC=1``): measured as a third column, not part of
the default path.

Workloads (every one run old, new, old, new, ... after a warm-up; medians of ``REPEATS``):

- ``survey_folder``: 40 RGB PNG frames 640 x 480, 40 float32 .npy disparities 640 x 480, a CSV
  and two JSON files, staged and published as one folder (what ``survey`` and ``mission`` do);
- ``single_png`` / ``single_npy`` / ``single_json``: one file outside any folder output
  (``render``, ``disparity``, ``sysid log``);
- ``read_png`` / ``read_jpg``: ``read_image`` of a 960 x 720 image (the new path reads the header
  from the file's first bytes and checks the pixel limit before ``cv2.imread``).

A fourth column, ``old`` run a second time, gives the noise floor of the same run (A/A ratio).
Ratios are medians over the interleaved samples of (new sample) / (old sample of the same round).

Run: ``python benchmarks/io_atomic_bench.py`` (about two minutes; ``--repeats N``). Writes into ``out/io_bench``
(ignored) on the repository's file system, and ``benchmarks/results/io_atomic.{json,md}``.
"""

from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.io import atomic as new  # noqa: E402

REPEATS = 15
N_FRAMES = 40
ROOT = Path(__file__).resolve().parents[1] / "out" / "io_bench"


# ------------------------------------------------------------------ the old path (before issue 16)

@contextmanager
def old_atomic_path(path):
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.stem}.", suffix=f".tmp{final.suffix}", dir=final.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o644)
    try:
        yield tmp_path
        os.replace(tmp_path, final)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def old_write_text(path, text):
    with old_atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def old_write_json(path, obj):
    import json
    old_write_text(path, json.dumps(new._finite_json(obj), indent=2, default=new._json_default, allow_nan=False) + "\n")


def old_write_npy(path, array):
    with old_atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, np.asarray(array))


def old_write_image(path, image):
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    with old_atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise RuntimeError("imwrite failed")


@contextmanager
def old_atomic_dir(path):
    final = Path(path)
    final.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".staging.", dir=final))
    try:
        yield staging
        moves = [(src, final / src.relative_to(staging)) for src in sorted(staging.rglob("*")) if src.is_file()]
        for src, dst in moves:
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def old_read_image(path):
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


OLD = {"dir": old_atomic_dir, "image": old_write_image, "npy": old_write_npy, "json": old_write_json,
       "text": old_write_text, "read": old_read_image}
NEW = {"dir": lambda p: new.atomic_dir(p, "--out"), "image": new.write_image, "npy": new.write_npy,
       "json": new.write_json, "text": new.write_text, "read": lambda p: new.read_image(p, "image")}


@contextmanager
def _fsync_on():
    saved = os.environ.get(new.FSYNC_ENV)
    os.environ[new.FSYNC_ENV] = "1"
    try:
        yield
    finally:
        if saved is None:
            del os.environ[new.FSYNC_ENV]
        else:
            os.environ[new.FSYNC_ENV] = saved


def _synced(fn):
    def call(*a, **k):
        with _fsync_on():
            return fn(*a, **k)
    return call


SYNCED = {k: _synced(v) for k, v in NEW.items()}


# ------------------------------------------------------------------ workloads

def data():
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    frames = [cv2.resize(np.roll(base, k, axis=1), (640, 480), interpolation=cv2.INTER_CUBIC) for k in range(N_FRAMES)]
    disp = [rng.normal(20, 2, (480, 640)).astype(np.float32) for _ in range(N_FRAMES)]
    return frames, disp


def survey_folder(impl, out, frames, disp):
    with impl["dir"](out) as stage:
        for k, (f, d) in enumerate(zip(frames, disp)):
            impl["image"](stage / "images" / f"shot_{k:04d}.png", f)
            impl["npy"](stage / "stereo" / f"pair_{k:04d}_disparity.npy", d)
        impl["text"](stage / "telemetry.csv", "image,t_s\n" + "".join(f"shot_{k:04d}.png,{k}\n" for k in range(N_FRAMES)))
        impl["json"](stage / "camera.json", {"K": np.eye(3), "width": 640})
        impl["json"](stage / "stereo" / "rig.json", {"pairs": list(range(N_FRAMES))})


def single(impl, kind, out, frames, disp):
    if kind == "png":
        impl["image"](out / "view.png", frames[0])
    elif kind == "npy":
        impl["npy"](out / "disparity.npy", disp[0])
    else:
        impl["json"](out / "metrics.json", {"rms": 0.1, "values": list(range(200))})


def timed(fn, n=1):
    """(wall, CPU) seconds per call: wall clock, and this process's user + system CPU time, which a
    loaded machine disturbs less (waiting for the CPU is not counted; waiting for the disk neither)."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n, (time.process_time() - c0) / n


IMPLS = (("old", OLD), ("new", NEW), ("old_again", OLD), ("new_fsync", SYNCED))


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=REPEATS)
    args = ap.parse_args(argv)
    os.environ.pop(new.FSYNC_ENV, None)  # the default path: no fsync
    load_start = os.getloadavg()[0]
    shutil.rmtree(ROOT, ignore_errors=True)
    ROOT.mkdir(parents=True)
    frames, disp = data()
    png, jpg = ROOT / "read.png", ROOT / "read.jpg"
    big = cv2.resize(frames[0], (960, 720))
    cv2.imwrite(str(png), big)
    cv2.imwrite(str(jpg), big)
    cases = {
        "survey_folder": (lambda impl, tag: survey_folder(impl, ROOT / f"survey_{tag}", frames, disp), 1),
        "single_png": (lambda impl, tag: single(impl, "png", ROOT / f"single_{tag}", frames, disp), 20),
        "single_npy": (lambda impl, tag: single(impl, "npy", ROOT / f"single_{tag}", frames, disp), 100),
        "single_json": (lambda impl, tag: single(impl, "json", ROOT / f"single_{tag}", frames, disp), 200),
        "read_png": (lambda impl, tag: impl["read"](png), 20),
        "read_jpg": (lambda impl, tag: impl["read"](jpg), 40),
    }
    for tag, _ in IMPLS:
        (ROOT / f"single_{tag}").mkdir()
    rows = []
    for name, (fn, n) in cases.items():
        cold = {}
        for tag, impl in IMPLS:
            cold[tag] = timed(lambda: fn(impl, tag))  # first call (includes first-touch of the folders)
        for tag, impl in IMPLS:  # warm-up
            timed(lambda: fn(impl, tag), n)
        walls: dict[str, list[float]] = {tag: [] for tag, _ in IMPLS}
        cpus: dict[str, list[float]] = {tag: [] for tag, _ in IMPLS}
        for _ in range(args.repeats):  # interleaved, so a change of machine load hits all alike
            for tag, impl in IMPLS:
                w, c = timed(lambda: fn(impl, tag), n)
                walls[tag].append(w)
                cpus[tag].append(c)
        med = {k: statistics.median(v) for k, v in walls.items()}
        cmed = {k: statistics.median(v) for k, v in cpus.items()}

        def ratio(tag, t=walls):
            return statistics.median(a / b for a, b in zip(t[tag], t["old"]))

        rows.append({"case": name, "calls_per_sample": n, "old_s": med["old"], "new_s": med["new"],
                     "old_again_s": med["old_again"], "new_fsync_s": med["new_fsync"],
                     "ratio_new_over_old": ratio("new"), "ratio_old_again_over_old": ratio("old_again"),
                     "ratio_new_fsync_over_old": ratio("new_fsync"),
                     "old_cpu_s": cmed["old"], "new_cpu_s": cmed["new"],
                     "cpu_ratio_new_over_old": ratio("new", cpus), "cpu_ratio_old_again_over_old": ratio("old_again", cpus),
                     "old_cold_s": cold["old"][0], "new_cold_s": cold["new"][0],
                     "wall_s": walls, "cpu_s": cpus})
        print(f"{name:14s} old {med['old'] * 1e3:9.3f} ms  new {med['new'] * 1e3:9.3f} ms  ratio {ratio('new'):.3f}"
              f" (A/A {ratio('old_again'):.3f}); CPU ratio {ratio('new', cpus):.3f} (A/A {ratio('old_again', cpus):.3f});"
              f" fsync on {med['new_fsync'] * 1e3:9.3f} ms", flush=True)
    shutil.rmtree(ROOT, ignore_errors=True)
    mach = machine()
    mach["load_avg_1m_at_start"] = round(load_start, 2)
    mach["load_avg_1m_at_end"] = round(os.getloadavg()[0], 2)
    worst = max(r["ratio_new_over_old"] for r in rows)
    worst_cpu = max(r["cpu_ratio_new_over_old"] for r in rows)
    lines = ["# io.atomic: old vs new write and read paths (issue 16)", "",
             f"Measured side by side in one run, interleaved (old, new, old again, new with fsync, repeated), "
             f"{args.repeats} samples after a warm-up (cold = the first call). Ratios are the median over the "
             "rounds of (sample / old sample of the same round); 'old again / old' (A/A) is the noise floor of "
             "this run. Wall clock and this process's CPU time (user + system: waiting for a CPU taken by "
             f"another job is not counted). Machine: {mach['platform']}, {mach['cpus']} CPUs, load average "
             f"{mach['load_avg_1m_at_start']} at the start and {mach['load_avg_1m_at_end']} at the end (shared "
             "with other jobs; rerun on a quiet machine for final figures: `python benchmarks/io_atomic_bench.py`, "
             "about two minutes).", "",
             f"Largest new / old: **{worst:.3f}** wall, **{worst_cpu:.3f}** CPU (target <= 1.05).", "",
             "| case | calls/sample | old [ms] | new [ms] | new / old | A/A | CPU new / old | CPU A/A "
             "| new, HETERONAV_FSYNC=1 [ms] | (that) / old | old cold [ms] | new cold [ms] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['calls_per_sample']} | {r['old_s'] * 1e3:.3f} | {r['new_s'] * 1e3:.3f} | "
                     f"{r['ratio_new_over_old']:.3f} | {r['ratio_old_again_over_old']:.3f} | "
                     f"{r['cpu_ratio_new_over_old']:.3f} | {r['cpu_ratio_old_again_over_old']:.3f} | "
                     f"{r['new_fsync_s'] * 1e3:.3f} | {r['ratio_new_fsync_over_old']:.3f} | "
                     f"{r['old_cold_s'] * 1e3:.3f} | {r['new_cold_s'] * 1e3:.3f} |")
    lines += ["", "survey_folder: 40 PNG frames 640 x 480 + 40 float32 .npy 640 x 480 + CSV + 2 JSON, one folder "
              "output. single_*: one file outside a folder output (times per call). The default new path does not "
              "fsync (the rename is atomic against interrupts and crashes of the process); the HETERONAV_FSYNC=1 "
              "column is the opt-in durability against a power cut, which the old path never had. read_*: "
              "`read_image` of a 960 x 720 image vs `cv2.imread` + BGR->RGB; the new path first reads the header "
              "from the file's first bytes (pixel limit; a FIFO is never opened for a blocking read), then `cv2.imread`. "
              "single_npy: the new path writes the .npy header and the array's own memory with checked writes "
              "(the bytes of `np.save`).", ""]
    write_results("io_atomic", {"machine": mach, "repeats": args.repeats, "rows": rows}, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
