import json

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.geodesy import enu_from_geodetic
from heteronav.io.exchange import Home, path_csv, path_geojson, qgc_plan

PATH = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 25.0]])


def test_geojson_round_trips_through_geodesy():
    home = Home(47.4, 8.5, 400.0)
    doc = json.loads(json.dumps(path_geojson(PATH, home, {"planner": "visibility"})))
    line = doc["features"][0]
    assert line["geometry"]["type"] == "LineString" and line["properties"]["planner"] == "visibility"
    lonlat = np.array(line["geometry"]["coordinates"])
    back = enu_from_geodetic(np.c_[lonlat[:, 1], lonlat[:, 0], np.full(3, 400.0)], home.llh())
    assert np.allclose(back[:, :2], PATH, atol=1e-3)
    # north is +y: the last point is north of the second
    assert lonlat[2, 1] > lonlat[1, 1] and np.isclose(lonlat[2, 0], lonlat[1, 0], atol=1e-9)
    assert len(doc["features"]) == 1 + len(PATH)


def test_qgc_plan_has_mavlink_waypoints():
    plan = qgc_plan(PATH, Home(47.4, 8.5, 400.0), acceptance_radius_m=0.2)
    assert plan["fileType"] == "Plan" and plan["mission"]["vehicleType"] == 10
    items = plan["mission"]["items"]
    assert [it["command"] for it in items] == [16, 16, 16]
    assert all(it["frame"] == 3 and it["params"][1] == 0.2 for it in items)
    assert items[0]["params"][4] == pytest.approx(47.4) and items[0]["params"][5] == pytest.approx(8.5)
    json.dumps(plan)


def test_csv_and_errors():
    text = path_csv(PATH, Home())
    assert text.splitlines()[0] == "index,x_m,y_m,lat_deg,lon_deg" and len(text.splitlines()) == 4
    assert path_csv(PATH).splitlines()[1] == "0,0.00000,0.00000"
    with pytest.raises(InputError, match="xy_m"):
        path_geojson(np.zeros((3, 3)))
    with pytest.raises(InputError, match="lat_deg"):
        Home(95.0, 0.0)


def test_rgb_geotiff_round_trip_or_a_clear_missing_extra(tmp_path):
    from heteronav.errors import MissingExtraError
    from heteronav.geometry import GridSpec
    from heteronav.io.geotiff import write_rgb_geotiff

    grid = GridSpec.covering(2.0, 1.0, 0.1)
    img = np.random.default_rng(0).integers(0, 255, grid.shape + (3,)).astype(np.uint8)
    try:
        import rasterio
    except ImportError:
        with pytest.raises(MissingExtraError, match=r"heteronav\[geo\]"):
            write_rgb_geotiff(img, grid, tmp_path / "m.tif")
        assert not (tmp_path / "m.tif").exists()
        return
    write_rgb_geotiff(img, grid, tmp_path / "m.tif")
    with rasterio.open(tmp_path / "m.tif") as ds:
        assert np.array_equal(np.moveaxis(ds.read(), 0, 2), img)
        assert ds.transform.c == pytest.approx(0.0) and ds.transform.f == pytest.approx(1.0)
