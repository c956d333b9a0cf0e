"""``Mission`` checks its config before any work or output."""

import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.mission.pipeline import Mission, MissionConfig, run_mission


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_bad_seed_is_an_input_error_naming_the_option(seed):
    with pytest.raises(InputError, match=r"^--seed: expected a non-negative integer"):
        Mission(MissionConfig(seed=seed))


def test_good_seeds_are_accepted():
    Mission(MissionConfig(seed=None))
    Mission(MissionConfig(seed=0))
    Mission(MissionConfig(seed=12345))


def test_negative_seed_fails_before_any_output(tmp_path):
    out = tmp_path / "mission"
    with pytest.raises(InputError, match="--seed"):
        run_mission(MissionConfig(seed=-1), out)
    assert not out.exists()
    res = CliRunner().invoke(app, ["mission", "--seed", "-1", "--out", str(out)])
    assert res.exit_code != 0 and "--seed" in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not out.exists()
