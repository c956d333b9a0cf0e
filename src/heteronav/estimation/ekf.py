"""Extended Kalman filter on the nonholonomic unicycle model (thesis eqs. 4.34-4.36).

State (6,): ``[p_x, p_y, p_z, theta, v, omega]``: the marker centre's position in the UAV's
navigation frame (ENU, metres), the UGV heading (rad, continuous, counter-clockwise from +x), its
forward speed ``v`` [m/s] and yaw rate ``omega`` [rad/s]. Eq. 4.35:

    dp_x/dt = v cos(theta),  dp_y/dt = v sin(theta),  dp_z/dt = 0,
    dtheta/dt = omega (= u1),  dv/dt = u2.

The UGV's inputs ``u1`` (yaw rate) and ``u2`` (acceleration) are unknown to the UAV (the thesis
needs no knowledge of the platform's speed), so ``omega`` is a state and both ``domega/dt`` and
``dv/dt`` are white process noise (a constant-turn-rate-and-velocity model). The mean is propagated
by the exact arc (as :func:`heteronav.vehicles.ugv.unicycle_step`), the covariance by its Jacobian.
A position random walk absorbs wheel slip, terrain height changes and the drift of the UAV's own
navigation estimate. The correction is eq. 4.36 with ``h(x) = [p_x, p_y, p_z, theta]``: a marker
detection measures the marker's position and its heading (the marker's top edge faces the UGV's
front). Innovations beyond a chi-square gate are rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import as_array, finite, positive
from heteronav.errors import InputError
from heteronav.geometry import wrap_angle

#: Length of the state vector and of a measurement.
STATE_SIZE = 4 + 2
MEASUREMENT_SIZE = 4
#: Index of each state.
PX, PY, PZ, THETA, V, OMEGA = range(STATE_SIZE)
#: Chi-square 99.9 % quantile with 4 degrees of freedom (the default innovation gate).
CHI2_4DOF_999 = 18.467
#: Below this |omega dt| the arc's Taylor series is used [rad].
SMALL_TURN_RAD = 1e-4

#: Measurement model: the marker's position and heading.
H_MATRIX = np.zeros((MEASUREMENT_SIZE, STATE_SIZE))
H_MATRIX[0, PX] = H_MATRIX[1, PY] = H_MATRIX[2, PZ] = H_MATRIX[3, THETA] = 1.0


def _sinc_half(a: float) -> tuple[float, float]:
    """``s(a) = sin(a) / a`` and ``ds/da``, stable at ``a = 0``."""
    if abs(a) < SMALL_TURN_RAD:
        return 1.0 - a * a / 6.0, -a / 3.0
    s = np.sin(a) / a
    return s, (np.cos(a) - s) / a


def unicycle_predict(state, dt_s: float) -> np.ndarray:
    """Propagate the state mean over ``dt_s`` by the exact arc of eq. 4.35 (inputs held at zero).

    Parameters
    ----------
    state : (6,) ndarray
        ``[p_x, p_y, p_z, theta, v, omega]``.
    dt_s : float
        Horizon [s]; may be 0.

    Returns
    -------
    (6,) ndarray

    Examples
    --------
    >>> x = unicycle_predict(np.array([0, 0, 0.1, 0, 1.0, np.pi / 2]), 1.0)
    >>> np.round(x[:4], 5).tolist()
    [0.63662, 0.63662, 0.1, 1.5708]
    """
    x = np.array(state, float)
    th, v, w = x[THETA], x[V], x[OMEGA]
    half = 0.5 * w * dt_s
    s, _ = _sinc_half(half)
    chord = v * dt_s * s
    mid = th + half
    x[PX] += chord * np.cos(mid)
    x[PY] += chord * np.sin(mid)
    x[THETA] = th + w * dt_s
    return x


def unicycle_jacobian(state, dt_s: float) -> np.ndarray:
    """Jacobian ``d unicycle_predict(x, dt) / dx`` at ``state``, (6, 6)."""
    th, v, w = float(state[THETA]), float(state[V]), float(state[OMEGA])
    half = 0.5 * w * dt_s
    s, ds = _sinc_half(half)
    chord = v * dt_s * s
    mid = th + half
    c, sn = np.cos(mid), np.sin(mid)
    dchord_dw = v * dt_s * ds * 0.5 * dt_s
    F = np.eye(STATE_SIZE)
    F[PX, THETA] = -chord * sn
    F[PY, THETA] = chord * c
    F[PX, V] = dt_s * s * c
    F[PY, V] = dt_s * s * sn
    F[PX, OMEGA] = dchord_dw * c - chord * sn * 0.5 * dt_s
    F[PY, OMEGA] = dchord_dw * sn + chord * c * 0.5 * dt_s
    F[THETA, OMEGA] = dt_s
    return F


def target_kinematics(state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (3,) [m], velocity (3,) [m/s] and acceleration (3,) [m/s^2] of the marker.

    From the unicycle state: ``v (cos, sin, 0)`` and the centripetal ``v omega (-sin, cos, 0)``.
    """
    th, v, w = state[THETA], state[V], state[OMEGA]
    c, s = np.cos(th), np.sin(th)
    return (np.array(state[PX:PZ + 1], float), np.array([v * c, v * s, 0.0]),
            np.array([-v * w * s, v * w * c, 0.0]))


