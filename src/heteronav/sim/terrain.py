"""Seeded scene generation: ground undulation, hills, pits, boxes, walls, the UGV and the goal.

Everything is deterministic in ``config.seed``. The generator guarantees what every later stage is
measured on: at least one hill and one pit lie across the straight line from the UGV to the goal,
and the goal is reachable for the UGV's circumscribed disc on the true hazard map.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from heteronav.errors import HeteronavError
from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import terrain_map_from_elevation
from heteronav.mapping.terrain_build import band_rows_for, terrain_map_in_bands
from heteronav.sim import texture as tex
from heteronav.sim.config import SceneConfig
from heteronav.sim.scene import LABELS, Goal, Obstacle, Scene, SceneTruth, UGVState

#: Attempts at a layout before giving up (each with a fresh sub-seed of the same seed).
MAX_LAYOUT_TRIES = 40
#: Obstacles and the UGV keep this fraction of the shorter scene side away from the edges.
EDGE_MARGIN_FRACTION = 0.12


class SceneGenerationError(HeteronavError):
    """The config admits no valid layout (too crowded, or start and goal cannot be connected)."""


def _window(grid: GridSpec, cx: float, cy: float, half_extent_m: float):
    """Slices of the cells within ``half_extent_m`` of (cx, cy), and their world x, y meshes."""
    rc = grid.world_to_cell(np.array([[cx, cy]]))[0]
    h = half_extent_m / grid.resolution_m + 2
    r0, r1 = max(int(rc[0] - h), 0), min(int(rc[0] + h) + 1, grid.rows)
    c0, c1 = max(int(rc[1] - h), 0), min(int(rc[1] + h) + 1, grid.cols)
    if r0 >= r1 or c0 >= c1:
        return None
    rows, cols = np.arange(r0, r1), np.arange(c0, c1)
    x = grid.origin_xy[0] + cols * grid.resolution_m
    y = grid.origin_xy[1] - rows * grid.resolution_m
    X, Y = np.meshgrid(x, y)
    return (slice(r0, r1), slice(c0, c1)), X, Y


def _rect_local(X, Y, cx, cy, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = X - cx, Y - cy
    return dx * c + dy * s, -dx * s + dy * c


def _bell(r, radius):
    """Cosine bell: 1 at r = 0, 0 for r >= radius, smooth in between."""
    return np.where(r < radius, 0.5 * (1.0 + np.cos(np.pi * np.minimum(r / radius, 1.0))), 0.0)


def _uniform(rng, pair):
    lo, hi = pair
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


class _Layout:
    """Random placement of discs that keep a clearance from each other and from the edges."""

    def __init__(self, cfg: SceneConfig, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng
        self.discs: list[tuple[float, float, float]] = []
        self.margin = EDGE_MARGIN_FRACTION * min(cfg.width_m, cfg.height_m)

    def free(self, x, y, r, clearance) -> bool:
        cfg = self.cfg
        if x - r < 0 or y - r < 0 or x + r > cfg.width_m or y + r > cfg.height_m:
            return False
        return all(np.hypot(x - a, y - b) >= r + c + clearance for a, b, c in self.discs)

    def sample(self, r, clearance, margin=0.0, tries=400):
        for _ in range(tries):
            x = self.rng.uniform(margin + r, self.cfg.width_m - margin - r)
            y = self.rng.uniform(margin + r, self.cfg.height_m - margin - r)
            if self.free(x, y, r, clearance):
                return x, y
        return None

    def add(self, x, y, r):
        self.discs.append((x, y, r))


def _place(cfg: SceneConfig, rng: np.random.Generator):
    """Choose the UGV, the goal and every obstacle; None if this draw failed."""
    lay = _Layout(cfg, rng)
    u = cfg.ugv
    ugv_r = 0.5 * np.hypot(u.length_m, u.width_m)
    start = lay.sample(ugv_r, 0.0, lay.margin)
    if start is None:
        return None
    lay.add(*start, ugv_r)
    goal = None
    for _ in range(400):
        g = lay.sample(cfg.goal_radius_m, cfg.clearance_m, lay.margin, tries=1)
        if g is not None and np.hypot(g[0] - start[0], g[1] - start[1]) >= cfg.min_start_goal_m:
            goal = g
            break
    if goal is None:
        return None
    lay.add(*goal, cfg.goal_radius_m)
    ugv = UGVState(float(start[0]), float(start[1]), float(rng.uniform(-np.pi, np.pi)), u)
    goal_t = Goal(float(goal[0]), float(goal[1]), cfg.goal_radius_m)

    obstacles: list[Obstacle] = []
    # One hill and one pit across the straight line from the UGV to the goal (in random order),
    # kept apart by half the usual clearance; connectivity is verified on the hazard map later.
    for kind in (["hill", "pit"] if rng.random() < 0.5 else ["pit", "hill"]):
        r = _uniform(rng, cfg.hill_radius_m if kind == "hill" else cfg.pit_radius_m)
        h = _uniform(rng, cfg.hill_height_m) if kind == "hill" else -_uniform(rng, cfg.pit_depth_m)
        for _ in range(200):
            frac = rng.uniform(0.2, 0.8)
            x = start[0] + frac * (goal[0] - start[0])
            y = start[1] + frac * (goal[1] - start[1])
            if lay.free(x, y, r, 0.5 * cfg.clearance_m):
                break
        else:
            return None
        lay.add(x, y, r)
        obstacles.append(Obstacle(kind, float(x), float(y), 0.0, (r, r), h, True))
    n_extra = {"hill": cfg.n_hills - 1, "pit": cfg.n_pits - 1, "box": cfg.n_boxes, "wall": cfg.n_walls}
    for kind in ("wall", "box", "hill", "pit"):
        for _ in range(max(n_extra[kind], 0)):
            yaw = float(rng.uniform(0, np.pi))
            if kind in ("hill", "pit"):
                r = _uniform(rng, cfg.hill_radius_m if kind == "hill" else cfg.pit_radius_m)
                size = (r, r)
                h = _uniform(rng, cfg.hill_height_m) if kind == "hill" else -_uniform(rng, cfg.pit_depth_m)
            elif kind == "box":
                size = (_uniform(rng, cfg.box_size_m), _uniform(rng, cfg.box_size_m))
                h = _uniform(rng, cfg.box_height_m)
                r = 0.5 * np.hypot(*size)
            else:
                size = (_uniform(rng, cfg.wall_length_m), cfg.wall_thickness_m)
                h = cfg.wall_height_m
                r = 0.5 * np.hypot(*size)
            xy = lay.sample(r, cfg.clearance_m)
            if xy is None:
                continue  # crowded: fewer extra obstacles, never overlapping ones
            lay.add(*xy, r)
            obstacles.append(Obstacle(kind, float(xy[0]), float(xy[1]), yaw, size, float(h)))
    return ugv, goal_t, obstacles


def _compose(cfg: SceneConfig, grid: GridSpec, rng, ugv: UGVState, goal: Goal, obstacles):
    """Elevation without the UGV, the visible surface, labels, pit-interior mask."""
    shape = grid.shape
    wavelength_px = cfg.undulation_wavelength_m / grid.resolution_m
    ground = (cfg.undulation_m * tex.smooth_noise(shape, max(wavelength_px / 2, 2.0), rng)).astype(np.float64)
    elev = ground.copy()
    labels = np.zeros(shape, np.uint8)
    pit_inside = np.zeros(shape, bool)
    for o in obstacles:
        if o.kind in ("hill", "pit"):
            w = _window(grid, o.x_m, o.y_m, o.size_m[0])
            if w is None:
                continue
            sl, X, Y = w
            bell = _bell(np.hypot(X - o.x_m, Y - o.y_m), o.size_m[0])
            elev[sl] += o.height_m * bell
            relief = np.abs(o.height_m) * bell
            lab = LABELS[o.kind]
            labels[sl][relief > 0.05 * abs(o.height_m)] = lab
            if o.kind == "pit":
                pit_inside[sl] |= relief > cfg.hazard.pit_depth_m
    for o in obstacles:
        if o.kind in ("box", "wall"):
            sl, X, Y = _window(grid, o.x_m, o.y_m, 0.5 * np.hypot(*o.size_m))
            a, b = _rect_local(X, Y, o.x_m, o.y_m, o.yaw_rad)
            inside = (np.abs(a) <= o.size_m[0] / 2) & (np.abs(b) <= o.size_m[1] / 2)
            if inside.any():
                top = elev[sl][inside].max() + o.height_m
                elev[sl][inside] = top
                labels[sl][inside] = LABELS[o.kind]
    w = _window(grid, goal.x_m, goal.y_m, goal.radius_m)
    sl, X, Y = w
    labels[sl][np.hypot(X - goal.x_m, Y - goal.y_m) <= goal.radius_m] = LABELS["goal"]
    surface = elev.copy()
    sl, X, Y = _window(grid, ugv.x_m, ugv.y_m, 0.5 * np.hypot(ugv.spec.length_m, ugv.spec.width_m))
    a, b = _rect_local(X, Y, ugv.x_m, ugv.y_m, ugv.yaw_rad)
    inside = (np.abs(a) <= ugv.spec.length_m / 2) & (np.abs(b) <= ugv.spec.width_m / 2)
    surface[sl][inside] = elev[sl][inside].max() + ugv.spec.height_m
    labels[sl][inside] = LABELS["ugv"]
    return elev, surface, labels, pit_inside


def _paint(cfg: SceneConfig, agrid: GridSpec, rng, ugv: UGVState, goal: Goal, obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Albedo on the (possibly finer) albedo grid: (without the UGV, with the UGV's roof)."""
    albedo = tex.ground_texture(agrid.shape, agrid.resolution_m, cfg.texture, cfg.texture_scale_m, rng)
    for i, o in enumerate(obstacles):
        if o.kind not in ("box", "wall"):
            continue
        sl, X, Y = _window(agrid, o.x_m, o.y_m, 0.5 * np.hypot(*o.size_m))
        a, b = _rect_local(X, Y, o.x_m, o.y_m, o.yaw_rad)
        inside = (np.abs(a) <= o.size_m[0] / 2) & (np.abs(b) <= o.size_m[1] / 2)
        colour = tex.BOX_COLOURS_RGB[i % len(tex.BOX_COLOURS_RGB)] if o.kind == "box" else tex.WALL_RGB
        shade = 1.0 + 0.04 * rng.standard_normal(inside.sum())
        albedo[sl][inside] = np.clip(colour[None, :] * shade[:, None], 0, 255).astype(np.uint8)
    sl, X, Y = _window(agrid, goal.x_m, goal.y_m, goal.radius_m)
    r = np.hypot(X - goal.x_m, Y - goal.y_m)
    albedo[sl][r <= goal.radius_m] = tex.GOAL_RING_RGB
    albedo[sl][r <= 0.75 * goal.radius_m] = tex.GOAL_FILL_RGB
    ground = albedo.copy()
    sl, X, Y = _window(agrid, ugv.x_m, ugv.y_m, 0.5 * np.hypot(ugv.spec.length_m, ugv.spec.width_m))
    a, b = _rect_local(X, Y, ugv.x_m, ugv.y_m, ugv.yaw_rad)
    albedo[sl][(np.abs(a) <= ugv.spec.length_m / 2) & (np.abs(b) <= ugv.spec.width_m / 2)] = tex.UGV_ROOF_RGB
    return ground, albedo


