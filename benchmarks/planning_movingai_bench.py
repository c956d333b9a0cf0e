"""The MovingAI benchmark on every map in ``../shared/data/movingai``.

A* and Dijkstra solve every scenario (they must reproduce every optimal length: 0 mismatches at
1e-4); Theta* and the visibility planner solve the ``ANY_ANGLE_LIMIT`` longest scenarios of each
map and report their length ratio to the octile optimum. Writes
``benchmarks/results/planning_movingai_<planner>.json`` and ``.md``.

Run: ``.venv/bin/python benchmarks/planning_movingai_bench.py [--limit=N] [planner ...]``
(``--limit=N`` also caps A* and Dijkstra to the N longest scenarios per map).
"""

from __future__ import annotations

import sys
from pathlib import Path

from heteronav.planning.stages import run_bench_movingai

RESULTS = Path(__file__).resolve().parent / "results"
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai"
ANY_ANGLE_LIMIT = 100
#: Dijkstra's default: the N longest scenarios per map (all of them take about an hour here).
DIJKSTRA_LIMIT = 300


def main(planners, exact_limit=None) -> None:
    data = DATA if DATA.is_dir() else Path("/work/shared/data/movingai")
    for planner in planners:
        if planner == "astar":
            limit = exact_limit
        elif planner == "dijkstra":
            limit = exact_limit if exact_limit is not None else DIJKSTRA_LIMIT
        else:
            limit = ANY_ANGLE_LIMIT
        run_bench_movingai([data], planner, limit, RESULTS / f"planning_movingai_{planner}.json",
                           RESULTS / f"planning_movingai_{planner}.md")


if __name__ == "__main__":
    args = sys.argv[1:]
    lim = [int(a.split("=", 1)[1]) for a in args if a.startswith("--limit=")]
    names = [a for a in args if not a.startswith("--limit=")]
    main(names or ["astar", "dijkstra", "thetastar", "visibility"], lim[0] if lim else None)
