"""Rendering a simulated survey folder on many workers (tasks for :mod:`heteronav.parallel`).

Each shot and its rig pair is one task: :func:`render_shot_task` loads the pickled scene once per
worker (a per-process cache keyed on the file), renders and writes its images through
:mod:`heteronav.io.atomic`, and returns the pair's ``rig.json`` entry. :func:`render_survey_folder`
plans the flight, maps the shots over an executor and writes the rest of the folder.
"""

from __future__ import annotations

import os
import pickle
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_dir, atomic_path, write_image, write_json, write_npy, write_text
from heteronav.parallel import Executor, run_map
from heteronav.progress import ProgressHook

#: Per-worker cache of loaded scenes: {(path, mtime_ns): (Scene, skip map)}.
_SCENES: dict = {}


def _load_scene_file(path: str):
    key = (str(path), os.stat(path).st_mtime_ns)
    hit = _SCENES.get(key)
    if hit is None:
        from heteronav.sim.render import skip_map

        with open(path, "rb") as fh:
            scene = pickle.load(fh)  # noqa: S301 (our own file, written by render_survey_folder)
        _SCENES.clear()  # one scene per worker at a time: memory stays at one scene
        hit = _SCENES[key] = (scene, skip_map(scene))
    return hit


def _shot_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """The sensor-noise generator of one shot: independent of which worker renders it, or when."""
    return np.random.default_rng([int(seed), int(index), int(stream)])


def render_shot_task(item, *, scene_file: str, stage_dir: str, noise_sigma: float, seed: int) -> dict:
    """Render one survey shot (and its rig pair's right view) and write them into ``stage_dir``.

    Parameters
    ----------
    item : (Shot, StereoPairSpec or None)
        The shot, and the rig pair whose left camera it is (None for no pair).
    scene_file : str
        The pickled :class:`~heteronav.sim.scene.Scene` (loaded once per worker).
    stage_dir : str
        The survey folder being written (``images/``, ``stereo/`` inside it).
    noise_sigma : float
        Sensor noise [grey levels].
    seed : int
        With the shot index, seeds the shot's sensor noise.

    Returns
    -------
    dict
        ``{"shot": name, "pair": rig.json entry or None}``.
    """
    from heteronav.sim.render import render, render_stereo
    from heteronav.sim.survey import scene_camera

    shot, pair = item
    scene, skip = _load_scene_file(scene_file)
    camera = scene_camera(scene)
    stage = Path(stage_dir)
    pose = shot.world_from_camera()
    view = render(scene, camera, pose, noise_sigma=noise_sigma, rng=_shot_rng(seed, shot.index, 0), skip=skip)
    write_image(stage / "images" / shot.name, view.image)
    if pair is None:
        return {"shot": shot.name, "pair": None}
    st = render_stereo(scene, camera, pose, pair.baseline_m, noise_sigma=noise_sigma,
                       rng=_shot_rng(seed, shot.index, 1), skip=skip, left=view)
    stem = f"pair_{pair.index:04d}"
    write_image(stage / "stereo" / f"{stem}_left.png", st.left.image)
    write_image(stage / "stereo" / f"{stem}_right.png", st.right.image)
    write_npy(stage / "stereo" / f"{stem}_disparity.npy", st.disparity_px)
    return {"shot": shot.name, "pair": {"name": stem, "left_shot": shot.name, "right_shot": None,
                                        "baseline_m": pair.baseline_m}}


@dataclass(frozen=True)
class RenderedSurvey:
    """What :func:`render_survey_folder` wrote: folder, counts and wall time [s]."""

    out_dir: Path
    n_shots: int
    n_pairs: int
    seconds: float


