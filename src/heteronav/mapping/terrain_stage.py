"""The terrain stage: stereo pairs of a survey folder -> TerrainMap (+ evaluation against truth/)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.io.arrays import npy_header
from heteronav.io.atomic import atomic_dir, ensure_output_dir, write_image, write_json
from heteronav.mapping.parallel_tasks import min_disparity
from heteronav.mapping.stitch_stage import Truth, load_truth
from heteronav.mapping.terrain import HazardRules, TerrainMap
from heteronav.mapping.terrain_build import TerrainBuildConfig, tie_config

#: Default map resolution as a multiple of the survey's ground sampling distance.
CELLS_PER_GSD = 4.0
#: A pit or hill counts as detected when the map flags this share of its central disc.
DETECTED_SHARE = 0.25
#: Margin around the UGV's circumscribed disc left out of the hazard scores [m] (the mission's
#: ``FOOTPRINT_MARGIN_M``).
UGV_MARGIN_M = 0.05
#: The rig pairs' stereo search covers the ground from this fraction of the flight height above it
#: (obstacles) to this fraction below it (pits, the telemetry's height error):
#: :func:`heteronav.mapping.parallel_tasks.min_disparity`.
RELIEF_FRACTION = 0.5
#: ``stereo``: the stereo module's ``survey`` preset (SGBM + sub-pixel refinement); ``truth``: the
#: simulator's exact disparity, to test the geometry apart from matching.
DISPARITY_SOURCES = ("stereo", "truth")


def evaluate_terrain(tm: TerrainMap, truth_dir: Path, truth: Truth | None = None) -> dict:
    """Elevation RMSE on flat ground and over hazards, hazard recall/precision, smallest pit/hill found.

    The truth (fine grid) is block-averaged onto the map's grid; a map cell is a true hazard when
    at least half its truth cells are. Errors use cells the map knows; recall counts unknown map
    cells as missed, ``recall_blocked`` counts them as caught (planners avoid unknown cells).
    """
    t = truth if truth is not None else load_truth(truth_dir)
    return evaluate_terrain_arrays(tm, t.surface.astype(np.float32), t.hazard, t.grid, t.info.get("obstacles", []),
                                   ugv=t.info.get("ugv"))


def truth_on_grid(grid: GridSpec, truth_grid: GridSpec, truth_surface_m: np.ndarray, truth_hazard: np.ndarray):
    """The truth (fine grid) block-averaged onto ``grid``: (elevation [m], hazard) each (H, W).

    A cell is a true hazard when at least half its truth cells are.
    """
    import cv2

    x, y = _grid_axes(grid)
    # a north-up grid's truth row depends on the cell's y only, its column on x only: one index
    # per map row and per map column (the cells' world_to_cell, without the grid of coordinates)
    r = truth_grid.world_to_cell(np.c_[np.full(len(y), x[0]), y])[:, 0]
    c = truth_grid.world_to_cell(np.c_[x, np.full(len(x), y[0])])[:, 1]
    k = max(int(round(grid.resolution_m / truth_grid.resolution_m)), 1)
    e = np.asarray(truth_surface_m, np.float32)
    h = np.asarray(truth_hazard, np.float32)
    smooth_e = cv2.blur(e, (k, k)) if k > 1 else e
    smooth_h = cv2.blur(h, (k, k)) if k > 1 else h
    r = np.clip(np.round(r).astype(int), 0, truth_grid.rows - 1)[:, None]
    c = np.clip(np.round(c).astype(int), 0, truth_grid.cols - 1)[None, :]
    return smooth_e[r, c], smooth_h[r, c] >= 0.5


def _grid_axes(grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """(W,) x and (H,) y [m] of the cell centres' columns and rows (:meth:`GridSpec.xy_mesh`'s)."""
    r, (x0, y0) = grid.resolution_m, grid.origin_xy
    return x0 + np.arange(grid.cols) * r, y0 - np.arange(grid.rows) * r


def _disc(grid: GridSpec, cx: float, cy: float, radius: float) -> tuple[tuple[slice, slice], np.ndarray]:
    """The cells within ``radius`` [m] of (cx, cy): (window of rows and columns, its bool mask), the
    window the cells' bounding box (``hypot(X - cx, Y - cy) <= radius`` on the whole grid, computed
    on the window only)."""
    x, y = _grid_axes(grid)
    cols = np.flatnonzero(np.abs(x - cx) <= radius + grid.resolution_m)
    rows = np.flatnonzero(np.abs(y - cy) <= radius + grid.resolution_m)
    if len(cols) == 0 or len(rows) == 0:
        return (slice(0, 0), slice(0, 0)), np.zeros((0, 0), bool)
    win = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    X, Y = np.meshgrid(x[win[1]], y[win[0]])
    return win, np.hypot(X - cx, Y - cy) <= radius


def ugv_disc(grid: GridSpec, ugv: dict | None) -> np.ndarray:
    """(H, W) bool: the UGV's circumscribed disc plus :data:`UGV_MARGIN_M` (what the mission clears
    as the robot's own body, ``mission.integration.clear_footprint``); all False without a UGV."""
    out = np.zeros(grid.shape, bool)
    if not ugv:
        return out
    r = 0.5 * float(np.hypot(ugv["length_m"], ugv["width_m"])) + UGV_MARGIN_M
    win, disc = _disc(grid, ugv["x_m"], ugv["y_m"], r)
    out[win] = disc
    return out


