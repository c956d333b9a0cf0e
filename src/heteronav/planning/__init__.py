"""Path planning for the UGV: grid maps, every planner behind one :func:`plan`, and independent
validation.

Modules
-------
gridmap        :class:`GridMap` (passable mask, cost, elevation) and :class:`WorldXY`
api            :func:`plan`, the one entry point; :data:`PLANNERS`
result         :class:`Path`, :class:`NoPath`, :class:`NoPathReason`
grid_planners  Dijkstra and A* (compiled core in ``_gridsearch``)
thetastar      Theta* (any-angle)
visibility     visibility graph over inflated, simplified obstacle contours
prm, rrtstar   sampling planners (seeded with ``rng``)
dp             the thesis's dynamic-programming method on the topographic map (fig. 2.6)
image_planner  the thesis's image-based planner (sec. 4.1.1)
validate       independent checker (supercover rasterisation, clearance, slope, step)
mapio          MovingAI ``.map`` / ``.scen`` and occupancy-image readers
bench          MovingAI and scene benchmarks (stage functions behind the CLI)
"""

from heteronav.planning.api import PLANNERS, plan
from heteronav.planning.gridmap import GridMap, WorldXY
from heteronav.planning.result import NoPath, NoPathReason, Path
from heteronav.planning.validate import Validation, Validator, validate

__all__ = ["PLANNERS", "GridMap", "NoPath", "NoPathReason", "Path", "Validation", "Validator", "WorldXY",
           "plan", "validate"]
