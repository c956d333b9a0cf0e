"""System identification: ARX, N4SID on known systems, fit %, logs, grey box, CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.vehicles.logs import generate_log, read_log, write_log
from heteronav.vehicles.sysid import fit_arx, fit_percent, identify, n4sid, predict_arx, simulate_arx, simulate_ss


def _second_order(n=4000, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    poles = np.array([0.9 + 0.2j, 0.9 - 0.2j])
    a = np.real(np.poly(poles))  # [1, a1, a2]
    u = rng.normal(size=n)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = -a[1] * y[t - 1] - a[2] * y[t - 2] + 0.5 * u[t - 1] + 0.2 * u[t - 2]
    return y + noise * rng.normal(size=n), u[:, None], poles, a


def test_arx_recovers_known_system_and_predicts():
    y, u, poles, a = _second_order()
    m = fit_arx(y, u, 2, 2, 1)
    assert np.allclose(m.a, a[1:], atol=1e-8) and np.allclose(m.b[0], [0.5, 0.2], atol=1e-8)
    free = simulate_arx(m, u[-500:], y[-500:-498])
    assert fit_percent(y[-498:], free) > 99.9
    assert fit_percent(y[100:], predict_arx(m, y, u, 5)[100:]) > 99.9
    with pytest.raises(InputError, match="samples"):
        fit_arx(y[:5], u[:5], 2, 2, 1)


def test_n4sid_known_poles():
    y, u, poles, _ = _second_order(noise=0.01)
    m = n4sid(y[:, None], u, order=2, block_rows=8)
    est = np.sort_complex(m.poles)
    assert np.allclose(est, np.sort_complex(poles), atol=0.01)
    assert fit_percent(y[-1000:], simulate_ss(m, u[-1000:], None)[:, 0][:]) > 80  # zero initial state
    with pytest.raises(InputError, match="order"):
        n4sid(y[:, None], u, order=0)


def test_fit_percent_reference_values():
    y = np.array([1.0, 2.0, 3.0])
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full(3, 2.0)) == pytest.approx(0.0)
    assert np.isnan(fit_percent(y, [np.nan, 1, 1]))


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    log = generate_log(duration_s=12.0, rate_hz=1000.0, rng=1)
    path = tmp_path_factory.mktemp("logs") / "log.csv"
    write_log(path, log)
    return log, path


def test_log_round_trip(short_log):
    log, path = short_log
    back = read_log(path)
    assert np.allclose(back.outputs, log.outputs, atol=1e-6) and back.truth["mass_kg"] == 0.087
    assert back.rate_hz == pytest.approx(1000.0)


def test_read_log_errors(short_log, tmp_path):
    _, path = short_log
    lines = path.read_text().splitlines()
    hdr = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    bad = tmp_path / "missing.csv"
    bad.write_text(lines[hdr].replace("x_m,", "xx,") + "\n" + "\n".join(lines[hdr + 1:]))
    with pytest.raises(InputError, match="missing required column.*x_m"):
        read_log(bad)
    rows = lines[hdr + 1:]
    rows[10] = ",".join(["nan"] + rows[10].split(",")[1:])
    nan = tmp_path / "nan.csv"
    nan.write_text("\n".join([lines[hdr], *rows]))
    with pytest.raises(InputError, match=f"NaN.*row.*{10 + 2}"):
        read_log(nan)
    rows = lines[hdr + 1:]
    rows[20], rows[21] = rows[21], rows[20]
    nm = tmp_path / "nm.csv"
    nm.write_text("\n".join([lines[hdr], *rows]))
    with pytest.raises(InputError, match="not strictly increasing"):
        read_log(nm)
    few = tmp_path / "few.csv"
    few.write_text("\n".join(lines[hdr:hdr + 20]))
    with pytest.raises(InputError, match="at least"):
        read_log(few)
    with pytest.raises(InputError, match="no such file"):
        read_log(tmp_path / "nope.csv")


def test_grey_box_close_to_truth(short_log):
    log, _ = short_log
    res = identify(log)
    grey = {g["name"]: g for g in res.table["grey_box"]}
    for name in ("thrust_coeff_n_s2", "jx_kg_m2", "jy_kg_m2", "yaw_coeff_over_jz"):
        assert abs(grey[name]["error_pct"]) < 2.0, name
    outs = [o["output"] for o in res.table["outputs"]]
    assert outs == ["x", "y", "z", "roll", "pitch", "yaw"]


def test_cli_sysid_and_ugv(short_log, tmp_path):
    _, path = short_log
    runner = CliRunner()
    r = runner.invoke(app, ["sysid", "fit", str(path), "--out", str(tmp_path / "fit")])
    assert r.exit_code == 0, r.output
    table = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert table["outputs"][0]["output"] == "x" and "free_run_fit_pct" in table["outputs"][0]["models"]["arx_reference"]
    assert (tmp_path / "fit" / "plot_arx_reference.png").exists()
    r = runner.invoke(app, ["sysid", "fit", str(tmp_path / "none.csv"), "--out", str(tmp_path / "f2")])
    assert r.exit_code == 2 and "no such file" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["ugv", "track", "--json", str(tmp_path / "u.json")])
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "u.json").read_text())
    assert m["rms_cross_track_m"] < 0.02 and {"max_cross_track_m", "final_error_m"} <= set(m)
    r = runner.invoke(app, ["ugv", "track", "--slip", "1.5", "--json", str(tmp_path / "bad.json")])
    assert r.exit_code == 2 and not (tmp_path / "bad.json").exists()
