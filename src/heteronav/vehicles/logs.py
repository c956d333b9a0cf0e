"""Flight logs for system identification: the CSV format, a sensor model, and log generation.

CSV format (one header row, then one row per sample; lines starting with ``#`` before the header
are metadata, e.g. ``# truth: {...}`` with the simulator's true parameters as JSON):

=================  ========  =========================================================  ========
column             unit      meaning                                                     required
=================  ========  =========================================================  ========
t_s                s         sample time, strictly increasing                            yes
motor1..4_rad_s    rad/s     measured rotor speeds (1 front, 2 right, 3 back, 4 left)    yes
x_m, y_m, z_m      m         position, world ENU, from the camera and ground marker      yes
roll/pitch/yaw_deg deg       attitude, Z-Y-X Euler, from the IMU                         yes
gyro_x/y/z_deg_s   deg/s     body rates (FLU) from the IMU gyroscope                     no
acc_x/y/z_m_s2     m/s^2     specific force (FLU), accelerometer                         no
x/y/z_ref_m        m         position set point of the flight controller                 no
yaw_ref_deg        deg       yaw set point                                               no
roll_ref_deg       deg       roll set point of the inner (attitude) loop                 no
pitch_ref_deg      deg       pitch set point of the inner (attitude) loop                no
=================  ========  =========================================================  ========

Without the gyro/accelerometer columns the grey-box fit is skipped; without the position
reference columns the closed-loop (reference-to-output) models are skipped; without
``roll_ref_deg`` and ``pitch_ref_deg`` (plus ``yaw_ref_deg``) the inner-loop models (attitude set
point -> attitude, the only ones that reach 90 % free-run fit on the attitude) are skipped, and
``identify`` says so in its notes. The attitude set points are what the position loop asks of the
attitude loop; PX4 logs them (``vehicle_attitude_setpoint``), a Tello's SDK does not. A real log in this format (e.g.
from a Tello's SDK state stream, converted to these units) is fitted the same way.

Sensor model of the simulator (stated, not measured; see ``docs/vehicles.md``):

* camera position from a ground marker at the world origin: new fixes at ``camera_rate_hz``, held
  in between, with white noise per axis of standard deviation ``sigma(d) = base + per_m2 * d^2``
  at distance ``d`` from the marker (pose-from-marker depth error grows with the square of the
  distance);
* IMU attitude: white noise ``attitude_noise_deg`` per angle; gyroscope ``gyro_noise_deg_s``;
  accelerometer ``accel_noise_m_s2``; all at the log rate.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from heteronav.checks import as_rng, in_range, positive
from heteronav.errors import InputError
from heteronav.io.atomic import write_text
from heteronav.progress import ProgressHook
from heteronav.vehicles.control.closed_loop import simulate_closed_loop
from heteronav.vehicles.control.pid import CascadedPid, CascadedPidGains
from heteronav.vehicles.quadrotor import QuadrotorParams, hover_state

MOTOR_COLUMNS = ("motor1_rad_s", "motor2_rad_s", "motor3_rad_s", "motor4_rad_s")
POSITION_COLUMNS = ("x_m", "y_m", "z_m")
ATTITUDE_COLUMNS = ("roll_deg", "pitch_deg", "yaw_deg")
GYRO_COLUMNS = ("gyro_x_deg_s", "gyro_y_deg_s", "gyro_z_deg_s")
ACCEL_COLUMNS = ("acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2")
REFERENCE_COLUMNS = ("x_ref_m", "y_ref_m", "z_ref_m", "yaw_ref_deg")
#: Inner-loop set points; with ``yaw_ref_deg`` they form the attitude reference (roll, pitch, yaw).
ATTITUDE_REFERENCE_COLUMNS = ("roll_ref_deg", "pitch_ref_deg")
REQUIRED_COLUMNS = ("t_s", *MOTOR_COLUMNS, *POSITION_COLUMNS, *ATTITUDE_COLUMNS)
ALL_COLUMNS = (*REQUIRED_COLUMNS, *GYRO_COLUMNS, *ACCEL_COLUMNS, *REFERENCE_COLUMNS, *ATTITUDE_REFERENCE_COLUMNS)
#: The six identified outputs, named as in fit.json.
OUTPUT_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
#: Fewest samples a log may have.
MIN_LOG_SAMPLES = 100
#: Longest and fastest log :func:`generate_log` simulates [s], [Hz].
MAX_LOG_DURATION_S = 3600.0
MAX_LOG_RATE_HZ = 10_000.0
#: Scenarios :func:`generate_log` knows.
SCENARIOS = ("hover-step",)
#: Velocity filter of the logging flight's position loop, in camera periods: a 20 ms filter on
#: 30 Hz held fixes turns every new fix into a velocity spike that drives the tilt set point to
#: its limit (19 % of the time in the seed-0 log) and saturates the motors.
VELOCITY_FILTER_CAMERA_PERIODS = 3.0
#: Log format tag in the first metadata line.
LOG_FORMAT = "heteronav flight log v1"


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise of the simulated log (defaults: a small drone's camera and MEMS IMU).

    Parameters
    ----------
    camera_base_m : float
        Position noise at the marker [m].
    camera_per_m2 : float
        Growth of the position noise with squared distance [m per m^2].
    camera_rate_hz : float
        Rate of new camera fixes [Hz] (held in between).
    attitude_noise_deg, gyro_noise_deg_s, accel_noise_m_s2 : float
        IMU white-noise standard deviations.
    """

    camera_base_m: float = 0.002
    camera_per_m2: float = 0.002
    camera_rate_hz: float = 30.0
    attitude_noise_deg: float = 0.1
    gyro_noise_deg_s: float = 0.3
    accel_noise_m_s2: float = 0.05

    def __post_init__(self) -> None:
        for name in ("camera_base_m", "camera_per_m2", "attitude_noise_deg", "gyro_noise_deg_s", "accel_noise_m_s2"):
            in_range(name, getattr(self, name), 0.0)
        positive("camera_rate_hz", self.camera_rate_hz)

    def camera_sigma_m(self, distance_m):
        """Position noise standard deviation at a distance from the marker [m]."""
        return self.camera_base_m + self.camera_per_m2 * np.asarray(distance_m) ** 2


