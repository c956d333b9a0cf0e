"""What changes after the survey: moving obstacles and static boxes the UAV's map does not have.

Movers are vertical cylinders (a person, or a vehicle treated as its circumscribed disc) with a
trajectory sampled on a fixed time step and linearly interpolated between samples:

* ``constant``: constant velocity;
* ``waypoints``: a patrol back and forth between two points at constant speed;
* ``random_walk``: constant speed with the heading doing a random walk (Gaussian increments,
  ``HEADING_DIFFUSION_RAD_SQRT_S`` per sqrt(s)).

At the scene's edge a constant or random-walk mover walks on, straight out of the scene
(``edges="leave"``, the default: people cross a site and go; a new one then enters at a random
point of the edge, so the count in the scene stays constant), or is reflected back in
(``"reflect"``: a closed arena; in the 2.5 m lab a vehicle bouncing about at more than the UGV's
speed then meets a UGV that stands still with near certainty within a drive, whatever the UGV does).

Movers ignore the terrain and the UGV (they walk over hills and through the robot alike): the UGV
has to avoid them, they never avoid it. Each is aimed at the UGV's global path: it crosses a
random point of the path at about the time the UGV would get there driving at its cruise speed
(times a random factor in [0.5, 1.5]), so that most of them matter.

Sizes and speeds are full-scale values (:data:`KINDS`) times the scene's scale
(:func:`world_scale`): the scene's shorter side over scene1's 15.18 m, at most 1 (scene1-3 and the
field are full scale). The lab (2.5 m) is at scale 0.165, the thesis's model world: a person of
radius 4.9 cm walking at 0.21 m/s, a vehicle of radius 13 cm. By default every mover goes at
walking speed (``speed="walking"``, the setting issue 14's targets name: a vehicle-sized mover
is a cart pushed across the site); ``speed="kind"`` gives each kind its own speed, a vehicle
2.5 m/s full scale (0.41 m/s in the lab), faster than the UGV.

Unseen boxes are flat-topped prisms placed across the global path (away from the start and the
goal) such that the start still connects to the goal around them.

Everything is drawn from ``rng``; the truth (every trajectory, every box) is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec

#: scene1's side [m] (759 x 2 cm): scale 1.
FULL_SCALE_SIDE_M = 15.18
#: Time step of the sampled trajectories [s] (before scaling time stays in seconds).
TRAJECTORY_DT_S = 0.05
#: Heading diffusion of the random walk [rad / sqrt(s)].
HEADING_DIFFUSION_RAD_SQRT_S = 0.3
#: No mover starts nearer the UGV's start than this many seconds of its own walk (plus its radius
#: and the scene's clearance) [s]: a trial does not begin with a mover already on its way into a
#: standing robot. Before (3 radii + the clearance) a scene1 person could start 1.87 m off, heading
#: at the UGV at 1.3 m/s, and hit it 0.7 s into the drive (ninth session: 2 of 50 trials).
START_WARNING_S = 3.0


@dataclass(frozen=True)
class MoverKind:
    """Full-scale size and speed of a kind of mover (radius, height [m], walking speed [m/s])."""

    name: str
    radius_m: float
    height_m: float
    speed_m_s: float


#: A walking person (shoulder half-width with arm swing, 1.3 m/s) and a small vehicle (a golf cart
#: as its circumscribed disc, 2.5 m/s: a slow drive across a site).
KINDS = {"person": MoverKind("person", 0.3, 1.7, 1.3), "vehicle": MoverKind("vehicle", 0.8, 1.5, 2.5)}
MOTIONS = ("constant", "waypoints", "random_walk")
#: What a mover does at the scene's edge (:func:`movers_for_path`).
EDGES = ("leave", "reflect")
#: How fast movers go (:class:`heteronav.sim.config.MoversSpec` ``speed``): every one at a
#: person's walking speed, or each kind at its own.
SPEEDS = ("walking", "kind")


def kind_speed(kind: MoverKind, speed: str = "walking") -> float:
    """Full-scale speed [m/s] of a mover of ``kind`` under the speed rule ``speed`` (:data:`SPEEDS`)."""
    if speed not in SPEEDS:
        raise InputError(f"speed: expected one of {', '.join(SPEEDS)}, got {speed!r}")
    return KINDS["person"].speed_m_s if speed == "walking" else kind.speed_m_s


def world_scale(config) -> float:
    """The scene's scale: its shorter side over scene1's 15.18 m, at most 1."""
    return min(1.0, min(float(config.width_m), float(config.height_m)) / FULL_SCALE_SIDE_M)


@dataclass(frozen=True)
class Mover:
    """One moving obstacle and its true trajectory.

    Attributes
    ----------
    kind : str
        "person" or "vehicle".
    motion : str
        One of :data:`MOTIONS`, or "parked" (standing still).
    radius_m, height_m : float
        Cylinder radius and height [m] (scaled).
    t_s : (K,) ndarray
        Sample times [s], from 0, step :data:`TRAJECTORY_DT_S`.
    xy_m : (K, 2) ndarray
        Centre positions [m], world ENU. Beyond the last sample the mover stays put.
    """

    kind: str
    motion: str
    radius_m: float
    height_m: float
    t_s: np.ndarray
    xy_m: np.ndarray

    def position(self, t_s: float) -> np.ndarray:
        """(2,) centre at time ``t_s`` [m] (linear between samples)."""
        return np.array([np.interp(t_s, self.t_s, self.xy_m[:, 0]), np.interp(t_s, self.t_s, self.xy_m[:, 1])])

    def velocity(self, t_s: float) -> np.ndarray:
        """(2,) velocity at time ``t_s`` [m/s] (of the sample interval containing it)."""
        if len(self.t_s) < 2 or t_s >= self.t_s[-1]:
            return np.zeros(2)
        k = int(np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, len(self.t_s) - 2))
        return (self.xy_m[k + 1] - self.xy_m[k]) / (self.t_s[k + 1] - self.t_s[k])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "motion": self.motion, "radius_m": self.radius_m, "height_m": self.height_m,
                "t_s": self.t_s.tolist(), "xy_m": self.xy_m.tolist()}


@dataclass(frozen=True)
class UnseenBox:
    """A static box placed after the survey: centre [m], yaw [rad], (length, width) and height [m]."""

    x_m: float
    y_m: float
    yaw_rad: float
    size_m: tuple[float, float]
    height_m: float

    def mask(self, grid: GridSpec) -> np.ndarray:
        """(H, W) bool: cells whose centre lies inside the footprint."""
        X, Y = grid.xy_mesh()
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        u = (X - self.x_m) * c + (Y - self.y_m) * s
        v = -(X - self.x_m) * s + (Y - self.y_m) * c
        return (np.abs(u) <= self.size_m[0] / 2) & (np.abs(v) <= self.size_m[1] / 2)

    def to_dict(self) -> dict:
        return {"x_m": self.x_m, "y_m": self.y_m, "yaw_deg": float(np.degrees(self.yaw_rad)),
                "size_m": list(self.size_m), "height_m": self.height_m}


def parked_mover(xy_m, config, kind: str = "person", duration_s: float = 1.0) -> Mover:
    """A mover standing still at ``xy_m`` (e.g. on the goal, blocking it for good)."""
    k = _kind(kind)
    s = world_scale(config)
    xy = np.asarray(xy_m, float).reshape(1, 2)
    return Mover(kind, "parked", k.radius_m * s, k.height_m * s, np.array([0.0, duration_s]), np.repeat(xy, 2, 0))


def _kind(name: str) -> MoverKind:
    if name not in KINDS:
        raise InputError(f"kind: expected one of {', '.join(KINDS)}, got {name!r}")
    return KINDS[name]


def _reflect(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, d: np.ndarray):
    """Reflect a position (and its direction) back into the box [lo, hi]."""
    for a in range(2):
        if p[a] < lo[a]:
            p[a] = 2 * lo[a] - p[a]
            d[a] = abs(d[a])
        elif p[a] > hi[a]:
            p[a] = 2 * hi[a] - p[a]
            d[a] = -abs(d[a])
    return p, d


def _trajectory(motion: str, p0, heading, speed, duration_s, lo, hi, rng, patrol_to=None,
                edges: str = "leave") -> np.ndarray:
    n = int(np.ceil(duration_s / TRAJECTORY_DT_S)) + 1
    xy = np.empty((n, 2))
    p = np.array(p0, float)
    d = np.array([np.cos(heading), np.sin(heading)])
    dt = TRAJECTORY_DT_S
    a, b = np.array(p0, float), (None if patrol_to is None else np.array(patrol_to, float))
    gone = False
    for k in range(n):
        xy[k] = p
        if motion == "waypoints":
            target = b
            to = target - p
            dist = float(np.hypot(*to))
            if dist <= speed * dt:
                p = target.copy()
                a, b = b, a
                continue
            p = p + to / dist * speed * dt
            continue
        if motion == "random_walk":
            # Drawn every step (also once gone), so the draws do not depend on the edge rule.
            th = np.arctan2(d[1], d[0]) + rng.normal(0.0, HEADING_DIFFUSION_RAD_SQRT_S * np.sqrt(dt))
            if not gone:
                d = np.array([np.cos(th), np.sin(th)])
        p = p + d * speed * dt
        if edges == "reflect":
            p, d = _reflect(p, lo, hi, d)
        elif np.any(p < lo) or np.any(p > hi):
            gone = True  # it walks on, straight out of the scene
    return xy


def movers_for_path(config, path_xy_m, ugv_speed_m_s: float, count: int, rng=None, *,
                    vehicle_fraction: float | None = None, motion: str | None = None,
                    duration_s: float | None = None, start_clearance_m: float | None = None,
                    edges: str | None = None, respawn: bool = True, speed: str | None = None) -> list[Mover]:
    """Draw ``count`` movers that cross the UGV's global path.

    Parameters
    ----------
    config : SceneConfig
        Its extent, its scale (:func:`world_scale`) and its ``movers`` section (defaults for
        ``vehicle_fraction`` and ``motion``).
    path_xy_m : (N, 2) array_like
        The UGV's global path [m].
    ugv_speed_m_s : float
        The UGV's cruise speed [m/s], to time the crossings.
    count : int
    rng : numpy.random.Generator or int, optional
    vehicle_fraction : float, optional
        Probability that a mover is a vehicle.
    motion : str, optional
        "mixed" (each mover draws one of :data:`MOTIONS`) or one of them.
    duration_s : float, optional
        Trajectory length [s]; default 3 times the path's duration at ``ugv_speed_m_s`` + 40 s
        (longer than the drive's default time limit, 3 times + 20 s: beyond its last sample a
        mover stands still).
    start_clearance_m : float, optional
        No mover starts within this distance of the path's start [m]; default the mover's radius
        plus the scene's clearance plus :data:`START_WARNING_S` of its speed.
    edges : str, optional
        At the scene's edge a constant-velocity or random-walk mover "leave"s (walks on straight
        out of the scene) or is "reflect"ed back in; default the scene's ``movers.edges``.
    respawn : bool
        With "leave": each time a mover's centre leaves the scene, a new one (kind and motion drawn
        as above) enters at a random point of the scene's edge, headed for a random point of the
        path, so that ``count`` movers stay in the scene. The newcomers follow the originals in
        the list (their trajectories start outside the scene: before entering they walk in on the
        same line); the originals' draws do not depend on it.
    speed : str, optional
        "walking" (every mover at a person's walking speed) or "kind" (each kind at its own, a
        vehicle faster); default the scene's ``movers.speed``.

    Returns
    -------
    list of Mover
        ``count`` movers, then the newcomers (with ``respawn``).
    """
    gen = np.random.default_rng(rng)
    if int(count) < 0:
        raise InputError(f"count: expected >= 0, got {count}")
    path = np.asarray(path_xy_m, float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
        raise InputError(f"path_xy_m: expected an (N >= 2, 2) array, got shape {path.shape}")
    in_range("ugv_speed_m_s", ugv_speed_m_s, 0.0, low_open=True)
    spec = config.movers
    vf = spec.vehicle_fraction if vehicle_fraction is None else float(vehicle_fraction)
    mo = spec.motion if motion is None else motion
    ed = getattr(spec, "edges", "leave") if edges is None else edges
    sp = getattr(spec, "speed", "walking") if speed is None else speed
    if sp not in SPEEDS:
        raise InputError(f"speed: expected one of {', '.join(SPEEDS)}, got {sp!r}")
    if ed not in EDGES:
        raise InputError(f"edges: expected one of {', '.join(EDGES)}, got {ed!r}")
    if mo != "mixed" and mo not in MOTIONS:
        raise InputError(f"motion: expected mixed or one of {', '.join(MOTIONS)}, got {mo!r}")
    scale = world_scale(config)
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    length = float(s[-1])
    # Longer than the drive's default time limit (3 x the path's duration + 20 s): a mover whose
    # trajectory ended would stand still for the rest of the drive.
    dur = 3.0 * length / ugv_speed_m_s + 40.0 if duration_s is None else float(duration_s)
    lo = np.array([0.0, 0.0])
    hi = np.array([config.width_m, config.height_m])
    out: list[Mover] = []
    for _ in range(int(count)):
        kind = KINDS["vehicle"] if gen.random() < vf else KINDS["person"]
        m = MOTIONS[int(gen.integers(len(MOTIONS)))] if mo == "mixed" else mo
        radius, height, v = kind.radius_m * scale, kind.height_m * scale, kind_speed(kind, sp) * scale
        clear = (radius + config.clearance_m + START_WARNING_S * v) if start_clearance_m is None else start_clearance_m
        best = None
        for _attempt in range(50):
            sc = gen.uniform(0.25, 0.85) * length
            cross = np.array([np.interp(sc, s, path[:, 0]), np.interp(sc, s, path[:, 1])])
            t_cross = sc / ugv_speed_m_s * gen.uniform(0.5, 1.5)
            heading = gen.uniform(-np.pi, np.pi)
            p0 = cross - v * t_cross * np.array([np.cos(heading), np.sin(heading)])
            # Keep the start inside the scene (the walk from there is reflected at the edges anyway).
            p0 = np.clip(p0, lo + radius, hi - radius)
            d0 = float(np.hypot(*(p0 - path[0])))
            if best is None or d0 > best[0]:
                best = (d0, cross, heading, p0)
            if d0 > clear:
                break
        else:
            # No try kept the start rule (a scene too small for it): the farthest try, not the last.
            _, cross, heading, p0 = best
        if m == "waypoints":
            far = cross + (cross - p0)  # patrol through the crossing point, to its mirror image
            far = np.clip(far, lo + radius, hi - radius)
            xy = _trajectory(m, p0, heading, v, dur, lo + radius, hi - radius, gen, patrol_to=far)
        else:
            xy = _trajectory(m, p0, heading, v, dur, lo + radius, hi - radius, gen, edges=ed)
        t = np.arange(len(xy)) * TRAJECTORY_DT_S
        out.append(Mover(kind.name, m, float(radius), float(height), t, xy))
    if respawn and ed == "leave":
        # Every mover that leaves is replaced by one that enters at the edge at that moment, so
        # the count in the scene stays constant (drawn after the originals: they are unchanged).
        queue = list(out)
        while queue:
            m_old = queue.pop(0)
            gone = _left_at(m_old, lo + m_old.radius_m, hi - m_old.radius_m)
            if gone is None or gone >= dur - 1.0:
                continue
            new_m = _entering(gen, config, path, s, gone, dur, lo, hi, vf, mo, scale, ed, sp)
            out.append(new_m)
            queue.append(new_m)
    return out


def _left_at(m: Mover, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """The first sample time [s] a mover's centre is outside the box [lo, hi] after having been in
    it, or None (the box: the scene shrunk by the mover's radius, where its trajectory walks)."""
    inside = np.all((m.xy_m >= lo - 1e-9) & (m.xy_m <= hi + 1e-9), axis=1)
    if not inside.any():
        return None
    k0 = int(np.argmax(inside))
    out = np.flatnonzero(~inside[k0:])
    return None if out.size == 0 else float(m.t_s[k0 + out[0]])


def _entering(gen, config, path, s, t_enter: float, dur: float, lo, hi, vf: float, mo: str, scale: float,
              ed: str, sp: str = "walking") -> Mover:
    """A new mover that enters the scene at a random point of its edge at ``t_enter`` [s], headed
    for a random point of the path (before ``t_enter`` it walks in from outside on the same line)."""
    kind = KINDS["vehicle"] if gen.random() < vf else KINDS["person"]
    m = MOTIONS[int(gen.integers(len(MOTIONS)))] if mo == "mixed" else mo
    radius, height, speed = kind.radius_m * scale, kind.height_m * scale, kind_speed(kind, sp) * scale
    lo_r, hi_r = lo + radius, hi - radius
    side = int(gen.integers(4))
    f = gen.uniform(0.0, 1.0)
    entry = np.array([lo_r[0] + f * (hi_r[0] - lo_r[0]), lo_r[1] + f * (hi_r[1] - lo_r[1])])
    entry[side % 2] = (lo_r if side < 2 else hi_r)[side % 2]
    sc = gen.uniform(0.25, 0.85) * s[-1]
    cross = np.array([np.interp(sc, s, path[:, 0]), np.interp(sc, s, path[:, 1])])
    to = cross - entry
    heading = float(np.arctan2(to[1], to[0])) if np.hypot(*to) > 1e-9 else float(gen.uniform(-np.pi, np.pi))
    rest = max(dur - t_enter, TRAJECTORY_DT_S)
    if m == "waypoints":
        far = np.clip(cross + (cross - entry), lo_r, hi_r)
        after = _trajectory(m, entry, heading, speed, rest, lo_r, hi_r, gen, patrol_to=far)
    else:
        after = _trajectory(m, entry, heading, speed, rest, lo_r, hi_r, gen, edges=ed)
    n_before = int(round(t_enter / TRAJECTORY_DT_S))
    d = np.array([np.cos(heading), np.sin(heading)])
    back = entry[None] - d[None] * speed * TRAJECTORY_DT_S * np.arange(n_before, 0, -1)[:, None]
    xy = np.vstack([back, after])
    t = np.arange(len(xy)) * TRAJECTORY_DT_S
    return Mover(kind.name, m, float(radius), float(height), t, xy)


def unseen_boxes_for_path(config, grid: GridSpec, blocked, path_xy_m, count: int, robot_radius_m: float,
                          start_xy, goal_xy, rng=None, keep_clear_m: float | None = None) -> list[UnseenBox]:
    """Draw ``count`` static boxes across the global path, keeping the goal reachable.

    Parameters
    ----------
    config : SceneConfig
        ``box_size_m`` (the lower half of its range is used: boxes a survey could miss) and
        ``clearance_m``.
    grid : GridSpec
        The grid ``blocked`` is on.
    blocked : (H, W) bool array_like
        Obstacles already there (true hazards).
    path_xy_m : (N, 2) array_like
        The global path [m].
    count : int
    robot_radius_m : float
        The start must still connect to the goal for a disc of this radius.
    start_xy, goal_xy : (2,) array_like
        No box within ``keep_clear_m`` (default: robot radius + half the clearance + box size) of
        them.
    rng : numpy.random.Generator or int, optional

    Returns
    -------
    list of UnseenBox
        Fewer than ``count`` if no valid place was found for some (never overlapping the start's
        or the goal's clearance, never disconnecting them).
    """
    gen = np.random.default_rng(rng)
    path = np.asarray(path_xy_m, float)
    base = np.asarray(blocked, bool).copy()
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    lo_size, hi_size = config.box_size_m
    size_hi = lo_size + 0.5 * (hi_size - lo_size)
    boxes: list[UnseenBox] = []
    start_xy, goal_xy = np.asarray(start_xy, float), np.asarray(goal_xy, float)
    for _ in range(int(count)):
        for _attempt in range(120):
            size = (float(gen.uniform(lo_size, size_hi)), float(gen.uniform(lo_size, size_hi)))
            keep = robot_radius_m + 0.5 * config.clearance_m + max(size) if keep_clear_m is None else keep_clear_m
            sc = gen.uniform(0.2, 0.8) * s[-1]
            c = np.array([np.interp(sc, s, path[:, 0]), np.interp(sc, s, path[:, 1])])
            c = c + gen.normal(0.0, 0.25 * max(size) * (1 + _attempt // 20), 2)  # farther off the path if it must
            if min(np.hypot(*(c - start_xy)), np.hypot(*(c - goal_xy))) < keep:
                continue
            box = UnseenBox(float(c[0]), float(c[1]), float(gen.uniform(0, np.pi)), size,
                            float(gen.uniform(*config.box_height_m)))
            trial = base | box.mask(grid)
            if _connects(trial, grid, robot_radius_m, start_xy, goal_xy):
                base = trial
                boxes.append(box)
                break
    return boxes


def _connects(blocked, grid: GridSpec, radius_m: float, a_xy, b_xy) -> bool:
    clear = ndimage.distance_transform_edt(~blocked) * grid.resolution_m > radius_m
    lab, _ = ndimage.label(clear)
    (ra, ca), (rb, cb) = grid.world_to_index(np.array([a_xy, b_xy]))
    if not (0 <= ra < grid.rows and 0 <= ca < grid.cols and 0 <= rb < grid.rows and 0 <= cb < grid.cols):
        return False
    return bool(lab[ra, ca] != 0 and lab[ra, ca] == lab[rb, cb])


def scene_with_movers(scene, xy_m, radius_m, height_m, rng=None):
    """A copy of ``scene`` with movers standing in it, for the UAV's camera (:func:`heteronav.sim.render.render`).

    Each mover is a cylinder on the ground under its centre: the surface is raised to its top and
    its top is painted with a random colour and a pattern of squares two thirds of its radius wide
    (a person's or a cart's top has texture, so its flow is defined).

    Parameters
    ----------
    scene : Scene
    xy_m : (M, 2) array_like
        Centres [m].
    radius_m, height_m : (M,) array_like
        Sizes [m].
    rng : numpy.random.Generator or int, optional
        Colours and patterns (pass the same seed for every frame of one sequence).

    Returns
    -------
    Scene
    """
    import dataclasses as _dc

    gen = np.random.default_rng(rng)
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    rad = np.asarray(radius_m, float).reshape(-1)
    hei = np.asarray(height_m, float).reshape(-1)
    surface = scene.surface_m.copy()
    albedo = scene.albedo.copy()
    ground = scene.truth.terrain.elevation
    for (x, y), r, h in zip(xy, rad, hei):
        colour = gen.integers(40, 230, 3)
        pattern_seed = int(gen.integers(1 << 30))
        for grid, target in ((scene.grid, "surface"), (scene.albedo_grid, "albedo")):
            (r0, c0), (r1, c1) = grid.world_to_index(np.array([[x - r, y + r], [x + r, y - r]]))
            r0, c0 = max(r0, 0), max(c0, 0)
            r1, c1 = min(r1 + 1, grid.rows), min(c1 + 1, grid.cols)
            if r0 >= r1 or c0 >= c1:
                continue
            cx = grid.origin_xy[0] + np.arange(c0, c1) * grid.resolution_m
            cy = grid.origin_xy[1] - np.arange(r0, r1) * grid.resolution_m
            X, Y = np.meshgrid(cx, cy)
            inside = np.hypot(X - x, Y - y) <= r
            if target == "surface":
                rc = scene.grid.world_to_index(np.array([[x, y]]))[0]
                rc = np.clip(rc, 0, np.array(scene.grid.shape) - 1)
                z0 = float(ground[rc[0], rc[1]]) if np.isfinite(ground[rc[0], rc[1]]) else 0.0
                sub = surface[r0:r1, c0:c1]
                sub[inside] = np.maximum(sub[inside], z0 + h)
            else:
                cell = max(r / 1.5, grid.resolution_m)
                iu = np.floor((X - x) / cell).astype(np.int64)
                iv = np.floor((Y - y) / cell).astype(np.int64)
                pat = np.random.default_rng(pattern_seed).random((16, 16)) > 0.5
                dark = pat[iu % 16, iv % 16]
                sub = albedo[r0:r1, c0:c1]
                val = np.where(dark[..., None], colour[None, None] // 3, colour[None, None])
                sub[inside] = val[inside]
    return _dc.replace(scene, surface_m=surface, albedo=albedo)