@dataclass(frozen=True)
class EkfConfig:
    """Noise model and gate of :class:`UnicycleEkf`.

    Parameters
    ----------
    accel_sigma_m_s2 : float
        Spectral density of the unknown acceleration ``u2`` [m/s^2 per sqrt(Hz)].
    yaw_accel_sigma_rad_s2 : float
        Spectral density of the unknown yaw acceleration (rate of ``u1``) [rad/s^2 per sqrt(Hz)].
    position_sigma_m : float
        Position random walk (slip, terrain, the UAV's odometry drift) [m per sqrt(s)], x and y.
    height_sigma_m : float
        Random walk of the marker height ``p_z`` (the UGV rolling over gentle relief) [m per sqrt(s)].
    init_speed_sigma_m_s : float
        Prior standard deviation of ``v`` at the first detection [m/s] (its mean is 0).
    init_yaw_rate_sigma_rad_s : float
        Prior standard deviation of ``omega`` at the first detection [rad/s] (its mean is 0).
    gate_chi2 : float
        Normalised innovation squared above which a detection is rejected as an outlier.
    max_step_s : float
        Longest single prediction step [s]; longer horizons (dropouts) are split.
    """

    accel_sigma_m_s2: float = 0.3
    yaw_accel_sigma_rad_s2: float = 0.5
    position_sigma_m: float = 0.005
    height_sigma_m: float = 0.02
    init_speed_sigma_m_s: float = 0.6
    init_yaw_rate_sigma_rad_s: float = 0.8
    gate_chi2: float = CHI2_4DOF_999
    max_step_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("accel_sigma_m_s2", "yaw_accel_sigma_rad_s2", "position_sigma_m", "height_sigma_m",
                     "init_speed_sigma_m_s", "init_yaw_rate_sigma_rad_s", "gate_chi2", "max_step_s"):
            positive(name, getattr(self, name))


