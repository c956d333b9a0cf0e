"""Seeded trials of the dynamic drive on a built-in scene, against today's drive (library; no files).

Trials are cheap: no UAV survey is flown or rendered per trial. Each scene gives **one planning
map**, its *true* terrain map (hazard, elevation, cost) coarsened to a drive grid of about a sixth of
the UGV's radius per cell (a block is blocked if any of its cells is a hazard; elevation and cost
are block means). Per trial, the movers and the unseen boxes are drawn from the trial's seed
(:mod:`heteronav.sim.movers`); the reactive drive and the baseline then drive the same world.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
from scipy import ndimage

from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec
from heteronav.planning._gridsearch import SQRT2, grid_search
from heteronav.progress import ProgressHook
from heteronav.sim.depth_sensor import sensor_for_ugv
from heteronav.sim.movers import KINDS, SPEEDS, kind_speed, movers_for_path, unseen_boxes_for_path, world_scale
from heteronav.vehicles.dynamic_drive import (
    DriveConfig, DriveResult, DriveStatus, DriveWorld, drive_dynamic, resample_polyline, smooth_path,
)

#: Drive-grid cells per UGV circumscribed radius.
CELLS_PER_RADIUS = 10.0
#: Settings the benchmark runs without ``--movers``.
DEFAULT_MOVERS = (0, 2, 5, 10)
DEFAULT_UNSEEN_BOXES = 2


@dataclasses.dataclass(frozen=True)
class DriveBase:
    """What every trial of a scene shares: the drive grid and the map, the start, the goal, the
    global path on the map, the UGV, the sensor and the speed."""

    world: DriveWorld
    path_xy: np.ndarray
    speed_m_s: float
    config: object  # SceneConfig
    uav_width_px_per_m: float


def _block(a: np.ndarray, f: int, how: str) -> np.ndarray:
    h, w = (a.shape[0] // f) * f, (a.shape[1] // f) * f
    b = a[:h, :w].reshape(h // f, f, w // f, f)
    if how == "any":
        return b.any(axis=(1, 3))
    with np.errstate(invalid="ignore"):
        return np.nanmean(b.astype(np.float64), axis=(1, 3))


def drive_base(scene, speed_m_s: float | None = None) -> DriveBase:
    """The per-scene part of the trials (see the module docstring)."""
    cfg = scene.config
    truth = scene.truth
    r = float(np.hypot(cfg.ugv.length_m, cfg.ugv.width_m) / 2)
    fine = scene.grid
    f0 = max(int(round(r / CELLS_PER_RADIUS / fine.resolution_m)), 1)
    u, goal = truth.ugv, truth.goal
    # Coarsening can close a narrow passage: take the coarsest grid (from about CELLS_PER_RADIUS
    # cells per radius down) on which the start still connects to the goal.
    for f in range(f0, 0, -1):
        res = fine.resolution_m * f
        rows, cols = fine.rows // f, fine.cols // f
        origin = (fine.origin_xy[0] + (f - 1) / 2 * fine.resolution_m,
                  fine.origin_xy[1] - (f - 1) / 2 * fine.resolution_m)
        grid = GridSpec((rows, cols), res, origin)
        blocked = _block(truth.terrain.hazard, f, "any")
        dist = ndimage.distance_transform_edt(~blocked) * res
        free = dist > r + res
        X, Y = grid.xy_mesh()
        free |= (np.hypot(X - u.x_m, Y - u.y_m) <= r + res) & ~blocked
        (sr, sc), (gr, gc) = grid.world_to_index(np.array([[u.x_m, u.y_m], goal.xy]))
        free[gr, gc] = free[gr, gc] or not blocked[gr, gc]
        lab, _ = ndimage.label(free)
        if lab[sr, sc] and lab[sr, sc] == lab[gr, gc]:
            break
    else:
        raise InputError(f"scene: no path from the UGV to the goal of {cfg.name!r} for its circumscribed disc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN blocks: hazards, set below
        elev = _block(truth.terrain.elevation, f, "mean")
        cost = np.asarray(truth.terrain.cost, np.float64)
        cost = _block(np.where(np.isfinite(cost), cost, np.nan), f, "mean")
    elev = np.where(np.isfinite(elev), elev, 0.0)
    cost = np.where(np.isfinite(cost) & (cost >= 1.0), cost, 1.0)
    speed = speed_m_s if speed_m_s is not None else (0.3 if cfg.width_m < 5 else 1.0)
    scale = world_scale(cfg)
    world = DriveWorld(grid, blocked, elev, blocked, elev, cost, (), (), np.array([u.x_m, u.y_m, u.yaw_rad]),
                       goal.xy, goal.radius_m, cfg.ugv.length_m, cfg.ugv.width_m, scale)
    cells, c, _ = grid_search(free, cost, True, sr, sc, gr, gc, True, False, 1.0, 1.0, SQRT2)
    path = resample_polyline(grid.cell_to_world(smooth_path(cells, free)), 0.5 * res)
    f_px = (cfg.camera.width_px / 2) / math.tan(math.radians(cfg.camera.hfov_deg) / 2)
    return DriveBase(world, path, speed, cfg, f_px / cfg.survey.altitude_m)


def trial_world(base: DriveBase, n_movers: int, n_boxes: int, rng, edges: str | None = None) -> DriveWorld:
    """The base world with ``n_movers`` movers and ``n_boxes`` unseen boxes drawn from ``rng``
    (``edges``: what movers do at the scene's edge, default the scene's; :func:`movers_for_path`)."""
    gen = np.random.default_rng(rng)
    w = base.world
    # The goal must stay reachable by the planner's own rule (radius + one cell).
    boxes = unseen_boxes_for_path(base.config, w.grid, w.true_blocked, base.path_xy, n_boxes,
                                  w.robot_radius_m + w.grid.resolution_m,
                                  w.start_pose[:2], w.goal_xy, gen)
    blocked = w.true_blocked.copy()
    height = w.true_height_m.copy()
    for b in boxes:
        m = b.mask(w.grid)
        blocked |= m
        height[m] = height[m] + b.height_m
    movers = movers_for_path(base.config, base.path_xy, base.speed_m_s, n_movers, gen, edges=edges)
    return dataclasses.replace(w, true_blocked=blocked, true_height_m=height, movers=tuple(movers),
                               unseen_boxes=tuple(boxes))


#: The UAV detector's recall measured by the motion benchmark (benchmarks/results/dynamic_motion.md,
#: fifth session's detector, movers wider than 10 px: the lower of the two fresh draws, rngs 2027
#: and 31, per scene; the fourth session's detector gave 0.89 / 0.86); other scenes take the lower one.
#: Measured with vehicles at their own speed (``perception.motion_eval`` does not take the scene's
#: speed rule): a vehicle at walking speed moves less between frames, which it does not cover.
DETECTOR_RECALL = {"lab": 0.94, "scene1": 0.91}


def _edge_band(config, scale: float) -> float:
    """The largest mover kind the scene draws, at the fastest speed its speed rule gives: its
    radius plus 1 s of that speed, at scale [m]."""
    kinds = [KINDS["person"]] + ([KINDS["vehicle"]] if config.movers.vehicle_fraction > 0 else [])
    rule = getattr(config.movers, "speed", "walking")
    radius = max(k.radius_m for k in kinds)
    speed = max(kind_speed(k, rule) for k in kinds)
    return float((radius + 1.0 * speed) * scale)


def drive_configs(base: DriveBase, **overrides) -> tuple[DriveConfig, DriveConfig]:
    """(reactive, baseline) configs for a scene: the UAV's mover reports miss movers at the
    detector's measured recall (:data:`DETECTOR_RECALL`), with its position and velocity noise."""
    sensor = sensor_for_ugv(base.config.ugv, base.world.scale)
    common = dict(speed_m_s=base.speed_m_s, sensor=sensor, uav_width_px_per_m=base.uav_width_px_per_m,
                  uav_position_sigma_m=2.0 / base.uav_width_px_per_m,
                  uav_recall=DETECTOR_RECALL.get(base.config.name, min(DETECTOR_RECALL.values())),
                  # A prior about the scene's objects (not a trial's boxes): its largest box diagonal.
                  unseen_extent_m=float(np.hypot(base.config.box_size_m[1], base.config.box_size_m[1])),
                  # A prior about the scene's movers: they enter at its edge, unreported until
                  # inside; the largest kind's radius plus 1 s of the fastest speed it draws.
                  edge_band_m=_edge_band(base.config, base.world.scale))
    common.update(overrides)
    return DriveConfig(reactive=True, **common), DriveConfig(reactive=False, **common)


