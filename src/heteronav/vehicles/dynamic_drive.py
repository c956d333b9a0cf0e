"""The drive in a world that moves: depth sensor -> local costmap -> D* Lite -> DWA / eq. 2.14.

One control cycle (``control_hz``, 10 Hz by default):

1. **Truth checks** (the simulator's, not the robot's): the UGV's rectangular footprint against the
   true static obstacles (the scene's hazards plus the unseen boxes) and against every mover's
   disc; the goal (centre within the goal circle); the time limit.
2. **Sensing**: a depth frame from the UGV's pose (:mod:`heteronav.sim.depth_sensor`) marks and
   clears the rolling local costmap (:mod:`heteronav.vehicles.costmap`). A frame with fewer than
   ``min_valid_fraction`` valid pixels (e.g. all NaN) is unusable: the UGV stops
   and waits, and after ``patience_s`` of unusable frames the drive ends ``blocked``.
3. **Movers from above**: every ``1 / uav_rate_hz`` the UAV reports the movers it sees (those wider
   than ``uav_min_width_px`` in its nadir camera at survey altitude) with position and velocity
   noise (the figures of :mod:`heteronav.perception.motion`'s benchmark); the UGV predicts them at
   constant velocity.
4. **Global repair**: within the window, the D* Lite map becomes the UAV map's configuration space
   minus the sensed obstacles and the movers standing still, inflated by the robot's radius (cells
   that left the window keep what they were last told); only the cells that changed are repaired. No path for ``patience_s``
   ends the drive ``blocked``.
5. **Local control**: if the path ahead is clear of sensed obstacles and of the movers'
   predictions, the eq. 2.14 tracker follows it; otherwise the DWA picks an arc; if no arc is safe
   for ``patience_s`` (boxed in) the drive ends ``blocked``. The command goes through the
   skid-steer's wheel saturation (:func:`heteronav.vehicles.ugv.apply_drive`) and the pose is
   integrated exactly at ``physics_hz``. Every motion (tracker arc, turn, DWA rollout) must also
   keep the footprint out of the cells next to a sensed obstacle that the camera never saw
   (``_UnknownGuard``: the unseen side of a box seen in part).

The **baseline** (``DriveConfig(reactive=False)``) is today's drive: the global path planned once
on the UAV map, followed by the eq. 2.14 tracker, blind.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol, runtime_checkable

import numpy as np
from scipy import ndimage

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.geometry import wrap_angle
from heteronav.geometry.grid import GridSpec
from heteronav.planning._gridsearch import SQRT2, grid_search
from heteronav.planning._los import segment_free, sight_eps
from heteronav.planning.dstar_lite import DStarLite
from heteronav.progress import ProgressHook
from heteronav.sim.depth_sensor import DepthSensorSpec, frame_points, render_depth
from heteronav.vehicles.costmap import LocalCostmap
from heteronav.vehicles.local_planner import (
    DwaParams, MoverPrediction, arcs, dwa_command, path_ahead_is_free, standing_is_safe,
)
from heteronav.vehicles.ugv import DiffDriveParams, apply_drive, unicycle_step
from heteronav.vehicles.ugv_control import TrackingGains, tracking_control


#: A mover slower than this fraction of the UGV's cruise speed counts as standing still.
STILL_FRACTION = 0.1


class DriveStatus(str, Enum):
    """How a drive ended."""

    REACHED = "reached"
    BLOCKED = "blocked"
    TIMED_OUT = "timed_out"
    COLLISION = "collision"


@dataclass(frozen=True)
class DriveWorld:
    """The drive's world, all on one drive grid.

    Attributes
    ----------
    grid : GridSpec
    true_blocked : (H, W) bool ndarray
        True static obstacles (the scene's hazards and the unseen boxes): collisions.
    true_height_m : (H, W) float ndarray
        Static surface height [m] the depth sensor sees (terrain plus every box).
    map_blocked : (H, W) bool ndarray
        The UAV map's obstacles (hazard | unknown), without the unseen boxes.
    map_ground_m : (H, W) float ndarray
        The UAV map's elevation [m].
    map_cost : (H, W) float ndarray or None
        Cost per cell length (>= 1) on the UAV map.
    movers : tuple of Mover
    unseen_boxes : tuple of UnseenBox
    start_pose : (3,) ndarray
    goal_xy : (2,) ndarray
    goal_radius_m : float
    length_m, width_m : float
        The UGV's footprint [m].
    scale : float
        The scene's scale (sizes and speeds of movers, the sensor's ranges).
    """

    grid: GridSpec
    true_blocked: np.ndarray
    true_height_m: np.ndarray
    map_blocked: np.ndarray
    map_ground_m: np.ndarray
    map_cost: np.ndarray | None
    movers: tuple
    unseen_boxes: tuple
    start_pose: np.ndarray
    goal_xy: np.ndarray
    goal_radius_m: float
    length_m: float
    width_m: float
    scale: float = 1.0

    @property
    def robot_radius_m(self) -> float:
        return float(np.hypot(self.length_m, self.width_m) / 2)


@dataclass(frozen=True)
class DriveConfig:
    """Settings of :func:`drive_dynamic`.

    Parameters
    ----------
    speed_m_s : float
        Cruise speed [m/s].
    reactive : bool
        True: the whole loop above; False: the baseline (global path once, tracker, blind).
    control_hz, physics_hz : float
        Control-cycle and integration rates [Hz].
    sensor : DepthSensorSpec
    window_m : float or None
        Side of the local costmap [m]; default twice the sensor's range plus the robot's diameter.
    patience_s : float
        How long the UGV waits (no path, boxed in, unusable depth) before ``blocked`` [s].
    time_limit_s : float or None
        Default: 3 x the initial path's length / speed + 20 s.
    min_valid_fraction : float
        Fraction of valid pixels a depth frame needs to be used (an obstacle closer than the
        minimum range blanks pixels too, so this is low).
    uav_movers : bool
        Use the UAV's mover reports (step 3 above).
    uav_rate_hz : float
        Report rate [Hz].
    uav_min_width_px : float
        Movers narrower than this in the UAV image are not reported [px].
    uav_width_px_per_m : float
        UAV image pixels per metre on the ground (focal length / altitude) [px/m].
    uav_position_sigma_m : float
        Position noise of a report [m].
    uav_velocity_sigma_frac : float
        Velocity noise of a report, as a fraction of the speed (per axis).
    uav_recall : float
        Probability that a report includes a mover it could see (independently per mover and
        report): the detector's recall (:mod:`heteronav.perception.motion`'s benchmark measured
        0.94 in the lab and 0.91 on scene1, the lower of two fresh draws; 1 is a perfect detector).
    uav_coast_s : float
        A mover missing from a report keeps its last report, predicted on at constant velocity,
        for this long [s] (a tracker coasting a lost track).
    obstacle_height_m : float or None
        A return this far above the mapped ground is an obstacle [m]; default 3 map cells
        (at least 2 cm at full scale).
    compare_astar : bool
        Also time A* from scratch on the same map at every repair (the benchmark's baseline).
    snapshots : int
        Keep up to this many costmap snapshots (for the report).
    depth_hook : callable or None
        ``depth_hook(depth_m (H, W)) -> (H, W)`` applied to every frame (fault injection in tests).
    edge_band_m : float or None
        Movers enter at the scene's edge unreported: the DWA avoids ending its rollouts within
        this distance of the edge plus the robot's radius (:class:`DwaParams` ``edge_band_m``); the
        benchmark passes the largest mover kind's radius plus 1 s of the fastest speed its speed
        rule gives, a prior about the scene's movers (not a trial's). None or 0: off.
    unseen_extent_m : float or None
        How far an obstacle the depth camera saw part of may reach into cells it has not seen [m]
        (the footprint is kept out of those cells: ``_UnknownGuard``); default 4 robot radii.
        The benchmark passes the scene's largest box diagonal.
    """

    speed_m_s: float = 0.3
    reactive: bool = True
    control_hz: float = 10.0
    physics_hz: float = 50.0
    sensor: DepthSensorSpec = field(default_factory=DepthSensorSpec)
    window_m: float | None = None
    patience_s: float = 4.0
    time_limit_s: float | None = None
    min_valid_fraction: float = 0.05
    uav_movers: bool = True
    uav_rate_hz: float = 5.0
    uav_min_width_px: float = 10.0
    uav_width_px_per_m: float = 400.0
    uav_position_sigma_m: float = 0.02
    uav_velocity_sigma_frac: float = 0.1
    uav_recall: float = 1.0
    uav_coast_s: float = 1.0
    obstacle_height_m: float | None = None
    compare_astar: bool = False
    snapshots: int = 6
    depth_hook: object = None
    unseen_extent_m: float | None = None
    edge_band_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "control_hz", "physics_hz", "patience_s", "uav_rate_hz"):
            positive(name, getattr(self, name))
        in_range("min_valid_fraction", self.min_valid_fraction, 0.0, 1.0)
        in_range("uav_recall", self.uav_recall, 0.0, 1.0)
        if self.edge_band_m is not None:
            in_range("edge_band_m", self.edge_band_m, 0.0)


@dataclass
class Replan:
    """One repair of the global path: when, how many cells changed, timings [s] and costs."""

    t_s: float
    changed_cells: int
    dstar_s: float
    cost: float
    astar_s: float | None = None
    astar_cost: float | None = None
    expanded: int = 0


@dataclass
class DriveResult:
    """A drive's record.

    Attributes
    ----------
    status : DriveStatus
    reason : str
        One line: why it ended.
    t_s : (N,) ndarray
    pose : (N, 3) ndarray
    command : (N, 2) ndarray
        Commanded twist per control cycle.
    mode : (N,) ndarray of str
        "track" (eq. 2.14), "dwa", "turn", "back" (backing off along its own track) or "stop".
    movers_xy : (N, M, 2) ndarray
        The movers' true positions at each cycle.
    initial_path_xy : (K, 2) ndarray
    paths : list of (K, 2) ndarray
        The path after each replan that changed it.
    replans : list of Replan
    costmaps : list of dict
        Snapshots: ``t_s``, ``r0``, ``c0`` (window origin cell) and ``occupied`` (n, n) bool.
    collision_with : str or None
        "static" or "mover".
    min_mover_gap_m : float
        Smallest distance between the footprint and a mover's disc (inf without movers) [m].
    cycle_s : (C,) ndarray
        Wall time of each reactive control cycle (sensing, costmap, repair, control) [s].
    collision : dict
        On a collision, what happened: with a mover, its index, kind, motion and speed, the UGV's
        speed, ``ugv_stopped`` (slower than :data:`STILL_FRACTION` of the cruise speed: the mover
        walked into it), ``from_behind`` (the mover's centre behind the UGV's axle line),
        ``mover_faster`` (than the UGV's cruise speed), ``reported`` (in the UAV's reports the robot
        used at that moment, reported or coasted, so predicted) and the control mode; with a static obstacle, the UGV's speed, the mode and
        ``unseen_box`` (one of the boxes the map lacks, else the map's own hazards).
    seen_pose : (N, 3) ndarray or None
        The pose the controller saw at each cycle (the pose source's; equal to ``pose`` for
        :class:`TruePose`).
    """

    status: DriveStatus
    reason: str
    t_s: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    mode: np.ndarray
    movers_xy: np.ndarray
    initial_path_xy: np.ndarray
    paths: list
    replans: list
    costmaps: list
    collision_with: str | None
    min_mover_gap_m: float
    cycle_s: np.ndarray
    seen_pose: np.ndarray | None = None
    collision: dict = field(default_factory=dict)

    @property
    def reached(self) -> bool:
        return self.status is DriveStatus.REACHED

    def summary(self) -> dict:
        """JSON-ready summary."""
        return {"status": self.status.value, "reason": self.reason, "time_s": float(self.t_s[-1]),
                "replans": len(self.replans), "collision_with": self.collision_with,
                "min_mover_gap_m": self.min_mover_gap_m, "collision": dict(self.collision),
                "path_length_m": float(np.sum(np.hypot(*np.diff(self.pose[:, :2], axis=0).T))),
                "max_pose_error_m": (float(np.max(np.hypot(*(self.seen_pose[:, :2] - self.pose[:, :2]).T)))
                                     if self.seen_pose is not None and len(self.seen_pose) else 0.0)}


# ---------------------------------------------------------------------- pose sources
@runtime_checkable
class PoseSource(Protocol):
    """Where the drive's controller gets the UGV's pose from.

    ``pose()`` is the pose ``(x_m, y_m, heading_rad)`` (world ENU) the robot believes it has now;
    after each control period the drive calls ``advance(true_pose, v_m_s, omega_rad_s, dt_s)``
    with the plant's new true pose and the twist it really drove over that period (what wheel
    odometry would measure, before its noise), so an estimator can simulate its sensors from
    them. The drive never reads an estimate back into the plant.
    """

    def pose(self) -> np.ndarray: ...

    def advance(self, true_pose: np.ndarray, v_m_s: float, omega_rad_s: float, dt_s: float) -> None: ...


class TruePose:
    """The default :class:`PoseSource`: the plant's own pose (a perfect localisation)."""

    def __init__(self, pose0) -> None:
        self._pose = np.array(pose0, float).reshape(3)

    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def advance(self, true_pose, v_m_s: float, omega_rad_s: float, dt_s: float) -> None:
        self._pose = np.array(true_pose, float).reshape(3)


