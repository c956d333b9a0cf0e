"""Minimal writers of PX4 ULog and ArduPilot dataflash files, for tests only.

pyulog can only write back a log it has read, and pymavlink has no dataflash writer, so these
follow the formats' specifications directly:

* ULog (PX4 docs, "ULog File Format"): a 16-byte header (magic ``ULog`` 0x01 0x12 0x35, version
  byte, uint64 start time [us]), then messages ``uint16 size, uint8 type, payload``: a flag-bits
  message ``B``, one format message ``F`` per (nested) type (``name:type field;...``), and per
  topic an ``A`` (uint8 multi_id, uint16 msg_id, name) and its ``D`` samples (uint16 msg_id,
  packed little-endian fields, no padding).
* Dataflash (ArduPilot, "Onboard logs: binary format"): messages ``0xA3 0x95 type payload``; an
  ``FMT`` (type 128: Type B, Length B, Name char[4], Format char[16], Columns char[64]) defines
  each message type, ``FMTU`` (TimeUS Q, FmtType B, UnitIds char[16], MultIds char[16]) its units;
  field codes as in ArduPilot (Q uint64, B uint8, f float, c int16 x 0.01, C uint16 x 0.01, e int32 x 0.01).

The topics and fields are the subset that :mod:`heteronav.vehicles.log_formats` reads, with the
autopilots' names and NED/FRD frames; the values are converted from the FlightLog's ENU/FLU here,
with SciPy's rotations (independent of the reader's own quaternion code).
"""

from __future__ import annotations

import struct

import numpy as np
from scipy.spatial.transform import Rotation

P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F = np.diag([1.0, -1.0, -1.0])
ESC_FROM_MOTOR = (1, 3, 0, 2)  # ESC index e carries heteronav motor ESC_FROM_MOTOR[e]
RAD_S_TO_RPM = 60.0 / (2.0 * np.pi)


def ned_frd_rotations(rpy_enu):
    """(N, 3) heteronav Z-Y-X (ENU world, FLU body) -> scipy Rotations of body FRD in NED."""
    R = Rotation.from_euler("ZYX", np.asarray(rpy_enu)[:, ::-1]).as_matrix()
    return Rotation.from_matrix(P.T @ R @ F)


