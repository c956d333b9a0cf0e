"""Reference implementations timed side by side with ours (benchmarks only).

Each anchor runs where its package is installed (``pip install 'heteronav[bench]'``); the
benchmarks list the missing ones. Their rules differ from ours and are stated with every result:

* ``pyastar2d``: 8-connected A* that charges the cell weight (1) for a diagonal step too, and cuts
  corners; so its lengths are not octile lengths.
* ``skimage.graph.MCP_Geometric``: Dijkstra-like minimum-cost path, diagonal step sqrt(2) times the
  mean cost, corners cut.
* ``ompl`` PRM and RRT*: continuous planners run for a fixed time budget, with states checked at
  the cell level and motions checked by OMPL's own sampling (not our supercover test).
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass

import numpy as np

from heteronav.planning.gridmap import GridMap

#: Time budget of the OMPL planners [s].
OMPL_BUDGET_S = 1.0


@dataclass(frozen=True)
class AnchorResult:
    """One anchor's run: name, rules, time [s], (N, 2) cells (row, col) or None, length [cells]."""

    name: str
    rules: str
    time_s: float
    cells: np.ndarray | None
    length_cells: float


def _length(cells: np.ndarray | None) -> float:
    if cells is None or len(cells) < 2:
        return 0.0
    d = np.diff(np.asarray(cells, np.float64), axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


def run_pyastar2d(gmap: GridMap, start, goal) -> AnchorResult:
    """pyastar2d on weights 1 (free) / inf (blocked), diagonals allowed."""
    import pyastar2d

    w = np.where(gmap.passable, 1.0, np.inf).astype(np.float32)
    t0 = time.perf_counter()
    path = pyastar2d.astar_path(w, tuple(start), tuple(goal), allow_diagonal=True)
    dt = time.perf_counter() - t0
    cells = None if path is None else np.asarray(path, np.float64)
    return AnchorResult("pyastar2d", "8-connected, diagonal cost 1, corners cut", dt, cells, _length(cells))


def run_skimage_mcp(gmap: GridMap, start, goal) -> AnchorResult:
    """scikit-image ``MCP_Geometric`` on cost 1 (free) / inf (blocked)."""
    from skimage.graph import MCP_Geometric

    costs = np.where(gmap.passable, 1.0, np.inf)
    t0 = time.perf_counter()
    mcp = MCP_Geometric(costs, fully_connected=True)
    cum, _ = mcp.find_costs([tuple(start)], [tuple(goal)])
    cells = None
    if np.isfinite(cum[tuple(goal)]):
        cells = np.asarray(mcp.traceback(tuple(goal)), np.float64)
    dt = time.perf_counter() - t0
    return AnchorResult("skimage.MCP_Geometric", "8-connected, diagonal sqrt(2), corners cut", dt, cells,
                        _length(cells))


def _run_ompl(gmap: GridMap, start, goal, which: str) -> AnchorResult:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    rows, cols = gmap.shape
    passable = gmap.passable
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, 0.0)
    bounds.setHigh(0, float(rows - 1))
    bounds.setLow(1, 0.0)
    bounds.setHigh(1, float(cols - 1))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)

    def valid(state) -> bool:
        r, c = int(state[0] + 0.5), int(state[1] + 0.5)
        return 0 <= r < rows and 0 <= c < cols and bool(passable[r, c])

    ss.setStateValidityChecker(valid)
    s = space.allocState()
    s[0], s[1] = float(start[0]), float(start[1])
    g = space.allocState()
    g[0], g[1] = float(goal[0]), float(goal[1])
    ss.setStartAndGoalStates(s, g)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(0.5 / max(rows, cols))
    ss.setPlanner(og.PRM(si) if which == "PRM" else og.RRTstar(si))
    t0 = time.perf_counter()
    solved = ss.solve(OMPL_BUDGET_S)
    dt = time.perf_counter() - t0
    cells = None
    if solved and ss.haveExactSolutionPath():
        states = ss.getSolutionPath().getStates()
        cells = np.array([[st[0], st[1]] for st in states], np.float64)
    return AnchorResult(f"ompl.{which}", f"continuous, {OMPL_BUDGET_S:g} s budget, motions checked by OMPL sampling",
                        dt, cells, _length(cells))


def run_ompl_prm(gmap: GridMap, start, goal) -> AnchorResult:
    """OMPL PRM for :data:`OMPL_BUDGET_S` seconds."""
    return _run_ompl(gmap, start, goal, "PRM")


def run_ompl_rrtstar(gmap: GridMap, start, goal) -> AnchorResult:
    """OMPL RRT* for :data:`OMPL_BUDGET_S` seconds."""
    return _run_ompl(gmap, start, goal, "RRTstar")


def available_anchors(grid_only: bool = False):
    """The anchor functions whose packages are installed (OMPL left out with ``grid_only``)."""
    out = []
    if importlib.util.find_spec("pyastar2d") is not None:
        out.append(run_pyastar2d)
    if importlib.util.find_spec("skimage") is not None:
        out.append(run_skimage_mcp)
    if not grid_only and importlib.util.find_spec("ompl") is not None:
        out.extend([run_ompl_prm, run_ompl_rrtstar])
    return out


def missing_anchors() -> list[str]:
    """Names of the anchor packages that are not installed."""
    return [name for name, mod in (("pyastar2d", "pyastar2d"), ("scikit-image", "skimage"), ("ompl", "ompl"))
            if importlib.util.find_spec(mod) is None]
