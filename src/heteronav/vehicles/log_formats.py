"""PX4 ULog and ArduPilot dataflash logs as :class:`~heteronav.vehicles.logs.FlightLog` (the ``logs`` extra).

ULog files are parsed with pyulog, dataflash ``.bin`` files with pymavlink's ``DFReader``. Both
autopilots log in NED (x north, y east, z down) with an FRD body (x forward, y right, z down); they
are converted to heteronav's ENU world and FLU body (``docs/conventions.md``):
``p_enu = (p_e, p_n, -p_d)``, ``R_enu_flu = P R_ned_frd F`` with ``P = [[0,1,0],[1,0,0],[0,0,-1]]``,
``F = diag(1, -1, -1)``; body vectors (rates, specific force) ``v_flu = F v_frd``.

One table maps each FlightLog field to its topic/message (ULog topic.field; dataflash MSG.Field):

==================  =============================================  ==============================  ===========
FlightLog field     PX4 ULog                                       ArduPilot dataflash             unit in log
==================  =============================================  ==============================  ===========
t_s (time base)     esc_status.timestamp                           ESC.TimeUS (instance 0)         us
motors_rad_s        esc_status.esc[i].esc_rpm                      ESC.RPM per ESC.Instance        rpm
outputs x, y, z     vehicle_local_position.x, y, z (NED)           XKF1.PN, PE, PD (core C = 0)    m
outputs r, p, y     vehicle_attitude.q[0..3] (w, x, y, z)          ATT.Roll, Pitch, Yaw            -, deg
gyro_rad_s          vehicle_angular_velocity.xyz[0..2] (FRD)       IMU.GyrX, GyrY, GyrZ (FRD)      rad/s
accel_m_s2          sensor_combined.accelerometer_m_s2[0..2]       IMU.AccX, AccY, AccZ (FRD)      m/s^2
reference x,y,z,yaw vehicle_local_position_setpoint.x, y, z, yaw   PSCN.TPN, PSCE.TPE, PSCD.TPD,   m, rad/deg
                                                                   ATT.DesYaw
attitude reference  vehicle_attitude_setpoint.q_d[0..3]            ATT.DesRoll, DesPitch           -, deg
==================  =============================================  ==============================  ===========

Motors: both autopilots number a "+" quad 1 right, 2 left, 3 front, 4 back; heteronav's motors
1..4 are front, right, back, left, so they are ESC 3, 1, 4, 2 (0-based indices 2, 0, 3, 1).
Every other topic is linearly interpolated onto the ESC time stamps, within its own time span (ESC
samples outside every topic's span are dropped); angles are unwrapped before interpolation. The
optional groups (gyro/accel, references) are used only when all their topics are present.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from heteronav.errors import InputError, MissingExtraError

if TYPE_CHECKING:  # logs imports this module lazily; the type is only named here
    from heteronav.vehicles.logs import FlightLog

#: heteronav motor k (front, right, back, left) = autopilot ESC index (0-based) MOTOR_FROM_ESC[k].
MOTOR_FROM_ESC = (2, 0, 3, 1)
RPM_TO_RAD_S = 2.0 * np.pi / 60.0
_P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_F = np.diag([1.0, -1.0, -1.0])
#: The ULog topics read (for pyulog's message filter).
ULOG_TOPICS = ("esc_status", "vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity",
               "sensor_combined", "vehicle_local_position_setpoint", "vehicle_attitude_setpoint")
#: The dataflash messages read.
DATAFLASH_MESSAGES = ("ESC", "XKF1", "ATT", "IMU", "PSCN", "PSCE", "PSCD")


def ned_to_enu(p_ned: np.ndarray) -> np.ndarray:
    """(N, 3) NED positions -> ENU: (east, north, up)."""
    p = np.asarray(p_ned, float)
    return np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """(N, 3) FRD body vectors -> FLU."""
    v = np.asarray(v, float)
    return np.column_stack([v[:, 0], -v[:, 1], -v[:, 2]])


def enu_flu_from_ned_frd(R_ned_frd: np.ndarray) -> np.ndarray:
    """(3, 3) body-to-NED rotation (FRD body) -> body-to-ENU rotation (FLU body)."""
    return _P @ R_ned_frd @ _F


def ned_frd_from_enu_flu(R_enu_flu: np.ndarray) -> np.ndarray:
    """Inverse of :func:`enu_flu_from_ned_frd`."""
    return _P.T @ R_enu_flu @ _F


def quat_to_rotation(q: np.ndarray) -> np.ndarray:
    """(N, 4) Hamilton quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices (normalised first)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], axis=1)


