"""Step-response metrics (rise time, settling time, overshoot) via ``control.step_info``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import as_array, finite
from heteronav.errors import InputError

#: Settling band, as a fraction of the step size (2 %, MATLAB's default).
SETTLING_BAND = 0.02
#: Rise time limits, fractions of the step (10 % to 90 %).
RISE_LIMITS = (0.1, 0.9)


@dataclass(frozen=True)
class StepMetrics:
    """Step metrics of one output, all relative to the commanded step (not the last sample).

    Attributes
    ----------
    rise_time_s, settling_time_s : float
        10-90 % rise time and 2 % settling time [s] (``nan`` if never reached / never settled).
    overshoot_pct : float
        Peak excursion beyond the target, in % of the step.
    steady_state_error : float
        ``|target - y[-1]|`` in output units.
    """

    rise_time_s: float
    settling_time_s: float
    overshoot_pct: float
    steady_state_error: float

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {k: (None if not np.isfinite(v) else float(v)) for k, v in self.__dict__.items()}


def step_metrics(t_s, y, initial: float, target: float) -> StepMetrics:
    """Step metrics of a sampled response, with ``control.step_info`` on the normalised response.

    Parameters
    ----------
    t_s : (N,) array_like
        Times [s] from the step onwards (t_s[0] is the step instant).
    y : (N,) array_like
        Response.
    initial, target : float
        Value before the step and commanded value.

    Returns
    -------
    StepMetrics

    Examples
    --------
    >>> t = np.linspace(0, 10, 10001)
    >>> m = step_metrics(t, 1 - np.exp(-t), 0.0, 1.0)
    >>> round(m.rise_time_s, 2)  # ln 9 for a first-order lag
    2.2
    """
    import control  # python-control

    t = finite("t_s", as_array("t_s", t_s, (None,)))
    yy = finite("y", as_array("y", y, (len(t),)))
    if len(t) < 3:
        raise InputError(f"y: expected at least 3 samples, got {len(t)}")
    step = float(target) - float(initial)
    if step == 0:
        raise InputError("target: expected a value different from initial")
    z = (yy - float(initial)) / step
    if not np.any(z >= RISE_LIMITS[1]):
        # Never rose (step_info cannot index a crossing that does not exist).
        return StepMetrics(rise_time_s=float("nan"), settling_time_s=float("nan"),
                           overshoot_pct=max(0.0, 100.0 * (float(np.max(z)) - 1.0)),
                           steady_state_error=float(abs(step * (1.0 - z[-1]))))
    info = control.step_info(z, timepts=t - t[0], final_output=1.0, SettlingTimeThreshold=SETTLING_BAND,
                             RiseTimeLimits=RISE_LIMITS)
    # step_info reports a never-reached rise as 0 or nan depending on the data; guard it.
    reached = np.any(z >= RISE_LIMITS[1])
    rise = float(info["RiseTime"]) if reached else float("nan")
    settled = np.abs(z[-1] - 1.0) <= SETTLING_BAND
    settling = float(info["SettlingTime"]) if settled else float("nan")
    return StepMetrics(rise_time_s=rise, settling_time_s=settling, overshoot_pct=float(info["Overshoot"]),
                       steady_state_error=float(abs(step * (1.0 - z[-1]))))
