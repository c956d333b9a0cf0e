"""The simulator's CLI, run as a user runs it: a subprocess of the installed ``heteronav`` program."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXE = shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"
# a cheap survey of the lab: high altitude and low overlap give few shots
CHEAP = ["--altitude", "1.9", "--overlap", "0.3"]


def run(*args, ok=True):
    res = subprocess.run([EXE, *args], capture_output=True, text=True, timeout=600)
    if ok:
        assert res.returncode == 0, res.stderr
    return res


def test_scene_list():
    names = run("scene", "list").stdout.split()
    assert {"scene1", "scene2", "scene3", "lab", "field", "random"} <= set(names)


def test_survey_writes_the_documented_layout(tmp_path):
    out = tmp_path / "s"
    run("survey", "lab", "--out", str(out), *CHEAP, "--gps-sigma", "0.05", "--attitude-sigma", "1.0")
    images = sorted((out / "images").glob("*.png"))
    assert images
    header = (out / "telemetry.csv").read_text().splitlines()[0]
    assert header == "image,t_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg"
    assert len((out / "telemetry.csv").read_text().splitlines()) == len(images) + 1
    cam = json.loads((out / "camera.json").read_text())
    rig = json.loads((out / "stereo" / "rig.json").read_text())
    assert rig["focal_px"] == pytest.approx(cam["K"][0][0]) and rig["pairs"][0]["baseline_m"] > 0
    d = np.load(out / "stereo" / "pair_0000_disparity.npy")
    assert d.dtype == np.float32 and d.shape == (cam["height"], cam["width"])
    for f in ("elevation.npy", "hazard.png", "orthophoto.png", "scene.json"):
        assert (out / "truth" / f).is_file()
    scene = json.loads((out / "truth" / "scene.json").read_text())
    assert scene["ugv"]["marker_dict"] == "DICT_4X4_50" and scene["grid"]["shape"] == [1500, 1500]
    assert not list(tmp_path.glob(".*")), "no staging folders are left behind"


def test_same_seed_gives_identical_output(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        run("survey", "random", "--seed", "3", "--out", str(out), *CHEAP)
    for f in sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file()):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_render_one_view(tmp_path):
    out = tmp_path / "view.png"
    res = run("render", "lab", "--pose", "1.2,1.3,1.7,0,0,90", "--out", str(out))
    assert out.is_file() and (tmp_path / "view_depth.npy").is_file()
    depth = np.load(tmp_path / "view_depth.npy")
    assert np.nanmedian(depth) == pytest.approx(1.7, abs=0.05)
    assert "wrote" in res.stdout


@pytest.mark.parametrize("args, message", [
    (["survey", "moon", "--out", "{tmp}/x"], "unknown scene 'moon'"),
    (["survey", "lab", "--out", "{tmp}/x", "--overlap", "1.2"], "--overlap: expected a value in (0, 1)"),
    (["survey", "lab", "--out", "{tmp}/x", "--altitude", "0.1"], "below the terrain"),
    (["survey", "lab", "--out", "{tmp}/file.txt/x"], "cannot create directory"),
    (["render", "lab", "--pose", "1,2,3", "--out", "{tmp}/v.png"], "--pose: expected 6"),
    (["render", "lab", "--pose", "1,1,0.01,0,0,0", "--out", "{tmp}/v.png"], "below the terrain"),
])
def test_bad_input_is_a_one_line_error_and_writes_nothing(tmp_path, args, message):
    (tmp_path / "file.txt").write_text("not a folder")
    res = run(*[a.format(tmp=tmp_path) for a in args], ok=False)
    assert res.returncode != 0
    assert message in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").rglob("*"))
    assert not (tmp_path / "v.png").exists()