@dataclass(frozen=True)
class FlightLog:
    """A parsed flight log (arrays in SI units and radians).

    Attributes
    ----------
    t_s : (N,) ndarray
    motors_rad_s : (N, 4) ndarray
    outputs : (N, 6) ndarray
        x, y, z [m], roll, pitch, yaw [rad] (yaw unwrapped).
    gyro_rad_s, accel_m_s2 : (N, 3) ndarray or None
    reference : (N, 4) ndarray or None
        x, y, z [m], yaw [rad].
    attitude_reference_rad : (N, 3) ndarray or None
        Inner-loop set points roll, pitch, yaw [rad] (yaw is the reference's yaw).
    truth : dict or None
        True :class:`QuadrotorParams` fields when the log comes from the simulator.
    metadata : dict
    """

    t_s: np.ndarray
    motors_rad_s: np.ndarray
    outputs: np.ndarray
    gyro_rad_s: np.ndarray | None = None
    accel_m_s2: np.ndarray | None = None
    reference: np.ndarray | None = None
    attitude_reference_rad: np.ndarray | None = None
    truth: dict | None = None
    metadata: dict | None = None

    @property
    def rate_hz(self) -> float:
        """Mean sample rate [Hz]."""
        return float((len(self.t_s) - 1) / (self.t_s[-1] - self.t_s[0]))


def _sensor_model(noise: SensorNoise, dt_s: float):
    hold_every = max(int(round(1.0 / (noise.camera_rate_hz * dt_s))), 1)
    held = {"k": -1, "pos": None}

    def measure(x, t, rng):
        k = int(round(t / dt_s))
        m = x.copy()
        if held["pos"] is None or k // hold_every != held["k"]:
            held["k"] = k // hold_every
            d = np.linalg.norm(x[0:3])
            held["pos"] = x[0:3] + rng.normal(0.0, noise.camera_sigma_m(d), 3)
        m[0:3] = held["pos"]
        m[6:9] = x[6:9] + rng.normal(0.0, np.radians(noise.attitude_noise_deg), 3)
        m[9:12] = x[9:12] + rng.normal(0.0, np.radians(noise.gyro_noise_deg_s), 3)
        return m

    return measure


def _hover_step_reference(duration_s: float, rng: np.random.Generator):
    """The thesis's 1 m step in x, y, z at 1 s, then random set-point steps to excite the loop."""
    times = [0.0, 1.0]
    refs = [np.array([0.0, 0.0, 1.0, 0.0]), np.array([1.0, 1.0, 2.0, 0.0])]
    t = 8.0
    while t < duration_s:
        refs.append(np.array([1.0 + rng.uniform(-0.5, 0.5), 1.0 + rng.uniform(-0.5, 0.5),
                              2.0 + rng.uniform(-0.3, 0.3), np.radians(rng.uniform(-15.0, 15.0))]))
        times.append(t)
        t += rng.uniform(1.5, 4.0)
    times_arr = np.array(times)
    refs_arr = np.array(refs)
    return lambda tt: refs_arr[np.searchsorted(times_arr, tt, side="right") - 1]


