import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception import PostProcess, disparity
from heteronav.perception.evaluate import StereoScene, disparity_metrics
from heteronav.perception.learned import (PatchModel, fit_patch_model, load_linear_model, patch_pairs,
                                          save_linear_model, shipped_model)

MEDIAN_ONLY = PostProcess(lr_max_diff_px=None, speckle_size_px=0, fill=False, median_size_px=5)


@pytest.fixture(scope="module")
def planes_scene(planes_pair):
    left, right, gt = planes_pair
    return StereoScene("planes", np.dstack([left] * 3), np.dstack([right] * 3), gt, 16)


def test_patch_pairs_shape_labels_and_separation(planes_scene):
    data = patch_pairs([planes_scene], 7, "absdiff", 800, rng=1)
    n = data.y.size
    assert data.X.shape == (n, 49) and data.X.dtype == np.float32
    assert 0.3 < data.y.mean() <= 0.5 + 1e-9 and n > 800
    # positives come from the true disparity: |L - R| is zero on this noise-free pair away from the step;
    # negatives were pushed until their mean |L - R| exceeded 8 grey levels
    per_pair = data.X.mean(axis=1)
    assert np.median(per_pair[data.y == 1]) == 0.0
    assert per_pair[data.y == 0].min() > 8.0
    cat = patch_pairs([planes_scene], 7, "concat", 100, rng=1)
    assert cat.X.shape[1] == 98
    again = patch_pairs([planes_scene], 7, "absdiff", 800, rng=1)
    assert np.array_equal(again.X, data.X)


def test_patch_pairs_errors(planes_scene):
    with pytest.raises(InputError, match="feature"):
        patch_pairs([planes_scene], 7, "hog")
    with pytest.raises(InputError, match="block"):
        patch_pairs([planes_scene], 6)


@pytest.mark.parametrize("name", ["gnb", "tree", "logreg"])
def test_classifier_fits_and_separates(planes_scene, name):
    data = patch_pairs([planes_scene], 7, "absdiff", 1500, rng=2)
    model = fit_patch_model(data, name, rng=0)
    p = model.predict_match(data.X)
    assert p.shape == data.y.shape and np.all((p >= 0) & (p <= 1))
    assert np.mean((p >= 0.5) == (data.y == 1)) > 0.9


def test_logreg_cost_recovers_planes(planes_scene, planes_pair):
    left, right, gt = planes_pair
    model = fit_patch_model(patch_pairs([planes_scene], 7, "absdiff", 1500, rng=3), "logreg", rng=0)
    d = disparity(left, right, "classifier", 16, model=model, post=MEDIAN_ONLY).disparity_px
    assert d.shape == left.shape
    core = (slice(8, -8), slice(20, -8))
    assert disparity_metrics(d[core], gt[core])["bad1"] < 0.1


def test_linear_model_json_round_trip(planes_scene):
    model = fit_patch_model(patch_pairs([planes_scene], 7, "absdiff", 500, rng=4), "logreg", rng=0)
    back = load_linear_model(save_linear_model(model))
    X = np.random.default_rng(0).uniform(0, 60, (20, 49)).astype(np.float32)
    assert np.allclose(back.predict_match(X), model.predict_match(X))
    with pytest.raises(InputError, match="model"):
        load_linear_model({"block": 7})


def test_shipped_model_on_tsukuba_crop(tsukuba):
    model = shipped_model()
    assert isinstance(model, PatchModel) and model.block == 7 and model.feature == "absdiff"
    rows = slice(100, 200)
    d = disparity(tsukuba.left[rows], tsukuba.right[rows], "classifier", tsukuba.max_disp_px).disparity_px
    assert disparity_metrics(d, tsukuba.gt_px[rows])["bad2"] < 0.2


def test_learned_method_errors(planes_pair):
    left, right, _ = planes_pair
    with pytest.raises(InputError, match="window"):
        disparity(left, right, "classifier", 16, window=5)
    with pytest.raises(InputError, match="model"):
        disparity(left, right, "classifier", 16, model="gnb")


def test_missing_sklearn_names_the_extra(monkeypatch):
    import sys

    from heteronav.errors import MissingExtraError
    from heteronav.perception.learned import make_classifier

    monkeypatch.setitem(sys.modules, "sklearn", None)
    monkeypatch.setitem(sys.modules, "sklearn.ensemble", None)
    with pytest.raises(MissingExtraError, match=r"heteronav\[learn\]"):
        make_classifier("gnb")
