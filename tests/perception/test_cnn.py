import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception import disparity
from heteronav.perception.cnn import cosine_volume, features, load_network
from heteronav.perception.evaluate import StereoScene, disparity_metrics


def test_shipped_network_features_are_unit_length(planes_pair):
    left, _, _ = planes_pair
    f = features(load_network(), left)
    assert f.shape[:2] == left.shape and f.shape[2] >= 8
    assert np.allclose(np.linalg.norm(f, axis=2), 1.0, atol=1e-4)


def test_cosine_volume_by_hand():
    rng = np.random.default_rng(0)
    fl = rng.normal(size=(2, 6, 3)).astype(np.float32)
    fr = rng.normal(size=(2, 6, 3)).astype(np.float32)
    vol = cosine_volume(fl, fr, 1, 3)
    assert vol.shape == (2, 6, 3)
    assert vol[1, 4, 1] == pytest.approx(1 - fl[1, 4] @ fr[1, 2], abs=1e-5)
    assert np.isinf(vol[0, 0]).all() and np.isinf(vol[0, 1, 1])


def test_cnn_on_planes_and_tsukuba(planes_pair, tsukuba):
    left, right, gt = planes_pair
    d = disparity(left, right, "cnn", 16).disparity_px
    core = (slice(8, -8), slice(20, -8))
    assert disparity_metrics(d[core], gt[core])["bad1"] < 0.1
    rows = slice(100, 220)  # tsukuba is not among the training scenes
    d = disparity(tsukuba.left[rows], tsukuba.right[rows], "cnn", tsukuba.max_disp_px).disparity_px
    assert disparity_metrics(d, tsukuba.gt_px[rows])["bad2"] < 0.12  # the thesis's CNN: 0.22-0.39


def test_cnn_errors(planes_pair, tmp_path):
    left, right, _ = planes_pair
    (tmp_path / "x.onnx").write_bytes(b"junk")
    with pytest.raises(InputError, match="network"):
        disparity(left, right, "cnn", 16, network=tmp_path / "x.onnx")
    with pytest.raises(InputError, match="window"):
        disparity(left, right, "cnn", 16, window=3)


def test_training_a_tiny_network_lowers_the_loss(planes_pair, tmp_path):
    pytest.importorskip("torch", reason="PyTorch (extra 'train') is not installed")
    pytest.importorskip("onnx", reason="onnx (extra 'train') is not installed")
    from heteronav.perception.cnn_train import CNNTrainConfig, export_onnx, train_cnn

    left, right, gt = planes_pair
    scene = StereoScene("planes", np.dstack([left] * 3), np.dstack([right] * 3), gt, 16)
    cfg = CNNTrainConfig(layers=2, filters=6, samples_per_scene=1500, epochs=3, batch=128)
    net, log = train_cnn([scene], cfg, rng=0)
    assert len(log.epoch_loss) == 3 and log.epoch_loss[-1] < log.epoch_loss[0]
    assert log.epoch_accuracy[-1] > 0.8
    export_onnx(net, tmp_path / "n.onnx")
    d = disparity(left, right, "cnn", 16, network=tmp_path / "n.onnx").disparity_px
    assert d.shape == left.shape and np.isfinite(d).all()


def test_missing_torch_names_the_extra(monkeypatch):
    import sys

    from heteronav.errors import MissingExtraError
    from heteronav.perception.cnn_train import build_network

    monkeypatch.setitem(sys.modules, "torch", None)  # makes `import torch` fail
    with pytest.raises(MissingExtraError, match=r"heteronav\[train\]"):
        build_network(2, 4)
