"""Every reader hardened for issue 16, fed random bytes, truncations and random field values:
the result is either a valid value or an ``InputError`` (a one-line message naming the argument),
never another exception, a hang or a huge allocation."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError

FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                      st.sampled_from([1e300, -1e300, 0, -1, 2.7]))


def _named(exc: InputError, *names: str) -> None:
    msg = str(exc)
    assert "\n" not in msg and any(msg.startswith(n) for n in names), msg


def _valid_terrain_npz(tmp_path):
    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.terrain import terrain_map_from_elevation

    z = np.random.default_rng(0).normal(0, 0.01, (12, 10)).astype(np.float32)
    tm = terrain_map_from_elevation(z, GridSpec((12, 10), 0.05, (0.025, 0.575)))
    p = tmp_path / "terrain.npz"
    tm.save_npz(p)
    return p, tm


def test_a_valid_terrain_map_round_trips(tmp_path):
    from heteronav.mapping.terrain import TerrainMap

    p, tm = _valid_terrain_npz(tmp_path)
    back = TerrainMap.load_npz(p)
    assert back.grid == tm.grid and np.array_equal(back.hazard, tm.hazard)
    assert np.array_equal(back.elevation, tm.elevation, equal_nan=True)


@FUZZ
@given(data=st.data())
def test_terrain_npz_truncated_or_damaged_is_a_named_error(tmp_path, data):
    from heteronav.mapping.terrain import TerrainMap

    p, _ = _valid_terrain_npz(tmp_path)
    raw = p.read_bytes()
    cut = data.draw(st.integers(0, len(raw) - 1))
    flips = data.draw(st.lists(st.integers(0, len(raw) - 1), max_size=4))
    damaged = bytearray(raw[:cut] if data.draw(st.booleans()) else raw)
    for i in flips:
        if i < len(damaged):
            damaged[i] ^= 0xFF
    q = tmp_path / "bad.npz"
    q.write_bytes(bytes(damaged))
    try:
        TerrainMap.load_npz(q)  # a flip in a data byte of a float layer may still be a valid map
    except InputError as exc:
        _named(exc, "map:")


@FUZZ
@given(blob=st.binary(max_size=2000))
def test_terrain_npz_random_bytes_are_a_named_error(tmp_path, blob):
    from heteronav.planning.mapio import read_terrain_map

    q = tmp_path / "random.npz"
    q.write_bytes(blob)
    with pytest.raises(InputError) as info:
        read_terrain_map(q)
    _named(info.value, "map:")


def test_declared_sizes_are_checked_before_allocating(tmp_path):
    """A 1 KB archive that declares a 16 GiB array is refused from its header."""
    import zipfile

    from heteronav.io.arrays import read_npz, read_npy
    from heteronav.mapping.terrain import TerrainMap

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (65536, 32768)})
    header = buf.getvalue()
    q = tmp_path / "huge.npz"
    with zipfile.ZipFile(q, "w") as zf:
        zf.writestr("elevation.npy", b"\x93NUMPY\x01\x00" + header[8:] + b"\0" * 64)
    assert q.stat().st_size < 2000
    with pytest.raises(InputError, match="declares 17179869184 bytes"):
        TerrainMap.load_npz(q)
    with pytest.raises(InputError, match="over the limit"):
        read_npz(q, "x")
    n = tmp_path / "huge.npy"
    n.write_bytes(b"\x93NUMPY\x01\x00" + header[8:])
    with pytest.raises(InputError, match="^truth: .*over the limit"):
        read_npy(n, "truth")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(InputError, match="is empty"):
        TerrainMap.load_npz(tmp_path / "empty.npz")


def test_a_pickled_array_is_never_loaded(tmp_path):
    from heteronav.io.arrays import read_npz

    q = tmp_path / "obj.npz"
    np.savez(q, elevation=np.array([{"a": 1}], dtype=object))
    with pytest.raises(InputError, match="pickle"):
        read_npz(q, "map")


@FUZZ
@given(blob=st.binary(max_size=600), suffix=st.sampled_from([".png", ".jpg", ".bmp", ".tif"]))
def test_image_reader_random_bytes(tmp_path, blob, suffix):
    from heteronav.io.atomic import read_image

    q = tmp_path / f"x{suffix}"
    q.write_bytes(blob)
    try:
        img = read_image(q, "image")
        assert img.ndim == 3 and img.dtype == np.uint8
    except InputError as exc:
        _named(exc, "image:")


@FUZZ
@given(data=st.data())
def test_image_reader_truncations(tmp_path, data):
    import cv2

    from heteronav.io.atomic import read_image

    ext = data.draw(st.sampled_from([".png", ".jpg"]))
    img = np.random.default_rng(1).integers(0, 255, (16, 12, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(ext, img)
    raw = buf.tobytes()
    q = tmp_path / f"t{ext}"
    q.write_bytes(raw[: data.draw(st.integers(0, len(raw) - 1))])
    try:
        out = read_image(q, "image")
        assert out.shape == img.shape  # a JPEG cut near its end may still decode
    except InputError as exc:
        _named(exc, "image:")


@FUZZ
@given(w=ANY_FLOAT, h=ANY_FLOAT, fx=ANY_FLOAT, cx=ANY_FLOAT, k1=ANY_FLOAT,
       extra=st.sampled_from(["", "drop_K", "short_K", "str_K", "list"]))
def test_camera_json_fields(w, h, fx, cx, k1, extra):
    from heteronav.geometry.camera import Camera

    d = {"width": w, "height": h, "K": [[fx, 0, cx], [0, fx, cx], [0, 0, 1]], "dist": [k1, 0, 0, 0, 0]}
    if extra == "drop_K":
        del d["K"]
    elif extra == "short_K":
        d["K"] = [[fx, 0], [0, fx]]
    elif extra == "str_K":
        d["K"] = "K"
    doc = json.loads(json.dumps([d] if extra == "list" else d))  # through JSON, as from camera.json (NaN allowed)
    try:
        cam = Camera.from_dict(doc)
    except InputError as exc:
        _named(exc, "camera:")
        return
    assert np.all(np.isfinite(cam.K)) and cam.width >= 1 and cam.height >= 1 and cam.fx > 0
    assert float(w) == cam.width and float(h) == cam.height  # never silently truncated


_SCENE_FIELDS = ["n_hills", "n_pits", "n_boxes", "n_walls", "seed", "width_m", "height_m", "resolution_m",
                 "hill_height_m", "pit_radius_m", "wall_height_m", "clearance_m", "camera.width_px",
                 "camera.hfov_deg", "survey.altitude_m", "survey.baseline_m", "noise.gps_sigma_m"]


@FUZZ
@given(field=st.sampled_from(_SCENE_FIELDS), value=st.one_of(ANY_FLOAT, st.lists(ANY_FLOAT, max_size=3),
                                                            st.text(max_size=4), st.booleans(), st.none()))
def test_scene_config_fields(field, value):
    from heteronav.sim.config import MAX_GRID_CELLS, MAX_OBSTACLES, config_from_dict

    doc: dict = {}
    if "." in field:
        outer, inner = field.split(".")
        doc[outer] = {inner: value}
    else:
        doc[field] = value
    try:
        cfg = config_from_dict(doc)
    except InputError as exc:
        _named(exc, field, "config", "resolution_m")  # a size that makes the grid too big or too small
        return
    for n in ("n_hills", "n_pits", "n_boxes", "n_walls"):
        v = getattr(cfg, n)
        assert isinstance(v, int) and 0 <= v <= MAX_OBSTACLES
    if field.startswith("n_"):
        assert float(value) == getattr(cfg, field)  # 2.7 is never truncated to 2
    rows, cols = cfg.grid_shape
    assert rows * cols <= MAX_GRID_CELLS and cfg.survey.altitude_m > 0 and cfg.wall_height_m > 0
    assert all(math.isfinite(v) for v in cfg.hill_height_m) and cfg.hill_height_m[0] <= cfg.hill_height_m[1]


@FUZZ
@given(blob=st.binary(max_size=800))
def test_flight_log_random_bytes(tmp_path, blob):
    from heteronav.vehicles.logs import read_log

    q = tmp_path / "log.csv"
    q.write_bytes(blob)
    with pytest.raises(InputError) as info:
        read_log(q)
    _named(info.value, "log:")


@FUZZ
@given(value=ANY_FLOAT, col=st.integers(0, 6))
def test_flight_log_values_bounded(tmp_path, value, col):
    from heteronav.vehicles.logs import MIN_LOG_SAMPLES, read_log

    header = "t_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg"
    rows = [[0.01 * i, 0, 0, 1, 0, 0, 0] for i in range(MIN_LOG_SAMPLES + 5)]
    rows[3][col] = value
    q = tmp_path / "log.csv"
    q.write_text(header + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    try:
        log = read_log(q)
    except InputError as exc:
        _named(exc, "log:")
        return
    assert np.all(np.isfinite(log.t_s)) and np.all(np.diff(log.t_s) > 0)


@FUZZ
@given(text=st.text(max_size=300))
def test_movingai_text(text):
    from heteronav.planning.mapio import parse_movingai_map

    try:
        m = parse_movingai_map(text, "map")
        assert m.ndim == 2 and m.size >= 1
    except InputError as exc:
        _named(exc, "map")


@FUZZ
@given(blob=st.binary(max_size=500))
def test_dlt_points_csv_random_bytes(tmp_path, blob):
    from heteronav.perception.calibration import calibrate_dlt, read_points_csv

    q = tmp_path / "p.csv"
    q.write_bytes(b"X,Y,Z,u,v\n" + blob)
    try:
        calibrate_dlt(*read_points_csv(q))
    except InputError as exc:
        _named(exc, "points", "uv")


@FUZZ
@given(scale=st.sampled_from([1e300, 1e200, 1e13, -1e300]), which=st.sampled_from(["X", "uv"]))
def test_dlt_points_at_huge_magnitudes(scale, which):
    from heteronav.perception.calibration import calibrate_dlt

    rng = np.random.default_rng(2)
    X, uv = rng.normal(size=(8, 3)), rng.normal(size=(8, 2)) * 100
    if which == "X":
        X = X * scale
    else:
        uv = uv * scale
    with pytest.raises(InputError) as info:
        calibrate_dlt(X, uv)
    _named(info.value, "points_world", "uv")


@FUZZ
@given(x=ANY_FLOAT, y=ANY_FLOAT)
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_far_waypoints_are_bounded(x, y):
    from heteronav.vehicles.trajectory import MAX_PATH_SAMPLES, resample_path

    try:
        pts = resample_path([[0.0, 0.0], [x, y]])
    except InputError as exc:
        _named(exc, "path_xy_m")
        return
    assert len(pts) <= MAX_PATH_SAMPLES + 2


@FUZZ
@given(x=ANY_FLOAT, y=ANY_FLOAT)
@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")
def test_far_start_and_goal_are_no_path_or_a_named_error(x, y):
    from heteronav.planning import plan
    from heteronav.planning.gridmap import GridMap, WorldXY

    gmap = GridMap.from_blocked(np.zeros((8, 8), bool), 1.0, (0.0, 0.0))
    try:
        res = plan(gmap, (0, 0), WorldXY(x, y))
    except InputError as exc:
        _named(exc, "x_m", "y_m", "goal")
        return
    from heteronav.planning.result import NoPathReason

    on_map = -0.5 <= x < 7.5 and -7.5 < y <= 0.5  # cells are 1 m, centre of (0, 0) at the origin, rows go south
    if on_map:
        assert res and len(res.cells) >= 1
    elif abs(x - 7.5) > 1e-6 and abs(y + 7.5) > 1e-6:  # (an edge value may round either way)
        assert not res and res.reason is NoPathReason.GOAL_OFF_MAP


@FUZZ
@given(seed=st.one_of(st.integers(-5, 5), st.floats(allow_nan=True), st.text(max_size=2)))
def test_seeds(seed):
    from heteronav.checks import as_rng

    try:
        g = as_rng("rng", seed)
    except InputError as exc:
        _named(exc, "rng")
        return
    assert isinstance(g, np.random.Generator) and float(seed) == int(seed) >= 0


_OBSTACLE = {"kind": "pit", "x_m": 1.0, "y_m": 1.0, "yaw_deg": 0.0, "size_m": [0.1, 0.1], "height_m": -0.05}


@FUZZ
@given(key=st.sampled_from(["kind", "x_m", "y_m", "size_m", "height_m"]),
       value=st.one_of(st.none(), ANY_FLOAT, st.lists(ANY_FLOAT, max_size=3), st.text(max_size=3), st.just("drop")))
def test_scene_json_obstacles(tmp_path, key, value):
    """A scene.json obstacle without ``size_m`` (or with NaN, a string...) is a named error."""
    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.stitch_stage import read_scene_json

    o = dict(_OBSTACLE)
    if value == "drop":
        del o[key]
    else:
        o[key] = value
    doc = {"grid": GridSpec((10, 10), 0.1, (0.05, 0.95)).to_dict(), "obstacles": [_OBSTACLE, o]}
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    try:
        info = read_scene_json(tmp_path)
    except InputError as exc:
        _named(exc, "survey_dir:")
        return
    ob = info["obstacles"][1]  # accepted: then every field the readers use is sound
    assert isinstance(ob["kind"], str) and all(math.isfinite(v) and v > 0 for v in ob["size_m"])
    assert math.isfinite(ob["x_m"]) and math.isfinite(ob["y_m"])


def test_a_requested_mosaic_resolution_is_never_silently_coarsened():
    from types import SimpleNamespace

    from heteronav.mapping.stitch import MAX_MOSAIC_SIDE_PX, mosaic_grid

    frame = SimpleNamespace(camera=SimpleNamespace(width=101, height=101))
    place = SimpleNamespace(placed=True, ground_from_image=np.diag([0.01, -0.01, 1.0]))  # 1 m x 1 m, 1 cm/px
    auto = mosaic_grid([frame], [place])
    assert auto.resolution_m == pytest.approx(0.01)
    assert mosaic_grid([frame], [place], resolution_m=0.005).resolution_m == 0.005
    fine = 0.5 / MAX_MOSAIC_SIDE_PX  # would be 2 x the side limit
    with pytest.raises(InputError, match="^resolution_m: .*over the limit"):
        mosaic_grid([frame], [place], resolution_m=fine)
