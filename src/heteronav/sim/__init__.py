"""The simulated world: seeded terrain and scenes, a ray-casting renderer, survey flights."""

from heteronav.sim.config import CameraSpec, SceneConfig, SurveySpec, TelemetryNoise, UGVSpec, load_config
from heteronav.sim.scene import LABELS, Goal, Obstacle, Scene, SceneTruth, UGVState
from heteronav.sim.scenes import BUILTIN_SCENES, DEFAULT_SCENE, load_scene, scene_config
from heteronav.sim.terrain import flat_scene, generate_scene

__all__ = [
    "BUILTIN_SCENES", "DEFAULT_SCENE", "LABELS", "CameraSpec", "Goal", "Obstacle", "Scene", "SceneConfig",
    "SceneTruth", "SurveySpec", "flat_scene", "generate_scene", "TelemetryNoise", "UGVSpec", "UGVState", "load_config", "load_scene", "scene_config",
]
