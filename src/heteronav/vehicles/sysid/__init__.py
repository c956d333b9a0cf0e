"""System identification: ARX, N4SID, grey-box least squares, and the fit stage."""

from heteronav.vehicles.sysid.arx import ArxModel, fit_arx, predict_arx, simulate_arx
from heteronav.vehicles.sysid.fit import SysidConfig, SysidResult, identify
from heteronav.vehicles.sysid.greybox import estimate_grey_box
from heteronav.vehicles.sysid.metrics import fit_percent
from heteronav.vehicles.sysid.n4sid import StateSpaceModel, n4sid, predict_ss, simulate_ss

__all__ = ["ArxModel", "StateSpaceModel", "SysidConfig", "SysidResult", "estimate_grey_box", "fit_arx",
           "fit_percent", "identify", "n4sid", "predict_arx", "predict_ss", "simulate_arx", "simulate_ss"]