def evaluate_terrain_arrays(tm: TerrainMap, truth_surface_m: np.ndarray, truth_hazard: np.ndarray,
                            truth_grid: GridSpec, obstacles: list[dict], ugv: dict | None = None) -> dict:
    """:func:`evaluate_terrain` on arrays: the truth's surface [m], hazard mask and grid, and the
    obstacles as in ``scene.json`` (``kind``, ``x_m``, ``y_m``, ``size_m``, ``height_m``).

    With ``ugv`` (``scene.json``'s ``ugv``: ``x_m``, ``y_m``, ``length_m``, ``width_m``) the UGV's
    disc (:func:`ugv_disc`) is left out of the hazard recall and precision: the truth has no hazard
    there (the robot is not an obstacle to itself) while every map from images sees a box, and the
    mission clears that disc; ``hazard_precision_incl_ugv`` keeps it.
    """
    et, ht = truth_on_grid(tm.grid, truth_grid, truth_surface_m, truth_hazard)
    gx, gy = _grid_axes(tm.grid)
    # only the map's cells over the scene are scored: the truth says nothing beyond its edge
    x0, x1, y0, y1 = truth_grid.extent_xy
    inside = ((gy >= y0) & (gy <= y1))[:, None] & ((gx >= x0) & (gx <= x1))[None, :]
    known = ~tm.unknown & inside
    err = tm.elevation - et
    flat, haz = known & ~ht, known & ht
    rmse = lambda m: float(np.sqrt(np.nanmean(err[m] ** 2))) if m.any() else None  # noqa: E731
    scored = ~ugv_disc(tm.grid, ugv) & inside
    tp = int((tm.hazard & ht & scored).sum())
    recall = tp / max(int((ht & scored).sum()), 1)
    precision = tp / max(int((tm.hazard & scored).sum()), 1)
    precision_all = int((tm.hazard & ht & inside).sum()) / max(int((tm.hazard & inside).sum()), 1)
    recall_blocked = int((tm.blocked & ht & scored).sum()) / max(int((ht & scored).sum()), 1)
    found = {"pit": [], "hill": []}
    missed = {"pit": [], "hill": []}
    for o in obstacles:
        if o["kind"] not in found:
            continue
        win, disc = _disc(tm.grid, o["x_m"], o["y_m"], 0.35 * o["size_m"][0])
        if not disc.any():
            continue
        share = float(tm.hazard[win][disc].mean())
        (found if share >= DETECTED_SHARE else missed)[o["kind"]].append(abs(o["height_m"]))
    return {"rmse_flat_m": rmse(flat), "rmse_hazard_m": rmse(haz), "hazard_recall": recall,
            "hazard_precision": precision, "hazard_recall_blocked": recall_blocked,
            "hazard_precision_incl_ugv": precision_all, "ugv_excluded": bool(ugv),
            "known_share": float(known.sum() / max(int(inside.sum()), 1)),
            "shallowest_pit_detected_m": min(found["pit"]) if found["pit"] else None,
            "lowest_hill_detected_m": min(found["hill"]) if found["hill"] else None,
            "pits_detected": len(found["pit"]), "pits_missed": len(missed["pit"]),
            "hills_detected": len(found["hill"]), "hills_missed": len(missed["hill"]),
            "missed_pit_depths_m": missed["pit"], "missed_hill_heights_m": missed["hill"]}


