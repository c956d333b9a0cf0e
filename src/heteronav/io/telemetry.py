"""UAV telemetry records and the ``telemetry.csv`` format.

CSV header (one row per image; angles in degrees at this boundary, radians in :class:`Telemetry`)::

    image,t_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg

``x_m, y_m, z_m`` are the camera's position in the world frame (ENU, metres; z above the datum).
``roll, pitch, yaw`` are the UAV body's Z-Y-X Euler angles (FLU body; yaw 0 = facing east, 90 =
north). The camera looks straight down the body's -z axis (see ``docs/conventions.md``).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.geometry.pose import Pose, world_from_nadir_camera

TELEMETRY_COLUMNS = ("image", "t_s", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")
#: Largest magnitude of any telemetry value: 10,000 km, 115 days or 1e7 degrees; beyond it a value
#: is damage (local ENU coordinates of one survey are metres to kilometres).
MAX_TELEMETRY_VALUE = 1e7


@dataclass(frozen=True)
class Telemetry:
    """One telemetry record: time [s], position [m, world ENU], attitude [rad, Z-Y-X, FLU body]."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    image: str = ""

    @property
    def xyz(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.z_m])

    def world_from_camera(self) -> Pose:
        """Pose of the nadir camera implied by this record."""
        return world_from_nadir_camera(self.xyz, self.roll_rad, self.pitch_rad, self.yaw_rad)

    def row(self) -> list:
        return [self.image, f"{self.t_s:.4f}", f"{self.x_m:.5f}", f"{self.y_m:.5f}", f"{self.z_m:.5f}",
                f"{np.rad2deg(self.roll_rad):.5f}", f"{np.rad2deg(self.pitch_rad):.5f}", f"{np.rad2deg(self.yaw_rad):.5f}"]


def telemetry_csv(records: list[Telemetry]) -> str:
    """Render records as CSV text with the documented header."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TELEMETRY_COLUMNS)
    for r in records:
        w.writerow(r.row())
    return buf.getvalue()


def read_telemetry_csv(path) -> list[Telemetry]:
    """Read ``telemetry.csv``.

    Raises
    ------
    InputError
        If the file is missing or not UTF-8 text, lacks a column, or has a non-numeric, NaN or infinite value (the
        message names the line and column), a camera at or below the ground (``z_m <= 0``), or time goes
        backwards.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"telemetry: no such file {str(p)!r}")
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise InputError(f"telemetry: {p.name} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    with io.StringIO(text, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in TELEMETRY_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"telemetry: {p.name} lacks column(s) {', '.join(missing)}")
        out: list[Telemetry] = []
        for line, row in enumerate(reader, start=2):
            vals = []
            for col in TELEMETRY_COLUMNS[1:]:
                try:
                    v = float(row[col])
                except (TypeError, ValueError):
                    raise InputError(f"telemetry: line {line}, column {col}: not a number ({row[col]!r})") from None
                if not np.isfinite(v):
                    raise InputError(f"telemetry: line {line}, column {col}: {row[col]} is not finite")
                if abs(v) > MAX_TELEMETRY_VALUE:
                    raise InputError(f"telemetry: line {line}, column {col}: {row[col]} is beyond "
                                     f"+-{MAX_TELEMETRY_VALUE:g} (metres, seconds, degrees)")
                vals.append(v)
            t, x, y, z, r, pi, ya = vals
            if z <= 0:
                raise InputError(f"telemetry: line {line}, column z_m: {row['z_m']} m; the camera must fly above "
                                 "the ground (z_m > 0)")
            if out and t < out[-1].t_s:
                raise InputError(f"telemetry: line {line}: time {t} s goes backwards")
            out.append(Telemetry(t, x, y, z, np.deg2rad(r), np.deg2rad(pi), np.deg2rad(ya), row["image"]))
    if not out:
        raise InputError(f"telemetry: {p.name} has no records")
    return out
