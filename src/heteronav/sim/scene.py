"""A generated scene: the surface the camera sees, its albedo, and the ground truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import TerrainMap
from heteronav.sim.config import SceneConfig, UGVSpec

#: Values of :attr:`SceneTruth.labels`.
LABELS = {"ground": 0, "box": 1, "wall": 2, "hill": 3, "pit": 4, "ugv": 5, "goal": 6}


@dataclass(frozen=True)
class UGVState:
    """The UGV's true planar pose: centre (x, y) [m, world ENU] and heading ``yaw_rad`` (0 = east)."""

    x_m: float
    y_m: float
    yaw_rad: float
    spec: UGVSpec

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    def footprint(self) -> np.ndarray:
        """(4, 2) world corners [m]: front-left, front-right, rear-right, rear-left."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        fwd, left = np.array([c, s]), np.array([-s, c])
        hl, hw = self.spec.length_m / 2, self.spec.width_m / 2
        return np.array([self.xy + hl * fwd + hw * left, self.xy + hl * fwd - hw * left,
                         self.xy - hl * fwd - hw * left, self.xy - hl * fwd + hw * left])


@dataclass(frozen=True)
class Goal:
    """The goal: a circle painted on the ground, centre (x, y) [m] and radius [m]."""

    x_m: float
    y_m: float
    radius_m: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])


@dataclass(frozen=True)
class Obstacle:
    """One generated feature. ``kind`` in {"hill", "pit", "box", "wall"}; ``size_m`` = (a, b)
    is (radius, radius) for hills and pits and (length, width) for boxes and walls; ``height_m`` is
    negative for pits. ``on_line`` marks the ones placed across the UGV-goal line."""

    kind: str
    x_m: float
    y_m: float
    yaw_rad: float
    size_m: tuple[float, float]
    height_m: float
    on_line: bool = False

    def to_dict(self) -> dict:
        return {"kind": self.kind, "x_m": self.x_m, "y_m": self.y_m, "yaw_deg": float(np.rad2deg(self.yaw_rad)),
                "size_m": list(self.size_m), "height_m": self.height_m, "on_line": self.on_line}


@dataclass(frozen=True)
class SceneTruth:
    """Ground truth of a scene, all on ``terrain.grid``.

    Attributes
    ----------
    terrain : TerrainMap
        True ground (without the UGV) with slope, step and the hazard mask: slope above
        ``rules.max_slope_deg``, step above ``rules.max_step_m``, inside a pit deeper than
        ``rules.pit_depth_m``, or on a box or wall.
    labels : (H, W) uint8 ndarray
        Obstacle labels, values in :data:`LABELS`.
    ugv : UGVState
    goal : Goal
    orthophoto : (H, W, 3) uint8 ndarray
        True top view (RGB) of the surface, UGV and marker included.
    obstacles : tuple of Obstacle
    """

    terrain: TerrainMap
    labels: np.ndarray
    ugv: UGVState
    goal: Goal
    orthophoto: np.ndarray
    obstacles: tuple[Obstacle, ...]


@dataclass(frozen=True)
class Scene:
    """What the renderer needs, plus the truth.

    Attributes
    ----------
    config : SceneConfig
    grid : GridSpec
        Terrain grid (north-up).
    surface_m : (H, W) float32 ndarray
        Height of the visible surface [m], UGV included.
    albedo : (Ha, Wa, 3) uint8 ndarray
        Colour of the surface on ``albedo_grid`` (possibly finer than ``grid``).
    albedo_grid : GridSpec
    decal : (8, 8) uint8 ndarray
        The UGV's marker with its quiet zone, drawn exactly by the renderer on the roof; an empty
        (0, 0) array means no marker.
    truth : SceneTruth
    ground_albedo : (Ha, Wa, 3) uint8 ndarray
        The albedo without the UGV, for rendering the UGV elsewhere (see ``render(..., ugv=...)``).
    """

    config: SceneConfig
    grid: GridSpec
    surface_m: np.ndarray
    albedo: np.ndarray
    albedo_grid: GridSpec
    decal: np.ndarray
    truth: SceneTruth
    ground_albedo: np.ndarray

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def roof_z_m(self) -> float:
        """Height of the UGV's roof [m]."""
        rc = self.grid.world_to_index(self.truth.ugv.xy[None])[0]
        return float(self.surface_m[rc[0], rc[1]])

    def decal_params(self) -> np.ndarray:
        """(7,) float64: centre x, y [m], cos and sin of yaw, cell size [m], roof z [m], cells per side."""
        u = self.truth.ugv
        cell = u.spec.marker_size_m / 6.0
        roof = self.roof_z_m if self.decal.size else np.inf  # an empty decal is never drawn
        return np.array([u.x_m, u.y_m, np.cos(u.yaw_rad), np.sin(u.yaw_rad), cell, roof,
                         float(self.decal.shape[0])])

    def to_json(self) -> dict:
        """The scene's truth summary, as written to ``truth/scene.json``."""
        u, g = self.truth.ugv, self.truth.goal
        return {
            "name": self.name,
            "seed": self.config.seed,
            "grid": self.grid.to_dict(),
            "frames": {"world": "ENU, metres", "grid": "north-up, row 0 = north edge; see docs/conventions.md"},
            "ugv": {"x_m": u.x_m, "y_m": u.y_m, "yaw_deg": float(np.rad2deg(u.yaw_rad)),
                    "length_m": u.spec.length_m, "width_m": u.spec.width_m, "height_m": u.spec.height_m,
                    "marker_dict": "DICT_4X4_50", "marker_id": u.spec.marker_id,
                    "marker_size_m": u.spec.marker_size_m, "roof_z_m": self.roof_z_m},
            "goal": {"x_m": g.x_m, "y_m": g.y_m, "radius_m": g.radius_m},
            "hazard_rules": vars(self.truth.terrain.rules),
            "labels": LABELS,
            "obstacles": [o.to_dict() for o in self.truth.obstacles],
            "config": self.config.to_dict(),
        }
