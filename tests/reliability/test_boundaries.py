"""The classes the reliability sweep (benchmarks/reliability_bench.py) found still failing, each
checked at its reader: truth arrays against their grid, heights and magnitudes in telemetry, EXIF
heights, FIFOs given as input files, stereo folders' meta.json, terrain resolutions, option bounds."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from heteronav.errors import InputError

runner = CliRunner()


def _one_line_error(res, prefix: str) -> str:
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {prefix}"), res.output
    return lines[0]


# ---------------------------------------------------------------- truth/ arrays (--eval)

def _truth_dir(tmp_path, shape=(6, 8)):
    from heteronav.geometry.grid import GridSpec
    from heteronav.io.atomic import write_image

    t = tmp_path / "truth"
    t.mkdir()
    grid = GridSpec(shape, 0.25, (0.125, 1.375))
    (t / "scene.json").write_text(json.dumps({"grid": grid.to_dict(), "obstacles": []}))
    np.save(t / "surface.npy", np.zeros(shape, np.float32))
    np.save(t / "elevation.npy", np.zeros(shape, np.float32))
    write_image(t / "hazard.png", np.zeros(shape, np.uint8))
    return t


def test_a_consistent_truth_folder_loads(tmp_path):
    from heteronav.mapping.stitch_stage import load_truth

    t = load_truth(_truth_dir(tmp_path))
    assert t.surface.shape == t.elevation.shape == t.hazard.shape == t.grid.shape == (6, 8)


@pytest.mark.parametrize("name, arr, words", [
    ("surface.npy", np.zeros((8, 6), np.float32), "shape (8, 6)"),  # transposed
    ("elevation.npy", np.zeros((6, 7), np.float32), "shape (6, 7)"),
    ("surface.npy", np.zeros((2, 6, 8), np.float32), "3 axes"),  # rank
    ("elevation.npy", np.zeros(48, np.float32), "1 axes"),
    ("surface.npy", np.full((6, 8), np.nan, np.float32), "NaN or infinite"),
    ("elevation.npy", np.zeros((6, 8), complex), "expected numbers"),
])
def test_a_truth_array_that_does_not_fit_the_grid_is_named(tmp_path, name, arr, words):
    from heteronav.mapping.stitch_stage import load_truth

    t = _truth_dir(tmp_path)
    np.save(t / name, arr)
    with pytest.raises(InputError) as info:
        load_truth(t)
    msg = str(info.value)
    assert msg.startswith(f"truth/{name}:") and words in msg and "\n" not in msg, msg


def test_a_hazard_image_of_another_size_is_named(tmp_path):
    from heteronav.io.atomic import write_image
    from heteronav.mapping.stitch_stage import load_truth

    t = _truth_dir(tmp_path)
    write_image(t / "hazard.png", np.zeros((6, 7), np.uint8))
    with pytest.raises(InputError, match=r"^truth/hazard.png: image of 7 x 6 px .* \(8 x 6 cells\)"):
        load_truth(t)
    write_image(t / "hazard.png", np.zeros((600, 900), np.uint8))  # larger than the grid: not even decoded
    with pytest.raises(InputError, match=r"^truth/hazard.png: .* is 900 x 600 px, over the limit of 48 pixels"):
        load_truth(t)


# ---------------------------------------------------------------- telemetry: heights and magnitudes

HEADER = "image,t_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg\n"


@settings(max_examples=40, deadline=None)
@given(z=st.floats(min_value=-1e7, max_value=0.0), col=st.sampled_from([2, 3, 4]),
       big=st.floats(min_value=1.0000001e7, max_value=1e300))
def test_telemetry_heights_at_or_below_the_ground_and_huge_values_are_named(tmp_path_factory, z, col, big):
    from heteronav.io.telemetry import read_telemetry_csv

    d = tmp_path_factory.mktemp("tel")
    (d / "a.csv").write_text(HEADER + f"a.png,0,1,2,{z!r},0,0,90\n")
    with pytest.raises(InputError, match=r"^telemetry: line 2, column z_m: .* must fly above the ground"):
        read_telemetry_csv(d / "a.csv")
    cells = ["b.png", "0", "1", "2", "1.5", "0", "0", "90"]
    cells[col] = repr(big)
    (d / "b.csv").write_text(HEADER + ",".join(cells) + "\n")
    with pytest.raises(InputError, match=r"^telemetry: line 2, column [xyz]_m: .* beyond \+-1e\+07"):
        read_telemetry_csv(d / "b.csv")


def test_a_valid_telemetry_row_reads_back(tmp_path):
    from heteronav.io.telemetry import read_telemetry_csv

    (tmp_path / "t.csv").write_text(HEADER + "a.png,0,1,2,1.5,0,0,90\n")
    (r,) = read_telemetry_csv(tmp_path / "t.csv")
    assert (r.x_m, r.y_m, r.z_m) == (1.0, 2.0, 1.5) and r.yaw_rad == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("field, value, words", [("height_agl_m", 0.0, "height above ground 0.0 m"),
                                                 ("height_agl_m", -12.0, "height above ground -12.0 m"),
                                                 ("lat_deg", 95.0, "out of range"),
                                                 ("lon_deg", float("nan"), "missing or out of range")])
def test_exif_heights_and_gps_out_of_range_are_named(field, value, words):
    import dataclasses

    from heteronav.io.exif import ImageTags, telemetry_from_tags

    good = ImageTags(lat_deg=42.0, lon_deg=-76.0, gps_alt_m=300.0, height_agl_m=80.0, heading_deg=10.0,
                     pitch_deg=0.0, roll_deg=0.0, source="dji")
    assert telemetry_from_tags([good], ["a.jpg"])[0].z_m == 80.0
    with pytest.raises(InputError) as info:
        telemetry_from_tags([good, dataclasses.replace(good, **{field: value})], ["a.jpg", "b.jpg"])
    assert str(info.value).startswith("image: b.jpg: ") and words in str(info.value)


# ---------------------------------------------------------------- FIFOs as input files are never read

def test_read_text_file_refuses_a_fifo_without_blocking_and_reads_a_file(tmp_path):
    from heteronav.io.atomic import read_text_file

    fifo = tmp_path / "camera.json"
    os.mkfifo(fifo)  # nothing writes to it: a blocking read would hang the test
    with pytest.raises(InputError, match=r"^--calib: .* is a FIFO \(named pipe\), expected a file"):
        read_text_file(fifo, "--calib")
    (tmp_path / "t.txt").write_text("é\n", encoding="utf-8")
    assert read_text_file(tmp_path / "t.txt") == "é\n"
    with pytest.raises(InputError, match="over the limit of 2"):
        read_text_file(tmp_path / "t.txt", max_bytes=2)
    (tmp_path / "b.txt").write_bytes(b"\xff\xfe")
    with pytest.raises(InputError, match="not UTF-8"):
        read_text_file(tmp_path / "b.txt", "file")


def test_sfm_calib_fifo_is_a_named_error(tmp_path):
    from heteronav.cli import app

    fifo = tmp_path / "cam.json"
    os.mkfifo(fifo)
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    res = runner.invoke(app, ["sfm", str(imgs), "--calib", str(fifo), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------- stereo folders (meta.json)

def _stereo_dir(tmp_path, **meta):
    from heteronav.io.atomic import write_image

    d = tmp_path / "s1"
    d.mkdir(parents=True)
    img = np.random.default_rng(0).integers(0, 255, (12, 16, 3), dtype=np.uint8)
    write_image(d / "im0.png", img)
    write_image(d / "im1.png", img)
    np.save(d / "disp.npy", np.ones((12, 16), np.float32))
    (d / "meta.json").write_text(json.dumps({"left": "im0.png", "right": "im1.png", "disparity_left": "disp.npy",
                                             **meta}))
    return d


@pytest.mark.parametrize("meta, words", [({"max_disparity": float("nan")}, "max_disparity"),
                                         ({"max_disparity": 1e12}, "max_disparity"),
                                         ({"disparity_scale": 0}, "disparity_scale"),
                                         ({"left": "../s1/im0.png"}, "left must name a file inside"),
                                         ({"disparity_left": "/etc/hostname"}, "disparity_left must name a file")])
def test_meta_json_values_and_names_are_checked(tmp_path, meta, words):
    from heteronav.perception.evaluate import load_scene_dir

    assert load_scene_dir(_stereo_dir(tmp_path / "ok")).max_disp_px == 1
    with pytest.raises(InputError) as info:
        load_scene_dir(_stereo_dir(tmp_path, **meta))
    assert str(info.value).startswith("meta.json: ") and words in str(info.value)


# ---------------------------------------------------------------- terrain grid, option bounds

def test_a_terrain_resolution_that_asks_for_too_many_cells_is_refused_before_allocating():
    from heteronav.geometry.camera import Camera
    from heteronav.geometry.pose import world_from_nadir_camera
    from heteronav.mapping.terrain import MAX_CELLS
    from heteronav.mapping.terrain_stage import _terrain_grid

    cam = Camera.from_fov(160, 120, 70.0)
    poses = [world_from_nadir_camera(np.array([x, 1.0, 1.2]), 0.0, 0.0, np.pi / 2) for x in (0.5, 1.0)]
    g = _terrain_grid({}, poses, cam, 0.01)
    assert g.rows * g.cols <= MAX_CELLS and g.resolution_m == 0.01
    for res in (1e-9, 1e-300):
        with pytest.raises(InputError, match=r"^--resolution: .* over the limit of 16000000 cells"):
            _terrain_grid({}, poses, cam, res)


@pytest.mark.parametrize("argv, prefix", [
    (["ugv", "track", "--seed", "-1", "--json", "{tmp}/m.json"], "--seed:"),
    (["tello-sim", "--duration", "nan"], "--duration:"),
    (["rover-sim", "--mavlink", "udpin:127.0.0.1:14999", "--duration", "-1"], "--duration:"),
    (["render", "lab", "--pose", "1,1,1e12,0,0,0", "--out", "{tmp}/v.png"], "--pose:"),
    (["render", "lab", "--pose", "1,1,0,0,0,0", "--out", "{tmp}/v.png"], "--pose:"),
])
def test_option_bounds_are_named_before_any_work(tmp_path, argv, prefix):
    from heteronav.cli import app

    res = runner.invoke(app, [a.format(tmp=tmp_path) for a in argv])
    _one_line_error(res, prefix)
    assert list(tmp_path.iterdir()) == []


def test_npy_header_reads_shape_and_dtype_without_the_data(tmp_path):
    from heteronav.io.arrays import npy_header

    np.save(tmp_path / "a.npy", np.zeros((5, 7), np.float32))
    assert npy_header(tmp_path / "a.npy", "d") == ((5, 7), np.dtype(np.float32))
    (tmp_path / "b.npy").write_bytes((tmp_path / "a.npy").read_bytes()[:20])
    with pytest.raises(InputError, match=r"^stereo/b.npy: cannot read"):
        npy_header(tmp_path / "b.npy", "stereo/b.npy")


class Finalised:
    """An object whose finalizer raises what the SIGTERM handler raises, as if the signal arrived there."""

    def __del__(self):
        from heteronav.io.atomic import Terminated

        raise Terminated()


def test_an_interrupt_that_lands_in_a_finalizer_still_ends_the_command_as_interrupted():
    """Python cannot raise from ``__del__``: a SIGTERM handled there would print a traceback and be
    ignored. cli_errors records it and ends the command with 143 and the usual one line."""
    import gc

    import typer

    from heteronav.cli._ui import cli_errors

    mini = typer.Typer()

    @mini.command()
    @cli_errors
    def cmd() -> None:
        Finalised()
        gc.collect()

    res = runner.invoke(mini, [])
    assert res.exit_code == 143 and "Traceback" not in res.output and "Exception ignored" not in res.output
    assert res.output.strip().splitlines() == ["error: terminated; no output was written (every output folder "
                                               "and file was left as it was)"]


def test_an_interrupt_that_lands_in_a_finalizer_stops_the_command_before_it_publishes(tmp_path):
    """The signal landed in ``__del__`` while the command still had work to do: it is delivered
    again at once, so the command stops there and publishes nothing (a survey interrupted early
    must not finish and publish its folder before it reports the interrupt)."""
    import gc
    import signal

    import typer

    from heteronav.cli._ui import cli_errors
    from heteronav.io.atomic import atomic_dir

    if signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        pytest.skip("SIGTERM has a handler in this test process; cli_errors then leaves it alone")
    mini = typer.Typer()
    reached: list[str] = []

    @mini.command()
    @cli_errors
    def cmd() -> None:
        Finalised()
        gc.collect()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:  # ordinary work: the re-delivered signal stops it here
            time.sleep(0.01)
        reached.append("end of work")
        with atomic_dir(tmp_path / "out") as stage:
            (stage / "a.txt").write_text("x")

    t0 = time.monotonic()
    res = runner.invoke(mini, [])
    assert res.exit_code == 143 and "Exception ignored" not in res.output, res.output
    assert res.output.strip().splitlines() == ["error: terminated; no output was written (every output folder "
                                               "and file was left as it was)"]
    assert reached == [] and time.monotonic() - t0 < 4.0
    assert not (tmp_path / "out").exists()
