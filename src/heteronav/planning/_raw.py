"""What each planner function hands back to :func:`heteronav.planning.api.plan`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Raw:
    """A planner's bare result; :func:`~heteronav.planning.api.plan` turns it into a Path or NoPath.

    Attributes
    ----------
    cells : (N, 2) float64 ndarray or None
        Waypoints in continuous cells (row, col), start first; ``None`` when no path was found.
    cost_cells : float or None
        Path cost in cell units when the planner computed it; ``None`` to let ``plan`` compute it.
    expanded : int
        Nodes expanded.
    params : dict
        Options the planner ran with (after defaults).
    proves_unreachable : bool
        True when the failure is a proof (an exhaustive search), not a sampling miss.
    detail : str
        One line on a failure.
    """

    cells: np.ndarray | None
    cost_cells: float | None
    expanded: int
    params: dict = field(default_factory=dict)
    proves_unreachable: bool = False
    detail: str = ""
