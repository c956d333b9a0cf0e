"""Paths in the formats other tools read: GeoJSON, CSV and QGroundControl ``.plan`` files.

World coordinates are local ENU metres; a *home* geodetic position (latitude, longitude in degrees,
ellipsoidal height in metres) ties them to WGS84, through :mod:`heteronav.geometry.geodesy`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import as_array, finite, in_range
from heteronav.geometry.geodesy import geodetic_from_enu

#: MAVLink MAV_CMD_NAV_WAYPOINT and MAV_FRAME_GLOBAL_RELATIVE_ALT (altitude relative to home).
MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
#: MAV_AUTOPILOT_ARDUPILOTMEGA and MAV_TYPE_GROUND_ROVER, the defaults of a rover plan.
MAV_AUTOPILOT_ARDUPILOT = 3
MAV_TYPE_GROUND_ROVER = 10
#: Default home: the senseFly Seneca survey's first frame (Ohio), any real place would do.
DEFAULT_HOME = (41.0347606, -83.3054654, 283.8)


@dataclass(frozen=True)
class Home:
    """The geodetic position of the world origin (x = y = z = 0)."""

    lat_deg: float = DEFAULT_HOME[0]
    lon_deg: float = DEFAULT_HOME[1]
    height_m: float = DEFAULT_HOME[2]

    def __post_init__(self) -> None:
        in_range("lat_deg", self.lat_deg, -90.0, 90.0)
        in_range("lon_deg", self.lon_deg, -180.0, 180.0)

    def llh(self) -> np.ndarray:
        return np.array([self.lat_deg, self.lon_deg, self.height_m])


def _lat_lon(xy_m, home: Home) -> np.ndarray:
    xy = finite("xy_m", as_array("xy_m", xy_m, (None, 2)))
    return geodetic_from_enu(np.c_[xy, np.zeros(len(xy))], home.llh())


def path_geojson(xy_m, home: Home = Home(), properties: dict | None = None) -> dict:
    """A GeoJSON FeatureCollection with the path as a LineString (RFC 7946: [lon, lat] order) and
    its waypoints as Points, each with its local x, y [m]."""
    xy = as_array("xy_m", xy_m, (None, 2))
    llh = _lat_lon(xy, home)
    line = [[float(lon), float(lat)] for lat, lon, _ in llh]
    feats = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": line},
              "properties": dict(properties or {})}]
    for i, ((lat, lon, _), (x, y)) in enumerate(zip(llh, xy)):
        feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [float(lon), float(lat)]},
                      "properties": {"index": i, "x_m": float(x), "y_m": float(y)}})
    return {"type": "FeatureCollection", "features": feats}


def path_csv(xy_m, home: Home | None = None) -> str:
    """CSV of the waypoints: ``index,x_m,y_m`` (world ENU), plus ``lat_deg,lon_deg`` with a home."""
    xy = as_array("xy_m", xy_m, (None, 2))
    if home is None:
        rows = ["index,x_m,y_m"] + [f"{i},{x:.5f},{y:.5f}" for i, (x, y) in enumerate(xy)]
    else:
        llh = _lat_lon(xy, home)
        rows = ["index,x_m,y_m,lat_deg,lon_deg"] + [
            f"{i},{x:.5f},{y:.5f},{lat:.9f},{lon:.9f}" for i, ((x, y), (lat, lon, _)) in enumerate(zip(xy, llh))]
    return "\n".join(rows) + "\n"


def qgc_plan(xy_m, home: Home = Home(), acceptance_radius_m: float = 0.1, speed_m_s: float | None = None) -> dict:
    """A QGroundControl ``.plan`` (JSON, ``fileType: Plan``, version 1) for a rover.

    Each waypoint is a ``SimpleItem`` with ``MAV_CMD_NAV_WAYPOINT`` (16) in
    ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3) at altitude 0; ``params`` are MAVLink's
    [hold s, acceptance radius m, pass radius m, yaw deg, lat, lon, alt]. ArduRover and PX4 rovers
    fly it in Auto mode. The planned home position is ``home``.
    """
    in_range("acceptance_radius_m", acceptance_radius_m, 0.0, low_open=True)
    llh = _lat_lon(xy_m, home)
    items = []
    for i, (lat, lon, _) in enumerate(llh):
        items.append({"type": "SimpleItem", "autoContinue": True, "command": MAV_CMD_NAV_WAYPOINT,
                      "doJumpId": i + 1, "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT,
                      "params": [0, acceptance_radius_m, 0, None, float(lat), float(lon), 0],
                      "AMSLAltAboveTerrain": None, "Altitude": 0, "AltitudeMode": 1})
    mission = {"cruiseSpeed": speed_m_s if speed_m_s is not None else 1.0, "firmwareType": MAV_AUTOPILOT_ARDUPILOT,
               "globalPlanAltitudeMode": 1, "hoverSpeed": 1.0, "items": items,
               "plannedHomePosition": [home.lat_deg, home.lon_deg, home.height_m],
               "vehicleType": MAV_TYPE_GROUND_ROVER, "version": 2}
    return {"fileType": "Plan", "groundStation": "heteronav", "version": 1, "mission": mission,
            "geoFence": {"circles": [], "polygons": [], "version": 2}, "rallyPoints": {"points": [], "version": 2}}
