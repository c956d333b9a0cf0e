import json

import cv2
import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception.evaluate import (disparity_metrics, evaluate_scenes, load_scene_dir, mean_row,
                                           read_ground_truth, scene_dirs)
from heteronav.perception.pfm import read_pfm, write_pfm


def test_metrics_by_hand():
    gt = np.array([[1.0, 2.0, 3.0, 4.0, np.nan]])
    est = np.array([[1.5, 3.5, 6.0, np.nan, 9.0]])
    m = disparity_metrics(est, gt)
    assert m["n_gt"] == 4 and m["density"] == 0.75
    assert m["bad1"] == pytest.approx(3 / 4)  # 1.5, 3.0 errors and the missing one
    assert m["bad2"] == pytest.approx(2 / 4)
    assert m["bad4"] == pytest.approx(1 / 4)
    assert m["bad2_est"] == pytest.approx(1 / 3)
    assert m["mse"] == pytest.approx((0.25 + 2.25 + 9) / 3)
    assert m["rmse"] == pytest.approx(np.sqrt(m["mse"]))


def test_metrics_errors():
    with pytest.raises(InputError, match="estimate"):
        disparity_metrics(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="truth"):
        disparity_metrics(np.zeros((2, 2)), np.full((2, 2), np.nan))


def test_pfm_round_trip_and_errors(tmp_path):
    v = np.arange(12, dtype=np.float32).reshape(3, 4)
    v[0, 1] = np.inf
    write_pfm(tmp_path / "a.pfm", v)
    back = read_pfm(tmp_path / "a.pfm")
    assert back.shape == (3, 4) and np.array_equal(back, v)
    (tmp_path / "b.pfm").write_bytes(b"Pf\n4 3\n-1\n" + b"\0" * 10)
    with pytest.raises(InputError, match="truncated"):
        read_pfm(tmp_path / "b.pfm")
    (tmp_path / "c.pfm").write_bytes(b"P5\n4 3\n255\n")
    with pytest.raises(InputError, match="not a PFM"):
        read_pfm(tmp_path / "c.pfm")


def test_ground_truth_formats_agree(tmp_path):
    d = np.array([[0, 8, 16], [24, 0, 40]], np.uint16)  # scale 8, 0 = unknown
    cv2.imwrite(str(tmp_path / "g.pgm"), d.astype(np.uint8))
    cv2.imwrite(str(tmp_path / "g.png"), d * 100)
    expect = np.array([[np.nan, 1, 2], [3, np.nan, 5]], np.float32)
    write_pfm(tmp_path / "g.pfm", np.where(np.isnan(expect), np.inf, expect))
    np.save(tmp_path / "g.npy", expect)
    for name, scale in (("g.pgm", 8), ("g.png", 800), ("g.pfm", 1), ("g.npy", 1)):
        got = read_ground_truth(tmp_path / name, scale, 0)
        assert np.array_equal(np.isnan(got), np.isnan(expect)), name
        assert np.allclose(got[~np.isnan(got)], expect[~np.isnan(expect)]), name
    (tmp_path / "g.txt").write_text("1")
    with pytest.raises(InputError, match="unknown file type"):
        read_ground_truth(tmp_path / "g.txt")
    with pytest.raises(InputError, match="no such file"):
        read_ground_truth(tmp_path / "none.pgm")


def test_shared_scenes_load(shared_data):
    dirs = scene_dirs(shared_data / "stereo")
    assert len(dirs) == 8
    s = load_scene_dir(shared_data / "stereo" / "cones")
    assert s.left.shape == (375, 450, 3) and s.gt_px.shape == (375, 450)
    assert s.max_disp_px == 55
    assert np.nanmax(s.gt_px) <= 55 and np.isnan(s.gt_px).mean() == pytest.approx(1 - 0.9678, abs=0.002)


def test_scene_folder_errors(tmp_path):
    with pytest.raises(InputError, match="data_dir"):
        scene_dirs(tmp_path / "missing")
    with pytest.raises(InputError, match="no scene folders"):
        scene_dirs(tmp_path)
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "meta.json").write_text("{not json")
    with pytest.raises(InputError, match="meta.json"):
        load_scene_dir(tmp_path / "s")
    (tmp_path / "s" / "meta.json").write_text(json.dumps({"left": "l.png", "right": "r.png", "disparity_left": "d.npy"}))
    with pytest.raises(InputError, match="left"):
        load_scene_dir(tmp_path / "s")


def test_evaluate_scenes_rows(tsukuba):
    rows = evaluate_scenes([tsukuba], lambda s: s.gt_px + 0.5)
    assert rows[0]["scene"] == "tsukuba" and rows[0]["bad2"] == 0.0 and rows[0]["mse"] == pytest.approx(0.25)
    assert rows[0]["time_s"] >= 0
    assert mean_row(rows + rows)["bad1"] == 0.0