@dataclass(frozen=True)
class TerrainResult:
    out_dir: Path
    pairs: int
    terrain: TerrainMap
    evaluation: dict | None


def write_geotiff(tm: TerrainMap, path) -> Path:
    """Write the elevation, hazard and unknown layers as a 3-band float32 GeoTIFF (``geo`` extra).

    The raster is in the map's local ENU metres (no CRS is attached: the world frame is local);
    the affine transform places cell edges exactly like :class:`GridSpec`.

    Raises
    ------
    MissingExtraError
        If rasterio is not installed (``pip install 'heteronav[geo]'``).
    """
    from heteronav.io.geotiff import write_bands_geotiff

    data = np.stack([tm.elevation, tm.hazard.astype(np.float32), tm.unknown.astype(np.float32)])
    return write_bands_geotiff(data, tm.grid, path, ("elevation_m", "hazard", "unknown"), nodata=np.nan)


def hazard_picture(tm: TerrainMap) -> np.ndarray:
    """(rows, cols, 3) uint8 RGB: grey shaded elevation, red hazards, blue unknown."""
    z = np.nan_to_num(tm.elevation, nan=float(np.nanmedian(tm.elevation)))
    lo, hi = np.percentile(z, [1, 99])
    g = np.clip((z - lo) / max(hi - lo, 1e-9) * 200 + 30, 0, 255).astype(np.uint8)
    img = np.stack([g, g, g], -1)
    img[tm.hazard] = (220, 40, 40)
    img[tm.unknown] = (40, 60, 200)
    return img


def _team_info(path) -> dict:
    """What the estimation may know besides the sensor data: the survey's ``team.json`` (the hazard
    rules and the stated telemetry sigmas), read and checked by the survey-folder reader (``path``:
    the folder, or its :class:`~heteronav.io.survey_folder.SurveyFolder`). Never the truth:
    ``truth/`` is read only for ``--eval`` and ``--poses truth``."""
    from heteronav.io.survey_folder import SurveyFolder, read_survey_folder

    team = (path if isinstance(path, SurveyFolder) else read_survey_folder(path, check_overlap=False)).team
    info: dict = {}
    if isinstance(team.get("hazard"), dict):
        info["hazard_rules"] = team["hazard"]
    if isinstance(team.get("sensors"), dict) and team["sensors"]:
        info["config"] = {"noise": team["sensors"]}
    if isinstance(team.get("ugv"), dict) and "marker_size_m" in team["ugv"]:
        info["ugv"] = team["ugv"]  # its marker's known size scales the single camera's block
    from heteronav.io.survey_folder import stated_level_ground

    info["ground_level"] = stated_level_ground(team)  # the single camera's level-ground prior
    return info


def _rules(info: dict, rules: HazardRules | None) -> HazardRules:
    if rules is not None:
        return rules
    try:
        return HazardRules(**info["hazard_rules"]) if "hazard_rules" in info else HazardRules()
    except TypeError as exc:
        raise InputError(f"team.json: malformed hazard rules ({exc})") from None


