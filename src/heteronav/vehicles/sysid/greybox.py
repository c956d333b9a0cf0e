"""Grey-box estimation of the physical parameters (k, b, J, drag) by linear least squares.

The model of :mod:`heteronav.vehicles.quadrotor` is linear in its parameters once the signals are
known, so no iterative optimisation is needed:

* accelerometer (specific force ``f_b`` in the body frame), with the mass known (weighed), in the
  world frame where the drag is diagonal: ``m R f_b = k sum(w_i^2) R e_z - D v`` -> ``k`` and
  ``d_x, d_y, d_z``. It is integrated between pairs of camera fixes ``DRAG_SEGMENT_S`` apart, so
  the velocity becomes a position difference that the fixes measure without lag or
  differentiation, and the camera noise's errors-in-variables attenuation of ``D`` is removed from
  the normal equations (noise variance from the fixes' second differences);
* gyroscope, differentiated: ``dp/dt = (l k / J_x) (w4^2 - w2^2) + ((J_y - J_z) / J_x) q r``,
  ``dq/dt = (l k / J_y) (w3^2 - w1^2) + ((J_z - J_x) / J_y) p r`` -> ``J_x, J_y`` (with ``k``
  from the first step and the arm ``l`` known); ``dr/dt = (b / J_z)(-w1^2 + w2^2 - w3^2 + w4^2)
  + ((J_x - J_y)/J_z) p q`` -> ``b / J_z``.

``b`` and ``J_z`` appear only as the ratio ``b / J_z`` in the rigid-body equations (nothing else in
the model involves either), so they are not separately identifiable from flight data: we report
the ratio, and ``b`` given ``J_z`` (which needs a bench measurement or a CAD model). The rotor
inertia ``J_r`` is far below the data's resolution (its torque is ~1e-3 of the control torque)
and is not estimated.

For the gyroscope equations every signal is smoothed by the **same** Savitzky-Golay filter and
derivatives are central differences of the smoothed signals. The filters then commute with the (linear) model, so the
smoothing neither lags nor biases the estimate. (A Savitzky-Golay *derivative* filter has a
different frequency response from the smoothing one and biased ``J`` by 3.5 % here.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from heteronav.errors import InputError
from heteronav.geometry import rotation_from_rpy

#: Savitzky-Golay window for IMU signals [s] and polynomial order.
IMU_WINDOW_S = 0.05
#: Savitzky-Golay window for camera positions [s] (fixes are noisier and come at ~30 Hz); used
#: for initial states and the sample-count check.
CAMERA_WINDOW_S = 1.0
#: Span between the two camera fixes of one integrated thrust/drag equation [s].
DRAG_SEGMENT_S = 2.0
SG_ORDER = 3


@dataclass(frozen=True)
class GreyBoxParameter:
    """One estimated parameter.

    Attributes
    ----------
    name : str
        Field name (as in QuadrotorParams where it is one).
    estimate : float
    std : float
        Standard error from the least-squares residuals (white-noise assumption).
    unit : str
    identifiable : bool
        False for quantities that need an outside value (``b`` needs ``J_z``).
    """

    name: str
    estimate: float
    std: float
    unit: str
    identifiable: bool = True


def fix_indices(held) -> np.ndarray:
    """Indices of the samples where a held signal (N, d) takes a new value (always includes 0)."""
    x = np.asarray(held, float)
    return np.flatnonzero(np.r_[True, np.any(np.diff(x, axis=0) != 0, axis=1)])


def unhold(t_s, held) -> np.ndarray:
    """Undo a sample-and-hold: linear interpolation through the samples where a new value arrives.

    A camera fix taken at ``t`` and held until the next one lags the true position by half a
    camera period on average (17 ms at 30 Hz); differentiated, that lag biased the drag low by
    about 1 % (seed-0 log). Interpolating between the fixes at their arrival times removes the lag (to second order
    in the fix spacing). A signal that changes at every sample is returned unchanged.

    Parameters
    ----------
    t_s : (N,) array_like
        Sample times [s].
    held : (N, d) array_like
        Held signal (e.g. positions [m]).

    Returns
    -------
    (N, d) ndarray

    Examples
    --------
    >>> t = np.arange(6.0)
    >>> unhold(t, np.array([[0.0], [0.0], [2.0], [2.0], [4.0], [4.0]]))[:, 0].tolist()
    [0.0, 1.0, 2.0, 3.0, 4.0, 4.0]
    """
    t = np.asarray(t_s, float)
    x = np.asarray(held, float)
    idx = fix_indices(x)
    if len(idx) < 2:
        return x.copy()
    return np.column_stack([np.interp(t, t[idx], x[idx, j]) for j in range(x.shape[1])])


def _lstsq_with_std(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    As = A / scale
    theta_s, *_ = np.linalg.lstsq(As, b, rcond=None)
    resid = b - As @ theta_s
    dof = max(len(b) - A.shape[1], 1)
    cov = np.linalg.inv(As.T @ As) * (resid @ resid) / dof
    return theta_s / scale, np.sqrt(np.diag(cov)) / scale


def _window(rate_hz: float, seconds: float) -> int:
    w = max(int(round(seconds * rate_hz)) | 1, SG_ORDER + 2 | 1)
    return w


def estimate_grey_box(t_s, motors_rad_s, outputs, gyro_rad_s, accel_m_s2, mass_kg: float, arm_m: float,
                      jz_kg_m2: float | None = None) -> list[GreyBoxParameter]:
    """Least-squares estimates of the physical parameters from one log.

    Parameters
    ----------
    t_s : (N,) ndarray
        Time [s] (uniform sampling assumed).
    motors_rad_s : (N, 4) ndarray
    outputs : (N, 6) ndarray
        x, y, z [m] and roll, pitch, yaw [rad].
    gyro_rad_s, accel_m_s2 : (N, 3) ndarray
        Body rates and specific force, body frame (FLU).
    mass_kg, arm_m : float
        Known mass and arm length.
    jz_kg_m2 : float, optional
        A known ``J_z`` to turn ``b / J_z`` into ``b``.

    Returns
    -------
    list of GreyBoxParameter
        ``thrust_coeff_n_s2``, ``drag_x/y/z_n_s_m``, ``jx_kg_m2``, ``jy_kg_m2``,
        ``yaw_coeff_over_jz``, and ``yaw_coeff_n_m_s2`` (not identifiable alone: uses ``jz_kg_m2``).
    """
    t = np.asarray(t_s, float)
    if len(t) < 4 * _window(1.0 / np.mean(np.diff(t)), CAMERA_WINDOW_S):
        raise InputError(f"log: expected more samples for the grey-box fit, got {len(t)}")
    rate = 1.0 / float(np.mean(np.diff(t)))
    dt = 1.0 / rate
    w2 = np.asarray(motors_rad_s, float) ** 2
    wi = _window(rate, IMU_WINDOW_S)

    def smooth(x, w):
        return savgol_filter(x, w, SG_ORDER, axis=0)

    # --- thrust and drag from the accelerometer, integrated between camera fixes ----------------
    # In the world frame the drag is diagonal: m R f_b = k sum(w^2) R e_z - D v. Integrated from
    # one camera fix to a later one, the velocity becomes a position difference, which the fixes
    # measure without any lag or differentiation:
    #   m int R f_b dt = k int sum(w^2) R e_z dt - D (pos(t_b) - pos(t_a)).
    # The integrals of the 1 kHz signals are exact up to the trapezoid rule; only the position
    # difference carries camera noise. The accelerometer noise (in the integrated left side) limits
    # the drag's precision to about 1.5 % rms per 50 s log; shorter segments let the camera noise
    # dominate, longer ones leave fewer independent equations.
    out_arr = np.asarray(outputs, float)
    R = np.array([rotation_from_rpy(*a) for a in out_arr[:, 3:6]])  # world_from_body
    f_world = np.einsum("nij,nj->ni", R, np.asarray(accel_m_s2, float))  # R f_b = a + g e_z
    thrust_dir = w2.sum(axis=1)[:, None] * R[:, :, 2]  # sum(w^2) R e_z

    def cumulative(x):
        return np.vstack([np.zeros((1, x.shape[1])), np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t)[:, None], axis=0)])

    F, T = cumulative(f_world), cumulative(thrust_dir)
    fixes = fix_indices(out_arr[:, 0:3])
    fix_dt = float(np.median(np.diff(t[fixes]))) if len(fixes) > 1 else dt
    lag = max(int(round(DRAG_SEGMENT_S / fix_dt)), 1)
    ia, ib = fixes[:-lag], fixes[lag:]
    if len(ia) < 8:
        raise InputError(f"log: expected more camera fixes for the grey-box fit, got {len(fixes)}")
    rows_a, rhs_a = [], []
    for axis in range(3):
        dpos = out_arr[ib, axis] - out_arr[ia, axis]
        cols_d = [-dpos if j == axis else np.zeros(len(ia)) for j in range(3)]
        rows_a.append(np.column_stack([T[ib, axis] - T[ia, axis], *cols_d]))
        rhs_a.append(mass_kg * (F[ib, axis] - F[ia, axis]))
    A1 = np.vstack(rows_a)
    b1 = np.concatenate(rhs_a)
    _, sd1 = _lstsq_with_std(A1, b1)
    # Errors-in-variables compensation: the camera noise in each position difference (variance
    # 2 sigma^2, with sigma^2 from the second differences of the fixes, where the motion's share is
    # a few per cent) inflates the drag columns' sums of squares and attenuates D by
    # 2 sigma^2 / var(dpos), about 1 % in z. Subtract it from the normal equations.
    sigma2 = np.var(np.diff(out_arr[fixes, 0:3], 2, axis=0), axis=0) / 6.0 if len(fixes) > 3 else np.zeros(3)
    scale = np.linalg.norm(A1, axis=0)
    scale[scale == 0] = 1.0
    As = A1 / scale
    normal = As.T @ As - np.diag(np.r_[0.0, len(ia) * 2.0 * sigma2] / scale ** 2)
    th1 = np.linalg.solve(normal, As.T @ b1) / scale
    k_hat = th1[0]

    # --- inertia from the gyroscope -----------------------------------------------------------
    g = np.asarray(gyro_rad_s, float)
    gs = smooth(g, wi)
    dg = np.gradient(gs, dt, axis=0)
    # The rates at sample k result from the commands held over the steps before it: the central
    # derivative at k sees the mean of the squared speeds at k - 1 and k.
    w2_mid = np.vstack([w2[:1], 0.5 * (w2[1:] + w2[:-1])])
    w2s = smooth(w2_mid, wi)
    trim = slice(wi, len(t) - wi)
    p, q, r = gs[:, 0], gs[:, 1], gs[:, 2]
    # dp/dt = (1/Jx) * l k (w4^2 - w2^2) + c1 q r
    A_p = np.column_stack([arm_m * k_hat * (w2s[:, 3] - w2s[:, 1]), q * r])[trim]
    th_p, sd_p = _lstsq_with_std(A_p, dg[trim, 0])
    A_q = np.column_stack([arm_m * k_hat * (w2s[:, 2] - w2s[:, 0]), p * r])[trim]
    th_q, sd_q = _lstsq_with_std(A_q, dg[trim, 1])
    A_r = np.column_stack([-w2s[:, 0] + w2s[:, 1] - w2s[:, 2] + w2s[:, 3], p * q])[trim]
    th_r, sd_r = _lstsq_with_std(A_r, dg[trim, 2])
    jx, jy = 1.0 / th_p[0], 1.0 / th_q[0]
    out = [
        GreyBoxParameter("thrust_coeff_n_s2", float(k_hat), float(sd1[0]), "N s^2"),
        GreyBoxParameter("drag_x_n_s_m", float(th1[1]), float(sd1[1]), "N s/m"),
        GreyBoxParameter("drag_y_n_s_m", float(th1[2]), float(sd1[2]), "N s/m"),
        GreyBoxParameter("drag_z_n_s_m", float(th1[3]), float(sd1[3]), "N s/m"),
        GreyBoxParameter("jx_kg_m2", float(jx), float(sd_p[0] * jx ** 2), "kg m^2"),
        GreyBoxParameter("jy_kg_m2", float(jy), float(sd_q[0] * jy ** 2), "kg m^2"),
        GreyBoxParameter("yaw_coeff_over_jz", float(th_r[0]), float(sd_r[0]), "s^2/(kg m^2) x N m s^2"),
    ]
    if jz_kg_m2 is not None:
        out.append(GreyBoxParameter("yaw_coeff_n_m_s2", float(th_r[0] * jz_kg_m2), float(sd_r[0] * jz_kg_m2),
                                    "N m s^2", identifiable=False))
    return out


def true_grey_box_values(truth: dict) -> dict:
    """The true values of :func:`estimate_grey_box`'s parameters from a log's ``truth`` dict."""
    J = truth["inertia_kg_m2"]
    drag = truth["drag_n_s_m"]
    b = truth["thrust_coeff_n_s2"] * truth["torque_ratio_m"]
    return {
        "thrust_coeff_n_s2": truth["thrust_coeff_n_s2"], "drag_x_n_s_m": drag[0], "drag_y_n_s_m": drag[1],
        "drag_z_n_s_m": drag[2], "jx_kg_m2": J[0], "jy_kg_m2": J[1], "yaw_coeff_over_jz": b / J[2],
        "yaw_coeff_n_m_s2": b,
    }