def render_survey_folder(scene, out_dir, *, executor: Executor | None = None, max_shots: int | None = None,
                         rng=None, progress: ProgressHook | None = None) -> RenderedSurvey:
    """Fly a scene's survey and write a survey folder, rendering the shots on ``executor``.

    The folder has the layout of :func:`heteronav.sim.stage.write_survey` (``images/``,
    ``telemetry.csv``, ``camera.json``, ``stereo/`` with ``rig.json``, ``truth/``), for surveys with
    rig stereo (one pair per shot) and no lens distortion. Each shot's sensor noise is seeded by
    ``(seed, shot index)``, so the folder is byte-identical whatever the executor and the number
    of workers (but not identical to ``write_survey``'s, whose noise is one sequential stream).

    Parameters
    ----------
    scene : Scene
    out_dir : path
        Written through a staging folder: a failed run leaves no half survey.
    executor : Executor, optional
        Where the shots are rendered; default this process.
    max_shots : int, optional
        Only the first ``max_shots`` shots of the flight (a smaller survey of the same scene).
    rng : int, optional
        Seed of the flight's jitter, telemetry and sensor noise; default ``scene.config.seed``.
    progress : ProgressHook, optional

    Raises
    ------
    InputError
        If the survey is not rig stereo, the camera has distortion, or ``max_shots < 1``.
    """
    from heteronav.io.telemetry import telemetry_csv
    from heteronav.sim.stage import write_truth
    from heteronav.sim.survey import noisy_telemetry, plan_survey, scene_camera, stereo_pairs

    t0 = time.perf_counter()
    cfg = scene.config
    if cfg.survey.stereo != "rig":
        raise InputError(f"scene: render_survey_folder renders rig stereo surveys, got stereo={cfg.survey.stereo!r}")
    camera = scene_camera(scene)
    if np.any(camera.dist):
        raise InputError("scene: render_survey_folder needs a camera without lens distortion")
    seed = int(cfg.seed if rng is None else rng)
    gen = np.random.default_rng(seed)
    shots = plan_survey(scene, camera, cfg.survey, rng=gen)
    telemetry = noisy_telemetry(shots, cfg.noise, rng=gen)
    if max_shots is not None:
        if int(max_shots) < 1:
            raise InputError(f"max_shots: expected an integer >= 1, got {max_shots}")
        shots, telemetry = shots[: int(max_shots)], telemetry[: int(max_shots)]
    pairs = stereo_pairs(shots, cfg.survey)
    pair_of = {p.left: p for p in pairs}
    with atomic_dir(out_dir, "--out") as stage:
        scene_file = stage / ".scene.pkl"
        with atomic_path(scene_file) as tmp, open(tmp, "wb") as fh:
            pickle.dump(scene, fh, protocol=pickle.HIGHEST_PROTOCOL)
        done = run_map(executor, render_shot_task, [(s, pair_of.get(s.index)) for s in shots],
                       label="rendering shots", names=[s.name for s in shots], progress=progress,
                       scene_file=str(scene_file), stage_dir=str(stage), noise_sigma=cfg.camera.noise_sigma,
                       seed=seed)
        scene_file.unlink()
        for leftover in stage.rglob(".*.tmp*"):  # a temporary file of a worker that was killed mid-write
            leftover.unlink()
        rig = {"focal_px": camera.fx, "mode": cfg.survey.stereo,
               "convention": "left pixel (u, v) matches right pixel (u - d, v); d = f B / Z; NaN = no terrain",
               "pairs": sorted((d["pair"] for d in done if d["pair"] is not None), key=lambda e: e["name"])}
        write_json(stage / "stereo" / "rig.json", rig)
        write_text(stage / "telemetry.csv", telemetry_csv(telemetry))
        write_text(stage / "truth" / "poses.csv", telemetry_csv([s.truth() for s in shots]))
        write_json(stage / "camera.json", camera.to_dict())
        write_truth(scene, stage / "truth")
    return RenderedSurvey(Path(out_dir), len(shots), len(pairs), time.perf_counter() - t0)


__all__ = ["RenderedSurvey", "render_shot_task", "render_survey_folder"]
