"""PX4 ULog and ArduPilot dataflash logs read as FlightLogs: frames, table mapping, same model as the CSV."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.errors import InputError
from heteronav.vehicles.logs import generate_log, read_log, with_vehicle_metadata, write_log
from heteronav.vehicles.sysid import identify

pytest.importorskip("pyulog", reason="the logs extra (pyulog) is not installed")
pytest.importorskip("pymavlink", reason="the logs extra (pymavlink) is not installed")

from flightlog_writers import RAD_S_TO_RPM, write_dataflash, write_ulog  # noqa: E402

from heteronav.vehicles.log_formats import rpy_enu_from_ned_euler  # noqa: E402


def _rounded(log, rpm_step: float, angle_step_deg: float | None):
    """The flight at a format's resolution: rotor speeds to ``rpm_step`` rpm, angles to ``angle_step_deg``."""
    def deg(a):
        return np.radians(np.rint(np.degrees(a) / angle_step_deg) * angle_step_deg)

    fields = {"motors_rad_s": np.rint(log.motors_rad_s * RAD_S_TO_RPM / rpm_step) * rpm_step / RAD_S_TO_RPM}
    if angle_step_deg:
        fields["outputs"] = np.column_stack([log.outputs[:, :3], deg(log.outputs[:, 3:])])
        fields["reference"] = np.column_stack([log.reference[:, :3], deg(log.reference[:, 3])])
        fields["attitude_reference_rad"] = deg(log.attitude_reference_rad)
    return type(log)(**{**log.__dict__, **fields})


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """One simulated flight as CSV + ULog and as CSV + dataflash, each pair holding the same data: the
    flight rounded to the format's resolution first (PX4's esc_rpm is an int32 rpm; ArduPilot logs
    RPM in centi-rpm and attitude in centi-degrees; both autopilots' other fields are float32)."""
    log = generate_log(duration_s=8.0, rate_hz=500.0, rng=5)
    d = tmp_path_factory.mktemp("logs")
    ulog_flight, df_flight = _rounded(log, 1.0, None), _rounded(log, 0.01, 0.01)
    write_log(d / "flight_ulg.csv", ulog_flight)
    write_ulog(d / "flight.ulg", ulog_flight)
    write_log(d / "flight_bin.csv", df_flight)
    write_dataflash(d / "flight.bin", df_flight)
    return {"flight.ulg": ulog_flight, "flight.bin": df_flight}, d


def test_autopilot_frames_map_to_enu_flu():
    # Facing north, level, in NED (yaw 0) is yaw 90 deg in ENU; nose up (NED pitch +10 deg) lowers
    # nothing: in FLU a positive pitch lowers the nose, so it is -10 deg; right wing down is +roll in both.
    rpy = rpy_enu_from_ned_euler(np.radians([0.0, 0.0, 5.0]), np.radians([0.0, 10.0, 0.0]), np.radians([0.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.degrees(rpy), [[0, 0, 90], [0, -10, 90], [5, 0, 90]], atol=1e-9)
    # East in NED (yaw 90) is ENU yaw 0.
    np.testing.assert_allclose(rpy_enu_from_ned_euler([0.0], [0.0], [np.pi / 2])[0], [0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("name", ["flight.ulg", "flight.bin"])
def test_read_back_matches_the_flight(logs, name):
    flights, d = logs
    log = flights[name]
    back = read_log(d / name)
    np.testing.assert_allclose(back.t_s, log.t_s, rtol=0, atol=1e-9)
    # float32 fields; dataflash angles already on its centi-degree grid (float rounding only).
    att_tol = 1e-6
    np.testing.assert_allclose(back.motors_rad_s, log.motors_rad_s, atol=1e-3)
    np.testing.assert_allclose(back.outputs[:, :3], log.outputs[:, :3], atol=1e-5)
    np.testing.assert_allclose(back.outputs[:, 3:], log.outputs[:, 3:], atol=att_tol)
    np.testing.assert_allclose(back.gyro_rad_s, log.gyro_rad_s, atol=1e-5)
    np.testing.assert_allclose(back.accel_m_s2, log.accel_m_s2, atol=1e-4)
    np.testing.assert_allclose(back.reference, log.reference, atol=max(att_tol, 1e-5))
    np.testing.assert_allclose(back.attitude_reference_rad, log.attitude_reference_rad, atol=att_tol)


def _numbers(doc, path=""):
    """Flatten a models.json document into {path: float array} for numeric leaves and lists."""
    out = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.update(_numbers(v, f"{path}/{k}"))
    elif isinstance(doc, (list, tuple)) and doc and all(isinstance(x, (int, float)) for x in np.ravel(np.asarray(doc, dtype=object))):
        out[path] = np.asarray(doc, float)
    elif isinstance(doc, (list, tuple)):
        for i, v in enumerate(doc):
            out.update(_numbers(v, f"{path}[{i}]"))
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        out[path] = np.asarray([doc], float)
    return out


@pytest.mark.slow
@pytest.mark.slow
def test_ulog_and_dataflash_identify_the_csv_model_within_1_percent(logs):
    flights, d = logs
    for name, csv in (("flight.ulg", "flight_ulg.csv"), ("flight.bin", "flight_bin.csv")):
        ref = identify(read_log(d / csv))  # the CSV carries the simulator's truth: mass, arm, inertia
        want = _numbers(ref.models)
        assert len(want) > 10
        # An autopilot log does not: they are given as on the command line (--mass-kg, --arm-m, --jz).
        truth = flights[name].truth
        log = with_vehicle_metadata(read_log(d / name), mass_kg=truth["mass_kg"], arm_m=truth["arm_m"],
                                    jz_kg_m2=truth["inertia_kg_m2"][2])
        res = identify(log)
        got = _numbers(res.models)
        assert got.keys() == want.keys()
        grey_want = {g["name"]: g["estimate"] for g in ref.table["grey_box"]}
        grey_got = {g["name"]: g["estimate"] for g in res.table["grey_box"]}
        assert grey_got.keys() == grey_want.keys() and len(grey_want) >= 4
        for k, v in grey_want.items():
            assert abs(grey_got[k] - v) <= 0.01 * abs(v), (name, k, v, grey_got[k])
        for key, a in want.items():
            b = got[key]
            assert np.linalg.norm(b - a) <= 0.01 * np.linalg.norm(a) + 1e-12, (name, key, a, b)


def test_sysid_fit_cli_reads_ulog_and_bad_files_are_one_line(logs, tmp_path):
    _, d = logs
    runner = CliRunner()
    r = runner.invoke(app, ["sysid", "fit", str(d / "flight.ulg"), "--out", str(tmp_path / "fit")])
    assert r.exit_code == 0, r.output
    assert "grey box skipped" in r.output  # no mass or arm in a ULog
    r = runner.invoke(app, ["sysid", "fit", str(d / "flight.ulg"), "--mass-kg", "-1", "--out", str(tmp_path / "f3")])
    assert r.exit_code == 2 and "--mass-kg" in r.output
    assert json.loads((tmp_path / "fit" / "fit.json").read_text())["outputs"][0]["output"] == "x"
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog at all")
    r = runner.invoke(app, ["sysid", "fit", str(bad), "--out", str(tmp_path / "f2")])
    assert r.exit_code == 2 and "log: cannot read bad.ulg" in r.output and "Traceback" not in r.output
    with pytest.raises(InputError, match="^log: "):
        read_log(tmp_path / "bad.ulg")