def rpy_enu_from_ned_rotations(R_ned: np.ndarray) -> np.ndarray:
    """(N, 3, 3) body(FRD)-to-NED rotations -> (N, 3) heteronav Z-Y-X roll, pitch, yaw [rad] (ENU/FLU).

    Vectorised form of :func:`heteronav.geometry.rotations.rpy_from_rotation` (same branch rule at
    gimbal lock).
    """
    R = np.einsum("ij,njk,kl->nil", _P, np.asarray(R_ned, float), _F)
    sp = np.clip(-R[:, 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    lock = np.abs(sp) > 1.0 - 1e-12
    roll = np.where(lock, 0.0, np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    yaw = np.where(lock, np.arctan2(-R[:, 0, 1], R[:, 1, 1]), np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    return np.column_stack([roll, pitch, yaw])


def _rotations_zyx(roll, pitch, yaw) -> np.ndarray:
    """(N, 3, 3) ``Rz(yaw) Ry(pitch) Rx(roll)`` for arrays of angles [rad]."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1)], axis=1)


def rpy_enu_from_ned_euler(roll, pitch, yaw) -> np.ndarray:
    """Autopilot Z-Y-X Euler angles [rad] (NED, FRD) -> heteronav roll, pitch, yaw [rad] (ENU, FLU)."""
    return rpy_enu_from_ned_rotations(_rotations_zyx(np.asarray(roll, float), np.asarray(pitch, float),
                                                     np.asarray(yaw, float)))


def _interp(t_base: np.ndarray, t: np.ndarray, values: np.ndarray, angles: bool = False) -> np.ndarray:
    v = np.asarray(values, float).reshape(len(t), -1)
    if angles:
        v = np.unwrap(v, axis=0)
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    return np.column_stack([np.interp(t_base, t, v[:, j]) for j in range(v.shape[1])])


def _assemble(path: Path, t_esc: np.ndarray, rpm: np.ndarray, topics: dict, fmt: str):
    """Common tail: interpolate every topic onto the ESC clock, convert frames, build a FlightLog.

    ``topics`` maps a group name to ``(t_s, values)``: ``pos_ned`` (N,3), ``rpy_enu`` (N,3) rad,
    optional ``gyro_frd``, ``acc_frd``, ``ref_ned`` (N,4: n, e, d, yaw_ned rad), ``att_ref_enu`` (N,3).
    """
    from heteronav.vehicles.logs import MIN_LOG_SAMPLES, FlightLog

    for need, what in (("pos_ned", "position (vehicle_local_position / XKF1)"),
                       ("rpy_enu", "attitude (vehicle_attitude / ATT)")):
        if need not in topics:
            raise InputError(f"log: {path.name} has no {what} data ({fmt}); see the table in "
                             "heteronav.vehicles.log_formats")
    spans = [(t.min(), t.max()) for t, _ in topics.values()]
    lo, hi = max(s[0] for s in spans), min(s[1] for s in spans)
    keep = (t_esc >= lo) & (t_esc <= hi)
    t = t_esc[keep]
    if len(t) < MIN_LOG_SAMPLES:
        raise InputError(f"log: expected at least {MIN_LOG_SAMPLES} samples where every topic has data, got {len(t)}")
    if np.any(np.diff(t) <= 0):
        raise InputError(f"log: ESC time stamps in {path.name} are not strictly increasing")
    motors = rpm[keep][:, MOTOR_FROM_ESC] * RPM_TO_RAD_S
    pos = ned_to_enu(_interp(t, *topics["pos_ned"]))
    rpy = _interp(t, *topics["rpy_enu"], angles=True)
    outputs = np.column_stack([pos, np.unwrap(rpy, axis=0)])
    gyro = acc = ref = att_ref = None
    if "gyro_frd" in topics and "acc_frd" in topics:
        gyro = frd_to_flu(_interp(t, *topics["gyro_frd"]))
        acc = frd_to_flu(_interp(t, *topics["acc_frd"]))
    if "ref_ned" in topics:
        tr, vr = topics["ref_ned"]
        pos_ref = ned_to_enu(_interp(t, tr, vr[:, :3]))
        yaw_ref = np.pi / 2 - _interp(t, tr, vr[:, 3], angles=True)[:, 0]
        ref = np.column_stack([pos_ref, yaw_ref])
        if "att_ref_enu" in topics:
            ar = _interp(t, *topics["att_ref_enu"], angles=True)
            att_ref = np.column_stack([ar[:, 0], ar[:, 1], yaw_ref])
    return FlightLog(t_s=t, motors_rad_s=motors, outputs=outputs, gyro_rad_s=gyro,
                     accel_m_s2=acc, reference=ref, attitude_reference_rad=att_ref, truth=None,
                     metadata={"format": fmt, "source": str(path)})


def read_ulog(path) -> FlightLog:
    """Read a PX4 ULog file (see the module table).

    Raises
    ------
    MissingExtraError
        Without pyulog (the ``logs`` extra).
    InputError
        Unreadable file, or missing ESC, position or attitude topics.
    """
    try:
        from pyulog import ULog
    except ImportError:
        raise MissingExtraError("pyulog", "logs") from None
    p = Path(path)
    try:
        ulog = ULog(str(p), list(ULOG_TOPICS))
    except Exception as exc:  # pyulog raises its own ULogException, struct.error, ...
        raise InputError(f"log: cannot read {p.name} as a ULog file ({exc})") from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    if "esc_status" not in data:
        raise InputError(f"log: {p.name} has no esc_status topic (the rotor speeds)")
    esc = data["esc_status"]
    t_esc = esc["timestamp"] / 1e6
    try:
        rpm = np.column_stack([esc[f"esc[{i}].esc_rpm"] for i in range(4)]).astype(float)
    except KeyError:
        raise InputError(f"log: {p.name}: esc_status has fewer than 4 ESC reports") from None

    def ts(topic):
        return data[topic]["timestamp"] / 1e6

    def cols(topic, names):
        return np.column_stack([data[topic][n] for n in names]).astype(float)

    topics = {}
    if "vehicle_local_position" in data:
        topics["pos_ned"] = (ts("vehicle_local_position"), cols("vehicle_local_position", ("x", "y", "z")))
    if "vehicle_attitude" in data:
        q = cols("vehicle_attitude", [f"q[{i}]" for i in range(4)])
        topics["rpy_enu"] = (ts("vehicle_attitude"), rpy_enu_from_ned_rotations(quat_to_rotation(q)))
    if "vehicle_angular_velocity" in data and "sensor_combined" in data:
        topics["gyro_frd"] = (ts("vehicle_angular_velocity"),
                              cols("vehicle_angular_velocity", [f"xyz[{i}]" for i in range(3)]))
        topics["acc_frd"] = (ts("sensor_combined"),
                             cols("sensor_combined", [f"accelerometer_m_s2[{i}]" for i in range(3)]))
    if "vehicle_local_position_setpoint" in data:
        topics["ref_ned"] = (ts("vehicle_local_position_setpoint"),
                             cols("vehicle_local_position_setpoint", ("x", "y", "z", "yaw")))
        if "vehicle_attitude_setpoint" in data:
            qd = cols("vehicle_attitude_setpoint", [f"q_d[{i}]" for i in range(4)])
            topics["att_ref_enu"] = (ts("vehicle_attitude_setpoint"), rpy_enu_from_ned_rotations(quat_to_rotation(qd)))
    return _assemble(p, t_esc, rpm, topics, "px4-ulog")


def read_dataflash(path) -> FlightLog:
    """Read an ArduPilot dataflash ``.bin`` log (see the module table).

    Raises
    ------
    MissingExtraError
        Without pymavlink (the ``logs`` extra).
    InputError
        Unreadable file, or missing ESC, XKF1 or ATT messages.
    """
    try:
        from pymavlink import DFReader
    except ImportError:
        raise MissingExtraError("pymavlink", "logs") from None
    p = Path(path)
    try:
        reader = DFReader.DFReader_binary(str(p), zero_time_base=False)
    except Exception as exc:
        raise InputError(f"log: cannot read {p.name} as an ArduPilot dataflash log ({exc})") from None
    rows: dict[str, list] = {m: [] for m in DATAFLASH_MESSAGES}
    fields = {"ESC": ("TimeUS", "Instance", "RPM"), "XKF1": ("TimeUS", "C", "PN", "PE", "PD"),
              "ATT": ("TimeUS", "Roll", "Pitch", "Yaw", "DesRoll", "DesPitch", "DesYaw"),
              "IMU": ("TimeUS", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"),
              "PSCN": ("TimeUS", "TPN"), "PSCE": ("TimeUS", "TPE"), "PSCD": ("TimeUS", "TPD")}
    while True:
        try:
            m = reader.recv_match(type=list(DATAFLASH_MESSAGES))
        except Exception as exc:
            raise InputError(f"log: {p.name} is corrupt ({exc})") from None
        if m is None:
            break
        name = m.get_type()
        if name == "IMU" and getattr(m, "I", 0) not in (0, None):
            continue
        rows[name].append([float(getattr(m, f)) for f in fields[name]])
    arr = {k: np.asarray(v, float).reshape(-1, len(fields[k])) for k, v in rows.items()}
    esc = arr["ESC"]
    if not len(esc):
        raise InputError(f"log: {p.name} has no ESC messages (the rotor speeds)")
    by_inst = [esc[esc[:, 1] == i] for i in range(4)]
    if min(len(b) for b in by_inst) == 0:
        raise InputError(f"log: {p.name}: ESC messages for fewer than 4 instances")
    # Each ESC instance has its own time stamps: instances 1-3 are interpolated onto instance 0's.
    t_esc = by_inst[0][:, 0] / 1e6
    rpm = np.column_stack([by_inst[0][:, 2]] + [_interp(t_esc, b[:, 0] / 1e6, b[:, 2])[:, 0] for b in by_inst[1:]])
    topics = {}
    xkf = arr["XKF1"][arr["XKF1"][:, 1] == 0]
    if len(xkf):
        topics["pos_ned"] = (xkf[:, 0] / 1e6, xkf[:, 2:5])
    att = arr["ATT"]
    if len(att):
        r, pi, y = np.radians(att[:, 1:4]).T
        topics["rpy_enu"] = (att[:, 0] / 1e6, rpy_enu_from_ned_euler(r, pi, y))
    if len(arr["IMU"]):
        imu = arr["IMU"]
        topics["gyro_frd"] = (imu[:, 0] / 1e6, imu[:, 1:4])
        topics["acc_frd"] = (imu[:, 0] / 1e6, imu[:, 4:7])
    if all(len(arr[k]) for k in ("PSCN", "PSCE", "PSCD")) and len(att):
        t_ref = arr["PSCN"][:, 0] / 1e6
        ned = np.column_stack([arr["PSCN"][:, 1], _interp(t_ref, arr["PSCE"][:, 0] / 1e6, arr["PSCE"][:, 1])[:, 0],
                               _interp(t_ref, arr["PSCD"][:, 0] / 1e6, arr["PSCD"][:, 1])[:, 0]])
        yaw_d = _interp(t_ref, att[:, 0] / 1e6, np.radians(att[:, 6]), angles=True)[:, 0]
        topics["ref_ned"] = (t_ref, np.column_stack([ned, yaw_d]))
        dr, dp, dy = np.radians(att[:, 4:7]).T
        topics["att_ref_enu"] = (att[:, 0] / 1e6, rpy_enu_from_ned_euler(dr, dp, dy))
    return _assemble(p, t_esc, rpm, topics, "ardupilot-dataflash")
