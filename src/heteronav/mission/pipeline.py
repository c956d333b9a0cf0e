"""The mission pipeline: :class:`MissionInputs` in, a frozen :class:`MissionOutputs` out.

    stitch -> terrain -> detect -> plan -> drive -> land

:func:`run_pipeline` never receives the simulator's truth: scoring against it is a separate step
(:func:`heteronav.mission.scoring.score`). The drive and the landing act through a *world* (the
robots: :mod:`heteronav.mission.world`); without one they are skipped with the reason. The stage
runner (:mod:`heteronav.mission.stages`) times every step, records a failure with its message, and
skips only the steps that need a failed one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from heteronav.mission.inputs import MissionInputs
from heteronav.progress import ProgressHook


@dataclass(frozen=True)
class MissionOutputs:
    """Everything the pipeline produced (``None`` where a step failed or was skipped).

    Attributes
    ----------
    records : tuple of StageRecord
        How each step went (status, seconds, message).
    mosaic : Mosaic
    terrain : TerrainMap
        The estimated terrain map, or the mosaic's coverage map when the survey has no depth source.
    terrain_source : str
        ``"rig stereo"`` or ``"mosaic coverage (no depth)"``.
    disparity_preview : (H, W) ndarray
        One pair's disparity, for the report.
    detections : Detections
    plan_map : GridMap
    plans : tuple of PlanRow
    chosen : PlanRow
    speed_m_s : float
    drive : DriveRecord
        The drive as observed (estimated poses).
    drive_metrics : TrackingMetrics
        Tracking errors of the estimated poses against the path.
    reached_goal_estimated : bool
    landing : LandingResult
    exports : dict
        ``path.geojson`` (dict), ``path.csv`` (str), ``path.plan`` (dict) of the chosen path.
    dynamic : tuple (DriveResult, DriveWorld) or None
        The drive among movers and unseen boxes (``drive.movers`` > 0; docs/dynamic.md).
    """

    records: tuple
    mosaic: object = None
    terrain: object = None
    terrain_source: str = ""
    disparity_preview: np.ndarray | None = None
    detections: object = None
    plan_map: object = None
    plans: tuple = ()
    chosen: object = None
    speed_m_s: float | None = None
    drive: object = None
    drive_metrics: object = None
    reached_goal_estimated: bool | None = None
    landing: object = None
    exports: dict = field(default_factory=dict)
    dynamic: object = None

    def stage_status(self, name: str) -> str:
        return next((r.status for r in self.records if r.name == name), "absent")


class _Work:
    """The products so far, while the steps run."""

    def __init__(self) -> None:
        self.__dict__.update({k: None for k in ("mosaic", "terrain", "disparity_preview", "detections", "plan_map",
                                                 "chosen", "speed_m_s", "drive", "drive_metrics",
                                                 "reached_goal_estimated", "landing", "dynamic")})
        self.terrain_source = ""
        self.plans: list = []
        self.exports: dict = {}


def run_pipeline(inputs: MissionInputs, world=None, progress: ProgressHook | None = None) -> MissionOutputs:
    """Run every step on ``inputs``; the drive and the landing through ``world`` when given."""
    from heteronav.mission import steps
    from heteronav.mission.stages import Stage, run_stages

    w = _Work()
    cfg = inputs.config

    def stitch() -> None:
        w.mosaic = steps.stitch_step(inputs)

    def terrain() -> None:
        w.terrain, w.disparity_preview = steps.terrain_step(inputs)
        w.terrain_source = steps.terrain_source_name(inputs)

    def detect() -> None:
        w.detections = steps.detect_step(inputs, w.mosaic)

    def plan() -> None:
        tmap, source = w.terrain, w.terrain_source
        if tmap is None:
            tmap, source = steps.coverage_map(inputs, w.mosaic), "mosaic coverage (no depth)"
            w.terrain, w.terrain_source = tmap, source
        w.plan_map, w.plans, w.chosen = steps.plan_step(inputs, tmap, w.mosaic, w.detections, source)
        w.exports = exports_of(w.chosen, inputs, steps.ugv_speed_m_s(inputs, steps.survey_extent(inputs)))

    def drive() -> None:
        if world is None:
            raise steps.StepSkipped("drive: no UGV to drive (no simulated world behind the survey and no --ugv link)")
        w.speed_m_s = steps.ugv_speed_m_s(inputs, steps.survey_extent(inputs))
        if hasattr(world, "drive_path"):  # a rover that drives the path itself (heteronav.links.mission_world)
            w.drive = world.drive_path(w.chosen.xy_m, w.speed_m_s, inputs.home)
        else:
            link = world.ugv_link(cfg.drive, uav_height_m(inputs))
            w.drive = steps.drive_step(inputs, link, w.chosen.xy_m, w.detections, w.speed_m_s)
        w.drive_metrics = steps.estimated_tracking(w.drive)
        goal = w.detections.goal_xy_m
        w.reached_goal_estimated = bool(np.hypot(*(w.drive.estimated_pose[-1, :2] - goal)) <= w.detections.goal_radius_m)
        if w.drive.status != "ok" or w.drive_metrics.status.value != "ok":
            from heteronav.errors import InputError

            status = w.drive.status if w.drive.status != "ok" else w.drive_metrics.status.value
            raise InputError(f"drive: the UGV did not complete the path ({status}, "
                             f"{100 * w.drive_metrics.progress_fraction:.0f} % of it, estimated)")

    def land() -> None:
        from heteronav.mission.landing import LandingConfig

        lc = LandingConfig().scaled_to_marker(inputs.config.ugv.marker_size_m)  # the field's marker is 3x the lab's
        d = w.detections
        z0 = steps.ground_height_m(w.terrain if w.terrain_source == "rig stereo" else None, d.start_xy_m)
        start = np.array([d.start_xy_m[0], d.start_xy_m[1], lc.fsm.search_height_m + z0])
        # the UAV arrives over the start as the UGV, turned toward its path, starts to track it
        w.landing = world.land(start, rng=cfg.seed, config=lc, from_index=w.drive.pre_rotation_steps)

    def dynamic() -> None:
        if world is None or not hasattr(world, "dynamic_drive"):
            raise steps.StepSkipped("dynamic: no simulated world to put movers in")
        speed = steps.ugv_speed_m_s(inputs, steps.survey_extent(inputs))
        # the mission's own map (stereo terrain or the mosaic's coverage), never the scene's true one
        w.dynamic = world.dynamic_drive(w.terrain, cfg.drive, speed, progress, goal_xy=w.detections.goal_xy_m,
                                        goal_radius_m=w.detections.goal_radius_m,
                                        estimator=steps.pose_estimator(inputs, w.detections),
                                        uav_height_m=uav_height_m(inputs))

    stages = [Stage("stitch", stitch), Stage("terrain", terrain), Stage("detect", detect, ("stitch",)),
              Stage("plan", plan, ("stitch", "detect")), Stage("drive", drive, ("plan",))]
    if cfg.drive.movers > 0:
        stages.append(Stage("dynamic", dynamic, ("plan",)))
    if cfg.landing.enabled:
        stages.append(Stage("land", land, ("drive",)))
    records = run_stages(stages, progress)
    return MissionOutputs(tuple(records), w.mosaic, w.terrain, w.terrain_source, w.disparity_preview, w.detections,
                          w.plan_map, tuple(w.plans), w.chosen, w.speed_m_s, w.drive, w.drive_metrics,
                          w.reached_goal_estimated, w.landing, w.exports, w.dynamic)


def uav_height_m(inputs: MissionInputs) -> float:
    """The UAV's height over the area while the UGV drives: configured, else the survey's median."""
    h = inputs.config.drive.uav_height_m
    return float(h) if h is not None else float(np.median([r.z_m for r in inputs.survey.telemetry]))


def exports_of(chosen, inputs: MissionInputs, speed_m_s: float) -> dict:
    """The chosen path as GeoJSON, CSV and a QGroundControl plan, in the inputs' geodetic home."""
    from heteronav.io.exchange import path_csv, path_geojson, qgc_plan

    home = inputs.home
    props = {"planner": chosen.planner, "length_m": chosen.length_m}
    return {"path.geojson": path_geojson(chosen.xy_m, home, props), "path.csv": path_csv(chosen.xy_m, home),
            "path.plan": qgc_plan(chosen.xy_m, home, speed_m_s=speed_m_s)}


__all__ = ["MissionOutputs", "exports_of", "run_pipeline", "uav_height_m"]
