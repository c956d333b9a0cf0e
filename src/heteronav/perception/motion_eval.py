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

import numpy as np

from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.perception.motion import detect_moving_objects
from heteronav.progress import ProgressHook
from heteronav.sim.movers import KINDS, scene_with_movers, world_scale
from heteronav.sim.render import render
from heteronav.sim.survey import scene_camera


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
        of the found movers), ``gsd_m``, ``width_px`` (min, max) and per-pair rows.
    """
    gen = np.random.default_rng(rng)
    cfg = scene.config
    if camera is None:
        full = scene_camera(scene)
        camera = Camera.from_fov(full.width // 2, full.height // 2, cfg.camera.hfov_deg)
    cam = camera
    alt = cfg.survey.altitude_m
    speed = cfg.survey.speed_m_s
    scale = world_scale(cfg)
    ground = float(np.nanmedian(scene.truth.terrain.elevation))
    z = ground + alt
    gsd = alt / cam.fx
    v_fastest = max(kd.speed_m_s for kd in KINDS.values()) * scale
    tol = 4 * gsd if match_tol_m is None else float(match_tol_m)
    half_w, half_h = 0.5 * cam.width * gsd, 0.5 * cam.height * gsd
    rows, errs = [], []
    found_total = wanted_total = false_total = 0
    widths = []
    if progress is not None:
        progress(0, n_pairs, "motion pairs")
    for k in range(int(n_pairs)):
        # A camera position whose view (both frames) lies inside the scene.
        cx = gen.uniform(half_w, cfg.width_m - half_w) if cfg.width_m > 2 * half_w else cfg.width_m / 2
        cy = gen.uniform(half_h, cfg.height_m - half_h - speed * dt_s) if cfg.height_m > 2 * half_h + speed * dt_s \
            else cfg.height_m / 2
        p1 = world_from_nadir_camera([cx, cy, z], 0.0, 0.0, np.pi / 2)
        p2 = world_from_nadir_camera([cx, cy + speed * dt_s, z], 0.0, 0.0, np.pi / 2)
        kinds = [KINDS["vehicle"] if gen.random() < cfg.movers.vehicle_fraction else KINDS["person"]
                 for _ in range(int(n_movers))]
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
        dets = detect_moving_objects(f1, f2, cam.K, p2, dt_s, ground_z_m=ground,
                                     object_height_m=float(KINDS["person"].height_m * scale),
                                     world_from_camera1=p1, max_static_height_m=float(cfg.box_height_m[1]),
                                     min_speed_m_s=0.4 * KINDS["person"].speed_m_s * scale,
                                     # the smallest object asked for: a disc min_width_px wide
                                     min_area_px=int(np.ceil(np.pi * (min_width_px / 2) ** 2)),
                                     # the fastest kind of mover, with room to spare
                                     max_disp_px=int(np.ceil(1.5 * v_fastest * dt_s / gsd)) + 2)
        width_px = 2 * rad / gsd
        widths.extend(width_px.tolist())
        used = np.zeros(len(dets), bool)
        found = 0
        for i in range(len(kinds)):
            if width_px[i] <= min_width_px:
                continue
            wanted_total += 1
            if not dets:
                continue
            dd = np.array([np.hypot(*(d.xy_m - xy2[i])) for d in dets])
            j = int(np.argmin(dd))
            if dd[j] <= rad[i] + tol:
                found += 1
                used[j] = True
                errs.append(float(np.hypot(*(dets[j].velocity_m_s - vel[i])) / spd[i]))
        found_total += found
        false_total += int((~used).sum())
        rows.append({"pair": k, "movers": len(kinds), "detections": len(dets), "found": found})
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
        "rows": rows,
    }
