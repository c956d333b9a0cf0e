"""Terrain maps: elevation and the layers derived from it (slope, step, roughness, hazard, cost).

All layers share one :class:`~heteronav.geometry.grid.GridSpec` (north-up, row 0 = north edge).
The same derivation serves the simulator's ground truth and the maps built from stereo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from heteronav.checks import positive
from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec

#: Largest terrain map read from a file [cells per layer]: 16 million (4000 x 4000).
MAX_CELLS = 16_000_000


@dataclass(frozen=True)
class HazardRules:
    """What a UGV cannot cross. Defaults suit a small lab UGV (about 0.3 m long, 4 cm wheels).

    Parameters
    ----------
    max_slope_deg : float
        Steepest traversable slope [deg]; default 20.
    max_step_m : float
        Highest traversable step within ``step_window_m`` [m]; default 0.03 (about the wheel radius).
    step_window_m : float
        Width of the square window over which a step is measured [m]; default 0.05.
    slope_window_m : float
        Smoothing scale (Gaussian sigma) of the slope estimate [m]; default 0.02.
    pit_depth_m : float
        A pit cell is a hazard where the pit is deeper than this below the surrounding ground [m];
        default 0.03.
    slope_cost_weight : float
        Traversal cost is ``1 + weight * slope / max_slope`` on safe cells; default 2.
    """

    max_slope_deg: float = 20.0
    max_step_m: float = 0.03
    step_window_m: float = 0.05
    slope_window_m: float = 0.02
    pit_depth_m: float = 0.03
    slope_cost_weight: float = 2.0

    def __post_init__(self) -> None:
        for name in ("max_slope_deg", "max_step_m", "step_window_m", "slope_window_m", "pit_depth_m"):
            positive(name, getattr(self, name))
        if not 0 < self.max_slope_deg < 90:
            raise InputError(f"max_slope_deg: expected a value in (0, 90), got {self.max_slope_deg}")


@dataclass(frozen=True)
class TerrainMap:
    """Layers on one grid.

    Attributes
    ----------
    grid : GridSpec
        Shape, resolution [m/cell] and origin.
    elevation : (H, W) float32 ndarray
        Height above the world datum z = 0 [m]; NaN where unknown.
    slope_rad : (H, W) float32 ndarray
        Local slope magnitude [rad].
    step_m : (H, W) float32 ndarray
        Max - min elevation within the step window [m].
    roughness_m : (H, W) float32 ndarray
        Standard deviation of elevation about its local mean [m].
    hazard : (H, W) bool ndarray
        True where the UGV must not go (slope, step or pit); excludes unknown cells.
    unknown : (H, W) bool ndarray
        True where the elevation was never observed.
    cost : (H, W) float32 ndarray
        Traversal cost >= 1 per metre on safe cells; inf on hazard and unknown cells.
    rules : HazardRules
        The limits the hazard was derived with.
    variance_m2 : (H, W) float32 ndarray or None
        Variance of each cell's elevation from the fusion [m^2] (inverse-variance fusion of the
        stereo points' depth errors, as elevation_mapping keeps it); NaN where unknown; None for a
        map that has no such layer (the truth, a map from an elevation raster).
    """

    grid: GridSpec
    elevation: np.ndarray
    slope_rad: np.ndarray
    step_m: np.ndarray
    roughness_m: np.ndarray
    hazard: np.ndarray
    unknown: np.ndarray
    cost: np.ndarray
    rules: HazardRules = field(default_factory=HazardRules)
    variance_m2: np.ndarray | None = None

    @property
    def blocked(self) -> np.ndarray:
        """Hazard or unknown: what planners avoid by default."""
        return self.hazard | self.unknown

    def save_npz(self, path) -> None:
        """Write every layer and the grid to ``path`` (.npz), atomically."""
        from heteronav.io.atomic import atomic_path

        extra = {} if self.variance_m2 is None else {"variance_m2": self.variance_m2}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh, **extra, elevation=self.elevation, slope_rad=self.slope_rad, step_m=self.step_m,
                    roughness_m=self.roughness_m, hazard=self.hazard, unknown=self.unknown, cost=self.cost,
                    shape=np.array(self.grid.shape), resolution_m=self.grid.resolution_m,
                    origin_xy=np.array(self.grid.origin_xy),
                    rules=np.array([self.rules.max_slope_deg, self.rules.max_step_m, self.rules.step_window_m,
                                    self.rules.slope_window_m, self.rules.pit_depth_m, self.rules.slope_cost_weight]))

    @classmethod
    def load_npz(cls, path, max_cells: int = MAX_CELLS) -> "TerrainMap":
        """Read a map written by :meth:`save_npz`, checking it before anything large is allocated.

        Every array's declared size is checked from its header (at most ``max_cells`` cells per
        layer), every layer must have the grid's shape, the grid and rules must be finite and in
        range, and ``cost`` must be >= 1 or infinite.

        Raises
        ------
        InputError
            Naming ``map``, the file and the field.
        """
        from heteronav.checks import finite, whole_number
        from heteronav.io.arrays import read_npz

        where = repr(str(path))
        layers = ("elevation", "slope_rad", "step_m", "roughness_m", "hazard", "unknown", "cost")
        need = dict.fromkeys(layers, 2) | {"shape": 1, "resolution_m": 0, "origin_xy": 1, "rules": 1}
        d = read_npz(path, "map", need, max_bytes=8 * int(max_cells) + 4096, max_total_bytes=64 * int(max_cells) + 4096)
        try:
            if d["shape"].shape != (2,) or d["origin_xy"].shape != (2,) or d["rules"].shape != (6,):
                raise InputError("shape, origin_xy and rules: expected 2, 2 and 6 values")
            shape = (whole_number("shape", d["shape"][0]), whole_number("shape", d["shape"][1]))
            if shape[0] * shape[1] > max_cells:
                raise InputError(f"shape: {shape[0]} x {shape[1]} cells, over the limit of {max_cells}")
            grid = GridSpec(shape, positive("resolution_m", d["resolution_m"]),
                            tuple(finite("origin_xy", d["origin_xy"].astype(float))))
            rules = HazardRules(*[float(v) for v in finite("rules", d["rules"].astype(float))])
            for k in layers:
                if d[k].shape != shape:
                    raise InputError(f"{k}: expected shape {shape}, got {d[k].shape}")
                want = np.bool_ if k in ("hazard", "unknown") else np.floating
                if not np.issubdtype(d[k].dtype, want):
                    raise InputError(f"{k}: expected {'bool' if want is np.bool_ else 'float'} cells, got {d[k].dtype}")
            cost = d["cost"]
            if np.any(np.isnan(cost)) or np.any(cost < 1):
                raise InputError("cost: expected values >= 1 or inf, got NaN or less than 1")
            variance = d.get("variance_m2")  # optional layer (maps fused from stereo points)
            if variance is not None and (variance.shape != shape or not np.issubdtype(variance.dtype, np.floating)):
                raise InputError(f"variance_m2: expected float cells of shape {shape}, got {variance.dtype} {variance.shape}")
        except InputError as exc:
            raise InputError(f"map: {where}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise InputError(f"map: {where}: malformed terrain map ({exc})") from None
        return cls(grid, d["elevation"], d["slope_rad"], d["step_m"], d["roughness_m"], d["hazard"],
                   d["unknown"], cost, rules, variance)


def slope_step_roughness(elevation: np.ndarray, resolution_m: float, rules: HazardRules):
    """Slope [rad], step [m] and roughness [m] of a complete (H, W) elevation grid [m]."""
    z = elevation.astype(np.float64)
    sigma = max(rules.slope_window_m / resolution_m, 0.5)
    zs = ndimage.gaussian_filter(z, sigma, mode="nearest")
    gy, gx = np.gradient(zs, resolution_m)
    slope = np.arctan(np.hypot(gx, gy))
    win = max(int(round(rules.step_window_m / resolution_m)), 2)
    step = ndimage.maximum_filter(z, size=win, mode="nearest") - ndimage.minimum_filter(z, size=win, mode="nearest")
    mean = ndimage.uniform_filter(z, size=win, mode="nearest")
    mean_sq = ndimage.uniform_filter(z * z, size=win, mode="nearest")
    rough = np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))
    return slope.astype(np.float32), step.astype(np.float32), rough.astype(np.float32)


def terrain_map_from_elevation(elevation, grid: GridSpec, rules: HazardRules | None = None,
                               extra_hazard: np.ndarray | None = None, unknown: np.ndarray | None = None,
                               variance_m2: np.ndarray | None = None) -> TerrainMap:
    """Derive slope, step, roughness, hazard and cost from an elevation grid.

    Parameters
    ----------
    elevation : (H, W) array_like
        Elevation [m]; NaN marks unknown cells (they are filled by the nearest known value for the
        derivatives, and flagged in ``unknown``).
    grid : GridSpec
        Grid of the elevation; its shape must match.
    rules : HazardRules, optional
        Limits; defaults to :class:`HazardRules`.
    extra_hazard : (H, W) bool ndarray, optional
        Cells that are hazards for a reason elevation alone cannot show (e.g. inside a known pit).
    unknown : (H, W) bool ndarray, optional
        Extra unknown cells, in addition to NaN elevation.
    variance_m2 : (H, W) array_like, optional
        The elevation's variance [m^2], kept as the map's ``variance_m2`` layer (NaN where unknown).

    Returns
    -------
    TerrainMap

    Raises
    ------
    InputError
        On a shape mismatch or an elevation with no known cell.
    """
    rules = rules or HazardRules()
    z = np.asarray(elevation, dtype=np.float64)
    if z.shape != grid.shape:
        raise InputError(f"elevation: expected shape {grid.shape} (the grid's), got {z.shape}")
    unk = ~np.isfinite(z)
    if unknown is not None:
        unk |= np.asarray(unknown, bool)
    if unk.all():
        raise InputError("elevation: no known cell")
    if unk.any():
        idx = ndimage.distance_transform_edt(unk, return_distances=False, return_indices=True)
        z = z[tuple(idx)]
    slope, step, rough = slope_step_roughness(z, grid.resolution_m, rules)
    hazard = (slope > np.deg2rad(rules.max_slope_deg)) | (step > rules.max_step_m)
    if extra_hazard is not None:
        extra = np.asarray(extra_hazard, bool)
        if extra.shape != grid.shape:
            raise InputError(f"extra_hazard: expected shape {grid.shape}, got {extra.shape}")
        hazard |= extra
    hazard &= ~unk
    cost = (1.0 + rules.slope_cost_weight * slope / np.deg2rad(rules.max_slope_deg)).astype(np.float32)
    cost[hazard | unk] = np.inf
    elev_out = z.astype(np.float32)
    elev_out[unk] = np.nan
    var = None
    if variance_m2 is not None:
        var = np.asarray(variance_m2, np.float32).copy()
        if var.shape != grid.shape:
            raise InputError(f"variance_m2: expected shape {grid.shape}, got {var.shape}")
        var[unk] = np.nan
    return TerrainMap(grid, elev_out, slope, step, rough, hazard, unk, cost, rules, var)
