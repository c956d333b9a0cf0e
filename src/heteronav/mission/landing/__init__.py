"""Vision-based landing of the UAV on the moving UGV (thesis 4.3).

Modules, in the order the loop uses them:

- :mod:`~heteronav.mission.landing.fsm`: the state machine that decides the height;
- :mod:`~heteronav.mission.landing.measurement`: the camera's region of interest and the marker
  measurement (eq. 4.33) for the filter (:mod:`heteronav.estimation.ekf`);
- :mod:`~heteronav.mission.landing.loop`: the closed loop (quadrotor, cascaded PID, filter, state
  machine, set-point guidance) over an abstract world;
- :mod:`~heteronav.mission.landing.world`: the simulated world (the only module here that imports
  the simulator) and the UGV motions of the evaluation;
- :mod:`~heteronav.mission.landing.trials`, :mod:`~heteronav.mission.landing.plot`,
  :mod:`~heteronav.mission.landing.stage`: the Monte Carlo study, its picture, the ``land`` command.
"""

from heteronav.mission.landing.loop import (
    COL, LOG_COLUMNS, BatteryConfig, LandingConfig, LandingResult, LandingStatus, NavNoiseConfig, TouchdownConfig,
    UgvMotion, config_dict, fly_landing,
)
from heteronav.mission.landing.world import SimLandingWorld, simulate_landing

__all__ = ["BatteryConfig", "COL", "LOG_COLUMNS", "LandingConfig", "LandingResult", "LandingStatus", "NavNoiseConfig",
           "SimLandingWorld", "TouchdownConfig", "UgvMotion", "config_dict", "fly_landing", "simulate_landing"]
