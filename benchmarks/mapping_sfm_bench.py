"""SfM on templeSparseRing: two-view on consecutive pairs, and multi-view on all 16 views with pycolmap, through
``heteronav sfm``'s stage and run directly (same settings, same seeds) side by side; the DLT on synthetic
points; SfM depth against stereo depth on a simulated survey.

Writes ``results/mapping_sfm.json`` and ``.md``. Data: Seitz et al., CVPR 2006 (Middlebury multi-view).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.errors import InputError  # noqa: E402
from heteronav.geometry.rotations import rotation_from_rpy  # noqa: E402
from heteronav.io.atomic import read_image  # noqa: E402
from heteronav.perception.calibration import calibrate_dlt  # noqa: E402
from heteronav.perception.sfm import direction_error_deg, read_temple_par, relative_pose, rotation_error_deg, two_view  # noqa: E402
from heteronav.perception.sfm_multiview import MultiViewResult, ViewStatus, evaluate_against  # noqa: E402

#: The reference data (``../shared/data`` beside the repository; ``HETERONAV_SHARED_DATA`` names another folder,
#: e.g. when the checkout is a worktree elsewhere).
_SHARED = Path(os.environ.get("HETERONAV_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
DATA = _SHARED / "sfm" / "templeSparseRing"


def dlt_rows():
    rng = np.random.default_rng(0)
    K = np.array([[820.0, 0, 330.0], [0, 790.0, 250.0], [0, 0, 1]])
    R = rotation_from_rpy(0.2, -0.3, 0.5)
    t = np.array([-0.1, 0.05, 3.0])
    rows = []
    for n, sigma in [(6, 0.0), (6, 0.5), (20, 0.5), (100, 0.5), (100, 2.0)]:
        errs = []
        for _ in range(50):
            X = rng.uniform(-0.6, 0.6, (n, 3))
            p = (X @ R.T + t) @ K.T
            uv = p[:, :2] / p[:, 2:] + rng.normal(0, sigma, (n, 2))
            try:
                r = calibrate_dlt(X, uv)
            except InputError:
                continue
            errs.append((abs(r.K[0, 0] - 820) / 820 * 100, rotation_error_deg(r.R, R), r.rms_px))
        e = np.array(errs)
        rows.append({"points": n, "noise_px": sigma, "trials": len(e), "fx_err_pct_median": float(np.median(e[:, 0])),
                     "rot_err_deg_median": float(np.median(e[:, 1])), "reproj_rms_px_median": float(np.median(e[:, 2]))})
    return rows


def sim_depth_comparison(ransac_px: float = 1.0) -> dict:
    """SfM depth (two consecutive survey shots, scale from the telemetry baseline) vs stereo depth (SGBM
    on the 6 cm rig pair of the first shot), both against the renderer's exact depth, at the SfM points."""
    from heteronav.perception.stereo import disparity
    from heteronav.sim import load_scene
    from heteronav.sim.render import render, render_stereo
    from heteronav.sim.survey import noisy_telemetry, plan_survey, scene_camera

    scene = load_scene("lab")
    cam = scene_camera(scene)
    gen = np.random.default_rng(0)
    shots = plan_survey(scene, cam, scene.config.survey, rng=gen)
    tel = noisy_telemetry(shots, scene.config.noise, rng=gen)
    a, b = shots[0], shots[1]
    v0 = render(scene, cam, a.world_from_camera())
    v1 = render(scene, cam, b.world_from_camera())
    r = two_view(v0.image, v1.image, cam.K, rng=0, ransac_px=ransac_px)
    baseline = float(np.linalg.norm(tel[1].xyz - tel[0].xyz))
    px = np.round(r.uv0).astype(int)
    z_true = v0.depth_m[px[:, 1], px[:, 0]]
    z_sfm = r.points[:, 2] * baseline
    z_sfm_true_scale = r.points[:, 2] * float(np.linalg.norm(b.xyz_m - a.xyz_m))
    st = render_stereo(scene, cam, a.world_from_camera(), scene.config.survey.baseline_m)
    d = disparity(st.left.image, st.right.image, preset="survey", max_disp=64).disparity_px[px[:, 1], px[:, 0]]
    z_st = cam.fx * scene.config.survey.baseline_m / d
    ok = np.isfinite(z_st)
    rel = lambda z: float(np.median(np.abs(z - z_true) / z_true))  # noqa: E731
    true_rel_R, _ = relative_pose(*(lambda p: (p.rotation.T, -p.rotation.T @ p.translation))(a.world_from_camera()),
                                   *(lambda p: (p.rotation.T, -p.rotation.T @ p.translation))(b.world_from_camera()))
    return {"ransac_px": ransac_px, "shots": [a.name, b.name], "sfm_points": len(z_sfm), "sfm_baseline_m": baseline,
            "sfm_median_rel_depth_err": rel(z_sfm), "sfm_true_scale_median_rel_depth_err": rel(z_sfm_true_scale),
            "sfm_rot_err_deg": rotation_error_deg(r.R, true_rel_R),
            "stereo_rig_baseline_m": scene.config.survey.baseline_m, "stereo_valid_share": float(ok.mean()),
            "stereo_median_rel_depth_err": float(np.median(np.abs(z_st[ok] - z_true[ok]) / z_true[ok]))}


