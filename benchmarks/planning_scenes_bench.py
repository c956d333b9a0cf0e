"""Every planner on the built-in scenes (the thesis's table, figs. 5.12-5.18), with the anchors.

Writes ``benchmarks/results/planning_scene_<name>.json`` / ``.md`` per scene and
``planning_scenes.md``, a summary beside the thesis's MATLAB timings.

Run: ``.venv/bin/python benchmarks/planning_scenes_bench.py [scene ...]``
"""

from __future__ import annotations

import sys
from pathlib import Path

from heteronav.io.atomic import write_text
from heteronav.planning.stages import run_bench_planners

RESULTS = Path(__file__).resolve().parent / "results"
#: Thesis timings [s] (MATLAB on a laptop): PRM, A*, DP, proposed, per scene.
THESIS_S = {"scene1": (2.52, 123.0, 23.8, 1.72), "scene2": (2.79, 124.8, 23.4, 1.61),
            "scene3": (2.70, 157.8, 25.2, 1.87), "lab": (4.89, 109.4, 14.6, 3.38)}


def main(scenes) -> None:
    summary = ["# Planners on the built-in scenes", "",
               "Times [s] of our planners (this 2-core shared machine) beside the thesis's (MATLAB, laptop).",
               "PRM and A* run on the occupancy grid (depth-blind, as in the thesis); DP and the image planner",
               "on the terrain / top view. `valid` = no true hazard within the robot radius.", "",
               "| scene | PRM (ours / thesis) | A* | DP | image planner | visibility (ours) | "
               "A* occupancy valid | image valid |", "|---|---|---|---|---|---|---|---|"]
    for name in scenes:
        doc = run_bench_planners(name, RESULTS / f"planning_scene_{name}.json", RESULTS / f"planning_scene_{name}.md")

        def get(p, i):
            return next(e for e in doc["planners"] if e["planner"] == p and e["input"] == i)

        th = THESIS_S.get(name, (float("nan"),) * 4)
        prm, a, dp, img, vis = get("prm", "occupancy"), get("astar", "occupancy"), get("dp", "terrain"), \
            get("image", "terrain"), get("visibility", "terrain")
        summary.append(f"| {name} | {prm['time_s']:.3f} / {th[0]} | {a['time_s']:.3f} / {th[1]} | "
                       f"{dp['time_s']:.3f} / {th[2]} | {img['time_s']:.3f} / {th[3]} | {vis['time_s']:.3f} | "
                       f"{a['valid']} | {img['valid']} |")
    write_text(RESULTS / "planning_scenes.md", "\n".join(summary) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:] or ["scene1", "scene2", "scene3", "lab"])
