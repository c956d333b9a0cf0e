"""The stereo CLI, run as a user runs it: a subprocess of the installed ``heteronav`` program."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from heteronav.perception.pfm import read_pfm

EXE = shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"


def run(*args, ok=True):
    res = subprocess.run([EXE, *args], capture_output=True, text=True, timeout=600)
    if ok:
        assert res.returncode == 0, res.stderr
    return res


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory, shared_data):
    """A 120-row crop of tsukuba written as a scene folder with a .npy ground truth."""
    from heteronav.perception.evaluate import load_scene_dir

    s = load_scene_dir(shared_data / "stereo" / "tsukuba")
    d = tmp_path_factory.mktemp("scenes") / "tsukuba_crop"
    d.mkdir()
    rows = slice(100, 220)
    cv2.imwrite(str(d / "l.png"), cv2.cvtColor(s.left[rows], cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(d / "r.png"), cv2.cvtColor(s.right[rows], cv2.COLOR_RGB2BGR))
    np.save(d / "gt.npy", s.gt_px[rows])
    (d / "meta.json").write_text(json.dumps({"name": "crop", "left": "l.png", "right": "r.png",
                                             "disparity_left": "gt.npy", "disparity_scale": 1,
                                             "max_disparity": 15}))
    return d, s.gt_px[rows]


def test_disparity_writes_pfm_and_preview(small_scene, tmp_path):
    d, gt = small_scene
    out = tmp_path / "o" / "d.pfm"
    res = run("disparity", str(d / "l.png"), str(d / "r.png"), "--method", "sgm", "--max-disp", "15", "--out", str(out))
    assert "sgm" in res.stdout
    disp = read_pfm(out)
    assert disp.shape == gt.shape
    ok = np.isfinite(gt)
    assert np.mean(np.abs(disp[ok] - gt[ok]) > 2) < 0.06
    preview = cv2.imread(str(out.with_suffix(".png")))
    assert preview.shape == gt.shape + (3,)


def test_disparity_npy(small_scene, tmp_path):
    d, gt = small_scene
    out = tmp_path / "d.npy"
    run("disparity", str(d / "l.png"), str(d / "r.png"), "--max-disp", "15", "--out", str(out))
    assert np.load(out).dtype == np.float32 and np.load(out).shape == gt.shape


@pytest.mark.parametrize("args,message", [
    (["--max-disp", "0"], "--max-disp"),
    (["--method", "magic"], "--method"),
    (["--min-disp", "-1"], "min_disp"),
])
def test_disparity_bad_input(small_scene, tmp_path, args, message):
    d, _ = small_scene
    out = tmp_path / "d.npy"
    res = run("disparity", str(d / "l.png"), str(d / "r.png"), "--out", str(out), *args, ok=False)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    if message:
        assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_disparity_size_mismatch_and_unreadable(small_scene, shared_data, tmp_path):
    d, _ = small_scene
    out = tmp_path / "d.npy"
    res = run("disparity", str(d / "l.png"), str(shared_data / "stereo" / "map" / "im1.pgm"), "--out", str(out), ok=False)
    assert res.returncode != 0 and "right" in res.stderr and "Traceback" not in res.stderr
    (tmp_path / "junk.png").write_bytes(b"not an image")
    res = run("disparity", str(tmp_path / "junk.png"), str(d / "r.png"), "--out", str(out), ok=False)
    assert res.returncode != 0 and "cannot read" in res.stderr
    res = run("disparity", str(d / "l.png"), str(d / "r.png"), "--out", str(tmp_path / "d.txt"), ok=False)
    assert res.returncode != 0 and "--out" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.png"]


def test_stereo_eval_table_and_json(small_scene, tmp_path):
    d, gt = small_scene
    out = tmp_path / "e.json"
    res = run("stereo", "eval", str(d.parent), "--method", "sgbm", "--json", str(out))
    assert "crop" in res.stdout and "mean" in res.stdout
    data = json.loads(out.read_text())
    row = data["scenes"][0]
    assert row["scene"] == "crop" and {"bad2", "mse", "time_s"} <= set(row)
    assert 0 < row["bad2"] < 0.15 and data["method"] == "sgbm"


def test_stereo_eval_missing_folder(tmp_path):
    res = run("stereo", "eval", str(tmp_path / "none"), ok=False)
    assert res.returncode != 0 and "data_dir" in res.stderr and "Traceback" not in res.stderr


def test_stereo_eval_sim_one_pair(tmp_path):
    out = tmp_path / "sim.json"
    res = run("stereo", "eval-sim", "lab", "--pairs", "1", "--json", str(out))
    assert "flat" in res.stdout and "elevation RMSE" in res.stdout
    data = json.loads(out.read_text())
    assert data["n_pairs"] == 1 and data["flat"]["elev_rmse_cm"] <= 1.0


def test_stereo_eval_sim_bad_input():
    res = run("stereo", "eval-sim", "lab", "--pairs", "0", ok=False)
    assert res.returncode != 0 and "--pairs" in res.stderr and "Traceback" not in res.stderr
    res = run("stereo", "eval-sim", "lab", "--method", "nope", ok=False)
    assert res.returncode != 0 and "--method" in res.stderr
