"""The identification stage: black-box and grey-box models of one flight log, and their fit table.

Closed-loop handling (see ``docs/vehicles.md``): a flight log is recorded under feedback, and the
path from motor speeds to position is open-loop unstable (a double integrator behind an
attitude double integrator). So besides the thesis's motor-speed-to-output models we fit

* the **closed loop**, from the controller's set points (external, independent of the sensor
  noise) to each output: ARX per output and an N4SID state-space model;
* the **inner closed loop**, from the attitude set points (logged ``roll_ref_deg``,
  ``pitch_ref_deg``, ``yaw_ref_deg``) to the attitude: MISO ARX and N4SID (linear), and the
  structured model of :mod:`.inner_loop` (rate loop plus exact Euler kinematics). Only these reach
  90 % free-run fit on roll and pitch: from the position set points, roll and pitch are mostly
  the camera noise's response through the position loop;
* the **sub-block** from motor speeds to body rates (gyro), which is a single integrator;
* the **grey-box** physical parameters (:mod:`.greybox`).

Each model is fitted on the first 80 % of the (decimated) log and scored on the last 20 % by the
free-run fit and the k-step-ahead prediction fit, MATLAB ``compare`` style.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.progress import ProgressHook
from heteronav.vehicles.logs import OUTPUT_NAMES, FlightLog
from heteronav.vehicles.quadrotor import QuadrotorParams, simulate_open_loop
from heteronav.vehicles.sysid.arx import ArxModel, fit_arx, predict_arx, simulate_arx
from heteronav.vehicles.sysid.greybox import estimate_grey_box, true_grey_box_values
from heteronav.vehicles.sysid.inner_loop import (
    fit_inner_loop, predict_inner_loop, simulate_inner_loop, smoothed_state,
)
from heteronav.vehicles.sysid.metrics import fit_percent
from heteronav.vehicles.sysid.n4sid import StateSpaceModel, initial_state, n4sid, predict_ss, simulate_ss


@dataclass(frozen=True)
class SysidConfig:
    """Settings of :func:`identify`.

    Parameters
    ----------
    model_rate_hz : float
        Rate the black-box models work at [Hz]; the log is block-averaged down to it.
    estimation_fraction : float
        Share of the samples used for estimation (the thesis's 80 %).
    prediction_horizon_s : float
        ``k`` of the k-step-ahead fit [s].
    arx_orders : (int, int, int)
        ``(na, nb, nk)`` of the ARX models.
    n4sid_order_reference, n4sid_order_motor, n4sid_order_attitude : int
        States of the closed-loop, of the thesis-style (4-state) and of the inner-loop (attitude
        set point -> attitude) N4SID models.
    n4sid_block_rows : int
    sub_block_rate_hz : float
        Rate of the motor-speed -> body-rate sub-block fits [Hz] (capped at the log rate).
    """

    model_rate_hz: float = 50.0
    estimation_fraction: float = 0.8
    prediction_horizon_s: float = 0.2
    arx_orders: tuple[int, int, int] = (4, 4, 1)
    n4sid_order_reference: int = 12
    n4sid_order_motor: int = 4
    n4sid_order_attitude: int = 6
    n4sid_block_rows: int = 10
    sub_block_rate_hz: float = 500.0

    def __post_init__(self) -> None:
        in_range("model_rate_hz", self.model_rate_hz, 0.0, low_open=True)
        in_range("estimation_fraction", self.estimation_fraction, 0.1, 0.95)
        in_range("prediction_horizon_s", self.prediction_horizon_s, 0.0, low_open=True)
        in_range("sub_block_rate_hz", self.sub_block_rate_hz, 0.0, low_open=True)


@dataclass(frozen=True)
class SysidResult:
    """Output of :func:`identify`: ``table`` is the fit.json content, ``models`` the models.json one."""

    table: dict
    models: dict
    validation: dict  # name -> {"t_s", "measured", "free_run"} arrays for plotting


def decimate(x: np.ndarray, factor: int) -> np.ndarray:
    """Block-average ``x`` (N, ...) by ``factor`` (a simple anti-alias filter), dropping the tail."""
    n = (len(x) // factor) * factor
    return x[:n].reshape(n // factor, factor, *x.shape[1:]).mean(axis=1)


def _score_arx(models: list[ArxModel], y, u, split, k):
    hist = max(max(len(m.a), m.nk + m.b.shape[1] - 1) for m in models)
    free = np.column_stack([simulate_arx(m, u[split - hist:], y[split - hist:split, i]) for i, m in enumerate(models)])
    pred = np.column_stack([predict_arx(m, y[:, i], u, k)[split:] for i, m in enumerate(models)])
    return fit_percent(y[split:], free), fit_percent(y[split:], pred), free


def _score_ss(model: StateSpaceModel, y, u, split, k):
    x0 = initial_state(model, y[:split], u[:split])
    free = simulate_ss(model, u[split:], x0)
    pred = predict_ss(model, y, u, k)[split:]
    return fit_percent(y[split:], free), fit_percent(y[split:], pred), free


def _score_inner_loop(log: FlightLog, factor: int, split: int, k: int, y_att):
    """Fit the structured inner loop on the estimation part; free-run and k-step fit on the rest.

    Simulated at the log rate, then block-averaged like the measurements. Returns the two fits,
    the free run and the model.
    """
    s0 = split * factor
    n_blocks = len(y_att)
    model = fit_inner_loop(log.t_s[:s0], log.outputs[:s0, 3:6], log.gyro_rad_s[:s0], log.attitude_reference_rad[:s0])
    att_s, rates_s = smoothed_state(log.t_s, log.outputs[:, 3:6], log.gyro_rad_s)
    ref = log.attitude_reference_rad
    free_fine = simulate_inner_loop(model, ref[s0:n_blocks * factor], att_s[s0], rates_s[s0])
    free = decimate(free_fine, factor)
    blocks = np.arange(split, n_blocks)
    # From the measured state at the last sample before block j - k, over blocks j - k .. j; the
    # last f predicted samples are block j.
    starts = (blocks - k) * factor - 1
    pred_fine = predict_inner_loop(model, att_s, rates_s, ref, starts, (k + 1) * factor)
    pred = pred_fine[:, -factor:].mean(axis=1)
    return fit_percent(y_att[split:], free), fit_percent(y_att[split:], pred), free, model


def grey_box_params(estimates, mass_kg: float, arm_m: float, jz_kg_m2: float | None) -> QuadrotorParams:
    """A :class:`QuadrotorParams` from grey-box estimates (``J_z`` = 1 when unknown: only
    ``b / J_z`` matters for the yaw rate). Motor limits are opened: the logged speeds are applied."""
    e = {g.name: g.estimate for g in estimates}
    jz = 1.0 if jz_kg_m2 is None else float(jz_kg_m2)
    k = e["thrust_coeff_n_s2"]
    return QuadrotorParams(mass_kg=mass_kg, arm_m=arm_m, inertia_kg_m2=(e["jx_kg_m2"], e["jy_kg_m2"], jz),
                           thrust_coeff_n_s2=k, torque_ratio_m=e["yaw_coeff_over_jz"] * jz / k,
                           drag_n_s_m=(e["drag_x_n_s_m"], e["drag_y_n_s_m"], e["drag_z_n_s_m"]),
                           max_motor_speed_rad_s=1e6)


def _measured_states(log: FlightLog) -> np.ndarray:
    """Full 16-states from the log: un-held, smoothed position and its derivative, smoothed
    attitude and gyro, and the logged motor speeds (initial states for the grey-box model)."""
    from scipy.signal import savgol_filter

    from heteronav.vehicles.sysid.greybox import CAMERA_WINDOW_S, SG_ORDER, _window, unhold

    dt = 1.0 / log.rate_hz
    wc = _window(log.rate_hz, CAMERA_WINDOW_S)
    pos = savgol_filter(unhold(log.t_s, log.outputs[:, 0:3]), wc, SG_ORDER, axis=0)
    att, rates = smoothed_state(log.t_s, log.outputs[:, 3:6], log.gyro_rad_s)
    return np.column_stack([pos, np.gradient(pos, dt, axis=0), att, rates, log.motors_rad_s])


def _score_grey_box(log: FlightLog, estimates, mass, arm, jz, factor: int, split: int, k: int, y):
    """Free-run and k-step fit of the grey-box model driven by the logged motor speeds."""
    params = grey_box_params(estimates, mass, arm, jz)
    dt = 1.0 / log.rate_hz
    x = _measured_states(log)
    s0 = split * factor
    n = len(y) * factor
    out_idx = [0, 1, 2, 6, 7, 8]
    run = simulate_open_loop(x[s0], log.motors_rad_s[s0:n - 1], dt, params)
    fine = np.full((n - s0, 6), np.nan)
    fine[: len(run.states)] = run.states[:, out_idx]
    if run.status.value != "ok":
        fine[len(run.states) - 1:] = np.nan
    free = decimate(fine, factor)
    pred = np.empty((len(y) - split, 6))
    for row, j in enumerate(range(split, len(y))):
        start = (j - k) * factor - 1
        r = simulate_open_loop(x[start], log.motors_rad_s[start:(j + 1) * factor - 1], dt, params)
        seg = r.states[1:, out_idx][-factor:]
        pred[row] = seg.mean(axis=0) if r.status.value == "ok" and len(seg) == factor else np.nan
    return fit_percent(y[split:], free), fit_percent(y[split:], pred), free


def identify(log: FlightLog, config: SysidConfig = SysidConfig(), progress: ProgressHook | None = None) -> SysidResult:
    """Fit every model the log supports and score them on the validation part.

    Parameters
    ----------
    log : FlightLog
    config : SysidConfig
    progress : ProgressHook, optional

    Returns
    -------
    SysidResult

    Raises
    ------
    InputError
        If the log is too short for the model orders, or its rate is below ``model_rate_hz``.
    """
    factor = int(round(log.rate_hz / config.model_rate_hz))
    if factor < 1:
        raise InputError(f"model_rate_hz: expected at most the log rate {log.rate_hz:.1f} Hz, got {config.model_rate_hz}")
    dt = factor / log.rate_hz
    t = decimate(log.t_s, factor)
    y = decimate(log.outputs, factor)
    w = decimate(log.motors_rad_s, factor)
    split = int(config.estimation_fraction * len(t))
    k = max(int(round(config.prediction_horizon_s / dt)), 1)
    na, nb, nk = config.arx_orders
    if split < 10 * (na + 4 * nb) or len(t) - split < 10:
        raise InputError(f"log: expected more samples for ARX orders {config.arx_orders} at "
                         f"{config.model_rate_hz:g} Hz, got {len(t)} after decimation")
    steps = ["arx_motor", "n4sid_motor", "arx_reference", "n4sid_reference", "arx_attitude_ref",
             "n4sid_attitude_ref", "inner_loop", "rates", "grey_box"]
    done = 0

    def tick(label):
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, len(steps), label)

    per_output = {name: {} for name in OUTPUT_NAMES}
    models: dict = {"model_rate_hz": 1.0 / dt, "estimation_samples": split}
    validation: dict = {}
    notes = []

    def record(name, free_fit, pred_fit, free, outputs=OUTPUT_NAMES):
        for i, out in enumerate(outputs):
            per_output[out][name] = {
                "free_run_fit_pct": None if not np.isfinite(free_fit[i]) else float(free_fit[i]),
                "prediction_fit_pct": None if not np.isfinite(pred_fit[i]) else float(pred_fit[i]),
            }
        full = np.full((len(t) - split, len(OUTPUT_NAMES)), np.nan)
        full[:, [OUTPUT_NAMES.index(o) for o in outputs]] = free
        validation[name] = {"t_s": t[split:], "measured": y[split:], "free_run": full}

    # 1. Thesis style: motor speeds -> outputs (biased and unstable under feedback; kept to show it).
    arx_m = [fit_arx(y[:split, i], w[:split], na, nb, nk) for i in range(6)]
    record("arx_motor", *_score_arx(arx_m, y, w, split, k))
    models["arx_motor"] = {out: m.as_dict() for out, m in zip(OUTPUT_NAMES, arx_m)}
    tick("ARX motor -> output")
    ss_m = n4sid(y[:split], w[:split], config.n4sid_order_motor, config.n4sid_block_rows, dt)
    record("n4sid_motor", *_score_ss(ss_m, y, w, split, k))
    models["n4sid_motor"] = ss_m.as_dict()
    tick("N4SID motor -> output")
    if log.reference is not None:
        r = decimate(log.reference, factor)
        arx_r = [fit_arx(y[:split, i], r[:split], na, nb, nk) for i in range(6)]
        record("arx_reference", *_score_arx(arx_r, y, r, split, k))
        models["arx_reference"] = {out: m.as_dict() for out, m in zip(OUTPUT_NAMES, arx_r)}
        tick("ARX reference -> output")
        ss_r = n4sid(y[:split], r[:split], config.n4sid_order_reference, config.n4sid_block_rows, dt)
        record("n4sid_reference", *_score_ss(ss_r, y, r, split, k))
        models["n4sid_reference"] = ss_r.as_dict()
        tick("N4SID reference -> output")
    else:
        notes.append("no reference columns: closed-loop (reference -> output) models skipped")
        tick("skip")
        tick("skip")
    att_names = OUTPUT_NAMES[3:6]
    if log.attitude_reference_rad is not None:
        ra = decimate(log.attitude_reference_rad, factor)
        ya = y[:, 3:6]
        arx_a = [fit_arx(ya[:split, i], ra[:split], na, nb, nk) for i in range(3)]
        record("arx_attitude_ref", *_score_arx(arx_a, ya, ra, split, k), outputs=att_names)
        models["arx_attitude_ref"] = {out: m.as_dict() for out, m in zip(att_names, arx_a)}
        tick("ARX attitude set point -> attitude")
        ss_a = n4sid(ya[:split], ra[:split], config.n4sid_order_attitude, config.n4sid_block_rows, dt)
        record("n4sid_attitude_ref", *_score_ss(ss_a, ya, ra, split, k), outputs=att_names)
        models["n4sid_attitude_ref"] = ss_a.as_dict()
        tick("N4SID attitude set point -> attitude")
        if log.gyro_rad_s is not None:
            *scores, inner = _score_inner_loop(log, factor, split, k, ya)
            record("inner_loop", *scores, outputs=att_names)
            models["inner_loop"] = inner.as_dict()
        else:
            notes.append("no gyro columns: the structured inner-loop model is skipped")
        tick("inner loop")
    else:
        notes.append("no roll_ref_deg / pitch_ref_deg columns (attitude set points): the inner-loop models "
                     "arx_attitude_ref, n4sid_attitude_ref and inner_loop are skipped; they are the only "
                     "models that reach 90 % free-run fit on roll and pitch from closed-loop data")
        for _ in range(3):
            tick("skip")
    sub_blocks = []
    if log.gyro_rad_s is not None:
        # The rate loop is fast (poles near 20 rad/s, 20 ms dither): fit the integrators near the
        # log rate, where block averaging does not smear the input (at 50 Hz the pole came out 0.9).
        fs = max(int(round(log.rate_hz / config.sub_block_rate_hz)), 1)
        g = decimate(log.gyro_rad_s, fs)
        w2 = decimate(log.motors_rad_s ** 2, fs)
        split_s = int(config.estimation_fraction * len(g))
        k_s = max(int(round(config.prediction_horizon_s * log.rate_hz / fs)), 1)
        # p from w4^2 - w2^2, q from w3^2 - w1^2, r from the yaw combination: integrators.
        drives = np.column_stack([w2[:, 3] - w2[:, 1], w2[:, 2] - w2[:, 0], -w2[:, 0] + w2[:, 1] - w2[:, 2] + w2[:, 3]])
        for i, name in enumerate(("p", "q", "r")):
            m = fit_arx(g[:split_s, i], drives[:split_s, i:i + 1], 1, 1, 1)
            free = simulate_arx(m, drives[split_s - 1:, i:i + 1], g[split_s - 1:split_s, i])
            pred = predict_arx(m, g[:, i], drives[:, i:i + 1], k_s)[split_s:]
            sub_blocks.append({"output": name, "input": ["w4^2-w2^2", "w3^2-w1^2", "yaw mix"][i],
                               "pole": float(m.poles[0]), "rate_hz": log.rate_hz / fs,
                               "free_run_fit_pct": float(fit_percent(g[split_s:, i], free)),
                               "prediction_fit_pct": float(fit_percent(g[split_s:, i], pred))})
            models[f"rate_{name}"] = m.as_dict()
    tick("motor -> body-rate sub-blocks")
    grey = None
    if log.gyro_rad_s is not None and log.accel_m_s2 is not None:
        truth = log.truth or {}
        mass = truth.get("mass_kg", (log.metadata or {}).get("mass_kg"))
        arm = truth.get("arm_m", (log.metadata or {}).get("arm_m"))
        if mass is None or arm is None:
            notes.append("grey box skipped: the log's metadata gives no mass_kg and arm_m")
        else:
            jz = truth.get("inertia_kg_m2", [None] * 3)[2] if truth else (log.metadata or {}).get("jz_kg_m2")
            est = estimate_grey_box(log.t_s, log.motors_rad_s, log.outputs, log.gyro_rad_s, log.accel_m_s2,
                                    float(mass), float(arm), jz)
            tv = true_grey_box_values(truth) if "thrust_coeff_n_s2" in truth else {}
            grey = []
            for e in est:
                entry = {"name": e.name, "estimate": e.estimate, "std": e.std, "unit": e.unit,
                         "identifiable": e.identifiable}
                if e.name in tv:
                    entry["true"] = tv[e.name]
                    entry["error_pct"] = 100.0 * (e.estimate - tv[e.name]) / tv[e.name]
                grey.append(entry)
            # The grey box as a model on the same inputs as the black boxes (thesis 4.2.2-4.2.4):
            # re-estimated on the estimation part only, then simulated from the motor speeds.
            s0 = split * factor
            est_e = estimate_grey_box(log.t_s[:s0], log.motors_rad_s[:s0], log.outputs[:s0], log.gyro_rad_s[:s0],
                                      log.accel_m_s2[:s0], float(mass), float(arm), jz)
            record("grey_box_model", *_score_grey_box(log, est_e, float(mass), float(arm), jz, factor, split, k, y))
    else:
        notes.append("no gyro/accelerometer columns: grey box skipped")
    tick("grey box")
    table = {
        "n_samples": int(len(log.t_s)), "log_rate_hz": log.rate_hz, "model_rate_hz": 1.0 / dt,
        "estimation_fraction": config.estimation_fraction, "prediction_horizon_steps": k,
        "prediction_horizon_s": k * dt, "arx_orders": list(config.arx_orders),
        "outputs": [{"output": out, "models": per_output[out]} for out in OUTPUT_NAMES],
        "sub_blocks": sub_blocks, "grey_box": grey, "notes": notes,
    }
    return SysidResult(table=table, models=models, validation=validation)
