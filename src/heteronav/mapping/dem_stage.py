"""Terrain maps from a DEM file: the hazard rules at DEM scale, and the ``terrain --dem`` stage.

:class:`~heteronav.mapping.terrain.HazardRules`' defaults suit a lab UGV on a centimetre map (3 cm
steps in a 5 cm window). On a DEM with metre cells those windows are below one cell, so
:func:`dem_hazard_rules` scales the window rules to the DEM's cell size (each stated below) and
keeps the slope limit; every field can be overridden on the command line or in a YAML/TOML config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_dir, ensure_output_dir, write_image, write_json
from heteronav.io.dem import Dem, read_dem
from heteronav.mapping.terrain import HazardRules, TerrainMap, terrain_map_from_elevation

#: Slope [deg] whose rise over the step window is the default step limit on a DEM: a step is a
#: hazard only where the ground rises faster than a 35 deg slope would over two cells, so the slope
#: rule (20 deg by default) decides on smooth ground and the step rule catches cliffs and walls.
DEM_STEP_SLOPE_DEG = 35.0


def dem_hazard_rules(resolution_m: float, **overrides) -> HazardRules:
    """Hazard rules for a DEM with ``resolution_m`` cells, with ``overrides`` (HazardRules fields).

    Defaults: ``max_slope_deg`` 20 (as HazardRules); ``slope_window_m`` = one cell (Gaussian
    sigma); ``step_window_m`` = two cells; ``max_step_m`` = ``step_window_m * tan(35 deg)``;
    ``pit_depth_m`` = ``max_step_m`` (unused by DEM maps: pits need the simulator's labels).

    Raises
    ------
    InputError
        On an unknown field or a bad value (the field is named).

    Examples
    --------
    >>> r = dem_hazard_rules(10.0, max_slope_deg=15)
    >>> r.max_slope_deg, r.step_window_m, round(r.max_step_m, 3)
    (15.0, 20.0, 14.004)
    """
    names = {f.name for f in fields(HazardRules)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise InputError(f"{unknown[0]}: not a hazard rule; expected one of {', '.join(sorted(names))}")
    step_window = overrides.get("step_window_m") or 2.0 * resolution_m
    max_step = overrides.get("max_step_m") or step_window * math.tan(math.radians(DEM_STEP_SLOPE_DEG))
    base = {"max_slope_deg": 20.0, "slope_window_m": resolution_m, "step_window_m": step_window,
            "max_step_m": max_step, "pit_depth_m": max_step, "slope_cost_weight": 2.0}
    base.update({k: float(v) for k, v in overrides.items() if v is not None})
    return HazardRules(**base)


def read_rules_config(path) -> dict:
    """Hazard-rule fields from a YAML (``.yaml``/``.yml``) or TOML (``.toml``) file.

    The file holds HazardRules field names at the top level or under a ``hazard`` table, e.g.
    ``max_slope_deg: 15``.

    Raises
    ------
    InputError
        Missing file, parse error, not a mapping, a non-numeric value.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--config: no such file {str(p)!r}")
    text = p.read_text(encoding="utf-8", errors="replace")
    try:
        if p.suffix.lower() == ".toml":
            try:
                import tomllib
            except ImportError:  # Python 3.10
                import tomli as tomllib
            doc = tomllib.loads(text)
        else:
            import yaml

            doc = yaml.safe_load(text)
    except Exception as exc:  # yaml.YAMLError, tomllib.TOMLDecodeError
        raise InputError(f"--config: cannot parse {p.name} ({str(exc).splitlines()[0]})") from None
    if isinstance(doc, dict) and isinstance(doc.get("hazard"), dict):
        doc = doc["hazard"]
    if not isinstance(doc, dict):
        raise InputError(f"--config: {p.name} must hold a mapping of hazard rules")
    out = {}
    for k, v in doc.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{k}: expected a number in {p.name}, got {v!r}")
        out[str(k)] = float(v)
    return out


def rules_for(dem: Dem, config=None, **cli) -> HazardRules:
    """The rules a DEM is mapped with: DEM defaults < config file < command-line values (not None)."""
    merged = read_rules_config(config) if config is not None else {}
    merged.update({k: v for k, v in cli.items() if v is not None})
    return dem_hazard_rules(dem.grid.resolution_m, **merged)


def terrain_from_dem(dem: Dem, rules: HazardRules) -> TerrainMap:
    """Slope, step, roughness, hazard and cost of a DEM (NaN elevation = unknown)."""
    return terrain_map_from_elevation(dem.elevation, dem.grid, rules)


@dataclass(frozen=True)
class DemTerrainResult:
    """What :func:`run_terrain_dem` wrote."""

    terrain: TerrainMap
    dem: Dem
    out_dir: Path
    files: tuple[str, ...]


def run_terrain_dem(dem_path, out_dir, *, resolution_m: float | None = None, crs: str | None = None,
                    config=None, geotiff: bool = False, **rules) -> DemTerrainResult:
    """Read a DEM, derive its terrain map and write ``terrain.npz``, ``hazard.png``, ``terrain.json``.

    Parameters
    ----------
    dem_path : path
        GeoTIFF, ESRI ASCII grid or ``.npy`` (see :func:`heteronav.io.dem.read_dem`).
    out_dir : path
        Written atomically.
    resolution_m : float, optional
        Cell size [m] of a ``.npy``.
    crs : str, optional
        CRS for a file without one.
    config : path, optional
        YAML/TOML file of hazard rules.
    geotiff : bool
        Also write ``terrain.tif`` (elevation, hazard, unknown bands) in the DEM's CRS.
    **rules
        HazardRules fields from the command line (None = not given).
    """
    from heteronav.mapping.terrain_stage import hazard_picture

    ensure_output_dir(out_dir, "--out")  # before the DEM is read
    dem = read_dem(dem_path, resolution_m, crs)
    hz = rules_for(dem, config, **rules)
    tm = terrain_from_dem(dem, hz)
    files = ["terrain.npz", "hazard.png", "terrain.json"]
    with atomic_dir(out_dir, "--out") as stage:
        tm.save_npz(stage / "terrain.npz")
        write_image(stage / "hazard.png", hazard_picture(tm))
        if geotiff:
            _write_dem_geotiff(tm, dem, stage / "terrain.tif")
            files.append("terrain.tif")
        write_json(stage / "terrain.json", {
            "dem": dem.to_dict(), "rules": {f.name: getattr(hz, f.name) for f in fields(hz)},
            "hazard_fraction": float(tm.hazard.mean()), "unknown_fraction": float(tm.unknown.mean()),
            "frame": "grid x, y = the DEM's map coordinates (easting, northing) in metres; z = elevation [m]"})
    return DemTerrainResult(tm, dem, Path(out_dir), tuple(files))


def _write_dem_geotiff(tm: TerrainMap, dem: Dem, path) -> None:
    from heteronav.io.atomic import atomic_path
    from heteronav.io.geotiff import require_rasterio

    rasterio, from_origin = require_rasterio()
    x_min, _, _, y_max = tm.grid.extent_xy
    data = np.stack([tm.elevation, tm.hazard.astype(np.float32), tm.unknown.astype(np.float32)])
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", height=tm.grid.rows, width=tm.grid.cols, count=3,
                           dtype="float32", nodata=np.nan, crs=dem.crs,
                           transform=from_origin(x_min, y_max, tm.grid.resolution_m, tm.grid.resolution_m)) as ds:
            ds.write(data)
            for i, name in enumerate(("elevation_m", "hazard", "unknown")):
                ds.set_band_description(i + 1, name)


__all__ = ["DEM_STEP_SLOPE_DEG", "DemTerrainResult", "dem_hazard_rules", "read_rules_config", "rules_for",
           "run_terrain_dem", "terrain_from_dem"]