def _rates(results: list[DriveResult]) -> dict:
    n = len(results)
    coll = [r for r in results if r.status is DriveStatus.COLLISION]
    return {
        "trials": n,
        "collision_free_rate": (n - len(coll)) / n if n else float("nan"),
        "static_collisions": sum(1 for r in coll if r.collision_with == "static"),
        "mover_collisions": sum(1 for r in coll if r.collision_with == "mover"),
        "reached_rate": sum(r.reached for r in results) / n if n else float("nan"),
        "statuses": {s.value: sum(r.status is s for r in results) for s in DriveStatus},
        # Mover collisions, split honestly (each still counts as a collision above).
        "mover_collisions_ugv_stopped": sum(1 for r in coll if r.collision.get("ugv_stopped")),
        "mover_collisions_from_behind": sum(1 for r in coll if r.collision.get("from_behind")),
        "mover_collisions_faster_mover": sum(1 for r in coll if r.collision.get("mover_faster")),
        "mover_collisions_unreported": sum(1 for r in coll if r.collision_with == "mover"
                                           and not r.collision.get("reported", True)),
        "static_collisions_unseen_box": sum(1 for r in coll if r.collision.get("unseen_box")),
        "mean_time_s": float(np.mean([r.t_s[-1] for r in results])) if n else float("nan"),
    }


