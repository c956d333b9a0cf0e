"""Scoring a mission against the simulator's truth: ``score(outputs, truth) -> MissionMetrics``.

Run only when truth exists (a simulated survey folder's ``truth/``). Nothing here feeds back into
the pipeline: the paths were chosen, the UGV driven and the UAV landed before scoring starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from heteronav.errors import InputError


@dataclass(frozen=True)
class MissionTruth:
    """The truth of a simulated survey, read from its ``truth/`` folder.

    Attributes
    ----------
    grid : GridSpec
    surface, elevation : (H, W) ndarray
        Visible surface (UGV included) and ground [m].
    hazard : (H, W) bool ndarray
    ugv_xy_m : (2,) ndarray
    ugv_yaw_rad : float
    goal_xy_m : (2,) ndarray
    goal_radius_m : float
    obstacles : list of dict
        As in ``scene.json``.
    """

    grid: object
    surface: np.ndarray
    elevation: np.ndarray
    hazard: np.ndarray
    ugv_xy_m: np.ndarray
    ugv_yaw_rad: float
    goal_xy_m: np.ndarray
    goal_radius_m: float
    obstacles: list = field(default_factory=list)


def load_mission_truth(truth_dir) -> MissionTruth:
    """Read ``truth/`` (scene.json, surface.npy, elevation.npy, hazard.png); each broken part is an
    :class:`InputError` naming the file."""
    from heteronav.mapping.stitch_stage import load_truth

    t = load_truth(Path(truth_dir))
    try:
        u, g = t.info["ugv"], t.info["goal"]
        truth = MissionTruth(t.grid, t.surface, t.elevation, t.hazard, np.array([float(u["x_m"]), float(u["y_m"])]),
                             float(np.deg2rad(float(u["yaw_deg"]))), np.array([float(g["x_m"]), float(g["y_m"])]),
                             float(g["radius_m"]), list(t.info.get("obstacles", [])))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"truth/scene.json: lacks the UGV or goal ({type(exc).__name__}: {exc})") from None
    for name in ("surface", "elevation", "hazard"):
        if getattr(truth, name).shape != t.grid.shape:
            raise InputError(f"truth/{name}: shape {getattr(truth, name).shape} does not match the grid {t.grid.shape}")
    return truth


@dataclass(frozen=True)
class MissionMetrics:
    """The mission scored against the truth (JSON-ready dicts; ``None`` where not scorable).

    ``paths`` maps each planner to its ``valid``, ``hazard_cells_crossed`` and ``min_clearance_m``
    against the true hazards at the UGV's radius (the independent checker); ``ugv`` holds the drive's
    tracking errors against the *true* track, and ``reached_goal`` against the true goal.
    """

    paths: dict
    detection: dict | None
    terrain: dict | None
    ugv: dict | None


def score(outputs, truth: MissionTruth, robot_radius_m: float, world=None) -> MissionMetrics:
    """Score ``outputs`` against ``truth``; ``world`` (the simulated robots) gives the true UGV track."""
    from heteronav.planning import Validator

    slope = _slope(truth.elevation, truth.grid.resolution_m)
    v = Validator(np.asarray(truth.hazard, bool), truth.grid.resolution_m, robot_radius_m, truth.elevation, slope)
    paths = {}
    for row in outputs.plans:
        if row.found:
            res = v.check(truth.grid.world_to_cell(row.xy_m))
            paths[row.planner] = {"valid": bool(res.valid), "hazard_cells_crossed": int(res.hazard_cells_crossed),
                                  "min_clearance_m": float(res.min_clearance_m)}
    det = None
    d = outputs.detections
    if d is not None:
        det = {"start_error_m": float(np.hypot(*(d.start_xy_m - truth.ugv_xy_m))),
               "start_heading_error_deg": (float(np.rad2deg(abs(np.angle(np.exp(1j * (d.start_yaw_rad - truth.ugv_yaw_rad))))))
                                           if d.start_yaw_known else None),
               "goal_error_m": float(np.hypot(*(d.goal_xy_m - truth.goal_xy_m))),
               "start_source": d.start_source, "goal_source": d.goal_source}
    terr = None
    if outputs.terrain is not None and outputs.terrain_source in ("rig stereo", "motion stereo"):
        from heteronav.mapping.terrain_stage import evaluate_terrain_arrays

        # the UGV's own disc is left out of the hazard scores, as `terrain --eval` does (its radius: robot_radius_m)
        ugv = {"x_m": float(truth.ugv_xy_m[0]), "y_m": float(truth.ugv_xy_m[1]), "length_m": 2 * robot_radius_m,
               "width_m": 0.0}
        ev = evaluate_terrain_arrays(outputs.terrain, np.asarray(truth.surface, np.float32), truth.hazard, truth.grid,
                                     truth.obstacles, ugv=ugv)
        terr = {k: val for k, val in ev.items() if not isinstance(val, list)}
    ugv = None
    if outputs.drive is not None and world is not None:
        ugv = _score_drive(outputs, truth, world)
    return MissionMetrics(paths, det, terr, ugv)


def _slope(z: np.ndarray, res: float) -> np.ndarray:
    """(H, W) slope [rad] of ``z`` [m] (NaN as 0), in ``z``'s float dtype, with the temporaries
    reused in place (a field-size truth's gradients are map-sized arrays each)."""
    zz = np.where(np.isfinite(z), z, 0.0)
    gy, gx = np.gradient(zz, res)
    del zz
    out = np.hypot(gx, gy, out=gx)
    del gy
    return np.arctan(out, out=out)


def _score_drive(outputs, truth: MissionTruth, world) -> dict:
    from heteronav.vehicles.ugv_sim import RunStatus, UgvRun, tracking_metrics

    t, pose = world.truth_track()
    rec = outputs.drive
    k = rec.pre_rotation_steps
    run = UgvRun(t[k:] - t[k], pose[k:], np.zeros((len(t) - k, 2)), RunStatus.DIVERGED if rec.status == "diverged"
                 else RunStatus.OK)
    m = tracking_metrics(run, rec.trajectory)
    est = outputs.drive_metrics
    err = np.hypot(*(rec.estimated_pose[:, :2] - pose[: len(rec.estimated_pose), :2]).T)
    return {**m.as_dict(), "reached_goal": bool(np.hypot(*(pose[-1, :2] - truth.goal_xy_m)) <= truth.goal_radius_m),
            "estimated": None if est is None else {**est.as_dict(), "reached_goal": outputs.reached_goal_estimated},
            "pose_estimate_error_rms_m": float(np.sqrt(np.mean(err ** 2))),
            "pose_estimate_error_max_m": float(err.max()),
            "duration_s": float(t[-1])}


__all__ = ["MissionMetrics", "MissionTruth", "load_mission_truth", "score"]
