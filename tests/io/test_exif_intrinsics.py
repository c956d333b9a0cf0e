"""Focal length from real-camera EXIF: focal-plane resolution, the 35 mm equivalent, the sensor table,
the error that names the tags tried, and damaged EXIF blocks."""

import json
from pathlib import Path

import numpy as np
import pytest
from exif_writer import ASCII, RATIONAL, SHORT, dji_xmp, gps_entries, tiff_bytes, write_jpeg

from heteronav.errors import InputError
from heteronav.io.exif import FULL_FRAME_DIAGONAL_MM, focal_px_from_tags, read_image_tags

SENECA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "aerial" / "seneca" / "images"

# The Seneca camera (Canon PowerShot ELPH 300 HS, 1/2.3-inch): EXIF of the real files gives 4.3 mm and
# 16393.44 px/inch at 4000x3000; Canon states the lens as 24 mm equivalent (the 35 mm tag this camera
# would write). Both tags describe the same lens.
CANON = {"focal_mm": 4.3, "fp_px_per_inch": 16393.44262295082, "f35_mm": 24, "size": (4000, 3000)}


def _lens_entries(focal=None, fp=None, f35=None, size=(4000, 3000)):
    e = [(0xA002, SHORT, [size[0]]), (0xA003, SHORT, [size[1]])]
    if focal is not None:
        e.append((0x920A, RATIONAL, [focal]))
    if fp is not None:
        e += [(0xA20E, RATIONAL, [fp]), (0xA210, SHORT, [2])]
    if f35 is not None:
        e.append((0xA405, SHORT, [f35]))
    return e


def _jpeg(path, model="", image=None, xmp=None, **lens):
    img = np.zeros((30, 40, 3), np.uint8) if image is None else image
    ifd0 = [(0x010F, ASCII, "Maker"), (0x0110, ASCII, model)] if model else []
    tiff = tiff_bytes(ifd0, _lens_entries(**lens), gps_entries(41.03, -83.30, 280.0))
    write_jpeg(path, img, tiff, xmp)
    return path


def test_35mm_equivalent_uses_the_diagonal_and_agrees_with_the_focal_plane_rule(tmp_path):
    c = CANON
    both = read_image_tags(_jpeg(tmp_path / "a.jpg", focal=c["focal_mm"], fp=c["fp_px_per_inch"], f35=c["f35_mm"]))
    f_fp, src_fp = focal_px_from_tags(both, 4000, 3000)
    assert "FocalPlaneXResolution" in src_fp
    assert f_fp == pytest.approx(4.3 * 16393.44262295082 / 25.4, rel=1e-6)
    only35 = read_image_tags(_jpeg(tmp_path / "b.jpg", focal=c["focal_mm"], f35=c["f35_mm"]))
    f_35, src_35 = focal_px_from_tags(only35, 4000, 3000)
    assert "35mm" in src_35 and "diagonal" in src_35
    # the same lens, two tags: the diagonal convention agrees within the tag's 1 mm rounding (here 0.1 %) ...
    assert f_35 == pytest.approx(f_fp, rel=0.005)
    # ... while the 36 mm-width convention would be 4 % short on this 4:3 sensor
    assert abs(24 * 4000 / 36 - f_fp) / f_fp > 0.03
    assert f_35 == pytest.approx(24 * 5000 / FULL_FRAME_DIAGONAL_MM, rel=1e-9)
    # a resized copy (EXIF still says 4000 px) scales with the real width
    assert focal_px_from_tags(only35, 1000, 750)[0] == pytest.approx(f_35 / 4, rel=1e-9)


def test_sensor_table_by_model_tag(tmp_path):
    t = read_image_tags(_jpeg(tmp_path / "p4.jpg", model="FC330", focal=3.61))
    f, src = focal_px_from_tags(t, 4000, 3000)
    assert "sensor table" in src and "FC330" in src
    assert f == pytest.approx(3.61 / 6.17 * 4000, rel=1e-6)


def test_no_usable_focal_length_names_the_tags_and_the_camera_option(tmp_path):
    t = read_image_tags(_jpeg(tmp_path / "x.jpg", model="Unknown Cam", focal=5.0))
    with pytest.raises(InputError) as e:
        focal_px_from_tags(t, 4000, 3000, "x.jpg")
    msg = str(e.value)
    assert msg.startswith("image: x.jpg")
    for word in ("FocalPlaneXResolution", "FocalLengthIn35mmFilm", "sensor table", "Unknown Cam", "--camera camera.json"):
        assert word in msg
    assert "\n" not in msg


