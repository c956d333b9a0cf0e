import struct
from pathlib import Path

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.io.exif import parse_xmp, read_image_tags, telemetry_from_tags

SENECA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "aerial" / "seneca" / "images"
# the table of ../shared/data/README.md
EXPECTED = {
    "IMG_0447.jpg": (41.0347606, -83.3054654, 283.8, 67.9, 30.4, -1.4, -2.7),
    "IMG_0448.jpg": (41.0348986, -83.3052120, 290.4, 74.2, 28.9, -1.0, -10.8),
    "IMG_0449.jpg": (41.0350661, -83.3049539, 291.8, 75.8, 38.1, 9.2, 0.9),
    "IMG_0450.jpg": (41.0352376, -83.3046963, 284.5, 69.7, 59.2, 6.9, 5.5),
    "IMG_0451.jpg": (41.0353700, -83.3043805, 287.3, 71.5, 69.1, 6.0, -2.1),
}
needs_seneca = pytest.mark.skipif(not SENECA.is_dir(), reason="../shared/data/aerial/seneca is not present")


@needs_seneca
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_seneca_tags_match_readme(name):
    t = read_image_tags(SENECA / name)
    lat, lon, alt, agl, hdg, pitch, roll = EXPECTED[name]
    assert t.source == "sensefly"
    assert t.lat_deg == pytest.approx(lat, abs=1e-7) and t.lon_deg == pytest.approx(lon, abs=1e-7)
    assert t.gps_alt_m == pytest.approx(alt, abs=0.05)
    assert t.height_agl_m == pytest.approx(agl, abs=0.05)
    assert t.heading_deg == pytest.approx(hdg, abs=0.05)
    assert t.pitch_deg == pytest.approx(pitch, abs=0.05) and t.roll_deg == pytest.approx(roll, abs=0.05)
    # README: 4.3 mm and the pixel pitch give about 2500 px at 3600 px width (EXIF says 4000 px)
    assert t.exif_width_px == 4000
    assert t.focal_px(3600) == pytest.approx(2500, rel=0.01)


@needs_seneca
def test_seneca_telemetry_enu():
    files = sorted(EXPECTED)
    tags = [read_image_tags(SENECA / f) for f in files]
    tel = telemetry_from_tags(tags, files)
    assert tel[0].x_m == pytest.approx(0, abs=1e-6) and tel[0].y_m == pytest.approx(0, abs=1e-6)
    assert tel[0].z_m == pytest.approx(67.87, abs=0.01)
    # the strip runs north-east: the last frame is about 78 m east and 68 m north of the first
    assert 60 < tel[-1].x_m < 95 and 55 < tel[-1].y_m < 80
    # heading 30.4 deg (compass) is ENU yaw 59.6 deg; NED pitch -1.4 deg (nose down) is FLU +1.4 deg
    assert np.rad2deg(tel[0].yaw_rad) == pytest.approx(90 - 30.4386, abs=1e-3)
    assert np.rad2deg(tel[0].pitch_rad) == pytest.approx(1.4035, abs=1e-3)
    assert np.rad2deg(tel[0].roll_rad) == pytest.approx(-2.6523, abs=1e-3)


def test_xmp_attributes_and_elements():
    xmp = (b"http://ns.adobe.com/xap/1.0/\x00<x:xmpmeta><rdf:Description drone-dji:GimbalYawDegree=\"+12.5\" "
           b"drone-dji:RelativeAltitude='+30.1' xmlns:drone-dji='http://www.dji.com/drone-dji/1.0/'>"
           b"<sensefly:Height>67.8</sensefly:Height></rdf:Description></x:xmpmeta>")
    tags = parse_xmp(xmp)
    assert tags["drone-dji:GimbalYawDegree"] == "+12.5"
    assert tags["drone-dji:RelativeAltitude"] == "+30.1"
    assert tags["sensefly:Height"] == "67.8"
    assert not any(k.startswith("xmlns") for k in tags)


def _jpeg_with_gps(tmp_path, lat=(12, 30, 0), south=True):
    # minimal little-endian TIFF: IFD0 with a GPS pointer, GPS IFD with lat/lon
    def rat(vals):
        return b"".join(struct.pack("<II", int(v * 1000), 1000) for v in vals)
    gps_off = 8 + 2 + 12 + 4
    data_off = gps_off + 2 + 4 * 12 + 4
    ifd0 = struct.pack("<H", 1) + struct.pack("<HHII", 0x8825, 4, 1, gps_off) + struct.pack("<I", 0)
    entries = [struct.pack("<HHI4s", 1, 2, 2, (b"S" if south else b"N") + b"\x00\x00\x00"),
               struct.pack("<HHII", 2, 5, 3, data_off),
               struct.pack("<HHI4s", 3, 2, 2, b"E\x00\x00\x00"),
               struct.pack("<HHII", 4, 5, 3, data_off + 24)]
    gps = struct.pack("<H", 4) + b"".join(entries) + struct.pack("<I", 0)
    tiff = b"II*\x00" + struct.pack("<I", 8) + ifd0 + gps + rat(lat) + rat((45, 15, 36))
    app1 = b"Exif\x00\x00" + tiff
    jpg = b"\xff\xd8" + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + b"\xff\xd9"
    p = tmp_path / "gps.jpg"
    p.write_bytes(jpg)
    return p


def test_exif_gps_parsing(tmp_path):
    t = read_image_tags(_jpeg_with_gps(tmp_path))
    assert t.lat_deg == pytest.approx(-12.5) and t.lon_deg == pytest.approx(45 + 15 / 60 + 36 / 3600)
    assert t.source == "exif" and np.isnan(t.height_agl_m)
    with pytest.raises(InputError, match="height above ground"):
        telemetry_from_tags([t], ["gps.jpg"])


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_image_tags(tmp_path / "missing.jpg")
    p = tmp_path / "x.jpg"
    p.write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match="not a JPEG"):
        read_image_tags(p)
    q = tmp_path / "nogps.jpg"
    q.write_bytes(b"\xff\xd8\xff\xd9")
    with pytest.raises(InputError, match="no GPS"):
        read_image_tags(q)
