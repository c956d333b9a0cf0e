"""The mission, end to end: survey -> stitch -> terrain -> detect -> plan -> validate -> drive ->
land -> report.

:func:`run_mission` is the stage function behind ``heteronav mission``. Each step is a method of
:class:`Mission` that reads and writes typed fields of :class:`MissionState`; the stage runner
(:mod:`heteronav.mission.stages`) times every step, records failures with their message, and skips
only the steps that need a failed one, so the report always shows what succeeded.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.exchange import Home
from heteronav.progress import ProgressHook

#: Planners run for the comparison table, in report order.
COMPARED_PLANNERS = ("astar", "dijkstra", "thetastar", "visibility", "prm", "rrtstar", "dp", "image")
DEFAULT_PLANNER = "visibility"
DEFAULT_OUT = Path("out/mission")
#: Beyond its circumscribed radius, this much around the detected UGV is its own body, not an
#: obstacle, in the estimated map [m].
FOOTPRINT_MARGIN_M = 0.05
#: Seeds of the sampling planners in the comparison (they take ``rng``).
SAMPLING_SEED = 0


@dataclass(frozen=True)
class MissionConfig:
    """What ``heteronav mission`` runs.

    Parameters
    ----------
    scene : str
        Built-in scene name.
    seed : int, optional
        Scene and noise seed; default the scene's own.
    planner : str
        The planner whose path the UGV drives.
    compare : tuple of str
        Planners run for the comparison table.
    stitch_method : str
        ``pose``, ``features`` or ``hybrid``.
    ugv_speed_m_s : float, optional
        UGV cruise speed; default 0.3 m/s in the lab, 1 m/s outdoors.
    land : bool
        Fly the UAV back and land it on the UGV.
    home : Home
        Geodetic position of the world origin, for GeoJSON and QGroundControl exports.
    """

    scene: str = "lab"
    seed: int | None = None
    planner: str = DEFAULT_PLANNER
    compare: tuple[str, ...] = COMPARED_PLANNERS
    stitch_method: str = "hybrid"
    ugv_speed_m_s: float | None = None
    land: bool = True
    home: Home = field(default_factory=Home)


@dataclass
class PlanRow:
    """One planner's result on the estimated map, validated against the true hazards."""

    planner: str
    found: bool
    time_s: float
    length_m: float | None = None
    valid: bool = False
    hazard_cells_crossed: int | None = None
    min_clearance_m: float | None = None
    reason: str = ""
    xy_m: np.ndarray | None = None

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("xy_m")
        d["input"] = "terrain (estimated)" if self.planner != "image" else "mosaic + disparity"
        return d


@dataclass
class MissionState:
    """Everything the stages produce (typed; None until a stage fills it)."""

    scene: object = None
    camera: object = None
    shots: list = field(default_factory=list)
    telemetry: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    pairs: list = field(default_factory=list)
    mosaic: object = None
    disparity_preview: np.ndarray | None = None
    terrain: object = None
    terrain_eval: dict = field(default_factory=dict)
    start: object = None
    goal_xy: np.ndarray | None = None
    goal_radius_m: float | None = None
    plan_map: object = None
    plans: list[PlanRow] = field(default_factory=list)
    chosen: object = None
    ugv_trajectory: object = None
    ugv_run: object = None
    ugv_metrics: object = None
    reached_goal: bool | None = None
    landing: object = None
    ugv_pre_rotation: np.ndarray | None = None
    start_frame: str = ""


