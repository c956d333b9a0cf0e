"""The mission's UGV over a robot link: ``heteronav mission ... --ugv mavlink:CONN``.

:class:`MavlinkUgvWorld` is a *world* for :func:`heteronav.mission.pipeline.run_pipeline` whose
UGV is a MAVLink rover: its :meth:`~MavlinkUgvWorld.drive_path` uploads the chosen path as a
mission and drives it (AUTO, or GUIDED) through :func:`heteronav.links.mavlink.drive_over_mavlink`,
and returns the drive as the team observed it (the rover's own ``GLOBAL_POSITION_INT`` reports).
It has no UAV: the landing step is skipped with a one-line reason. It knows no truth of the
rover's motion, so a simulated mission's report does not score the drive against a true track.
"""

from __future__ import annotations

import math

import numpy as np

from heteronav.errors import InputError
from heteronav.io.exchange import Home


def parse_ugv_spec(spec: str) -> tuple[str, str]:
    """``"mavlink:CONN"`` -> ``("mavlink", CONN)``.

    Raises
    ------
    InputError
        ``"--ugv: ..."`` for anything else.
    """
    kind, sep, rest = (spec or "").partition(":")
    if kind != "mavlink" or not sep or ":" not in rest:
        raise InputError(f"--ugv: expected mavlink:CONN (a pymavlink connection such as udpout:HOST:PORT), "
                         f"got {spec!r}")
    return kind, rest


class MavlinkUgvWorld:
    """A mission world whose UGV is a MAVLink rover.

    Parameters
    ----------
    conn : str
        pymavlink connection string (e.g. ``"udpout:127.0.0.1:14561"``).
    mode : {"auto", "guided"}
    acceptance_radius_m : float
        Waypoint acceptance radius [m].
    timeout_s, retries : float, int
        Mission-protocol timeout [s] and resends.
    drive_timeout_s : float
        Longest drive [s, wall].
    """

    def __init__(self, conn: str, mode: str = "auto", acceptance_radius_m: float = 0.02, timeout_s: float = 1.5,
                 retries: int = 5, drive_timeout_s: float = 900.0) -> None:
        self.conn = conn
        self.mode = mode
        self.acceptance_radius_m = acceptance_radius_m
        self.timeout_s = timeout_s
        self.retries = retries
        self.drive_timeout_s = drive_timeout_s
        self.result = None

    def drive_path(self, path_xy_m: np.ndarray, speed_m_s: float, home: Home):
        """Drive ``path_xy_m`` on the rover; the drive as a :class:`heteronav.mission.steps.DriveRecord`.

        The record's poses are the rover's reports (``GLOBAL_POSITION_INT``: position and heading)
        at the reports' own times; its commands are zero (the rover's own controller drove).
        """
        from heteronav.links.mavlink import drive_over_mavlink
        from heteronav.mission.steps import DriveRecord
        from heteronav.vehicles.trajectory import SpeedLimits, time_parameterise

        res = drive_over_mavlink(self.conn, path_xy_m, home, mode=self.mode, speed_m_s=speed_m_s,
                                 acceptance_radius_m=self.acceptance_radius_m, timeout_s=self.timeout_s,
                                 retries=self.retries, drive_timeout_s=self.drive_timeout_s)
        self.result = res
        xy = res.track_xy_m
        if len(xy) < 2:
            raise InputError("drive: the rover sent fewer than 2 position reports")
        yaw = res.track_yaw_rad.copy()
        if np.isnan(yaw).any():  # no heading in the reports: the direction of travel
            d = np.diff(xy, axis=0)
            travel = np.r_[math.atan2(d[0, 1], d[0, 0]), np.arctan2(d[:, 1], d[:, 0])]
            yaw = np.where(np.isnan(yaw), travel, yaw)
        heading = np.unwrap(yaw)
        t = res.track_t_s - res.track_t_s[0]
        traj = time_parameterise(path_xy_m, SpeedLimits(v_max_m_s=speed_m_s))
        return DriveRecord(t, np.c_[xy, heading], np.zeros((len(xy), 2)), 0, "ok", 0, 0, traj)

    def land(self, *args, **kwargs):
        from heteronav.mission.steps import StepSkipped

        raise StepSkipped("land: the UGV is a MAVLink rover and no UAV link is given (see heteronav land --uav)")


def ugv_world(spec: str, **options) -> MavlinkUgvWorld:
    """The world for a ``--ugv`` option value (``mavlink:CONN``)."""
    _, conn = parse_ugv_spec(spec)
    return MavlinkUgvWorld(conn, **options)


__all__ = ["MavlinkUgvWorld", "parse_ugv_spec", "ugv_world"]
