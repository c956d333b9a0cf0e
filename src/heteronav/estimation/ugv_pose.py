"""The UGV's pose as the team can observe it: wheel odometry fused with delayed marker fixes.

State ``s = (x, y, theta)`` [m, m, rad] in the world frame (ENU). The filter is an EKF:

* **predict** with the wheel odometry's measured speed ``v`` and yaw rate ``omega`` over ``dt``
  (the exact arc of eq. 2.9 through :func:`heteronav.vehicles.ugv.unicycle_step`); the process
  noise grows with the stated odometry errors: white noise ``sigma_v``, ``sigma_omega`` per sample
  and a scale error of ``scale_v |v|``, ``scale_omega |omega|`` (1-sigma);
* **update** with a marker fix ``z = (x, y, theta)`` from the UAV's camera, taken at ``t_capture``
  and arriving later: the filter rewinds to its state at ``t_capture`` (a short history of states
  and odometry inputs is kept), applies the fix there, and replays the inputs since, so the
  latency costs no bias. A fix whose innovation fails a chi-square gate (99.9 %, 3 dof) is refused;
after :data:`RELOCK_AFTER` refusals in a row the filter trusts the fixes over itself (odometry with a
constant scale error drifts faster than its white-noise model admits) and restarts from the newest
fix, its covariance that fix's.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from heteronav.checks import as_array, finite, in_range
from heteronav.geometry import wrap_angle
from heteronav.vehicles.ugv import unicycle_step

#: Chi-square gate of a fix's innovation, 3 degrees of freedom, 99.9 %.
FIX_GATE_CHI2 = 16.27
#: Consecutive refused fixes after which the filter restarts from the newest fix.
RELOCK_AFTER = 3
#: Steps after a fix over which the odometry's scale error is taken as fully correlated.
SCALE_MEMORY_STEPS = 100


@dataclass(frozen=True)
class OdometryNoise:
    """Stated 1-sigma errors of the wheel odometry (see the module docstring)."""

    sigma_v_m_s: float = 0.01
    sigma_omega_rad_s: float = math.radians(2.0)
    scale_v: float = 0.03
    scale_omega: float = 0.05

    def __post_init__(self) -> None:
        for name in ("sigma_v_m_s", "sigma_omega_rad_s", "scale_v", "scale_omega"):
            in_range(name, getattr(self, name), 0.0, 10.0)


@dataclass(frozen=True)
class MarkerFix:
    """A UGV pose seen by the UAV: capture time [s], pose (x, y, theta) [m, m, rad], 1-sigma errors."""

    t_capture_s: float
    pose: np.ndarray
    sigma_xy_m: float
    sigma_theta_rad: float


class UgvPoseEstimator:
    """EKF of the UGV's planar pose from odometry and delayed marker fixes.

    Parameters
    ----------
    pose0 : (3,) array_like
        Initial pose (x, y, theta) [m, m, rad], e.g. from the survey's marker detection.
    sigma0 : (3,) array_like
        Its 1-sigma errors [m, m, rad].
    noise : OdometryNoise
    history_s : float
        How far back a delayed fix may reach [s]; older fixes are refused.
    """

    def __init__(self, pose0, sigma0, noise: OdometryNoise = OdometryNoise(), history_s: float = 2.0) -> None:
        self.x = finite("pose0", as_array("pose0", pose0, (3,))).astype(float).copy()
        s0 = finite("sigma0", as_array("sigma0", sigma0, (3,)))
        self.P = np.diag(np.maximum(s0, 1e-6) ** 2)
        self.noise = noise
        self.t = 0.0
        self.history_s = float(history_s)
        # (t after the step, state, covariance, (v, omega, dt) of the step that led there)
        self._hist: deque = deque()
        self.accepted = 0
        self.refused = 0
        self.relocks = 0
        self._refused_run = 0
        self._since_fix = 0
        self._since_fix_replayed = 0

    @property
    def pose(self) -> np.ndarray:
        return self.x.copy()

    def _predict(self, x, P, v: float, w: float, dt: float, k: int = 0):
        th = x[2]
        x1 = unicycle_step(x, v, w, dt)
        F = np.array([[1.0, 0.0, -v * dt * math.sin(th + 0.5 * w * dt)],
                      [0.0, 1.0, v * dt * math.cos(th + 0.5 * w * dt)],
                      [0.0, 0.0, 1.0]])
        n = self.noise
        # the scale error is constant over a run, so k steps after the last fix its accumulated error
        # is k times one step's: its variance grows by (2 k + 1) steps' worth per step
        c = 2 * min(k, SCALE_MEMORY_STEPS) + 1
        sv2 = n.sigma_v_m_s ** 2 + c * (n.scale_v * v) ** 2
        sw2 = n.sigma_omega_rad_s ** 2 + c * (n.scale_omega * w) ** 2
        G = np.array([[dt * math.cos(th), 0.0], [dt * math.sin(th), 0.0], [0.0, dt]])
        Q = G @ np.diag([sv2, sw2]) @ G.T
        return x1, F @ P @ F.T + Q

    def predict(self, v_m_s: float, omega_rad_s: float, dt_s: float) -> None:
        """Advance by one odometry sample: measured speed [m/s] and yaw rate [rad/s] over ``dt_s``."""
        step = (float(v_m_s), float(omega_rad_s), float(dt_s), self._since_fix)
        self._hist.append((self.t, self.x.copy(), self.P.copy(), step))
        self.x, self.P = self._predict(self.x, self.P, *step)
        self.t += float(dt_s)
        self._since_fix += 1
        while self._hist and self._hist[0][0] < self.t - self.history_s:
            self._hist.popleft()

    @staticmethod
    def _update(x, P, fix: MarkerFix):
        R = np.diag([fix.sigma_xy_m ** 2, fix.sigma_xy_m ** 2, fix.sigma_theta_rad ** 2])
        y = np.asarray(fix.pose, float) - x
        y[2] = wrap_angle(y[2])
        S = P + R
        d2 = float(y @ np.linalg.solve(S, y))
        if not np.isfinite(d2) or d2 > FIX_GATE_CHI2:
            return None
        K = P @ np.linalg.inv(S)
        x1 = x + K @ y
        x1[2] = wrap_angle(x1[2])
        I_K = np.eye(3) - K
        return x1, I_K @ P @ I_K.T + K @ R @ K.T

    def update(self, fix: MarkerFix) -> bool:
        """Apply a (possibly delayed) fix; ``False`` when it is refused (gated, too old, not finite)."""
        self._since_fix_replayed = 0
        ok = self._apply(fix)
        if ok:
            self._refused_run = 0
            self._since_fix = self._since_fix_replayed
            return True
        if np.all(np.isfinite(fix.pose)) and fix.t_capture_s <= self.t + 1e-9:
            self._refused_run += 1
            if self._refused_run >= RELOCK_AFTER:
                self._relock(fix)
                self._since_fix = self._since_fix_replayed
                return True
        return False

    def _relock(self, fix: MarkerFix) -> None:
        """Restart from ``fix``, propagated to now with the odometry since its capture."""
        x = np.asarray(fix.pose, float).copy()
        P = np.diag([fix.sigma_xy_m ** 2, fix.sigma_xy_m ** 2, fix.sigma_theta_rad ** 2])
        entries = list(self._hist)
        new_hist: deque = deque()
        t = fix.t_capture_s
        n = 0
        for e in entries:
            if e[0] + 1e-9 >= fix.t_capture_s and e[3] is not None:
                step = (*e[3][:3], n)
                new_hist.append((t, x.copy(), P.copy(), step))
                x, P = self._predict(x, P, *step)
                t += step[2]
                n += 1
        self._since_fix_replayed = n
        self._hist = new_hist
        self.x, self.P = x, P
        self.relocks += 1
        self._refused_run = 0
        self.accepted += 1

    def _apply(self, fix: MarkerFix) -> bool:
        if not np.all(np.isfinite(fix.pose)) or fix.t_capture_s > self.t + 1e-9:
            self.refused += 1
            return False
        entries = list(self._hist)
        # the state at the capture time: now, or the last history entry taken at or before it
        idx = None
        if fix.t_capture_s < self.t - 1e-9:
            for i in range(len(entries) - 1, -1, -1):
                if entries[i][0] <= fix.t_capture_s + 1e-9:
                    idx = i
                    break
            if idx is None:  # older than the history
                self.refused += 1
                return False
        if idx is None:
            res = self._update(self.x, self.P, fix)
            if res is None:
                self.refused += 1
                return False
            self.x, self.P = res
            self.accepted += 1
            return True
        _, x, P, _ = entries[idx]
        res = self._update(x, P, fix)
        if res is None:
            self.refused += 1
            return False
        x, P = res
        new_hist = deque(entries[:idx])
        t = entries[idx][0]
        for k in range(idx, len(entries)):
            step = (*entries[k][3][:3], k - idx)  # the steps since the fix, counted from it
            new_hist.append((t, x.copy(), P.copy(), step))
            x, P = self._predict(x, P, *step)
            t += step[2]
        self._hist = new_hist
        self.x, self.P = x, P
        self.accepted += 1
        self._since_fix_replayed = len(entries) - idx
        return True

    @property
    def position_sigma_m(self) -> float:
        return float(math.sqrt(max(self.P[0, 0] + self.P[1, 1], 0.0) / 2))


__all__ = ["FIX_GATE_CHI2", "MarkerFix", "OdometryNoise", "UgvPoseEstimator"]