def _dither(duration_s: float, amplitude_rad_s: float, hold_s: float, rng: np.random.Generator):
    """Random binary motor-speed excitation, new values every ``hold_s``."""
    n = int(np.ceil(duration_s / hold_s)) + 2
    values = amplitude_rad_s * rng.choice([-1.0, 1.0], size=(n, 4))
    return lambda t: values[int(t / hold_s)]


def generate_log(scenario: str = "hover-step", duration_s: float = 50.0, rate_hz: float = 1000.0,
                 params: QuadrotorParams = QuadrotorParams(), noise: SensorNoise = SensorNoise(),
                 dither_rad_s: float = 20.0, rng=None, progress: ProgressHook | None = None) -> FlightLog:
    """Simulate the thesis's identification flight and log it like the real experiment.

    A cascaded PID flies on the *measured* position (camera) and attitude (IMU); the reference
    steps 1 m in x, y and z at 1 s (section 4.2.4), then jumps to random set points every 1.5-4 s.
    A random binary motor-speed dither of ``dither_rad_s`` (20 ms hold) is added to the commands
    as external excitation. The PID's position-derivative filter is
    ``VELOCITY_FILTER_CAMERA_PERIODS`` camera periods (0.1 s at 30 Hz), as a flight controller fed
    by held camera fixes needs. The inner loop's set points are logged (``roll_ref_deg``, ...).

    Parameters
    ----------
    scenario : str
        One of ``SCENARIOS``.
    duration_s, rate_hz : float
        Log length [s] and rate [Hz] (thesis: 50 s at 1 kHz).
    params : QuadrotorParams
        True vehicle.
    noise : SensorNoise
    dither_rad_s : float
        Excitation amplitude [rad/s]; 0 disables it.
    rng : numpy.random.Generator or int, optional
    progress : ProgressHook, optional

    Returns
    -------
    FlightLog
        With the true parameters in ``truth``.

    Raises
    ------
    InputError
        For an unknown scenario, a duration or rate out of range (at most ``MAX_LOG_DURATION_S``,
        ``MAX_LOG_RATE_HZ``, and at least ``MIN_LOG_SAMPLES`` samples), or if the flight diverged.
    """
    if scenario not in SCENARIOS:
        raise InputError(f"scenario: expected one of {', '.join(SCENARIOS)}, got {scenario!r}")
    duration = in_range("duration_s", duration_s, 0.0, MAX_LOG_DURATION_S, low_open=True)
    rate = in_range("rate_hz", rate_hz, 0.0, MAX_LOG_RATE_HZ, low_open=True)
    if duration * rate < MIN_LOG_SAMPLES:
        raise InputError(f"duration_s: {duration:g} s at {rate:g} Hz gives {int(duration * rate)} samples; "
                         f"a log needs at least {MIN_LOG_SAMPLES}")
    dt = 1.0 / rate
    in_range("dither_rad_s", dither_rad_s, 0.0)
    rng = as_rng("rng", rng)
    ref = _hover_step_reference(duration, rng)
    dither = _dither(duration, dither_rad_s, 0.02, rng) if dither_rad_s > 0 else None
    gains = CascadedPidGains(derivative_filter_s=VELOCITY_FILTER_CAMERA_PERIODS / noise.camera_rate_hz)
    controller = CascadedPid(params, gains, dt_s=dt)
    if progress is not None:
        progress(0, 1, "simulating flight")
    run = simulate_closed_loop(controller, ref, duration - dt, params, hover_state(params, (0.0, 0.0, 1.0)),
                               measure=_sensor_model(noise, dt), rng=rng, disturbance=dither)
    if progress is not None:
        progress(1, 1, "simulating flight")
    if run.status.value != "ok":
        raise InputError(f"scenario: the simulated flight diverged at t = {run.t_s[-1]:.3f} s")
    x = run.states
    meas = run.info["measured"]
    motors = np.clip(x[:, 12:16] if params.motor_time_constant_s > 0 else run.motor_commands_rad_s,
                     params.min_motor_speed_rad_s, params.max_motor_speed_rad_s)
    # Accelerometer: specific force in the body frame, from the model's derivative.
    from heteronav.vehicles.quadrotor import _derivative
    from heteronav.geometry import rotation_from_rpy

    packed = params.packed()
    acc = np.empty((len(x), 3))
    for k in range(len(x)):
        xs = x[k].copy()
        xs[12:16] = motors[k]
        a_world = _derivative(xs, motors[k], packed)[3:6] + np.array([0.0, 0.0, params.gravity_m_s2])
        acc[k] = rotation_from_rpy(*x[k, 6:9]).T @ a_world
    acc += rng.normal(0.0, noise.accel_noise_m_s2, acc.shape)
    outputs = np.column_stack([meas[:, 0:3], meas[:, 6:9]])
    truth = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(params).items()}
    return FlightLog(t_s=run.t_s, motors_rad_s=motors, outputs=outputs, gyro_rad_s=meas[:, 9:12].copy(),
                     accel_m_s2=acc, reference=run.info["reference"].copy(),
                     attitude_reference_rad=run.info["attitude_reference_rad"].copy(), truth=truth,
                     metadata={"scenario": scenario, "noise": asdict(noise), "dither_rad_s": dither_rad_s})