def _terrain_grid(info: dict, poses, camera, resolution_m: float | None) -> GridSpec:
    """The map grid: the shots' ground footprints (plane z = 0), cells of :data:`CELLS_PER_GSD`
    ground sampling distances. ``poses``: the shots' world-from-camera poses."""
    from heteronav.io.survey_folder import ground_footprint

    fps = [fp for fp in (ground_footprint(camera, q) for q in poses) if fp is not None]
    if not fps:
        raise InputError("survey_dir: no shot's footprint reaches the ground")
    p = np.concatenate(fps)
    x0, x1, y0, y1 = p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()
    if resolution_m is None:
        agl = float(np.median([q.translation[2] for q in poses]))
        resolution_m = CELLS_PER_GSD * agl / camera.fx
    from heteronav.mapping.terrain import MAX_CELLS

    cols_f, rows_f = max(np.ceil((x1 - x0) / resolution_m), 1.0), max(np.ceil((y1 - y0) / resolution_m), 1.0)
    if not (np.isfinite(cols_f) and np.isfinite(rows_f)) or max(cols_f, rows_f) > MAX_CELLS or cols_f * rows_f > MAX_CELLS:
        raise InputError(f"--resolution: {resolution_m:g} m over the shots' {x1 - x0:.3g} x {y1 - y0:.3g} m would make "
                         f"{cols_f:.3g} x {rows_f:.3g} cells, over the limit of {MAX_CELLS} cells")
    cols, rows = int(cols_f), int(rows_f)
    return GridSpec((rows, cols), resolution_m, (x0 + resolution_m / 2, y1 - resolution_m / 2))


def _ground_window(info: dict) -> float:
    window = 4 * max((o["size_m"][0] for o in info.get("obstacles", []) if o["kind"] == "pit"), default=0.15)
    return max(window, 0.3)


def _telemetry_sigma(info: dict):
    from heteronav.mapping.frames import TelemetrySigma

    noise = info.get("config", {}).get("noise", {})
    try:
        return TelemetrySigma(float(noise["gps_sigma_m"]), float(noise["altitude_sigma_m"]),
                              float(noise["attitude_sigma_deg"])) if noise else TelemetrySigma()
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"team.json: malformed sensors ({exc!r})") from None


def _build_config(info: dict, window: float) -> TerrainBuildConfig:
    s = _telemetry_sigma(info)
    return TerrainBuildConfig(ground_window_m=window, tie_offset_sigma_m=max(s.altitude_sigma_m, 1e-3),
                              tie_slope_sigma=float(np.tan(np.deg2rad(max(s.attitude_sigma_deg, 0.01)))))


def _ground_control(gcp, sf):
    """The survey's ground control: ``gcp`` (a path), else the folder's ``gcp_list.txt`` if it has one;
    ``gcp=False``: none (:func:`heteronav.io.gcp.survey_ground_control`)."""
    from heteronav.io.gcp import survey_ground_control

    if gcp is False:
        return None
    return survey_ground_control(sf, gcp, name=None if gcp is None else f"--gcp {gcp}")


