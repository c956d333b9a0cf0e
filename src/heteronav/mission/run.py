"""Running a mission and writing its report: on a built-in scene, or on a survey folder.

``heteronav mission --scene NAME`` simulates: it flies the scene's survey into ``OUT/survey`` (a
survey folder with ``truth/``), then runs exactly what ``heteronav mission --survey OUT/survey``
runs. The pipeline gets :class:`~heteronav.mission.inputs.MissionInputs` only; the truth is read
for scoring, and the simulated robots (:class:`~heteronav.mission.world.SimWorld`) are driven
through their sensors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from heteronav.errors import InputError
from heteronav.progress import ProgressHook

DEFAULT_OUT = Path("out/mission")


@dataclass(frozen=True)
class MissionResult:
    """What a mission run wrote: the folder, the report, the metrics and the time [s]."""

    out_dir: Path
    report: Path
    metrics: dict
    seconds: float
    outputs: object = None


def _check_seed(seed) -> None:
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise InputError(f"--seed: expected a non-negative integer, got {seed!r}")


def run_mission(scene: str = "lab", out_dir=DEFAULT_OUT, *, seed: int | None = None, file_data: dict | None = None,
                options: dict | None = None, start_m=None, start_latlon=None, goal_m=None, goal_latlon=None,
                progress: ProgressHook | None = None, world=None) -> MissionResult:
    """Simulate the built-in ``scene``'s survey into ``out_dir/survey`` and run the mission on it.

    Parameters
    ----------
    scene : str
        A built-in scene name (``heteronav scene list``).
    out_dir : path-like
    seed : int, optional
        Scene and noise seed (default: the scene's own); also the pipeline's seed.
    file_data, options : dict, optional
        A parsed ``--config`` file and the command-line options (nested like the config).
    start_m, start_latlon, goal_m, goal_latlon : (2,) array_like, optional
        A start or goal to use when the marker or the goal circle is not seen.
    progress : ProgressHook, optional
    world : object, optional
        Other robots to drive and land (e.g. :class:`heteronav.links.mission_world.MavlinkUgvWorld`);
        default the simulated ones of the scene.

    Returns
    -------
    MissionResult
    """
    from heteronav.io.atomic import atomic_dir, ensure_output_dir
    from heteronav.mission.config import MissionConfig
    from heteronav.mission.inputs import check_points
    from heteronav.mission.world import SimWorld, simulate_survey
    from heteronav.sim.scenes import BUILTIN_SCENES, scene_config

    if scene not in BUILTIN_SCENES:
        raise InputError(f"--scene: unknown scene {scene!r}; choose one of {', '.join(BUILTIN_SCENES)}")
    _check_seed(seed)
    the_seed = scene_config(scene, seed).seed
    opts = dict(options or {})
    opts.setdefault("seed", the_seed)
    MissionConfig().merged({k: v for k, v in opts.items()})  # the options are checked before any output
    if file_data:
        MissionConfig().merged(file_data, "--config")
    check_points(start_m=start_m, start_latlon=start_latlon, goal_m=goal_m, goal_latlon=goal_latlon)
    ensure_output_dir(out_dir, "--out")  # nothing is created before the work; a foreign folder is refused
    t0 = time.perf_counter()
    with atomic_dir(out_dir, "--out") as stage:
        t_s = time.perf_counter()
        simulate_survey(scene, seed, stage / "survey", progress=progress, workers=opts.get("workers"))
        survey_s = time.perf_counter() - t_s
        # the scene as the survey stored it (truth/world/): mapped, so the stages run without it in memory
        res = _run_on_folder(stage / "survey", stage, title=f"scene {scene}", file_data=file_data, options=opts,
                             world=world if world is not None else SimWorld.from_truth_dir(stage / "survey" / "truth",
                                                                                         rng=the_seed),
                             points=dict(start_m=start_m,
                             start_latlon=start_latlon, goal_m=goal_m, goal_latlon=goal_latlon),
                             progress=progress, t0=t0, extra_records=[("survey", survey_s)],
                             survey_label=str(Path(out_dir) / "survey"))
    return MissionResult(Path(out_dir), Path(out_dir) / "report.html", res[0], time.perf_counter() - t0, res[1])


def run_mission_on_survey(survey_dir, out_dir=DEFAULT_OUT, *, file_data: dict | None = None,
                          options: dict | None = None, camera_file=None, start_m=None, start_latlon=None,
                          goal_m=None, goal_latlon=None, world=None, progress: ProgressHook | None = None) -> MissionResult:
    """Run the mission on a survey folder (any layout of :mod:`heteronav.io.survey_folder`).

    With ``truth/`` in the folder the run is scored, and the simulated robots behind it are rebuilt
    from ``truth/scene.json`` to drive and land (unless ``world`` gives other robots). Without it,
    the report says what could not be scored; the drive and the landing need ``world``.
    The folder is read and checked before any output is written.
    """
    from heteronav.io.atomic import atomic_dir, ensure_output_dir
    from heteronav.io.survey_folder import read_survey_folder

    t0 = time.perf_counter()
    read_survey_folder(survey_dir, camera_file=camera_file)  # every check before any output
    ensure_output_dir(out_dir, "--out")  # nothing is created before the work; a foreign folder is refused
    with atomic_dir(out_dir, "--out") as stage:
        res = _run_on_folder(Path(survey_dir), stage, title=f"survey folder {Path(survey_dir).name}", file_data=file_data,
                             options=options, world=world, points=dict(start_m=start_m, start_latlon=start_latlon,
                             goal_m=goal_m, goal_latlon=goal_latlon), progress=progress, t0=t0,
                             camera_file=camera_file, rebuild_world=world is None)
    return MissionResult(Path(out_dir), Path(out_dir) / "report.html", res[0], time.perf_counter() - t0, res[1])


def _run_on_folder(survey_dir: Path, stage: Path, *, title: str, file_data, options, world, points, progress, t0,
                   extra_records=(), camera_file=None, rebuild_world: bool = False, survey_label: str | None = None):
    from heteronav.mission.inputs import read_mission_inputs
    from heteronav.mission.pipeline import run_pipeline
    from heteronav.mission.report import mission_metrics, write_outputs
    from heteronav.mission.scoring import load_mission_truth, score
    from heteronav.mission.stages import StageRecord

    inputs, truth_dir = read_mission_inputs(survey_dir, file_data=file_data, options=options, camera_file=camera_file,
                                            **points)
    if truth_dir is not None:
        load_mission_truth(truth_dir)  # a broken truth fails before the work; read again for scoring (memory)
    if rebuild_world and truth_dir is not None:
        from heteronav.mission.world import SimWorld

        world = SimWorld.from_truth_dir(truth_dir, rng=inputs.config.seed)
    outputs = run_pipeline(inputs, world, progress)
    if hasattr(world, "release"):
        world.release()  # scoring needs only the UGV's true track
    scored, note, true_track = None, "the survey has no truth/ folder (a real flight, or a copy without it)", None
    records = [StageRecord(n, "ok", s) for n, s in extra_records] + list(outputs.records)
    truth = None
    if truth_dir is not None:
        t_s = time.perf_counter()
        truth = load_mission_truth(truth_dir)
        scored = score(outputs, truth, inputs.config.ugv.radius_m,
                       world if outputs.drive is not None and hasattr(world, "truth_track") else None)
        records.append(StageRecord("score", "ok", time.perf_counter() - t_s))
        note = ""
        if outputs.drive is not None and world is not None and hasattr(world, "truth_track"):
            true_track = world.truth_track()[1]
    metrics = mission_metrics(inputs, outputs, scored, records, time.perf_counter() - t0, title, note)
    if survey_label is not None:
        metrics["survey"] = survey_label
    write_outputs(stage, inputs, outputs, metrics, truth, true_track)
    return metrics, outputs


__all__ = ["DEFAULT_OUT", "MissionResult", "run_mission", "run_mission_on_survey"]
