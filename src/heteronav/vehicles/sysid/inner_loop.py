"""The inner closed loop, attitude set point -> attitude, as a structured (grey-box) model.

In a cascaded flight controller the attitude loop is driven by the attitude set points that the
position loop computes. Identified from those set points (logged as ``roll_ref_deg``,
``pitch_ref_deg``, ``yaw_ref_deg``), the attitude is explained by external-to-the-inner-loop
signals; from the position set points it is not, because in closed loop roll and pitch are driven
mostly by the camera noise going through the position loop (``docs/vehicles.md``).

The model is, per body axis ``i`` (p, q, r with the roll, pitch and yaw set points),

    d(omega_i)/dt = kp_i wrap(ref_i - att_i) - kd_i omega_i + c_i

and the attitude follows from the body rates by the exact Z-Y-X Euler kinematics (geometry, not
identified). Nine parameters ``kp, kd, c`` are fitted by linear least squares on the gyroscope
derivative; the kinematics carry the cross-axis coupling (a yawing vehicle that is pitched rolls
in Euler angles) that a linear black-box model from the set points cannot represent, which is
what costs the linear models most of their yaw fit.

Free-run simulation uses only the set points and an initial state; the k-step-ahead prediction
starts from the measured attitude and (smoothed) gyro ``k`` samples back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from heteronav.checks import as_array, finite, positive
from heteronav.errors import InputError

#: Savitzky-Golay window used on every signal before the least-squares fit [s], and its order.
SMOOTH_WINDOW_S = 0.05
SMOOTH_ORDER = 3


@dataclass(frozen=True)
class InnerLoopModel:
    """Identified inner attitude loop.

    Attributes
    ----------
    kp : (3,) ndarray
        Angular acceleration per rad of set-point error, roll, pitch, yaw [1/s^2].
    kd : (3,) ndarray
        Rate damping [1/s].
    bias : (3,) ndarray
        Constant angular acceleration [rad/s^2].
    dt_s : float
        Integration step (the log's sample time) [s].
    """

    kp: np.ndarray
    kd: np.ndarray
    bias: np.ndarray
    dt_s: float

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {"kp_per_s2": self.kp.tolist(), "kd_per_s": self.kd.tolist(), "bias_rad_s2": self.bias.tolist(),
                "dt_s": self.dt_s}


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _window(rate_hz: float) -> int:
    w = max(int(round(SMOOTH_WINDOW_S * rate_hz)) | 1, SMOOTH_ORDER + 2)
    return w + 1 if w % 2 == 0 else w


def fit_inner_loop(t_s, attitude_rad, rates_rad_s, attitude_reference_rad) -> InnerLoopModel:
    """Least-squares fit of the inner-loop model.

    Parameters
    ----------
    t_s : (N,) array_like
        Uniformly sampled times [s].
    attitude_rad : (N, 3) array_like
        Measured roll, pitch, yaw [rad] (yaw unwrapped).
    rates_rad_s : (N, 3) array_like
        Gyroscope body rates p, q, r (FLU) [rad/s].
    attitude_reference_rad : (N, 3) array_like
        Set points roll, pitch, yaw [rad].

    Returns
    -------
    InnerLoopModel

    Raises
    ------
    InputError
        For mismatched shapes or too few samples.
    """
    t = finite("t_s", as_array("t_s", t_s, (None,)))
    n = len(t)
    att = finite("attitude_rad", as_array("attitude_rad", attitude_rad, (n, 3)))
    w = finite("rates_rad_s", as_array("rates_rad_s", rates_rad_s, (n, 3)))
    ref = finite("attitude_reference_rad", as_array("attitude_reference_rad", attitude_reference_rad, (n, 3)))
    dt = float(np.mean(np.diff(t))) if n > 1 else 0.0
    win = _window(1.0 / dt) if dt > 0 else 0
    if n < 10 * max(win, 1):
        raise InputError(f"log: expected at least {10 * max(win, 1)} samples for the inner-loop fit, got {n}")

    def smooth(x):
        return savgol_filter(x, win, SMOOTH_ORDER, axis=0)

    ws, atts, refs = smooth(w), smooth(att), smooth(ref)
    dw = np.gradient(ws, dt, axis=0)
    trim = slice(win, n - win)
    kp, kd, bias = np.empty(3), np.empty(3), np.empty(3)
    for i in range(3):
        A = np.column_stack([_wrap(refs[:, i] - atts[:, i]), -ws[:, i], np.ones(n)])[trim]
        theta, *_ = np.linalg.lstsq(A, dw[trim, i], rcond=None)
        kp[i], kd[i], bias[i] = theta
    return InnerLoopModel(kp=kp, kd=kd, bias=bias, dt_s=dt)


def _euler_rates(att, w):
    phi, theta = att[:, 0], att[:, 1]
    sf, cf, ct = np.sin(phi), np.cos(phi), np.cos(theta)
    qs = w[:, 1] * sf + w[:, 2] * cf
    return np.column_stack([w[:, 0] + qs * np.tan(theta), w[:, 1] * cf - w[:, 2] * sf, qs / ct])


def _step(model: InnerLoopModel, att, w, ref):
    dw = model.kp * _wrap(ref - att) - model.kd * w + model.bias
    return att + model.dt_s * _euler_rates(att, w), w + model.dt_s * dw


def simulate_inner_loop(model: InnerLoopModel, attitude_reference_rad, attitude0_rad, rates0_rad_s) -> np.ndarray:
    """Free-run attitude from the set points (explicit Euler at ``model.dt_s``).

    Parameters
    ----------
    model : InnerLoopModel
    attitude_reference_rad : (N, 3) array_like
        Set points at the model's sample time [rad].
    attitude0_rad, rates0_rad_s : (3,) array_like
        Initial attitude [rad] and body rates [rad/s].

    Returns
    -------
    (N, 3) ndarray
        Attitude [rad]; row 0 is ``attitude0_rad``. ``nan`` from where it leaves +-90 deg of tilt.
    """
    ref = finite("attitude_reference_rad", as_array("attitude_reference_rad", attitude_reference_rad, (None, 3)))
    att = as_array("attitude0_rad", attitude0_rad, (3,))[None, :].copy()
    w = as_array("rates0_rad_s", rates0_rad_s, (3,))[None, :].copy()
    out = np.full((len(ref), 3), np.nan)
    for k in range(len(ref)):
        out[k] = att[0]
        att, w = _step(model, att, w, ref[k][None, :])
        if not np.all(np.isfinite(att)) or np.any(np.abs(att[0, :2]) > np.pi / 2):
            break
    return out


def predict_inner_loop(model: InnerLoopModel, attitude_rad, rates_rad_s, attitude_reference_rad,
                       starts, horizon: int) -> np.ndarray:
    """Attitude ``horizon`` steps after each start, from the measured state at the start.

    Parameters
    ----------
    attitude_rad, rates_rad_s, attitude_reference_rad : (N, 3) array_like
        Measured (smoothed) attitude and rates, and the set points [rad, rad/s].
    starts : (B,) array_like of int
        Start indices; ``starts + horizon`` must not exceed ``N``.
    horizon : int
        Steps to propagate (``>= 1``).

    Returns
    -------
    (B, horizon, 3) ndarray
        Predicted attitude at ``starts + 1 .. starts + horizon``.
    """
    h = int(positive("horizon", horizon))
    s = np.asarray(starts, int)
    ref = np.asarray(attitude_reference_rad, float)
    if len(s) and (s.min() < 0 or s.max() + h > len(ref)):
        raise InputError(f"starts: expected indices in [0, {len(ref) - h}], got {s.min()}..{s.max()}")
    att = np.asarray(attitude_rad, float)[s].copy()
    w = np.asarray(rates_rad_s, float)[s].copy()
    out = np.empty((len(s), h, 3))
    for i in range(h):
        att, w = _step(model, att, w, ref[s + i])
        out[:, i] = att
    return out


def smoothed_state(t_s, attitude_rad, rates_rad_s) -> tuple[np.ndarray, np.ndarray]:
    """The attitude and rates through the fit's Savitzky-Golay smoother (initial states)."""
    t = np.asarray(t_s, float)
    win = _window(1.0 / float(np.mean(np.diff(t))))
    return (savgol_filter(np.asarray(attitude_rad, float), win, SMOOTH_ORDER, axis=0),
            savgol_filter(np.asarray(rates_rad_s, float), win, SMOOTH_ORDER, axis=0))


__all__ = ["InnerLoopModel", "fit_inner_loop", "predict_inner_loop", "simulate_inner_loop", "smoothed_state"]
