"""LQR on an identified state-space model (thesis section 4.2.4), with the model's Kalman predictor.

The thesis designed its LQR on the n4sid model from motor speeds to (x, y, z, roll, pitch, yaw).
The states of an identified model are not physical, so the controller runs the model's one-step
predictor (innovation form, gain ``K`` from :func:`~heteronav.vehicles.sysid.n4sid.n4sid`) on the
measured outputs and the applied motor speeds, and feeds back the predicted state:

    du = N (r - y_mean[tracked]) - K_f x_hat,      w = clip(u_mean + du)
    x_hat+ = A x_hat + B (w - u_mean) + K (y - y_mean - C x_hat)

with ``K_f`` from :func:`~heteronav.vehicles.control.lqr.design_dlqry` (output weight ``C'QC``)
and ``N`` the unit-DC-gain pre-compensator for x, y, z and yaw.

Whether this flies depends on the model, not on the controller: with the exact discretised hover
linearisation as the "identified" model it tracks the 1 m step (tested); with a model identified
by N4SID from a closed-loop flight log (open-loop unstable plant, input correlated with the
sensor noise through the feedback) it diverges (``benchmarks/results/vehicles_control.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from heteronav.errors import InputError
from heteronav.vehicles.control.lqr import LqrDesign, design_dlqry
from heteronav.vehicles.quadrotor import QuadrotorParams, hover_motor_speed_rad_s

if TYPE_CHECKING:
    from heteronav.vehicles.sysid.n4sid import StateSpaceModel

#: Rows of the identified model's outputs (x, y, z, roll, pitch, yaw) that the reference tracks.
TRACKED_MODEL_OUTPUTS = (0, 1, 2, 5)


def design_identified_lqr(model: StateSpaceModel, Q=1.0, R=1e-3) -> LqrDesign:
    """``dlqry``-style LQR on an identified model with 4 inputs (motor speeds) and 6 outputs.

    Parameters
    ----------
    model : StateSpaceModel
        Discrete model, inputs motor speeds [rad/s], outputs x, y, z [m], roll, pitch, yaw [rad].
    Q, R : float or array_like
        Output and input weights (the thesis: 1 and 0.001).

    Returns
    -------
    LqrDesign

    Raises
    ------
    InputError
        If the model does not have 4 inputs and 6 outputs.
    """
    if model.B.shape[1] != 4 or model.C.shape[0] != 6:
        raise InputError(f"model: expected 4 inputs and 6 outputs, got {model.B.shape[1]} and {model.C.shape[0]}")
    return design_dlqry(model.A, model.B, model.C, Q, R, model.dt_s, tracked=TRACKED_MODEL_OUTPUTS)


class IdentifiedLqrController:
    """LQR state feedback on the predicted state of an identified model (see the module docstring).

    Parameters
    ----------
    model : StateSpaceModel
        The identified model (4 motor-speed inputs, 6 outputs).
    design : LqrDesign
        From :func:`design_identified_lqr`.
    params : QuadrotorParams
        For the motor limits and the hover speed used to initialise the predictor.
    """

    def __init__(self, model: StateSpaceModel, design: LqrDesign, params: QuadrotorParams = QuadrotorParams()) -> None:
        if design.A.shape != model.A.shape:
            raise InputError(f"design: expected {model.A.shape[0]} states like the model, got {design.A.shape[0]}")
        self.model = model
        self.design = design
        self.dt_s = model.dt_s
        self.attitude_reference_rad = np.zeros(3)
        self._bounds = (params.min_motor_speed_rad_s, params.max_motor_speed_rad_s)
        self._w_hover = hover_motor_speed_rad_s(params)
        self._x = np.zeros(model.A.shape[0])

    @staticmethod
    def _outputs(measured_state) -> np.ndarray:
        m = np.asarray(measured_state, float)
        return np.r_[m[0:3], m[6:9]]

    def reset(self, measured_state) -> None:
        """Start the predictor at its equilibrium for hover commands and the current outputs."""
        m = self.model
        du = np.full(4, self._w_hover) - m.u_mean
        dy = self._outputs(measured_state) - m.y_mean
        n = m.A.shape[0]
        self._x = np.linalg.lstsq(np.eye(n) - m.A + m.K @ m.C, m.B @ du + m.K @ dy, rcond=None)[0]

    def __call__(self, t_s: float, measured_state, reference) -> np.ndarray:
        """Motor commands [rad/s] (4,) for the measured state and reference (x, y, z, yaw)."""
        m, d = self.model, self.design
        y = self._outputs(measured_state) - m.y_mean
        r = np.asarray(reference, float) - m.y_mean[list(TRACKED_MODEL_OUTPUTS)]
        w = np.clip(m.u_mean + d.N @ r - d.K @ self._x, *self._bounds)
        self._x = m.A @ self._x + m.B @ (w - m.u_mean) + m.K @ (y - m.C @ self._x)
        return w


__all__ = ["IdentifiedLqrController", "TRACKED_MODEL_OUTPUTS", "design_identified_lqr"]
