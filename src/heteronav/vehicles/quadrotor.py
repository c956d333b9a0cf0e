"""Nonlinear 6-DoF quadrotor (thesis eqs. 4.13-4.19), motor mixing (eqs. 4.20, 4.32), RK4.

Conventions (see ``docs/vehicles.md``):

* World frame ENU, z up; body frame FLU (x forward, y left, z up). Thrust acts along body +z.
* Attitude as Z-Y-X Euler angles ``(roll, pitch, yaw)``: ``R_world_body = Rz(yaw) Ry(pitch)
  Rx(roll)``, the same as :func:`heteronav.geometry.rotation_from_rpy`. The thesis's eq. 4.7 and
  eq. 4.8 carry typos (``s pi``, ``c psi`` where ``c phi`` belongs); the standard forms are used.
* Plus configuration. Motor 1 front (+x), 2 right (-y), 3 back (-x), 4 left (+y), each at
  ``arm_m`` from the centre. Motors 1 and 3 spin counter-clockwise seen from above (rotor angular
  velocity along body +z), 2 and 4 clockwise. With this numbering eq. 4.20 holds as printed:

      U1 = k (w1^2 + w2^2 + w3^2 + w4^2)          thrust [N]
      U2 = l k (w4^2 - w2^2)                       roll torque about body x [N m]
      U3 = l k (w3^2 - w1^2)                       pitch torque about body y [N m]
      U4 = b (-w1^2 + w2^2 - w3^2 + w4^2)          yaw torque about body z [N m]

  Eq. 4.32 as printed is not the inverse of eq. 4.20 (signs of the U3 and U4 terms);
  :func:`motor_speeds_from_inputs` uses the exact inverse.
* Dynamics: ``m dv/dt = R [0, 0, U1] - m g e_z - D v`` (linear drag ``D`` in the world frame,
  eq. 4.13), ``J dw/dt = tau - w x (J w) - w x (J_r Omega_r e_z)`` with ``Omega_r = w1 - w2 + w3
  - w4`` the net rotor speed (the gyroscopic term of eq. 4.16; the reaction to rotor acceleration
  is neglected), Euler rates from body rates by the standard Z-Y-X kinematics.
* Optional first-order motor lag: ``dw_i/dt = (w_cmd_i - w_i) / tau``.

State vector (16,): ``[x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r, w1, w2, w3, w4]`` with
position [m] and velocity [m/s] in the world frame, angles [rad], body rates [rad/s] in the body
frame, motor speeds [rad/s]. The array core is compiled with numba; :class:`QuadrotorParams` is
the typed layer on top.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numba
import numpy as np

from heteronav.checks import as_array, finite, in_range, positive
from heteronav.errors import InputError

#: Standard gravity [m/s^2].
GRAVITY_M_S2 = 9.80665
#: Sea-level air density [kg/m^3] (the thesis's value).
AIR_DENSITY_KG_M3 = 1.225
#: Roll or pitch beyond which a run is declared diverged [rad] (the Euler form is singular at 90 deg).
MAX_TILT_RAD = np.radians(80.0)
#: Length of the state vector.
STATE_SIZE = 16
#: Index slices into the state vector.
POS, VEL, ATT, RATES, MOTORS = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 16)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters. Defaults: DJI Tello, from a published model (see SYSTEM.md).

    Parameters
    ----------
    mass_kg : float
        Mass [kg].
    arm_m : float
        Distance from the centre to each rotor axis [m].
    inertia_kg_m2 : tuple of 3 floats
        Principal moments ``(Jx, Jy, Jz)`` about the body axes [kg m^2].
    thrust_coeff_n_s2 : float
        ``k`` in ``F = k w^2`` [N / (rad/s)^2].
    torque_ratio_m : float
        ``b / k`` [m]: yaw torque per unit thrust of a rotor.
    drag_n_s_m : tuple of 3 floats
        Linear drag ``(Kdx, Kdy, Kdz)`` in the world frame [N s/m]. Assumed (not in the published
        model): chosen small, 0.01 N s/m is a drag time constant ``m / Kd`` of about 9 s.
    rotor_inertia_kg_m2 : float
        ``J_r`` of one rotor with its motor bell [kg m^2] (assumed: a 3-inch prop, about 0.4 g).
    motor_time_constant_s : float
        First-order motor lag [s]; 0 applies commands instantly.
    min_motor_speed_rad_s, max_motor_speed_rad_s : float
        Motor speed saturation [rad/s]. The maximum (2,500 rad/s) gives a thrust-to-weight ratio
        of about 2.5.
    gravity_m_s2 : float
        Gravity [m/s^2].
    """

    mass_kg: float = 0.087
    arm_m: float = 0.059
    inertia_kg_m2: tuple[float, float, float] = (7.42e-5, 8.18e-5, 1.317e-4)
    thrust_coeff_n_s2: float = 8.65e-8
    torque_ratio_m: float = 0.025
    drag_n_s_m: tuple[float, float, float] = (0.01, 0.01, 0.01)
    rotor_inertia_kg_m2: float = 2.0e-8
    motor_time_constant_s: float = 0.0
    min_motor_speed_rad_s: float = 0.0
    max_motor_speed_rad_s: float = 2500.0
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        for name in ("mass_kg", "arm_m", "thrust_coeff_n_s2", "torque_ratio_m", "max_motor_speed_rad_s",
                     "gravity_m_s2"):
            positive(name, getattr(self, name))
        for name in ("rotor_inertia_kg_m2", "motor_time_constant_s", "min_motor_speed_rad_s"):
            in_range(name, getattr(self, name), 0.0)
        J = finite("inertia_kg_m2", as_array("inertia_kg_m2", self.inertia_kg_m2, (3,)))
        if np.any(J <= 0):
            raise InputError(f"inertia_kg_m2: expected positive moments, got {tuple(J)}")
        D = finite("drag_n_s_m", as_array("drag_n_s_m", self.drag_n_s_m, (3,)))
        if np.any(D < 0):
            raise InputError(f"drag_n_s_m: expected non-negative coefficients, got {tuple(D)}")
        if self.min_motor_speed_rad_s >= self.max_motor_speed_rad_s:
            raise InputError("min_motor_speed_rad_s: expected less than max_motor_speed_rad_s")
        object.__setattr__(self, "inertia_kg_m2", tuple(float(v) for v in J))
        object.__setattr__(self, "drag_n_s_m", tuple(float(v) for v in D))

    @property
    def yaw_coeff_n_m_s2(self) -> float:
        """``b`` in ``tau = b w^2`` [N m / (rad/s)^2]."""
        return self.thrust_coeff_n_s2 * self.torque_ratio_m

    @property
    def weight_n(self) -> float:
        """``m g`` [N]."""
        return self.mass_kg * self.gravity_m_s2

    def packed(self) -> np.ndarray:
        """The parameters as the flat float64 array that the compiled core takes (15,)."""
        return np.array([
            self.mass_kg, self.gravity_m_s2, self.arm_m, *self.inertia_kg_m2, self.thrust_coeff_n_s2,
            self.yaw_coeff_n_m_s2, *self.drag_n_s_m, self.rotor_inertia_kg_m2, self.motor_time_constant_s,
            self.min_motor_speed_rad_s, self.max_motor_speed_rad_s,
        ])


