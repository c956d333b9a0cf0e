"""Quadrotor controllers: cascaded PID (eqs. 4.30-4.31), LQR (eqs. 4.27-4.28), step metrics."""

from heteronav.vehicles.control.closed_loop import simulate_closed_loop, step_reference
from heteronav.vehicles.control.lqr import LqrController, LqrDesign, design_dlqry, design_hover_lqr
from heteronav.vehicles.control.metrics import StepMetrics, step_metrics
from heteronav.vehicles.control.pid import CascadedPid, CascadedPidGains, PidAxisGains

__all__ = [
    "CascadedPid", "CascadedPidGains", "LqrController", "LqrDesign", "PidAxisGains", "StepMetrics",
    "design_dlqry", "design_hover_lqr", "simulate_closed_loop", "step_metrics", "step_reference",
]