def _reframe(frame, true_pose, seen_pose):
    """The depth frame as the robot places it: its world points (and the camera's pose) moved
    from the true pose's frame to the believed pose's (a planar rigid motion; heights kept)."""
    dth = float(seen_pose[2] - true_pose[2])
    c, s = np.cos(dth), np.sin(dth)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shift = np.r_[np.asarray(seen_pose[:2], float) - R[:2, :2] @ np.asarray(true_pose[:2], float), 0.0]
    new = R @ np.asarray(frame.world_from_camera, float)
    origin = R @ np.asarray(frame.origin_m, float) + shift
    return type(frame)(frame.depth_m, origin, new, frame.t_s)


# ---------------------------------------------------------------------- geometry helpers
def _footprint_points(length_m: float, width_m: float, res_m: float) -> np.ndarray:
    """(P, 2) body-frame sample points covering the footprint at half-cell spacing (edges included)."""
    nl = max(int(np.ceil(length_m / (0.5 * res_m))), 1) + 1
    nw = max(int(np.ceil(width_m / (0.5 * res_m))), 1) + 1
    a, b = np.meshgrid(np.linspace(-length_m / 2, length_m / 2, nl), np.linspace(-width_m / 2, width_m / 2, nw))
    return np.stack([a.reshape(-1), b.reshape(-1)], 1)


