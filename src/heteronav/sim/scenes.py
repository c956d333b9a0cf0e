"""Built-in scenes: ``scene1``-``scene3`` (outdoor-like, thesis-sized top views), ``lab``, ``field``,
``field4`` (the field over 4x the area) and ``random`` (lab scale, layout and counts from the seed)."""

from __future__ import annotations

import dataclasses

import numpy as np

from heteronav.errors import InputError
from heteronav.mapping.terrain import HazardRules
from heteronav.sim.config import CameraSpec, SceneConfig, SurveySpec, TelemetryNoise, UGVSpec

DEFAULT_SCENE = "lab"

#: Lab: 2.5 m x 2.5 m on a 1500 x 1500 grid (1.67 mm/cell), flown at 1.75 m.
LAB = SceneConfig(name="lab", seed=11)

_OUTDOOR_UGV = UGVSpec(length_m=0.55, width_m=0.42, height_m=0.25, marker_id=7, marker_size_m=0.30,
                       wheel_radius_m=0.08, track_width_m=0.36)
_OUTDOOR_HAZARD = HazardRules(max_slope_deg=20.0, max_step_m=0.10, step_window_m=0.12, slope_window_m=0.06,
                              pit_depth_m=0.10)


def _outdoor(name: str, seed: int, cols: int, rows: int, **kw) -> SceneConfig:
    """Outdoor-like scenes at 2 cm/cell, sized like the thesis's top views (cols x rows pixels)."""
    res = 0.02
    base = dict(
        name=name, seed=seed, width_m=cols * res, height_m=rows * res, resolution_m=res, texture_scale_m=0.025,
        undulation_m=0.06, undulation_wavelength_m=6.0,
        n_hills=2, hill_height_m=(0.35, 0.6), hill_radius_m=(0.6, 0.9),
        n_pits=2, pit_depth_m=(0.3, 0.5), pit_radius_m=(0.5, 0.8),
        n_boxes=4, box_size_m=(0.6, 1.2), box_height_m=(0.4, 1.0),
        n_walls=1, wall_length_m=(2.0, 3.5), wall_thickness_m=0.2, wall_height_m=1.0,
        goal_radius_m=0.4, min_start_goal_m=9.0, clearance_m=0.9, ugv=_OUTDOOR_UGV,
        camera=CameraSpec(hfov_deg=60.0),
        survey=SurveySpec(altitude_m=9.0, overlap=0.7, side_overlap=0.6, baseline_m=0.3, speed_m_s=2.0),
        noise=TelemetryNoise(gps_sigma_m=0.3, altitude_sigma_m=0.1, attitude_sigma_deg=0.5),
        hazard=_OUTDOOR_HAZARD,
    )
    base.update(kw)
    return SceneConfig(**base)


SCENE1 = _outdoor("scene1", 101, 759, 763)
SCENE2 = _outdoor("scene2", 202, 808, 814, n_boxes=5, n_hills=3)
SCENE3 = _outdoor("scene3", 303, 808, 814, n_pits=3, n_walls=2)

#: Field: about 95 m x 95 m (9025 m^2) at 5 cm/cell, flown at 10 m.
FIELD = SceneConfig(
    name="field", seed=404, width_m=95.0, height_m=95.0, resolution_m=0.05, texture_scale_m=0.08,
    undulation_m=0.3, undulation_wavelength_m=30.0,
    n_hills=5, hill_height_m=(0.8, 1.5), hill_radius_m=(2.0, 3.5),
    n_pits=5, pit_depth_m=(0.6, 1.2), pit_radius_m=(1.5, 3.0),
    n_boxes=10, box_size_m=(1.0, 3.0), box_height_m=(0.8, 2.5),
    n_walls=4, wall_length_m=(5.0, 12.0), wall_thickness_m=0.4, wall_height_m=2.0,
    goal_radius_m=1.0, min_start_goal_m=50.0, clearance_m=2.0,
    ugv=UGVSpec(length_m=0.9, width_m=0.65, height_m=0.4, marker_id=7, marker_size_m=0.48, wheel_radius_m=0.13,
                track_width_m=0.55),
    camera=CameraSpec(hfov_deg=70.0),
    survey=SurveySpec(altitude_m=10.0, overlap=0.6, side_overlap=0.5, baseline_m=0.5, speed_m_s=5.0),
    noise=TelemetryNoise(gps_sigma_m=0.5, altitude_sigma_m=0.2, attitude_sigma_deg=0.5),
    hazard=HazardRules(max_slope_deg=20.0, max_step_m=0.15, step_window_m=0.3, slope_window_m=0.15, pit_depth_m=0.15),
)



