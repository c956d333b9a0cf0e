"""Rendering a simulated survey on many workers (tasks for :mod:`heteronav.parallel`).

:func:`heteronav.sim.stage.write_survey` (``heteronav survey``, the mission's simulated survey) and
:func:`render_survey_folder` render through these tasks. Each shot (with its rig pair's right view)
is one task, and so is each pair of a ``stereo="shots"`` survey: :func:`render_shot_task` gets the
scene once per worker (a per-process cache keyed on the pickled file; in the calling process the
scene itself), renders, and writes its images through :mod:`heteronav.io.atomic`.

**Noise streams.** Every task's sensor noise comes from its own generator,
:func:`shot_rng` ``(noise_seed, index)``: child ``index`` of ``numpy.random.SeedSequence(noise_seed)``
(what ``SeedSequence.spawn`` gives), where ``noise_seed`` is drawn from the survey's rng after
the flight and the telemetry. A shot's images therefore do not depend on which worker renders it,
in which order, or on how many workers: the folder is byte-identical on any executor.
"""

from __future__ import annotations

import os
import pickle
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import write_bytes, write_image, write_npy
from heteronav.parallel import Executor, SerialExecutor
from heteronav.progress import ProgressHook

#: Per-worker cache of loaded scenes: {(path, mtime_ns): (Scene, skip map)}.
_SCENES: dict = {}
#: Scenes of the calling process, by token (the serial executor: nothing pickled).
_LOCAL: dict = {}


def _load_scene_file(path: str):
    if path in _LOCAL:
        return _LOCAL[path]
    key = (str(path), os.stat(path).st_mtime_ns)
    hit = _SCENES.get(key)
    if hit is None:
        from heteronav.sim.render import skip_map

        with open(path, "rb") as fh:
            scene = pickle.load(fh)  # noqa: S301 (our own file, written by render_tasks)
        _SCENES.clear()  # one scene per worker at a time: memory stays at one scene
        hit = _SCENES[key] = (scene, skip_map(scene))
    return hit


def shot_rng(noise_seed: int, index: int) -> np.random.Generator:
    """The sensor-noise generator of task ``index``: child ``index`` of ``SeedSequence(noise_seed)``.

    Equal to ``np.random.default_rng(np.random.SeedSequence(noise_seed).spawn(index + 1)[index])``,
    without spawning the ones before it.
    """
    return np.random.default_rng(np.random.SeedSequence(int(noise_seed), spawn_key=(int(index),)))


def render_shot_task(item, *, scene_file: str, stage_dir: str, noise_sigma: float, noise_seed: int) -> dict:
    """Render one survey shot and/or one stereo pair and write them into ``stage_dir``.

    Parameters
    ----------
    item : (Shot, StereoPairSpec or None, bool, int)
        The shot; the stereo pair whose left camera it is (None for none); whether to render the
        shot itself (False: only the pair, as for ``stereo="shots"`` pairs); the index of the
        task's noise stream (:func:`shot_rng`). A rig pair of a distortion-free camera reuses the
        shot as its left view; otherwise the pair is rendered with the ideal camera. An item
        ``("truth",)`` or ``("overview", footprints, centres)`` writes the scene's truth folder or
        its overview picture instead (:data:`SCENE_PRODUCTS`).
    scene_file : str
        The pickled :class:`~heteronav.sim.scene.Scene` (loaded once per worker), or the token of
        the calling process's scene.
    stage_dir : str
        The survey folder being written (``images/``, ``stereo/`` inside it).
    noise_sigma : float
        Sensor noise [grey levels].
    noise_seed : int
        Seeds every task's noise stream (:func:`shot_rng`).

    Returns
    -------
    dict
        ``{"shot": image name or None, "pair": pair file stem or None}``; for a scene product
        ``{"truth": files}`` or ``{"overview": "overview.png"}``.
    """
    if isinstance(item[0], str):
        return _scene_product(item, scene_file, stage_dir)
    from heteronav.geometry.camera import Camera
    from heteronav.sim.render import render, render_stereo
    from heteronav.sim.survey import scene_camera

    shot, pair, with_shot, stream = item
    scene, skip = _load_scene_file(scene_file)
    camera = scene_camera(scene)
    stage = Path(stage_dir)
    pose = shot.world_from_camera()
    gen = shot_rng(noise_seed, stream)
    view = None
    shot_file = None
    if with_shot:
        view = render(scene, camera, pose, noise_sigma=noise_sigma, rng=gen, skip=skip)
        shot_file = write_image(stage / "images" / shot.name, view.image)
    if pair is None:
        return {"shot": shot.name, "pair": None}
    distorted = bool(np.any(camera.dist))
    ideal = Camera(camera.width, camera.height, camera.K, np.zeros(5)) if distorted else camera
    st = render_stereo(scene, ideal, pose, pair.baseline_m, noise_sigma=noise_sigma, rng=gen, skip=skip,
                       left=None if distorted else view)
    stem = f"pair_{pair.index:04d}"
    left_file = stage / "stereo" / f"{stem}_left.png"
    if st.left is view and Path(shot_file).suffix.lower() == ".png":
        write_bytes(left_file, Path(shot_file).read_bytes())  # the shot's own PNG: encoded once, not twice
    else:
        write_image(left_file, st.left.image)
    write_image(stage / "stereo" / f"{stem}_right.png", st.right.image)
    write_npy(stage / "stereo" / f"{stem}_disparity.npy", st.disparity_px)
    return {"shot": shot.name if with_shot else None, "pair": stem}


