"""The thesis's learned patch similarity (3.1.2.1) reproduced: classifiers as a stereo matching cost.

Train on 4 Middlebury 2001 scenes (barn1, bull, poster, sawtooth), test on 2 (venus, tsukuba), as
the thesis did. Classification metrics on the test pairs for block sizes 7, 11, 15 and both
features; disparity maps (winner takes all on 1 - P(match), then the thesis's 5x5 median) for block 7
with every classifier, and blocks 11 and 15 for the tree. Baseline: SAD block 7, winner takes all.
Also writes the shipped model ``src/heteronav/data/stereo_patch_logreg.json`` (block 7, |L - R|).
Run: ``.venv/bin/python benchmarks/stereo_classifier_bench.py`` (a few minutes on 2 cores).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from _common import machine, write_results
from heteronav.io.atomic import write_json
from heteronav.perception import PostProcess, disparity
from heteronav.perception.evaluate import disparity_metrics, load_scene_dir
from heteronav.perception.learned import (THESIS_ADABOOST_GRID, THESIS_BLOCKS, fit_patch_model, patch_pairs,
                                          save_linear_model)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "stereo"
SHIPPED = Path(__file__).resolve().parents[1] / "src" / "heteronav" / "data" / "stereo_patch_logreg.json"
TRAIN = ("barn1", "bull", "poster", "sawtooth")
TEST = ("venus", "tsukuba")
PER_SCENE = 5000
SEED = 20240501
MEDIAN = PostProcess(lr_max_diff_px=None, speckle_size_px=0, fill=False, median_size_px=5)
THESIS_FIG_3_6 = {"mnb": (0.62, 0.62, 0.60, 0.60), "gnb": (0.99, 1.0, 0.99, 0.99), "tree": (0.99, 0.99, 0.98, 0.98),
                  "logreg": (0.99, 0.99, 1.00, 0.99)}
THESIS_FIG_3_5 = {(1.0, 50): (0.9998, 0.9996, 1.0, 0.9998), (1.0, 20): (0.9992, 0.9986, 0.9999, 0.9992),
                  (1.0, 5): (0.9914, 0.9855, 0.9975, 0.9915), (0.5, 50): (0.9996, 0.9992, 1.0, 0.9996),
                  (0.5, 20): (0.9987, 0.9975, 0.9999, 0.9987), (0.5, 5): (0.9894, 0.9808, 0.9984, 0.9895)}
THESIS_FIG_3_7 = {"baseline": 3031, "mnb": 1753, "gnb": 1588, "tree": 915}


def scores(model, data) -> dict:
    from sklearn.metrics import accuracy_score, f1_score, precision_score, recall_score

    pred = (model.predict_match(data.X) >= 0.5).astype(np.int8)
    return {"accuracy": accuracy_score(data.y, pred), "precision": precision_score(data.y, pred, zero_division=0),
            "recall": recall_score(data.y, pred), "f1": f1_score(data.y, pred)}


def disp_scores(scenes, **kw) -> dict:
    out = {}
    for s in scenes:
        t0 = time.perf_counter()
        d = disparity(s.left, s.right, max_disp=s.max_disp_px, **kw).disparity_px
        m = disparity_metrics(d, s.gt_px)
        out[s.name] = {"mse": m["mse"], "bad2": m["bad2"], "time_s": time.perf_counter() - t0}
    return out


def main() -> None:
    if not DATA.is_dir():
        sys.exit(f"shared data folder {DATA} is missing")
    train = [load_scene_dir(DATA / n) for n in TRAIN]
    test = [load_scene_dir(DATA / n) for n in TEST]
    rng = np.random.default_rng(SEED)
    cls_rows, disp_rows, shipped = [], [], None
    models = [("mnb", {}), ("gnb", {}), ("tree", {}), ("logreg", {})] + [
        ("adaboost", {"learning_rate": lr, "n_estimators": ne}) for lr, ne in THESIS_ADABOOST_GRID]
    t_all = time.perf_counter()
    for block in THESIS_BLOCKS:
        for feature in ("absdiff", "concat"):
            tr = patch_pairs(train, block, feature, PER_SCENE, rng=rng)
            te = patch_pairs(test, block, feature, PER_SCENE, rng=rng)
            grid = models if block == 7 else models[:4] + [("adaboost", {"learning_rate": 1.0, "n_estimators": 50})]
            for name, params in grid:
                t0 = time.perf_counter()
                model = fit_patch_model(tr, name, rng, **params)
                fit_s = time.perf_counter() - t0
                label = name if not params else f"adaboost(lr={params['learning_rate']}, ne={params['n_estimators']})"
                row = {"block": block, "feature": feature, "model": label, "n_train": int(tr.y.size),
                       "n_test": int(te.y.size), "fit_s": round(fit_s, 3),
                       **{k: round(float(v), 4) for k, v in scores(model, te).items()}}
                best_ada = params == {"learning_rate": 1.0, "n_estimators": 50}
                run_maps = (block == 7 and feature == "absdiff" and (name != "adaboost" or best_ada)) \
                    or (name in ("tree", "logreg") and (block == 7 or feature == "absdiff"))
                if run_maps:
                    per = disp_scores(test, method="classifier", model=model, post=MEDIAN)
                    disp_rows.append({"block": block, "feature": feature, "model": label, "scenes": per,
                                      "mean_mse": float(np.mean([v["mse"] for v in per.values()])),
                                      "mean_bad2": float(np.mean([v["bad2"] for v in per.values()]))})
                if name == "logreg" and block == 7 and feature == "absdiff":
                    shipped = model
                cls_rows.append(row)
                print(f"{time.perf_counter() - t_all:7.1f} s  {block} {feature} {label}: F1 {row['f1']:.3f}"
                      + (f", mean bad-2 {disp_rows[-1]['mean_bad2']:.3f}" if run_maps else ""), flush=True)
    base = disp_scores(test, method="sad", window=7, post="raw")
    base_med = disp_scores(test, method="sad", window=7, post=MEDIAN)
    elapsed = time.perf_counter() - t_all
    write_json(SHIPPED, {**save_linear_model(shipped), "trained_on": list(TRAIN), "seed": SEED,
                         "per_scene": PER_SCENE})
    data = {"benchmark": "stereo_classifier", "machine": machine(), "train": TRAIN, "test": TEST, "seed": SEED,
            "per_scene_samples": PER_SCENE, "classification": cls_rows, "disparity": disp_rows,
            "baseline_sad7": base, "baseline_sad7_median": base_med, "elapsed_s": round(elapsed, 1),
            "thesis": {"fig_3_5": {f"{k[0]},{k[1]}": v for k, v in THESIS_FIG_3_5.items()}, "fig_3_6": THESIS_FIG_3_6,
                       "fig_3_7_mse": THESIS_FIG_3_7}}
    lines = ["# Learned patch similarity (thesis 3.1.2.1), reproduced", "",
             f"Train: {', '.join(TRAIN)}; test: {', '.join(TEST)} (Middlebury 2001; Scharstein & Szeliski 2002). "
             f"{PER_SCENE} sampled pixels per scene, each a positive pair and (when one is found) a negative pair. "
             f"Seed {SEED}. Total {elapsed:.0f} s on {data['machine']['cpus']} cores.", "",
             "## Classification on the test pairs (thesis figs. 3.5 and 3.6 beside ours)", "",
             "| block | feature | model | accuracy | precision | recall | F1 | thesis (acc, prec, rec, F1) | fit (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in cls_rows:
        key = r["model"].split("(")[0]
        thesis = ""
        if r["block"] == 7 and r["feature"] == "absdiff":
            if key in THESIS_FIG_3_6:
                thesis = ", ".join(f"{v:g}" for v in THESIS_FIG_3_6[key])
            elif key == "adaboost":
                lr = float(r["model"].split("lr=")[1].split(",")[0])
                ne = int(r["model"].split("ne=")[1].rstrip(")"))
                thesis = ", ".join(f"{v:g}" for v in THESIS_FIG_3_5[(lr, ne)])
        lines.append(f"| {r['block']} | {r['feature']} | {r['model']} | {r['accuracy']:.4f} | {r['precision']:.4f} | "
                     f"{r['recall']:.4f} | {r['f1']:.4f} | {thesis} | {r['fit_s']:.2f} |")
    lines += ["", "## Disparity maps on the test scenes (thesis fig. 3.7 beside ours)", "",
              "Cost 1 - P(match), winner takes all, 5x5 median. MSE in px² over pixels with ground truth; the "
              "thesis's MSE is on ground truth scaled by 8 (its units are 64 px²), so its column divided by 64 "
              "is comparable in scale only.", "",
              "| block | feature | model | venus MSE | tsukuba MSE | mean MSE (px²) | mean MSE x 64 | mean bad-2 | thesis MSE |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name, b in (("baseline SAD 7, WTA", base), ("SAD 7 + median", base_med)):
        mse = np.mean([v["mse"] for v in b.values()])
        lines.append(f"| 7 | - | {name} | {b['venus']['mse']:.2f} | {b['tsukuba']['mse']:.2f} | {mse:.2f} | {64 * mse:.0f} | "
                     f"{100 * np.mean([v['bad2'] for v in b.values()]):.1f} % | "
                     f"{THESIS_FIG_3_7['baseline'] if 'WTA' in name else ''} |")
    for r in disp_rows:
        key = r["model"].split("(")[0]
        lines.append(f"| {r['block']} | {r['feature']} | {r['model']} | {r['scenes']['venus']['mse']:.2f} | "
                     f"{r['scenes']['tsukuba']['mse']:.2f} | {r['mean_mse']:.2f} | {64 * r['mean_mse']:.0f} | "
                     f"{100 * r['mean_bad2']:.1f} % | "
                     f"{THESIS_FIG_3_7.get(key, '') if r['block'] == 7 and r['feature'] == 'absdiff' else ''} |")
    write_results("stereo_classifier", data, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
