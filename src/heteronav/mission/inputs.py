"""What a real team has before the mission runs: :class:`MissionInputs`.

The inputs hold only sensor data and stated facts: the survey (shots, telemetry, cameras, rig
pairs; see :mod:`heteronav.io.survey_folder`), the configuration with the UGV's marker and body,
the goal's appearance, the hazard rules and the stated sensor sigmas, the geodetic home, and a
start or goal the user gave. They never hold the simulator's truth: :func:`mission_inputs` drops
the survey folder's ``truth/`` before anything else sees the survey.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from heteronav.errors import InputError
from heteronav.io.exchange import Home
from heteronav.io.survey_folder import SurveyFolder, read_survey_folder, without_truth
from heteronav.mission.config import MissionConfig, team_overrides
from heteronav.io.config_file import deep_merge

#: Stated telemetry errors when neither the config nor the survey's team.json gives them: consumer
#: GNSS + IMU (horizontal 3 m, height 2 m, attitude 3 deg).
DEFAULT_SIGMAS = (3.0, 2.0, 3.0)


@dataclass(frozen=True)
class MissionInputs:
    """The mission's inputs (sensor data and stated facts only).

    Attributes
    ----------
    survey : SurveyFolder
        The flight, with ``truth_dir`` always ``None``.
    config : MissionConfig
        The configuration after the survey's ``team.json``, the config file and the options.
    home : Home
        Geodetic position of the local frame's origin: the survey's own (geotagged images) or the
        configured one.
    start_xy_m, goal_xy_m : (2,) ndarray or None
        A start or goal the user gave, world metres; used when the marker or the goal circle is
        not seen.
    """

    survey: SurveyFolder
    config: MissionConfig
    home: Home
    start_xy_m: np.ndarray | None = None
    goal_xy_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.survey.truth_dir is not None:
            raise InputError("survey: the mission's inputs must not carry the truth (use without_truth)")

    @property
    def telemetry_sigma(self):
        """The stated telemetry errors as a :class:`heteronav.mapping.frames.TelemetrySigma`."""
        from heteronav.mapping.frames import TelemetrySigma

        s = self.config.sensors
        vals = [v if v is not None else d for v, d in
                zip((s.gps_sigma_m, s.altitude_sigma_m, s.attitude_sigma_deg), DEFAULT_SIGMAS)]
        return TelemetrySigma(*map(float, vals))


def resolve_config(survey: SurveyFolder, file_data: dict | None = None, options: dict | None = None,
                   base: MissionConfig | None = None) -> MissionConfig:
    """The mission config: ``base`` (defaults) < the survey's ``team.json`` < ``file_data`` (a
    parsed ``--config`` file) < ``options`` (nested dict of the command-line options)."""
    data: dict = team_overrides(survey.team) if survey.team else {}
    for layer in (file_data, options):
        if layer:
            data = deep_merge(data, layer)
    return (base or MissionConfig()).merged(data, "mission config")


def _xy_from(name: str, xy_m, latlon, home: Home) -> np.ndarray | None:
    from heteronav.geometry.geodesy import enu_from_geodetic

    if xy_m is not None and latlon is not None:
        raise InputError(f"--{name}-m and --{name}-latlon: give one of them, not both")
    if xy_m is not None:
        v = np.asarray(xy_m, float).reshape(-1)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise InputError(f"--{name}-m: expected X,Y in metres, got {xy_m!r}")
        return v
    if latlon is not None:
        v = np.asarray(latlon, float).reshape(-1)
        if v.shape != (2,) or not np.all(np.isfinite(v)) or not (-90 <= v[0] <= 90 and -180 <= v[1] <= 180):
            raise InputError(f"--{name}-latlon: expected LAT,LON in degrees, got {latlon!r}")
        enu = enu_from_geodetic(np.array([[v[0], v[1], home.height_m]]), home.llh())
        return enu[0, :2].astype(float)
    return None


def check_points(start_m=None, start_latlon=None, goal_m=None, goal_latlon=None) -> None:
    """Check the form of a given start and goal (before a long simulation); raises InputError."""
    home = MissionConfig().home.home()
    _xy_from("start", start_m, start_latlon, home)
    _xy_from("goal", goal_m, goal_latlon, home)


def mission_inputs(survey: SurveyFolder, config: MissionConfig, *, start_m=None, start_latlon=None, goal_m=None,
                   goal_latlon=None) -> MissionInputs:
    """The inputs of a mission on ``survey`` (its truth dropped), with an optional start and goal
    given in local metres or in latitude and longitude."""
    if survey.home_llh is not None:
        h = survey.home_llh
        home = Home(float(h[0]), float(h[1]), float(h[2]))
    else:
        home = config.home.home()
    start = _xy_from("start", start_m, start_latlon, home)
    goal = _xy_from("goal", goal_m, goal_latlon, home)
    return MissionInputs(without_truth(survey), config, home, start, goal)


def read_mission_inputs(survey_dir, config: MissionConfig | None = None, *, file_data: dict | None = None,
                        options: dict | None = None, camera_file=None, **points):
    """Read a survey folder into :class:`MissionInputs`; also return the folder's ``truth/`` (or
    ``None``), which only scoring may read."""
    sf = read_survey_folder(survey_dir, camera_file=camera_file)
    cfg = resolve_config(sf, file_data, options, config)
    return mission_inputs(sf, cfg, **points), sf.truth_dir


def replace_config(inputs: MissionInputs, **sections) -> MissionInputs:
    """The same inputs with some config sections replaced (``stitch=StitchSettings(...)``...)."""
    return dataclasses.replace(inputs, config=dataclasses.replace(inputs.config, **sections))


__all__ = ["DEFAULT_SIGMAS", "MissionInputs", "check_points", "mission_inputs", "read_mission_inputs", "replace_config",
           "resolve_config"]