class UnicycleEkf:
    """The filter's mean, covariance and time.

    Parameters
    ----------
    config : EkfConfig

    Notes
    -----
    Call :meth:`initialize` with the first detection, then per frame :meth:`predict` to the
    detection's capture time and :meth:`update`. Between detections (dropouts) keep calling
    :meth:`predict`: the covariance grows and :meth:`extrapolate` gives the controller the
    predicted marker state at any later time.

    Examples
    --------
    >>> ekf = UnicycleEkf()
    >>> ekf.initialize(0.0, [1.0, 2.0, 0.12, 0.0], np.diag([1e-4, 1e-4, 1e-4, 1e-3]))
    >>> ekf.predict(0.5)
    >>> bool(ekf.update([1.1, 2.0, 0.12, 0.0], np.diag([1e-4, 1e-4, 1e-4, 1e-3])))
    True
    >>> bool(0.0 < ekf.state[V] < 0.3)   # moving east, speed being learnt
    True
    """

    def __init__(self, config: EkfConfig = EkfConfig()) -> None:
        self.config = config
        self.state: np.ndarray | None = None
        self.covariance: np.ndarray | None = None
        self.t_s: float | None = None
        self.last_nis: float = float("nan")

    @property
    def initialized(self) -> bool:
        return self.state is not None

    def initialize(self, t_s: float, measurement, measurement_cov) -> None:
        """Start at a detection ``[x_m, y_m, z_m, heading_rad]`` with covariance (4, 4); v = omega = 0."""
        z = finite("measurement", as_array("measurement", measurement, (MEASUREMENT_SIZE,)))
        R = finite("measurement_cov", as_array("measurement_cov", measurement_cov, (MEASUREMENT_SIZE,) * 2))
        c = self.config
        self.state = np.r_[z, 0.0, 0.0]
        P = np.zeros((STATE_SIZE, STATE_SIZE))
        P[:4, :4] = R
        P[V, V] = c.init_speed_sigma_m_s ** 2
        P[OMEGA, OMEGA] = c.init_yaw_rate_sigma_rad_s ** 2
        self.covariance = P
        self.t_s = float(t_s)

    def _require(self) -> None:
        if self.state is None:
            raise InputError("ekf: not initialised; call initialize() with a first detection")

    def _process_noise(self, dt: float) -> np.ndarray:
        c = self.config
        Q = np.zeros((STATE_SIZE, STATE_SIZE))
        Q[PX, PX] = Q[PY, PY] = c.position_sigma_m ** 2 * dt
        Q[PZ, PZ] = c.height_sigma_m ** 2 * dt
        Q[V, V] = c.accel_sigma_m_s2 ** 2 * dt
        Q[OMEGA, OMEGA] = c.yaw_accel_sigma_rad_s2 ** 2 * dt
        return Q

    def predict(self, t_s: float) -> None:
        """Propagate mean and covariance to time ``t_s`` (eq. 4.34), in steps of at most ``max_step_s``.

        Raises
        ------
        InputError
            If ``t_s`` is earlier than the filter's time, or before :meth:`initialize`.
        """
        self._require()
        horizon = float(t_s) - self.t_s
        if horizon < -1e-12:
            raise InputError(f"t_s: expected a time >= {self.t_s:.6f} s (the filter's), got {t_s}")
        n = max(int(np.ceil(horizon / self.config.max_step_s)), 1) if horizon > 0 else 0
        for _ in range(n):
            dt = horizon / n
            F = unicycle_jacobian(self.state, dt)
            self.state = unicycle_predict(self.state, dt)
            self.covariance = F @ self.covariance @ F.T + self._process_noise(dt)
        self.t_s = float(t_s)

    def update(self, measurement, measurement_cov) -> bool:
        """Correct with a detection (eq. 4.36); returns False (and changes nothing) if gated out.

        Parameters
        ----------
        measurement : (4,) array_like
            ``[x_m, y_m, z_m, heading_rad]`` of the marker, navigation frame.
        measurement_cov : (4, 4) array_like
            Its covariance [m^2, rad^2].
        """
        self._require()
        z = finite("measurement", as_array("measurement", measurement, (4,)))
        R = finite("measurement_cov", as_array("measurement_cov", measurement_cov, (4, 4)))
        innov = z - H_MATRIX @ self.state
        innov[3] = wrap_angle(innov[3])
        S = H_MATRIX @ self.covariance @ H_MATRIX.T + R
        S_inv = np.linalg.inv(S)
        self.last_nis = float(innov @ S_inv @ innov)
        if self.last_nis > self.config.gate_chi2:
            return False
        K = self.covariance @ H_MATRIX.T @ S_inv
        self.state = self.state + K @ innov
        I_KH = np.eye(STATE_SIZE) - K @ H_MATRIX
        self.covariance = I_KH @ self.covariance @ I_KH.T + K @ R @ K.T  # Joseph form
        return True

    def extrapolate(self, t_s: float) -> np.ndarray:
        """The predicted state at ``t_s`` without changing the filter, (6,)."""
        self._require()
        return unicycle_predict(self.state, max(float(t_s) - self.t_s, 0.0))

    @property
    def position_std_m(self) -> float:
        """Horizontal position standard deviation ``sqrt(trace(P_xy) / 2)`` [m]."""
        self._require()
        return float(np.sqrt(0.5 * (self.covariance[PX, PX] + self.covariance[PY, PY])))


__all__ = ["CHI2_4DOF_999", "EkfConfig", "H_MATRIX", "UnicycleEkf", "target_kinematics", "unicycle_jacobian",
           "unicycle_predict"]