class Mission:
    """One run of the mission pipeline: build with a config, then :meth:`run`."""

    def __init__(self, config: MissionConfig, progress: ProgressHook | None = None):
        from heteronav.planning import PLANNERS
        from heteronav.sim.scenes import BUILTIN_SCENES

        if config.scene not in BUILTIN_SCENES:
            raise InputError(f"--scene: unknown scene {config.scene!r}; choose one of {', '.join(BUILTIN_SCENES)}")
        for name in (config.planner, *config.compare):
            if name not in PLANNERS:
                raise InputError(f"--planner: expected one of {', '.join(PLANNERS)}, got {name!r}")
        if config.stitch_method not in ("pose", "features", "hybrid"):
            raise InputError(f"--stitch: expected pose, features or hybrid, got {config.stitch_method!r}")
        seed = config.seed
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise InputError(f"--seed: expected a non-negative integer, got {seed!r}")
        self.config = config
        self.progress = progress
        self.state = MissionState()

    # --- stages -----------------------------------------------------------------------------

    def survey(self) -> None:
        """Generate the scene, fly the survey: images, stereo pairs and noisy telemetry."""
        from heteronav.sim import load_scene
        from heteronav.sim.survey import noisy_telemetry, plan_survey, render_pairs, render_shots, scene_camera, stereo_pairs

        cfg, st = self.config, self.state
        st.scene = load_scene(cfg.scene, cfg.seed)
        gen = np.random.default_rng(st.scene.config.seed)
        st.camera = scene_camera(st.scene)
        st.shots = plan_survey(st.scene, st.camera, st.scene.config.survey, rng=gen)
        st.telemetry = noisy_telemetry(st.shots, st.scene.config.noise, rng=gen)
        st.frames = list(render_shots(st.scene, st.camera, st.shots, st.telemetry, rng=gen))
        pairs = stereo_pairs(st.shots, st.scene.config.survey)
        # the rig's left camera is the survey camera: without lens distortion its view is the shot
        reuse = None if np.any(st.camera.dist) else {f.shot.index: f.view for f in st.frames}
        st.pairs = list(render_pairs(st.scene, st.camera, st.shots, pairs, rng=gen, left_views=reuse))

    def stitch(self) -> None:
        """Stitch the shots into a north-up mosaic on the scene's grid."""
        from heteronav.mission.integration import stitch_survey

        self.state.mosaic = stitch_survey(self.state, self.config.stitch_method)

    def terrain(self) -> None:
        """Disparity of every stereo pair, then the fused elevation and its hazards."""
        from heteronav.mission.integration import terrain_from_pairs

        from heteronav.mapping.terrain_stage import evaluate_terrain_arrays

        st = self.state
        st.terrain, st.disparity_preview = terrain_from_pairs(st)
        truth = st.scene.truth
        ev = evaluate_terrain_arrays(st.terrain, st.scene.surface_m, truth.terrain.blocked, st.scene.grid,
                                     [o.to_dict() for o in truth.obstacles])
        st.terrain_eval = {k: v for k, v in ev.items() if not isinstance(v, list)}

    def detect(self) -> None:
        """The UGV from its marker in the survey frames, the goal circle on the mosaic (world metres).

        The marker sits on the UGV's roof, above the ground plane the mosaic is registered to, so on
        the mosaic it is blurred by parallax between overlapping frames. It is therefore found in
        the single frames, its pose recovered by ``solvePnP`` and mapped to the world through that
        frame's telemetry; the frame that sees it nearest its centre is used. The goal is painted on
        the ground, so the mosaic shows it sharply.
        """
        from heteronav.mission.integration import locate_ugv
        from heteronav.perception.markers import DetectionError, detect_goal, goal_on_map

        st = self.state
        st.start, st.start_frame = locate_ugv(st)
        grid = st.mosaic.grid
        radius_px = _goal_radius_range_px(st.scene.config.goal_radius_m, grid.resolution_m)
        try:
            circle = detect_goal(st.mosaic.image, radius_px)
        except DetectionError as exc:
            raise DetectionError(f"detect: on the mosaic, {exc}") from None
        st.goal_xy, st.goal_radius_m = goal_on_map(circle, grid)

    def plan(self) -> None:
        """Every compared planner on the estimated terrain map; keep the chosen one's path."""
        from heteronav.mission.integration import planning_map, run_planner

        st, cfg = self.state, self.config
        st.plan_map = planning_map(st)
        rows = []
        for name in dict.fromkeys((*cfg.compare, cfg.planner)):
            rows.append(run_planner(st, name, SAMPLING_SEED))
        st.plans = rows
        chosen = next(r for r in rows if r.planner == cfg.planner)
        if not chosen.found:
            raise InputError(f"plan: the chosen planner {cfg.planner!r} found no path ({chosen.reason})")
        st.chosen = chosen

    def validate(self) -> None:
        """Validate every path against the simulator's true hazards (independent checker)."""
        from heteronav.mission.integration import validate_rows

        validate_rows(self.state)

    def drive(self) -> None:
        """Time-parameterise the chosen path and drive it with the tracking controller (eq. 2.14)."""
        from heteronav.mission.integration import drive_path

        drive_path(self.state, self._ugv_speed())

    def land(self) -> None:
        """The UAV returns and lands on the UGV."""
        from heteronav.mission.integration import land_on_ugv

        self.state.landing = land_on_ugv(self.state)

    # --- running ----------------------------------------------------------------------------

    def _ugv_speed(self) -> float:
        if self.config.ugv_speed_m_s is not None:
            return float(self.config.ugv_speed_m_s)
        return 0.3 if self.state.scene.config.width_m < 5 else 1.0

    def stages(self):
        from heteronav.mission.stages import Stage

        s = [Stage("survey", self.survey), Stage("stitch", self.stitch, ("survey",)),
             Stage("terrain", self.terrain, ("survey",)), Stage("detect", self.detect, ("stitch",)),
             Stage("plan", self.plan, ("terrain", "detect")), Stage("validate", self.validate, ("plan",)),
             Stage("drive", self.drive, ("plan",))]
        if self.config.land:
            s.append(Stage("land", self.land, ("drive",)))
        return s

    def run(self):
        from heteronav.mission.stages import run_stages

        return run_stages(self.stages(), self.progress)


def _goal_radius_range_px(goal_radius_m: float, m_per_px: float) -> tuple[float, float]:
    """Search radii for the goal circle: the thesis's 10-40 px, widened to the scene's painted goal."""
    r = goal_radius_m / m_per_px
    return (max(min(10.0, 0.5 * r), 3.0), max(40.0, 1.3 * r))


@dataclass(frozen=True)
class MissionResult:
    """What :func:`run_mission` wrote."""

    out_dir: Path
    report: Path
    metrics: dict
    seconds: float


def run_mission(config: MissionConfig = MissionConfig(), out_dir=DEFAULT_OUT,
                progress: ProgressHook | None = None) -> MissionResult:
    """Run the mission and write the report and the exports into ``out_dir``.

    Files: ``report.html`` (self-contained), ``metrics.json``, ``path.geojson``, ``path.csv``,
    ``path.plan`` (QGroundControl), ``mosaic.png``, ``terrain.npz``, ``hazard.png``,
    ``survey/images/*.png`` and ``survey/telemetry.csv``. They are staged and moved into place at the
    end, so a crash leaves ``out_dir`` as it was.
    """
    from heteronav.io.atomic import atomic_dir, ensure_writable_dir
    from heteronav.mission.report import write_outputs

    mission = Mission(config, progress)  # checks the config before anything is created
    ensure_writable_dir(out_dir, "--out")
    t0 = time.perf_counter()
    records = mission.run()
    with atomic_dir(out_dir, "--out") as stage_dir:
        metrics = write_outputs(mission, records, stage_dir, time.perf_counter() - t0)
    return MissionResult(Path(out_dir), Path(out_dir) / "report.html", metrics, time.perf_counter() - t0)
