"""Terrain maps from the lab survey's stereo pairs against the truth.

Variants: exact (simulator) disparity vs OpenCV SGBM (the stand-in for the stereo module), and
telemetry vs true camera poses (the pairs tied to each other in height, tilt and horizontal
position on their overlaps, ``terrain_build.tie_config``). Writes
``results/mapping_terrain.json`` and ``.md``. About 5 minutes on a loaded 2-core machine.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

from heteronav.mapping.terrain_stage import run_terrain  # noqa: E402
from heteronav.sim import load_scene  # noqa: E402
from heteronav.sim.stage import write_survey  # noqa: E402

VARIANTS = [("truth", "truth"), ("truth", "telemetry"), ("stereo", "truth"), ("stereo", "telemetry")]


def main() -> int:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        survey = Path(tmp) / "lab"
        scene = load_scene("lab")
        t0 = time.perf_counter()
        write_survey(scene, survey)
        render_s = time.perf_counter() - t0
        for disp, poses in VARIANTS:
            t0 = time.perf_counter()
            res = run_terrain(survey, Path(tmp) / f"t_{disp}_{poses}", evaluate=True, disparity=disp, poses=poses)
            rows.append(dict(res.evaluation, disparity=disp, poses=poses, seconds=time.perf_counter() - t0,
                             pairs=res.pairs, resolution_m=res.terrain.grid.resolution_m))
            print(rows[-1], flush=True)
    cm = lambda v: "-" if v is None else f"{100 * v:.2f} cm"  # noqa: E731
    md = ["# Terrain map from stereo (lab scene, 12 rig pairs, 960x720, baseline 6 cm, 1.75 m)", "",
          f"Grid {100 * rows[0]['resolution_m']:.2f} cm/cell over the shots' footprints, scored on the cells over "
          "the scene; hazard limits from the scene (20 deg, 3 cm step, 3 cm pit). Recall counts unknown cells as "
          "missed; 'blocked' counts them as caught. 'telemetry' poses: the pairs tied to each other in height, tilt "
          "and horizontal position on their overlaps, with the stated telemetry errors as priors (issue 12). Times on a shared 2-core machine (load "
          f"average {machine()['load_avg_1m_at_start']} at the end of the run): compare rows, not runs.", "",
          "| disparity | poses | RMSE flat | RMSE hazards | hazard recall | (blocked) | precision | known | "
          "shallowest pit found | lowest hill found | pits / hills missed | time |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['disparity']} | {r['poses']} | {cm(r['rmse_flat_m'])} | {cm(r['rmse_hazard_m'])} | "
                  f"{r['hazard_recall']:.3f} | {r['hazard_recall_blocked']:.3f} | {r['hazard_precision']:.3f} | "
                  f"{100 * r['known_share']:.0f} % | {cm(r['shallowest_pit_detected_m'])} | "
                  f"{cm(r['lowest_hill_detected_m'])} | {r['pits_missed']} / {r['hills_missed']} | {r['seconds']:.1f} s |")
    md += ["", f"Survey rendering took {render_s:.0f} s (not part of the map times)."]
    write_results("mapping_terrain", {"machine": machine(), "rows": rows}, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