@dataclasses.dataclass
class _TrialRecord:
    """What the benchmark keeps of a drive (small enough to come back from a worker process)."""

    status: DriveStatus
    reason: str
    collision_with: str | None
    collision: dict
    t_s: np.ndarray
    replans: list  # (dstar_s, astar_s, same cost) per timed repair
    cycle_s: list
    goal_distance_m: float = float("nan")  # from the UGV's final (true) centre to the goal
    standing_fraction: float = float("nan")  # of the drive's time spent slower than 10 % of cruise

    @property
    def reached(self) -> bool:
        return self.status is DriveStatus.REACHED

    @classmethod
    def of(cls, r: DriveResult, cruise_m_s: float, goal_xy) -> "_TrialRecord":
        reps = [(rp.dstar_s, rp.astar_s, bool(rp.cost == rp.astar_cost or
                                             abs(rp.cost - rp.astar_cost) <= 1e-9 * max(1.0, abs(rp.astar_cost))))
                for rp in r.replans if rp.astar_s is not None]
        # What the drive did with its time (a timed-out UGV waited, it did not fail to drive):
        # its final distance to the goal, and how much of the time it stood.
        step = np.hypot(*np.diff(r.pose[:, :2], axis=0).T)
        dt = np.diff(r.t_s)
        standing = float(np.sum(dt[step < 0.1 * cruise_m_s * dt]) / max(r.t_s[-1], 1e-9)) if len(dt) else 0.0
        goal_d = float(np.hypot(*(r.pose[-1, :2] - np.asarray(goal_xy, float))))
        return cls(r.status, r.reason, r.collision_with, dict(r.collision), r.t_s[-1:].copy(), reps,
                   r.cycle_s.tolist(), goal_d, standing)


_CTX = None


def _trial(ctx, k: int, i: int):
    base, reactive_cfg, baseline_cfg, n_boxes, seed, edges = ctx
    w_seed, d_seed = np.random.SeedSequence([seed, k, i]).spawn(2)
    world = trial_world(base, k, n_boxes, np.random.default_rng(w_seed), edges)
    ours = drive_dynamic(world, reactive_cfg, np.random.default_rng(d_seed))
    theirs = drive_dynamic(world, baseline_cfg, np.random.default_rng(d_seed))
    cruise, goal = reactive_cfg.speed_m_s, world.goal_xy
    return k, i, _TrialRecord.of(ours, cruise, goal), _TrialRecord.of(theirs, cruise, goal)


def _trial_job(job):
    return _trial(_CTX, *job)


