"""Vehicle benchmarks: UGV tracking, quadrotor steps/s, PID vs LQR, system identification.

Writes benchmarks/results/vehicles_{ugv,parking,quadrotor,control,sysid}.{json,md}. Only this script
asserts speed (>= 20,000 quadrotor steps/s).
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np
import scipy.linalg

from heteronav.io.atomic import write_json, write_text
from heteronav.vehicles.control import CascadedPid, LqrController, design_hover_lqr, simulate_closed_loop, step_metrics, step_reference
from heteronav.vehicles.logs import generate_log
from heteronav.vehicles.quadrotor import QuadrotorParams, hover_motor_speed_rad_s, hover_state, simulate_open_loop
from heteronav.vehicles.control.identified_lqr import IdentifiedLqrController, design_identified_lqr
from heteronav.vehicles.sysid import identify, n4sid
from heteronav.vehicles.control.lqr import discretize, hover_output_matrix
from heteronav.vehicles.quadrotor import linearize_hover
from heteronav.vehicles.sysid.fit import decimate
from heteronav.vehicles.sysid.n4sid import StateSpaceModel
from heteronav.vehicles.trajectory import SpeedLimits, figure_eight_path, time_parameterise
from heteronav.vehicles.ugv import DiffDriveParams
from heteronav.vehicles.ugv_control import ParkingGains, PolarParkingGains, PurePursuitParams, TrackingGains
from heteronav.vehicles.ugv_sim import UgvSimConfig, simulate_parking, simulate_ugv, tracking_metrics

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
          "| controller | variant | RMS cross-track [cm] | max [cm] | RMS heading [deg] | final [cm] | progress [%] | status |",
          "|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['controller']} | {r['variant']} | {100 * r['rms_cross_track_m']:.2f} | {100 * r['max_cross_track_m']:.2f} | "
           f"{r['rms_heading_error_deg']:.2f} | {100 * r['final_error_m']:.2f} | {100 * r['progress_fraction']:.1f} | "
           f"{r['status']} |" for r in rows]
    write_text(OUT / "vehicles_ugv.md", "\n".join(md) + "\n")


def parking() -> None:
    """Eq. 2.15 against the polar-coordinate law, 60 s from a few start poses (goal at the origin)."""
    starts = {"0.4 m sideways": (0.0, 0.4, 0.0), "1 m behind": (-1.0, 0.0, 0.0), "1 m ahead, facing away": (1.0, 0.0, 0.0),
              "diagonal, heading 90 deg": (-0.7, -0.7, np.pi / 2)}
    rows = []
    for cname, gains in (("eq. 2.15 (thesis)", ParkingGains()), ("polar (rho, alpha, beta)", PolarParkingGains())):
        for sname, start in starts.items():
            run = simulate_parking((0.0, 0.0, 0.0), start, gains, duration_s=60.0, rate_hz=50.0)
            end = run.pose[-1]
            rows.append({"controller": cname, "start": sname, "start_pose": list(start),
                         "final_distance_m": float(np.hypot(end[0], end[1])),
                         "final_heading_error_deg": float(abs(np.degrees(np.arctan2(np.sin(end[2]), np.cos(end[2])))))})
    long = simulate_parking((0.0, 0.0, 0.0), starts["0.4 m sideways"], ParkingGains(), duration_s=3000.0, rate_hz=20.0)
    d_long = {f"{t:.0f}": float(np.hypot(*long.pose[np.searchsorted(long.t_s, t), :2])) for t in (60.0, 600.0, 3000.0)}
    write_json(OUT / "vehicles_parking.json", {"goal": [0, 0, 0], "duration_s": 60.0, "rows": rows,
                                                "eq_2_15_sideways_distance_m_at_t_s": d_long})
    md = ["# UGV parking, 60 s to the goal pose (0, 0, 0)\n", "| controller | start | final distance [cm] | final heading error [deg] |",
          "|---|---|---|---|"]
    md += [f"| {r['controller']} | {r['start']} | {100 * r['final_distance_m']:.2f} | {r['final_heading_error_deg']:.2f} |" for r in rows]
    md += ["", "Eq. 2.15 from 0.4 m sideways, distance after " + ", ".join(f"{k} s: {100 * v:.1f} cm" for k, v in d_long.items())
           + " (algebraic decay, about t^-1/4; see `parking_control`)."]
    write_text(OUT / "vehicles_parking.md", "\n".join(md) + "\n")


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


#: Rate [Hz] and order of the N4SID model the identified-model LQR is designed on.
IDENTIFIED_RATE_HZ = 100.0
IDENTIFIED_ORDER = 12


def _identified_model(rate_hz: float = IDENTIFIED_RATE_HZ, order: int = IDENTIFIED_ORDER):
    """N4SID, motor speeds -> (x, y, z, roll, pitch, yaw), from the first 80 % of the seed-0 log."""
    log = generate_log(rng=0)
    factor = int(round(log.rate_hz / rate_hz))
    y, w = decimate(log.outputs, factor), decimate(log.motors_rad_s, factor)
    split = int(0.8 * len(y))
    return n4sid(y[:split], w[:split], order, 10, factor / log.rate_hz)


def _exact_linear_model(p: QuadrotorParams, dt_s: float = 1.0 / IDENTIFIED_RATE_HZ) -> StateSpaceModel:
    """The discretised hover linearisation in the identified model's form, with a Kalman gain."""
    A, B = discretize(*linearize_hover(p), dt_s)
    C = hover_output_matrix()
    S = scipy.linalg.solve_discrete_are(A.T, C.T, 1e-4 * np.eye(12), 1e-4 * np.eye(6))
    K = A @ S @ C.T @ np.linalg.inv(C @ S @ C.T + 1e-4 * np.eye(6))
    return StateSpaceModel(A=A, B=B, C=C, D=np.zeros((6, 4)), K=K, u_mean=np.full(4, hover_motor_speed_rad_s(p)),
                           y_mean=np.zeros(6), dt_s=dt_s)


