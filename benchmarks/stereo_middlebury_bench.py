"""Stereo accuracy and speed on the 8 shared Middlebury scenes, with OpenCV anchors in the same run.

Anchors: OpenCV StereoBM (block 9) and StereoSGBM (block 5, P1 = 8 n^2, P2 = 32 n^2, grey), called as
OpenCV's samples call them, with no post-processing (the settings of ../shared/data/README.md).
Ours: SAD (thesis preset and tuned), BM/SGBM tuned with our post-processing, census-SGM, the shipped
logistic-regression patch classifier and the shipped CNN (both trained on 4 of these scenes).
Target (issue 4): best method's mean bad-2 <= 75 % of the SGBM anchor's; default method <= 0.3 s
for a 450x375 pair (cones).
Run: ``.venv/bin/python benchmarks/stereo_middlebury_bench.py`` (writes results/stereo_middlebury.*).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from _common import machine, write_results
from heteronav.perception import RAW, disparity
from heteronav.perception.evaluate import disparity_metrics, load_scene_dir, scene_dirs
from heteronav.perception.stereo import DEFAULT_METHOD

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "stereo"
RATIO_TARGET = 0.75
DEFAULT_TIME_TARGET_S = 0.3
TIME_REPEATS = 5


def anchor(kind: str):
    def run(s):
        l, r = (cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in (s.left, s.right))
        n = int(np.ceil((s.max_disp_px + 1) / 16) * 16)
        m = cv2.StereoBM_create(n, 9) if kind == "bm" else cv2.StereoSGBM_create(0, n, 5, P1=8 * 25, P2=32 * 25)
        raw = m.compute(l, r)
        d = raw.astype(np.float32) / 16
        d[raw < 0] = np.nan
        return d
    return run


def ours(method: str, **kw):
    return lambda s: disparity(s.left, s.right, method, kw.pop("max_disp", s.max_disp_px), **kw).disparity_px


METHODS = {
    "opencv_bm_anchor": anchor("bm"),
    "opencv_sgbm_anchor": anchor("sgbm"),
    "sad_thesis_preset": lambda s: disparity(s.left, s.right, preset="thesis").disparity_px,
    "sad_raw": lambda s: disparity(s.left, s.right, "sad", s.max_disp_px, post=RAW).disparity_px,
    "sad": lambda s: disparity(s.left, s.right, "sad", s.max_disp_px).disparity_px,
    "bm": lambda s: disparity(s.left, s.right, "bm", s.max_disp_px).disparity_px,
    "sgbm": lambda s: disparity(s.left, s.right, "sgbm", s.max_disp_px).disparity_px,
    "sgm_raw": lambda s: disparity(s.left, s.right, "sgm", s.max_disp_px, post=RAW).disparity_px,
    "sgm": lambda s: disparity(s.left, s.right, "sgm", s.max_disp_px).disparity_px,
    "classifier": lambda s: disparity(s.left, s.right, "classifier", s.max_disp_px).disparity_px,
    "cnn": lambda s: disparity(s.left, s.right, "cnn", s.max_disp_px).disparity_px,
}
#: Scenes the learned methods were trained on (their figures on these are not a test).
LEARNED_TRAIN = ("barn1", "bull", "poster", "sawtooth")
CNN_TIME_TARGET_S = 5.0
THESIS_CNN_BAD2 = (0.22, 0.39)


def main() -> None:
    if not DATA.is_dir():
        sys.exit(f"shared data folder {DATA} is missing")
    scenes = [load_scene_dir(d) for d in scene_dirs(DATA)]
    warm = scenes[0]
    results = {}
    for name, fn in METHODS.items():
        fn(warm)  # JIT compile / warm-up
        rows = []
        for s in scenes:
            t0 = time.perf_counter()
            est = fn(s)
            dt = time.perf_counter() - t0
            rows.append({"scene": s.name, **{k: round(v, 5) for k, v in disparity_metrics(est, s.gt_px).items()},
                         "time_s": round(dt, 4)})
        mean = {k: round(float(np.mean([r[k] for r in rows])), 5) for k in ("bad1", "bad2", "bad4", "bad2_est",
                                                                              "density", "mse", "rmse", "time_s")}
        results[name] = {"scenes": rows, "mean": mean}
    anchor_bad2 = results["opencv_sgbm_anchor"]["mean"]["bad2"]
    for n in ("classifier", "cnn"):
        unseen = [r for r in results[n]["scenes"] if r["scene"] not in LEARNED_TRAIN]
        results[n]["mean_unseen"] = {k: round(float(np.mean([r[k] for r in unseen])), 5) for k in ("bad2", "mse", "time_s")}
    ours_names = [n for n in results if not n.endswith("_anchor")]
    best = min(ours_names, key=lambda n: results[n]["mean"]["bad2"])
    ratio = results[best]["mean"]["bad2"] / anchor_bad2
    ratio_tuned = results[best]["mean"]["bad2"] / results["sgbm"]["mean"]["bad2"]
    cones = next(s for s in scenes if s.name == "cones")
    times = []
    for _ in range(TIME_REPEATS):
        t0 = time.perf_counter()
        disparity(cones.left, cones.right, None, cones.max_disp_px)
        times.append(time.perf_counter() - t0)
    default_s = statistics.median(times)
    data = {"benchmark": "stereo_middlebury", "machine": machine(), "data": str(DATA), "methods": results,
            "best_method": best, "best_over_sgbm_anchor": round(ratio, 4), "best_over_tuned_sgbm": round(ratio_tuned, 4),
            "ratio_target": RATIO_TARGET, "default_method": DEFAULT_METHOD,
            "default_time_s_450x375_median": round(default_s, 4), "default_time_target_s": DEFAULT_TIME_TARGET_S}
    names = [s.name for s in scenes]
    lines = ["# Stereo on the 8 shared Middlebury scenes", "",
             "bad-2: share of pixels with ground truth whose error exceeds 2 px; pixels with no estimate count "
             "as bad. Anchors are OpenCV called as its samples call it, with no post-processing. Data: "
             "Scharstein & Szeliski, IJCV 2002 and CVPR 2003 (Middlebury 2001 and 2003 sets).", "",
             f"Load average at start: {data['machine']['load_avg_1m_at_start']} on {data['machine']['cpus']} cores.", "",
             "| method | " + " | ".join(names) + " | mean bad-2 | mean bad-1 | mean bad-4 | mean MSE | density | mean time (s) |",
             "|---|" + "---|" * (len(names) + 6)]
    for n, r in results.items():
        by = {row["scene"]: row for row in r["scenes"]}
        m = r["mean"]
        lines.append(f"| {n} | " + " | ".join(f"{100 * by[s]['bad2']:.1f}" for s in names)
                     + f" | **{100 * m['bad2']:.2f}** | {100 * m['bad1']:.2f} | {100 * m['bad4']:.2f} | {m['mse']:.2f} | "
                       f"{m['density']:.3f} | {m['time_s']:.3f} |")
    lines += ["", f"Best: **{best}**, mean bad-2 {100 * results[best]['mean']['bad2']:.2f} % = "
                  f"**{ratio:.2f} x** the OpenCV SGBM anchor's {100 * anchor_bad2:.2f} % (target <= {RATIO_TARGET}); "
                  f"{ratio_tuned:.2f} x our tuned SGBM with post-processing.",
              f"Default method `{DEFAULT_METHOD}`: median {default_s:.3f} s for the 450x375 cones pair "
              f"(target <= {DEFAULT_TIME_TARGET_S} s), {TIME_REPEATS} runs.",
              f"Learned methods were trained on {', '.join(LEARNED_TRAIN)}; on the other four scenes the CNN's mean "
              f"bad-2 is {100 * results['cnn']['mean_unseen']['bad2']:.2f} % (thesis's CNN: "
              f"{THESIS_CNN_BAD2[0]:.2f}-{THESIS_CNN_BAD2[1]:.2f}), {results['cnn']['mean_unseen']['time_s']:.2f} s per "
              f"pair (target <= {CNN_TIME_TARGET_S} s); the classifier's {100 * results['classifier']['mean_unseen']['bad2']:.2f} %."]
    write_results("stereo_middlebury", data, "\n".join(lines) + "\n")
    print("\n".join(lines))
    assert ratio <= RATIO_TARGET, f"best/anchor bad-2 ratio {ratio:.3f} > {RATIO_TARGET}"
    assert results["cnn"]["mean_unseen"]["bad2"] < THESIS_CNN_BAD2[0]
    assert max(r["time_s"] for r in results["cnn"]["scenes"]) <= CNN_TIME_TARGET_S
    assert default_s <= DEFAULT_TIME_TARGET_S, f"default method took {default_s:.3f} s > {DEFAULT_TIME_TARGET_S} s"


if __name__ == "__main__":
    main()
