"""Stage functions of the simulator: they generate, render and write a survey or a view to disk.

These are the only simulator functions that touch files. Each writes into a staging folder and
moves the finished files into place, so a failed run leaves no half-written output.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.checks import in_range
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.io.atomic import atomic_dir, atomic_files, write_image, write_json, write_npy, write_text
from heteronav.io.telemetry import telemetry_csv
from heteronav.progress import ProgressHook
from heteronav.sim.pictures import colourise, footprint_xy
from heteronav.sim.render import render
from heteronav.sim.scene import Scene
from heteronav.sim.survey import noisy_telemetry, plan_survey, scene_camera, stereo_pairs


@dataclass(frozen=True)
class SurveyResult:
    """What :func:`write_survey` produced."""

    out_dir: Path
    n_shots: int
    n_pairs: int
    seconds: float
    files: dict[str, str]


#: A scene whose gentle ground undulation is at most this amplitude [m] is stated level on the whole
#: (``team.json``'s ``ground_level``): the lab (1 cm), not scene1-3 (6 cm over 6 m) nor the field (0.3 m).
LEVEL_UNDULATION_M = 0.02


def team_file(scene: Scene) -> dict:
    """``team.json``: what a team flying this scene states about its robots and sensors (the UGV's
    body and marker, the goal's size, the hazard rules, the telemetry's stated sigmas, and
    ``ground_level`` where the ground is level on the whole, :data:`LEVEL_UNDULATION_M`): the scene's
    configuration, as a spec sheet would give it, not its realised truth."""
    u = scene.config.ugv
    n = scene.config.noise
    return {
        "ugv": {"length_m": u.length_m, "width_m": u.width_m, "height_m": u.height_m,
                "marker_dictionary": "DICT_4X4_50", "marker_id": u.marker_id, "marker_size_m": u.marker_size_m},
        "goal": {"radius_m": scene.config.goal_radius_m},
        "hazard": {k: float(v) for k, v in vars(scene.truth.terrain.rules).items()},
        "sensors": {"gps_sigma_m": n.gps_sigma_m, "altitude_sigma_m": n.altitude_sigma_m,
                    "attitude_sigma_deg": n.attitude_sigma_deg},
        # stated only where the ground lies within LEVEL_UNDULATION_M of a level plane (apart from its hazards)
        **({"ground_level": True} if scene.config.undulation_m <= LEVEL_UNDULATION_M else {}),
    }


def write_truth(scene: Scene, truth_dir: Path) -> dict[str, str]:
    """Write ``elevation.npy``, ``surface.npy``, ``hazard.png``, ``labels.png``, ``orthophoto.png``,
    ``scene.json`` and the simulated world (``world/``, :mod:`heteronav.sim.world_store`) into
    ``truth_dir``."""
    from heteronav.sim.world_store import write_world

    t = scene.truth
    write_npy(truth_dir / "elevation.npy", np.asarray(t.terrain.elevation, np.float32))
    write_npy(truth_dir / "surface.npy", np.asarray(scene.surface_m, np.float32))
    write_image(truth_dir / "hazard.png", (t.terrain.hazard * 255).astype(np.uint8))
    write_image(truth_dir / "labels.png", t.labels)
    write_image(truth_dir / "orthophoto.png", t.orthophoto)
    write_json(truth_dir / "scene.json", scene.to_json())
    return {"elevation": "truth/elevation.npy", "hazard": "truth/hazard.png", "orthophoto": "truth/orthophoto.png",
            "scene": "truth/scene.json", **write_world(scene, truth_dir)}


def write_survey(scene: Scene, out_dir, *, rng=None, progress: ProgressHook | None = None,
                 team: dict | None = None, executor=None, max_shots: int | None = None, gcp: int = 0,
                 gcp_sigma_m: float = 0.003) -> SurveyResult:
    """Fly the scene's survey and write it to ``out_dir``.

    Layout::

        images/shot_NNNN.png       RGB shots
        telemetry.csv              noisy telemetry (see heteronav.io.telemetry for the header)
        camera.json                intrinsics of the shots
        team.json                  what the team states: UGV and marker, goal, hazard rules, sensor sigmas
        stereo/pair_NNNN_left.png, pair_NNNN_right.png, pair_NNNN_disparity.npy (float32 px, NaN = none)
        stereo/rig.json            focal_px, baselines and which shots each pair uses
                                   (no stereo/ folder for a single-camera survey, ``stereo="none"``)
        truth/                     elevation.npy, surface.npy, hazard.png, labels.png, orthophoto.png,
                                   scene.json, poses.csv (true poses, same header as telemetry.csv)
        truth/world/               the simulated world's arrays, for the mission's simulated robots
                                   (heteronav.sim.world_store)
        overview.png               orthophoto, true hazards, UGV, goal and the shot footprints
        gcp_list.txt               with ``gcp``: the ground control targets (OpenDroneMap format, LOCAL_ENU):
                                   surveyed positions, image positions found by the detector
        truth/gcp.json             with ``gcp``: the targets' true centres (scoring only)

    Parameters
    ----------
    scene : Scene
        Its ``config.survey`` and ``config.noise`` set the flight and the telemetry noise.
    out_dir : path
    rng : Generator or int, optional
        Seeds the attitude jitter, telemetry noise and sensor noise; default: ``scene.config.seed``.
        Each shot's (and pair's) sensor noise has its own stream, spawned from one seed drawn after
        the telemetry (:func:`heteronav.sim.survey_tasks.shot_rng`), so the folder is the same
        whatever ``executor`` renders it.
    progress : ProgressHook, optional
    team : dict, optional
        What the team states about its robots and sensors, written as ``team.json`` (see
        :mod:`heteronav.io.survey_folder`); default :func:`team_file` of the scene.
    executor : heteronav.parallel.Executor, optional
        Where the shots are rendered (one task a shot and its rig pair); default this process.
    max_shots : int, optional
        Only the first ``max_shots`` shots of the flight (a smaller survey of the same scene).
    gcp : int
        Ground control targets to lay out (:mod:`heteronav.sim.gcp`; 0: none, the survey as without).
        They are painted into the ground's albedo before the flight, found in the rendered shots by
        the ArUco detector, and surveyed with ``gcp_sigma_m`` of error per coordinate (drawn after
        the telemetry's noise, so the telemetry and the shots' noise are those of the survey without
        targets). ``team.json`` states ``gcp_sigma_m``.
    gcp_sigma_m : float
        The targets' survey error, 1 sigma per coordinate [m] (default 3 mm).
    """
    from heteronav.sim.survey_tasks import render_tasks

    t0 = time.perf_counter()
    seed = scene.config.seed if rng is None else rng
    gen = np.random.default_rng(seed)
    cfg = scene.config
    camera = scene_camera(scene)
    shots = plan_survey(scene, camera, cfg.survey, rng=gen)
    telemetry = noisy_telemetry(shots, cfg.noise, rng=gen)
    noise_seed = int(gen.integers(0, 2 ** 63 - 1))
    if max_shots is not None:
        shots, telemetry = shots[: int(max_shots)], telemetry[: int(max_shots)]
    pairs = stereo_pairs(shots, cfg.survey)
    targets = None
    if gcp:
        from heteronav.sim.gcp import paint_targets, place_targets

        in_range("gcp_sigma_m", gcp_sigma_m, 0.0, 1.0)
        targets = place_targets(scene, camera, [s.world_from_camera() for s in shots], int(gcp))
        scene = paint_targets(scene, targets)
        survey_error = gen.normal(0.0, float(gcp_sigma_m), targets.xyz_m.shape)
    fps = [footprint_xy(camera, s.world_from_camera()) for s in shots]
    centres = np.array([s.xyz_m[:2] for s in shots])
    with atomic_dir(out_dir, "--out") as stage:
        # the truth folder and the overview picture are tasks too, written while the shots render
        done = render_tasks(scene, shots, pairs, stage, noise_seed=noise_seed, executor=executor, progress=progress,
                            products=[("truth",), ("overview", fps, centres)])
        if targets is not None:
            gcp_found = _write_gcp(stage, camera, shots, targets, targets.xyz_m + survey_error, float(gcp_sigma_m))
        rig = {"focal_px": camera.fx, "mode": cfg.survey.stereo,
               "convention": "left pixel (u, v) matches right pixel (u - d, v); d = f B / Z; NaN = no terrain",
               "pairs": [{"name": f"pair_{p.index:04d}", "left_shot": shots[p.left].name,
                          "right_shot": None if p.right < 0 else shots[p.right].name, "baseline_m": p.baseline_m}
                         for p in pairs]}
        write_text(stage / "telemetry.csv", telemetry_csv(telemetry))
        write_text(stage / "truth" / "poses.csv", telemetry_csv([s.truth() for s in shots]))
        write_json(stage / "camera.json", camera.to_dict())
        team_json = team_file(scene) if team is None else dict(team)
        if targets is not None:
            team_json["gcp_sigma_m"] = float(gcp_sigma_m)
        write_json(stage / "team.json", team_json)
        if cfg.survey.stereo != "none":
            write_json(stage / "stereo" / "rig.json", rig)
        files = dict(done[0]["truth"])
        files.update({"images": "images/", "telemetry": "telemetry.csv", "camera": "camera.json",
                      "overview": "overview.png"})
        if cfg.survey.stereo != "none":
            files["stereo"] = "stereo/"
        if targets is not None:
            files["gcp"] = "gcp_list.txt"
            files["gcp_found"] = gcp_found
    return SurveyResult(Path(out_dir), len(shots), len(pairs), time.perf_counter() - t0, files)


def _write_gcp(stage: Path, camera, shots, targets, surveyed: np.ndarray, sigma_m: float) -> str:
    """``gcp_list.txt`` (surveyed positions; image positions found by the detector in the rendered shots)
    and ``truth/gcp.json`` (true centres; per observation the detected and the true pixel). Returns a
    one-line summary (targets found, observations)."""
    from heteronav.io.atomic import read_image
    from heteronav.io.gcp import format_gcp_list
    from heteronav.sim.gcp import detect_targets

    index = {int(i): k for k, i in enumerate(targets.ids)}
    obs, truth_obs = [], []
    for s in shots:
        found = detect_targets(read_image(stage / "images" / s.name), camera, targets.ids)
        for mid, uv in sorted(found.items()):
            g = index[mid]
            obs.append((g, s.name, float(uv[0]), float(uv[1])))
            true_uv, _ = camera.project(s.world_from_camera(), targets.xyz_m[g][None])
            truth_obs.append({"gcp": targets.names[g], "image": s.name, "detected_uv_px": [round(float(v), 4) for v in uv],
                              "true_uv_px": [round(float(v), 4) for v in true_uv[0]]})
    write_text(stage / "gcp_list.txt", format_gcp_list(targets.names, surveyed, obs))
    write_json(stage / "truth" / "gcp.json", {
        "frame": "ENU, metres (the survey's local frame); centres of the targets' black squares on the ground",
        "dictionary": "DICT_4X4_50", "side_m": targets.side_m, "survey_sigma_m": sigma_m,
        "gcps": [{"name": n, "aruco_id": int(i), "true_xyz_m": [round(float(v), 6) for v in p],
                  "surveyed_xyz_m": [round(float(v), 6) for v in q]}
                 for n, i, p, q in zip(targets.names, targets.ids, targets.xyz_m, surveyed)],
        "observations": truth_obs})
    seen = {o[0] for o in obs}
    missing = [targets.names[g] for g in range(len(targets.ids)) if g not in seen]
    return (f"{len(seen)} of {len(targets.ids)} targets found, {len(obs)} observations"
            + (f" (not found: {', '.join(missing)})" if missing else ""))


def write_view(scene: Scene, xyz_m, rpy_deg, out_file, *, rng=None) -> dict[str, str]:
    """Render one nadir-camera view from a UAV pose and write the image plus ``<stem>_depth.npy``
    and a colour-mapped ``<stem>_depth.png`` beside it."""
    camera = scene_camera(scene)
    pose = world_from_nadir_camera(np.asarray(xyz_m, float), *np.deg2rad(np.asarray(rpy_deg, float)))
    view = render(scene, camera, pose, noise_sigma=scene.config.camera.noise_sigma, rng=rng)
    out = Path(out_file)
    names = {"image": out.name, "depth": out.stem + "_depth.npy", "depth_preview": out.stem + "_depth.png"}
    with atomic_files(out.parent if str(out.parent) else Path("."), "--out") as stage:  # all three or none
        write_image(stage / names["image"], view.image)
        write_npy(stage / names["depth"], view.depth_m)
        write_image(stage / names["depth_preview"], colourise(view.depth_m))
    return {k: str(out.with_name(v)) for k, v in names.items()}


def survey_overrides(texture: str | None = None, overlap: float | None = None, gps_sigma_m: float | None = None,
                     attitude_sigma_deg: float | None = None, altitude_m: float | None = None,
                     stereo: str | None = None, camera: str | None = None,
                     attitude_jitter_deg: float | None = None,
                     area_m: tuple[float, float, float, float] | None = None) -> dict:
    """Config overrides for the CLI's survey flags (``None`` = keep the scene's value).

    ``area_m`` (x0, x1, y0, y1) [m] flies only that part of the scene (``SurveySpec.area_m``).

    ``camera`` is a preset of :data:`heteronav.sim.config.CAMERA_PRESETS` (``tello``, ``dji``) or
    ``scene`` (the scene's own camera). With ``stereo="none"`` and no ``camera`` the survey flies
    the Tello-like camera (the thesis's single-camera drone), lens distortion included.
    """
    from heteronav.sim.config import camera_preset

    out: dict = {}
    if stereo is not None:
        out["survey.stereo"] = stereo
    if camera is None and stereo == "none":
        camera = "tello"
    if camera is not None and camera != "scene":
        out["camera"] = camera_preset(camera)
    if attitude_jitter_deg is not None:
        in_range("attitude_jitter_deg", attitude_jitter_deg, 0.0, 30.0)
        out["survey.attitude_jitter_deg"] = attitude_jitter_deg
    if texture is not None:
        out["texture"] = texture
    if overlap is not None:
        out["survey.overlap"] = overlap
    if altitude_m is not None:
        out["survey.altitude_m"] = altitude_m
    if gps_sigma_m is not None:
        out["noise.gps_sigma_m"] = gps_sigma_m
    if attitude_sigma_deg is not None:
        out["noise.attitude_sigma_deg"] = attitude_sigma_deg
    if area_m is not None:
        out["survey.area_m"] = tuple(float(v) for v in area_m)
    return out


__all__ = ["SurveyResult", "team_file", "survey_overrides", "write_survey", "write_truth", "write_view"]
