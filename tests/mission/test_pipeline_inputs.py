"""The mission checks its options before any work or output."""

import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.mission.config import MissionConfig
from heteronav.mission.run import run_mission


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_bad_seed_is_an_input_error_naming_the_option(seed, tmp_path):
    with pytest.raises(InputError, match=r"^--seed: expected a non-negative integer"):
        run_mission("lab", tmp_path / "m", seed=seed)
    assert not (tmp_path / "m").exists()


def test_good_seeds_are_accepted_by_the_config():
    for s in (0, 12345):
        assert MissionConfig(seed=s).seed == s


def test_negative_seed_fails_before_any_output(tmp_path):
    out = tmp_path / "mission"
    res = CliRunner().invoke(app, ["mission", "--seed", "-1", "--out", str(out)])
    assert res.exit_code != 0 and "--seed" in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    (["--planner", "nope"], "--planner"),
    (["--stitch", "nope"], "stitch.method"),
    (["--scene", "nope"], "--scene"),
    (["--start-m", "1,2,3"], "--start-m"),
])
def test_bad_options_are_one_line_and_write_nothing(tmp_path, args, needle):
    out = tmp_path / "mission"
    res = CliRunner().invoke(app, ["mission", *args, "--out", str(out)])
    assert res.exit_code != 0 and needle in res.output and "Traceback" not in res.output, res.output
    assert not out.exists()