SEEDS = (0, 1, 2)


def _direct_colmap(par, names, seed: int, refine_focal: bool) -> tuple[dict, float]:
    """pycolmap's own pipeline, called directly: one shared PINHOLE camera from the calibration."""
    import shutil
    import tempfile

    import pycolmap

    K = par[names[0]][0]
    work = Path(tempfile.mkdtemp(prefix="sfm_bench_"))
    try:
        t0 = time.process_time()
        pycolmap.set_random_seed(seed)
        ro = pycolmap.ImageReaderOptions()
        ro.camera_model = "PINHOLE"
        ro.camera_params = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
        ext = pycolmap.FeatureExtractionOptions()
        ext.num_threads = 1
        pycolmap.extract_features(str(work / "db.db"), str(DATA), image_names=names,
                                  camera_mode=pycolmap.CameraMode.SINGLE, reader_options=ro, extraction_options=ext,
                                  device=pycolmap.Device.cpu)
        mo = pycolmap.FeatureMatchingOptions()
        mo.num_threads = 1
        pycolmap.match_exhaustive(str(work / "db.db"), matching_options=mo, device=pycolmap.Device.cpu)
        opts = pycolmap.IncrementalPipelineOptions()
        opts.random_seed, opts.num_threads = seed, 1
        opts.ba_refine_focal_length = refine_focal
        opts.mapper.abs_pose_refine_focal_length = refine_focal
        (work / "sparse").mkdir()
        recs = pycolmap.incremental_mapping(str(work / "db.db"), str(DATA), str(work / "sparse"), opts)
        cpu = time.process_time() - t0
        rec = max(recs.values(), key=lambda r: r.num_reg_images())
        V = len(names)
        R, t = np.full((V, 3, 3), np.nan), np.full((V, 3), np.nan)
        by = {im.name: im for im in rec.images.values() if im.has_pose}
        for k, n in enumerate(names):
            if n in by:
                pose = by[n].cam_from_world() if callable(by[n].cam_from_world) else by[n].cam_from_world
                R[k], t[k] = pose.rotation.matrix(), np.asarray(pose.translation)
        st = tuple(ViewStatus(n in by, "") for n in names)
        r = MultiViewResult(R, t, st, np.zeros((0, 3)), np.zeros((0, 3), np.uint8),
                            float(rec.compute_mean_reprojection_error()), 0, len(recs), 0)
        e = evaluate_against(r, np.array([par[n][1] for n in names]), np.array([par[n][2] for n in names]))
        return dict(e, reproj_px=r.reproj_px, models=len(recs)), cpu
    finally:
        shutil.rmtree(work, ignore_errors=True)


#: The engines of the multi-view table: (label, heteronav stage?, refine the focal length?). Each heteronav row
#: has a direct pycolmap row with the same setting beside it.
ENGINES = (("heteronav sfm (default: focal refined)", True, True),
           ("pycolmap direct, default (focal refined)", False, True),
           ("heteronav sfm --fix-intrinsics", True, False),
           ("pycolmap direct, K fixed", False, False))