class SimStatus(str, Enum):
    """How a quadrotor simulation ended."""

    OK = "ok"
    DIVERGED = "diverged"  # non-finite state or tilt beyond MAX_TILT_RAD


@dataclass(frozen=True)
class QuadrotorRun:
    """Result of a simulation.

    Attributes
    ----------
    t_s : (N,) ndarray
        Times [s].
    states : (N, 16) ndarray
        State at each time (see the module docstring for the layout).
    motor_commands_rad_s : (N, 4) ndarray
        Motor commands applied over the step starting at each time (last row repeats).
    status : SimStatus
    info : dict
        Extra per-run data from the controller (e.g. references), arrays of length N.
    """

    t_s: np.ndarray
    states: np.ndarray
    motor_commands_rad_s: np.ndarray
    status: SimStatus
    info: dict = field(default_factory=dict)


def hover_motor_speed_rad_s(params: QuadrotorParams = QuadrotorParams()) -> float:
    """Motor speed at which four rotors carry the weight: ``sqrt(m g / (4 k))`` [rad/s].

    Examples
    --------
    >>> round(hover_motor_speed_rad_s() * 60 / (2 * np.pi))  # rpm for the Tello defaults
    14995
    """
    return float(np.sqrt(params.weight_n / (4.0 * params.thrust_coeff_n_s2)))


