"""The mission's configuration: one frozen, nested value, loadable from strict TOML or YAML.

Sections (every key optional in a file; an unknown key is an error naming its dotted path):

==========  =======================================================================================
``stitch``   method and mosaic cell size
``terrain``  terrain cell size and the stereo search range
``planning`` the driven planner, the compared planners, the safety margin
``drive``    UGV speed and control rate; the sensors the UGV's pose estimate fuses (marker fixes
             from the UAV's camera, wheel odometry), as stated by the user
``landing``  whether the UAV lands on the UGV at the end
``sensors``  the stated 1-sigma errors of the UAV's telemetry (GPS, altitude, attitude)
``ugv``      the UGV's body and its ArUco marker
``goal``     the goal's painted disc
``hazard``   the hazard rules (max slope, step, pit depth)
``home``     the geodetic position of the local frame's origin
==========  =======================================================================================

Precedence, lowest first: the built-in defaults, the survey folder's ``team.json`` (what the team
states about its robots and sensors: ``sensors``, ``ugv``, ``goal``, ``hazard``, ``home``), the
``--config`` file, and the command-line options.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.io.config_file import build_strict, deep_merge, read_config_file, to_plain, toml_text

#: Planners run for the comparison table, in report order.
COMPARED_PLANNERS = ("astar", "dijkstra", "thetastar", "visibility", "prm", "rrtstar", "dp", "image")
DEFAULT_PLANNER = "visibility"
STITCH_METHODS = ("pose", "features", "hybrid")
#: The sections a survey's ``team.json`` may state.
TEAM_SECTIONS = ("sensors", "ugv", "goal", "hazard", "home")
#: Statements of ``team.json`` that are no config section: read where they are used (``ground_level``:
#: :func:`heteronav.io.survey_folder.stated_level_ground`, the single camera's level-ground prior;
#: ``gcp_sigma_m``: :func:`heteronav.io.gcp.stated_gcp_sigma`, the ground control's survey error).
TEAM_STATEMENTS = ("ground_level", "gcp_sigma_m")


@dataclass(frozen=True)
class StitchSettings:
    """``method``: pose, features or hybrid; ``mosaic_cell_gsd``: mosaic pixels in ground sampling
    distances of the survey."""

    method: str = "hybrid"
    mosaic_cell_gsd: float = 1.5

    def __post_init__(self) -> None:
        if self.method not in STITCH_METHODS:
            raise InputError(f"stitch.method: expected pose, features or hybrid, got {self.method!r}")
        in_range("stitch.mosaic_cell_gsd", self.mosaic_cell_gsd, 0.25, 20.0)


#: Depth sources of the mission's terrain step (``terrain.source``).
TERRAIN_SOURCES = ("auto", "rig", "motion", "none")


@dataclass(frozen=True)
class TerrainSettings:
    """``cell_gsd``: terrain cells in ground sampling distances (several stereo points per cell from
    every pair); ``max_relief_fraction``: the stereo search covers terrain up to this fraction of
    the camera's height above the datum; ``source``: ``rig`` (the survey's rig pairs), ``motion``
    (motion stereo on the single shots, :func:`heteronav.mapping.motion_stereo.terrain_from_shots`),
    ``none``, or ``auto`` (rig pairs when the survey has them, else motion stereo on a heteronav
    folder, whose ``camera.json`` carries the lens model; geotagged JPEGs stay without depth)."""

    cell_gsd: float = 4.0
    max_relief_fraction: float = 0.4
    source: str = "auto"

    def __post_init__(self) -> None:
        in_range("terrain.cell_gsd", self.cell_gsd, 0.5, 50.0)
        in_range("terrain.max_relief_fraction", self.max_relief_fraction, 0.01, 0.9)
        if self.source not in TERRAIN_SOURCES:
            raise InputError(f"terrain.source: expected one of {', '.join(TERRAIN_SOURCES)}, got {self.source!r}")


@dataclass(frozen=True)
class PlanningSettings:
    """The driven planner, the compared ones, and the safety margins.

    ``margin_cells``: extra clearance beyond the UGV's radius, in terrain cells (the estimated map's
    edge error); ``footprint_margin_m``: beyond its circumscribed radius, this much around the
    detected UGV is its own body, not an obstacle; ``sampling_seed``: seed of PRM and RRT*.
    """

    planner: str = DEFAULT_PLANNER
    compare: tuple[str, ...] = COMPARED_PLANNERS
    margin_cells: float = 3.0
    footprint_margin_m: float = 0.05
    sampling_seed: int = 0

    def __post_init__(self) -> None:
        from heteronav.planning import PLANNERS

        for name in (self.planner, *self.compare):
            if name not in PLANNERS:
                raise InputError(f"--planner: expected one of {', '.join(PLANNERS)}, got {name!r}")
        in_range("planning.margin_cells", self.margin_cells, 0.0, 100.0)
        in_range("planning.footprint_margin_m", self.footprint_margin_m, 0.0, 10.0)
        if self.sampling_seed < 0:
            raise InputError(f"planning.sampling_seed: expected a non-negative integer, got {self.sampling_seed}")


@dataclass(frozen=True)
class DriveSettings:
    """The UGV's drive and the stated errors of the sensors its pose estimate fuses.

    ``speed_m_s``: cruise speed (default 0.3 m/s at lab scale, 1 m/s outdoors); ``rate_hz``: control
    rate. Marker fixes: the UAV's camera sees the UGV's marker at ``marker_rate_hz``, each fix
    arriving ``marker_latency_s`` after capture, a share ``marker_dropout`` of frames lost; position
    error ``marker_sigma_fraction`` x the camera's height above the UGV (1-sigma per axis), heading
    error ``marker_yaw_sigma_deg``. Wheel odometry: speed scale error ``odometry_scale_sigma``
    (1-sigma, constant over a run), yaw-rate scale error ``odometry_yaw_scale_sigma``, and white
    noise ``odometry_speed_noise_m_s`` / ``odometry_yaw_rate_noise_deg_s`` per sample.
    ``movers`` > 0 adds the *dynamic* step (issue 14, docs/dynamic.md): that many movers and
    ``unseen_boxes`` boxes the survey missed, driven through with the depth sensor, the local
    costmap, D* Lite and the DWA. ``lateral_gain_per_m2``: the tracking law's gain on the lateral
    error (eq. 2.14 with a gain ``ky``, :mod:`heteronav.vehicles.ugv_control`); default the gain
    that critically damps the lateral error at the cruise speed (1 is the thesis's law).
    """

    speed_m_s: float | None = None
    rate_hz: float = 50.0
    marker_rate_hz: float = 15.0
    marker_latency_s: float = 0.1
    marker_dropout: float = 0.1
    marker_sigma_fraction: float = 0.004
    marker_yaw_sigma_deg: float = 2.0
    odometry_scale_sigma: float = 0.03
    odometry_yaw_scale_sigma: float = 0.05
    odometry_speed_noise_m_s: float = 0.01
    odometry_yaw_rate_noise_deg_s: float = 2.0
    uav_height_m: float | None = None
    movers: int = 0
    unseen_boxes: int = 2
    lateral_gain_per_m2: float | None = None

    def __post_init__(self) -> None:
        if self.lateral_gain_per_m2 is not None:
            in_range("drive.lateral_gain_per_m2", self.lateral_gain_per_m2, 1e-3, 1e4)
        if self.speed_m_s is not None:
            in_range("drive.speed_m_s", self.speed_m_s, 0.01, 5.0)
        in_range("drive.movers", self.movers, 0, 50)
        in_range("drive.unseen_boxes", self.unseen_boxes, 0, 20)
        in_range("drive.rate_hz", self.rate_hz, 5.0, 1000.0)
        in_range("drive.marker_rate_hz", self.marker_rate_hz, 0.1, 120.0)
        in_range("drive.marker_latency_s", self.marker_latency_s, 0.0, 2.0)
        in_range("drive.marker_dropout", self.marker_dropout, 0.0, 0.99)
        in_range("drive.marker_sigma_fraction", self.marker_sigma_fraction, 0.0, 0.2)
        in_range("drive.marker_yaw_sigma_deg", self.marker_yaw_sigma_deg, 0.0, 45.0)
        in_range("drive.odometry_scale_sigma", self.odometry_scale_sigma, 0.0, 0.5)
        in_range("drive.odometry_yaw_scale_sigma", self.odometry_yaw_scale_sigma, 0.0, 0.5)
        in_range("drive.odometry_speed_noise_m_s", self.odometry_speed_noise_m_s, 0.0, 1.0)
        in_range("drive.odometry_yaw_rate_noise_deg_s", self.odometry_yaw_rate_noise_deg_s, 0.0, 90.0)
        if self.uav_height_m is not None:
            positive("drive.uav_height_m", self.uav_height_m)


@dataclass(frozen=True)
class LandingSettings:
    enabled: bool = True


@dataclass(frozen=True)
class SensorSigmas:
    """Stated 1-sigma errors of the UAV's telemetry; ``None``: the survey's ``team.json``, else the
    consumer GNSS + IMU defaults (3 m, 2 m, 3 deg)."""

    gps_sigma_m: float | None = None
    altitude_sigma_m: float | None = None
    attitude_sigma_deg: float | None = None

    def __post_init__(self) -> None:
        for name in ("gps_sigma_m", "altitude_sigma_m", "attitude_sigma_deg"):
            v = getattr(self, name)
            if v is not None:
                in_range(f"sensors.{name}", v, 0.0, 1000.0)


@dataclass(frozen=True)
class UgvSettings:
    """The UGV's body [m] and the ArUco marker on its roof (dictionary, id, side [m])."""

    length_m: float = 0.30
    width_m: float = 0.25
    height_m: float = 0.12
    marker_dictionary: str = "DICT_4X4_50"
    marker_id: int = 7
    marker_size_m: float = 0.16

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "height_m", "marker_size_m"):
            in_range(f"ugv.{name}", getattr(self, name), 1e-3, 100.0)
        if not 0 <= self.marker_id < 1000:
            raise InputError(f"ugv.marker_id: expected an integer in [0, 1000), got {self.marker_id}")

    @property
    def radius_m(self) -> float:
        """Circumscribed radius: half the footprint's diagonal [m]."""
        return float((self.length_m ** 2 + self.width_m ** 2) ** 0.5 / 2)