def with_vehicle_metadata(log: FlightLog, *, mass_kg: float | None = None, arm_m: float | None = None,
                          jz_kg_m2: float | None = None) -> FlightLog:
    """The log with the vehicle's mass [kg], arm [m] and yaw inertia [kg m^2] in its metadata (the
    grey-box fit reads them there; PX4 and ArduPilot logs do not carry them). None leaves a value.

    Raises
    ------
    InputError
        On a non-positive value (``--mass-kg``, ``--arm-m``, ``--jz``).
    """
    from dataclasses import replace

    extra = {}
    for key, flag, v in (("mass_kg", "--mass-kg", mass_kg), ("arm_m", "--arm-m", arm_m), ("jz_kg_m2", "--jz", jz_kg_m2)):
        if v is not None:
            positive(flag, v)
            extra[key] = float(v)
    return replace(log, metadata={**(log.metadata or {}), **extra}) if extra else log


def log_to_csv_text(log: FlightLog) -> str:
    """Serialise a log in the documented CSV format (degrees at this boundary)."""
    cols = [log.t_s[:, None], log.motors_rad_s, log.outputs[:, 0:3], np.degrees(log.outputs[:, 3:6])]
    names = list(REQUIRED_COLUMNS)
    if log.gyro_rad_s is not None:
        cols.append(np.degrees(log.gyro_rad_s))
        names += GYRO_COLUMNS
    if log.accel_m_s2 is not None:
        cols.append(log.accel_m_s2)
        names += ACCEL_COLUMNS
    if log.reference is not None:
        cols.append(np.column_stack([log.reference[:, 0:3], np.degrees(log.reference[:, 3])]))
        names += REFERENCE_COLUMNS
        if log.attitude_reference_rad is not None:
            cols.append(np.degrees(log.attitude_reference_rad[:, 0:2]))
            names += ATTITUDE_REFERENCE_COLUMNS
    buf = io.StringIO()
    buf.write(f"# {LOG_FORMAT}\n")
    if log.metadata:
        buf.write(f"# metadata: {json.dumps(log.metadata)}\n")
    if log.truth:
        buf.write(f"# truth: {json.dumps(log.truth)}\n")
    np.savetxt(buf, np.hstack(cols), delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    return buf.getvalue()


#: Largest magnitude of any value in a log (metres, degrees, seconds): beyond it a row is damage.
MAX_LOG_VALUE = 1e6


def write_log(path, log: FlightLog) -> Path:
    """Write a log atomically as CSV."""
    return write_text(path, log_to_csv_text(log))


def read_log(path, min_samples: int = MIN_LOG_SAMPLES) -> FlightLog:
    """Read and validate a flight log: CSV, or a PX4 ULog (``.ulg``) or ArduPilot dataflash (``.bin``)
    through :mod:`heteronav.vehicles.log_formats` (the ``logs`` extra; its table maps the topics).

    Raises
    ------
    InputError
        No such file; missing required columns (named); a row whose field count differs from
        the header's, or a non-numeric cell (the line is named); NaN rows (the first
        few are reported by their line number in the file, metadata and blank lines included);
        non-monotonic time (the first offending line); fewer than ``min_samples`` rows.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"log: no such file {str(p)!r}")
    if p.suffix.lower() in (".ulg", ".bin"):
        from heteronav.vehicles.log_formats import read_dataflash, read_ulog

        log = read_ulog(p) if p.suffix.lower() == ".ulg" else read_dataflash(p)
        if len(log.t_s) < min_samples:
            raise InputError(f"log: expected at least {min_samples} samples, got {len(log.t_s)}")
        return log
    meta_lines, header, body_start = [], None, 0
    lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    for i, line in enumerate(lines):
        if line.startswith("#"):
            meta_lines.append(line[1:].strip())
            continue
        if line.strip():
            header = [c.strip() for c in line.split(",")]
            body_start = i + 1
            break
    if header is None:
        raise InputError(f"log: {str(p)!r} has no header row")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(f"log: missing required column(s) {', '.join(missing)} in {str(p)!r}")
    line_no = [i + 1 for i in range(body_start, len(lines)) if lines[i].strip()]  # 1-based file lines
    fields = [lines[i - 1].split(",") for i in line_no]
    # Field counts first: np.array on ragged rows would fail with an unhelpful shape error.
    for n, row in zip(line_no, fields):
        if len(row) != len(header):
            raise InputError(f"log: line {n} has a different number of fields than the header "
                             f"({len(row)} instead of {len(header)})")
    data = np.empty((len(fields), len(header)))
    for r, (n, row) in enumerate(zip(line_no, fields)):
        try:
            data[r] = [float(v) if v.strip() else np.nan for v in row]
        except ValueError as exc:
            raise InputError(f"log: non-numeric value at line {n} of {str(p)!r} ({exc})") from None
    used = [c for c in ALL_COLUMNS if c in header]
    col = {c: header.index(c) for c in used}
    nan_rows = np.flatnonzero(~np.all(np.isfinite(data[:, [col[c] for c in used]]), axis=1))
    if len(nan_rows):
        shown = ", ".join(str(line_no[r]) for r in nan_rows[:5])
        more = f" and {len(nan_rows) - 5} more" if len(nan_rows) > 5 else ""
        raise InputError(f"log: NaN or empty values in {len(nan_rows)} row(s), at line(s) {shown}{more}")
    if len(data) < min_samples:
        raise InputError(f"log: expected at least {min_samples} samples, got {len(data)}")
    huge = np.flatnonzero(np.any(np.abs(data[:, [col[c] for c in used]]) > MAX_LOG_VALUE, axis=1))
    if len(huge):
        raise InputError(f"log: a value beyond +-{MAX_LOG_VALUE:g} at line {line_no[huge[0]]} of {str(p)!r} "
                         f"({len(huge)} such row(s))")
    t = data[:, col["t_s"]]
    if len(t) and t[-1] - t[0] > MAX_LOG_DURATION_S:
        raise InputError(f"log: t_s spans {t[-1] - t[0]:g} s, over the limit of {MAX_LOG_DURATION_S:g} s")
    bad_t = np.flatnonzero(np.diff(t) <= 0)
    if len(bad_t):
        r = bad_t[0] + 1
        raise InputError(f"log: t_s is not strictly increasing at line {line_no[r]} "
                         f"({t[r - 1]:g} then {t[r]:g})")

    def take(names):
        return data[:, [col[c] for c in names]] if all(c in col for c in names) else None

    outputs = np.column_stack([take(POSITION_COLUMNS), np.unwrap(np.radians(take(ATTITUDE_COLUMNS)), axis=0)])
    gyro = take(GYRO_COLUMNS)
    ref = take(REFERENCE_COLUMNS)
    att_ref = take(ATTITUDE_REFERENCE_COLUMNS)
    if ref is not None:
        ref = np.column_stack([ref[:, 0:3], np.radians(ref[:, 3])])
        if att_ref is not None:
            att_ref = np.column_stack([np.radians(att_ref), ref[:, 3]])
    if ref is None:
        att_ref = None
    truth, metadata = None, {}
    for m in meta_lines:
        key, _, value = m.partition(":")
        if key.strip() in ("truth", "metadata"):
            try:
                parsed = json.loads(value)
            except json.JSONDecodeError:
                raise InputError(f"log: metadata line '# {key.strip()}:' is not valid JSON") from None
            if key.strip() == "truth":
                truth = parsed
            else:
                metadata = parsed
    return FlightLog(t_s=t, motors_rad_s=take(MOTOR_COLUMNS), outputs=outputs,
                     gyro_rad_s=None if gyro is None else np.radians(gyro), accel_m_s2=take(ACCEL_COLUMNS),
                     reference=ref, attitude_reference_rad=att_ref, truth=truth, metadata=metadata)
