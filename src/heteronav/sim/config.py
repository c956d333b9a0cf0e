"""Typed, frozen scene configurations, loadable from YAML or TOML with strict keys.

Every length is in metres, every angle in degrees at this boundary (converted to radians inside).
An unknown key anywhere in a config file is an :class:`~heteronav.errors.InputError`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from heteronav.checks import in_range, positive, whole_number
from heteronav.errors import InputError
from heteronav.io.config_file import build_strict, deep_merge, read_config_file
from heteronav.mapping.terrain import HazardRules

Range = tuple[float, float]

#: Survey stereo modes: a rig camera beside every shot, consecutive rectified shots, or one camera.
STEREO_MODES = ("rig", "shots", "none")
#: Across-track flight plans (``SurveySpec.cross_track``): the lines' footprints cover the area
#: (``cover``), or a line more beyond each side so every point is in two lines (``beyond``);
#: ``auto`` is ``beyond`` for one camera (``stereo="none"``) and ``cover`` otherwise.
CROSS_TRACK_PLANS = ("auto", "cover", "beyond")


@dataclass(frozen=True)
class UGVSpec:
    """The ground robot: a box of real size with an ArUco marker (DICT_4X4_50) centred on its roof."""

    length_m: float = 0.30
    width_m: float = 0.25
    height_m: float = 0.12
    marker_id: int = 7
    marker_size_m: float = 0.16
    wheel_radius_m: float = 0.04
    track_width_m: float = 0.22


@dataclass(frozen=True)
class CameraSpec:
    """The UAV's nadir camera."""

    width_px: int = 960
    height_px: int = 720
    hfov_deg: float = 60.0
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    noise_sigma: float = 0.0  # sensor noise, grey levels (0-255)


def _hfov_from_diagonal(width_px: int, height_px: int, dfov_deg: float) -> float:
    """Horizontal field of view [deg] of a square-pixel pinhole with diagonal field of view ``dfov_deg``."""
    half = np.tan(np.deg2rad(dfov_deg) / 2) * width_px / np.hypot(width_px, height_px)
    return float(np.rad2deg(2 * np.arctan(half)))


#: Real-camera-like presets for ``heteronav survey --camera NAME``. The field of view a vendor states
#: is the **diagonal** one (DJI's convention for the Tello's 82.6 deg and the Phantom 4's 84 deg); the
#: horizontal one follows from the image's aspect ratio. Distortion is a mild barrel, of the size
#: published calibrations of such lenses report (k1 about -0.1 at these focal lengths).
CAMERA_PRESETS: dict[str, CameraSpec] = {
    # DJI/Ryze Tello: 960x720 video frames, 82.6 deg diagonal (70.3 deg horizontal)
    "tello": CameraSpec(960, 720, _hfov_from_diagonal(960, 720, 82.6), (-0.10, 0.05, 0.0, 0.0, 0.0)),
    # DJI Phantom-4-like: 3:2 sensor at a quarter of its 5472x3648 stills, 84 deg diagonal
    "dji": CameraSpec(1368, 912, _hfov_from_diagonal(1368, 912, 84.0), (-0.06, 0.02, 0.0, 0.0, 0.0)),
}


def camera_preset(name: str) -> CameraSpec:
    """The :data:`CAMERA_PRESETS` entry ``name`` (``tello`` or ``dji``).

    Raises
    ------
    InputError
        Naming ``camera`` for an unknown preset.
    """
    if name not in CAMERA_PRESETS:
        raise InputError(f"camera: expected one of {', '.join(sorted(CAMERA_PRESETS))}, got {name!r}")
    return CAMERA_PRESETS[name]


