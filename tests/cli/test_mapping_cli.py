"""Mapping commands run as a user runs them (subprocesses of the installed ``heteronav``)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXE = shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"
SENECA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "aerial" / "seneca" / "images"


def run(*args, ok=True):
    res = subprocess.run([EXE, *args], capture_output=True, text=True, timeout=600)
    if ok:
        assert res.returncode == 0, res.stderr
    return res


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    from heteronav.sim import load_scene
    from heteronav.sim.stage import write_survey

    out = tmp_path_factory.mktemp("cli_survey")
    write_survey(load_scene("lab", **{"camera.width_px": 320, "camera.height_px": 240, "survey.overlap": 0.6}), out)
    return out


def test_stitch_pose_with_eval(survey, tmp_path):
    out = tmp_path / "m"
    run("stitch", str(survey), "--method", "pose", "--out", str(out), "--eval")
    e = json.loads((out / "eval.json").read_text())
    assert {"frames", "placed", "success_rate", "rms_m", "max_m", "rms_px"} <= set(e)
    assert e["placed"] == e["frames"] and e["rms_m"] < 0.05
    m = json.loads((out / "mosaic.json").read_text())
    assert len(m["frames"]) == e["frames"] and all(f["placed"] for f in m["frames"])
    assert (out / "mosaic.png").stat().st_size > 1000


def test_stitch_hybrid(survey, tmp_path):
    out = tmp_path / "h"
    run("stitch", str(survey), "--method", "hybrid", "--out", str(out), "--eval", "--blend", "multiband")
    assert json.loads((out / "eval.json").read_text())["rms_m"] < 0.03


@pytest.mark.skipif(not SENECA.is_dir(), reason="../shared/data/aerial/seneca is not present")
def test_stitch_real_jpegs(tmp_path):
    out = tmp_path / "sen"
    run("stitch", str(SENECA), "--method", "pose", "--out", str(out))
    m = json.loads((out / "mosaic.json").read_text())
    assert m["frames_placed"] == 5 and m["source"] == "jpeg"
    # eval needs truth
    r = run("stitch", str(SENECA), "--method", "pose", "--out", str(tmp_path / "e"), "--eval", ok=False)
    assert r.returncode != 0 and "only a simulated survey" in r.stderr and "Traceback" not in r.stderr


def test_stitch_bad_input(survey, tmp_path):
    r = run("stitch", str(tmp_path / "none"), "--out", str(tmp_path / "o"), ok=False)
    assert r.returncode != 0 and "survey_dir" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad"
    shutil.copytree(survey, bad, ignore=shutil.ignore_patterns("stereo", "truth"))
    lines = (bad / "telemetry.csv").read_text().splitlines()
    parts = lines[3].split(",")
    parts[2] = "nan"
    lines[3] = ",".join(parts)
    (bad / "telemetry.csv").write_text("\n".join(lines) + "\n")
    r = run("stitch", str(bad), "--out", str(tmp_path / "o2"), ok=False)
    assert r.returncode != 0 and "line 4" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o2" / "mosaic.png").exists()


def test_terrain_cli(survey, tmp_path):
    out = tmp_path / "t"
    run("terrain", str(survey), "--out", str(out), "--eval", "--disparity", "truth")
    e = json.loads((out / "eval.json").read_text())
    assert {"rmse_flat_m", "rmse_hazard_m", "hazard_recall", "hazard_precision"} <= set(e)
    assert e["rmse_flat_m"] < 0.02
    r = run("terrain", str(tmp_path), "--out", str(out), ok=False)
    assert r.returncode != 0 and "survey_dir" in r.stderr
    # the level-ground prior is the single camera's: asked for on rig pairs, a one-line named error
    r = run("terrain", str(survey), "--out", str(tmp_path / "t2"), "--level-ground", ok=False)
    assert r.returncode != 0 and "error: --level-ground: " in r.stderr \
        and "Traceback" not in r.stderr


def test_calibrate_dlt_cli(tmp_path):
    K = np.array([[800.0, 0, 320], [0, 780.0, 240], [0, 0, 1]])
    X = np.array([[25, 25, 0], [25, 200, 0], [25, 200, -175], [250, 25, 0], [250, 200, 0], [250, 200, -175]], float)
    p = (X + [0, 0, 1000]) @ K.T
    uv = p[:, :2] / p[:, 2:]
    f = tmp_path / "pts.csv"
    f.write_text("X,Y,Z,u,v\n" + "\n".join(",".join(f"{v:.9f}" for v in (*x, *u)) for x, u in zip(X, uv)) + "\n")
    r = run("calibrate", "dlt", str(f), "--out", str(tmp_path / "k.json"))
    assert "reprojection error" in r.stdout
    d = json.loads((tmp_path / "k.json").read_text())
    assert d["fx"] == pytest.approx(800, rel=1e-5) and d["fy"] == pytest.approx(780, rel=1e-5)
    f.write_text("X,Y,Z,u,v\n1,2,3,4,5\n")
    r = run("calibrate", "dlt", str(f), ok=False)
    assert r.returncode != 0 and "at least 6" in r.stderr and "Traceback" not in r.stderr


TEMPLE = Path(os.environ.get("HETERONAV_SHARED_DATA", Path(__file__).resolve().parents[2] / ".." / "shared" / "data")
              ) / "sfm" / "templeSparseRing"


@pytest.mark.skipif(not TEMPLE.is_dir(), reason="../shared/data/sfm/templeSparseRing is not present")
def test_sfm_multiview_cli_runs_pycolmap(tmp_path):
    pytest.importorskip("pycolmap", reason="the sfm extra (pycolmap) is not installed")
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for n in ("templeSR0007.png", "templeSR0008.png", "templeSR0009.png", "templeSR0010.png"):
        shutil.copy(TEMPLE / n, imgs / n)
    res = run("sfm", str(imgs), "--calib", str(TEMPLE / "templeSR_par.txt"), "--out", str(tmp_path / "o"))
    assert "registered 4/4 views" in res.stdout
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["method"] == "colmap" and s["registered"] == 4
    assert s["against_calibration"]["centre_err_max"] < 0.01
    cams = json.loads((tmp_path / "o" / "cameras.json").read_text())["cameras"]
    assert len(cams) == 4 and all(c["registered"] and len(c["R"]) == 3 for c in cams)
    assert (tmp_path / "o" / "points.ply").read_text().startswith("ply\n")
    # pycolmap's default refines the focal length; --fix-intrinsics holds the calibration's K
    assert s["refine_intrinsics"] and s["cameras"] == 1
    assert all(abs(c["K"][0][0] - c["K_given"][0][0]) > 1e-6 for c in cams)
    run("sfm", str(imgs), "--calib", str(TEMPLE / "templeSR_par.txt"), "--fix-intrinsics", "--out", str(tmp_path / "f"))
    fixed = json.loads((tmp_path / "f" / "cameras.json").read_text())["cameras"]
    assert not json.loads((tmp_path / "f" / "summary.json").read_text())["refine_intrinsics"]
    assert all(c["K"] == c["K_given"] for c in fixed)


def test_sfm_cli_bad_input(tmp_path):
    res = run("sfm", str(tmp_path / "missing"), "--out", str(tmp_path / "o"), ok=False)
    assert res.returncode != 0 and "image_dir" in res.stderr