def temple_multiview(par) -> dict:
    """All 16 views: ``heteronav sfm``'s stage against pycolmap's pipeline called directly, both at pycolmap's
    default (focal length refined) and with K fixed, over the same seeds."""
    import tempfile

    from heteronav.perception.sfm_stage import run_sfm

    names = sorted(par)
    rows = []
    for seed in SEEDS:
        for label, ours, refine in ENGINES:
            if ours:
                with tempfile.TemporaryDirectory() as out:
                    t0 = time.process_time()
                    s = run_sfm(DATA, Path(out) / "o", calib=DATA / "templeSR_par.txt", rng=seed,
                                refine_intrinsics=refine)
                    cpu = time.process_time() - t0
                a = s["against_calibration"]
                rows.append({"engine": label, "seed": seed, "registered": s["registered"], "models": s["models"],
                             "reproj_px": s["reproj_px"], "centre_err_mean_m": a["centre_err_mean"],
                             "centre_err_max_m": a["centre_err_max"], "rot_err_deg_mean": a["rot_err_deg_mean"],
                             "cpu_s": cpu,
                             "unregistered": {n: v["reason"] for n, v in s["status"].items() if not v["registered"]}})
                continue
            # the heteronav stage seeds COLMAP with a draw from default_rng(seed); use the same draw here
            e, cpu = _direct_colmap(par, names, int(np.random.default_rng(seed).integers(0, 2 ** 31 - 1)), refine)
            rows.append({"engine": label, "seed": seed, "registered": e["registered"], "models": e["models"],
                         "reproj_px": e["reproj_px"], "centre_err_mean_m": e["centre_err_mean"],
                         "centre_err_max_m": e["centre_err_max"], "rot_err_deg_mean": e["rot_err_deg_mean"],
                         "cpu_s": cpu})
    summary = {}
    for label in dict.fromkeys(r["engine"] for r in rows):
        rs = [r for r in rows if r["engine"] == label]
        summary[label] = {"centre_err_mean_m": float(np.mean([r["centre_err_mean_m"] for r in rs])),
                          "registered_mean": float(np.mean([r["registered"] for r in rs])),
                          "cpu_s_mean": float(np.mean([r["cpu_s"] for r in rs]))}
    return {"views": len(names), "seeds": list(SEEDS), "rows": rows, "summary": summary,
            "removed_home_made_incremental": {
                "last_measured_here": {"registered": 16, "centre_err_mean_mm": 1.57, "centre_err_max_mm": 5.00,
                                       "seconds": 25, "note": "tuned on this data set"},
                "issue_12_unseen_31_view_ring": {"centre_err_mean_mm": 8.6, "pycolmap_mm": 1.2, "cpu_ratio": 7}}}