def hover_state(params: QuadrotorParams = QuadrotorParams(), position_m=(0.0, 0.0, 1.0),
                yaw_rad: float = 0.0) -> np.ndarray:
    """Equilibrium state: at rest, level, motors at hover speed. Returns (16,)."""
    x = np.zeros(STATE_SIZE)
    x[POS] = as_array("position_m", position_m, (3,))
    x[8] = yaw_rad
    x[MOTORS] = hover_motor_speed_rad_s(params)
    return x


def mixer_matrix(params: QuadrotorParams = QuadrotorParams()) -> np.ndarray:
    """Eq. 4.20 as a matrix ``M``: ``U = M @ w**2`` with ``U = (U1, U2, U3, U4)``. Returns (4, 4)."""
    k, lk, b = params.thrust_coeff_n_s2, params.arm_m * params.thrust_coeff_n_s2, params.yaw_coeff_n_m_s2
    return np.array([
        [k, k, k, k],
        [0.0, -lk, 0.0, lk],
        [-lk, 0.0, lk, 0.0],
        [-b, b, -b, b],
    ])


def inputs_from_motor_speeds(motor_speeds_rad_s, params: QuadrotorParams = QuadrotorParams()) -> np.ndarray:
    """Eq. 4.20: ``(U1 [N], U2, U3, U4 [N m])`` from motor speeds, (4,) or (N, 4) -> same shape."""
    w = as_array("motor_speeds_rad_s", motor_speeds_rad_s, (None,) * np.ndim(motor_speeds_rad_s))
    if w.shape[-1] != 4:
        raise InputError(f"motor_speeds_rad_s: expected a last axis of 4, got shape {w.shape}")
    return (w ** 2) @ mixer_matrix(params).T


def motor_speeds_from_inputs(inputs, params: QuadrotorParams = QuadrotorParams()) -> np.ndarray:
    """Inverse mixing (the corrected eq. 4.32), with saturation.

    Parameters
    ----------
    inputs : (4,) or (N, 4) array_like
        ``(U1 [N], U2 [N m], U3 [N m], U4 [N m])``.
    params : QuadrotorParams

    Returns
    -------
    ndarray, same shape
        Motor speeds [rad/s], each ``w_i^2`` clipped to ``[w_min^2, w_max^2]``.
    """
    u = as_array("inputs", inputs, (None,) * np.ndim(inputs))
    if u.shape[-1] != 4:
        raise InputError(f"inputs: expected a last axis of 4, got shape {u.shape}")
    w2 = u @ np.linalg.inv(mixer_matrix(params)).T
    return np.sqrt(np.clip(w2, params.min_motor_speed_rad_s ** 2, params.max_motor_speed_rad_s ** 2))


# --- compiled core -----------------------------------------------------------------------------

@numba.njit(cache=False, fastmath=False)
def _derivative(x, w_cmd, p):
    m, g, arm = p[0], p[1], p[2]
    jx, jy, jz = p[3], p[4], p[5]
    kf, b = p[6], p[7]
    dx, dy, dz = p[8], p[9], p[10]
    jr, tau_m, wmin, wmax = p[11], p[12], p[13], p[14]
    out = np.zeros(16)
    w1, w2, w3, w4 = x[12], x[13], x[14], x[15]
    if tau_m > 0.0:
        for i in range(4):
            c = min(max(w_cmd[i], wmin), wmax)
            out[12 + i] = (c - x[12 + i]) / tau_m
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    thrust = kf * (s1 + s2 + s3 + s4)
    tx = arm * kf * (s4 - s2)
    ty = arm * kf * (s3 - s1)
    tz = b * (-s1 + s2 - s3 + s4)
    h = jr * (w1 - w2 + w3 - w4)
    phi, theta, psi = x[6], x[7], x[8]
    pr, qr, rr = x[9], x[10], x[11]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    out[0], out[1], out[2] = x[3], x[4], x[5]
    a = thrust / m
    out[3] = a * (cp * st * cf + sp * sf) - dx * x[3] / m
    out[4] = a * (sp * st * cf - cp * sf) - dy * x[4] / m
    out[5] = a * (ct * cf) - g - dz * x[5] / m
    out[6] = pr + (qr * sf + rr * cf) * st / ct
    out[7] = qr * cf - rr * sf
    out[8] = (qr * sf + rr * cf) / ct
    out[9] = (tx + (jy - jz) * qr * rr - qr * h) / jx
    out[10] = (ty + (jz - jx) * pr * rr + pr * h) / jy
    out[11] = (tz + (jx - jy) * pr * qr) / jz
    return out


