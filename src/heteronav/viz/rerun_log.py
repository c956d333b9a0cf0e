"""A Rerun recording (``.rrd``) of a whole mission, on one timeline (the ``viz`` extra: rerun-sdk).

:func:`record_mission` is a function over a mission's outputs
(:class:`~heteronav.mission.pipeline.MissionOutputs`) and its survey folder; it logs, in the
world frame of ``docs/conventions.md`` (ENU, z up, metres; ``world`` is declared
``RIGHT_HAND_Z_UP``):

=============================  ===========================================  =================
entity                         what                                         time
=============================  ===========================================  =================
world/shots/<name>             camera pose (Transform3D: world_from_camera)  the shot's t_s
world/shots/<name>/image       Pinhole (K, OpenCV RDF axes) + JPEG shot      the shot's t_s
map/mosaic                     the stitched mosaic (JPEG)                    t_map
map/disparity                  one stereo pair's disparity [px]              t_map
map/elevation                  estimated elevation [m] (NaN -> lowest)       t_map
map/elevation_sigma            its standard deviation [m] (if the map has    t_map
                               a variance layer; 0 where unknown)
map/hazard                     0 free, 1 hazard, 2 unknown (segmentation)    t_map
map/paths/<planner>            each planner's path, in map pixels (u, v)     t_map
                               (Rerun's pixel corner origin: u = col + 0.5)
world/terrain                  elevation as 3-D points (<= 40 000)           t_map
world/paths/<planner>          each planner's path in 3-D on the terrain     t_map
world/ugv                      the UGV's estimated position while driving    t_map + drive t
world/ugv/track                the whole estimated driven track              end of the drive
world/uav                      the UAV during the landing                    t_land + landing t
                               (t_land: the UGV starts tracking its path)
world/uav/trajectory           the whole landing trajectory                  end of the landing
world/uav/ugv_during_landing   the UGV's roof during the landing             t_land + landing t
log/stages/<stage>,            text: each stage's status, each planner's     t_map
log/plans/<planner>            result or its reason for no path
=============================  ===========================================  =================

The timeline ``mission_time`` [s] runs through the stages in order: the survey's own time stamps,
then ``t_map`` (one second after the last shot) for every map product and plan, then the drive
from ``t_map``; the landing runs during the drive, from the moment the UGV (turned toward its path)
starts to track it, as the mission simulates it. Shots are JPEG-encoded at quality 85 and reduced
by an integer factor to at most 640 px wide (K scaled with them), which keeps the default mission's
recording to a few megabytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from heteronav.errors import InputError, MissingExtraError

TIMELINE = "mission_time"
MAX_SHOT_WIDTH_PX = 640
MAX_TERRAIN_POINTS = 40_000
JPEG_QUALITY = 85
#: Hazard classes of map/hazard.
HAZARD_CLASSES = ((0, "free", (60, 160, 60)), (1, "hazard", (220, 40, 40)), (2, "unknown", (120, 120, 120)))


def require_rerun():
    """The ``rerun`` module; a named error when the ``viz`` extra is missing."""
    try:
        import rerun as rr
    except ImportError:
        raise MissingExtraError("rerun-sdk", "viz") from None
    return rr


def check_recording_path(path, name: str = "--rerun") -> Path:
    """Check ``path`` ends in ``.rrd``, its folder can be written and rerun is installed (before work).

    Raises
    ------
    InputError, MissingExtraError
    """
    from heteronav.io.atomic import ensure_writable_file

    p = Path(path)
    if p.suffix.lower() != ".rrd":
        raise InputError(f"{name}: expected a file name ending in .rrd, got {str(p)!r}")
    require_rerun()
    ensure_writable_file(p, name)
    return p


def _jpeg(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB array
        raise InputError("image: cannot JPEG-encode")
    return buf.tobytes()


def _on_terrain(terrain, xy: np.ndarray, lift_m: float = 0.01) -> np.ndarray:
    """(N, 3) points: ``xy`` [m] at the terrain's elevation (nearest cell; 0 off the map or unknown)."""
    z = np.zeros(len(xy))
    if terrain is not None and len(xy):
        rc = terrain.grid.world_to_index(xy)
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < terrain.grid.rows) & (rc[:, 1] >= 0) & (rc[:, 1] < terrain.grid.cols)
        ez = np.full(len(xy), np.nan)
        ez[inside] = terrain.elevation[rc[inside, 0], rc[inside, 1]]
        z = np.where(np.isfinite(ez), ez, 0.0)
    return np.column_stack([xy, z + lift_m])


