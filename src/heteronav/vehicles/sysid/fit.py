"""The identification stage: black-box and grey-box models of one flight log, and their fit table.

Closed-loop handling (see ``docs/vehicles.md``): a flight log is recorded under feedback, and the
path from motor speeds to position is open-loop unstable (a double integrator behind an
attitude double integrator). So besides the thesis's motor-speed-to-output models we fit

* the **closed loop**, from the controller's set points (external, independent of the sensor
  noise) to each output: ARX per output and an N4SID state-space model;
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
from heteronav.vehicles.sysid.arx import ArxModel, fit_arx, predict_arx, simulate_arx
from heteronav.vehicles.sysid.greybox import estimate_grey_box, true_grey_box_values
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
    n4sid_order_reference, n4sid_order_motor : int
        States of the closed-loop and of the thesis-style (4-state) N4SID models.
    n4sid_block_rows : int
    """

    model_rate_hz: float = 50.0
    estimation_fraction: float = 0.8
    prediction_horizon_s: float = 0.2
    arx_orders: tuple[int, int, int] = (4, 4, 1)
    n4sid_order_reference: int = 12
    n4sid_order_motor: int = 4
    n4sid_block_rows: int = 10

    def __post_init__(self) -> None:
        in_range("model_rate_hz", self.model_rate_hz, 0.0, low_open=True)
        in_range("estimation_fraction", self.estimation_fraction, 0.1, 0.95)
        in_range("prediction_horizon_s", self.prediction_horizon_s, 0.0, low_open=True)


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
    steps = [s for s in ("arx_motor", "n4sid_motor", "arx_reference", "n4sid_reference", "rates", "grey_box")]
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

    def record(name, free_fit, pred_fit, free):
        for i, out in enumerate(OUTPUT_NAMES):
            per_output[out][name] = {
                "free_run_fit_pct": None if not np.isfinite(free_fit[i]) else float(free_fit[i]),
                "prediction_fit_pct": None if not np.isfinite(pred_fit[i]) else float(pred_fit[i]),
            }
        validation[name] = {"t_s": t[split:], "measured": y[split:], "free_run": free}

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
    sub_blocks = []
    if log.gyro_rad_s is not None:
        g = decimate(log.gyro_rad_s, factor)
        w2 = w ** 2
        # p from w4^2 - w2^2, q from w3^2 - w1^2, r from the yaw combination: integrators.
        drives = np.column_stack([w2[:, 3] - w2[:, 1], w2[:, 2] - w2[:, 0], -w2[:, 0] + w2[:, 1] - w2[:, 2] + w2[:, 3]])
        for i, name in enumerate(("p", "q", "r")):
            m = fit_arx(g[:split, i], drives[:split, i:i + 1], 1, 1, 1)
            free = simulate_arx(m, drives[split - 1:, i:i + 1], g[split - 1:split, i])
            pred = predict_arx(m, g[:, i], drives[:, i:i + 1], k)[split:]
            sub_blocks.append({"output": name, "input": ["w4^2-w2^2", "w3^2-w1^2", "yaw mix"][i],
                               "pole": float(m.poles[0]),
                               "free_run_fit_pct": float(fit_percent(g[split:, i], free)),
                               "prediction_fit_pct": float(fit_percent(g[split:, i], pred))})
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