#: A run whose position leaves the target by more than this is reported as flown away [m].
FLOWN_AWAY_M = 5.0


def control() -> None:
    p = QuadrotorParams()
    bryson = np.diag(1 / np.array([0.2, 0.2, 0.1, 1, 1, 0.5, 0.35, 0.35, 0.3, 4, 4, 2.0]) ** 2)
    ident = _identified_model()
    substeps = int(round(ident.dt_s / 1e-3))
    ctrls = {
        "cascaded PID": (CascadedPid(p), 1),
        "LQR hover linearisation, thesis Q=1 R=0.001, eq. 4.28 Kr": (LqrController(design_hover_lqr(p), p, "eq4.28"), 1),
        "LQR hover linearisation, thesis Q=1 R=0.001, unit-DC N": (LqrController(design_hover_lqr(p), p, "dc"), 1),
        "LQR hover linearisation, Bryson weights": (LqrController(design_hover_lqr(p, R=1 / 300.0 ** 2, state_weight=bryson), p), 1),
    }
    exact = _exact_linear_model(p)
    ctrls["same predictor-based LQR, exact linearisation as the model (100 Hz), Q=1 R=0.001"] = (
        IdentifiedLqrController(exact, design_identified_lqr(exact), p), substeps)
    for r_weight in (1e-3, 10.0):
        name = f"LQR on N4SID model from the log ({IDENTIFIED_ORDER} states, {IDENTIFIED_RATE_HZ:.0f} Hz), Q=1 R={r_weight:g}"
        ctrls[name] = (IdentifiedLqrController(ident, design_identified_lqr(ident, 1.0, r_weight), p), substeps)
    rows = []
    for name, (c, sub) in ctrls.items():
        run = simulate_closed_loop(c, step_reference((1, 1, 2, 0), 0.0), 12.0, p, plant_substeps=sub)
        ok = run.status.value == "ok"
        status = run.status.value
        if ok and np.max(np.linalg.norm(run.states[:, :3] - np.array([1.0, 1.0, 2.0]), axis=1)) > FLOWN_AWAY_M:
            status, ok = f"flew away (> {FLOWN_AWAY_M:g} m)", False
        for axis, (i, y0, y1) in zip("xyz", ((0, 0, 1), (1, 0, 1), (2, 1, 2))):
            m = step_metrics(run.t_s, run.states[:, i], y0, y1).as_dict() if ok else dict.fromkeys(
                ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error"))
            rows.append({"controller": name, "axis": axis, **m, "status": status,
                         "end_time_s": float(run.t_s[-1]),
                         "max_tilt_deg": float(np.degrees(np.abs(run.states[:, 6:8]).max()))})
    poles = np.abs(ident.poles)
    write_json(OUT / "vehicles_control.json", {"scenario": "simultaneous 1 m step in x, y, z from hover (section 4.2.4)",
                                                "plant": "nonlinear model, Tello defaults, perfect state feedback, 1 kHz",
                                                "identified_model": {"rate_hz": IDENTIFIED_RATE_HZ, "order": IDENTIFIED_ORDER,
                                                                     "log_seed": 0, "max_abs_pole": float(poles.max()),
                                                                     "unstable_poles": int(np.sum(poles > 1.0))},
                                                "rows": rows})
    f = lambda v, d=2: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    md = ["# PID vs LQR, 1 m step in x, y and z (nonlinear Tello model, 1 kHz)\n",
          "| controller | axis | rise [s] | settling 2 % [s] | overshoot [%] | final error [mm] | max tilt [deg] | status |",
          "|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['controller']} | {r['axis']} | {f(r['rise_time_s'])} | {f(r['settling_time_s'])} | {f(r['overshoot_pct'], 1)} | "
           f"{f(None if r['steady_state_error'] is None else 1000 * r['steady_state_error'], 1)} | {r['max_tilt_deg']:.1f} | "
           f"{'diverged at %.2f s' % r['end_time_s'] if r['status'] == 'diverged' else r['status']} |" for r in rows]
    md += ["", f"The N4SID model (motor speeds -> x, y, z, roll, pitch, yaw; {IDENTIFIED_ORDER} states at "
           f"{IDENTIFIED_RATE_HZ:.0f} Hz, first 80 % of the seed-0 log) has {int(np.sum(poles > 1.0))} poles outside the "
           f"unit circle (largest |z| = {poles.max():.4f}); the true plant has none. The controller runs the model's "
           "Kalman predictor on the measured outputs; with the exact discretised linearisation in its place the same "
           "controller tracks the step (the row above; tests/vehicles/test_control.py), so the divergence is the model's: identified "
           "from closed-loop data, motor speeds -> outputs is open-loop unstable and its input is correlated with "
           "the sensor noise through the feedback (docs/vehicles.md)."]
    write_text(OUT / "vehicles_control.md", "\n".join(md) + "\n")


def sysid() -> None:
    log = generate_log(rng=0)
    res = identify(log)
    t = res.table
    write_json(OUT / "vehicles_sysid.json", {"seed": 0, **t})
    models = list(dict.fromkeys(m for o in t["outputs"] for m in o["models"]))
    f = lambda v: "diverged" if v is None else (f"{v:.1f}" if v > -1000 else "< -1000")  # noqa: E731
    md = ["# System identification, simulated 50 s log at 1 kHz (models at 50 Hz, 80/20 split)\n",
          f"Free-run / {t['prediction_horizon_s']:.1f}-s-ahead prediction fit % on the validation data "
          "(`-`: the model does not have that output). Inputs: `*_motor` and `grey_box_model` the motor speeds "
          "(the thesis's set-up; open-loop unstable, kept as the failing baseline), `*_reference` the position "
          "and yaw set points, `*_attitude_ref` and `inner_loop` the attitude set points (the inner closed loop).\n",
          "| output | " + " | ".join(models) + " |", "|---|" + "---|" * len(models)]
    for o in t["outputs"]:
        cells = [f"{f(o['models'][m]['free_run_fit_pct'])} / {f(o['models'][m]['prediction_fit_pct'])}"
                 if m in o["models"] else "-" for m in models]
        md.append(f"| {o['output']} | " + " | ".join(cells) + " |")
    md += ["", "Why: the thesis's motor-speed models (`arx_motor`, `n4sid_motor`) are the failing baseline. Motor speeds -> "
           "outputs is open-loop unstable (integrators), and under feedback the motor speeds are correlated with the sensor "
           "noise, so a free run drifts or diverges. `grey_box_model` is the physical model with the grey-box parameters "
           "(estimated on the same 80 %) driven by the same motor speeds: it drifts too in free run, for the same reason, "
           "but predicts 0.2 s ahead better than either black box on every output. From the position set points "
           "(`*_reference`) the positions fit, but roll and pitch do not: in closed loop they are mostly the camera "
           "noise's response through the position loop. From the logged attitude set points (the inner loop's "
           "references) the attitude fits: `inner_loop` (rate loop plus exact Euler kinematics) is >= 90 % on all three."]
    md += ["\n## Motor speed -> body rate sub-blocks (ARX 1,1,1 at 500 Hz)\n", "| output | pole | free-run % | prediction % |", "|---|---|---|---|"]
    md += [f"| {s['output']} | {s['pole']:.4f} | {s['free_run_fit_pct']:.1f} | {s['prediction_fit_pct']:.1f} |" for s in t["sub_blocks"]]
    md += ["\n## Grey box (least squares)\n", "| parameter | estimate | true | error % |", "|---|---|---|---|"]
    md += [f"| {g['name']}{'' if g['identifiable'] else ' (needs Jz)'} | {g['estimate']:.4g} | {g['true']:.4g} | {g['error_pct']:+.2f} |" for g in t["grey_box"]]
    write_text(OUT / "vehicles_sysid.md", "\n".join(md) + "\n")


if __name__ == "__main__":
    ugv()
    parking()
    quadrotor()
    control()
    sysid()