def record_mission(outputs, survey, path) -> dict:
    """Write the mission's Rerun recording to ``path`` (atomically) and return a summary.

    Parameters
    ----------
    outputs : MissionOutputs
        What the pipeline produced (any of its parts may be None: that part is not logged).
    survey : SurveyFolder or path
        The survey the mission ran on (its images, telemetry and cameras), or its folder.
    path : path-like
        The ``.rrd`` file.

    Returns
    -------
    dict
        ``entities`` (sorted entity paths logged), ``bytes``, ``timeline``.

    Raises
    ------
    MissingExtraError
        Without rerun-sdk (the ``viz`` extra).
    """
    rr = require_rerun()
    from heteronav.io.atomic import atomic_path, read_image
    from heteronav.io.survey_folder import read_survey_folder

    if not hasattr(survey, "telemetry"):
        survey = read_survey_folder(survey, check_overlap=False)
    rec = rr.RecordingStream("heteronav-mission")
    entities: set[str] = set()

    def log(entity, *items, static=False):
        rec.log(entity, *items, static=static)
        entities.add(entity)

    with atomic_path(path) as tmp:
        rec.save(str(tmp))
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # --- survey: camera poses and shots ---
        t_last = 0.0
        for i, (tel, img_path) in enumerate(zip(survey.telemetry, survey.image_paths)):
            cam = survey.cameras[i] if len(survey.cameras) > 1 else survey.cameras[0]
            pose = tel.world_from_camera()
            name = Path(img_path).stem
            rec.set_time(TIMELINE, duration=float(tel.t_s))
            t_last = max(t_last, float(tel.t_s))
            log(f"world/shots/{name}", rr.Transform3D(translation=pose.translation, mat3x3=pose.rotation))
            img = read_image(img_path)
            f = int(np.ceil(img.shape[1] / MAX_SHOT_WIDTH_PX))
            K = np.array(cam.K, float)
            if f > 1:
                img = img[::f, ::f]
                K[:2, :] /= f  # pixel u' = u / f: focal lengths and principal point scale alike
            K[:2, 2] += 0.5  # OpenCV puts (0, 0) at the first pixel's centre, Rerun at its corner
            log(f"world/shots/{name}/image", rr.Pinhole(image_from_camera=K, resolution=[img.shape[1], img.shape[0]],
                                                        camera_xyz=rr.ViewCoordinates.RDF),
                rr.EncodedImage(contents=_jpeg(img), media_type="image/jpeg"))
        t_map = t_last + 1.0
        rec.set_time(TIMELINE, duration=t_map)
        # --- maps ---
        if outputs.mosaic is not None:
            log("map/mosaic", rr.EncodedImage(contents=_jpeg(outputs.mosaic.image), media_type="image/jpeg"))
        if outputs.disparity_preview is not None:
            d = np.asarray(outputs.disparity_preview, np.float32)
            log("map/disparity", rr.Image(np.where(np.isfinite(d), d, 0.0).astype(np.float32), color_model="L"))
        tm = outputs.terrain
        if tm is not None:
            z = np.asarray(tm.elevation, np.float32)
            known = np.isfinite(z)
            low = float(z[known].min()) if known.any() else 0.0
            log("map/elevation", rr.Image(np.where(known, z, low).astype(np.float32), color_model="L"))
            var = getattr(tm, "variance_m2", None)
            if var is not None:  # the fusion's elevation variance, when the map has one
                v = np.asarray(var, np.float32)
                log("map/elevation_sigma", rr.Image(np.sqrt(np.where(np.isfinite(v), v, 0.0)).astype(np.float32),
                                                    color_model="L"))
            cls = np.zeros(tm.grid.shape, np.uint8)
            cls[tm.hazard] = 1
            cls[tm.unknown] = 2
            log("map/hazard", rr.AnnotationContext([(k, label, color) for k, label, color in HAZARD_CLASSES]),
                rr.SegmentationImage(cls))
            step = max(1, int(np.ceil(np.sqrt(known.sum() / MAX_TERRAIN_POINTS))))
            rr_, cc_ = np.mgrid[0:tm.grid.rows:step, 0:tm.grid.cols:step]
            keep = known[rr_, cc_]
            rc = np.column_stack([rr_[keep], cc_[keep]]).astype(float)
            xy = tm.grid.cell_to_world(rc)
            colors = np.array([HAZARD_CLASSES[int(c)][2] for c in cls[rr_[keep], cc_[keep]]], np.uint8) \
                if len(rc) else np.zeros((0, 3), np.uint8)
            log("world/terrain", rr.Points3D(np.column_stack([xy, z[rr_[keep], cc_[keep]]]), colors=colors,
                                             radii=0.35 * step * tm.grid.resolution_m))
        for r in outputs.records:
            level = {"ok": "INFO", "skipped": "WARN", "failed": "ERROR"}.get(r.status, "INFO")
            log(f"log/stages/{r.name}", rr.TextLog(f"{r.name}: {r.status} in {r.seconds:.2f} s {r.message}".strip(), level=level))
        for row in outputs.plans:
            text = (f"{row.planner}: {row.length_m:.3f} m in {row.time_s:.3f} s" if row.found
                    else f"{row.planner}: no path ({row.reason})")
            log(f"log/plans/{row.planner}", rr.TextLog(text, level="INFO" if row.found else "WARN"))
            if row.found and row.xy_m is not None and len(row.xy_m) >= 2:
                xy = np.asarray(row.xy_m, float)
                log(f"world/paths/{row.planner}", rr.LineStrips3D([_on_terrain(tm, xy, 0.02)], labels=[row.planner]))
                if tm is not None:
                    rc = tm.grid.world_to_cell(xy)
                    log(f"map/paths/{row.planner}", rr.LineStrips2D([rc[:, ::-1] + 0.5], labels=[row.planner]))
        # --- the drive ---
        t_end = t_land = t_map
        drive = outputs.drive
        if drive is not None and len(drive.t_s):
            # The UAV arrives over the start as the UGV, turned toward its path, starts to track it.
            k = min(int(getattr(drive, "pre_rotation_steps", 0)), len(drive.t_s) - 1)
            t_land = t_map + float(drive.t_s[k]) - float(drive.t_s[0])
            pose = np.asarray(drive.estimated_pose, float)
            t = t_map + np.asarray(drive.t_s, float) - float(drive.t_s[0])
            pts = _on_terrain(tm, pose[:, :2], 0.05)
            rec.send_columns("world/ugv", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                             columns=rr.Points3D.columns(positions=pts).partition([1] * len(pts)))
            entities.add("world/ugv")
            t_end = float(t[-1])
            rec.set_time(TIMELINE, duration=t_end)
            log("world/ugv/track", rr.LineStrips3D([pts], labels=["UGV driven track (estimated)"]))
        # --- the landing ---
        landing = outputs.landing
        if landing is not None and getattr(landing, "log", None) is not None and len(landing.log):
            from heteronav.mission.landing.loop import COL

            lg = np.asarray(landing.log, float)
            t = t_land + lg[:, COL["t_s"]] - lg[0, COL["t_s"]]
            uav = lg[:, [COL["uav_x_m"], COL["uav_y_m"], COL["uav_z_m"]]]
            ugv = lg[:, [COL["ugv_x_m"], COL["ugv_y_m"], COL["roof_z_m"]]]
            rec.send_columns("world/uav", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                             columns=rr.Points3D.columns(positions=uav).partition([1] * len(uav)))
            rec.send_columns("world/uav/ugv_during_landing", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                             columns=rr.Points3D.columns(positions=ugv).partition([1] * len(ugv)))
            entities.update(("world/uav", "world/uav/ugv_during_landing"))
            rec.set_time(TIMELINE, duration=float(t[-1]))
            log("world/uav/trajectory", rr.LineStrips3D([uav], labels=[f"UAV landing ({landing.status.value})"]))
        rec.flush()
        rec.disconnect()
    size = Path(path).stat().st_size
    return {"entities": sorted(entities), "bytes": int(size), "timeline": TIMELINE}
