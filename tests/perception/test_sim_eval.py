import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception.sim_eval import evaluate_sim


@pytest.fixture(scope="module")
def lab_eval(lab_scene):
    return evaluate_sim(lab_scene, max_pairs=1)


def test_flat_ground_elevation_within_a_centimetre(lab_eval):
    r = lab_eval
    assert r.scene == "lab" and r.n_pairs == 1 and r.method == "sgbm"
    assert r.flat.n_px > 100_000 and r.flat.density > 0.99
    assert r.flat.elev_rmse_cm <= 1.0
    assert abs(r.flat.elev_bias_cm) < 0.2
    assert r.flat.disp_rmse_px < 0.2


def test_errors_are_larger_near_features(lab_eval):
    assert lab_eval.other.elev_rmse_cm > lab_eval.flat.elev_rmse_cm


def test_relief_checks_are_for_hills_and_pits_only(lab_eval, lab_scene):
    kinds = {o.kind for o in lab_scene.truth.obstacles if abs(o.height_m) >= 0.05 and o.kind in ("hill", "pit")}
    assert {c.kind for c in lab_eval.reliefs} <= kinds
    assert len(lab_eval.reliefs) == sum(o.kind in ("hill", "pit") and abs(o.height_m) >= 0.05
                                        for o in lab_scene.truth.obstacles)
    assert any(np.isfinite(c.true_relief_m) for c in lab_eval.reliefs)  # the first pair sees a pit
    for c in lab_eval.reliefs:
        if np.isfinite(c.true_relief_m):  # seen in this pair
            assert c.detected, c


def test_bad_arguments(lab_scene):
    with pytest.raises(InputError, match="max_pairs"):
        evaluate_sim(lab_scene, max_pairs=0)