#: The scene's products that a task writes beside the shots: ``("truth",)`` (the truth folder,
#: :func:`heteronav.sim.stage.write_truth`) and ``("overview", footprints, centres)`` (the overview
#: picture). They go first, so that a worker writes them while the others render, not this process
#: after the rendering (with 2 workers the 12-shot field survey's serial part was a fifth of it).
SCENE_PRODUCTS = ("truth", "overview")


def _scene_product(item, scene_file: str, stage_dir: str) -> dict:
    """Write one of :data:`SCENE_PRODUCTS` into the staging folder."""
    scene, _ = _load_scene_file(scene_file)
    stage = Path(stage_dir)
    if item[0] == "truth":
        from heteronav.sim.stage import write_truth

        return {"truth": write_truth(scene, stage / "truth")}
    if item[0] == "overview":
        from heteronav.sim.pictures import overview_picture

        _, footprints, centres = item
        write_image(stage / "overview.png", overview_picture(scene, footprints, centres))
        return {"overview": "overview.png"}
    raise InputError(f"item: expected a shot or one of {', '.join(SCENE_PRODUCTS)}, got {item[0]!r}")


def render_tasks(scene, shots, pairs, stage: Path, *, noise_seed: int, executor: Executor | None = None,
                 progress: ProgressHook | None = None, products=()) -> list[dict]:
    """Render a planned survey's shots and stereo pairs into the staging folder ``stage``.

    One task per shot (with its rig pair, if any) and one per remaining pair, run on ``executor``
    (default: this process, without pickling the scene), after one task per item of ``products``
    (:data:`SCENE_PRODUCTS`: the truth folder, the overview picture). Returns the tasks' results in
    order (the products' first). A worker's half-written file never carries its final name (atomic
    writes; leftovers removed).
    """
    from heteronav.parallel import run_map

    rig_of = {p.left: p for p in pairs if p.right < 0}
    items = [tuple(x) for x in products]
    names = [str(x[0]) for x in items]
    items += [(s, rig_of.get(s.index), True, s.index) for s in shots]
    items += [(shots[p.left], p, False, len(shots) + p.index) for p in pairs if p.right >= 0]
    names += [s.name for s in shots] + [f"pair_{p.index:04d}" for p in pairs if p.right >= 0]
    local = executor is None or isinstance(executor, SerialExecutor)
    scene_file = stage / ".scene.pkl"
    if local:
        from heteronav.sim.render import skip_map

        token = f"local:{id(scene)}:{time.perf_counter_ns()}"
        _LOCAL[token] = (scene, skip_map(scene))
    else:
        from heteronav.io.atomic import atomic_path

        token = str(scene_file)
        with atomic_path(scene_file) as tmp, open(tmp, "wb") as fh:
            pickle.dump(scene, fh, protocol=pickle.HIGHEST_PROTOCOL)
    try:
        return run_map(executor, render_shot_task, items, label="rendering shots", names=names, progress=progress,
                       scene_file=token, stage_dir=str(stage), noise_sigma=scene.config.camera.noise_sigma,
                       noise_seed=int(noise_seed))
    finally:
        _LOCAL.pop(token, None)
        scene_file.unlink(missing_ok=True)
        for leftover in stage.rglob(".*.tmp*"):  # a temporary file of a worker that was killed mid-write
            leftover.unlink()


@dataclass(frozen=True)
class RenderedSurvey:
    """What :func:`render_survey_folder` wrote: folder, counts and wall time [s]."""

    out_dir: Path
    n_shots: int
    n_pairs: int
    seconds: float


def render_survey_folder(scene, out_dir, *, executor: Executor | None = None, max_shots: int | None = None,
                         rng=None, progress: ProgressHook | None = None) -> RenderedSurvey:
    """Fly a scene's survey and write a survey folder, rendering on ``executor``.

    :func:`heteronav.sim.stage.write_survey` with an executor and, optionally, only the first
    ``max_shots`` shots: the folder of ``write_survey`` (and of ``heteronav survey``) with the same
    seed, byte for byte, whatever the executor (see the module's noise streams).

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
        If ``max_shots < 1``.
    """
    from heteronav.sim.stage import write_survey

    if max_shots is not None and int(max_shots) < 1:
        raise InputError(f"max_shots: expected an integer >= 1, got {max_shots}")
    res = write_survey(scene, out_dir, rng=rng, progress=progress, executor=executor, max_shots=max_shots)
    return RenderedSurvey(res.out_dir, res.n_shots, res.n_pairs, res.seconds)


__all__ = ["SCENE_PRODUCTS", "RenderedSurvey", "render_shot_task", "render_survey_folder", "render_tasks", "shot_rng"]
