import pytest

from heteronav.errors import InputError
from heteronav.sim import load_config, scene_config
from heteronav.sim.config import config_from_dict


def test_yaml_and_toml_load_the_same_config(tmp_path):
    (tmp_path / "a.yaml").write_text("name: mine\nseed: 3\nn_boxes: 1\nsurvey:\n  overlap: 0.5\n")
    (tmp_path / "a.toml").write_text('name = "mine"\nseed = 3\nn_boxes = 1\n[survey]\noverlap = 0.5\n')
    a, b = load_config(tmp_path / "a.yaml"), load_config(tmp_path / "a.toml")
    assert a == b
    assert a.survey.overlap == 0.5 and a.n_boxes == 1 and a.survey.altitude_m == 1.75


def test_unknown_key_is_an_error(tmp_path):
    (tmp_path / "b.yaml").write_text("name: x\nsurvey:\n  overlapp: 0.5\n")
    with pytest.raises(InputError, match="survey.overlapp: unknown key"):
        load_config(tmp_path / "b.yaml")
    with pytest.raises(InputError, match="colour: unknown key"):
        config_from_dict({"colour": "red"})


def test_bad_values_are_errors(tmp_path):
    with pytest.raises(InputError, match="survey.overlap"):
        config_from_dict({"survey": {"overlap": 1.5}})
    with pytest.raises(InputError, match="n_boxes: expected int"):
        config_from_dict({"n_boxes": "many"})
    (tmp_path / "c.yaml").write_text("name: [unclosed\n")
    with pytest.raises(InputError, match="cannot parse"):
        load_config(tmp_path / "c.yaml")
    with pytest.raises(InputError, match="no such file"):
        load_config(tmp_path / "missing.yaml")


def test_configs_are_frozen_and_replace_nested():
    cfg = scene_config("lab")
    with pytest.raises(AttributeError):
        cfg.seed = 3  # type: ignore[misc]
    new = cfg.replace(**{"survey.overlap": 0.4, "seed": 9})
    assert new.survey.overlap == 0.4 and new.seed == 9 and cfg.survey.overlap == 0.8
