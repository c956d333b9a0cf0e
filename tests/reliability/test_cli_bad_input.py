"""The issue's classes of bad input at the command line: exit code != 0, exactly one line on the
terminal, no traceback, no partial output; plus reruns, foreign folders, FIFOs and markup."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.cli._ui import cli_errors
from heteronav.io.atomic import MARKER, STAGING_TAG, write_image

runner = CliRunner()


def one_line_error(res, *names) -> str:
    assert res.exit_code not in (0, None), res.output
    assert "Traceback" not in res.output and "Aborted" not in res.output, res.output
    assert isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert lines[0].startswith("error:"), lines[0]
    if names:
        assert any(n in lines[0] for n in names), lines[0]
    return lines[0]


@pytest.fixture
def free_map(tmp_path):
    img = np.full((20, 20), 255, np.uint8)
    img[8:12, 0:15] = 0
    return write_image(tmp_path / "free.png", img)


def plan(map_path, out, *extra, start="1,1", kind="--occupancy"):
    return runner.invoke(app, ["plan", "--map", str(map_path), kind, "--start", start, "--goal", "18,18",
                               "--out", str(out), *extra])


def _bomb(path: Path, w: int, h: int) -> Path:
    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 0, 0, 0, 0])
    chunk = b"IHDR" + ihdr
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + len(ihdr).to_bytes(4, "big") + chunk
                     + zlib.crc32(chunk).to_bytes(4, "big") + b"\0\0\0\0IEND" + zlib.crc32(b"IEND").to_bytes(4, "big"))
    return path


# ---------------------------------------------------------------- bad values: one line, nothing written

def test_a_png_of_30000_x_30000_pixels_is_refused_from_its_header(tmp_path):
    res = plan(_bomb(tmp_path / "bomb.png", 30000, 30000), tmp_path / "o")
    line = one_line_error(res, "map:")
    assert "30000 x 30000" in line and not (tmp_path / "o").exists()


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", "truncate"])
def test_empty_truncated_or_malformed_terrain_npz(tmp_path, content):
    from heteronav.geometry.grid import GridSpec
    from heteronav.mapping.terrain import terrain_map_from_elevation

    p = tmp_path / "t.npz"
    if content == "truncate":
        terrain_map_from_elevation(np.zeros((20, 20)), GridSpec((20, 20), 0.1, (0.05, 1.95))).save_npz(p)
        p.write_bytes(p.read_bytes()[:-200])
    else:
        p.write_bytes(content)
    one_line_error(plan(p, tmp_path / "o", kind="--terrain"), "map:")
    assert not (tmp_path / "o").exists()


def test_nan_in_camera_json_k(tmp_path):
    imgs = tmp_path / "imgs"
    for k in range(2):
        write_image(imgs / f"{k}.png", np.random.default_rng(k).integers(0, 255, (32, 32, 3), dtype=np.uint8))
    (tmp_path / "cam.json").write_text('{"K": [[NaN, 0, 16], [0, 100, 16], [0, 0, 1]]}')
    res = runner.invoke(app, ["sfm", str(imgs), "--calib", str(tmp_path / "cam.json"), "--out", str(tmp_path / "o")])
    one_line_error(res, "--calib")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("line, field", [("n_hills: 2.7", "n_hills"), ("n_hills: 1000000000", "n_hills"),
                                         ("hill_height_m: [.nan, 0.1]", "hill_height_m"),
                                         ("wall_height_m: -0.2", "wall_height_m"),
                                         ("resolution_m: 0.00001", "resolution_m"),
                                         ("survey:\n  altitude_m: 0", "survey.altitude_m")])
def test_scene_config_values(tmp_path, line, field):
    (tmp_path / "c.yaml").write_text(f"name: t\n{line}\n")
    t0 = time.perf_counter()
    res = runner.invoke(app, ["survey", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "o")])
    one_line_error(res, field)
    assert time.perf_counter() - t0 < 60  # no hang (a generous bound: the check is before any work)
    assert not (tmp_path / "o").exists()


def test_sysid_log_negative_seed_names_the_option(tmp_path):
    res = runner.invoke(app, ["sysid", "log", "--out", str(tmp_path / "l.csv"), "--seed", "-1"])
    assert one_line_error(res).startswith("error: --seed:")
    assert list(tmp_path.iterdir()) == []


def test_dlt_points_at_1e300(tmp_path):
    rng = np.random.default_rng(0)
    rows = ["X,Y,Z,u,v"] + [",".join(repr(float(v)) for v in [*(rng.normal(size=3) * 1e300), *rng.normal(size=2)])
                            for _ in range(8)]
    (tmp_path / "p.csv").write_text("\n".join(rows) + "\n")
    one_line_error(runner.invoke(app, ["calibrate", "dlt", str(tmp_path / "p.csv")]), "points_world")


def test_a_waypoint_at_1e12_m(tmp_path):
    (tmp_path / "wp.csv").write_text("x_m,y_m\n0,0\n1e12,0\n")
    res = runner.invoke(app, ["ugv", "track", "--path", str(tmp_path / "wp.csv"), "--json", str(tmp_path / "m.json")])
    one_line_error(res, "--path")
    assert not (tmp_path / "m.json").exists()


# ---------------------------------------------------------------- outputs: replaced whole, refused, never a FIFO

def test_a_rerun_replaces_the_output_folder_as_a_whole(tmp_path, free_map):
    out = tmp_path / "o"
    assert plan(free_map, out).exit_code == 0
    assert (out / "path.csv").is_file() and (out / MARKER).is_file()
    res = plan(free_map, out, start="9,5")  # the start is in the wall: no path, so no path.csv
    assert res.exit_code == 1
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([MARKER, "path.json", "overlay.png"])  # no stale path.csv of the first run
    assert json.loads((out / "path.json").read_text())["found"] is False


def test_a_foreign_non_empty_out_is_refused_unless_forced(tmp_path, free_map):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    line = one_line_error(plan(free_map, out), "--out")
    assert "--force" in line and (out / "notes.txt").read_text() == "keep me"
    assert plan(free_map, out, "--force").exit_code == 0
    assert not (out / "notes.txt").exists() and (out / "path.json").is_file()


def test_a_fifo_as_out_is_a_named_error_and_stays_a_fifo(tmp_path, free_map):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for res in (plan(free_map, fifo), runner.invoke(app, ["sysid", "log", "--out", str(fifo)])):
        assert "FIFO" in one_line_error(res, "--out")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["free.png", "pipe"]


# ---------------------------------------------------------------- plain messages

def test_a_bracket_in_a_path_is_printed_literally(tmp_path):
    odd = tmp_path / "[bold]x[/]" / "map.png"
    res = plan(odd, tmp_path / "o")
    line = one_line_error(res, "map:")
    assert "[bold]x[/]" in line


def test_missing_extra_hints_keep_their_brackets():
    from heteronav.errors import MissingExtraError

    mini = typer.Typer()

    @mini.command()
    @cli_errors
    def cmd() -> None:
        raise MissingExtraError("rasterio", "geo")

    res = runner.invoke(mini, [])
    assert "pip install 'heteronav[geo]'" in one_line_error(res)


# ---------------------------------------------------------------- interrupts

@pytest.mark.slow
def test_sigterm_during_a_survey_leaves_out_as_before_and_says_so(tmp_path):
    out = tmp_path / "s"
    exe = Path(sys.executable).with_name("heteronav")
    proc = subprocess.Popen([str(exe), "survey", "lab", "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not any(STAGING_TAG in p.name for p in tmp_path.iterdir()):
        time.sleep(0.05)
    assert proc.poll() is None, "the survey ended before it could be interrupted"
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["error: terminated; no output was written (every output folder and file "
                                        "was left as it was)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no --out, no staging folder


@pytest.mark.slow
def test_small_hostile_inputs_stay_far_below_2_gb(tmp_path):
    """The issue's resource cases in a child process: a 30000 x 30000 PNG header and a 1 KB .npz
    that declares 16 GiB are refused from their headers; the child's peak memory stays < 2 GB."""
    import io
    import resource
    import zipfile

    png = _bomb(tmp_path / "bomb.png", 30000, 30000)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (65536, 32768)})
    npz = tmp_path / "huge.npz"
    with zipfile.ZipFile(npz, "w") as zf:
        zf.writestr("elevation.npy", b"\x93NUMPY\x01\x00" + buf.getvalue()[8:])
    exe = Path(sys.executable).with_name("heteronav")
    for path, kind in ((png, "--occupancy"), (npz, "--terrain")):
        r = subprocess.run([str(exe), "plan", "--map", str(path), kind, "--start", "0,0", "--goal", "1,1",
                            "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.startswith("error: map:") and "Traceback" not in r.stderr, r.stderr
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # Linux: KiB, the largest child so far
    assert peak_kib < 2 * 1024 * 1024, peak_kib
    assert not (tmp_path / "o").exists()
