"""The simulated world stored beside a survey's truth and mapped back (heteronav.sim.world_store)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.sim import load_scene
from heteronav.sim.stage import write_truth
from heteronav.sim.world_store import WORLD_DIR, has_world, read_world


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    scene = load_scene("lab", seed=11)
    truth = tmp_path_factory.mktemp("survey") / "truth"
    write_truth(scene, truth)
    return scene, truth


def _arrays(scene) -> dict:
    t = scene.truth
    out = {"surface_m": scene.surface_m, "albedo": scene.albedo, "ground_albedo": scene.ground_albedo,
           "decal": scene.decal, "labels": t.labels, "orthophoto": t.orthophoto}
    for f in dataclasses.fields(t.terrain):
        v = getattr(t.terrain, f.name)
        if isinstance(v, np.ndarray):
            out[f"terrain.{f.name}"] = v
    return out


def test_the_world_read_back_is_the_scene_written_array_for_array(stored):
    scene, truth = stored
    back = read_world(truth, scene.config)
    a, b = _arrays(scene), _arrays(back)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k
    assert back.grid == scene.grid and back.albedo_grid == scene.albedo_grid
    assert back.truth.ugv == scene.truth.ugv and back.truth.goal == scene.truth.goal
    assert back.truth.obstacles == scene.truth.obstacles
    assert back.truth.terrain.rules == scene.truth.terrain.rules
    assert back.roof_z_m == scene.roof_z_m


def test_the_world_is_mapped_and_writing_into_it_leaves_the_files_alone(stored):
    scene, truth = stored
    back = read_world(truth, scene.config)
    assert isinstance(back.albedo.base, np.memmap)
    back.albedo[:] = 0
    again = read_world(truth, scene.config)
    assert np.array_equal(again.albedo, scene.albedo)


def test_a_truth_folder_without_a_world_says_so(tmp_path, stored):
    scene, truth = stored
    assert has_world(truth)
    assert not has_world(tmp_path)


def test_a_damaged_world_is_a_named_error(tmp_path, stored):
    scene, _ = stored
    truth = tmp_path / "truth"
    write_truth(scene, truth)
    (truth / WORLD_DIR / "albedo.npy").write_bytes((truth / WORLD_DIR / "albedo.npy").read_bytes()[:-10])
    with pytest.raises(InputError, match=r"^truth/world/albedo.npy: .* holds \d+ bytes of data"):
        read_world(truth, scene.config)
    np.save(truth / WORLD_DIR / "albedo.npy", np.zeros((3, 3, 3), np.uint8))
    with pytest.raises(InputError, match=r"^truth/world/albedo.npy: holds \(3, 3, 3\)"):
        read_world(truth, scene.config)
    info = json.loads((truth / WORLD_DIR / "world.json").read_text())
    del info["ugv"]
    (truth / WORLD_DIR / "world.json").write_text(json.dumps(info))
    with pytest.raises(InputError, match=r"^truth/world/world.json: damaged"):
        read_world(truth, scene.config)


def test_a_scene_without_a_marker_and_a_decal_out_of_range(tmp_path):
    """A flat scene's empty decal comes back empty; a decal value a byte cannot hold is damage."""
    from heteronav.sim.terrain import flat_scene

    scene = flat_scene()
    truth = tmp_path / "truth"
    write_truth(scene, truth)
    back = read_world(truth, scene.config)
    assert back.decal.shape == (0, 0) and np.array_equal(back.albedo, scene.albedo)
    info = json.loads((truth / WORLD_DIR / "world.json").read_text())
    info["decal"] = [[300]]
    (truth / WORLD_DIR / "world.json").write_text(json.dumps(info))
    with pytest.raises(InputError, match=r"^truth/world/world.json: damaged"):
        read_world(truth, scene.config)