@dataclass(frozen=True)
class GoalSettings:
    """The goal: a white disc in a red ring of radius ``radius_m`` painted on the ground."""

    radius_m: float = 0.08

    def __post_init__(self) -> None:
        in_range("goal.radius_m", self.radius_m, 1e-3, 100.0)


@dataclass(frozen=True)
class HazardSettings:
    """The hazard rules (see :class:`heteronav.mapping.terrain.HazardRules`)."""

    max_slope_deg: float = 20.0
    max_step_m: float = 0.03
    step_window_m: float = 0.05
    slope_window_m: float = 0.02
    pit_depth_m: float = 0.03
    slope_cost_weight: float = 2.0

    def rules(self):
        from heteronav.mapping.terrain import HazardRules

        return HazardRules(**dataclasses.asdict(self))


@dataclass(frozen=True)
class HomeSettings:
    """Geodetic position of the local frame's origin (for GeoJSON and QGroundControl exports)."""

    lat_deg: float = 41.0347606
    lon_deg: float = -83.3054654
    height_m: float = 283.8

    def home(self):
        from heteronav.io.exchange import Home

        return Home(self.lat_deg, self.lon_deg, self.height_m)


@dataclass(frozen=True)
class MissionConfig:
    """What ``heteronav mission`` runs (see the module docstring for the sections)."""

    stitch: StitchSettings = field(default_factory=StitchSettings)
    terrain: TerrainSettings = field(default_factory=TerrainSettings)
    planning: PlanningSettings = field(default_factory=PlanningSettings)
    drive: DriveSettings = field(default_factory=DriveSettings)
    landing: LandingSettings = field(default_factory=LandingSettings)
    sensors: SensorSigmas = field(default_factory=SensorSigmas)
    ugv: UgvSettings = field(default_factory=UgvSettings)
    goal: GoalSettings = field(default_factory=GoalSettings)
    hazard: HazardSettings = field(default_factory=HazardSettings)
    home: HomeSettings = field(default_factory=HomeSettings)
    seed: int = 0
    #: Processes of the stitch and terrain steps (``--workers``); 0: every core. The products do
    #: not depend on it.
    workers: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"--seed: expected a non-negative integer, got {self.seed!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 0:
            raise InputError(f"--workers: expected an integer >= 1 (or 0 in a config file: every core), "
                             f"got {self.workers!r}")

    def to_dict(self) -> dict:
        return to_plain(self)

    def merged(self, data: dict, what: str = "mission config") -> "MissionConfig":
        """This config with ``data``'s keys (a nested dict as in a config file) replacing its own."""
        return build_strict(MissionConfig, deep_merge(self.to_dict(), data), "", what)

    def to_toml(self) -> str:
        return ("# heteronav mission configuration (every key optional; unknown keys are errors)\n"
                + toml_text(self.to_dict()) + "\n")


def load_mission_config(path, base: MissionConfig | None = None) -> MissionConfig:
    """A :class:`MissionConfig` from a TOML or YAML file, over ``base`` (default: the defaults)."""
    return (base or MissionConfig()).merged(read_config_file(path, "--config"), "mission config")


def team_overrides(team: dict) -> dict:
    """The sections of a survey's ``team.json`` that configure the mission (unknown sections are an
    error naming the file)."""
    unknown = sorted(set(team) - set(TEAM_SECTIONS) - set(TEAM_STATEMENTS))
    if unknown:
        raise InputError(f"team.json: unknown section {unknown[0]!r} (known: {', '.join(TEAM_SECTIONS + TEAM_STATEMENTS)})")
    return {k: v for k, v in team.items() if k in TEAM_SECTIONS}


__all__ = ["COMPARED_PLANNERS", "DEFAULT_PLANNER", "DriveSettings", "GoalSettings", "HazardSettings", "HomeSettings",
           "LandingSettings", "MissionConfig", "PlanningSettings", "SensorSigmas", "StitchSettings", "TEAM_SECTIONS",
           "TerrainSettings", "UgvSettings", "load_mission_config", "team_overrides"]
