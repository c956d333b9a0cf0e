"""Stereo on the simulator's lab survey: disparity [px] and elevation [cm] errors against exact truth.

Targets (issue 4): elevation RMSE <= 1 cm on flat ground; every hill and pit >= 5 cm shows up.
Methods: the default ``survey`` preset (SGBM + sub-pixel refinement), plain SGBM and census-SGM.
Run: ``.venv/bin/python benchmarks/stereo_sim_bench.py`` (writes results/stereo_sim.json and .md).
"""

from __future__ import annotations

from _common import machine, write_results
from heteronav.perception.sim_eval import evaluate_sim
from heteronav.sim import load_scene

FLAT_RMSE_TARGET_CM = 1.0
RUNS = {"survey preset (sgbm + sub-pixel)": {}, "sgbm": {"method": "sgbm"},
        "sgm + sub-pixel": {"method": "sgm", "post": None}}


def main() -> None:
    from heteronav.perception import PostProcess

    scene = load_scene("lab")
    out = {}
    for label, kw in RUNS.items():
        kw = dict(kw)
        if "post" in kw:
            kw["post"] = PostProcess(subpixel_window_px=7)
        out[label] = evaluate_sim(scene, **kw).to_dict()
    data = {"benchmark": "stereo_sim", "scene": "lab", "machine": machine(), "flat_rmse_target_cm": FLAT_RMSE_TARGET_CM,
            "runs": out}
    lines = ["# Stereo on the simulator's lab survey (exact truth)", "",
             f"{out[next(iter(out))]['n_pairs']} rig pairs, 960x720, baseline 0.06 m at 1.75 m. Flat ground: ground "
             "pixels farther than 5 cm from any labelled feature. Elevation error: z of the stereo point minus z "
             "of the true surface point on the same pixel ray.", "",
             "| method | region | pixels | disparity RMSE (px) | bad-1 | elevation RMSE (cm) | bias (cm) | s per pair |",
             "|---|---|---|---|---|---|---|---|"]
    for label, r in out.items():
        for region in ("flat", "hazard", "other"):
            e = r[region]
            lines.append(f"| {label} | {region} | {e['n_px']} | {e['disp_rmse_px']:.3f} | {100 * e['disp_bad1']:.2f} % | "
                         f"{e['elev_rmse_cm']:.2f} | {e['elev_bias_cm']:+.2f} | {r['time_s_per_pair']:.2f} |")
    lines += ["", "Hills and pits of at least 5 cm (relief: median inside 0.3 r minus median on a 1.6-2.2 r ring):", "",
              "| method | feature | true relief (cm) | estimated (cm) | shows up |", "|---|---|---|---|---|"]
    for label, r in out.items():
        for c in r["reliefs"]:
            lines.append(f"| {label} | {c['kind']} at ({c['x_m']:.2f}, {c['y_m']:.2f}) | {100 * c['true_relief_m']:+.1f} | "
                         f"{100 * c['est_relief_m']:+.1f} | {'yes' if c['detected'] else 'NO'} |")
    write_results("stereo_sim", data, "\n".join(lines) + "\n")
    print("\n".join(lines))
    best = out[next(iter(out))]
    assert best["flat"]["elev_rmse_cm"] <= FLAT_RMSE_TARGET_CM
    assert all(c["detected"] for c in best["reliefs"])


if __name__ == "__main__":
    main()
