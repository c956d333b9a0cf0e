"""Stitching accuracy and speed: pose vs features vs hybrid on simulated surveys, and the Seneca frames.

Writes ``results/mapping_stitch.json`` and ``.md``. Surveys are rendered in memory at 480x360 to keep
the run short on a shared 2-core machine; registration error is measured as in
:mod:`heteronav.mapping.evaluate` (true ground points through each frame's estimated transform).
Every case is flown with ``len(SEEDS)`` seeds (a new telemetry-noise and sensor-noise draw each) and
the figures are pooled: one 12-frame survey shares one draw of the telemetry's mean error, so a
single seed's success rate is mostly luck.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.mapping.evaluate import FIELD_TOLERANCE_M, LAB_TOLERANCE_M, flat_ground_points, registration_errors  # noqa: E402
from heteronav.mapping.frames import Frame, TelemetrySigma  # noqa: E402
from heteronav.mapping.register import RegistrationConfig, register_frames, shift_m  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.survey import noisy_telemetry, plan_survey, render_shots, scene_camera  # noqa: E402

SIZE = {"camera.width_px": 480, "camera.height_px": 360}
CASES = [
    ("lab, textured (default noise)", "lab", {}),
    ("lab, uniform grass", "lab", {"texture": "uniform"}),
    ("lab, 30 % overlap", "lab", {"survey.overlap": 0.3, "survey.side_overlap": 0.3}),
    ("lab, attitude sigma 0 deg (GPS 0)", "lab", {"noise.attitude_sigma_deg": 0.0, "noise.gps_sigma_m": 0.0}),
    ("lab, attitude sigma 0.5 deg (GPS 0)", "lab", {"noise.attitude_sigma_deg": 0.5, "noise.gps_sigma_m": 0.0}),
    ("lab, attitude sigma 2 deg (GPS 0)", "lab", {"noise.attitude_sigma_deg": 2.0, "noise.gps_sigma_m": 0.0}),
    ("outdoor 15 m, GPS sigma 0 m (att 0)", "scene1", {"noise.gps_sigma_m": 0.0, "noise.attitude_sigma_deg": 0.0}),
    ("outdoor 15 m, GPS sigma 0.5 m (att 0)", "scene1", {"noise.gps_sigma_m": 0.5, "noise.attitude_sigma_deg": 0.0}),
    ("outdoor 15 m, GPS sigma 2 m (att 0)", "scene1", {"noise.gps_sigma_m": 2.0, "noise.attitude_sigma_deg": 0.0}),
    ("outdoor 15 m, uniform grass", "scene1", {"texture": "uniform"}),
]
METHODS = ("pose", "features", "hybrid")
CONFIG = RegistrationConfig(max_features=1500)
SEEDS = (7, 8, 9, 10, 11)
SEED = SEEDS[0]


def run_case(label, name, overrides, seed=SEED):
    """One survey of one case: every method's registration errors (dicts) for ``seed``."""
    s = load_scene(name, **{**SIZE, **overrides})
    cam = scene_camera(s)
    gen = np.random.default_rng(seed)
    shots = plan_survey(s, cam, s.config.survey, rng=gen)
    tel = noisy_telemetry(shots, s.config.noise, rng=gen)
    frames = [Frame(f.view.image, cam, f.telemetry.world_from_camera(), f.shot.name)
              for f in render_shots(s, cam, shots, tel, rng=gen)]
    t = s.truth
    lab = s.grid.cols * s.grid.resolution_m < 10
    tol = LAB_TOLERANCE_M if lab else FIELD_TOLERANCE_M
    pts = flat_ground_points(s.surface_m, t.terrain.elevation, t.terrain.hazard, s.grid, 0.05 if lab else 0.3)
    n = s.config.noise
    sigma = TelemetrySigma(n.gps_sigma_m, n.altitude_sigma_m, n.attitude_sigma_deg)
    gsd = (s.config.survey.altitude_m - float(np.median(t.terrain.elevation))) / cam.fx
    row = {"case": label, "scene": name, "overrides": overrides, "seed": seed, "frames": len(frames),
           "tolerance_m": tol}
    for m in METHODS:
        t0 = time.perf_counter()
        reg = register_frames(frames, m, config=CONFIG, sigma=sigma, rng=seed)
        dt = time.perf_counter() - t0
        e = registration_errors(reg.placements, [sh.world_from_camera() for sh in shots], [cam] * len(frames), pts,
                                gsd, tol, dt)
        d = e.to_dict()
        d["kept_prior"] = sum(p.source == "telemetry" for p in reg.placements) if m == "hybrid" else None
        d["reasons"] = sorted({p.reason.split(":")[0] + (": " + p.reason.split(":")[1].split("(")[0].strip()
                                                          if ":" in p.reason else "") for p in reg.placements if p.reason})
        row[m] = d
    return row