@dataclass(frozen=True)
class SurveySpec:
    """A lawnmower survey flight.

    ``stereo`` is ``"rig"`` (a fixed-baseline second camera beside every shot), ``"shots"``
    (consecutive shots rendered as rectified pairs; needs zero attitude jitter) or ``"none"`` (one
    camera: ordinary shots only, as a real single-camera drone takes them; depth then comes from
    motion stereo, :mod:`heteronav.mapping.motion_stereo`). With ``"none"`` the shots along a line
    are spaced by ``(1 - overlap)`` footprints even where the line is shorter than a footprint (at
    least three a line), so every shot has partners with a useful baseline, and one shot more at each
    end of a line. Across the track ``cross_track`` chooses between lines whose footprints just cover
    the area (``cover``) and a line more beyond each side (``beyond``: every point of the area in two
    lines at ``side_overlap`` >= 0.5, seen from both sides; ``auto``, the default, is ``beyond`` for ``stereo="none"``).
    """

    altitude_m: float = 1.75
    overlap: float = 0.8  # forward overlap, fraction of the footprint
    side_overlap: float = 0.7
    yaw_deg: float = 90.0  # heading; 90 = north, so images are north-up
    stereo: str = "rig"
    baseline_m: float = 0.06
    speed_m_s: float = 0.5
    attitude_jitter_deg: float = 0.0  # true attitude wobble of the airframe (not telemetry noise)
    margin_m: float = 0.0  # how far the flight lines stay inside the scene edge
    #: Across-track plan, one of :data:`CROSS_TRACK_PLANS` (see ``sim.survey.plan_survey``).
    cross_track: str = "auto"
    #: Fly only this part of the scene, (x0, x1, y0, y1) in world metres (None = the whole scene):
    #: a cheap crop of a large scene, e.g. the field, for tests and benchmarks.
    area_m: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class TelemetryNoise:
    """Noise of the telemetry record (the true pose is exact). Sigmas and constant biases."""

    gps_sigma_m: float = 0.02
    altitude_sigma_m: float = 0.01
    attitude_sigma_deg: float = 0.2
    bias_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bias_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MoversSpec:
    """What changes after the survey (issue 14; see :mod:`heteronav.sim.movers`): ``count`` moving
    obstacles (``vehicle_fraction`` of them vehicle-sized, the rest person-sized; ``motion`` one of
    "mixed", "constant", "waypoints", "random_walk"; ``edges`` "leave" or "reflect": what they do at
    the scene's edge) and ``unseen_boxes`` static boxes the UAV's map does not have. Sizes and speeds are full-scale and shrink with the scene's scale.

    ``speed``: "walking" (default: every mover, vehicle-sized or not, at a person's walking speed,
    the setting issue 14's targets name) or "kind" (each kind at its own speed: a vehicle at
    2.5 m/s full scale, 2.5 times the scene1 UGV's cruise; a stress setting)."""

    count: int = 0
    unseen_boxes: int = 0
    vehicle_fraction: float = 0.2
    motion: str = "mixed"
    edges: str = "leave"
    speed: str = "walking"


