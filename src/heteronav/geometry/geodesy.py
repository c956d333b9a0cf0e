"""WGS84 geodetic coordinates <-> ECEF <-> local ENU metres.

Latitude and longitude are in **degrees** at this boundary (they come from EXIF/XMP tags and GPS
logs), heights in metres above the WGS84 ellipsoid. The local frame is **ENU** (x east, y north,
z up) with its origin at a reference point ``(lat0, lon0, h0)``, the world frame of
``docs/conventions.md``.

The conversion is exact (geodetic -> ECEF -> rotation into the tangent plane at the reference), not
a flat-earth approximation; the inverse uses Bowring's iteration and round-trips to < 1 mm.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from heteronav.checks import as_array, finite
from heteronav.errors import InputError

#: WGS84 semi-major axis [m].
WGS84_A_M = 6378137.0
#: WGS84 flattening.
WGS84_F = 1.0 / 298.257223563
#: First eccentricity squared.
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

#: Fixed-point iterations of the ECEF -> geodetic inverse (converges to < 1e-12 rad in 4).
_INVERSE_ITERATIONS = 6


def _check_llh(name: str, llh: ArrayLike) -> tuple[np.ndarray, bool]:
    arr = np.asarray(llh, dtype=np.float64)
    single = arr.ndim == 1
    arr = as_array(name, np.atleast_2d(arr), (None, 3))
    finite(name, arr)
    if np.any(np.abs(arr[:, 0]) > 90.0):
        raise InputError(f"{name}: latitude must lie in [-90, 90] deg, got {arr[np.abs(arr[:, 0]) > 90, 0][0]}")
    return arr, single


def ecef_from_geodetic(lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike) -> np.ndarray:
    """Earth-centred, earth-fixed coordinates [m] of geodetic points.

    Parameters
    ----------
    lat_deg, lon_deg : (N,) array_like or float
        WGS84 latitude and longitude [deg].
    h_m : (N,) array_like or float
        Height above the ellipsoid [m].

    Returns
    -------
    (N, 3) ndarray
        ECEF x, y, z [m].

    Examples
    --------
    >>> np.round(ecef_from_geodetic(0.0, 0.0, 0.0), 3).tolist()
    [[6378137.0, 0.0, 0.0]]
    """
    lat = np.deg2rad(np.atleast_1d(np.asarray(lat_deg, float)))
    lon = np.deg2rad(np.atleast_1d(np.asarray(lon_deg, float)))
    h = np.atleast_1d(np.asarray(h_m, float))
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    x = (n + h) * np.cos(lat) * np.cos(lon)
    y = (n + h) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * np.sin(lat)
    return np.stack([x, y, z], axis=1)


def geodetic_from_ecef(xyz: ArrayLike) -> np.ndarray:
    """Inverse of :func:`ecef_from_geodetic`: (N, 3) ECEF [m] -> (N, 3) lat [deg], lon [deg], h [m]."""
    p = np.atleast_2d(np.asarray(xyz, float))
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    lon = np.arctan2(y, x)
    r = np.hypot(x, y)
    lat = np.arctan2(z, r * (1.0 - WGS84_E2))
    for _ in range(_INVERSE_ITERATIONS):
        n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        h = np.where(np.abs(np.cos(lat)) > 1e-12, r / np.maximum(np.cos(lat), 1e-300) - n,
                     np.abs(z) - n * (1.0 - WGS84_E2))
        lat = np.arctan2(z, r * (1.0 - WGS84_E2 * n / (n + h)))
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    cl = np.cos(lat)
    h = np.where(np.abs(cl) > 1e-9, r / np.where(np.abs(cl) > 1e-9, cl, 1.0) - n, np.abs(z) - n * (1.0 - WGS84_E2))
    return np.stack([np.rad2deg(lat), np.rad2deg(lon), h], axis=1)


def enu_rotation(lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """(3, 3) rotation ``R_enu_ecef`` taking ECEF vectors into the ENU frame at (lat0, lon0)."""
    la, lo = np.deg2rad(lat0_deg), np.deg2rad(lon0_deg)
    sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def enu_from_geodetic(llh: ArrayLike, origin_llh: ArrayLike) -> np.ndarray:
    """Local ENU metres of geodetic points relative to a reference point.

    Parameters
    ----------
    llh : (N, 3) or (3,) array_like
        Latitude [deg], longitude [deg], ellipsoidal height [m] of each point.
    origin_llh : (3,) array_like
        The reference point (the ENU origin), same units.

    Returns
    -------
    (N, 3) ndarray
        East, north, up [m].

    Raises
    ------
    InputError
        For a wrong shape, a NaN, or a latitude outside [-90, 90].

    Examples
    --------
    >>> o = (41.0, -83.0, 280.0)
    >>> e = enu_from_geodetic([41.0, -83.0 + 1e-3, 280.0], o)[0]
    >>> round(float(e[0]), 2), abs(round(float(e[1]), 3))   # 0.001 deg of longitude at 41 deg N
    (84.14, 0.0)
    """
    pts, _ = _check_llh("llh", llh)
    org, _ = _check_llh("origin_llh", origin_llh)
    if len(org) != 1:
        raise InputError(f"origin_llh: expected one point (3,), got {len(org)}")
    ecef = ecef_from_geodetic(pts[:, 0], pts[:, 1], pts[:, 2])
    ecef0 = ecef_from_geodetic(org[:, 0], org[:, 1], org[:, 2])
    return (ecef - ecef0) @ enu_rotation(org[0, 0], org[0, 1]).T


def geodetic_from_enu(enu: ArrayLike, origin_llh: ArrayLike) -> np.ndarray:
    """Inverse of :func:`enu_from_geodetic`: (N, 3) ENU [m] -> (N, 3) lat [deg], lon [deg], h [m]."""
    e = as_array("enu", np.atleast_2d(np.asarray(enu, float)), (None, 3))
    finite("enu", e)
    org, _ = _check_llh("origin_llh", origin_llh)
    ecef0 = ecef_from_geodetic(org[:, 0], org[:, 1], org[:, 2])
    ecef = e @ enu_rotation(org[0, 0], org[0, 1]) + ecef0
    return geodetic_from_ecef(ecef)


__all__ = ["WGS84_A_M", "WGS84_E2", "WGS84_F", "ecef_from_geodetic", "enu_from_geodetic", "enu_rotation",
           "geodetic_from_ecef", "geodetic_from_enu"]
