import numpy as np
import pytest
from scipy import ndimage

from heteronav.errors import InputError
from heteronav.sim import BUILTIN_SCENES, LABELS, load_scene, scene_config


def _line_cells(scene, a, b, n=2000):
    xy = a[None] + np.linspace(0, 1, n)[:, None] * (b - a)[None]
    rc = scene.grid.world_to_index(xy)
    return rc[:, 0], rc[:, 1]


@pytest.mark.parametrize("name", ["lab", "scene1", "scene2", "scene3", "random"])
def test_scene_has_every_hazard_kind_and_one_hill_and_pit_across_the_line(name):
    s = load_scene(name)
    kinds = {o.kind for o in s.truth.obstacles}
    assert {"hill", "pit", "box"} <= kinds
    r, c = _line_cells(s, s.truth.ugv.xy, s.truth.goal.xy)
    labels = s.truth.labels[r, c]
    assert (labels == LABELS["hill"]).any() and (labels == LABELS["pit"]).any()
    # a depth-blind planner following the line would cross true hazards
    assert s.truth.terrain.hazard[r, c].any()
    on_line = [o for o in s.truth.obstacles if o.on_line]
    assert {o.kind for o in on_line} == {"hill", "pit"}
    # and they do not show in the image: hills and pits wear the ground's texture, with the
    # ground's mean colour and the ground's contrast
    lab, ortho = s.truth.labels, s.truth.orthophoto.astype(float)
    ground = ortho[lab == LABELS["ground"]]
    for kind in ("hill", "pit"):
        relief = ortho[lab == LABELS[kind]]
        assert np.abs(relief.mean(axis=0) - ground.mean(axis=0)).max() < 25, kind
        assert np.all(np.abs(relief.std(axis=0) / ground.std(axis=0) - 1) < 0.3), kind


def test_thesis_sized_top_views():
    assert load_scene("scene1").grid.shape == (763, 759)
    assert scene_config("scene2").grid_shape == (814, 808)
    assert scene_config("scene3").grid_shape == (814, 808)
    assert scene_config("lab").grid_shape == (1500, 1500)
    f = scene_config("field")
    assert 8500 <= f.width_m * f.height_m <= 9500
    assert 6 <= f.survey.altitude_m <= 10
    lab = scene_config("lab")
    assert lab.width_m == 2.5 and 1.5 <= lab.survey.altitude_m <= 2.0


def test_same_seed_same_scene_other_seed_other_scene():
    a, b, c = load_scene("random", seed=5), load_scene("random", seed=5), load_scene("random", seed=6)
    assert np.array_equal(a.surface_m, b.surface_m) and np.array_equal(a.albedo, b.albedo)
    assert a.truth.ugv == b.truth.ugv
    assert not np.array_equal(a.surface_m, c.surface_m)


def test_hazard_follows_the_rules(lab_scene):
    t = lab_scene.truth.terrain
    rules = t.rules
    assert np.all(t.hazard[t.slope_rad > np.deg2rad(rules.max_slope_deg)])
    assert np.all(t.hazard[t.step_m > rules.max_step_m])
    # boxes and walls are steps: their cells are hazards
    lab = lab_scene.truth.labels
    assert t.hazard[(lab == LABELS["box"]) | (lab == LABELS["wall"])].all()
    # flat open ground far from any feature is not
    far = ndimage.distance_transform_edt(lab == 0) * lab_scene.grid.resolution_m > 0.3
    assert t.hazard[far].mean() < 0.01
    # deep pit interiors are hazards even where their slope is gentle (the floor)
    for o in lab_scene.truth.obstacles:
        if o.kind == "pit":
            rc = lab_scene.grid.world_to_index(np.array([[o.x_m, o.y_m]]))[0]
            assert t.hazard[rc[0], rc[1]]
            assert t.elevation[rc[0], rc[1]] < -0.05


def test_ugv_is_not_a_hazard_but_is_on_the_surface(lab_scene):
    s = lab_scene
    on_ugv = s.truth.labels == LABELS["ugv"]
    assert on_ugv.any() and not s.truth.terrain.hazard[on_ugv].any()
    assert np.allclose(s.surface_m[on_ugv] - s.truth.terrain.elevation[on_ugv], s.config.ugv.height_m, atol=0.03)


