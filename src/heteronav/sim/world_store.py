"""The simulated world of a survey, kept in its ``truth/`` folder and mapped back from it.

A mission on a simulated survey folder drives and lands the simulated robots in the scene the survey
was flown over. Generating that scene again from ``truth/scene.json`` costs, on a field-size world,
about 1.9 GB at its peak for an 0.8 GB result (the procedural texture's whole-grid noise fields);
the processing stages hold their own products at the same time. So :func:`write_world` stores the
scene's arrays beside the truth when the survey is written, and :func:`read_world` maps them back
(:func:`heteronav.io.arrays.map_npy`): only the pages the drive and the landing touch (the ground
around the UGV) become resident.

Layout (beside ``truth/elevation.npy`` and ``truth/surface.npy``, which the world shares)::

    truth/world/world.json       format, albedo grid, marker decal, UGV, goal, obstacles, hazard rules
    truth/world/albedo.npy       (Ha, Wa, 3) uint8, the UGV's roof painted in
    truth/world/ground_albedo.npy  (Ha, Wa, 3) uint8, without the UGV
    truth/world/labels.npy       (H, W) uint8
    truth/world/orthophoto.npy   (H, W, 3) uint8
    truth/world/{slope_rad, step_m, roughness_m, cost}.npy  (H, W) float32
    truth/world/{hazard, unknown}.npy                         (H, W) bool

Floats go to JSON as Python writes them (``repr``), so they come back the same; the arrays are
the scene's own bytes. The world read back equals the scene written, array for array.
This is the simulator's side: nothing of the estimation reads it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from heteronav.errors import InputError

#: The folder under ``truth/``.
WORLD_DIR = "world"
#: Version of the layout; a folder of another version is regenerated from its config instead.
WORLD_FORMAT = 1
#: The terrain layers stored under ``world/`` (the elevation is ``truth/elevation.npy``).
_TERRAIN_LAYERS = ("slope_rad", "step_m", "roughness_m", "hazard", "unknown", "cost")


def write_world(scene, truth_dir) -> dict[str, str]:
    """Write ``scene``'s arrays and its small parts to ``truth_dir/world/`` (atomically, file by
    file; the survey's staging folder makes the whole atomic). ``truth_dir`` must also receive
    ``elevation.npy`` and ``surface.npy`` (:func:`heteronav.sim.stage.write_truth`)."""
    from heteronav.io.atomic import write_json, write_npy

    d = Path(truth_dir) / WORLD_DIR
    t = scene.truth
    arrays = {"albedo": scene.albedo, "ground_albedo": scene.ground_albedo, "labels": t.labels,
              "orthophoto": t.orthophoto, **{k: getattr(t.terrain, k) for k in _TERRAIN_LAYERS}}
    for name, arr in arrays.items():
        write_npy(d / f"{name}.npy", np.ascontiguousarray(arr))
    u, g = t.ugv, t.goal
    write_json(d / "world.json", {
        "format": WORLD_FORMAT,
        "albedo_grid": scene.albedo_grid.to_dict(),
        "decal": np.asarray(scene.decal).tolist(),
        "ugv": {"x_m": u.x_m, "y_m": u.y_m, "yaw_rad": u.yaw_rad, "spec": dataclasses.asdict(u.spec)},
        "goal": {"x_m": g.x_m, "y_m": g.y_m, "radius_m": g.radius_m},
        "obstacles": [{"kind": o.kind, "x_m": o.x_m, "y_m": o.y_m, "yaw_rad": o.yaw_rad, "size_m": list(o.size_m),
                       "height_m": o.height_m, "on_line": o.on_line} for o in t.obstacles],
        "rules": dict(vars(t.terrain.rules)),
    })
    return {"world": f"truth/{WORLD_DIR}/"}


def has_world(truth_dir) -> bool:
    """Whether ``truth_dir`` holds a stored world of this layout's version."""
    p = Path(truth_dir) / WORLD_DIR / "world.json"
    if not p.is_file():
        return False
    info = _read_json(p, f"truth/{WORLD_DIR}/world.json")
    return info.get("format") == WORLD_FORMAT


