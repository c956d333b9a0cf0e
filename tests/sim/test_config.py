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


def test_seed_must_be_a_non_negative_integer(tmp_path):
    with pytest.raises(InputError, match="^seed: expected an integer >= 0"):
        config_from_dict({"seed": -4})
    (tmp_path / "s.yaml").write_text("seed: -4\n")
    with pytest.raises(InputError, match="^seed:"):
        load_config(tmp_path / "s.yaml")
    with pytest.raises(InputError, match="^seed:"):
        scene_config("lab", -1)


@pytest.mark.parametrize("value", ["abc", 5, {"a": 1}, ["x", "y"]])
def test_a_range_that_is_not_a_list_of_numbers_names_its_key(value):
    with pytest.raises(InputError, match="^hill_height_m: expected a list of 2 numbers"):
        config_from_dict({"hill_height_m": value})


def test_tuples_of_the_wrong_length_are_errors():
    with pytest.raises(InputError, match="^camera.dist: expected a list of 5 numbers, got 2"):
        config_from_dict({"camera": {"dist": [0.1, 0.2]}})
    with pytest.raises(InputError, match="^hill_height_m: expected a list of 2 numbers, got 3"):
        config_from_dict({"hill_height_m": [0.1, 0.2, 0.3]})
    assert config_from_dict({"noise": {"bias_xyz_m": [0.1, 0, 0]}}).noise.bias_xyz_m == (0.1, 0.0, 0.0)


def test_a_config_that_is_not_utf8_is_an_input_error(tmp_path):
    (tmp_path / "e.yaml").write_bytes(b"name: caf\xe9\n")
    with pytest.raises(InputError, match="config: 'e.yaml' is not UTF-8"):
        load_config(tmp_path / "e.yaml")


def test_a_yaml_syntax_error_is_one_line_with_its_position(tmp_path):
    (tmp_path / "a.yaml").write_text("name: mine\nsurvey: [unclosed\n")
    with pytest.raises(InputError) as info:
        load_config(tmp_path / "a.yaml")
    msg = str(info.value)
    assert "\n" not in msg and "cannot parse 'a.yaml'" in msg and "line 3, column 1" in msg