def ned_values(log):
    """Everything the writers need, in the autopilots' frames."""
    pos = log.outputs[:, :3]
    out = {"t_us": np.rint(log.t_s * 1e6).astype(np.uint64),
           "pos_ned": np.column_stack([pos[:, 1], pos[:, 0], -pos[:, 2]]),
           "rot": ned_frd_rotations(log.outputs[:, 3:6]),
           "rpm": (log.motors_rad_s * RAD_S_TO_RPM)[:, ESC_FROM_MOTOR],
           "gyro": log.gyro_rad_s * [1, -1, -1], "acc": log.accel_m_s2 * [1, -1, -1]}
    ref = log.reference
    out["ref_ned"] = np.column_stack([ref[:, 1], ref[:, 0], -ref[:, 2], np.pi / 2 - ref[:, 3]])
    att_ref = np.column_stack([log.attitude_reference_rad[:, :2], ref[:, 3]])
    out["rot_ref"] = ned_frd_rotations(att_ref)
    return out


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def write_ulog(path, log, rpm_as_int: bool = True) -> None:
    """A ULog with the topics of the reader's table (esc_rpm is int32, as in PX4's esc_report)."""
    v = ned_values(log)
    q = v["rot"].as_quat(scalar_first=True)
    qd = v["rot_ref"].as_quat(scalar_first=True)
    formats = {
        "esc_report": "int32_t esc_rpm;",
        "esc_status": "uint64_t timestamp;esc_report[4] esc;",
        "vehicle_local_position": "uint64_t timestamp;float x;float y;float z;",
        "vehicle_attitude": "uint64_t timestamp;float[4] q;",
        "vehicle_angular_velocity": "uint64_t timestamp;float[3] xyz;",
        "sensor_combined": "uint64_t timestamp;float[3] accelerometer_m_s2;",
        "vehicle_local_position_setpoint": "uint64_t timestamp;float x;float y;float z;float yaw;",
        "vehicle_attitude_setpoint": "uint64_t timestamp;float[4] q_d;",
    }
    rpm = np.rint(v["rpm"]).astype(np.int32)
    payloads = {
        "esc_status": ("<Q4i", [(t, *r) for t, r in zip(v["t_us"], rpm)]),
        "vehicle_local_position": ("<Q3f", [(t, *p) for t, p in zip(v["t_us"], v["pos_ned"])]),
        "vehicle_attitude": ("<Q4f", [(t, *a) for t, a in zip(v["t_us"], q)]),
        "vehicle_angular_velocity": ("<Q3f", [(t, *g) for t, g in zip(v["t_us"], v["gyro"])]),
        "sensor_combined": ("<Q3f", [(t, *a) for t, a in zip(v["t_us"], v["acc"])]),
        "vehicle_local_position_setpoint": ("<Q4f", [(t, *r) for t, r in zip(v["t_us"], v["ref_ned"])]),
        "vehicle_attitude_setpoint": ("<Q4f", [(t, *a) for t, a in zip(v["t_us"], qd)]),
    }
    with open(path, "wb") as fh:
        fh.write(b"ULog\x01\x12\x35" + struct.pack("<BQ", 1, 0))
        fh.write(_msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
        for name, fields in formats.items():
            fh.write(_msg(b"F", f"{name}:{fields}".encode()))
        for msg_id, (name, (fmt, rows)) in enumerate(payloads.items()):
            fh.write(_msg(b"A", struct.pack("<BH", 0, msg_id) + name.encode()))
            st = struct.Struct(fmt)
            for row in rows:
                fh.write(_msg(b"D", struct.pack("<H", msg_id) + st.pack(*row)))


_DF_FORMATS = {  # name: (type id, format, columns, unit ids, mult ids)
    "FMT": (128, "BBnNZ", "Type,Length,Name,Format,Columns", "-b---", "-----"),
    "FMTU": (177, "QBNN", "TimeUS,FmtType,UnitIds,MultIds", "s---", "F---"),
    "ESC": (150, "QBe", "TimeUS,Instance,RPM", "s#q", "F-B"),
    "XKF1": (151, "QBfff", "TimeUS,C,PN,PE,PD", "s#mmm", "F-000"),
    "ATT": (152, "QccccCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw", "sddddhh", "FBBBBBB"),
    "IMU": (153, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ", "s#EEEooo", "F-000000"),
    "PSCN": (154, "Qff", "TimeUS,TPN,PN", "smm", "F00"),
    "PSCE": (155, "Qff", "TimeUS,TPE,PE", "smm", "F00"),
    "PSCD": (156, "Qff", "TimeUS,TPD,PD", "smm", "F00"),
}
_STRUCT = {"Q": "Q", "B": "B", "f": "f", "c": "h", "C": "H", "e": "i", "n": "4s", "N": "16s", "Z": "64s", "b": "b"}


def _df_struct(fmt: str) -> struct.Struct:
    return struct.Struct("<" + "".join(_STRUCT[c] for c in fmt))


def _df(type_id: int, fmt: str, values) -> bytes:
    return bytes([0xA3, 0x95, type_id]) + _df_struct(fmt).pack(*values)


def write_dataflash(path, log) -> None:
    """A dataflash .bin with FMT + FMTU for every message, then the messages of the reader's table."""
    v = ned_values(log)
    roll, pitch, yaw = v["rot"].as_euler("ZYX")[:, ::-1].T
    droll, dpitch, dyaw = v["rot_ref"].as_euler("ZYX")[:, ::-1].T

    def centi(a_rad):
        return np.rint(np.degrees(a_rad) * 100).astype(int)

    def centi_yaw(a_rad):
        return np.rint(np.mod(np.degrees(a_rad), 360.0) * 100).astype(int) % 36000

    with open(path, "wb") as fh:
        for name, (tid, fmt, cols, _, _) in _DF_FORMATS.items():
            length = 3 + _df_struct(fmt).size
            fh.write(_df(128, "BBnNZ", [tid, length, name.encode(), fmt.encode(), cols.encode()]))
        for name, (tid, _, _, units, mults) in _DF_FORMATS.items():
            fh.write(_df(177, "QBNN", [0, tid, units.encode(), mults.encode()]))
        for k, t in enumerate(v["t_us"]):
            t = int(t)
            for e in range(4):
                fh.write(_df(150, "QBe", [t, e, int(round(v["rpm"][k, e] * 100))]))
            fh.write(_df(151, "QBfff", [t, 0, *v["pos_ned"][k]]))
            fh.write(_df(152, "QccccCC", [t, centi(droll[k]), centi(roll[k]), centi(dpitch[k]), centi(pitch[k]),
                                          centi_yaw(dyaw[k]), centi_yaw(yaw[k])]))
            fh.write(_df(153, "QBffffff", [t, 0, *v["gyro"][k], *v["acc"][k]]))
            for tid, j in ((154, 0), (155, 1), (156, 2)):
                fh.write(_df(tid, "Qff", [t, v["ref_ned"][k, j], v["pos_ned"][k, j]]))
