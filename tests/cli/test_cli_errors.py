"""One-line errors (exit code 2, no traceback, no partial output) and unit-preserving help, through
typer's CliRunner."""

import errno

import pytest
import typer
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.cli._ui import cli_errors

runner = CliRunner()
POSE = "1.2,1.3,1.7,0,0,90"


def _one_line_error(res, name):
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert lines[0].startswith("error:") and name in lines[0]
    return lines[0]


def test_render_with_a_folder_in_the_way_of_one_output_writes_none(tmp_path):
    out = tmp_path / "d2"
    (out / "v_depth.npy").mkdir(parents=True)
    res = runner.invoke(app, ["render", "lab", "--pose", POSE, "--out", str(out / "v.png")])
    line = _one_line_error(res, "--out")
    assert "v_depth.npy" in line and ".staging" not in line and ".d2." not in line
    assert sorted(p.name for p in out.iterdir()) == ["v_depth.npy"]


def test_render_into_an_unwritable_file_system_is_one_line(tmp_path):
    import os

    if not os.path.isdir("/proc/self"):
        pytest.skip("needs Linux /proc")
    res = runner.invoke(app, ["render", "lab", "--pose", POSE, "--out", "/proc/v.png"])
    _one_line_error(res, "--out")


@pytest.mark.parametrize("pose", ["nan,1.3,1.7,0,0,90", "1.2,inf,1.7,0,0,90", "1.2,1.3,1.7,0,-inf,90"])
def test_render_rejects_a_non_finite_pose(tmp_path, pose):
    res = runner.invoke(app, ["render", "lab", "--pose", pose, "--out", str(tmp_path / "v.png")])
    _one_line_error(res, "--pose")
    assert not (tmp_path / "v.png").exists()


def test_scene_show_rejects_a_negative_seed():
    res = runner.invoke(app, ["scene", "show", "lab", "--seed", "-1"])
    _one_line_error(res, "seed")


@pytest.mark.parametrize("text, key", [("seed: -4\n", "seed"), ("hill_height_m: abc\n", "hill_height_m"),
                                       ("hill_height_m: 5\n", "hill_height_m"),
                                       ("camera: {dist: [0.1, 0.2]}\n", "camera.dist"),
                                       ("name: [unclosed\n", "config")])
def test_survey_with_a_bad_config_is_one_line(tmp_path, text, key):
    (tmp_path / "c.yaml").write_text(text)
    res = runner.invoke(app, ["survey", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "o")])
    _one_line_error(res, key)
    assert not (tmp_path / "o").exists() or list((tmp_path / "o").iterdir()) == []


def test_survey_with_a_config_that_is_not_utf8_is_one_line(tmp_path):
    (tmp_path / "c.yaml").write_bytes(b"name: caf\xe9\n")
    res = runner.invoke(app, ["survey", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "o")])
    _one_line_error(res, "config")


def test_any_os_error_is_one_line_with_exit_code_2():
    small = typer.Typer()

    @small.command()
    @cli_errors
    def boom() -> None:
        raise OSError(errno.EXDEV, "Invalid cross-device link", "/somewhere/v.npy")

    res = runner.invoke(small, [])
    line = _one_line_error(res, "/somewhere/v.npy")
    assert line == "error: Invalid cross-device link: /somewhere/v.npy"


@pytest.mark.parametrize("args, unit", [(["survey", "--help"], "[m]"), (["survey", "--help"], "[deg]"),
                                        (["ugv", "track", "--help"], "[m/s]"), (["ugv", "track", "--help"], "[m]"),
                                        (["render", "--help"], "x,y,z")])
def test_help_keeps_units_in_brackets(args, unit):
    res = runner.invoke(app, args, terminal_width=200)
    assert res.exit_code == 0, res.output
    assert unit in res.output
