"""Vehicle benchmarks: UGV tracking, quadrotor steps/s, PID vs LQR, system identification.

Writes benchmarks/results/vehicles_{ugv,quadrotor,control,sysid}.{json,md}. Only this script
asserts speed (>= 20,000 quadrotor steps/s).
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np

from heteronav.io.atomic import write_json, write_text
from heteronav.vehicles.control import CascadedPid, LqrController, design_hover_lqr, simulate_closed_loop, step_metrics, step_reference
from heteronav.vehicles.logs import generate_log
from heteronav.vehicles.quadrotor import QuadrotorParams, hover_motor_speed_rad_s, hover_state, simulate_open_loop
from heteronav.vehicles.sysid import identify
from heteronav.vehicles.trajectory import SpeedLimits, figure_eight_path, time_parameterise
from heteronav.vehicles.ugv import DiffDriveParams
from heteronav.vehicles.ugv_control import PurePursuitParams, TrackingGains
from heteronav.vehicles.ugv_sim import UgvSimConfig, simulate_ugv, tracking_metrics

OUT = Path(__file__).parent / "results"
MIN_STEPS_PER_S = 20_000


def ugv() -> None:
    traj = time_parameterise(figure_eight_path(), SpeedLimits(v_max_m_s=0.3))
    variants = {
        "ideal": (UgvSimConfig(), DiffDriveParams()),
        "noise 1 cm + 1 deg": (UgvSimConfig(pose_noise_m=0.01, heading_noise_rad=np.radians(1.0)), DiffDriveParams()),
        "delay 100 ms": (UgvSimConfig(delay_s=0.1), DiffDriveParams()),
        "slip 10 %": (UgvSimConfig(), DiffDriveParams(slip_fraction=0.1)),
        "all three": (UgvSimConfig(pose_noise_m=0.01, heading_noise_rad=np.radians(1.0), delay_s=0.1),
                      DiffDriveParams(slip_fraction=0.1)),
    }
    rows = []
    for cname, ctrl in (("tracking (eq. 2.14)", TrackingGains()), ("pure pursuit", PurePursuitParams())):
        for vname, (cfg, par) in variants.items():
            m = tracking_metrics(simulate_ugv(traj, ctrl, par, cfg, rng=0), traj).as_dict()
            rows.append({"controller": cname, "variant": vname, **m})
    write_json(OUT / "vehicles_ugv.json", {"path": "figure-eight 2 m x 1 m", "path_length_m": traj.length_m,
                                            "v_max_m_s": 0.3, "rate_hz": 50.0, "seed": 0, "rows": rows})
    md = ["# UGV tracking, figure-eight at 0.3 m/s, 50 Hz\n",
          "| controller | variant | RMS cross-track [cm] | max [cm] | RMS heading [deg] | final [cm] | status |",
          "|---|---|---|---|---|---|---|"]
    md += [f"| {r['controller']} | {r['variant']} | {100 * r['rms_cross_track_m']:.2f} | {100 * r['max_cross_track_m']:.2f} | "
           f"{r['rms_heading_error_deg']:.2f} | {100 * r['final_error_m']:.2f} | {r['status']} |" for r in rows]
    write_text(OUT / "vehicles_ugv.md", "\n".join(md) + "\n")


def quadrotor() -> dict:
    p = QuadrotorParams()
    cmds = np.full((10, 4), hover_motor_speed_rad_s(p))
    simulate_open_loop(hover_state(p), cmds, 1e-3, p)  # compile
    n = 1_000_000
    cmds = np.full((n, 4), hover_motor_speed_rad_s(p)) + np.random.default_rng(0).normal(0, 5, (n, 4))
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        simulate_open_loop(hover_state(p), cmds, 1e-3, p)
        best = max(best, n / (time.perf_counter() - t0))
    res = {"steps_per_s_open_loop": best, "integrator": "RK4, fixed 1 ms, numba", "cpu": platform.processor() or platform.machine(),
           "hover_rpm": hover_motor_speed_rad_s(p) * 60 / (2 * np.pi)}
    t0 = time.perf_counter()
    simulate_closed_loop(CascadedPid(p), (0, 0, 1, 0), 5.0, p)
    res["steps_per_s_closed_loop_python_pid"] = 5001 / (time.perf_counter() - t0)
    write_json(OUT / "vehicles_quadrotor.json", res)
    write_text(OUT / "vehicles_quadrotor.md",
               "# Quadrotor simulation speed (one core)\n\n| mode | steps/s |\n|---|---|\n"
               f"| open loop, numba RK4 | {best:,.0f} |\n| closed loop, Python PID each step | "
               f"{res['steps_per_s_closed_loop_python_pid']:,.0f} |\n\nHover speed derived: {res['hover_rpm']:.0f} rpm.\n")
    assert best >= MIN_STEPS_PER_S, f"quadrotor: {best:.0f} steps/s < {MIN_STEPS_PER_S}"
    return res


def control() -> None:
    p = QuadrotorParams()
    bryson = np.diag(1 / np.array([0.2, 0.2, 0.1, 1, 1, 0.5, 0.35, 0.35, 0.3, 4, 4, 2.0]) ** 2)
    ctrls = {
        "cascaded PID": CascadedPid(p),
        "LQR, thesis Q=1 R=0.001, eq. 4.28 Kr": LqrController(design_hover_lqr(p), p, "eq4.28"),
        "LQR, thesis Q=1 R=0.001, unit-DC N": LqrController(design_hover_lqr(p), p, "dc"),
        "LQR, Bryson weights": LqrController(design_hover_lqr(p, R=1 / 300.0 ** 2, state_weight=bryson), p),
    }
    rows = []
    for name, c in ctrls.items():
        run = simulate_closed_loop(c, step_reference((1, 1, 2, 0), 0.0), 12.0, p)
        for axis, (i, y0, y1) in zip("xyz", ((0, 0, 1), (1, 0, 1), (2, 1, 2))):
            m = step_metrics(run.t_s, run.states[:, i], y0, y1).as_dict()
            rows.append({"controller": name, "axis": axis, **m, "max_tilt_deg": float(np.degrees(np.abs(run.states[:, 6:8]).max()))})
    write_json(OUT / "vehicles_control.json", {"scenario": "simultaneous 1 m step in x, y, z from hover (section 4.2.4)",
                                                "plant": "nonlinear model, Tello defaults, perfect state feedback, 1 kHz", "rows": rows})
    f = lambda v, d=2: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    md = ["# PID vs LQR, 1 m step in x, y and z (nonlinear Tello model, 1 kHz)\n",
          "| controller | axis | rise [s] | settling 2 % [s] | overshoot [%] | final error [mm] | max tilt [deg] |",
          "|---|---|---|---|---|---|---|"]
    md += [f"| {r['controller']} | {r['axis']} | {f(r['rise_time_s'])} | {f(r['settling_time_s'])} | {f(r['overshoot_pct'], 1)} | "
           f"{f(1000 * r['steady_state_error'], 1)} | {r['max_tilt_deg']:.1f} |" for r in rows]
    write_text(OUT / "vehicles_control.md", "\n".join(md) + "\n")


def sysid() -> None:
    log = generate_log(rng=0)
    res = identify(log)
    t = res.table
    write_json(OUT / "vehicles_sysid.json", {"seed": 0, **t})
    models = list(t["outputs"][0]["models"])
    f = lambda v: "diverged" if v is None else (f"{v:.1f}" if v > -1000 else "< -1000")  # noqa: E731
    md = ["# System identification, simulated 50 s log at 1 kHz (models at 50 Hz, 80/20 split)\n",
          f"Free-run / {t['prediction_horizon_s']:.1f}-s-ahead prediction fit % on the validation data.\n",
          "| output | " + " | ".join(models) + " |", "|---|" + "---|" * len(models)]
    for o in t["outputs"]:
        md.append(f"| {o['output']} | " + " | ".join(f"{f(o['models'][m]['free_run_fit_pct'])} / {f(o['models'][m]['prediction_fit_pct'])}" for m in models) + " |")
    md += ["\n## Motor speed -> body rate sub-blocks (ARX 1,1,1)\n", "| output | pole | free-run % | prediction % |", "|---|---|---|---|"]
    md += [f"| {s['output']} | {s['pole']:.4f} | {s['free_run_fit_pct']:.1f} | {s['prediction_fit_pct']:.1f} |" for s in t["sub_blocks"]]
    md += ["\n## Grey box (least squares)\n", "| parameter | estimate | true | error % |", "|---|---|---|---|"]
    md += [f"| {g['name']}{'' if g['identifiable'] else ' (needs Jz)'} | {g['estimate']:.4g} | {g['true']:.4g} | {g['error_pct']:+.2f} |" for g in t["grey_box"]]
    write_text(OUT / "vehicles_sysid.md", "\n".join(md) + "\n")


if __name__ == "__main__":
    ugv()
    quadrotor()
    control()
    sysid()