def bench_dynamic(scene, trials: int, movers=DEFAULT_MOVERS, unseen_boxes: int = DEFAULT_UNSEEN_BOXES,
                  seed: int = 0, progress: ProgressHook | None = None, workers: int = 1,
                  edges: str | None = None, mover_speed: str | None = None) -> dict:
    """Run ``trials`` seeded trials per mover count, reactive drive and baseline on the same worlds.

    Parameters
    ----------
    scene : Scene
    trials : int
        Trials per setting (>= 1).
    movers : sequence of int
        Mover counts, one setting each.
    unseen_boxes : int
        Static boxes the map lacks, per trial.
    seed : int
        Trial ``i`` of setting ``k`` draws from ``SeedSequence([seed, k, i])``.
    progress : ProgressHook, optional
    edges : str, optional
        What movers do at the scene's edge ("leave" or "reflect"; default the scene's own).
    mover_speed : str, optional
        "walking" (every mover at walking speed, the issue's setting) or "kind" (vehicles at their
        own, faster speed); default the scene's ``movers.speed``.
    workers : int
        Processes (forked) that run the trials; the results do not depend on it (every trial
        has its own seed). The timings do: the workers share the machine's cores.

    Returns
    -------
    dict
        The issue's schema: ``settings`` (per mover count: ``movers``, ``trials``,
        ``collision_free_rate``, ``static_collisions``, ``reached_rate`` and ``baseline`` with the
        same fields, plus ``mover_collisions`` and ``statuses``) and ``replanning`` (``speedup`` =
        median A* time over median D* Lite time, ``incremental_median_s``, ``astar_median_s``,
        ``repairs``, ``cost_mismatches``), plus ``cycle`` (the reactive control cycle's median
        and 95th-percentile wall time and the rate they give).
    """
    if int(trials) < 1:
        raise InputError(f"trials: expected an integer >= 1, got {trials}")
    counts = [int(k) for k in movers]
    if not counts or min(counts) < 0:
        raise InputError(f"movers: expected counts >= 0, got {list(movers)}")
    if int(unseen_boxes) < 0:
        raise InputError(f"unseen_boxes: expected >= 0, got {unseen_boxes}")
    base = drive_base(scene)
    if mover_speed is not None:
        if mover_speed not in SPEEDS:
            raise InputError(f"mover_speed: expected one of {', '.join(SPEEDS)}, got {mover_speed!r}")
        cfg = base.config
        base = dataclasses.replace(base, config=dataclasses.replace(
            cfg, movers=dataclasses.replace(cfg.movers, speed=mover_speed)))
    reactive_cfg, baseline_cfg = drive_configs(base, compare_astar=True, snapshots=0)
    settings, d_times, a_times, mismatches, cycles = [], [], [], 0, []
    total = len(counts) * int(trials)
    done = 0
    if progress is not None:
        progress(0, total, "trials")
    jobs = [(k, i) for k in counts for i in range(int(trials))]
    results: dict = {}

    def collect(out) -> None:
        nonlocal done
        results[(out[0], out[1])] = out[2:]
        done += 1
        if progress is not None:
            progress(done, total, "trials")

    ctx = (base, reactive_cfg, baseline_cfg, int(unseen_boxes), int(seed), edges)
    if int(workers) > 1 and len(jobs) > 1:
        import multiprocessing as mp

        global _CTX
        _CTX = ctx  # inherited by the forked workers
        with mp.get_context("fork").Pool(int(workers)) as pool:
            for out in pool.imap_unordered(_trial_job, jobs, chunksize=1):
                collect(out)
        _CTX = None
    else:
        for job in jobs:
            collect(_trial(ctx, *job))
    for k in counts:
        ours = [results[(k, i)][0] for i in range(int(trials))]
        theirs = [results[(k, i)][1] for i in range(int(trials))]
        for r in ours:
            for dstar_s, astar_s, same in r.replans:
                d_times.append(dstar_s)
                a_times.append(astar_s)
                mismatches += 0 if same else 1
            cycles.extend(r.cycle_s)
        row = {"movers": k, **_rates(ours), "unseen_boxes": int(unseen_boxes), "baseline": _rates(theirs),
               "trial_log": [{"trial": i, "status": r.status.value, "reason": r.reason, "time_s": float(r.t_s[-1]),
                              "collision": r.collision, "goal_distance_m": r.goal_distance_m,
                              "standing_fraction": r.standing_fraction} for i, r in enumerate(ours)]}
        row["baseline"]["movers"] = k
        settings.append(row)
    d_med = float(np.median(d_times)) if d_times else float("nan")
    a_med = float(np.median(a_times)) if a_times else float("nan")
    cyc = np.asarray(cycles)
    return {
        "scene": scene.name,
        "drive_grid": {"shape": list(base.world.grid.shape), "resolution_m": base.world.grid.resolution_m},
        "speed_m_s": base.speed_m_s,
        "scale": base.world.scale,
        "planning_map": "the scene's true terrain map, coarsened to the drive grid (no survey per trial)",
        "seed": int(seed),
        "workers": int(workers),
        "mover_edges": edges or scene.config.movers.edges,
        "mover_speed": base.config.movers.speed,
        # Movers that leave are replaced at the edge (sim.movers.movers_for_path, respawn=True).
        "mover_respawn": (edges or scene.config.movers.edges) == "leave",
        "settings": settings,
        "replanning": {"speedup": a_med / d_med if d_times else float("nan"), "incremental_median_s": d_med,
                       "astar_median_s": a_med, "repairs": len(d_times), "cost_mismatches": mismatches,
                       "ratio_median": float(np.median(np.asarray(a_times) / np.asarray(d_times))) if d_times else
                       float("nan")},
        "cycle": {"median_s": float(np.median(cyc)) if cyc.size else float("nan"),
                  "p95_s": float(np.percentile(cyc, 95)) if cyc.size else float("nan"),
                  "median_hz": float(1.0 / np.median(cyc)) if cyc.size else float("nan"),
                  "cycles": int(cyc.size)},
    }