def main() -> int:
    dlt = dlt_rows()
    sims = [sim_depth_comparison(px) for px in (1.0, 0.5)]
    sim = sims[0]
    pairs = []
    inc = None
    if DATA.is_dir():
        par = read_temple_par(DATA / "templeSR_par.txt")
        inc = temple_multiview(par)
        names = sorted(par)
        for a in range(len(names) - 1):
            n0, n1 = names[a], names[a + 1]
            K0, R0, t0 = par[n0]
            K1, R1, t1 = par[n1]
            t_start = time.perf_counter()
            row = {"pair": f"{n0}-{n1}"}
            try:
                r = two_view(read_image(DATA / n0), read_image(DATA / n1), K0, K1, rng=0)
                Rt, tt = relative_pose(R0, t0, R1, t1)
                row.update(ok=True, inliers=r.n_inliers, points=len(r.points), rot_err_deg=rotation_error_deg(r.R, Rt),
                           dir_err_deg=direction_error_deg(r.t, tt), reproj_before_px=r.reproj_before_px,
                           reproj_after_px=r.reproj_after_px)
            except InputError as exc:
                row.update(ok=False, reason=str(exc))
            row["seconds"] = time.perf_counter() - t_start
            pairs.append(row)
    ok = [p for p in pairs if p["ok"]]
    md = ["# Calibration and SfM (two-view, and multi-view with pycolmap)", "", "## DLT (synthetic, 50 trials per row)", "",
          "| points | noise (px) | median fx error | median rotation error | median reprojection RMS |", "|---|---|---|---|---|"]
    md += [f"| {r['points']} | {r['noise_px']} | {r['fx_err_pct_median']:.3f} % | {r['rot_err_deg_median']:.3f} deg | "
           f"{r['reproj_rms_px_median']:.3f} px |" for r in dlt]
    md += ["", "## templeSparseRing, consecutive pairs (SIFT, five-point RANSAC, recoverPose, triangulation, BA)", "",
           "| pair | inliers | rotation error | translation-direction error | reprojection before / after BA |",
           "|---|---|---|---|---|"]
    for p in pairs:
        if p["ok"]:
            md.append(f"| {p['pair']} | {p['inliers']} | {p['rot_err_deg']:.2f} deg | {p['dir_err_deg']:.2f} deg | "
                      f"{p['reproj_before_px']:.3f} / {p['reproj_after_px']:.3f} px |")
        else:
            md.append(f"| {p['pair']} | failed: {p['reason']} | | | |")
    if ok:
        md += ["", f"{len(ok)}/{len(pairs)} pairs reconstructed; median rotation error "
                   f"{np.median([p['rot_err_deg'] for p in ok]):.2f} deg, median direction error "
                   f"{np.median([p['dir_err_deg'] for p in ok]):.2f} deg, median reprojection after BA "
                   f"{np.median([p['reproj_after_px'] for p in ok]):.3f} px."]
    if inc is not None:
        md += ["", "## templeSparseRing, multi-view SfM (all 16 views, K from the calibration)", "",
               "`heteronav sfm`'s stage (COLMAP through pycolmap: SIFT, exhaustive matching, incremental mapper, "
               "one PINHOLE camera shared by the views, which have one K) against pycolmap's pipeline called "
               "directly with the same seed and one shared camera from the same K: at pycolmap's default (the "
               "bundle adjustments refine the focal length; the stage's default too) and with K held fixed "
               "(the stage's `--fix-intrinsics`). Single-threaded, CPU seconds. Errors after a similarity (Umeyama) alignment of the camera "
               "centres; rotations after the best world rotation. Measured on a loaded 2-core machine shared by "
               "several jobs: compare the columns with each other, not with another run. 'models' differs by design: the "
               "stage keeps models of 3 or more views (pycolmap's default 10) so that it can name the views of a "
               "second model; the largest model, the result, is the same.", "",
               "| engine | seed | registered | models | reprojection | centre error mean / max | rotation error mean | CPU |",
               "|---|---|---|---|---|---|---|---|"]
        for r in inc["rows"]:
            md.append(f"| {r['engine']} | {r['seed']} | {r['registered']}/{inc['views']} | {r['models']} | "
                      f"{r['reproj_px']:.3f} px | {1000 * r['centre_err_mean_m']:.2f} / {1000 * r['centre_err_max_m']:.2f} mm | "
                      f"{r['rot_err_deg_mean']:.2f} deg | {r['cpu_s']:.1f} s |")
        md += ["", "Mean over the seeds:", "", "| engine | registered | centre error mean | CPU |", "|---|---|---|---|"]
        for label, v in inc["summary"].items():
            md.append(f"| {label} | {v['registered_mean']:.1f}/{inc['views']} | {1000 * v['centre_err_mean_m']:.2f} mm | "
                      f"{v['cpu_s_mean']:.1f} s |")
        un = inc["rows"][0].get("unregistered", {})
        if un:
            md += ["", "Views the heteronav stage left out (seed 0), with the reason it reports: "
                   + "; ".join(f"{n}: {why}" for n, why in un.items()) + "."]
        md += ["", "The home-made incremental SfM (`perception/sfm_incremental.py`) is removed. The only multi-view "
               "data here is templeSparseRing, on which it was tuned (last run: 16/16 views, 1.57 mm mean / 5.00 mm "
               "max centre error, 25 s). On data it was not tuned on (issue 12: an unseen 31-view calibrated ring) "
               "it registered as many views as pycolmap with centres 7x further from the truth (8.6 mm against "
               "1.2 mm mean) at about 7x the CPU time, so it did not earn its place. The two-view pipeline above "
               "stays as the thesis's faithful baseline."]
    md += ["", "## SfM depth vs stereo depth on a simulated monocular survey (lab, 960x720)", "",
           f"Two consecutive shots ({sim['shots'][0]}, {sim['shots'][1]}); SfM scale from the telemetry baseline "
           f"({sim['sfm_baseline_m']:.3f} m, GPS sigma 2 cm) or the true one. Stereo: the {100 * sim['stereo_rig_baseline_m']:.0f} cm "
           "rig pair (survey preset) at the same pixels. Truth: the renderer's depth.", "",
           "| five-point RANSAC threshold | SfM points | rotation error | SfM depth error (telemetry scale) | "
           "SfM depth error (true scale) | stereo depth error | stereo valid |", "|---|---|---|---|---|---|---|"]
    for v in sims:
        md.append(f"| {v['ransac_px']:g} px | {v['sfm_points']} | {v['sfm_rot_err_deg']:.2f} deg | "
                  f"{100 * v['sfm_median_rel_depth_err']:.2f} % | {100 * v['sfm_true_scale_median_rel_depth_err']:.2f} % | "
                  f"{100 * v['stereo_median_rel_depth_err']:.2f} % | {100 * v['stereo_valid_share']:.0f} % |")
    md += ["", "The lab seen from above is nearly a plane, which is degenerate for the essential matrix: at the "
           "default 1 px threshold RANSAC here settles on a wrong motion (forward instead of sideways), at 0.5 px on "
           "the right one. Two-view SfM over flat terrain needs a homography check (or the telemetry's motion as a "
           "prior); stereo from a calibrated rig has no such failure mode."]
    write_results("mapping_sfm", {"machine": machine(), "dlt": dlt, "temple_pairs": pairs, "temple_multiview": inc,
                                  "sim_depth": sims},
                  "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