def run_seneca():
    from heteronav.mapping.stitch_stage import load_jpeg_survey

    folder = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "aerial" / "seneca" / "images"
    if not folder.is_dir():
        return None
    sv = load_jpeg_survey(folder)
    out = {}
    regs = {}
    for m in ("pose", "features", "hybrid"):
        t0 = time.perf_counter()
        regs[m] = register_frames(sv.frames, m, config=CONFIG, sigma=sv.sigma, rng=SEED)
        out[m] = {"placed": sum(p.placed for p in regs[m].placements), "seconds": time.perf_counter() - t0,
                  "reasons": [p.reason for p in regs[m].placements if p.reason]}
    dis = []
    for k, f in enumerate(sv.frames):
        a, b = regs["pose"].placements[k], regs["features"].placements[k]
        dis.append(shift_m(a.ground_from_image, b.ground_from_image, f) if a.placed and b.placed else None)
    out["pose_vs_features_max_corner_m"] = dis
    out["frames"] = [f.name for f in sv.frames]
    return out


def fmt(d):
    if d["rms_m"] is None:
        return f"not placed ({d['placed']}/{d['frames']})"
    return (f"{100 * d['rms_m']:.2f} / {100 * d['max_m']:.1f} cm, {100 * d['success_rate']:.0f} %, "
            f"{d['placed']}/{d['frames']}, {d['seconds_per_frame']:.2f} s/fr")


def pool(runs: list[dict]) -> dict:
    """One method's figures over the seeds: RMS pooled in quadrature, worst max, success over all frames."""
    frames = sum(r["frames"] for r in runs)
    placed = sum(r["placed"] for r in runs)
    rms = [r["rms_m"] for r in runs if r["rms_m"] is not None]
    return {"frames": frames, "placed": placed,
            "rms_m": float(np.sqrt(np.mean(np.square(rms)))) if rms else None,
            "max_m": max(r["max_m"] for r in runs if r["max_m"] is not None) if rms else None,
            "success_rate": float(sum(r["success_rate"] * r["frames"] for r in runs) / frames),
            "seconds_per_frame": float(np.mean([r["seconds_per_frame"] for r in runs])),
            "per_seed_rms_m": [r["rms_m"] for r in runs],
            "per_seed_success_rate": [r["success_rate"] for r in runs]}


def main() -> int:
    rows = []
    for label, name, ov in CASES:
        runs = [run_case(label, name, ov, seed) for seed in SEEDS]
        row = {k: runs[0][k] for k in ("case", "scene", "overrides", "tolerance_m")}
        row["seeds"] = list(SEEDS)
        for m in METHODS:
            row[m] = pool([r[m] for r in runs])
        row["runs"] = runs
        rows.append(row)
        print(label, {m: fmt(row[m]) for m in METHODS}, flush=True)
    sen = run_seneca()
    best_ok = []
    md = ["# Stitching: pose vs features vs hybrid", "",
          "Each cell: RMS / max registration error, success rate (frames placed with per-frame RMS within "
          "2 cm lab / 1 m outdoor), frames placed, registration time per frame, pooled over "
          f"{len(SEEDS)} surveys per case (seeds {SEEDS[0]}-{SEEDS[-1]}: RMS in quadrature, the worst max, "
          "success over all frames). Surveys rendered at 480x360; SIFT with 1500 features; hybrid refines "
          "camera poses (`hybrid_model=\"pose\"`). Telemetry check on (`check_telemetry=True`). Times are "
          f"wall-clock on a machine whose 1-minute load average was {machine()['load_avg_1m_at_start']} at the start "
          f"({machine()['cpus']} CPUs): compare them within one run only.", "",
          "| case | pose | features | hybrid | hybrid best or equal? |", "|---|---|---|---|---|"]
    for r in rows:
        rms = {m: (r[m]["rms_m"] if r[m]["rms_m"] is not None and r[m]["placed"] == r[m]["frames"] else np.inf)
               for m in METHODS}
        succ = {m: r[m]["success_rate"] for m in METHODS}
        best = min(rms["pose"], rms["features"])
        ok = (succ["hybrid"] >= max(succ["pose"], succ["features"]) - 1e-9) and rms["hybrid"] <= 1.1 * best + 1e-4
        best_ok.append(ok)
        r["hybrid_best_or_equal"] = bool(ok)
        md.append(f"| {r['case']} | {fmt(r['pose'])} | {fmt(r['features'])} | {fmt(r['hybrid'])} | "
                  f"{'yes' if ok else 'NO'} |")
    md += ["", "'Equal' allows 10 % on RMS (and needs a success rate at least the better of the two).", "",
           "## Per survey", "", "RMS [cm] of pose / features / hybrid on each seed's survey ('-': no frame "
           "placed).", "", "| case | " + " | ".join(f"seed {k}" for k in SEEDS) + " |",
           "|---|" + "---|" * len(SEEDS)]

    def cm(v):
        return "-" if v is None else f"{100 * v:.1f}"

    for r in rows:
        cells = [" / ".join(cm(r[m]["per_seed_rms_m"][n]) for m in METHODS) for n in range(len(SEEDS))]
        md.append(f"| {r['case']} | " + " | ".join(cells) + " |")
    md.append("")
    if sen:
        md += ["## Seneca (real, no truth)", "",
               f"Placed: pose {sen['pose']['placed']}/5, features {sen['features']['placed']}/5, "
               f"hybrid {sen['hybrid']['placed']}/5.", "",
               "Largest distance between the pose and the features placement at a frame's corners and centre [m]: "
               + ", ".join(f"{n} {d:.1f}" if d is not None else f"{n} -" for n, d in zip(sen["frames"],
                                                                                        sen["pose_vs_features_max_corner_m"])),
               ""]
    write_results("mapping_stitch", {"machine": machine(), "rows": rows, "seneca": sen}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
