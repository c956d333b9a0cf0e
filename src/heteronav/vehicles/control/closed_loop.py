"""Closed-loop quadrotor simulation: controller, optional sensor model, RK4 plant."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from heteronav.checks import as_array, finite, positive
from heteronav.errors import InputError
from heteronav.vehicles.quadrotor import (
    MAX_TILT_RAD, QuadrotorParams, QuadrotorRun, SimStatus, _diverged, _rk4_step, hover_state,
)

#: A sensor model: ``measure(true_state (16,), t_s, rng) -> measured_state (16,)``.
Measure = Callable[[np.ndarray, float, np.random.Generator], np.ndarray]


class Controller(Protocol):
    """What :func:`simulate_closed_loop` needs from a controller."""

    dt_s: float
    attitude_reference_rad: np.ndarray

    def reset(self, measured_state) -> None: ...

    def __call__(self, t_s: float, measured_state, reference) -> np.ndarray: ...


def step_reference(target, t_step_s: float = 0.0, start=(0.0, 0.0, 1.0, 0.0)) -> Callable[[float], np.ndarray]:
    """A reference that jumps from ``start`` to ``target`` (x_m, y_m, z_m, yaw_rad) at ``t_step_s``."""
    start_arr = as_array("start", start, (4,))
    target_arr = as_array("target", target, (4,))
    return lambda t: target_arr if t >= t_step_s else start_arr


def simulate_closed_loop(controller: Controller, reference, duration_s: float,
                         params: QuadrotorParams = QuadrotorParams(), state0=None,
                         measure: Measure | None = None, rng=None, plant_substeps: int = 1,
                         disturbance: Callable[[float], np.ndarray] | None = None) -> QuadrotorRun:
    """Fly a controller against the nonlinear model.

    Parameters
    ----------
    controller : Controller
        E.g. :class:`~heteronav.vehicles.control.pid.CascadedPid` or
        :class:`~heteronav.vehicles.control.lqr.LqrController`; called every ``controller.dt_s``.
    reference : callable or (4,) array_like
        ``reference(t_s) -> (x_m, y_m, z_m, yaw_rad)``, or a constant.
    duration_s : float
    params : QuadrotorParams
        The true plant (may differ from the controller's model).
    state0 : (16,) array_like, optional
        Default: hover at (0, 0, 1) m.
    measure : callable, optional
        Sensor model; default perfect state feedback.
    rng : numpy.random.Generator or int, optional
        Passed to ``measure``.
    plant_substeps : int
        RK4 steps per control period.
    disturbance : callable, optional
        ``disturbance(t_s) -> (4,)`` motor speed offsets [rad/s] added to the commands (e.g. an
        excitation signal for identification).

    Returns
    -------
    QuadrotorRun
        ``info`` holds ``reference`` (N, 4), ``attitude_reference_rad`` (N, 3) and ``measured``
        (N, 16). On divergence the arrays stop at the last finite step and ``status`` says so.
    """
    duration = positive("duration_s", duration_s)
    dt = controller.dt_s
    if plant_substeps < 1:
        raise InputError(f"plant_substeps: expected >= 1, got {plant_substeps}")
    ref_fn = reference if callable(reference) else (lambda t, r=as_array("reference", reference, (4,)): r)
    rng = np.random.default_rng(rng)
    x = hover_state(params) if state0 is None else finite("state0", as_array("state0", state0, (16,))).copy()
    n = int(round(duration / dt)) + 1
    p = params.packed()
    h = dt / plant_substeps
    states = np.empty((n, 16))
    cmds = np.empty((n, 4))
    refs = np.empty((n, 4))
    att_refs = np.empty((n, 3))
    meas_log = np.empty((n, 16))
    meas = x if measure is None else measure(x, 0.0, rng)
    controller.reset(meas)
    status = SimStatus.OK
    for k in range(n):
        t = k * dt
        meas = x if measure is None else measure(x, t, rng)
        r = np.asarray(ref_fn(t), float)
        w = np.asarray(controller(t, meas, r), float)
        if disturbance is not None:
            w = w + disturbance(t)
        states[k], cmds[k], refs[k], att_refs[k], meas_log[k] = x, w, r, controller.attitude_reference_rad, meas
        for _ in range(plant_substeps):
            x = _rk4_step(x, w, p, h)
        if _diverged(x, MAX_TILT_RAD):
            status = SimStatus.DIVERGED
            n = k + 1
            break
    info = {"reference": refs[:n], "attitude_reference_rad": att_refs[:n], "measured": meas_log[:n]}
    return QuadrotorRun(t_s=np.arange(n) * dt, states=states[:n], motor_commands_rad_s=cmds[:n],
                        status=status, info=info)