def _run_single_camera(path: Path, out_dir, *, evaluate: bool, poses: str, resolution_m, rules, geotiff: bool,
                       progress=None, level_ground: bool | None = None, gcp=None, motion=None) -> "TerrainResult":
    """The single-camera branch of :func:`run_terrain`: motion stereo on ``images/`` + telemetry.

    ``motion``: a :class:`~heteronav.mapping.motion_stereo.MotionStereoConfig` to start from
    (default the defaults; its ``level_ground`` is set as :func:`run_terrain` says), for ablations."""
    import dataclasses

    from heteronav.io.survey_folder import read_survey_folder
    from heteronav.io.telemetry import read_telemetry_csv
    from heteronav.mapping.motion_stereo import MotionStereoConfig, terrain_from_shots

    truth = load_truth(path / "truth") if evaluate else None
    sf = read_survey_folder(path, check_overlap=False)  # the folder read and checked once
    camera = sf.cameras[0]
    ensure_output_dir(out_dir, "--out")  # before the motion-stereo work
    records = list(sf.telemetry)
    if poses == "truth":
        by_name = {t.image: t for t in read_telemetry_csv(path / "truth" / "poses.csv")}
        missing = [r.image for r in records if r.image not in by_name]
        if missing:
            raise InputError(f"truth/poses.csv: no record for {missing[0]}")
        records = [by_name[r.image] for r in records]
    info = _team_info(sf)
    rules = _rules(info, rules)
    sigma = _telemetry_sigma(info)
    if poses == "truth":
        from heteronav.mapping.frames import TelemetrySigma

        sigma = TelemetrySigma(1e-4, 1e-4, 0.01)
    wfc = [r.world_from_camera() for r in records]
    grid = _terrain_grid(info, wfc, camera, resolution_m)
    names = [r.image for r in records]
    cfg = _build_config(info, _ground_window(info))

    def image(i):  # decoded lazily, one shot at a time
        return sf.image(i)

    level = info["ground_level"] if level_ground is None else bool(level_ground)
    control = _ground_control(gcp, sf) if poses == "telemetry" else None
    tm, report = terrain_from_shots(image, camera, wfc, grid, rules, sigma=sigma, names=names, build=cfg,
                                    config=dataclasses.replace(motion or MotionStereoConfig(),
                                                               level_ground=level and poses == "telemetry"),
                                    rng=info.get("config", {}).get("seed", 0), progress=progress,
                                    marker=info.get("ugv") if poses == "telemetry" else None, gcp=control)
    ev = evaluate_terrain(tm, path / "truth", truth) if evaluate else None
    with atomic_dir(out_dir, "--out") as stage:
        tm.save_npz(stage / "terrain.npz")
        write_image(stage / "hazard.png", hazard_picture(tm))
        if geotiff:
            write_geotiff(tm, stage / "terrain.tif")
        write_json(stage / "pairs.json", report)
        write_json(stage / "terrain.json", {"grid": grid.to_dict(), "pairs": report["pairs_used"],
                                            "source": "motion_stereo", "disparity": "stereo", "poses": poses,
                                            "pairs_rejected": report["pairs_rejected"], "tie": report["tie"],
                                            "hazard_share": float(tm.hazard.mean()),
                                            "unknown_share": float(tm.unknown.mean()), "rules": rules.__dict__})
        if ev is not None:
            write_json(stage / "eval.json", dict(ev, disparity="stereo", poses=poses, source="motion_stereo",
                                                 ground_control=_gcp_summary(report.get("ground_control"))))
    return TerrainResult(Path(out_dir), report["pairs_used"], tm, ev)


def _gcp_summary(gc: dict | None) -> dict | None:
    """eval.json's ground-control entry: applied or not, and per GCP its residuals (px, ground) and flag."""
    if gc is None:
        return None
    keep = ("name", "views", "residual_px", "residual_ground_m", "residual_up_m", "flagged")
    return {"applied": gc.get("applied"), "reason": gc.get("reason"), "gcps_given": gc.get("gcps_given"),
            "flagged": gc.get("flagged", 0), "shift_m": gc.get("shift_m"), "rotation_deg": gc.get("rotation_deg"),
            "scale": gc.get("scale"), "gcps": [{k: g.get(k) for k in keep} for g in gc.get("gcps") or []]}