def _footprint_cells(pose, body_pts: np.ndarray, grid: GridSpec):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    xy = np.stack([pose[0] + c * body_pts[:, 0] - s * body_pts[:, 1],
                   pose[1] + s * body_pts[:, 0] + c * body_pts[:, 1]], 1)
    rc = grid.world_to_index(xy)
    rc = np.clip(rc, 0, np.array(grid.shape) - 1)
    return rc[:, 0], rc[:, 1]


def footprint_hits_static(pose, body_pts: np.ndarray, grid: GridSpec, blocked: np.ndarray) -> bool:
    """Whether the footprint (body points ``body_pts``) at ``pose`` covers a blocked cell."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    xy = np.stack([pose[0] + c * body_pts[:, 0] - s * body_pts[:, 1],
                   pose[1] + s * body_pts[:, 0] + c * body_pts[:, 1]], 1)
    rc = grid.world_to_index(xy)
    off = (rc[:, 0] < 0) | (rc[:, 0] >= grid.rows) | (rc[:, 1] < 0) | (rc[:, 1] >= grid.cols)
    if off.any():
        return True
    return bool(blocked[rc[:, 0], rc[:, 1]].any())


def footprint_gap(pose, length_m: float, width_m: float, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(M,) distance from the rectangular footprint at ``pose`` to each disc (negative inside) [m]."""
    if len(radii) == 0:
        return np.zeros(0)
    d = centres - np.asarray(pose[:2])[None]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    u = c * d[:, 0] + s * d[:, 1]
    v = -s * d[:, 0] + c * d[:, 1]
    du = np.maximum(np.abs(u) - length_m / 2, 0.0)
    dv = np.maximum(np.abs(v) - width_m / 2, 0.0)
    return np.hypot(du, dv) - radii


def smooth_path(cells: np.ndarray, passable: np.ndarray) -> np.ndarray:
    """Shortcut a cell path by line of sight on ``passable`` (the planners' segment rule)."""
    if len(cells) <= 2:
        return cells.astype(float)
    eps = sight_eps(False)
    out = [cells[0]]
    i = 0
    n = len(cells)
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not segment_free(passable, float(cells[i, 0]), float(cells[i, 1]),
                                             float(cells[j, 0]), float(cells[j, 1]), eps):
            j -= 1
        out.append(cells[j])
        i = j
    return np.asarray(out, float)


def resample_polyline(xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """(K, 2) points every ``spacing_m`` along a polyline (its end included)."""
    if len(xy) < 2:
        return np.asarray(xy, float)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    n = max(int(np.ceil(s[-1] / spacing_m)), 1)
    q = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])], 1)


class _PathFollower:
    """A path with tangents and curvature, and the robot's progress along it."""

    def __init__(self, xy: np.ndarray) -> None:
        self.xy = xy
        d = np.diff(xy, axis=0)
        if len(d) == 0:
            d = np.array([[1.0, 0.0]])
        head = np.arctan2(d[:, 1], d[:, 0])
        self.heading = np.r_[head, head[-1]]
        seg = np.hypot(*d.T) if len(xy) > 1 else np.array([1.0])
        self.s = np.r_[0.0, np.cumsum(seg)] if len(xy) > 1 else np.array([0.0])
        dh = np.r_[0.0, np.diff(np.unwrap(self.heading))]
        ds = np.r_[1.0, np.diff(self.s)]
        kappa = dh / np.maximum(ds, 1e-9)
        self.kappa = np.convolve(kappa, np.ones(5) / 5, mode="same")
        self.i = 0

    def update(self, xy, window_m: float) -> int:
        stop = int(np.searchsorted(self.s, self.s[self.i] + window_m, side="right"))
        seg = self.xy[self.i:max(stop, self.i + 1)]
        self.i += int(np.argmin(np.sum((seg - xy[None]) ** 2, axis=1)))
        return self.i

    def point_at(self, ahead_m: float) -> int:
        return min(int(np.searchsorted(self.s, self.s[self.i] + ahead_m)), len(self.s) - 1)


