"""Old vs new output paths of ``heteronav.io.atomic``, side by side in one run (issue 16).

The old path (before issue 16, reproduced below from the project's own history): a temporary file
per write (``mkstemp``, ``cv2.imwrite`` / ``np.save`` / ``write_text``, ``os.replace``), and
``atomic_dir`` staging inside ``--out`` and moving files one by one. The new path: bytes encoded in
memory and written with checked ``os.write`` calls, straight into a sibling staging folder
published with one rename; single files additionally ``fsync``-ed.

Workloads (every one run old, new, old, new, ... after a warm-up; medians of ``REPEATS``):

- ``survey_folder``: 40 RGB PNG frames 640 x 480, 40 float32 .npy disparities 640 x 480, a CSV
  and two JSON files, staged and published as one folder (what ``survey`` and ``mission`` do);
- ``single_png`` / ``single_npy`` / ``single_json``: one file outside any folder output
  (``render``, ``disparity``, ``sysid log``); the new path includes an ``fsync``;
- ``read_png``: ``read_image`` of a 960 x 720 PNG (the new path reads the header first).

Run: ``python benchmarks/io_atomic_bench.py`` (about a minute). Writes into ``out/io_bench``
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

REPEATS = 5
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
def _no_fsync():
    saved = new._fsync_file, new._fsync_dir
    new._fsync_file, new._fsync_dir = (lambda *a: None), (lambda *a: None)
    try:
        yield
    finally:
        new._fsync_file, new._fsync_dir = saved


def _nosync(fn):
    def call(*a, **k):
        with _no_fsync():
            return fn(*a, **k)
    return call


NOSYNC = {k: (_nosync(v) if k != "dir" else v) for k, v in NEW.items()}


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
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> int:
    shutil.rmtree(ROOT, ignore_errors=True)
    ROOT.mkdir(parents=True)
    frames, disp = data()
    png = ROOT / "read.png"
    cv2.imwrite(str(png), cv2.resize(frames[0], (960, 720)))
    cases = {
        "survey_folder": (lambda impl, tag: survey_folder(impl, ROOT / f"survey_{tag}", frames, disp), 1),
        "single_png": (lambda impl, tag: single(impl, "png", ROOT / f"single_{tag}", frames, disp), 20),
        "single_npy": (lambda impl, tag: single(impl, "npy", ROOT / f"single_{tag}", frames, disp), 20),
        "single_json": (lambda impl, tag: single(impl, "json", ROOT / f"single_{tag}", frames, disp), 50),
        "read_png": (lambda impl, tag: impl["read"](png), 20),
    }
    impls = (("old", OLD), ("new", NEW), ("new_nosync", NOSYNC))
    for tag, _ in impls:
        (ROOT / f"single_{tag}").mkdir()
    rows = []
    for name, (fn, n) in cases.items():
        cold = {}
        for tag, impl in impls:
            cold[tag] = timed(lambda: fn(impl, tag))  # first call (includes first-touch of the folders)
        times: dict[str, list[float]] = {tag: [] for tag, _ in impls}
        for _ in range(REPEATS):  # interleaved, so a change of machine load hits all alike
            for tag, impl in impls:
                times[tag].append(timed(lambda: fn(impl, tag), n))
        med = {k: statistics.median(v) for k, v in times.items()}
        rows.append({"case": name, "calls_per_sample": n, "old_s": med["old"], "new_s": med["new"],
                     "new_without_fsync_s": med["new_nosync"], "ratio_new_over_old": med["new"] / med["old"],
                     "ratio_new_without_fsync_over_old": med["new_nosync"] / med["old"],
                     "old_cold_s": cold["old"], "new_cold_s": cold["new"],
                     "old_all_s": times["old"], "new_all_s": times["new"], "new_without_fsync_all_s": times["new_nosync"]})
        print(f"{name:14s} old {med['old'] * 1e3:9.3f} ms  new {med['new'] * 1e3:9.3f} ms  "
              f"(no fsync {med['new_nosync'] * 1e3:9.3f} ms)  ratio {med['new'] / med['old']:.3f} "
              f"/ {med['new_nosync'] / med['old']:.3f}", flush=True)
    shutil.rmtree(ROOT, ignore_errors=True)
    mach = machine()
    lines = ["# io.atomic: old vs new write paths (issue 16)", "",
             f"Measured side by side in one run, interleaved, median of {REPEATS} samples after a warm-up "
             f"(cold = the first call). Machine: {mach['platform']}, {mach['cpus']} CPUs, load average "
             f"{mach['load_avg_1m_at_start']} at the start. **The machine was shared with other jobs "
             "(loaded): rerun on a quiet machine for final figures** (`python benchmarks/io_atomic_bench.py`, "
             "about a minute).", "",
             "| case | calls/sample | old [ms] | new [ms] | new / old | new without fsync [ms] | (that) / old "
             "| old cold [ms] | new cold [ms] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['calls_per_sample']} | {r['old_s'] * 1e3:.3f} | {r['new_s'] * 1e3:.3f} | "
                     f"{r['ratio_new_over_old']:.3f} | {r['new_without_fsync_s'] * 1e3:.3f} | "
                     f"{r['ratio_new_without_fsync_over_old']:.3f} | {r['old_cold_s'] * 1e3:.3f} | "
                     f"{r['new_cold_s'] * 1e3:.3f} |")
    lines += ["", "survey_folder: 40 PNG frames 640 x 480 + 40 float32 .npy 640 x 480 + CSV + 2 JSON, one folder "
              "output. single_*: one file outside a folder output; the new path fsyncs it (durability), the old "
              "did not; the 'without fsync' column isolates the cost of the checked writes from that of the "
              "fsync. read_png: a 960 x 720 PNG; the new path reads the header first (pixel limit).", ""]
    write_results("io_atomic", {"machine": mach, "repeats": REPEATS, "rows": rows}, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
