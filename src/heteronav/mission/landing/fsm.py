"""The landing state machine: search, track, descend, land, abort (thesis section 4.3).

A pure decision function over a few scalars, evaluated every control period; it never touches
the simulator. Heights are the UAV's height above the *estimated* marker (the UGV's roof) [m].
The rules, with the thresholds of :class:`FsmConfig`:

* **search** -> **track** when the marker is seen (a detection younger than ``max_blind_s``).
* **track** holds ``track_height_m`` over the predicted marker. It goes back to **search** when the
  marker has been lost for ``lost_timeout_s``.
* **track** -> **descend** only when the relative motion is *stable* and landing is *allowed*:
  - stable: continuously for ``stable_window_s``, the horizontal error between the UAV and the
    predicted marker is at most ``stable_error_m``, the relative horizontal speed at most
    ``stable_rel_speed_m_s``, the filter's position std at most ``max_ekf_std_m``, and no gap
    between detections longer than ``max_blind_s``;
  - allowed: the UGV is stationary (estimated speed at most ``stationary_speed_m_s`` and yaw rate
    at most ``stationary_yaw_rate_rad_s``), **or** the battery is at most ``battery_low_fraction``
    (then it lands on the moving platform, as the thesis does).
* **descend** lowers the height set point at ``descend_rate_m_s`` down to ``safety_height_m``, never
  lower. While the latest detection is older than ``max_blind_s`` the set point is frozen (no blind
  descent). It aborts when the marker is lost for ``lost_timeout_s``, when the error exceeds
  ``abort_error_m``, or when landing stops being allowed.
* **descend** -> **land** at the safety height, with a fresh detection, an error of at most
  ``land_error_m`` and a relative speed of at most ``land_rel_speed_m_s``; if that does not happen
  within ``commit_timeout_s`` at the safety height it aborts.
* **land** descends at ``land_rate_m_s`` to touchdown. Above ``marker_visible_height_m`` (0.35 m,
  where the detector becomes unreliable; the decal itself stops fitting in the default image at
  0.20 m, ``landing_camera.marker_visible_height_m``) a stale detection or an error
  above ``abort_error_m`` aborts. Below it the descent is committed: it was entered only with a
  fresh lock at the safety height, and the last ``marker_visible_height_m`` are flown on the
  filter's prediction.
* **abort** climbs at ``climb_rate_m_s`` back to ``track_height_m`` while following the
  prediction, then re-acquires: **track** if the marker is seen, **search** otherwise.

So the height set point is below ``safety_height_m`` only in **land**, which is entered with a
fresh detection, and it is never lowered while the marker is unseen above the visible height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from heteronav.checks import in_range, positive
from heteronav.errors import InputError

#: Height tolerance for "at the safety height" and "back at the track height" [m].
HEIGHT_TOLERANCE_M = 0.02


class FlightState(str, Enum):
    """States of the landing state machine (``landed`` is terminal, set by the simulation)."""

    SEARCH = "search"
    TRACK = "track"
    DESCEND = "descend"
    LAND = "land"
    ABORT = "abort"
    LANDED = "landed"


#: Integer code of each state, for the numeric state log.
STATE_CODES = {s: i for i, s in enumerate(FlightState)}


@dataclass(frozen=True)
class FsmConfig:
    """Heights, rates and the thresholds of every rule (see the module docstring).

    Heights are above the marker [m]; rates [m/s]; times [s]; errors [m]; speeds [m/s].
    """

    search_height_m: float = 1.3
    track_height_m: float = 0.9
    safety_height_m: float = 0.45
    marker_visible_height_m: float = 0.35
    descend_rate_m_s: float = 0.4
    land_rate_m_s: float = 0.6
    climb_rate_m_s: float = 0.6
    stable_window_s: float = 0.8
    stable_error_m: float = 0.03
    stable_rel_speed_m_s: float = 0.08
    max_ekf_std_m: float = 0.02
    max_blind_s: float = 0.2
    lost_timeout_s: float = 1.0
    abort_error_m: float = 0.08
    land_error_m: float = 0.025
    land_rel_speed_m_s: float = 0.08
    commit_timeout_s: float = 2.0
    stationary_speed_m_s: float = 0.03
    stationary_yaw_rate_rad_s: float = 0.1
    battery_low_fraction: float = 0.2

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            positive(name, value)
        in_range("battery_low_fraction", self.battery_low_fraction, 0.0, 1.0)
        if not (self.marker_visible_height_m <= self.safety_height_m < self.track_height_m <= self.search_height_m):
            raise InputError("safety_height_m: expected marker_visible_height_m <= safety_height_m < "
                             f"track_height_m <= search_height_m, got {self.marker_visible_height_m}, "
                             f"{self.safety_height_m}, {self.track_height_m}, {self.search_height_m}")
        if self.land_error_m > self.stable_error_m * 2 or self.abort_error_m <= self.stable_error_m:
            raise InputError("abort_error_m: expected stable_error_m < abort_error_m (hysteresis) and "
                             "land_error_m <= 2 stable_error_m")


@dataclass(frozen=True)
class FsmInputs:
    """What the state machine sees each control period.

    Attributes
    ----------
    t_s : float
        Time [s].
    height_m : float
        UAV height above the estimated marker [m].
    detection_age_s : float
        Time since the latest accepted detection [s]; ``inf`` if none yet.
    error_m : float
        Horizontal distance from the UAV to the predicted marker [m]; ``nan`` without an estimate.
    rel_speed_m_s : float
        Horizontal speed of the UAV relative to the predicted marker [m/s]; ``nan`` without one.
    ugv_speed_m_s, ugv_yaw_rate_rad_s : float
        Estimated UGV speed [m/s] and yaw rate [rad/s] (absolute values); ``nan`` without one.
    ekf_std_m : float
        Horizontal position std of the filter [m]; ``inf`` without an estimate.
    battery_fraction : float
        Remaining battery, 0-1.
    """

    t_s: float
    height_m: float
    detection_age_s: float
    error_m: float
    rel_speed_m_s: float
    ugv_speed_m_s: float
    ugv_yaw_rate_rad_s: float
    ekf_std_m: float
    battery_fraction: float


@dataclass(frozen=True)
class FsmOutput:
    """The state and the vertical set point it asks for.

    Attributes
    ----------
    state : FlightState
    target_height_m : float
        Height above the marker to move the set point toward [m]; ``-inf`` in ``land`` (down to
        touchdown).
    rate_m_s : float
        Speed at which the set point moves toward it [m/s].
    hold : bool
        Freeze the height set point where it is (the marker is unseen: no blind descent).
    """

    state: FlightState
    target_height_m: float
    rate_m_s: float
    hold: bool


@dataclass(frozen=True)
class Transition:
    """One state change: time [s], from, to, and the rule that fired."""

    t_s: float
    source: FlightState
    target: FlightState
    reason: str


class LandingFsm:
    """The state machine with its timers.

    Parameters
    ----------
    config : FsmConfig

    Examples
    --------
    >>> fsm = LandingFsm()
    >>> seen = dict(detection_age_s=0.0, error_m=0.01, rel_speed_m_s=0.0, ugv_speed_m_s=0.0,
    ...             ugv_yaw_rate_rad_s=0.0, ekf_std_m=0.005, battery_fraction=0.9)
    >>> fsm.step(FsmInputs(t_s=0.0, height_m=1.3, **seen)).state.value
    'track'
    >>> [fsm.step(FsmInputs(t_s=0.1 * k, height_m=0.9, **seen)).state.value for k in (1, 8, 9)]
    ['track', 'track', 'descend']
    """

    def __init__(self, config: FsmConfig = FsmConfig()) -> None:
        if not isinstance(config, FsmConfig):
            raise InputError(f"config: expected an FsmConfig, got {type(config).__name__}")
        self.config = config
        self.state = FlightState.SEARCH
        self.transitions: list[Transition] = []
        self.aborts = 0
        self._stable_since: float | None = None
        self._at_safety_since: float | None = None
        self._entered_s = 0.0

    @property
    def entered_s(self) -> float:
        """When the current state was entered [s]."""
        return self._entered_s

    def _go(self, t: float, target: FlightState, reason: str) -> None:
        self.transitions.append(Transition(t, self.state, target, reason))
        if target is FlightState.ABORT:
            self.aborts += 1
        self.state = target
        self._entered_s = t
        self._stable_since = None
        self._at_safety_since = None

    def touchdown(self, t_s: float, reason: str = "touchdown") -> None:
        """Mark the landing complete (called by the simulation on contact)."""
        self._go(t_s, FlightState.LANDED, reason)

    def landing_allowed(self, i: FsmInputs) -> bool:
        """The UGV is stationary, or the battery is low (then land on the moving platform)."""
        c = self.config
        stationary = (i.ugv_speed_m_s <= c.stationary_speed_m_s
                      and i.ugv_yaw_rate_rad_s <= c.stationary_yaw_rate_rad_s)
        return bool(stationary or i.battery_fraction <= c.battery_low_fraction)

    def _stable_now(self, i: FsmInputs) -> bool:
        c = self.config
        return bool(i.detection_age_s <= c.max_blind_s and i.error_m <= c.stable_error_m
                    and i.rel_speed_m_s <= c.stable_rel_speed_m_s and i.ekf_std_m <= c.max_ekf_std_m)

    def step(self, i: FsmInputs) -> FsmOutput:
        """Advance one control period and return the vertical set point request."""
        c, t = self.config, i.t_s
        seen = i.detection_age_s <= c.max_blind_s
        lost = i.detection_age_s > c.lost_timeout_s
        err = i.error_m if math.isfinite(i.error_m) else math.inf
        S = FlightState
        if self.state is S.SEARCH and seen:
            self._go(t, S.TRACK, "marker detected")
        elif self.state is S.TRACK:
            if lost:
                self._go(t, S.SEARCH, f"marker lost for {c.lost_timeout_s:g} s")
            else:
                if self._stable_now(i):
                    if self._stable_since is None:
                        self._stable_since = t
                else:
                    self._stable_since = None
                stable = self._stable_since is not None and t - self._stable_since >= c.stable_window_s - 1e-9
                if stable and self.landing_allowed(i):
                    why = "UGV stationary" if i.battery_fraction > c.battery_low_fraction else "battery low"
                    self._go(t, S.DESCEND, f"relative motion stable for {c.stable_window_s:g} s; {why}")
        elif self.state is S.DESCEND:
            if lost:
                self._go(t, S.ABORT, f"marker lost for {c.lost_timeout_s:g} s while descending")
            elif err > c.abort_error_m:
                self._go(t, S.ABORT, f"error {err:.3f} m > {c.abort_error_m:g} m while descending")
            elif not self.landing_allowed(i):
                self._go(t, S.ABORT, "UGV moving and battery not low")
            elif i.height_m <= c.safety_height_m + HEIGHT_TOLERANCE_M:
                if self._at_safety_since is None:
                    self._at_safety_since = t
                if seen and err <= c.land_error_m and i.rel_speed_m_s <= c.land_rel_speed_m_s:
                    self._go(t, S.LAND, "locked at the safety height")
                elif t - self._at_safety_since > c.commit_timeout_s:
                    self._go(t, S.ABORT, f"no lock at the safety height within {c.commit_timeout_s:g} s")
        elif self.state is S.LAND:
            if i.height_m > c.marker_visible_height_m:
                if not seen:
                    self._go(t, S.ABORT, "marker unseen above the visible height during the final descent")
                elif err > c.abort_error_m:
                    self._go(t, S.ABORT, f"error {err:.3f} m > {c.abort_error_m:g} m during the final descent")
        elif self.state is S.ABORT:
            if i.height_m >= c.track_height_m - HEIGHT_TOLERANCE_M:
                if seen:
                    self._go(t, S.TRACK, "climbed back; marker seen")
                else:
                    self._go(t, S.SEARCH, "climbed back; marker not seen")
        return self._output(i, seen)

    def _output(self, i: FsmInputs, seen: bool) -> FsmOutput:
        c, S = self.config, FlightState
        if self.state is S.SEARCH:
            return FsmOutput(self.state, c.search_height_m, c.climb_rate_m_s, False)
        if self.state is S.TRACK:
            return FsmOutput(self.state, c.track_height_m, c.descend_rate_m_s, False)
        if self.state is S.DESCEND:
            return FsmOutput(self.state, c.safety_height_m, c.descend_rate_m_s, not seen)
        if self.state is S.LAND:
            return FsmOutput(self.state, -math.inf, c.land_rate_m_s, False)
        if self.state is S.ABORT:
            return FsmOutput(self.state, c.track_height_m, c.climb_rate_m_s, False)
        return FsmOutput(self.state, i.height_m, 0.0, True)
