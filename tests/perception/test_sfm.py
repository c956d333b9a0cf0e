import os
import json
from pathlib import Path

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.geometry.rotations import rotation_from_rpy
from heteronav.perception.sfm import (bundle_adjust, direction_error_deg, read_temple_par, relative_pose,
                                      rotation_error_deg, triangulate, two_view)
from heteronav.perception.sfm_stage import run_sfm

TEMPLE = Path(os.environ.get("HETERONAV_SHARED_DATA", Path(__file__).resolve().parents[2] / ".." / "shared" / "data")
              ) / "sfm" / "templeSparseRing"
needs_temple = pytest.mark.skipif(not TEMPLE.is_dir(), reason="../shared/data/sfm/templeSparseRing is not present")


def _synthetic(rng, n=80, noise=0.0):
    K = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    R = rotation_from_rpy(0.05, -0.2, 0.1)
    t = np.array([-1.0, 0.1, 0.2])
    t = t / np.linalg.norm(t)
    X = rng.uniform([-1, -1, 4], [1, 1, 7], (n, 3))
    def proj(R_, t_):
        p = (X @ R_.T + t_) @ K.T
        return p[:, :2] / p[:, 2:]
    return K, R, t, X, proj(np.eye(3), np.zeros(3)) + rng.normal(0, noise, (n, 2)), proj(R, t) + rng.normal(0, noise, (n, 2))


def test_triangulation_is_exact_without_noise():
    K, R, t, X, uv0, uv1 = _synthetic(np.random.default_rng(0))
    assert np.allclose(triangulate(K, K, R, t, uv0, uv1), X, atol=1e-6)


def test_bundle_adjustment_reduces_error():
    rng = np.random.default_rng(1)
    K, R, t, X, uv0, uv1 = _synthetic(rng, noise=0.5)
    R_bad = rotation_from_rpy(0.01, 0.01, -0.01) @ R
    X0 = triangulate(K, K, R_bad, t, uv0, uv1)
    R2, t2, X2, e = bundle_adjust(K, K, R_bad, t, X0, uv0, uv1)
    assert rotation_error_deg(R2, R) < rotation_error_deg(R_bad, R) and rotation_error_deg(R2, R) < 0.3
    assert np.mean(e) < 0.7 and np.linalg.norm(t2) == pytest.approx(1.0)


@needs_temple
def test_temple_pair_against_calibration():
    par = read_temple_par(TEMPLE / "templeSR_par.txt")
    from heteronav.io.atomic import read_image

    a, b = "templeSR0006.png", "templeSR0007.png"
    r = two_view(read_image(TEMPLE / a), read_image(TEMPLE / b), par[a][0], par[b][0], rng=0)
    Rt, tt = relative_pose(par[a][1], par[a][2], par[b][1], par[b][2])
    assert rotation_error_deg(r.R, Rt) < 2.0 and direction_error_deg(r.t, tt) < 3.0
    assert r.reproj_after_px < 0.5 and r.reproj_after_px <= r.reproj_before_px + 1e-9


@needs_temple
def test_sfm_stage_writes_outputs(tmp_path):
    s = run_sfm(TEMPLE, tmp_path / "o", calib=TEMPLE / "templeSR_par.txt", pair="templeSR0001.png,templeSR0002.png")
    assert s["method"] == "two-view" and s["points"] > 30 and "rot_err_deg" in s
    ply = (tmp_path / "o" / "points.ply").read_text().splitlines()
    assert ply[0] == "ply" and f"element vertex {s['points']}" in ply
    cams = json.loads((tmp_path / "o" / "cameras.json").read_text())["cameras"]
    assert len(cams) == 2


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="image_dir"):
        run_sfm(tmp_path / "none", tmp_path / "o")
    with pytest.raises(InputError, match="fewer than two"):
        run_sfm(tmp_path, tmp_path / "o")
    blank = np.zeros((100, 100, 3), np.uint8)
    with pytest.raises(InputError, match="matches"):
        two_view(blank, blank, np.eye(3))
    (tmp_path / "p.txt").write_text("1\nname 1 2 3\n")
    with pytest.raises(InputError, match="line 2"):
        read_temple_par(tmp_path / "p.txt")