def area_scaled(cfg: SceneConfig, factor: int, name: str) -> SceneConfig:
    """``cfg`` over ``factor`` times its area: each side times sqrt(factor), ``factor`` times its
    hills, pits, boxes and walls (the same sizes, so the same hazard density), the start-goal distance
    times sqrt(factor); the same camera, flight height, overlaps, noise and hazard rules."""
    k = float(np.sqrt(factor))
    return dataclasses.replace(
        cfg, name=name, width_m=cfg.width_m * k, height_m=cfg.height_m * k,
        n_hills=cfg.n_hills * factor, n_pits=cfg.n_pits * factor, n_boxes=cfg.n_boxes * factor,
        n_walls=cfg.n_walls * factor, min_start_goal_m=cfg.min_start_goal_m * k)


#: Field x 4: 190 m x 190 m (36,100 m^2), the field's terrain, hazards, camera and overlaps over 4x
#: the area (4x the shots: 1152); issue 15's scaling benchmark.
FIELD4 = area_scaled(FIELD, 4, "field4")

#: Albedo supersampling per scene (outdoor grids are coarser than their camera's ground sampling).
TEXTURE_SUPERSAMPLE = {"field": 2, "field4": 2, "scene1": 2, "scene2": 2, "scene3": 2}

BUILTIN_SCENES: dict[str, SceneConfig] = {
    "scene1": SCENE1, "scene2": SCENE2, "scene3": SCENE3, "lab": LAB, "field": FIELD,
    "field4": FIELD4,
    "random": dataclasses.replace(LAB, name="random", seed=0),
}


def scene_config(name: str, seed: int | None = None) -> SceneConfig:
    """The config of a built-in scene, optionally with another seed.

    ``random`` draws its obstacle counts from the seed as well as its layout.

    Raises
    ------
    InputError
        For an unknown name.
    """
    if name not in BUILTIN_SCENES:
        raise InputError(f"scene: unknown scene {name!r}; choose one of {', '.join(BUILTIN_SCENES)}")
    cfg = BUILTIN_SCENES[name]
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=int(seed))
    if name == "random":
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0xC0FFEE]))
        cfg = dataclasses.replace(cfg, n_hills=int(rng.integers(1, 4)), n_pits=int(rng.integers(1, 4)),
                                  n_boxes=int(rng.integers(1, 5)), n_walls=int(rng.integers(0, 3)))
    return cfg


def load_scene(name_or_config: str | SceneConfig = DEFAULT_SCENE, seed: int | None = None, **overrides):
    """Generate a built-in scene by name, or a scene from a :class:`SceneConfig`.

    Parameters
    ----------
    name_or_config : str or SceneConfig
        A name from :data:`BUILTIN_SCENES`, or a config.
    seed : int, optional
        Replaces the config's seed.
    **overrides
        Config fields to replace, nested ones as ``"survey.overlap"`` keys (pass with ``**{...}``),
        e.g. ``texture="uniform"``.

    Returns
    -------
    Scene
    """
    from heteronav.sim.terrain import generate_scene

    if isinstance(name_or_config, SceneConfig):
        cfg = name_or_config if seed is None else dataclasses.replace(name_or_config, seed=int(seed))
    else:
        cfg = scene_config(name_or_config, seed)
    if overrides:
        cfg = cfg.replace(**overrides)
    return generate_scene(cfg, TEXTURE_SUPERSAMPLE.get(cfg.name, 1))