@dataclass(frozen=True)
class SceneConfig:
    """Everything needed to generate a scene deterministically from ``seed``."""

    name: str = "custom"
    seed: int = 0
    width_m: float = 2.5
    height_m: float = 2.5
    resolution_m: float = 2.5 / 1500
    texture: str = "grass"  # "grass" or "uniform"
    texture_scale_m: float = 0.006  # size of the finest texture detail [m]
    undulation_m: float = 0.01  # amplitude of gentle ground undulation
    undulation_wavelength_m: float = 1.0
    n_hills: int = 2
    hill_height_m: Range = (0.06, 0.12)
    hill_radius_m: Range = (0.10, 0.16)
    n_pits: int = 2
    pit_depth_m: Range = (0.06, 0.10)
    pit_radius_m: Range = (0.10, 0.15)
    n_boxes: int = 3
    box_size_m: Range = (0.12, 0.25)
    box_height_m: Range = (0.10, 0.25)
    n_walls: int = 1
    wall_length_m: Range = (0.4, 0.7)
    wall_thickness_m: float = 0.04
    wall_height_m: float = 0.2
    goal_radius_m: float = 0.05
    min_start_goal_m: float = 1.7
    clearance_m: float = 0.35  # free space kept around UGV, goal and between obstacles
    ugv: UGVSpec = field(default_factory=UGVSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    survey: SurveySpec = field(default_factory=SurveySpec)
    noise: TelemetryNoise = field(default_factory=TelemetryNoise)
    hazard: HazardRules = field(default_factory=HazardRules)
    movers: MoversSpec = field(default_factory=MoversSpec)

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InputError(f"seed: expected an integer >= 0, got {self.seed!r}")
        for name in ("width_m", "height_m", "resolution_m", "texture_scale_m", "goal_radius_m"):
            positive(name, getattr(self, name))
        if self.texture not in ("grass", "uniform"):
            raise InputError(f"texture: expected 'grass' or 'uniform', got {self.texture!r}")
        in_range("survey.overlap", self.survey.overlap, 0.0, 1.0, low_open=True, high_open=True)
        in_range("survey.side_overlap", self.survey.side_overlap, 0.0, 1.0, low_open=True, high_open=True)
        positive("survey.altitude_m", self.survey.altitude_m)
        if self.survey.stereo not in STEREO_MODES:
            raise InputError(f"survey.stereo: expected 'rig', 'shots' or 'none', got {self.survey.stereo!r}")
        if self.survey.cross_track not in CROSS_TRACK_PLANS:
            raise InputError(f"survey.cross_track: expected 'auto', 'cover' or 'beyond', got {self.survey.cross_track!r}")
        if self.movers.count < 0 or self.movers.unseen_boxes < 0:
            raise InputError(f"movers: expected counts >= 0, got {self.movers.count}, {self.movers.unseen_boxes}")
        in_range("movers.vehicle_fraction", self.movers.vehicle_fraction, 0.0, 1.0)
        if self.movers.motion not in ("mixed", "constant", "waypoints", "random_walk"):
            raise InputError(f"movers.motion: expected mixed, constant, waypoints or random_walk, "
                             f"got {self.movers.motion!r}")
        if self.movers.edges not in ("leave", "reflect"):
            raise InputError(f"movers.edges: expected leave or reflect, got {self.movers.edges!r}")
        if self.movers.speed not in ("walking", "kind"):
            raise InputError(f"movers.speed: expected walking or kind, got {self.movers.speed!r}")
        for name in ("n_hills", "n_pits", "n_boxes", "n_walls"):
            if int(getattr(self, name)) < 0:
                raise InputError(f"{name}: expected a count >= 0, got {getattr(self, name)}")
        check_bounds(self)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the terrain grid."""
        return int(round(self.height_m / self.resolution_m)), int(round(self.width_m / self.resolution_m))

    def replace(self, **changes) -> "SceneConfig":
        """A copy with top-level fields replaced; nested ones by ``"survey.overlap"``-style keys."""
        top: dict = {}
        nested: dict[str, dict] = {}
        for key, value in changes.items():
            if "." in key:
                outer, inner = key.split(".", 1)
                nested.setdefault(outer, {})[inner] = value
            else:
                top[key] = value
        for outer, inner in nested.items():
            current = getattr(self, outer)
            try:
                top[outer] = dataclasses.replace(current, **inner)
            except TypeError as exc:
                raise InputError(f"{outer}: {exc}") from None
        return dataclasses.replace(self, **top)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: Bounds that keep a scene's generation finite and its grid in memory.
MAX_OBSTACLES = 200  # per kind (hills, pits, boxes, walls)
MAX_GRID_CELLS = 25_000_000  # terrain grid rows x cols
MAX_IMAGE_SIDE_PX = 20_000


def check_bounds(cfg: "SceneConfig") -> None:
    """Check every count, length, range and size of a scene config (called by ``SceneConfig``).

    Counts are whole numbers in [0, ``MAX_OBSTACLES``]; lengths, heights and radii finite and > 0
    (margins and sigmas >= 0); each ``(low, high)`` range finite with 0 < low <= high; the terrain
    grid at most ``MAX_GRID_CELLS`` cells; the camera at most ``MAX_IMAGE_SIDE_PX`` a side.

    Raises
    ------
    InputError
        Naming the field, e.g. ``n_hills: expected a whole number in [0, 200], got 1000000000``.
    """
    for name in ("n_hills", "n_pits", "n_boxes", "n_walls"):
        whole_number(name, getattr(cfg, name), 0, MAX_OBSTACLES)
    for name in ("hill_height_m", "hill_radius_m", "pit_depth_m", "pit_radius_m", "box_size_m", "box_height_m",
                 "wall_length_m"):
        r = getattr(cfg, name)
        if len(r) != 2 or not all(np.isfinite(r)) or not 0 < r[0] <= r[1]:
            raise InputError(f"{name}: expected finite (low, high) with 0 < low <= high, got {r!r}")
    for name in ("wall_thickness_m", "wall_height_m", "undulation_wavelength_m"):
        positive(name, getattr(cfg, name))
    for name in ("undulation_m", "min_start_goal_m", "clearance_m"):
        in_range(name, getattr(cfg, name), 0.0)
    rows, cols = (cfg.height_m / cfg.resolution_m, cfg.width_m / cfg.resolution_m)
    if not rows * cols <= MAX_GRID_CELLS:
        raise InputError(f"resolution_m: {cfg.resolution_m:g} m over {cfg.width_m:g} x {cfg.height_m:g} m gives "
                         f"{rows * cols:.3g} cells, over the limit of {MAX_GRID_CELLS}")
    if round(rows) < 2 or round(cols) < 2:
        raise InputError(f"resolution_m: {cfg.resolution_m:g} m leaves fewer than 2 x 2 cells on a "
                         f"{cfg.width_m:g} x {cfg.height_m:g} m scene")
    u = cfg.ugv
    for name in ("length_m", "width_m", "height_m", "marker_size_m", "wheel_radius_m", "track_width_m"):
        positive(f"ugv.{name}", getattr(u, name))
    whole_number("ugv.marker_id", u.marker_id, 0, 49)  # DICT_4X4_50
    c = cfg.camera
    whole_number("camera.width_px", c.width_px, 2, MAX_IMAGE_SIDE_PX)
    whole_number("camera.height_px", c.height_px, 2, MAX_IMAGE_SIDE_PX)
    in_range("camera.hfov_deg", c.hfov_deg, 0.0, 179.0, low_open=True)
    in_range("camera.noise_sigma", c.noise_sigma, 0.0, 255.0)
    if not all(np.isfinite(c.dist)):
        raise InputError(f"camera.dist: expected finite coefficients, got {c.dist!r}")
    s = cfg.survey
    for name in ("baseline_m", "speed_m_s"):
        positive(f"survey.{name}", getattr(s, name))
    for name in ("attitude_jitter_deg", "margin_m"):
        in_range(f"survey.{name}", getattr(s, name), 0.0)
    in_range("survey.yaw_deg", s.yaw_deg)
    if s.area_m is not None:
        a = tuple(s.area_m)
        if len(a) != 4 or not all(np.isfinite(a)) or not (a[0] < a[1] and a[2] < a[3]):
            raise InputError(f"survey.area_m: expected finite (x0, x1, y0, y1) with x0 < x1 and y0 < y1, got {s.area_m!r}")
        if a[1] <= 0 or a[3] <= 0 or a[0] >= cfg.width_m or a[2] >= cfg.height_m:
            raise InputError(f"survey.area_m: {s.area_m!r} does not overlap the {cfg.width_m:g} x {cfg.height_m:g} m scene")
    n = cfg.noise
    for name in ("gps_sigma_m", "altitude_sigma_m", "attitude_sigma_deg"):
        in_range(f"noise.{name}", getattr(n, name), 0.0)
    if not all(np.isfinite(n.bias_xyz_m)) or not all(np.isfinite(n.bias_rpy_deg)):
        raise InputError("noise.bias_xyz_m / bias_rpy_deg: expected finite numbers")


def _build(cls, data: dict, where: str):
    return build_strict(cls, data, where, "scene config")


def config_from_dict(data: dict, base: SceneConfig | None = None) -> SceneConfig:
    """Build a :class:`SceneConfig` from a plain dict; keys not given keep ``base``'s values."""
    if base is not None:
        merged = deep_merge(base.to_dict(), data)
    else:
        merged = data
    return _build(SceneConfig, merged, "")


def load_config(path) -> SceneConfig:
    """Load a scene config from a ``.yaml``/``.yml`` or ``.toml`` file (strict keys)."""
    return config_from_dict(read_config_file(path, "config"))