def test_uniform_texture_has_far_fewer_corners():
    import cv2

    grass = load_scene("lab").truth.orthophoto
    uniform = load_scene("lab", texture="uniform").truth.orthophoto
    fast = cv2.FastFeatureDetector_create(threshold=20)
    n_grass = len(fast.detect(cv2.cvtColor(grass, cv2.COLOR_RGB2GRAY)))
    n_uniform = len(fast.detect(cv2.cvtColor(uniform, cv2.COLOR_RGB2GRAY)))
    assert n_grass > 1000
    assert n_uniform < 0.1 * n_grass


def test_unknown_scene_is_an_error():
    with pytest.raises(InputError, match="scene: unknown scene 'moon'"):
        load_scene("moon")


def test_every_builtin_config_is_valid():
    for name in BUILTIN_SCENES:
        cfg = scene_config(name)
        assert cfg.grid_shape[0] > 100


def _smooth_noise_whole(shape, cell_px, rng):
    """Value noise by the formula before the in-place arithmetic (the reference)."""
    import cv2

    h, w = shape
    gh, gw = max(int(np.ceil(h / cell_px)) + 3, 4), max(int(np.ceil(w / cell_px)) + 3, 4)
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(coarse, (int(np.ceil(gw * cell_px)), int(np.ceil(gh * cell_px))), interpolation=cv2.INTER_CUBIC)
    oy = int(rng.integers(0, max(big.shape[0] - h, 0) + 1))
    ox = int(rng.integers(0, max(big.shape[1] - w, 0) + 1))
    out = big[oy: oy + h, ox: ox + w]
    return (out - out.mean()) / (out.std() + 1e-9)


def _fractal_noise_whole(shape, finest_px, coarsest_px, rng, persistence=0.6):
    total = np.zeros(shape, np.float32)
    amp, size = 1.0, float(coarsest_px)
    while size >= finest_px * 0.999:
        total += amp * _smooth_noise_whole(shape, max(size, 1.0), rng)
        amp *= persistence
        size /= 2.0
    return (total - total.mean()) / (total.std() + 1e-9)


def _ground_texture_whole(shape, resolution_m, texture, texture_scale_m, rng):
    """The albedo composed on the whole array at once, with the noise's whole-array arithmetic (the
    formulas before the bands and the in-place noise), as the reference."""
    import cv2

    from heteronav.sim import texture as tex

    finest = max(texture_scale_m / resolution_m, 1.0)
    if texture == "uniform":
        fine = _smooth_noise_whole(shape, max(finest, 1.0), rng)
        return np.clip(tex.GRASS_RGB[None, None, :] * (1.0 + 0.015 * fine)[..., None], 0, 255).astype(np.uint8)
    patches = _fractal_noise_whole(shape, finest * 8, finest * 64, rng)
    soil = np.clip(0.5 + 0.6 * patches, 0.0, 1.0)[..., None]
    dry = np.clip(_fractal_noise_whole(shape, finest * 4, finest * 32, rng) * 0.5, 0.0, 1.0)[..., None]
    base = tex.GRASS_RGB * (1 - soil) + tex.SOIL_RGB * soil
    base = base * (1 - 0.5 * dry) + tex.DRY_RGB * (0.5 * dry)
    detail = _fractal_noise_whole(shape, finest, finest * 8, rng, persistence=0.8)
    speck = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), max(finest * 0.35, 0.5))
    speck /= speck.std() + 1e-9
    return np.clip(base * (1.0 + 0.22 * detail + 0.10 * speck)[..., None], 0, 255).astype(np.uint8)


@pytest.mark.parametrize("texture", ["grass", "uniform"])
def test_ground_texture_by_bands_is_the_whole_array_formula(texture):
    """The albedo is composed per band of rows (memory): the same bytes as on the whole array, over
    several bands and a short last one, and the generator is left in the same state."""
    from heteronav.sim import texture as tex

    shape = (2 * tex.TEXTURE_BAND_ROWS + 37, 53)
    a_rng, b_rng = np.random.default_rng(7), np.random.default_rng(7)
    got = tex.ground_texture(shape, 0.01, texture, 0.03, a_rng)
    want = _ground_texture_whole(shape, 0.01, texture, 0.03, b_rng)
    assert got.shape == shape + (3,) and got.dtype == np.uint8
    np.testing.assert_array_equal(got, want)
    assert a_rng.integers(1 << 62) == b_rng.integers(1 << 62)
