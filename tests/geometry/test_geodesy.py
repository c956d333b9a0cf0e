import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.geodesy import ecef_from_geodetic, enu_from_geodetic, geodetic_from_ecef, geodetic_from_enu


def test_ecef_known_points():
    # equator / prime meridian and the north pole (WGS84 semi-minor axis b = a (1 - f))
    assert np.allclose(ecef_from_geodetic(0, 0, 0), [[6378137.0, 0, 0]])
    assert np.allclose(ecef_from_geodetic(90, 0, 0), [[0, 0, 6356752.314245]], atol=1e-4)
    assert np.allclose(ecef_from_geodetic(0, 90, 100), [[0, 6378237.0, 0]], atol=1e-6)


def test_enu_axes_and_scale():
    o = (41.0, -83.0, 280.0)
    east = enu_from_geodetic([41.0, -82.999, 280.0], o)[0]
    north = enu_from_geodetic([41.001, -83.0, 280.0], o)[0]
    up = enu_from_geodetic([41.0, -83.0, 290.0], o)[0]
    # 0.001 deg: east = (N + h) cos(lat) dlon, north = (M + h) dlat (M: meridian radius of curvature)
    a, e2 = 6378137.0, 0.00669437999014
    lat = np.deg2rad(41.0)
    n = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    m = a * (1 - e2) / (1 - e2 * np.sin(lat) ** 2) ** 1.5
    assert east[0] == pytest.approx((n + 280.0) * np.cos(lat) * np.deg2rad(1e-3), rel=1e-6)
    assert north[1] == pytest.approx((m + 280.0) * np.deg2rad(1e-3), rel=1e-5)
    assert abs(east[1]) < 1e-3 and abs(north[0]) < 1e-9
    assert np.allclose(up, [0, 0, 10], atol=1e-6)


def test_seneca_neighbour_distance_matches_haversine():
    a = (41.0347606, -83.3054654, 283.8)
    b = (41.0348986, -83.3052120, 290.4)
    enu = enu_from_geodetic(b, a)[0]
    # independent check: haversine on a sphere of the local mean radius (agrees to ~0.5 % here)
    r = 6371008.8
    p1, p2 = np.deg2rad(a[0]), np.deg2rad(b[0])
    dl = np.deg2rad(b[1] - a[1])
    h = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    d = 2 * r * np.arcsin(np.sqrt(h))
    assert np.hypot(enu[0], enu[1]) == pytest.approx(d, rel=5e-3)


@settings(max_examples=60, deadline=None)
@given(st.floats(-89.9, 89.9), st.floats(-180, 180), st.floats(-100, 5000),
       st.floats(-5000, 5000), st.floats(-5000, 5000), st.floats(-500, 500))
def test_enu_round_trip(lat0, lon0, h0, e, n, u):
    o = (lat0, lon0, h0)
    llh = geodetic_from_enu([[e, n, u]], o)
    back = enu_from_geodetic(llh, o)
    assert np.allclose(back, [[e, n, u]], atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.floats(-90, 90), st.floats(-180, 180), st.floats(-1000, 1e5))
def test_ecef_round_trip(lat, lon, h):
    llh = geodetic_from_ecef(ecef_from_geodetic(lat, lon, h))[0]
    assert llh[0] == pytest.approx(lat, abs=1e-9)
    assert llh[2] == pytest.approx(h, abs=1e-5)
    if abs(lat) < 89.999:
        assert np.cos(np.deg2rad(llh[1] - lon)) == pytest.approx(1.0, abs=1e-12)


def test_bad_input():
    with pytest.raises(InputError, match="llh"):
        enu_from_geodetic([[np.nan, 0, 0]], (0, 0, 0))
    with pytest.raises(InputError, match="latitude"):
        enu_from_geodetic([[91, 0, 0]], (0, 0, 0))
    with pytest.raises(InputError, match="origin_llh"):
        enu_from_geodetic([[1, 0, 0]], [[0, 0, 0], [1, 1, 1]])