def sample_decal(decal: np.ndarray, params: np.ndarray, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Marker value at world points (X, Y): returns (inside mask, uint8 values).

    The marker's top row points along the UGV's forward axis, so a camera whose image-up is the
    UGV's heading sees it upright.
    """
    cx, cy, c, s, cell, _, n = params
    dx, dy = X - cx, Y - cy
    fwd = dx * c + dy * s
    left = -dx * s + dy * c
    col = np.floor(-left / cell + n / 2).astype(np.int64)
    row = np.floor(-fwd / cell + n / 2).astype(np.int64)
    inside = (row >= 0) & (row < n) & (col >= 0) & (col < n)
    vals = np.zeros(X.shape, np.uint8)
    vals[inside] = decal[row[inside], col[inside]]
    return inside, vals


def generate_scene(config: SceneConfig, texture_supersample: int = 1) -> Scene:
    """Generate a scene from its config.

    Parameters
    ----------
    config : SceneConfig
    texture_supersample : int
        The albedo grid is this many times finer than the terrain grid (for large outdoor scenes,
        so that the texture stays sharp at the camera's ground sampling distance).

    Returns
    -------
    Scene

    Raises
    ------
    SceneGenerationError
        If no valid layout is found in :data:`MAX_LAYOUT_TRIES` draws.
    """
    grid = GridSpec.covering(config.width_m, config.height_m, config.resolution_m)
    seeds = np.random.SeedSequence(config.seed).spawn(MAX_LAYOUT_TRIES)
    for seq in seeds:
        rng = np.random.default_rng(seq)
        placed = _place(config, rng)
        if placed is None:
            continue
        ugv, goal, obstacles = placed
        elev, surface, labels, pit_inside = _compose(config, grid, rng, ugv, goal, obstacles)
        solid = (labels == LABELS["box"]) | (labels == LABELS["wall"])
        # in bands of rows (memory: a field-size grid's whole-grid filters peak near 100 bytes a cell);
        # the same hazard, slope, step and cost as on the whole grid, the roughness within 1e-7 m
        terrain = terrain_map_in_bands(elev, grid, config.hazard, extra_hazard=pit_inside | solid,
                                       band_rows=band_rows_for(grid.cols))
        if not _connected(terrain.hazard, grid, ugv, goal):
            continue
        ss = max(int(texture_supersample), 1)
        agrid = GridSpec((grid.rows * ss, grid.cols * ss), grid.resolution_m / ss,
                         (grid.origin_xy[0] - grid.resolution_m / 2 + grid.resolution_m / (2 * ss),
                          grid.origin_xy[1] + grid.resolution_m / 2 - grid.resolution_m / (2 * ss)))
        ground_albedo, albedo = _paint(config, agrid, rng, ugv, goal, obstacles)
        decal = tex.aruco_decal(ugv.spec.marker_id)
        ortho = _orthophoto(albedo, grid, decal, ugv)
        truth = SceneTruth(terrain, labels, ugv, goal, ortho, tuple(obstacles))
        return Scene(config, grid, surface.astype(np.float32), albedo, agrid, decal, truth, ground_albedo)
    raise SceneGenerationError(
        f"config: no valid layout for scene {config.name!r} in {MAX_LAYOUT_TRIES} tries "
        "(too many or too large obstacles for the area, or the goal cannot be reached)")


def _connected(hazard: np.ndarray, grid: GridSpec, ugv: UGVState, goal: Goal) -> bool:
    """True if the UGV's circumscribed disc can travel from its start to the goal."""
    radius_m = 0.5 * np.hypot(ugv.spec.length_m, ugv.spec.width_m)
    clear = ndimage.distance_transform_edt(~hazard) * grid.resolution_m > radius_m
    lab, _ = ndimage.label(clear)
    (rs, cs), (rg, cg) = grid.world_to_index(np.array([ugv.xy, goal.xy]))
    return bool(lab[rs, cs] != 0 and lab[rs, cs] == lab[rg, cg])


def _orthophoto(albedo: np.ndarray, grid: GridSpec, decal: np.ndarray, ugv: UGVState) -> np.ndarray:
    """True top view on the terrain grid: the albedo (area-averaged) with the marker painted in."""
    ortho = albedo
    if albedo.shape[:2] != grid.shape:
        ortho = cv2.resize(albedo, (grid.cols, grid.rows), interpolation=cv2.INTER_AREA)
    ortho = ortho.copy()
    params = np.array([ugv.x_m, ugv.y_m, np.cos(ugv.yaw_rad), np.sin(ugv.yaw_rad), ugv.spec.marker_size_m / 6.0,
                       0.0, float(decal.shape[0])])
    sl, X, Y = _window(grid, ugv.x_m, ugv.y_m, ugv.spec.marker_size_m)
    inside, vals = sample_decal(decal, params, X, Y)
    sub = ortho[sl]
    sub[inside] = vals[inside][:, None]
    return ortho


def flat_scene(config: SceneConfig | None = None, ground_z_m: float = 0.0, albedo: np.ndarray | None = None) -> Scene:
    """A flat plane at height ``ground_z_m`` with the config's ground texture (or ``albedo``).

    No obstacles, no UGV on the surface and no marker: a reference world for tests and calibration
    targets. ``albedo`` (H, W, 3) uint8, if given, must match the config's grid shape.
    """
    cfg = config or SceneConfig(name="flat", width_m=2.5, height_m=2.5)
    grid = GridSpec.covering(cfg.width_m, cfg.height_m, cfg.resolution_m)
    rng = np.random.default_rng(cfg.seed)
    if albedo is None:
        albedo = tex.ground_texture(grid.shape, grid.resolution_m, cfg.texture, cfg.texture_scale_m, rng)
    elif albedo.shape[:2] != grid.shape or albedo.ndim != 3:
        from heteronav.errors import InputError

        raise InputError(f"albedo: expected shape {grid.shape + (3,)}, got {albedo.shape}")
    elev = np.full(grid.shape, ground_z_m, np.float32)
    terrain = terrain_map_from_elevation(elev, grid, cfg.hazard)
    cx, cy = grid.cell_to_world(np.array([[grid.rows / 2, grid.cols / 2]]))[0]
    ugv = UGVState(float(cx), float(cy), 0.0, cfg.ugv)
    goal = Goal(float(cx), float(cy), cfg.goal_radius_m)
    truth = SceneTruth(terrain, np.zeros(grid.shape, np.uint8), ugv, goal, albedo, ())
    no_marker = np.zeros((0, 0), np.uint8)
    return Scene(cfg, grid, elev, albedo, grid, no_marker, truth, albedo)