def test_every_truncation_of_the_exif_block_is_a_named_input_error(tmp_path):
    tiff = tiff_bytes([(0x0110, ASCII, "FC330")], _lens_entries(focal=4.3, fp=1000.0, f35=24),
                      gps_entries(41.0, -83.0, 280.0))
    import struct

    for n in range(0, len(tiff), 3):
        payload = b"Exif\x00\x00" + tiff[:n]
        p = tmp_path / "t.jpg"
        p.write_bytes(b"\xff\xd8\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + b"\xff\xd9")
        try:
            read_image_tags(p)
        except InputError as exc:
            assert str(exc).startswith("image: ")
    # a pointer past the end of the block (damaged rather than short)
    bad = bytearray(tiff)
    bad[4:8] = (10_000).to_bytes(4, "little")
    payload = b"Exif\x00\x00" + bytes(bad)
    p.write_bytes(b"\xff\xd8\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + b"\xff\xd9")
    with pytest.raises(InputError, match="^image: t.jpg .*damaged EXIF"):
        read_image_tags(p)


@pytest.mark.skipif(not SENECA.is_dir(), reason="../shared/data/aerial/seneca is not present")
def test_seneca_focal_length_from_its_focal_plane_tags():
    t = read_image_tags(SENECA / "IMG_0447.jpg")
    f, src = focal_px_from_tags(t, 3600, 2700)
    assert "FocalPlaneXResolution" in src and f == pytest.approx(2500, rel=0.01)


def _dji_folder(tmp_path, with_35mm: bool):
    """Three overlapping DJI-style JPEGs: FocalLength (+ FocalLengthIn35mmFilm), no focal-plane resolution."""
    rng = np.random.default_rng(0)
    import cv2

    big = cv2.GaussianBlur(rng.integers(0, 255, (300, 600, 3)).astype(np.uint8), (0, 0), 2)
    d = tmp_path / "dji"
    d.mkdir()
    for k in range(3):
        img = np.ascontiguousarray(big[:240, 100 * k:100 * k + 320])
        lens = dict(focal=4.5, f35=24 if with_35mm else None, size=(320, 240))
        tiff = tiff_bytes([(0x0110, ASCII, "FCXXXX")], _lens_entries(**lens),
                          gps_entries(41.0 + 1e-5 * k, -83.0, 280.0))
        write_jpeg(d / f"DJI_{k:04d}.JPG", img, tiff, dji_xmp(0.0, 30.0))
    return d


def test_stitch_accepts_dji_jpegs_with_only_the_35mm_tag(tmp_path):
    from heteronav.mapping.stitch_stage import run_stitch

    d = _dji_folder(tmp_path, with_35mm=True)
    res = run_stitch(d, tmp_path / "out", "pose")
    assert res.placed == 3
    mj = json.loads((tmp_path / "out" / "mosaic.json").read_text())
    assert all(f["width"] == 320 and f["height"] == 240 and f["flags"] == [] for f in mj["frames"])
    assert res.summary == "pose: placed 3/3 frames (0 refined by features, 3 on telemetry alone)"
    assert mj["counts"]["telemetry_only"] == 3 and mj["summary"] == res.summary
    G = np.array(mj["frames"][0]["ground_from_image"])
    # ground sampling = height / focal: 30 m / (24 mm * 400 px / 43.27 mm)
    gsd = np.linalg.norm((G @ [161, 120, 1])[:2] / (G @ [161, 120, 1])[2] - (G @ [160, 120, 1])[:2] / (G @ [160, 120, 1])[2])
    assert gsd == pytest.approx(30.0 / (24 * 400 / FULL_FRAME_DIAGONAL_MM), rel=0.01)


def test_stitch_without_lens_tags_asks_for_a_camera_file_and_uses_it(tmp_path):
    from heteronav.mapping.stitch_stage import run_stitch

    d = _dji_folder(tmp_path, with_35mm=False)
    with pytest.raises(InputError, match="--camera camera.json"):
        run_stitch(d, tmp_path / "out", "pose")
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps({"width": 640, "height": 480, "K": [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]],
                               "dist": [0, 0, 0, 0, 0]}))
    res = run_stitch(d, tmp_path / "out", "pose", camera=cam)      # same aspect, scaled to 320x240
    assert res.placed == 3
    cam.write_text("{}")
    with pytest.raises(InputError, match="^camera.json"):
        run_stitch(d, tmp_path / "out2", "pose", camera=cam)