def _read_json(path: Path, label: str) -> dict:
    import json

    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{label}: cannot read {str(path)!r} ({type(exc).__name__}: {exc})") from None
    if not isinstance(info, dict):
        raise InputError(f"{label}: {str(path)!r} is not a JSON object")
    return info


def read_world(truth_dir, config):
    """The scene stored in ``truth_dir`` by :func:`write_world`, its arrays mapped from the files.

    Parameters
    ----------
    truth_dir : path
        A survey's ``truth/`` folder with ``world/`` (see :func:`has_world`).
    config : SceneConfig
        The scene's config (``truth/scene.json``'s ``config``).

    Returns
    -------
    Scene

    Raises
    ------
    InputError
        Naming the file that is missing, damaged or of the wrong shape.
    """
    from heteronav.geometry.grid import GridSpec
    from heteronav.io.arrays import map_npy
    from heteronav.mapping.terrain import HazardRules, TerrainMap
    from heteronav.sim.config import UGVSpec
    from heteronav.sim.scene import Goal, Obstacle, Scene, SceneTruth, UGVState

    t = Path(truth_dir)
    d = t / WORLD_DIR
    label = f"truth/{WORLD_DIR}/world.json"
    info = _read_json(d / "world.json", label)
    try:
        grid = GridSpec.from_dict(_read_json(t / "scene.json", "truth/scene.json")["grid"])
        agrid = GridSpec.from_dict(info["albedo_grid"])
        rows = info["decal"]
        decal = np.array(rows, np.uint8).reshape(len(rows), len(rows[0]) if rows else 0)  # (0, 0): no marker
        u, g = info["ugv"], info["goal"]
        ugv = UGVState(float(u["x_m"]), float(u["y_m"]), float(u["yaw_rad"]), UGVSpec(**u["spec"]))
        goal = Goal(float(g["x_m"]), float(g["y_m"]), float(g["radius_m"]))
        obstacles = tuple(Obstacle(o["kind"], float(o["x_m"]), float(o["y_m"]), float(o["yaw_rad"]),
                                   (float(o["size_m"][0]), float(o["size_m"][1])), float(o["height_m"]),
                                   bool(o["on_line"])) for o in info["obstacles"])
        rules = HazardRules(**info["rules"])
    except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
        raise InputError(f"{label}: damaged ({type(exc).__name__}: {exc})") from None

    def arr(path: Path, name: str, shape, dtype) -> np.ndarray:
        a = map_npy(path, name, max_bytes=1 << 34)
        if a.shape != tuple(shape) or a.dtype != np.dtype(dtype):
            raise InputError(f"{name}: holds {a.shape} {a.dtype}, expected {tuple(shape)} {np.dtype(dtype)} "
                             f"in {str(path)!r}")
        return a

    cells, rgb = grid.shape, (*agrid.shape, 3)
    layers = {k: arr(d / f"{k}.npy", f"truth/{WORLD_DIR}/{k}.npy", cells, bool if k in ("hazard", "unknown") else np.float32)
              for k in _TERRAIN_LAYERS}
    terrain = TerrainMap(grid, arr(t / "elevation.npy", "truth/elevation.npy", cells, np.float32), rules=rules,
                         **layers)
    truth = SceneTruth(terrain, arr(d / "labels.npy", f"truth/{WORLD_DIR}/labels.npy", cells, np.uint8), ugv, goal,
                       arr(d / "orthophoto.npy", f"truth/{WORLD_DIR}/orthophoto.npy", (*cells, 3), np.uint8),
                       obstacles)
    return Scene(config, grid, arr(t / "surface.npy", "truth/surface.npy", cells, np.float32),
                 arr(d / "albedo.npy", f"truth/{WORLD_DIR}/albedo.npy", rgb, np.uint8), agrid, decal, truth,
                 arr(d / "ground_albedo.npy", f"truth/{WORLD_DIR}/ground_albedo.npy", rgb, np.uint8))


__all__ = ["WORLD_DIR", "WORLD_FORMAT", "has_world", "read_world", "write_world"]
