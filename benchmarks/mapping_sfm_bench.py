"""Two-view SfM on templeSparseRing (consecutive views), and the DLT on synthetic and thesis points.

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


def main() -> int:
    dlt = dlt_rows()
    pairs = []
    if DATA.is_dir():
        par = read_temple_par(DATA / "templeSR_par.txt")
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
    md = ["# Calibration and two-view SfM", "", "## DLT (synthetic, 50 trials per row)", "",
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
    write_results("mapping_sfm", {"machine": machine(), "dlt": dlt, "temple_pairs": pairs}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
