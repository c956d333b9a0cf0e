"""SfM on templeSparseRing: two-view on consecutive pairs and the incremental multi-view loop on all 16 views;
the DLT on synthetic points; SfM depth against stereo depth on a simulated survey.

Writes ``results/mapping_sfm.json`` and ``.md``. Data: Seitz et al., CVPR 2006 (Middlebury multi-view).
"""

from __future__ import annotations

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
from heteronav.perception.sfm_incremental import evaluate_against, incremental_sfm  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "sfm" / "templeSparseRing"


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


def temple_incremental(par) -> dict:
    """The incremental loop on all views, against the calibration (seconds include feature matching)."""
    names = sorted(par)
    t0 = time.perf_counter()
    r = incremental_sfm([read_image(DATA / n) for n in names], np.array([par[n][0] for n in names]), rng=0)
    seconds = time.perf_counter() - t0
    e = evaluate_against(r, np.array([par[n][1] for n in names]), np.array([par[n][2] for n in names]))
    per_view = []
    for k, (n, st) in enumerate(zip(names, r.status)):
        row = {"view": n, "registered": st.registered, "how": st.reason, "inliers": st.n_inliers}
        if st.registered:
            j = e["views"].index(k)
            row.update(reproj_px=st.reproj_px, centre_err_m=e["centre_err"][j], rot_err_deg=e["rot_err_deg"][j])
        per_view.append(row)
    return {"views": len(names), "registered": int(r.registered.sum()), "verified_pairs": r.n_verified_pairs,
            "points": len(r.points), "observations": len(r.obs_view), "reproj_px": r.reproj_px,
            "centre_err_mean_m": e["centre_err_mean"], "centre_err_max_m": e["centre_err_max"],
            "rot_err_deg_mean": e["rot_err_deg_mean"], "rot_err_deg_max": e["rot_err_deg_max"],
            "seconds": seconds, "per_view": per_view,
            "reference_pycolmap_not_measured_here": {"registered": 13, "reproj_px": 0.22, "centre_err_m": "~0.002"}}


def main() -> int:
    dlt = dlt_rows()
    sims = [sim_depth_comparison(px) for px in (1.0, 0.5)]
    sim = sims[0]
    pairs = []
    inc = None
    if DATA.is_dir():
        par = read_temple_par(DATA / "templeSR_par.txt")
        inc = temple_incremental(par)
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
    md = ["# Calibration and SfM (two-view and incremental multi-view)", "", "## DLT (synthetic, 50 trials per row)", "",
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
        two = (f"{len(ok)}/{len(pairs)} pairs, median {np.median([p['rot_err_deg'] for p in ok]):.2f} deg relative "
               f"rotation error, median {np.median([p['reproj_after_px'] for p in ok]):.3f} px") if ok else "no pair"
        md += ["", "## templeSparseRing, incremental multi-view SfM (all 16 views, K fixed from the calibration)", "",
               "SIFT (contrast threshold 0.01) + ratio test + five-point RANSAC on all 120 pairs, union-find tracks, "
               "initial pair with a median parallax of at least 16 deg, PnP RANSAC registration, triangulation with "
               "cheirality/parallax/reprojection filters, global sparse BA after every view. Errors after a "
               "similarity (Umeyama) alignment of the camera centres; rotations after the best world rotation. "
               f"Run time {inc['seconds']:.0f} s (machine details in the JSON).", "",
               "| method | registered | reprojection | camera-centre error mean / max | rotation error mean / max |",
               "|---|---|---|---|---|",
               f"| incremental (ours, measured) | {inc['registered']}/{inc['views']} | {inc['reproj_px']:.3f} px | "
               f"{1000 * inc['centre_err_mean_m']:.2f} / {1000 * inc['centre_err_max_m']:.2f} mm | "
               f"{inc['rot_err_deg_mean']:.2f} / {inc['rot_err_deg_max']:.2f} deg |",
               f"| two-view (ours, consecutive pairs above) | {two} | | relative only (scale unknown) | |",
               "| pycolmap (reference given in the issue, **not measured here**) | 13/16 | 0.22 px | within ~2 mm | n/a |",
               "", f"{inc['points']} points, {inc['observations']} observations, {inc['verified_pairs']} verified pairs.",
               "", "| view | registered | how | inliers | reprojection | centre error | rotation error |",
               "|---|---|---|---|---|---|---|"]
        for v in inc["per_view"]:
            if v["registered"]:
                md.append(f"| {v['view']} | yes | {v['how']} | {v['inliers']} | {v['reproj_px']:.3f} px | "
                          f"{1000 * v['centre_err_m']:.2f} mm | {v['rot_err_deg']:.2f} deg |")
            else:
                md.append(f"| {v['view']} | no | {v['how']} | {v['inliers']} | | | |")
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
    write_results("mapping_sfm", {"machine": machine(), "dlt": dlt, "temple_pairs": pairs, "temple_incremental": inc,
                                  "sim_depth": sims},
                  "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
