"""The ``heteronav land`` stage: run a landing Monte Carlo, write its JSON and landing plot."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.io.atomic import write_image, write_json
from heteronav.mission.landing.loop import LandingConfig
from heteronav.mission.landing.measurement import LandingCameraConfig
from heteronav.mission.landing.plot import plot_landing
from heteronav.mission.landing.trials import MAX_TRIALS, LandingStudy, run_trials
from heteronav.mission.landing.world import PATH_KINDS
from heteronav.progress import ProgressHook

#: Fastest UGV the stage accepts [m/s].
MAX_UGV_SPEED_M_S = 5.0


@dataclass(frozen=True)
class LandingStageResult:
    """What the stage produced: the study, and the files written (None when not asked for)."""

    study: LandingStudy
    json_path: Path | None
    plot_path: Path | None


def land_stage(trials: int, ugv_speed_m_s: float, path: str = "straight", seed: int = 0, scene_name: str = "lab",
               frame_rate_hz: float = 30.0, json_out: str | Path | None = None, plot_out: str | Path | None = None,
               progress: ProgressHook | None = None) -> LandingStageResult:
    """Run ``trials`` landings and write the JSON (``success_rate``, ``median_error_m``, per-trial
    entries) and the landing plot of the first trial.

    Parameters
    ----------
    trials : int
        Number of trials, 1 to ``MAX_TRIALS``.
    ugv_speed_m_s : float
        UGV speed [m/s], 0 to ``MAX_UGV_SPEED_M_S``.
    path : {"straight", "curved"}
    seed : int
        Seed of the study.
    scene_name : str
        A built-in scene (``lab`` by default).
    frame_rate_hz : float
        Camera frame rate [Hz].
    json_out, plot_out : path, optional
        Where to write the results and the plot (PNG).
    progress : ProgressHook, optional

    Returns
    -------
    LandingStageResult

    Raises
    ------
    InputError
        Naming the option (``--trials``, ``--ugv-speed``, ``--path``, ``--seed``, ``--frame-rate``).
    """
    from heteronav.io.atomic import ensure_writable_file
    from heteronav.mission.landing.world import load_scene

    if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= MAX_TRIALS:
        raise InputError(f"--trials: expected an integer in [1, {MAX_TRIALS}], got {trials!r}")
    in_range("--ugv-speed", ugv_speed_m_s, 0.0, MAX_UGV_SPEED_M_S)
    if path not in PATH_KINDS:
        raise InputError(f"--path: expected one of {', '.join(PATH_KINDS)}, got {path!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"--seed: expected a non-negative integer, got {seed!r}")
    in_range("--frame-rate", frame_rate_hz, 1.0, 120.0)
    for name, p in (("--json", json_out), ("--plot", plot_out)):
        if p is not None:
            ensure_writable_file(p, name)  # before the trials, not after them
    if plot_out is not None and Path(plot_out).suffix.lower() != ".png":
        raise InputError(f"--plot: expected a .png path, got {str(plot_out)!r}")
    scene = load_scene(scene_name)
    config = LandingConfig(camera=LandingCameraConfig(frame_rate_hz=float(frame_rate_hz)))
    study = run_trials(scene, trials, float(ugv_speed_m_s), path, rng=seed, config=config, progress=progress)
    json_path = plot_path = None
    if json_out is not None:
        data = {"scene": scene_name, "frame_rate_hz": frame_rate_hz, "config": dataclasses.asdict(config),
                **study.as_dict()}
        json_path = write_json(json_out, data)
    if plot_out is not None:
        first = study.trials[0]
        plot_path = write_image(plot_out, plot_landing(first.result, f"trial 0, {path} {ugv_speed_m_s:g} m/s"))
    return LandingStageResult(study, json_path, plot_path)
