"""The MovingAI benchmark on every map in ``../shared/data/movingai``.

A* and Dijkstra solve every scenario (they must reproduce every optimal length: 0 mismatches at
1e-4); Theta* and the visibility planner solve the ``ANY_ANGLE_LIMIT`` longest scenarios of each
map and report their length ratio to the octile optimum. Writes
``benchmarks/results/planning_movingai_<planner>.json`` and ``.md``.

Run: ``.venv/bin/python benchmarks/planning_movingai_bench.py [planner ...]``
"""

from __future__ import annotations

import sys
from pathlib import Path

from heteronav.planning.stages import run_bench_movingai

RESULTS = Path(__file__).resolve().parent / "results"
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai"
ANY_ANGLE_LIMIT = 100


def main(planners) -> None:
    data = DATA if DATA.is_dir() else Path("/work/shared/data/movingai")
    for planner in planners:
        limit = None if planner in ("astar", "dijkstra") else ANY_ANGLE_LIMIT
        run_bench_movingai([data], planner, limit, RESULTS / f"planning_movingai_{planner}.json",
                           RESULTS / f"planning_movingai_{planner}.md")


if __name__ == "__main__":
    main(sys.argv[1:] or ["astar", "dijkstra", "thetastar", "visibility"])
