"""Mapping: stitching (pose, features, hybrid) and terrain maps (elevation, slope, hazards, cost)."""

from heteronav.mapping.terrain import HazardRules, TerrainMap, terrain_map_from_elevation

__all__ = ["HazardRules", "TerrainMap", "terrain_map_from_elevation"]
