"""LQR on a linear(ised) quadrotor model, with python-control, and the reference gain of eq. 4.28.

The thesis (eq. 4.27) used MATLAB's ``dlqry``: a discrete LQR whose state weight is put on the
outputs, ``J = sum y'Qy + u'Ru`` with ``y = C x``, i.e. the state weight ``C' Q C``. The feedback is
``u = -K_f x + K_r r``. Eq. 4.28 gives the reference gain of the infinite-horizon LQ tracker,

    K_r = (B' S B + R)^-1 B' [I - (A - B K_f)']^-1 C' Q,

with ``S`` the Riccati solution. It is optimal for a constant reference but does not in general
give unit steady-state gain, so :func:`dc_reference_gain` offers the static pre-compensator
``N = [C_t (I - A + B K_f)^-1 B]^+`` that does, for the tracked outputs ``C_t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from heteronav.checks import as_array, finite, positive
from heteronav.errors import InputError
from heteronav.vehicles.quadrotor import QuadrotorParams, hover_motor_speed_rad_s, linearize_hover

#: Outputs of the hover model: x, y, z, roll, pitch, yaw (rows of C in the 12-state model).
HOVER_OUTPUT_INDEX = (0, 1, 2, 6, 7, 8)
#: Outputs the reference tracks: x, y, z, yaw (indices into the 6 outputs above).
TRACKED_OUTPUTS = (0, 1, 2, 5)


@dataclass(frozen=True)
class LqrDesign:
    """A discrete LQR design.

    Attributes
    ----------
    A, B, C : ndarray
        Discrete model (n, n), (n, m), (p, n) at ``dt_s``.
    K : (m, n) ndarray
        State feedback gain ``K_f``.
    Kr : (m, p) ndarray
        Reference gain, eq. 4.28 (maps a full output reference (p,) to inputs).
    N : (m, len(TRACKED)) ndarray
        Static unit-DC-gain pre-compensator for the tracked outputs.
    S : (n, n) ndarray
        Riccati solution.
    dt_s : float
        Sample time [s].
    closed_loop_poles : (n,) complex ndarray
        Eigenvalues of ``A - B K``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    K: np.ndarray
    Kr: np.ndarray
    N: np.ndarray
    S: np.ndarray
    dt_s: float
    closed_loop_poles: np.ndarray