def dynamic_markdown(doc: dict) -> str:
    """A readable table of :func:`bench_dynamic`'s result."""
    rp, cy = doc["replanning"], doc["cycle"]
    speed = {"walking": "every mover at walking speed (the issue's setting)",
             "kind": "each kind at its own speed (vehicles faster than walking: a stress setting)"}
    lines = [f"# Dynamic drive on `{doc['scene']}` ({doc['settings'][0]['trials']} trials per setting, "
             f"{doc['settings'][0]['unseen_boxes']} unseen boxes, seed {doc['seed']})", "",
             f"Movers: {speed.get(doc.get('mover_speed', 'kind'), doc.get('mover_speed'))}.", "",
             f"Drive grid {doc['drive_grid']['shape'][0]} x {doc['drive_grid']['shape'][1]} at "
             f"{doc['drive_grid']['resolution_m']:.4f} m; cruise {doc['speed_m_s']} m/s; scale {doc['scale']:.3f}; "
             f"planning map: {doc['planning_map']}.", "",
             "| movers | collision-free | static coll. | mover coll. | reached | blocked | timed out | "
             "baseline collision-free | baseline static coll. | baseline reached |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in doc["settings"]:
        b = s["baseline"]
        lines.append(f"| {s['movers']} | {100 * s['collision_free_rate']:.0f} % | {s['static_collisions']} | "
                     f"{s['mover_collisions']} | {100 * s['reached_rate']:.0f} % | {s['statuses']['blocked']} | "
                     f"{s['statuses']['timed_out']} | {100 * b['collision_free_rate']:.0f} % | "
                     f"{b['static_collisions']} | {100 * b['reached_rate']:.0f} % |")
    lines += ["", "Collisions of the reactive drive, split (each one counts above; a mover never avoids the UGV):", "",
              "| movers | mover coll. | UGV standing | from behind | mover faster than UGV | not reported from above | "
              "static coll. | on an unseen box |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in doc["settings"]:
        lines.append(f"| {s['movers']} | {s['mover_collisions']} | {s.get('mover_collisions_ugv_stopped', 0)} | "
                     f"{s.get('mover_collisions_from_behind', 0)} | {s.get('mover_collisions_faster_mover', 0)} | "
                     f"{s.get('mover_collisions_unreported', 0)} | {s['static_collisions']} | "
                     f"{s.get('static_collisions_unseen_box', 0)} |")
    waits = []
    for s in doc["settings"]:
        to = [e for e in s.get("trial_log", []) if e["status"] == "timed_out" and "goal_distance_m" in e]
        if to:
            waits.append(f"{s['movers']} movers: {len(to)} timed out, median {np.median([e['goal_distance_m'] for e in to]):.2f} m "
                         f"from the goal at the end, standing (slower than 10 % of cruise) a median "
                         f"{100 * np.median([e['standing_fraction'] for e in to]):.0f} % of the time")
    if waits:
        lines += ["", "Where the timed-out drives were (the reactive drive; time limit 3 x the path at cruise + 20 s): "
                  + "; ".join(waits) + "."]
    lines += ["", f"Replanning: {rp['repairs']} repairs; D* Lite median {1e3 * rp['incremental_median_s']:.3f} ms, "
              f"A* from scratch on the same map median {1e3 * rp['astar_median_s']:.3f} ms: speedup "
              f"{rp['speedup']:.1f}x (median of per-repair ratios {rp['ratio_median']:.1f}x); "
              f"cost mismatches {rp['cost_mismatches']}.", "",
              f"Reactive control cycle (depth frame, costmap, repair, DWA/tracker): median "
              f"{1e3 * cy['median_s']:.1f} ms ({cy['median_hz']:.0f} Hz), 95th percentile {1e3 * cy['p95_s']:.1f} ms, "
              f"{cy['cycles']} cycles.", ""]
    return "\n".join(lines)


def run_bench_dynamic(scene_name: str, trials: int, movers, json_out, md_out=None, seed: int = 0,
                      unseen_boxes: int = DEFAULT_UNSEEN_BOXES, progress: ProgressHook | None = None,
                      mover_speed: str | None = None) -> dict:
    """Load a built-in scene, run :func:`bench_dynamic`, write the JSON (and Markdown) atomically."""
    from heteronav.io.atomic import ensure_writable_file, write_json, write_text
    from heteronav.sim import load_scene

    ensure_writable_file(json_out, "--json")
    if md_out is not None:
        ensure_writable_file(md_out, "--md")
    if int(trials) < 1:
        raise InputError(f"--trials: expected an integer >= 1, got {trials}")
    scene = load_scene(scene_name)
    if mover_speed is not None and mover_speed not in SPEEDS:
        raise InputError(f"--mover-speed: expected one of {', '.join(SPEEDS)}, got {mover_speed!r}")
    doc = bench_dynamic(scene, trials, movers, unseen_boxes, seed, progress, mover_speed=mover_speed)
    write_json(json_out, doc)
    if md_out is not None:
        write_text(md_out, dynamic_markdown(doc))
    return doc


def mission_world(scene, terrain, n_movers: int, n_boxes: int, speed_m_s: float, rng=None, goal_xy=None,
                  goal_radius_m: float | None = None) -> tuple[DriveWorld, DriveBase]:
    """The drive world of a mission: the scene's truth on the drive grid, with the UAV's map taken
    from the mission's *estimated* terrain map (nearest cell; hazard or unknown is blocked), the
    UGV's footprint disc and the goal circle free on it as in the mission's planning map.

    Parameters
    ----------
    scene : Scene
    terrain : TerrainMap or None
        The estimated map; None keeps the scene's true map.
    n_movers, n_boxes : int
    speed_m_s : float
    rng : numpy.random.Generator or int, optional
    goal_xy, goal_radius_m : optional
        The goal the UGV drives to, as the mission detected it [m]; default the scene's own.

    Returns
    -------
    world, base : DriveWorld, DriveBase
    """
    base = drive_base(scene, speed_m_s)
    w = base.world
    if goal_xy is not None:
        w = dataclasses.replace(w, goal_xy=np.asarray(goal_xy, float),
                                goal_radius_m=float(goal_radius_m if goal_radius_m is not None else w.goal_radius_m))
        base = dataclasses.replace(base, world=w)
    if terrain is not None:
        g = w.grid
        X, Y = g.xy_mesh()
        rc = terrain.grid.world_to_index(np.stack([X.reshape(-1), Y.reshape(-1)], 1))
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < terrain.grid.rows) & (rc[:, 1] >= 0) & (rc[:, 1] < terrain.grid.cols)
        r = np.clip(rc[:, 0], 0, terrain.grid.rows - 1)
        c = np.clip(rc[:, 1], 0, terrain.grid.cols - 1)
        blocked = (np.asarray(terrain.blocked)[r, c] | ~inside).reshape(g.shape)
        ground = np.where(inside, np.asarray(terrain.elevation, float)[r, c], np.nan).reshape(g.shape)
        rad = w.robot_radius_m + 2 * g.resolution_m
        blocked &= np.hypot(X - w.start_pose[0], Y - w.start_pose[1]) > rad
        blocked &= np.hypot(X - w.goal_xy[0], Y - w.goal_xy[1]) > w.goal_radius_m
        ground = np.where(np.isfinite(ground), ground, w.map_ground_m)
        w = dataclasses.replace(w, map_blocked=blocked, map_ground_m=ground, map_cost=None)
        base = dataclasses.replace(base, world=w)
    return trial_world(base, n_movers, n_boxes, rng), base