# ---------------------------------------------------------------------- the drive
def _arc_is_clear(pose, v: float, w: float, clearance, r_robot: float, dwa: DwaParams, footprint_ok=None) -> bool:
    """Whether the arc of ``(v, w)`` over half the DWA horizon keeps the margin from obstacles
    (and, with ``footprint_ok``, keeps the footprint out of unknown cells)."""
    times = np.linspace(0.0, 0.5 * dwa.horizon_s, dwa.n_steps // 2 + 1)
    traj = arcs(pose, np.array([v]), np.array([w]), times)
    if not np.all(clearance(traj[0, :, :2]) - r_robot >= dwa.safety_m):
        return False
    return footprint_ok is None or bool(footprint_ok(traj[:, 1:])[0])


class _UnknownGuard:
    """Keeps the UGV's footprint out of unseen cells next to an obstacle it saw part of.

    The depth camera looks forward (58 deg), so a box the UGV drives past is seen only on the
    faces that were in view; the rest of it lies in cells no ray has crossed. Those cells are
    the danger: a robot that turns on the spot or swings a corner next to a box it saw part of
    hits the part it did not see (every static collision of the third session's lab trials was
    so). Here, a cell is *dangerous* when no ray has crossed it and the robot's footprint has not
    covered it (:attr:`LocalCostmap.seen`), it lies within ``extent_m`` of a cell the sensor holds
    occupied (an obstacle extends at most that far: the scene's largest box diagonal, a prior
    about the world's objects, not the trial's truth), and it is joined to such a cell through
    unseen cells (an obstacle's hidden part cannot cross cells a ray crossed). Unseen cells far from anything seen
    stay free (the UAV's map covers the scene; only boxes it missed are not in it).

    The footprint rectangle is covered by eight discs (four along its length, two across; they
    reach about half a cell beyond its sides and 1-2 cells beyond its ends). A pose is safe when
    every disc's centre is at least its radius from the nearest dangerous cell; a motion is allowed
    when all its poses, checked at four points between consecutive instants of the rollout, are
    safe, or no worse than the robot stands now (a robot whose discs already touch such cells is
    not frozen, but cannot turn its corners further into them).
    """

    def __init__(self, cmap: LocalCostmap, length_m: float, width_m: float, extent_m: float) -> None:
        self.cmap = cmap
        res = cmap.grid.resolution_m
        # The footprint's outline at half-cell spacing (the truth check's own sample points on
        # the rectangle's edges): the exact static check below (sixth session).
        pts = _footprint_points(length_m, width_m, res)
        edge = (np.isclose(np.abs(pts[:, 0]), length_m / 2) | np.isclose(np.abs(pts[:, 1]), width_m / 2))
        self.outline = pts[edge]
        # Beyond this distance (cell centre to cell centre) from anything blocked, no point of the
        # footprint can reach a blocked cell: the circumscribed radius plus half a cell's diagonal
        # at the centre and again at the blocked cell (and a little slack).
        self.exact_within = float(np.hypot(length_m, width_m) / 2 + 1.5 * res)
        self._blocked = None
        self._check_blocked = True
        # Eight discs: four along the length, two across (radius hypot(L / 8, W / 4)).
        a = (np.arange(4) - 1.5) * (length_m / 4)
        b = np.array([-1.0, 1.0]) * (width_m / 4)
        self.centres = np.stack(np.meshgrid(a, b, indexing="ij"), -1).reshape(-1, 2)
        self.radius = float(np.hypot(length_m / 8, width_m / 4))
        self.extent_m = float(extent_m)
        self.tol = 0.25 * cmap.grid.resolution_m
        self.now = 0.0
        self.pose = np.zeros(3)
        self._dist = None

    def set_pose(self, pose) -> None:
        """The robot's pose now; the dangerous cells from the costmap as it is now."""
        cm = self.cmap
        self.pose = np.asarray(pose, float).reshape(3)
        res = cm.grid.resolution_m
        occ = cm.occupied
        if occ.any():
            # An obstacle's hidden part lies within ``extent_m`` of the part the sensor saw, and
            # is joined to it through cells no ray crossed (a box is one solid; the cells a ray
            # crossed are free): both must hold. The second is a geodesic dilation through unseen
            # cells (8-connected steps: a chessboard reach, never short of the Euclidean one, so
            # the first is kept too). Before (ninth session) only the first was used, so the
            # unseen cells behind a robot that faced a box 2 m off were dangerous and it could not
            # turn round (scene1, 0 movers: 4 of 20 drives blocked at the start).
            near = ndimage.distance_transform_edt(~occ) * res <= self.extent_m
            steps = max(int(np.ceil(self.extent_m / res)), 1)
            joined = ndimage.binary_dilation(occ, structure=np.ones((3, 3), bool), iterations=steps,
                                             mask=~cm.seen)
            danger = near & joined & ~cm.seen
        else:
            danger = np.zeros_like(occ)
        if danger.any():
            self._dist = ndimage.distance_transform_edt(~danger) * res
        else:
            self._dist = np.full(occ.shape, np.inf)
        self.now = float(self.margin(self.pose))
        # What the robot knows is blocked (the UAV map and the sensed cells); if its footprint
        # already covers such a cell (a sensed cell it could not see being made), only the UAV
        # map's, and if even that, no exact check (it is not frozen where it stands).
        self._blocked = cm.static_window() | occ
        self._check_blocked = True
        if self.footprint_blocked(self.pose[None])[0]:
            self._blocked = cm.static_window()
            self._check_blocked = not bool(self.footprint_blocked(self.pose[None])[0])

    def footprint_blocked(self, poses: np.ndarray) -> np.ndarray:
        """(K,) bool: whether the footprint's outline at poses (K, 3) covers a cell the robot
        knows is blocked (the same cell test as the drive's truth check, on the robot's map)."""
        p = np.asarray(poses, float).reshape(-1, 3)
        out = np.zeros(len(p), bool)
        if self._blocked is None or not self._check_blocked:
            return out
        near = self.cmap.clearance_at(p[:, :2]) <= self.exact_within
        if not near.any():
            return out
        q = p[near]
        c, s = np.cos(q[:, 2])[:, None], np.sin(q[:, 2])[:, None]
        x = q[:, 0, None] + c * self.outline[:, 0] - s * self.outline[:, 1]
        y = q[:, 1, None] + s * self.outline[:, 0] + c * self.outline[:, 1]
        r, cc, inside = self.cmap._cells(np.stack([x, y], -1))
        hit = ~inside  # off the window: unknown, and the window holds all the robot can reach
        hit[inside] = self._blocked[r[inside], cc[inside]]
        out[near] = hit.any(axis=1)
        return out

    def margin(self, poses: np.ndarray) -> np.ndarray:
        """(...,) smallest (distance to unknown - disc radius) over the discs at poses (..., 3) [m]."""
        p = np.asarray(poses, float)
        c, s = np.cos(p[..., 2])[..., None], np.sin(p[..., 2])[..., None]
        x = p[..., 0, None] + c * self.centres[:, 0] - s * self.centres[:, 1]
        y = p[..., 1, None] + s * self.centres[:, 0] + c * self.centres[:, 1]
        r, cc, inside = self.cmap._cells(np.stack([x, y], -1))
        d = np.full(x.shape, np.inf)
        d[inside] = self._dist[r[inside], cc[inside]]
        return (d - self.radius).min(axis=-1)

    def __call__(self, traj: np.ndarray) -> np.ndarray:
        """(S,) bool: which rollouts (S, T, 3) from the current pose stay unknown-safe."""
        full = np.concatenate([np.broadcast_to(self.pose, (traj.shape[0], 1, 3)), traj], axis=1)
        f = np.array([0.25, 0.5, 0.75, 1.0])[None, None, :, None]
        dense = full[:, :-1, None, :] + f * (full[:, 1:, None, :] - full[:, :-1, None, :])
        dense = dense.reshape(traj.shape[0], -1, 3)
        m = self.margin(dense)
        ok = np.all(m >= min(0.0, self.now) - self.tol, axis=1)
        # The exact static check: the disc test measures between cell centres, off by up to half
        # a cell's diagonal twice, so a turn it passes can swing a corner into a blocked cell.
        if ok.any():
            ok[ok] = ~self.footprint_blocked(dense[ok]).reshape(int(ok.sum()), -1).any(axis=1)
        return ok


class _OwnTrack:
    """Allows a reverse rollout only along the robot's own recent track.

    Behind the UGV the forward depth camera has not looked; the poses it drove through in the
    last 10 s are the one place there known to be free. A rollout (R, T, 3) is allowed when each
    of its poses lies within ``tol_m`` (a quarter of the width) of a pose of that trail, with a
    heading within 30 deg of it (so the footprint sweeps what the robot's own footprint covered).
    """

    def __init__(self, tol_m: float) -> None:
        self.tol_m = float(tol_m)
        self.trail = np.zeros((0, 3))

    def set_trail(self, trail: np.ndarray) -> None:
        self.trail = np.asarray(trail, float).reshape(-1, 3)

    def __call__(self, traj: np.ndarray) -> np.ndarray:
        tr = self.trail
        if len(tr) < 2:
            return np.zeros(traj.shape[0], bool)
        d = np.hypot(traj[:, :, None, 0] - tr[None, None, :, 0], traj[:, :, None, 1] - tr[None, None, :, 1])
        dh = np.abs(wrap_angle(traj[:, :, None, 2] - tr[None, None, :, 2]))
        near = (d <= self.tol_m) & (dh <= np.radians(30.0))
        return near.any(axis=2).all(axis=1)


def _backoff(pose, on_track: "_OwnTrack", speed_m_s: float, pred: MoverPrediction, t: float,
             r_robot: float, dwa: DwaParams) -> float:
    """Reverse speed (< 0) for backing straight off for 1 s along the robot's own recent track
    (``on_track``'s trail: the same test as the DWA's reverse rollouts), or 0 if that leaves the
    track or comes within ``r_robot`` plus the mover margin of a mover's grown predicted disc."""
    times = np.linspace(0.1, 1.0, 10)
    back = np.asarray(pose[:2])[None] - np.outer(speed_m_s * times, [np.cos(pose[2]), np.sin(pose[2])])
    poses = np.column_stack([back, np.full(len(times), float(pose[2]))])
    if not on_track(poses[None])[0]:
        return 0.0
    if len(pred.radius_m):
        gap = pred.gap(back[:, None], t + times, dwa.mover_spread, dwa.mover_lead_s)
        if np.any(gap < r_robot + dwa.mover_safety_m):
            return 0.0
    return -float(speed_m_s)


def _mover_state(movers, t: float):
    if not movers:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    xy = np.array([m.position(t) for m in movers])
    return xy, np.array([m.radius_m for m in movers]), np.array([m.height_m for m in movers])


def drive_dynamic(world: DriveWorld, config: DriveConfig = DriveConfig(), rng=None,
                  progress: ProgressHook | None = None, pose_source: PoseSource | None = None) -> DriveResult:
    """Drive from ``world.start_pose`` to ``world.goal_xy`` (see the module docstring).

    Parameters
    ----------
    world : DriveWorld
    config : DriveConfig
    rng : numpy.random.Generator or int, optional
        Depth noise and the UAV reports' noise.
    progress : ProgressHook, optional
        Reports simulated time (in tenths of the time limit).
    pose_source : PoseSource, optional
        The pose the robot's side of the loop (costmap, D* Lite, tracker, DWA, the placing of
        depth returns) sees; default :class:`TruePose` (the plant's). Collisions, the goal and
        the depth rendering always use the true pose.

    Returns
    -------
    DriveResult
        ``status`` reached, blocked (no path, boxed in, or no usable depth, for ``patience_s``),
        timed_out or collision; ``reason`` says which.

    Raises
    ------
    InputError
        If the start or the goal lies off the grid or on the UAV map's obstacles.
    """
    gen = np.random.default_rng(rng)
    g = world.grid
    res = g.resolution_m
    r_robot = world.robot_radius_m
    margin = res  # one cell of slack beyond the circumscribed radius
    start = np.asarray(world.start_pose, float).copy()
    goal_xy = np.asarray(world.goal_xy, float)
    (sr, sc), (gr, gc) = g.world_to_index(np.array([start[:2], goal_xy]))
    for name, (r, c) in (("start_pose", (sr, sc)), ("goal_xy", (gr, gc))):
        if not (0 <= r < g.rows and 0 <= c < g.cols):
            raise InputError(f"{name}: ({r}, {c}) is off the {g.rows} x {g.cols} drive grid")

    # Configuration space of the UAV map; the robot's own disc and the goal circle are free.
    dist = ndimage.distance_transform_edt(~world.map_blocked) * res
    static_free = dist > r_robot + margin
    X, Y = g.xy_mesh()
    own = np.hypot(X - start[0], Y - start[1]) <= r_robot + margin
    static_free |= own & ~world.map_blocked
    static_free[gr, gc] = static_free[gr, gc] or not world.map_blocked[gr, gc]
    if not static_free[gr, gc]:
        raise InputError(f"goal_xy: ({goal_xy[0]:.3f}, {goal_xy[1]:.3f}) m lies on an obstacle of the map")
    cost = world.map_cost
    dstar = DStarLite(static_free, (sr, sc), (gr, gc), cost, h_scale=1.0 if cost is not None else None)
    cells, c0 = dstar.plan()
    if len(cells) == 0:
        raise InputError("goal_xy: the UAV map gives no path from the start to the goal")
    spacing = 0.5 * res

    def world_path(cells_):
        sm = smooth_path(cells_, dstar.passable)
        return resample_polyline(g.cell_to_world(sm), spacing)

    path_xy = world_path(cells)
    initial_path = path_xy.copy()
    follower = _PathFollower(path_xy)
    path_len = float(follower.s[-1])
    v_cruise = config.speed_m_s
    limit = config.time_limit_s or (3.0 * path_len / v_cruise + 20.0)
    dt = 1.0 / config.control_hz
    n_sub = max(int(round(config.physics_hz / config.control_hz)), 1)
    dts = dt / n_sub
    params = DiffDriveParams(wheel_radius_m=0.05, track_width_m=world.width_m,
                             max_wheel_speed_rad_s=2.0 * v_cruise / 0.05)
    dwa = DwaParams.for_robot(v_cruise, r_robot)
    # The costmap measures to cell centres: keep at least a cell more, so the rectangle never
    # reaches into a blocked cell that the disc test passed.
    dwa = dataclasses.replace(dwa, safety_m=max(dwa.safety_m, res),
                              edge_band_m=(config.edge_band_m + r_robot) if config.edge_band_m else 0.0)
    # The scene's extent (where the UAV reports movers): the drive grid's outer cell edges.
    x_lo = g.origin_xy[0] - 0.5 * res
    y_hi = g.origin_xy[1] + 0.5 * res
    bounds = (x_lo, x_lo + g.cols * res, y_hi - g.rows * res, y_hi)
    gains = TrackingGains()
    body = _footprint_points(world.length_m, world.width_m, res)
    sensor = config.sensor
    h_obs = config.obstacle_height_m or max(3 * res, 0.02 * world.scale)
    window = config.window_m or (2 * sensor.max_range_m + 4 * r_robot)
    cmap = LocalCostmap(g, world.map_ground_m, world.map_blocked, window, r_robot, h_obs, margin)
    # The UGV knows the disc it starts in (radius plus a cell) is clear; the rest of its
    # surroundings are unknown until its depth camera has seen them or its footprint covered them.
    cmap.recentre(start[:2])
    cmap.mark_seen(np.stack([X[own], Y[own]], 1))
    guard = _UnknownGuard(cmap, world.length_m, world.width_m, config.unseen_extent_m or 4 * r_robot)
    on_track = _OwnTrack(0.25 * world.width_m)
    lw = (world.length_m, world.width_m)
    movers = list(world.movers)

    true_pose = start.copy()
    source = pose_source if pose_source is not None else TruePose(start)
    v_now, w_now = 0.0, 0.0
    t = 0.0
    ts, poses, seen_log, cmds, modes, mxy_log = [], [], [], [], [], []
    replans: list[Replan] = []
    paths = [path_xy]
    snaps: list[dict] = []
    cycles: list[float] = []
    status, reason, hit_with = None, "", None
    detail: dict = {}
    min_gap = np.inf
    no_path_s = boxed_s = blind_s = 0.0
    standing_movers = False
    pred = MoverPrediction.none()
    pred_idx = np.zeros(0, np.int64)  # which movers pred holds
    n_mov = len(movers)
    last_xy, last_v, last_t = np.zeros((n_mov, 2)), np.zeros((n_mov, 2)), np.full(n_mov, -np.inf)
    miss_gen = np.random.default_rng(gen.integers(1 << 62)) if config.uav_recall < 1.0 else None
    anchor_xy, anchor_t = start[:2].copy(), 0.0
    next_uav = 0.0
    has_path = True
    step = 0
    report_every = max(int(limit / dt / 10), 1)
    while True:
        mxy, mrad, mh = _mover_state(movers, t)
        # What the controller sees (the plant's pose, or an estimate of it); truth uses true_pose.
        pose = np.array(source.pose(), float).reshape(3)
        ts.append(t)
        poses.append(true_pose.copy())
        seen_log.append(pose.copy())
        mxy_log.append(mxy)
        # 1. Truth.
        if len(mrad):
            min_gap = min(min_gap, float(footprint_gap(true_pose, world.length_m, world.width_m, mxy, mrad).min()))
        if np.hypot(*(true_pose[:2] - goal_xy)) <= world.goal_radius_m:
            status, reason = DriveStatus.REACHED, "the UGV's centre is inside the goal circle"
        elif footprint_hits_static(true_pose, body, g, world.true_blocked):
            status, reason, hit_with = DriveStatus.COLLISION, "the footprint touched a static obstacle", "static"
            detail = {"ugv_speed_m_s": float(abs(v_now)), "mode": modes[-1] if modes else "start",
                      "unseen_box": bool(any(b.mask(g)[_footprint_cells(true_pose, body, g)].any()
                                             for b in world.unseen_boxes))}
        elif len(mrad) and footprint_gap(true_pose, world.length_m, world.width_m, mxy, mrad).min() < 0:
            status, reason, hit_with = DriveStatus.COLLISION, "a mover touched the footprint", "mover"
            j = int(np.argmin(footprint_gap(true_pose, world.length_m, world.width_m, mxy, mrad)))
            to_m = mxy[j] - true_pose[:2]
            vel = movers[j].velocity(t)
            reported = bool(config.reactive and config.uav_movers and j in pred_idx)  # predicted at the time
            detail = {"mover": j, "kind": movers[j].kind, "motion": movers[j].motion,
                      "mover_speed_m_s": float(np.hypot(*vel)), "ugv_speed_m_s": float(abs(v_now)),
                      "ugv_stopped": bool(abs(v_now) < STILL_FRACTION * v_cruise),
                      "from_behind": bool(np.dot(to_m, [np.cos(true_pose[2]), np.sin(true_pose[2])]) < 0),
                      "mover_faster": bool(np.hypot(*vel) > v_cruise), "reported": reported,
                      "mode": modes[-1] if modes else "start"}
            reason += (f" ({detail['kind']} at {detail['mover_speed_m_s']:.2f} m/s"
                       f"{' from behind' if detail['from_behind'] else ''}; the UGV "
                       f"{'standing' if detail['ugv_stopped'] else 'moving at %.2f m/s' % detail['ugv_speed_m_s']})")
        elif t >= limit:
            status, reason = DriveStatus.TIMED_OUT, f"not at the goal after {limit:.1f} s"
        if status is not None:
            cmds.append((0.0, 0.0))
            modes.append("stop")
            break
        if progress is not None and step % report_every == 0:
            progress(min(int(10 * t / limit), 10), 10, "drive")
        step += 1
        t_cycle = time.perf_counter()
        mode = "track"
        waiting = False
        if config.reactive:
            # 2. Movers from above (before sensing: their discs are kept out of the costmap).
            if config.uav_movers and t >= next_uav - 1e-9:
                next_uav = t + 1.0 / config.uav_rate_hz
                if len(mrad):
                    seen = 2 * mrad * config.uav_width_px_per_m > config.uav_min_width_px
                    # The UAV maps the scene: a mover not yet in it (or gone) is not reported.
                    seen &= g.contains(g.world_to_index(mxy))
                    vel = np.array([m.velocity(t) for m in movers])
                    xy_obs = mxy + gen.normal(0.0, config.uav_position_sigma_m, mxy.shape)
                    spd = np.hypot(*vel.T)[:, None]
                    v_obs = vel + gen.normal(0.0, 1.0, vel.shape) * config.uav_velocity_sigma_frac * spd
                    if miss_gen is not None:
                        seen &= miss_gen.random(len(seen)) < config.uav_recall  # the detector's misses
                    last_xy[seen], last_v[seen], last_t[seen] = xy_obs[seen], v_obs[seen], t
                    # Reported now, or coasted on a recent report.
                    pred_idx = np.flatnonzero(t - last_t <= config.uav_coast_s + 1e-9)
                    age = (t - last_t[pred_idx])[:, None]
                    pred = MoverPrediction(last_xy[pred_idx] + age * last_v[pred_idx], last_v[pred_idx],
                                           mrad[pred_idx], t, age[:, 0])
            # 3. Sensing.
            # The camera is on the real robot; the robot places what it sees with the pose it believes.
            frame = render_depth(sensor, true_pose, g, world.true_height_m, mxy, mrad, mh, gen, t)
            depth = frame.depth_m
            if config.depth_hook is not None:
                depth = np.asarray(config.depth_hook(depth), np.float32)
                frame = type(frame)(depth, frame.origin_m, frame.world_from_camera, frame.t_s)
            if not np.array_equal(pose, true_pose):
                frame = _reframe(frame, true_pose, pose)
            usable = np.isfinite(depth).mean() >= config.min_valid_fraction
            cmap.recentre(pose[:2])
            if usable:
                blind_s = 0.0
                pts, valid = frame_points(sensor, frame)
                if len(pred.radius_m):
                    cmap.update(pts, valid, frame.origin_m[:2], pred.at([t])[0],
                                pred.radius_m + 2 * res + 0.3 * np.hypot(*pred.v_m_s.T), t_s=t)
                else:
                    cmap.update(pts, valid, frame.origin_m[:2], t_s=t)
            else:
                blind_s += dt
            # Nothing static stands where the robot's footprint is.
            c_, s_ = np.cos(pose[2]), np.sin(pose[2])
            cmap.mark_seen(np.stack([pose[0] + c_ * body[:, 0] - s_ * body[:, 1],
                                     pose[1] + s_ * body[:, 0] + c_ * body[:, 1]], 1))
            guard.set_pose(pose)
            on_track.set_trail(np.asarray(seen_log[-int(10 * config.control_hz):]))
            # 4. Global repair.
            gsr, gsc, wsr, wsc = cmap.window()
            want = static_free[gsr, gsc] & ~cmap.occupied_inflated()[wsr, wsc]
            # Movers that stand still (slower than STILL_FRACTION of the cruise speed) are
            # obstacles for the global path too: a goal one of them blocks for good is blocked.
            standing_movers = False
            if len(pred.radius_m):
                still = np.hypot(*pred.v_m_s.T) < STILL_FRACTION * v_cruise
                standing_movers = bool(still.any())
                for (mx, my), mr in zip(pred.xy_m[still], pred.radius_m[still]):
                    want &= np.hypot(X[gsr, gsc] - mx, Y[gsr, gsc] - my) > mr + r_robot + margin
            # The robot's own cells stay open so that it can always plan a way out, but only
            # those farther than half its width (plus a cell) from a sensed obstacle.
            here = np.hypot(X[gsr, gsc] - pose[0], Y[gsr, gsc] - pose[1]) <= r_robot + margin
            here &= cmap.distance_m[wsr, wsc] > 0.5 * world.width_m + res
            want |= here & ~world.map_blocked[gsr, gsc]
            cur = dstar._free.reshape(g.rows + 2, g.cols + 2)[1:-1, 1:-1][gsr, gsc]
            diff = np.argwhere(want != cur)
            rc = g.world_to_index(pose[None, :2])[0]
            rc = (int(np.clip(rc[0], 0, g.rows - 1)), int(np.clip(rc[1], 0, g.cols - 1)))
            if len(diff) or rc != dstar.start:
                dstar.move_start(rc)
                if len(diff):
                    gcells = diff + np.array([gsr.start, gsc.start])
                    gvals = want[diff[:, 0], diff[:, 1]]
                    t0 = time.perf_counter()
                    cells, cst = dstar.repair(gcells, gvals)
                    t_d = time.perf_counter() - t0
                    rp = Replan(t, int(len(diff)), t_d, cst, expanded=dstar.expanded)
                    if config.compare_astar and dstar._free[(rc[0] + 1) * (g.cols + 2) + rc[1] + 1]:
                        free_now = dstar.passable
                        cc = dstar.cost
                        t0 = time.perf_counter()
                        pa, ca, _ = grid_search(free_now, cc if cc is not None else np.empty((1, 1)),
                                                cc is not None, rc[0], rc[1], gr, gc, True, False, 1.0, 1.0, SQRT2)
                        rp.astar_s = time.perf_counter() - t0
                        rp.astar_cost = float(ca)
                    replans.append(rp)
                    if len(snaps) < config.snapshots:
                        snaps.append({"t_s": t, "r0": cmap.r0, "c0": cmap.c0, "occupied": cmap.occupied.copy()})
                else:
                    cells, cst = dstar.plan()
                has_path = len(cells) > 0
                if has_path:
                    new_path = world_path(cells)
                    if len(diff):
                        paths.append(new_path)
                    follower = _PathFollower(new_path)
            no_path_s = 0.0 if has_path else no_path_s + dt
        # 5. Control.
        if config.reactive and blind_s > 0:
            # Blind (all NaN, or an obstacle closer than the minimum range fills the view): never
            # drive; turn in place toward the path when the robot's disc is clear, to look again.
            v_cmd, w_cmd, mode = 0.0, 0.0, "stop"
            if cmap.clearance_at(pose[None, :2])[0] > r_robot + dwa.safety_m:
                follower.update(pose[:2], 4 * r_robot + v_cruise * dt)
                err = wrap_angle(follower.heading[follower.i] - pose[2])
                w_turn = float(np.sign(err) * 0.5 * dwa.omega_max_rad_s)
                if abs(err) > 0.2 and _arc_is_clear(pose, 0.0, w_turn, cmap.clearance_at, r_robot, dwa, guard):
                    v_cmd, w_cmd, mode = 0.0, w_turn, "turn"
            if blind_s >= config.patience_s:
                status, reason = DriveStatus.BLOCKED, (f"the depth sensor gave no usable frame for "
                                                       f"{blind_s:.1f} s (NaN or out of range)")
        elif config.reactive and not has_path:
            # Hold still unless standing still is what collides; then take the DWA's best arc.
            v_cmd, w_cmd, mode = 0.0, 0.0, "stop"
            # The same margin as the path check's standing test (robot + mover margin + safety).
            if not standing_is_safe(pose, pred, t, r_robot + dwa.mover_safety_m, dwa):
                # No path, so no carrot: the DWA scores safety only (it used to take the robot's
                # own position as the carrot, which penalised every rollout that moved away).
                choice = dwa_command(pose, v_now, w_now, dt, None, np.zeros((0, 2)), cmap.clearance_at, pred,
                                     t, r_robot, dwa, footprint_ok=guard, reverse_ok=on_track, footprint_lw=lw, bounds=bounds)
                v_cmd, w_cmd, mode = choice.v_m_s, choice.omega_rad_s, "dwa"
            # A mover standing on the way may walk on: wait three times as long before giving up.
            if no_path_s >= config.patience_s * (3.0 if standing_movers else 1.0):
                status, reason = DriveStatus.BLOCKED, (f"no path to the goal for {no_path_s:.1f} s "
                                                       "(the goal or every way to it is blocked)")
        else:
            follower.update(pose[:2], 4 * r_robot + v_cruise * dt)
            i = follower.i
            ahead = follower.xy[i:]
            # The DWA's carrot lies as far along the path as a full-speed rollout reaches (its
            # horizon at cruise): nearer, the carrot term outscores the speed term and the DWA
            # creeps (seventh session: a carrot 1 s ahead made the lab UGV drive at 0.13-0.2 m/s
            # against its 0.3 m/s whenever the DWA drove, most of a drive among movers).
            carrot = follower.xy[follower.point_at(max(2 * r_robot, v_cruise * dwa.horizon_s))]
            head_err = wrap_angle(follower.heading[i] - pose[2])
            clear_fn = cmap.clearance_at if config.reactive else (lambda p: np.full(np.shape(p)[:-1], np.inf))
            free = (not config.reactive) or path_ahead_is_free(pose, ahead, clear_fn, pred, t, v_cruise, r_robot, dwa)
            to_goal = follower.s[-1] - follower.s[i]
            if free and abs(head_err) > np.radians(60):
                mode = "turn"
                v_cmd, w_cmd = 0.0, float(np.sign(head_err) * min(dwa.omega_max_rad_s, 4 * abs(head_err)))
            elif free:
                v_ref = min(v_cruise, max(0.25 * v_cruise, 1.5 * to_goal))
                ref = np.array([follower.xy[i, 0], follower.xy[i, 1], follower.heading[i], v_ref,
                                v_ref * follower.kappa[i]])
                v_cmd, w_cmd = tracking_control(pose, ref, gains)
                v_cmd = float(np.clip(v_cmd, 0.0, v_cruise))  # the tracker drives forward
            if config.reactive and free and not _arc_is_clear(pose, v_cmd, w_cmd, clear_fn, r_robot, dwa, guard):
                # The tracker's (or the turn's) own arc would graze something, or swing a corner
                # into space the camera has not seen: turn in place toward the path if that is
                # clear (the camera then looks where the robot will go), else the DWA.
                w_turn = float(np.sign(head_err) * min(dwa.omega_max_rad_s, 4 * abs(head_err)))
                if abs(head_err) > 0.1 and _arc_is_clear(pose, 0.0, w_turn, clear_fn, r_robot, dwa, guard):
                    v_cmd, w_cmd, mode = 0.0, w_turn, "turn"
                else:
                    free = False
            if not free:
                mode = "dwa"
                choice = dwa_command(pose, v_now, w_now, dt, carrot, ahead[:: max(len(ahead) // 40, 1)],
                                     cmap.clearance_at, pred, t, r_robot, dwa, footprint_ok=guard,
                                     reverse_ok=on_track, footprint_lw=lw, bounds=bounds)
                v_cmd, w_cmd = choice.v_m_s, choice.omega_rad_s
                if not choice.admissible and cmap.clearance_at(pose[None, :2])[0] - r_robot < dwa.safety_m:
                    # Too close to something sensed late (out of view or inside the minimum range
                    # until then): back off along the robot's own track, the one place behind it
                    # known to be free, if no predicted mover comes there.
                    v_back = _backoff(pose, on_track, 0.5 * v_cruise, pred, t, r_robot, dwa)
                    if v_back < 0:
                        v_cmd, w_cmd, mode = v_back, 0.0, "back"
                # Boxed in only when no arc other than standing stays off static obstacles; an arc
                # that is inadmissible because of the movers only means waiting or evading.
                boxed = not choice.admissible and not choice.static_way_out
                waiting = not choice.admissible and choice.static_way_out
                boxed_s = boxed_s + dt if boxed else 0.0
                if boxed and boxed_s >= config.patience_s:
                    status, reason = DriveStatus.BLOCKED, (f"boxed in: no collision-free arc for {boxed_s:.1f} s")
                    v_cmd, w_cmd = 0.0, 0.0
            if mode != "dwa":
                boxed_s = 0.0
        if config.reactive and status is None:
            # Time spent waiting for or evading movers, or for a path (its own timer), does not
            # count as no progress.
            if waiting or not has_path:
                anchor_t += dt
            # No progress (e.g. turning on the spot between obstacles) for 3 x patience: blocked.
            if np.hypot(*(pose[:2] - anchor_xy)) > 0.5 * r_robot:
                anchor_xy, anchor_t = pose[:2].copy(), t
            elif t - anchor_t >= 3 * config.patience_s:
                status, reason = DriveStatus.BLOCKED, (f"no progress: the UGV stayed within {0.5 * r_robot:.3f} m "
                                                       f"for {t - anchor_t:.1f} s")
                v_cmd, w_cmd, mode = 0.0, 0.0, "stop"
        if config.reactive:
            cycles.append(time.perf_counter() - t_cycle)
        cmds.append((v_cmd, w_cmd))
        modes.append(mode)
        if status is not None:
            break
        # Physics (the plant's true pose), then what the pose source makes of it.
        v_real, w_real = apply_drive(v_cmd, w_cmd, params)
        for _ in range(n_sub):
            true_pose = unicycle_step(true_pose, v_real, w_real, dts)
        source.advance(true_pose.copy(), v_real, w_real, dt)
        v_now, w_now = v_real, w_real
        t += dt
    if progress is not None:
        progress(10, 10, "drive")
    m = len(movers)
    return DriveResult(status, reason, np.asarray(ts), np.asarray(poses), np.asarray(cmds, float), np.asarray(modes),
                       np.asarray(mxy_log).reshape(len(ts), m, 2), initial_path, paths, replans, snaps, hit_with,
                       float(min_gap), np.asarray(cycles), np.asarray(seen_log), detail)
