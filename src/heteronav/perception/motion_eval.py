"""Moving-object detection from the UAV on simulated frame pairs, scored against the truth.

Each pair: the UAV flies straight and level at the scene's survey altitude and speed (heading
north, so frames are north-up) and takes two frames ``dt_s`` apart; ``n_movers`` movers of the
scene's scale (persons and vehicles, :mod:`heteronav.sim.movers`) walk in straight lines at their
kind's speed in random directions, placed in the middle 60 % of the view. The detector assumes
every mover is person-high, explains away static relief up to the scene's tallest box, and
reports nothing slower than 40 % of a person's walking speed. A mover counts as found
when a detection's ground position lies within its radius plus ``match_tol_m`` of the mover's true
position at the second frame; recall is over movers wider than ``min_width_px`` in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.perception.motion import detect_moving_objects
from heteronav.progress import ProgressHook
from heteronav.sim.movers import KINDS, scene_with_movers, world_scale
from heteronav.sim.render import render
from heteronav.sim.survey import scene_camera


@dataclass(frozen=True)
class MotionPair:
    """One rendered frame pair with its truth (see the module docstring).

    Attributes
    ----------
    frame1, frame2 : (H, W, 3) uint8 ndarray
    pose1, pose2 : Pose
        The camera poses (world from camera).
    xy2_m : (M, 2) ndarray
        The movers' true ground positions at frame 2 (world ENU) [m].
    velocity_m_s : (M, 2) ndarray
    radius_m, speed_m_s : (M,) ndarray
    kinds : tuple of str
    """

    frame1: np.ndarray
    frame2: np.ndarray
    pose1: object
    pose2: object
    xy2_m: np.ndarray
    velocity_m_s: np.ndarray
    radius_m: np.ndarray
    speed_m_s: np.ndarray
    kinds: tuple


#: Detections closer than this many person radii are taken as one object (two people's discs
#: cannot be closer than two radii).
MERGE_RADII = 1.5


def default_camera(scene) -> Camera:
    """The scene's camera at half its resolution (same field of view): the benchmark's camera."""
    full = scene_camera(scene)
    return Camera.from_fov(full.width // 2, full.height // 2, scene.config.camera.hfov_deg)


def motion_pairs(scene, n_pairs: int = 10, n_movers: int = 4, dt_s: float = 0.2, rng=None, camera=None):
    """Render ``n_pairs`` seeded frame pairs with ``n_movers`` movers each (a generator of
    :class:`MotionPair`; the draws are those :func:`evaluate_motion` scores)."""
    gen = np.random.default_rng(rng)
    cfg = scene.config
    cam = default_camera(scene) if camera is None else camera
    alt = cfg.survey.altitude_m
    speed = cfg.survey.speed_m_s
    scale = world_scale(cfg)
    ground = float(np.nanmedian(scene.truth.terrain.elevation))
    z = ground + alt
    gsd = alt / cam.fx
    half_w, half_h = 0.5 * cam.width * gsd, 0.5 * cam.height * gsd
    for _ in range(int(n_pairs)):
        # A camera position whose view (both frames) lies inside the scene.
        cx = gen.uniform(half_w, cfg.width_m - half_w) if cfg.width_m > 2 * half_w else cfg.width_m / 2
        cy = gen.uniform(half_h, cfg.height_m - half_h - speed * dt_s) if cfg.height_m > 2 * half_h + speed * dt_s \
            else cfg.height_m / 2
        p1 = world_from_nadir_camera([cx, cy, z], 0.0, 0.0, np.pi / 2)
        p2 = world_from_nadir_camera([cx, cy + speed * dt_s, z], 0.0, 0.0, np.pi / 2)
        names = ["vehicle" if gen.random() < cfg.movers.vehicle_fraction else "person" for _ in range(int(n_movers))]
        kinds = [KINDS[k] for k in names]
        rad = np.array([kd.radius_m * scale for kd in kinds])
        hei = np.array([kd.height_m * scale for kd in kinds])
        spd = np.array([kd.speed_m_s * scale for kd in kinds])
        head = gen.uniform(-np.pi, np.pi, len(kinds))
        vel = spd[:, None] * np.stack([np.cos(head), np.sin(head)], 1)
        xy1 = np.stack([cx + gen.uniform(-0.6, 0.6, len(kinds)) * half_w,
                        cy + gen.uniform(-0.6, 0.6, len(kinds)) * half_h], 1)
        # Keep movers apart (no overlap), redrawing a few times.
        for _ in range(20):
            d = np.hypot(xy1[:, None, 0] - xy1[None, :, 0], xy1[:, None, 1] - xy1[None, :, 1])
            np.fill_diagonal(d, np.inf)
            bad = np.any(d < 2.5 * (rad[:, None] + rad[None, :]) / 2, axis=1)
            if not bad.any():
                break
            xy1[bad] = np.stack([cx + gen.uniform(-0.6, 0.6, bad.sum()) * half_w,
                                 cy + gen.uniform(-0.6, 0.6, bad.sum()) * half_h], 1)
        xy2 = xy1 + vel * dt_s
        look = int(gen.integers(1 << 30))
        f1 = render(scene_with_movers(scene, xy1, rad, hei, look), cam, p1).image
        f2 = render(scene_with_movers(scene, xy2, rad, hei, look), cam, p2).image
        yield MotionPair(f1, f2, p1, p2, xy2, vel, rad, spd, tuple(names))


def detector_settings(scene, dt_s: float = 0.2, min_width_px: float = 10.0, camera=None) -> dict:
    """The keyword arguments of :func:`detect_moving_objects` the evaluation uses for ``scene``."""
    cfg = scene.config
    cam = default_camera(scene) if camera is None else camera
    scale = world_scale(cfg)
    gsd = cfg.survey.altitude_m / cam.fx
    v_fastest = max(kd.speed_m_s for kd in KINDS.values()) * scale
    return dict(ground_z_m=float(np.nanmedian(scene.truth.terrain.elevation)),
                object_height_m=float(KINDS["person"].height_m * scale),
                max_static_height_m=float(cfg.box_height_m[1]),
                min_speed_m_s=0.4 * KINDS["person"].speed_m_s * scale,
                # the smallest object asked for: a disc min_width_px wide
                min_area_px=int(np.ceil(np.pi * (min_width_px / 2) ** 2)),
                # the fastest kind of mover, with room to spare
                max_disp_px=int(np.ceil(1.5 * v_fastest * dt_s / gsd)) + 2,
                max_speed_m_s=1.5 * v_fastest,
                merge_radius_m=MERGE_RADII * KINDS["person"].radius_m * scale)


def score_pair(pair: MotionPair, dets, gsd_m: float, min_width_px: float = 10.0, match_tol_m: float | None = None):
    """Match detections to the movers wider than ``min_width_px``, one to one: per mover (index,
    width [px], found, relative velocity error or nan, distance to the nearest detection [m]), and
    the detections matched to none.

    The pairs (mover, detection) are taken nearest first; a detection matches one mover at most
    (two touching movers and one detection between them: one found, one missed)."""
    tol = 4 * gsd_m if match_tol_m is None else float(match_tol_m)
    width_px = 2 * pair.radius_m / gsd_m
    asked = [i for i in range(len(pair.kinds)) if width_px[i] > min_width_px]
    used = np.zeros(len(dets), bool)
    match: dict[int, int] = {}
    dist = {i: np.array([np.hypot(*(d.xy_m - pair.xy2_m[i])) for d in dets]) for i in asked}
    cand = sorted((float(dist[i][j]), i, j) for i in asked for j in range(len(dets))
                  if dist[i][j] <= pair.radius_m[i] + tol)
    for _, i, j in cand:
        if i not in match and not used[j]:
            match[i] = j
            used[j] = True
    movers = []
    for i in asked:
        near = float(dist[i].min()) if len(dets) else float("inf")
        if i in match:
            j = match[i]
            err = float(np.hypot(*(dets[j].velocity_m_s - pair.velocity_m_s[i])) / pair.speed_m_s[i])
            movers.append((i, float(width_px[i]), True, err, float(dist[i][j])))
        else:
            movers.append((i, float(width_px[i]), False, float("nan"), near))
    return movers, int((~used).sum())


def evaluate_motion(scene, n_pairs: int = 10, n_movers: int = 4, dt_s: float = 0.2, rng=None,
                    min_width_px: float = 10.0, match_tol_m: float | None = None, camera=None,
                    progress: ProgressHook | None = None) -> dict:
    """Detect movers on ``n_pairs`` rendered frame pairs and score them.

    Parameters
    ----------
    scene : Scene
    n_pairs, n_movers : int
    dt_s : float
        Time between the two frames of a pair [s].
    rng : numpy.random.Generator or int, optional
    min_width_px : float
        Movers narrower than this in the image are left out of the recall.
    match_tol_m : float, optional
        Default: four ground sampling distances.
    camera : Camera, optional
        Default: the scene's camera at half its resolution (same field of view), to keep the
        benchmark cheap.
    progress : ProgressHook, optional

    Returns
    -------
    dict
        ``recall`` (over movers wider than ``min_width_px``), ``movers``, ``found``,
        ``false_detections``, ``velocity_rel_error_median`` / ``_p90`` / ``_max`` (|v_est - v| / |v|
        of the found movers), ``gsd_m``, ``width_px`` (min, max), per-pair rows and ``misses``
        (pair, kind, width [px], distance to the nearest detection [m]).
    """
    cam = default_camera(scene) if camera is None else camera
    gsd = scene.config.survey.altitude_m / cam.fx
    kw = detector_settings(scene, dt_s, min_width_px, cam)
    rows, errs, misses = [], [], []
    found_total = wanted_total = false_total = 0
    widths = []
    if progress is not None:
        progress(0, n_pairs, "motion pairs")
    for k, pair in enumerate(motion_pairs(scene, n_pairs, n_movers, dt_s, rng, cam)):
        dets = detect_moving_objects(pair.frame1, pair.frame2, cam.K, pair.pose2, dt_s,
                                     world_from_camera1=pair.pose1, **kw)
        widths.extend((2 * pair.radius_m / gsd).tolist())
        movers, false = score_pair(pair, dets, gsd, min_width_px, match_tol_m)
        found = sum(m[2] for m in movers)
        errs.extend(m[3] for m in movers if m[2])
        misses.extend({"pair": k, "kind": pair.kinds[m[0]], "width_px": m[1], "nearest_detection_m": m[4]}
                      for m in movers if not m[2])
        wanted_total += len(movers)
        found_total += found
        false_total += false
        rows.append({"pair": k, "movers": len(pair.kinds), "detections": len(dets), "found": int(found)})
        if progress is not None:
            progress(k + 1, n_pairs, "motion pairs")
    e = np.asarray(errs)
    return {
        "scene": scene.name, "pairs": int(n_pairs), "dt_s": dt_s, "gsd_m": gsd, "movers": wanted_total,
        "found": found_total, "recall": found_total / wanted_total if wanted_total else float("nan"),
        "false_detections": false_total,
        "velocity_rel_error_median": float(np.median(e)) if e.size else float("nan"),
        "velocity_rel_error_p90": float(np.percentile(e, 90)) if e.size else float("nan"),
        "velocity_rel_error_max": float(e.max()) if e.size else float("nan"),
        "width_px": [float(min(widths)), float(max(widths))] if widths else [],
        "rows": rows, "misses": misses,
    }
