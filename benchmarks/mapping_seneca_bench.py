"""Real frames (Seneca, senseFly Swinglet, no truth): pose vs features vs hybrid, their disagreement,
and OpenCV's Stitcher (SCANS) for comparison. Mosaics are written (downscaled) to
``results/mapping_seneca_<method>.jpg``; figures to ``results/mapping_seneca.json`` and ``.md``.

Data: Ohio DOT via OpenDroneMap's odm_data_seneca (CC0).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, machine, write_results  # noqa: E402

from heteronav.io.atomic import atomic_path  # noqa: E402
from heteronav.mapping.register import shift_m  # noqa: E402
from heteronav.mapping.stitch import stitch  # noqa: E402
from heteronav.mapping.stitch_stage import load_jpeg_survey  # noqa: E402

FOLDER = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "aerial" / "seneca" / "images"
PREVIEW_SIDE_PX = 1000


def _write_preview(name: str, rgb: np.ndarray) -> str:
    s = PREVIEW_SIDE_PX / max(rgb.shape[:2])
    small = cv2.resize(rgb, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else rgb
    path = RESULTS / f"mapping_seneca_{name}.jpg"
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
    return path.name


def main() -> int:
    if not FOLDER.is_dir():
        print(f"skipped: {FOLDER} is missing")
        return 0
    sv = load_jpeg_survey(FOLDER)
    out, mos = {}, {}
    for m in ("pose", "features", "hybrid"):
        t0 = time.perf_counter()
        mos[m] = stitch(sv.frames, m, sigma=sv.sigma, rng=7)
        out[m] = {"placed": mos[m].n_placed, "seconds": time.perf_counter() - t0,
                  "resolution_m": mos[m].grid.resolution_m, "preview": _write_preview(m, mos[m].image),
                  "frames": [{"name": p.name, "placed": p.placed, "source": p.source, "reason": p.reason,
                              "n_inliers": p.n_inliers} for p in mos[m].frames]}
    dis = []
    for k, f in enumerate(sv.frames):
        a, b = mos["pose"].frames[k], mos["features"].frames[k]
        dis.append(shift_m(a.ground_from_image, b.ground_from_image, f) if a.placed and b.placed else None)
    t0 = time.perf_counter()
    st = cv2.Stitcher_create(cv2.Stitcher_SCANS)
    status, pano = st.stitch([cv2.cvtColor(f.image, cv2.COLOR_RGB2BGR) for f in sv.frames])
    cv_res = {"status": int(status), "seconds": time.perf_counter() - t0,
              "meaning": {0: "OK", 1: "ERR_NEED_MORE_IMGS", 2: "ERR_HOMOGRAPHY_EST_FAIL",
                          3: "ERR_CAMERA_PARAMS_ADJUST_FAIL"}.get(int(status), "?")}
    if status == 0:
        cv_res["preview"] = _write_preview("opencv_scans", cv2.cvtColor(pano, cv2.COLOR_BGR2RGB))
    names = [f.name for f in sv.frames]
    md = ["# Seneca: real frames, no truth", "",
          f"5 frames at {sv.frames[0].camera.width} px wide (downscaled from 3600), f from EXIF; stated telemetry "
          f"error {sv.sigma.gps_sigma_m:g} m / {sv.sigma.altitude_sigma_m:g} m / {sv.sigma.attitude_sigma_deg:g} deg.", "",
          "| method | placed | time | notes |", "|---|---|---|---|"]
    for m in ("pose", "features", "hybrid"):
        notes = "; ".join(f"{f['name']}: {f['reason']}" for f in out[m]["frames"] if f["reason"]) or "-"
        md.append(f"| {m} | {out[m]['placed']}/5 | {out[m]['seconds']:.1f} s | {notes} |")
    md.append(f"| OpenCV Stitcher (SCANS) | {'all' if status == 0 else 'none'} | {cv_res['seconds']:.1f} s | "
              f"status {status} ({cv_res['meaning']}) |")
    md += ["", "Pose vs features, largest distance at a frame's corners and centre [m]: "
           + ", ".join(f"{n} {d:.1f}" if d is not None else f"{n} - (features did not place it)" for n, d in zip(names, dis)),
           "", "Previews: " + ", ".join(out[m]["preview"] for m in out) + (f", {cv_res['preview']}" if "preview" in cv_res else "")]
    write_results("mapping_seneca", {"machine": machine(), "methods": out, "pose_vs_features_m": dis,
                                     "frames": names, "opencv_scans": cv_res}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