def discretize(A, B, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``dx/dt = A x + B u`` (matrix exponential)."""
    A = finite("A", as_array("A", A, (None, None)))
    B = finite("B", as_array("B", B, (A.shape[0], None)))
    if A.shape[0] != A.shape[1]:
        raise InputError(f"A: expected a square matrix, got shape {A.shape}")
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * positive("dt_s", dt_s))
    return E[:n, :n], E[:n, n:]


def lq_tracker_reference_gain(A, B, C, K, S, Q, R) -> np.ndarray:
    """Eq. 4.28: ``K_r = (B'SB + R)^-1 B' [I - (A - BK)']^-1 C' Q``, (m, p)."""
    n = A.shape[0]
    return np.linalg.solve(B.T @ S @ B + R, B.T @ np.linalg.solve(np.eye(n) - (A - B @ K).T, C.T @ Q))


def dc_reference_gain(A, B, C_tracked, K) -> np.ndarray:
    """Pre-compensator ``N`` with unit steady-state gain from reference to the tracked outputs.

    Returns the (m, q) matrix ``pinv(C_t (I - A + B K)^-1 B)`` (discrete time).
    """
    n = A.shape[0]
    G = C_tracked @ np.linalg.solve(np.eye(n) - A + B @ K, B)
    return np.linalg.pinv(G)


def design_dlqry(A, B, C, Q, R, dt_s: float, tracked=TRACKED_OUTPUTS) -> LqrDesign:
    """Discrete LQR with output weighting (MATLAB ``dlqry`` with D = 0), via ``control.dlqr``.

    Parameters
    ----------
    A, B : ndarray
        **Discrete** model (n, n), (n, m) at ``dt_s``.
    C : (p, n) ndarray
        Output matrix; the state weight is ``C' Q C``.
    Q : (p, p) array_like or float
        Output weight (a scalar means ``q I``).
    R : (m, m) array_like or float
        Input weight (a scalar means ``r I``).
    dt_s : float
    tracked : sequence of int
        Rows of ``C`` that the reference tracks (for :func:`dc_reference_gain`).

    Returns
    -------
    LqrDesign

    Raises
    ------
    InputError
        For mismatched shapes or a non-positive ``R``.
    """
    import control  # python-control

    A = finite("A", as_array("A", A, (None, None)))
    n = A.shape[0]
    B = finite("B", as_array("B", B, (n, None)))
    C = finite("C", as_array("C", C, (None, n)))
    m, p = B.shape[1], C.shape[0]
    Qm = np.eye(p) * float(Q) if np.ndim(Q) == 0 else as_array("Q", Q, (p, p))
    Rm = np.eye(m) * float(R) if np.ndim(R) == 0 else as_array("R", R, (m, m))
    if np.any(np.linalg.eigvalsh(0.5 * (Rm + Rm.T)) <= 0):
        raise InputError("R: expected a positive definite input weight")
    K, S, E = control.dlqr(A, B, C.T @ Qm @ C, Rm)
    K, S = np.asarray(K), np.asarray(S)
    Kr = lq_tracker_reference_gain(A, B, C, K, S, Qm, Rm)
    N = dc_reference_gain(A, B, C[list(tracked)], K)
    return LqrDesign(A=A, B=B, C=C, K=K, Kr=Kr, N=N, S=S, dt_s=float(dt_s), closed_loop_poles=np.asarray(E))


def hover_output_matrix() -> np.ndarray:
    """C (6, 12) selecting x, y, z, roll, pitch, yaw from the 12 rigid-body states."""
    C = np.zeros((len(HOVER_OUTPUT_INDEX), 12))
    for row, col in enumerate(HOVER_OUTPUT_INDEX):
        C[row, col] = 1.0
    return C


def design_hover_lqr(params: QuadrotorParams = QuadrotorParams(), Q=1.0, R=1e-3, dt_s: float = 1e-3,
                     state_weight=None) -> LqrDesign:
    """LQR on the hover linearisation (12 states, motor-speed deviations as inputs).

    With the defaults this is the thesis's tuning, ``Q = 1`` on the six outputs and ``R = 0.001``.
    ``state_weight`` (12, 12), if given, replaces ``C' Q C`` (e.g. a Bryson's-rule weight): it is
    passed as an identity ``C`` with that ``Q``.
    """
    Ac, Bc = linearize_hover(params)
    A, B = discretize(Ac, Bc, dt_s)
    if state_weight is None:
        return design_dlqry(A, B, hover_output_matrix(), Q, R, dt_s)
    Wq = as_array("state_weight", state_weight, (12, 12))
    # Identity C with tracked rows x, y, z, yaw at their state indices.
    return design_dlqry(A, B, np.eye(12), Wq, R, dt_s, tracked=(0, 1, 2, 8))


class LqrController:
    """Discrete LQR state feedback around hover: ``w = w_hover + N r_t - K (x - x_ref_offset)``.

    Parameters
    ----------
    design : LqrDesign
        From :func:`design_hover_lqr` (12-state model).
    params : QuadrotorParams
        For the hover speed and saturation.
    reference_gain : {"dc", "eq4.28"}
        ``"dc"`` uses the unit-DC-gain pre-compensator on (x, y, z, yaw); ``"eq4.28"`` uses the
        thesis's LQ-tracker gain on the full output reference (x, y, z, 0, 0, yaw).
    """

    def __init__(self, design: LqrDesign, params: QuadrotorParams = QuadrotorParams(),
                 reference_gain: str = "dc") -> None:
        if reference_gain not in ("dc", "eq4.28"):
            raise InputError(f"reference_gain: expected 'dc' or 'eq4.28', got {reference_gain!r}")
        if design.A.shape != (12, 12):
            raise InputError(f"design: expected a 12-state hover design, got {design.A.shape[0]} states")
        self.design = design
        self.reference_gain = reference_gain
        self.w_hover = hover_motor_speed_rad_s(params)
        self._bounds = (params.min_motor_speed_rad_s, params.max_motor_speed_rad_s)
        self.dt_s = design.dt_s
        self.attitude_reference_rad = np.zeros(3)

    def reset(self, measured_state) -> None:
        """Stateless; kept for the controller protocol."""

    def __call__(self, t_s: float, measured_state, reference) -> np.ndarray:
        """Motor commands [rad/s] (4,) for the measured 12-state and reference (x, y, z, yaw)."""
        d = self.design
        x = np.asarray(measured_state[:12], float)
        if self.reference_gain == "dc":
            du = d.N @ np.asarray(reference, float) - d.K @ x
        else:
            r6 = np.array([reference[0], reference[1], reference[2], 0.0, 0.0, reference[3]])
            du = d.Kr @ r6 - d.K @ x
        return np.clip(self.w_hover + du, *self._bounds)


__all__ = ["LqrController", "LqrDesign", "dc_reference_gain", "design_dlqry", "design_hover_lqr", "discretize",
           "hover_output_matrix", "lq_tracker_reference_gain"]
