"""The emulator commands: they start, serve, stop, and refuse bad options in one line."""

import pytest
from typer.testing import CliRunner

from heteronav.cli import app

from .conftest import LINK_HOST

runner = CliRunner()


def test_rover_sim_serves_and_stops():
    pytest.importorskip("pymavlink", reason="the robots extra (pymavlink) is not installed")
    res = runner.invoke(app, ["rover-sim", "--mavlink", f"udpin:{LINK_HOST}:0", "--duration", "0.2"])
    assert res.exit_code == 0, res.output
    assert "rover-sim: scene 'lab'" in res.output


def test_rover_sim_bad_connection():
    pytest.importorskip("pymavlink", reason="the robots extra (pymavlink) is not installed")
    res = runner.invoke(app, ["rover-sim", "--mavlink", "nonsense", "--duration", "0.2"])
    assert res.exit_code == 2 and "mavlink:" in res.output and "Traceback" not in res.output


def test_tello_sim_serves_and_bad_port():
    res = runner.invoke(app, ["tello-sim", "--host", LINK_HOST, "--port", "0", "--duration", "0.2"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["tello-sim", "--host", LINK_HOST, "--port", "70000", "--duration", "0.2"])
    assert res.exit_code == 2 and "--port: expected a port in 0-65535" in res.output


def test_land_uav_bad_spec():
    for bad, msg in (("bogus", "--uav: expected tello:HOST"), ("tello:127.0.0.1:x", "--uav: the port")):
        res = runner.invoke(app, ["land", "--uav", bad])
        assert res.exit_code == 2 and msg in res.output
