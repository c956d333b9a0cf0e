"""Telemetry that contradicts the images: a simulated survey whose telemetry yaw is flipped by 180 deg on one
leg, stitched with and without the flip, side by side in one run.

Targets (issue 12): every flipped frame flagged (a flag with the word ``yaw``), and the hybrid mosaic's
registration error within 1.2x of the same survey without the flip. The flip is applied to the telemetry
after ``plan_survey`` / ``noisy_telemetry`` (the images are those of the true poses). Writes
``results/mapping_stitch_flip.json`` and ``.md``; a few minutes on a quiet 2-core machine.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.mapping.evaluate import LAB_TOLERANCE_M, flat_ground_points, registration_errors  # noqa: E402
from heteronav.mapping.frames import Frame, TelemetrySigma  # noqa: E402
from heteronav.mapping.register import RegistrationConfig, register_frames  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.survey import noisy_telemetry, plan_survey, render_shots, scene_camera  # noqa: E402

SIZE = {"camera.width_px": 480, "camera.height_px": 360}
CONFIG = RegistrationConfig(max_features=1500)   # as in mapping_stitch_bench.py
SEEDS = (7, 8, 9)
FLIPPED_LEG = 1
METHODS = ("pose", "features", "hybrid")


def run(seed: int) -> list[dict]:
    s = load_scene("lab", **SIZE)
    cam = scene_camera(s)
    gen = np.random.default_rng(seed)
    shots = plan_survey(s, cam, s.config.survey, rng=gen)
    tel = noisy_telemetry(shots, s.config.noise, rng=gen)
    flipped = [replace(t, yaw_rad=float(np.angle(np.exp(1j * (t.yaw_rad + np.pi))))) if sh.strip == FLIPPED_LEG
               else t for t, sh in zip(tel, shots)]
    images = [f.view.image for f in render_shots(s, cam, shots, tel, rng=gen)]
    n = s.config.noise
    sigma = TelemetrySigma(n.gps_sigma_m, n.altitude_sigma_m, n.attitude_sigma_deg)
    t = s.truth
    pts = flat_ground_points(s.surface_m, t.terrain.elevation, t.terrain.hazard, s.grid, 0.05)
    gsd = (s.config.survey.altitude_m - float(np.median(t.terrain.elevation))) / cam.fx
    on_leg = {k for k, sh in enumerate(shots) if sh.strip == FLIPPED_LEG}
    rows = []
    for label, records in (("clean", tel), ("flipped", flipped)):
        frames = [Frame(im, cam, r.world_from_camera(), sh.name) for im, r, sh in zip(images, records, shots)]
        for m in METHODS:
            t0 = time.perf_counter()
            reg = register_frames(frames, m, config=CONFIG, sigma=sigma, rng=seed)
            dt = time.perf_counter() - t0
            e = registration_errors(reg.placements, [sh.world_from_camera() for sh in shots], [cam] * len(frames),
                                    pts, gsd, LAB_TOLERANCE_M, dt).to_dict()
            yaw = {k for k, p in enumerate(reg.placements) if any("yaw" in f for f in p.flags)}
            rows.append({"seed": seed, "telemetry": label, "method": m, "rms_m": e["rms_m"], "max_m": e["max_m"],
                         "success_rate": e["success_rate"], "seconds": dt, "counts": reg.counts(),
                         "flipped_frames": sorted(on_leg) if label == "flipped" else [],
                         "yaw_flagged": sorted(yaw),
                         "all_flipped_flagged": on_leg <= yaw if label == "flipped" else None,
                         "false_yaw_flags": len(yaw - (on_leg if label == "flipped" else set()))})
            print(seed, label, m, e["rms_m"], sorted(yaw), f"{dt:.1f} s", flush=True)
    return rows


def main() -> int:
    rows = [r for seed in SEEDS for r in run(seed)]
    md = ["# Stitching with a flipped-yaw leg", "",
          f"Lab survey at 480x360 (SIFT, 1500 features), seeds {', '.join(map(str, SEEDS))}; the telemetry yaw of leg "
          f"{FLIPPED_LEG} is turned by 180 deg after `noisy_telemetry` (the images are rendered from the true poses). "
          "Registration error as in `mapping_stitch.md` (true ground points through each frame's estimated "
          "transform). `pose` has no feature check: it places every frame on its telemetry, so it cannot see the "
          "flip. Timings were taken on a 2-core machine shared by several jobs (load average well above 2): "
          "compare them within this table only.", "",
          "| seed | method | RMS clean | RMS flipped | ratio | flipped frames flagged (yaw) | false yaw flags | "
          "refined / telemetry only (flipped) | time clean / flipped |", "|---|---|---|---|---|---|---|---|---|"]
    verdict = []
    for seed in SEEDS:
        for m in METHODS:
            c = next(r for r in rows if r["seed"] == seed and r["method"] == m and r["telemetry"] == "clean")
            f = next(r for r in rows if r["seed"] == seed and r["method"] == m and r["telemetry"] == "flipped")
            ratio = f["rms_m"] / c["rms_m"] if c["rms_m"] and f["rms_m"] is not None else float("nan")
            flagged = len(set(f["yaw_flagged"]) & set(f["flipped_frames"]))
            md.append(f"| {seed} | {m} | {100 * c['rms_m']:.2f} cm | {100 * f['rms_m']:.2f} cm | {ratio:.2f} | "
                      f"{flagged}/{len(f['flipped_frames'])} | {c['false_yaw_flags'] + f['false_yaw_flags']} | "
                      f"{f['counts']['refined_by_features']} / {f['counts']['telemetry_only']} | "
                      f"{c['seconds']:.1f} / {f['seconds']:.1f} s |")
            if m == "hybrid":
                verdict.append({"seed": seed, "ratio": ratio, "all_flagged": bool(f["all_flipped_flagged"]),
                                "false_flags": c["false_yaw_flags"] + f["false_yaw_flags"]})
    ok = all(v["ratio"] <= 1.2 and v["all_flagged"] and v["false_flags"] == 0 for v in verdict)
    md += ["", f"Target (every flipped frame flagged, hybrid within 1.2x of the unflipped survey, no false yaw flag): "
               f"**{'met' if ok else 'NOT met'}** on every seed (hybrid ratios "
               + ", ".join(f"{v['ratio']:.3f}" for v in verdict) + ")."]
    write_results("mapping_stitch_flip", {"machine": machine(), "seeds": list(SEEDS), "flipped_leg": FLIPPED_LEG,
                                          "rows": rows, "hybrid_verdict": verdict, "target_met": ok},
                  "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
