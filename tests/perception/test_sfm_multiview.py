"""Multi-view SfM through pycolmap: the wrapper's inputs, outputs, georeferencing and bad input."""

import builtins
import json
from pathlib import Path

import numpy as np
import pytest

from heteronav.errors import InputError, MissingExtraError
from heteronav.geometry.rotations import rotation_from_rpy
from heteronav.perception.sfm import read_temple_par
from heteronav.perception.sfm_multiview import MultiViewResult, ViewStatus, colmap_sfm, evaluate_against

import os

TEMPLE = Path(os.environ.get("HETERONAV_SHARED_DATA", Path(__file__).resolve().parents[2] / ".." / "shared" / "data")
              ) / "sfm" / "templeSparseRing"
needs_temple = pytest.mark.skipif(not TEMPLE.is_dir(), reason="../shared/data/sfm/templeSparseRing is not present")


def test_evaluate_against_ignores_the_gauge_and_sees_a_moved_camera():
    rng = np.random.default_rng(1)
    V = 6
    R_true = np.array([rotation_from_rpy(*rng.uniform(-1, 1, 3)) for _ in range(V)])
    t_true = rng.normal(size=(V, 3))
    # the same cameras in another world: x_new = 3 Q x + c  =>  R' = R Q^T, t' = 3 t - R Q^T c
    Q, c = rotation_from_rpy(0.4, 0.1, -0.7), np.array([5.0, -1, 2])
    R_est = R_true @ Q.T
    t_est = 3 * t_true - np.einsum("vij,j->vi", R_est, c)
    st = tuple(ViewStatus(True, "registered") for _ in range(V))
    r = MultiViewResult(R_est, t_est, st, np.zeros((0, 3)), np.zeros((0, 3), np.uint8), 0.0, 0, 1, 0)
    e = evaluate_against(r, R_true, t_true)
    assert e["centre_err_max"] < 1e-9 and e["rot_err_deg_max"] < 1e-6 and e["scale"] == pytest.approx(1 / 3)
    t_bad = t_est.copy()
    t_bad[2] += [0.3, 0, 0]               # camera 2 moved
    assert evaluate_against(MultiViewResult(R_est, t_bad, st, r.points, r.colours, 0.0, 0, 1, 0), R_true,
                            t_true)["centre_err_max"] > 0.01


def test_missing_pycolmap_names_the_extra(monkeypatch, tmp_path):
    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "pycolmap":
            raise ImportError("no pycolmap")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(MissingExtraError, match=r"heteronav\[sfm\]"):
        colmap_sfm(tmp_path, ["a.png", "b.png"], np.repeat(np.eye(3)[None], 2, 0))


def test_bad_input_is_named(tmp_path):
    pytest.importorskip("pycolmap", reason="the sfm extra (pycolmap) is not installed")
    K = np.repeat(np.eye(3)[None], 2, 0)
    with pytest.raises(InputError, match="^names"):
        colmap_sfm(tmp_path, ["a.png"], K[:1])
    with pytest.raises(InputError, match="^names"):
        colmap_sfm(tmp_path, ["a.png", "b.png"], K)              # not on disk
    with pytest.raises(InputError, match="^Ks"):
        colmap_sfm(tmp_path, ["a.png", "b.png"], np.eye(3))


@needs_temple
@pytest.mark.slow
def test_temple_arc_matches_the_calibration_and_georeferences_onto_centres():
    pytest.importorskip("pycolmap", reason="the sfm extra (pycolmap) is not installed")
    par = read_temple_par(TEMPLE / "templeSR_par.txt")
    names = sorted(par)[5:10]                       # 0006-0010: one arc of the ring, 23 deg apart
    Ks = np.array([par[n][0] for n in names])
    R_true, t_true = np.array([par[n][1] for n in names]), np.array([par[n][2] for n in names])
    r = colmap_sfm(TEMPLE, names, Ks, rng=0)
    e = evaluate_against(r, R_true, t_true)
    assert e["registered"] == 5, [s.reason for s in r.status]
    # pycolmap's default: the views share one camera (they have one K) whose focal length BA refines
    assert r.n_cameras == 1 and np.allclose(r.Ks, r.Ks[0][None])
    assert abs(r.Ks[0, 0, 0] - Ks[0, 0, 0]) > 1e-6 and np.allclose(r.Ks[:, :2, 2], Ks[:, :2, 2])
    assert r.reproj_px < 0.5 and not r.georeferenced
    assert e["centre_err_max"] < 0.01                # metres; cameras are ~0.6 m from the temple
    assert e["rot_err_deg_max"] < 3.0
    # the telemetry prior: true centres with 2 mm noise; the model lands on them (no free gauge left)
    C = -np.einsum("vji,vj->vi", R_true, t_true)
    noisy = C + np.random.default_rng(0).normal(0, 0.002, C.shape)
    g = colmap_sfm(TEMPLE, names, Ks, centres=noisy, rng=0)
    assert g.georeferenced
    assert np.max(np.linalg.norm(g.centres() - C, axis=1)) < 0.01
    # refinement off: K stays exactly as given
    from heteronav.perception.sfm_multiview import ColmapConfig

    fixed = colmap_sfm(TEMPLE, names, Ks, rng=0, config=ColmapConfig(refine_intrinsics=False))
    assert np.array_equal(fixed.Ks[fixed.registered], Ks[fixed.registered])
    assert evaluate_against(fixed, R_true, t_true)["centre_err_max"] < 0.01


@needs_temple
@pytest.mark.slow
def test_stage_on_geotagged_jpegs_uses_exif_focal_and_gps(tmp_path):
    """Temple views as JPEGs with lens and GPS EXIF: the stage takes K from the EXIF and lands the model on
    the GPS centres (the true centres x 100, as local ENU metres)."""
    pytest.importorskip("pycolmap", reason="the sfm extra (pycolmap) is not installed")
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
    from exif_writer import RATIONAL, SHORT, gps_entries, tiff_bytes, write_jpeg

    from heteronav.geometry.geodesy import enu_from_geodetic, geodetic_from_enu
    from heteronav.io.atomic import read_image
    from heteronav.perception.sfm_stage import run_sfm

    par = read_temple_par(TEMPLE / "templeSR_par.txt")
    names = sorted(par)[5:10]
    C = np.array([-par[n][1].T @ par[n][2] for n in names]) * 100.0
    origin = np.array([41.0, -83.0, 200.0])
    llh = geodetic_from_enu(C, origin)
    d = tmp_path / "jpg"
    d.mkdir()
    for n, p in zip(names, llh):
        lens = [(0x920A, RATIONAL, [4.0]), (0xA20E, RATIONAL, [1520.4 / 4.0 * 25.4]), (0xA210, SHORT, [2]),
                (0xA002, SHORT, [640]), (0xA003, SHORT, [480])]
        write_jpeg(d / n.replace(".png", ".jpg"), read_image(TEMPLE / n), tiff_bytes([], lens, gps_entries(*p)))
    s = run_sfm(d, tmp_path / "out", rng=0)
    assert s["calibration"].startswith("EXIF: FocalLength x FocalPlaneXResolution")
    assert s["registered"] == 5 and s["georeferenced"]
    cams = json.loads((tmp_path / "out" / "cameras.json").read_text())["cameras"]
    est = np.array([-np.array(c["R"]).T @ np.array(c["t"]) for c in cams])
    # the GPS the stage read, in its frame (ENU at the first image)
    gps = enu_from_geodetic(llh, llh[0])
    assert np.max(np.linalg.norm(est - gps, axis=1)) < 0.03 * np.ptp(gps, axis=0).max()
