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
    with pytest.raises(InputError, match=f"NaN.*line.*\\b{10 + 2}\\b"):
        read_log(nan)
    # with the metadata lines and a blank line kept, the reported number is still the file's line
    nan_meta = tmp_path / "nan_meta.csv"
    nan_meta.write_text("\n".join([*lines[:hdr + 1], "", *rows]))
    expected = hdr + 1 + 1 + 10 + 1  # metadata + header, the blank line, ten good rows, then the NaN row
    assert nan_meta.read_text().splitlines()[expected - 1].startswith("nan")
    with pytest.raises(InputError, match=f"line\\(s\\) {expected}\\b"):
        read_log(nan_meta)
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
    # a short row and a long row: named by line, not reported as a numpy shape error
    for name, change in (("short", lambda r: ",".join(r.split(",")[:-2])), ("long", lambda r: r + ",0")):
        rows = lines[hdr + 1:]
        rows[30] = change(rows[30])
        ragged = tmp_path / f"{name}.csv"
        ragged.write_text("\n".join([lines[hdr], *rows]))
        with pytest.raises(InputError, match=f"line {30 + 2} has a different number of fields than the header"):
            read_log(ragged)
    rows = lines[hdr + 1:]
    rows[40] = ",".join(["abc"] + rows[40].split(",")[1:])
    text = tmp_path / "text.csv"
    text.write_text("\n".join([lines[hdr], *rows]))
    with pytest.raises(InputError, match=f"non-numeric value at line {40 + 2}\\b"):
        read_log(text)
    header_only = tmp_path / "header_only.csv"
    header_only.write_text(lines[hdr] + "\n")
    with pytest.raises(InputError, match="at least .* got 0"):
        read_log(header_only)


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


def test_log_has_attitude_set_points_and_old_logs_still_read(short_log, tmp_path):
    log, path = short_log
    back = read_log(path)
    assert back.attitude_reference_rad is not None
    assert np.allclose(back.attitude_reference_rad, log.attitude_reference_rad, atol=1e-6)
    # A log without the new columns (e.g. from a Tello) still fits; the notes say what was skipped.
    lines = path.read_text().splitlines()
    hdr = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    names = lines[hdr].split(",")
    keep = [i for i, n in enumerate(names) if n not in ("roll_ref_deg", "pitch_ref_deg")]
    old = tmp_path / "old.csv"
    old.write_text("\n".join([",".join(names[i] for i in keep)]
                             + [",".join(r.split(",")[i] for i in keep) for r in lines[hdr + 1:]]))
    res = identify(read_log(old))
    assert any("roll_ref_deg" in n and "inner_loop" in n for n in res.table["notes"])
    assert "inner_loop" not in res.table["outputs"][3]["models"]


@pytest.fixture(scope="module")
def full_log():
    # The thesis's length (50 s at 1 kHz): the 90 % attitude target is stated for it.
    return generate_log(duration_s=50.0, rate_hz=1000.0, rng=3)


def test_inner_loop_recovers_controller_gains_and_fits_attitude(full_log):
    # Ground truth: the logging flight's attitude PD (kp = wn^2, kd = 2 wn per axis).
    from heteronav.vehicles.control.pid import CascadedPidGains

    res = identify(full_log)
    g = CascadedPidGains()
    m = res.models["inner_loop"]
    assert np.allclose(m["kp_per_s2"][:2], [g.roll.kp, g.pitch.kp], rtol=0.05)
    assert np.allclose(m["kd_per_s"][:2], [g.roll.kd, g.pitch.kd], rtol=0.05)
    # Yaw's gains are not recovered (its small torque authority is disturbed by the dither and by
    # the roll/pitch demand sharing the motors); its fit is still checked below.
    for o in res.table["outputs"][3:]:
        fit = o["models"]["inner_loop"]
        assert fit["free_run_fit_pct"] > 90 and fit["prediction_fit_pct"] > 90, o["output"]


def test_unhold_removes_sample_and_hold():
    from heteronav.vehicles.sysid.greybox import unhold

    t = np.arange(0.0, 1.0, 1e-3)
    held = np.repeat(np.sin(2 * np.pi * t[::30]), 30)[: len(t)][:, None]
    back = unhold(t, held)[:, 0]
    inner = slice(0, len(t) - 30)
    # Linear interpolation error bound: h^2 / 8 max|f''| with h = 30 ms.
    assert np.max(np.abs(back[inner] - np.sin(2 * np.pi * t[inner]))) <= 0.03 ** 2 / 8 * (2 * np.pi) ** 2
    assert np.max(np.abs(held[inner, 0] - np.sin(2 * np.pi * t[inner]))) > 0.1


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_grey_box_drag_within_5_pct_over_seeds(seed, full_log):
    from heteronav.vehicles.sysid.greybox import estimate_grey_box, true_grey_box_values

    log = full_log if seed == 3 else generate_log(duration_s=50.0, rate_hz=1000.0, rng=seed)
    truth = true_grey_box_values(log.truth)
    est = estimate_grey_box(log.t_s, log.motors_rad_s, log.outputs, log.gyro_rad_s, log.accel_m_s2,
                            log.truth["mass_kg"], log.truth["arm_m"], log.truth["inertia_kg_m2"][2])
    for e in est:
        assert abs(e.estimate - truth[e.name]) / truth[e.name] < 0.05, (seed, e.name, e.estimate)


def test_cli_refuses_unbounded_or_unwritable_runs_before_the_work(tmp_path):
    """Absurd lengths and unwritable outputs are one-line errors up front; nothing is written."""
    runner = CliRunner()
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    cases = [
        (["ugv", "track", "--speed", "1e-9", "--json", str(tmp_path / "u.json")], "--speed"),
        (["ugv", "track", "--json", str(blocker / "u.json")], "--json"),
        (["ugv", "track", "--json", str(tmp_path)], "--json"),
        (["sysid", "log", "--duration-s", "1e12", "--out", str(tmp_path / "l.csv")], "duration_s"),
        (["sysid", "log", "--duration-s", "0.05", "--out", str(tmp_path / "l.csv")], "at least"),
        (["sysid", "log", "--out", str(blocker / "l.csv")], "--out"),
        (["land", "--trials", "1", "--json", str(blocker / "l.json")], "--json"),
        # --out is checked before the log is read: the missing log is not what is reported
        (["sysid", "fit", str(tmp_path / "none.csv"), "--out", str(blocker / "fit")], "--out"),
        (["sysid", "fit", str(tmp_path / "none.csv"), "--out", str(blocker)], "--out"),
    ]
    for args, needle in cases:
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert needle in r.output and "Traceback" not in r.output, (args, r.output)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
