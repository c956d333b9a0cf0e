"""Learned patch similarity (thesis section 3.1.2.1): classifiers on patch pairs as a matching cost.

Dataset (:func:`patch_pairs`): for sampled left pixels with ground truth, the **positive** pair is
the left patch and the right patch at the true disparity; the **negative** pair is the same left
patch with a right patch from the same row, moved away from the true match one pixel at a time until
its mean absolute difference exceeds ``neg_multiplier`` times the positive's (and ``neg_min_grey``).
Features are ``|L - R|`` flattened (``"absdiff"``, the thesis's choice) or the flattened
concatenation ``[L, R]`` (``"concat"``).

Classifiers (:data:`CLASSIFIERS`, scikit-learn, optional extra ``learn``): multinomial and Gaussian
naive Bayes, a Gini decision tree, logistic regression and AdaBoost over depth-1 trees.

Matching (:func:`match_learned`): the cost of disparity d at a pixel is ``1 - P(match)`` for the
pair at d; winner takes all. A fitted model is passed as ``model=``; without one the method uses
the logistic-regression model shipped in ``heteronav/data/stereo_patch_logreg.json`` (trained by
``benchmarks/stereo_classifier_bench.py``), whose inference needs only NumPy.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources

import numba as nb
import numpy as np

from heteronav.errors import InputError, MissingExtraError
from heteronav.perception.volume import wta_left_right

#: Feature kinds.
FEATURES = ("absdiff", "concat")
#: Classifier names understood by :func:`make_classifier`.
CLASSIFIERS = ("mnb", "gnb", "tree", "logreg", "adaboost")
#: Block sizes of the thesis.
THESIS_BLOCKS = (7, 11, 15)
#: The thesis's AdaBoost grid (fig. 3.5): (learning rate, number of estimators).
THESIS_ADABOOST_GRID = ((1.0, 50), (1.0, 20), (1.0, 5), (0.5, 50), (0.5, 20), (0.5, 5))
#: The shipped default model (package data).
SHIPPED_MODEL = "stereo_patch_logreg.json"


@dataclass(frozen=True)
class PatchDataset:
    """Labelled patch-pair features.

    Attributes
    ----------
    X : (N, F) float32 ndarray
        Features in grey levels (F = block² for absdiff, 2 block² for concat).
    y : (N,) int8 ndarray
        1 = positive (matching) pair, 0 = negative.
    block : int
    feature : str
    """

    X: np.ndarray
    y: np.ndarray
    block: int
    feature: str


@nb.njit(cache=True)
def _pairs(left, right, gt, rows, cols, signs, block, neg_mult, neg_min, max_off, concat):
    h, w = left.shape
    k = block // 2
    nf = block * block * (2 if concat else 1)
    out = np.empty((2 * rows.size, nf), np.float32)
    lab = np.empty(2 * rows.size, np.int8)
    n = 0
    for i in range(rows.size):
        r, c = rows[i], cols[i]
        d = gt[r, c]
        cr = int(np.floor(c - d + 0.5))
        if cr - k < 0 or cr + k >= w:
            continue
        pos = 0.0
        for a in range(-k, k + 1):
            for b in range(-k, k + 1):
                pos += abs(left[r + a, c + b] - right[r + a, cr + b])
        pos /= block * block
        found = -1
        for step in range(1, max_off + 1):
            cn = cr + signs[i] * step
            if cn - k < 0 or cn + k >= w:
                break
            neg = 0.0
            for a in range(-k, k + 1):
                for b in range(-k, k + 1):
                    neg += abs(left[r + a, c + b] - right[r + a, cn + b])
            neg /= block * block
            if neg > max(neg_mult * pos, neg_min):
                found = cn
                break
        if found < 0:
            continue
        for which in range(2):
            cc = cr if which == 0 else found
            j = 0
            for a in range(-k, k + 1):
                for b in range(-k, k + 1):
                    lv = left[r + a, c + b]
                    rv = right[r + a, cc + b]
                    if concat:
                        out[n, j] = lv
                        out[n, j + block * block] = rv
                    else:
                        out[n, j] = abs(lv - rv)
                    j += 1
            lab[n] = 1 if which == 0 else 0
            n += 1
    return out[:n], lab[:n]


def patch_pairs(scenes, block: int = 7, feature: str = "absdiff", per_scene: int = 5000, *,
                neg_multiplier: float = 3.0, neg_min_grey: float = 8.0, max_offset_px: int = 16,
                rng=None) -> PatchDataset:
    """Positive and negative patch pairs from scenes with ground truth.

    Parameters
    ----------
    scenes : sequence of StereoScene
        From :func:`heteronav.perception.evaluate.load_scene_dir`.
    block : int
        Odd patch side [px].
    feature : {"absdiff", "concat"}
    per_scene : int
        Left pixels sampled per scene (each gives one positive and at most one negative).
    neg_multiplier, neg_min_grey : float
        A negative's mean |L - R| must exceed both ``neg_multiplier`` x the positive's and this.
    max_offset_px : int
        Farthest offset tried for a negative.
    rng : Generator or int, optional

    Returns
    -------
    PatchDataset
    """
    if feature not in FEATURES:
        raise InputError(f"feature: expected one of {FEATURES}, got {feature!r}")
    if block < 3 or block % 2 == 0:
        raise InputError(f"block: expected an odd size >= 3, got {block}")
    gen = np.random.default_rng(rng)
    xs, ys = [], []
    k = block // 2
    for s in scenes:
        grey_l, grey_r = _grey(s.left), _grey(s.right)
        gt = s.gt_px
        h, w = gt.shape
        ok = np.isfinite(gt)
        ok[:k] = ok[h - k:] = False
        ok[:, :k] = ok[:, w - k:] = False
        idx = np.flatnonzero(ok)
        pick = gen.choice(idx, size=min(per_scene, idx.size), replace=False)
        rows, cols = np.divmod(pick, w)
        signs = gen.choice(np.array([-1, 1]), size=pick.size)
        X, y = _pairs(grey_l, grey_r, np.nan_to_num(gt, nan=0.0).astype(np.float32), rows.astype(np.int64),
                      cols.astype(np.int64), signs.astype(np.int64), int(block), float(neg_multiplier),
                      float(neg_min_grey), int(max_offset_px), feature == "concat")
        xs.append(X)
        ys.append(y)
    return PatchDataset(np.concatenate(xs), np.concatenate(ys), int(block), feature)


def make_classifier(name: str, rng=None, *, learning_rate: float = 1.0, n_estimators: int = 50):
    """A fresh scikit-learn classifier by name (see :data:`CLASSIFIERS`).

    Raises
    ------
    MissingExtraError
        If scikit-learn is not installed (extra ``learn``).
    """
    try:
        from sklearn.ensemble import AdaBoostClassifier
        from sklearn.linear_model import LogisticRegression
        from sklearn.naive_bayes import GaussianNB, MultinomialNB
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler
        from sklearn.tree import DecisionTreeClassifier
    except ImportError:
        raise MissingExtraError("scikit-learn", "learn") from None
    seed = int(np.random.default_rng(rng).integers(2**31 - 1))
    if name == "mnb":
        return MultinomialNB(alpha=1.0)
    if name == "gnb":
        return GaussianNB()
    if name == "tree":
        return DecisionTreeClassifier(criterion="gini", random_state=seed)
    if name == "logreg":
        return make_pipeline(StandardScaler(), LogisticRegression(max_iter=500))
    if name == "adaboost":
        return AdaBoostClassifier(DecisionTreeClassifier(max_depth=1), learning_rate=learning_rate,
                                  n_estimators=n_estimators, random_state=seed)
    raise InputError(f"classifier: expected one of {CLASSIFIERS}, got {name!r}")


@dataclass(frozen=True)
class PatchModel:
    """A fitted patch classifier with the patch geometry it was trained on.

    ``predict_match`` maps (N, F) features to P(match) in [0, 1].
    """

    estimator: object
    block: int
    feature: str
    name: str = "model"

    def predict_match(self, X: np.ndarray) -> np.ndarray:
        est = self.estimator
        if isinstance(est, LinearPatchModel):
            return est.predict_match(X)
        proba = est.predict_proba(X)
        classes = list(est.classes_)
        return proba[:, classes.index(1)].astype(np.float32)


@dataclass(frozen=True)
class LinearPatchModel:
    """Logistic regression in NumPy: P(match) = sigmoid(((X - mean) / scale) . coef + intercept)."""

    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: float

    def predict_match(self, X: np.ndarray) -> np.ndarray:
        z = ((X - self.mean) / self.scale) @ self.coef + self.intercept
        return (1.0 / (1.0 + np.exp(-np.clip(z, -40, 40)))).astype(np.float32)

    @classmethod
    def from_pipeline(cls, pipeline) -> "LinearPatchModel":
        """From a fitted ``StandardScaler + LogisticRegression`` pipeline (positive class = 1)."""
        scaler, lr = pipeline[0], pipeline[-1]
        sign = 1.0 if list(lr.classes_).index(1) == 1 else -1.0
        return cls(scaler.mean_.astype(np.float32), scaler.scale_.astype(np.float32),
                   (sign * lr.coef_[0]).astype(np.float32), float(sign * lr.intercept_[0]))


def fit_patch_model(data: PatchDataset, name: str, rng=None, **params) -> PatchModel:
    """Fit a classifier of :data:`CLASSIFIERS` on a dataset; logistic regression comes back in NumPy form."""
    est = make_classifier(name, rng, **params)
    est.fit(data.X, data.y)
    if name == "logreg":
        est = LinearPatchModel.from_pipeline(est)
    return PatchModel(est, data.block, data.feature, name)


def save_linear_model(model: PatchModel) -> dict:
    """JSON-ready dict of a logistic-regression :class:`PatchModel`."""
    e = model.estimator
    if not isinstance(e, LinearPatchModel):
        raise InputError("model: only logistic-regression models are saved as JSON")
    return {"kind": "logreg", "block": model.block, "feature": model.feature, "mean": e.mean.tolist(),
            "scale": e.scale.tolist(), "coef": e.coef.tolist(), "intercept": e.intercept}


def load_linear_model(d: dict) -> PatchModel:
    """Inverse of :func:`save_linear_model`."""
    try:
        e = LinearPatchModel(np.asarray(d["mean"], np.float32), np.asarray(d["scale"], np.float32),
                             np.asarray(d["coef"], np.float32), float(d["intercept"]))
        return PatchModel(e, int(d["block"]), str(d["feature"]), "logreg")
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"model: malformed patch-model description ({exc})") from None


def shipped_model() -> PatchModel:
    """The logistic-regression patch model shipped with the package."""
    text = resources.files("heteronav").joinpath("data", SHIPPED_MODEL).read_text(encoding="utf-8")
    return load_linear_model(json.loads(text))


def _grey(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img, np.uint8), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(img, np.float32)


def _features(left: np.ndarray, right: np.ndarray, d: int, block: int, feature: str) -> np.ndarray:
    """(H*W, F) features of every left pixel paired with right pixel (u - d); edges replicated."""
    k = block // 2
    h, w = left.shape
    shifted = np.empty_like(right)
    if d > 0:
        shifted[:, d:] = right[:, : w - d]
        shifted[:, :d] = right[:, :1]
    else:
        shifted[:] = right
    lp = np.pad(left, k, mode="edge")
    rp = np.pad(shifted, k, mode="edge")
    win_l = np.lib.stride_tricks.sliding_window_view(lp, (block, block)).reshape(h * w, block * block)
    win_r = np.lib.stride_tricks.sliding_window_view(rp, (block, block)).reshape(h * w, block * block)
    if feature == "absdiff":
        return np.abs(win_l - win_r)
    return np.concatenate([win_l, win_r], axis=1)


def learned_cost_volume(left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int,
                        model: PatchModel) -> np.ndarray:
    """(H, W, D) float32 cost ``1 - P(match)``; matches leaving the right image cost +inf."""
    h, w = left.shape
    n = max_disp - min_disp + 1
    cost = np.empty((h, w, n), np.float32)
    cols = np.arange(w)
    for k in range(n):
        d = min_disp + k
        p = model.predict_match(_features(left, right, d, model.block, model.feature)).reshape(h, w)
        c = 1.0 - p
        c[:, cols < d] = np.inf
        cost[:, :, k] = c
    return cost


def match_learned(method: str, left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int,
                  want_right: bool, model: PatchModel | None = None, **options):
    """Backend of ``disparity(method="classifier")``: learned cost and winner takes all.

    Raises
    ------
    InputError
        For unknown options or a model of the wrong type. ``method="cnn"`` is passed on to
        :func:`heteronav.perception.cnn.match_cnn` (option ``network``: an ONNX path).
    """
    if method == "cnn":
        from heteronav.perception.cnn import match_cnn

        network = options.pop("network", None)
        if options:
            raise InputError(f"{sorted(options)[0]}: not an option of method 'cnn' (options: network)")
        return match_cnn(left, right, min_disp, max_disp, want_right, network)
    if options:
        raise InputError(f"{sorted(options)[0]}: not an option of method 'classifier' (options: model)")
    if model is None:
        model = shipped_model()
    if not isinstance(model, PatchModel):
        raise InputError(f"model: expected a PatchModel, got {type(model).__name__}")
    vol = learned_cost_volume(left, right, min_disp, max_disp, model)
    return wta_left_right(vol, min_disp, 0.0, want_right)
