"""What a planner returns: a :class:`Path`, or a falsy :class:`NoPath` that says why."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Literal

import numpy as np


class NoPathReason(str, enum.Enum):
    """Why a planner returned no path."""

    START_OFF_MAP = "start_off_map"
    GOAL_OFF_MAP = "goal_off_map"
    START_BLOCKED = "start_in_obstacle"
    GOAL_BLOCKED = "goal_in_obstacle"
    UNREACHABLE = "unreachable"
    NOT_FOUND = "not_found"


@dataclass(frozen=True)
class Path:
    """A planned path.

    Attributes
    ----------
    planner : str
        Planner name.
    cells : (N, 2) float64 ndarray
        Waypoints as continuous cells (row, col); grid planners give integer values. N >= 1.
    xy_m : (N, 2) float64 ndarray
        The same waypoints in world metres (x, y).
    length_m : float
        Polyline length [m].
    cost : float
        Traversal cost: the cost layer integrated along the path [m x cost]; equals
        ``length_m`` without a cost layer.
    time_s : float
        Planning time [s] (wall clock, excluding argument checks).
    nodes_expanded : int
        Search nodes expanded (grid cells, graph vertices or tree samples, per planner).
    parameters : dict
        The options the planner ran with.
    """

    planner: str
    cells: np.ndarray
    xy_m: np.ndarray
    length_m: float
    cost: float
    time_s: float
    nodes_expanded: int
    parameters: dict = field(default_factory=dict)

    def __bool__(self) -> Literal[True]:  # Literal: type checkers narrow ``Path | NoPath`` on ``if res``
        return True

    @property
    def length_cells(self) -> float:
        """Polyline length in cell units (the MovingAI unit)."""
        d = np.diff(self.cells, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())

    def to_dict(self) -> dict:
        """JSON-ready summary with the waypoints."""
        return {"found": True, "planner": self.planner, "length_m": self.length_m,
                "length_cells": self.length_cells, "cost": self.cost, "time_s": self.time_s,
                "nodes_expanded": self.nodes_expanded, "parameters": dict(self.parameters),
                "waypoints_cells": self.cells.tolist(), "waypoints_xy_m": self.xy_m.tolist()}


@dataclass(frozen=True)
class NoPath:
    """No path: falsy, with the reason.

    Attributes
    ----------
    planner : str
        Planner name.
    reason : NoPathReason
        Machine-readable reason.
    detail : str
        One human-readable line.
    time_s : float
        Time spent [s].
    nodes_expanded : int
        Search nodes expanded before giving up.
    parameters : dict
        The options the planner ran with.
    """

    planner: str
    reason: NoPathReason
    detail: str = ""
    time_s: float = 0.0
    nodes_expanded: int = 0
    parameters: dict = field(default_factory=dict)

    def __bool__(self) -> Literal[False]:
        return False

    def to_dict(self) -> dict:
        return {"found": False, "planner": self.planner, "reason": self.reason.value, "detail": self.detail,
                "time_s": self.time_s, "nodes_expanded": self.nodes_expanded,
                "parameters": dict(self.parameters)}