@numba.njit(cache=False)
def _rk4_step(x, w_cmd, p, dt):
    if p[12] <= 0.0:
        # No lag: the motors take the (saturated) command at once and hold it over the step.
        x = x.copy()
        for i in range(4):
            x[12 + i] = min(max(w_cmd[i], p[13]), p[14])
    k1 = _derivative(x, w_cmd, p)
    k2 = _derivative(x + 0.5 * dt * k1, w_cmd, p)
    k3 = _derivative(x + 0.5 * dt * k2, w_cmd, p)
    k4 = _derivative(x + dt * k3, w_cmd, p)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@numba.njit(cache=False)
def _diverged(x, max_tilt):
    for v in x:
        if not np.isfinite(v):
            return True
    return abs(x[6]) > max_tilt or abs(x[7]) > max_tilt


@numba.njit(cache=False)
def _simulate_open_loop(x0, cmds, p, dt, max_tilt):
    n = cmds.shape[0]
    states = np.empty((n + 1, 16))
    states[0] = x0
    x = x0.copy()
    for k in range(n):
        x = _rk4_step(x, cmds[k], p, dt)
        states[k + 1] = x
        if _diverged(x, max_tilt):
            return states[: k + 2], False
    return states, True


# --- typed layer -------------------------------------------------------------------------------

def _check_state(name: str, state) -> np.ndarray:
    return finite(name, as_array(name, state, (STATE_SIZE,)))


def state_derivative(state, motor_commands_rad_s, params: QuadrotorParams = QuadrotorParams()) -> np.ndarray:
    """Time derivative of the state (eqs. 4.13-4.19), (16,) -> (16,).

    Without motor lag the motor entries of ``state`` are used as the rotor speeds and their
    derivative is 0.
    """
    x = _check_state("state", state)
    w = finite("motor_commands_rad_s", as_array("motor_commands_rad_s", motor_commands_rad_s, (4,)))
    return _derivative(x, w, params.packed())


def rk4_step(state, motor_commands_rad_s, dt_s: float, params: QuadrotorParams = QuadrotorParams()) -> np.ndarray:
    """One fixed RK4 step of length ``dt_s`` with the commands held, (16,) -> (16,)."""
    x = _check_state("state", state)
    w = finite("motor_commands_rad_s", as_array("motor_commands_rad_s", motor_commands_rad_s, (4,)))
    return _rk4_step(x, w, params.packed(), positive("dt_s", dt_s))


def simulate_open_loop(state0, motor_commands_rad_s, dt_s: float,
                       params: QuadrotorParams = QuadrotorParams()) -> QuadrotorRun:
    """Integrate a sequence of motor commands with RK4 at a fixed step.

    Parameters
    ----------
    state0 : (16,) array_like
        Initial state.
    motor_commands_rad_s : (N, 4) array_like
        Commands, each held for one step [rad/s].
    dt_s : float
        Step [s].
    params : QuadrotorParams

    Returns
    -------
    QuadrotorRun
        ``N + 1`` states, or fewer with status ``diverged`` if the state became non-finite or
        tilted beyond ``MAX_TILT_RAD``.

    Examples
    --------
    >>> p = QuadrotorParams()
    >>> x0 = hover_state(p)
    >>> run = simulate_open_loop(x0, np.full((1000, 4), hover_motor_speed_rad_s(p)), 1e-3, p)
    >>> bool(np.allclose(run.states[-1], x0, atol=1e-9))
    True
    """
    x0 = _check_state("state0", state0)
    cmds = finite("motor_commands_rad_s", as_array("motor_commands_rad_s", motor_commands_rad_s, (None, 4)))
    dt = positive("dt_s", dt_s)
    states, ok = _simulate_open_loop(x0, np.ascontiguousarray(cmds), params.packed(), dt, MAX_TILT_RAD)
    n = len(states)
    full_cmds = np.vstack([cmds, cmds[-1:]])[:n] if len(cmds) else np.zeros((n, 4))
    return QuadrotorRun(t_s=np.arange(n) * dt, states=states, motor_commands_rad_s=full_cmds,
                        status=SimStatus.OK if ok else SimStatus.DIVERGED)