def run_terrain(survey_dir, out_dir, *, evaluate: bool = False, disparity: str = "stereo", poses: str = "telemetry",
                resolution_m: float | None = None, rules: HazardRules | None = None,
                geotiff: bool = False, executor=None, progress=None, level_ground: bool | None = None,
                gcp=None) -> TerrainResult:
    """Build the terrain map of a simulated survey folder's ``stereo/`` pairs and write it.

    A folder without rig pairs (a single-camera survey, ``survey --stereo none``) goes through
    motion stereo (:func:`heteronav.mapping.motion_stereo.terrain_from_shots`) on its ``images/``
    and ``telemetry.csv``, and also writes ``pairs.json``: every candidate pair, used or not, with
    its reason.

    Outputs: ``terrain.npz`` (:meth:`TerrainMap.save_npz`), ``hazard.png``, ``terrain.json`` and,
    with ``evaluate``, ``eval.json``. ``disparity="truth"`` uses the simulator's exact disparity
    (to validate the geometry apart from matching); ``poses="truth"`` uses ``truth/poses.csv``.
    ``geotiff`` also writes ``terrain.tif`` (needs the ``geo`` extra; checked before any work).
    ``executor`` (a :class:`heteronav.parallel.Executor`) runs the rig pairs' disparities and
    points, one task per pair, and the fusion, one task per tile
    (:func:`heteronav.mapping.terrain_stream.terrain_from_rig_pairs`: flat memory, the same map as
    :func:`~heteronav.mapping.terrain_build.build_terrain_map`); default this process. The folder
    is read once, through :func:`heteronav.io.survey_folder.read_survey_folder`.
    ``level_ground`` (single-camera surveys only): use the level-ground prior
    (:attr:`heteronav.mapping.motion_stereo.MotionStereoConfig.level_ground`); None (default) takes
    ``team.json``'s ``ground_level`` (off without the key).
    ``gcp`` (single-camera surveys only): a ``gcp_list.txt`` (:mod:`heteronav.io.gcp`) of ground
    control points that fix the adjusted block's datum (:func:`heteronav.mapping.shot_adjust.control_block`);
    None (default) takes the folder's ``gcp_list.txt`` when it has one, False uses none. Per GCP
    residuals go to ``pairs.json`` (``ground_control``) and ``eval.json``.
    """
    if geotiff:
        from heteronav.io.geotiff import require_rasterio

        require_rasterio()  # before any work
    from heteronav.io.telemetry import read_telemetry_csv

    path = Path(survey_dir)
    if disparity not in DISPARITY_SOURCES:
        raise InputError(f"disparity: expected stereo or truth, got {disparity!r}")
    if poses not in ("telemetry", "truth"):
        raise InputError(f"poses: expected telemetry or truth, got {poses!r}")
    scene_json = path / "truth" / "scene.json"
    if evaluate and not scene_json.is_file():
        raise InputError("--eval: the survey has no truth/ folder")
    if not (path / "stereo" / "rig.json").is_file():
        if not (path / "telemetry.csv").is_file() or not (path / "images").is_dir():
            raise InputError(f"survey_dir: {str(path)!r} has neither stereo/rig.json nor images/ and telemetry.csv "
                             f"(not a survey folder)")
        if disparity == "truth":
            raise InputError("--disparity: 'truth' needs the simulator's stereo pairs; this is a single-camera survey")
        return _run_single_camera(path, out_dir, evaluate=evaluate, poses=poses, resolution_m=resolution_m,
                                  rules=rules, geotiff=geotiff, level_ground=level_ground, gcp=gcp)
    if gcp is not None and gcp is not False:
        raise InputError("--gcp: applies to single-camera surveys only (this one has rig pairs)")
    if level_ground:
        raise InputError("--level-ground: applies to single-camera surveys only (this one has rig pairs)")
    truth = load_truth(path / "truth") if evaluate else None  # a broken truth folder fails before the work
    from heteronav.io.survey_folder import read_survey_folder

    sf = read_survey_folder(path, check_overlap=False)  # rig.json, rows, images, sizes: checked once, here
    camera = sf.cameras[0]
    ensure_output_dir(out_dir, "--out")  # before the disparity work
    if poses == "telemetry":
        by_name = {t.image: t for t in sf.telemetry}
    else:
        by_name = {t.image: t for t in read_telemetry_csv(path / "truth" / "poses.csv")}
    info = _team_info(sf)
    rules = _rules(info, rules)
    jobs = []
    for pair in sf.pairs:  # rig pairs only (consecutive-shot pairs are motion stereo)
        tel = by_name.get(pair.left_shot)
        if tel is None:
            raise InputError(f"telemetry: no record for {pair.left_shot}")
        job = {"name": pair.name, "focal_px": pair.focal_px, "baseline_m": pair.baseline_m, "K": camera.K,
               "pose": tel.world_from_camera()}
        if disparity == "truth":
            f = path / "stereo" / f"{pair.name}_disparity.npy"
            if not f.is_file():
                raise InputError(f"stereo/{f.name}: missing (--disparity truth needs the simulator's disparities)")
            shape, dtype = npy_header(f, f"stereo/{f.name}")  # the header only: checked before any work
            if shape != (camera.height, camera.width) or dtype.kind != "f":
                raise InputError(f"stereo/{f.name}: array of shape {shape} ({dtype}) in {str(f)!r}; expected "
                                 f"float disparities of the camera's {camera.height} x {camera.width} px")
            job["disparity"] = str(f)
        else:
            # the ground from half the height above it to half of it below (the range SGBM searches)
            dmax = pair.focal_px * pair.baseline_m / max(tel.z_m * (1 - RELIEF_FRACTION), 1e-6)
            job.update(left=str(pair.left_image), right=str(pair.right_image), max_disp=int(np.ceil(dmax)),
                       min_disp=min_disparity(pair.focal_px, pair.baseline_m, tel.z_m, RELIEF_FRACTION))
        jobs.append(job)
    if not jobs:
        if (path / "telemetry.csv").is_file() and (path / "images").is_dir() and disparity == "stereo":
            return _run_single_camera(path, out_dir, evaluate=evaluate, poses=poses, resolution_m=resolution_m,
                                      rules=rules, geotiff=geotiff)
        raise InputError("survey_dir: no rig stereo pair in stereo/rig.json")
    # The rig's pairs keep their telemetry poses: the tie (terrain_build.tie_config) makes them agree in
    # height, tilt and horizontal position on their overlaps. The left shots' block adjustment on
    # feature tracks (motion_stereo.refine_poses_from_images), done here before, gave the lab the same map
    # with the horizontal tie (flat RMSE 0.46 / 0.47 cm, recall 0.961 / 0.960, precision 0.861 / 0.857)
    # and made the field's worse (a 20-pair crop: centres 0.9 / 1.2 m off instead of 0.4 / 0.6 m, recall
    # 0.74 against 0.82, precision 0.84 against 0.93), as few of its shots make pairs (docs/mapping.md).
    from heteronav.mapping.motion_stereo import match_post
    from heteronav.mapping.terrain_stream import terrain_from_rig_pairs

    grid = _terrain_grid(info, [j["pose"] for j in jobs], camera, resolution_m)
    window = _ground_window(info)
    # median and sub-pixel refinement only on the pixels the points keep (the same values there)
    post = (match_post((camera.height, camera.width), TerrainBuildConfig().max_points_per_pair)
            if disparity == "stereo" else None)
    parent = Path(out_dir).resolve().parent
    parent.mkdir(parents=True, exist_ok=True)  # atomic_dir publishes there anyway
    import tempfile

    # each pair's points go to a temporary folder beside the output (a Dask cluster's workers see it)
    with tempfile.TemporaryDirectory(prefix=".heteronav-terrain-", dir=parent) as work:
        height = float(np.median([j["pose"].translation[2] for j in jobs]))
        tie: dict = {}  # the pairs tied in height, tilt and horizontal position (issue 12, field)
        tm, _ = terrain_from_rig_pairs(jobs, grid, rules, tie_config(_telemetry_sigma(info), height,
                                                                     ground_window_m=window),
                                       executor=executor, work_dir=work,
                                       post=post, progress=progress,
                                       tie_report=tie)
    ev = evaluate_terrain(tm, path / "truth", truth) if evaluate else None
    with atomic_dir(out_dir, "--out") as stage:
        tm.save_npz(stage / "terrain.npz")
        write_image(stage / "hazard.png", hazard_picture(tm))
        if geotiff:
            write_geotiff(tm, stage / "terrain.tif")
        write_json(stage / "terrain.json", {"grid": grid.to_dict(), "pairs": len(jobs), "disparity": disparity,
                                            "poses": poses, "hazard_share": float(tm.hazard.mean()),
                                            "unknown_share": float(tm.unknown.mean()),
                                            "rules": rules.__dict__, "tie": tie or None})
        if ev is not None:
            write_json(stage / "eval.json", dict(ev, disparity=disparity, poses=poses))
    return TerrainResult(Path(out_dir), len(jobs), tm, ev)


__all__ = ["DISPARITY_SOURCES", "TerrainResult", "evaluate_terrain", "hazard_picture", "run_terrain", "write_geotiff"]
