"""``heteronav land``: JSON contents, plot, and one-line errors."""

import json

from typer.testing import CliRunner

from heteronav.cli import app

runner = CliRunner()


def test_land_writes_json_and_plot(tmp_path):
    out = tmp_path / "land.json"
    res = runner.invoke(app, ["land", "--trials", "1", "--ugv-speed", "0", "--frame-rate", "15", "--seed", "1",
                              "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert data["success_rate"] == 1.0 and data["median_error_m"] < 0.03
    assert len(data["per_trial"]) == 1 and data["per_trial"][0]["status"] == "landed"
    assert (tmp_path / "land_plot.png").stat().st_size > 1000
    assert "success 100.0 %" in res.output


def test_bad_options_exit_nonzero_with_one_line(tmp_path):
    for args, name in ((["--trials", "0"], "--trials"), (["--ugv-speed", "9"], "--ugv-speed"),
                       (["--path", "zigzag"], "--path"), (["--plot", str(tmp_path / "p.jpg")], "--plot")):
        res = runner.invoke(app, ["land", *args])
        assert res.exit_code != 0
        assert name in res.output and "Traceback" not in res.output
        assert len(res.output.strip().splitlines()) == 1