def linearize_hover(params: QuadrotorParams = QuadrotorParams(), yaw_rad: float = 0.0,
                    step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of the 12 rigid-body states at hover, with motor speed deviations as inputs.

    Central differences of :func:`state_derivative` (motor lag ignored: the inputs are the rotor
    speeds themselves).

    Returns
    -------
    A : (12, 12) ndarray
        ``d(dx/dt)/dx`` for ``x = [pos, vel, rpy, pqr]``.
    B : (12, 4) ndarray
        ``d(dx/dt)/dw`` [per rad/s].
    """
    p = QuadrotorParams(**{**params.__dict__, "motor_time_constant_s": 0.0})
    x0 = hover_state(p, (0.0, 0.0, 0.0), yaw_rad)
    w0 = x0[MOTORS].copy()
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    for i in range(12):
        dx = np.zeros(STATE_SIZE)
        dx[i] = step
        A[:, i] = (state_derivative(x0 + dx, w0, p)[:12] - state_derivative(x0 - dx, w0, p)[:12]) / (2 * step)
    for j in range(4):
        h = step * w0[j]
        xp, xm = x0.copy(), x0.copy()
        xp[12 + j] += h
        xm[12 + j] -= h
        B[:, j] = (state_derivative(xp, w0, p)[:12] - state_derivative(xm, w0, p)[:12]) / (2 * h)
    return A, B


# --- the thesis's thrust coefficient ---------------------------------------------------------

@dataclass(frozen=True)
class ThesisThrust:
    """Result of :func:`thesis_thrust_coefficient`.

    Attributes
    ----------
    thrust_n : float
        Eq. 4.23's hover thrust ``T = pi D^4 rho w^2 / 8`` [N].
    thrust_coeff_n_s2 : float
        Eq. 4.24's ``k = T / w^2`` [N / (rad/s)^2].
    tip_speed_m_s : float
        ``w D / 2``, the speed eq. 4.23 uses as the induced velocity [m/s].
    """

    thrust_n: float
    thrust_coeff_n_s2: float
    tip_speed_m_s: float


def thesis_thrust_coefficient(diameter_m: float = 0.084, hover_rpm: float = 20000.0,
                              air_density_kg_m3: float = AIR_DENSITY_KG_M3) -> ThesisThrust:
    """The thesis's momentum-theory thrust coefficient, eqs. 4.21-4.24, reproduced as printed.

    Eq. 4.22 gives ``T = (pi/4) D^2 rho v dv`` with ``dv = 2 v``; eq. 4.23 then takes ``v`` as the
    blade **tip speed** ``w D / 2``, so ``T = pi D^4 rho w^2 / 8``. For a Tello (D = 0.084 m,
    20,000 rpm) that is 105 N, some 120 times the Tello's weight of 0.85 N, and
    ``k = 2.4e-5 N s^2``, 277 times the measured 8.65e-8. The error: in momentum theory ``v`` is the
    induced (slipstream) velocity ``sqrt(T / (2 rho A))``, a few m/s, not the 88 m/s tip speed.
    See :func:`induced_velocity_m_s` and ``tests/vehicles/test_quadrotor.py``. Do not use this
    value to fly: use :class:`QuadrotorParams`.

    Parameters
    ----------
    diameter_m : float
        Propeller diameter [m].
    hover_rpm : float
        Assumed hover motor speed [rev/min].
    air_density_kg_m3 : float

    Returns
    -------
    ThesisThrust
    """
    D = positive("diameter_m", diameter_m)
    w = positive("hover_rpm", hover_rpm) * 2.0 * np.pi / 60.0
    rho = positive("air_density_kg_m3", air_density_kg_m3)
    T = np.pi * D ** 4 * rho * w ** 2 / 8.0
    return ThesisThrust(thrust_n=float(T), thrust_coeff_n_s2=float(T / w ** 2), tip_speed_m_s=float(w * D / 2.0))


def induced_velocity_m_s(thrust_per_rotor_n: float, diameter_m: float,
                         air_density_kg_m3: float = AIR_DENSITY_KG_M3) -> float:
    """Momentum-theory induced velocity at hover, ``v_h = sqrt(T / (2 rho A))`` [m/s]."""
    T = positive("thrust_per_rotor_n", thrust_per_rotor_n)
    A = np.pi * (positive("diameter_m", diameter_m) / 2.0) ** 2
    return float(np.sqrt(T / (2.0 * positive("air_density_kg_m3", air_density_kg_m3) * A)))
