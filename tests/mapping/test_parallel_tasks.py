"""Per-frame / per-pair tasks: the same products on any executor, equal to the direct calls, and a
failed run leaves no half survey; stitch and terrain give identical outputs with 1 and 2 workers."""

import dataclasses
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.parallel import PoolExecutor, TaskError

EXE = shutil.which("heteronav", path=str(Path(sys.executable).parent)) or "heteronav"
SMALL = {"camera.width_px": 240, "camera.height_px": 180, "survey.overlap": 0.6}


def _timeless(obj):
    """A JSON value without its wall-clock ``seconds`` entries (the only thing allowed to differ)."""
    if isinstance(obj, dict):
        return {k: _timeless(v) for k, v in obj.items() if k != "seconds"}
    if isinstance(obj, list):
        return [_timeless(v) for v in obj]
    return obj


def digest(folder) -> dict:
    """{relative path: sha256}; JSON files are hashed without their timings."""
    root = Path(folder)
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.suffix == ".json":
                data = json.dumps(_timeless(json.loads(data)), sort_keys=True).encode()
            out[p.relative_to(root).as_posix()] = hashlib.sha256(data).hexdigest()
    return out


@pytest.fixture(scope="module")
def scene():
    from heteronav.sim import load_scene

    return load_scene("lab", **SMALL)


@pytest.fixture(scope="module")
def survey(scene, tmp_path_factory):
    from heteronav.sim.survey_tasks import render_survey_folder

    out = tmp_path_factory.mktemp("par_survey")
    res = render_survey_folder(scene, out, max_shots=6)
    assert res.n_shots == 6 and res.n_pairs == 6
    return out


@pytest.mark.slow
def test_survey_rendered_on_two_workers_is_byte_identical(scene, survey, tmp_path):
    from heteronav.sim.survey_tasks import render_survey_folder

    with PoolExecutor(2) as ex:
        render_survey_folder(scene, tmp_path / "w2", executor=ex, max_shots=6)
    a, b = digest(survey), digest(tmp_path / "w2")
    assert a == b
    assert "images/shot_0005.png" in a and "stereo/pair_0005_right.png" in a and "stereo/rig.json" in a
    assert not any(".scene" in k or ".staging" in k for k in a)


def test_rendered_survey_matches_the_renderer_and_reads_back(scene, survey):
    """The folder's pictures are the renderer's own output for the planned poses (noise-free lab)."""
    from heteronav.io.atomic import read_image
    from heteronav.sim.render import render
    from heteronav.sim.survey import plan_survey, scene_camera

    assert scene.config.camera.noise_sigma == 0
    cam = scene_camera(scene)
    shots = plan_survey(scene, cam, scene.config.survey, rng=np.random.default_rng(scene.config.seed))
    direct = render(scene, cam, shots[4].world_from_camera())
    assert np.array_equal(read_image(survey / "images" / "shot_0004.png"), direct.image)
    assert np.array_equal(read_image(survey / "stereo" / "pair_0004_left.png"), direct.image)  # the rig's left view
    d = np.load(survey / "stereo" / "pair_0004_disparity.npy")
    assert np.allclose(d, cam.fx * scene.config.survey.baseline_m / direct.depth_m, equal_nan=True)


def test_a_failing_shot_is_named_and_leaves_no_survey(scene, tmp_path, monkeypatch):
    import heteronav.sim.survey_tasks as st

    real = st.render_shot_task

    def broken(item, **kw):
        if item[0].index == 3:
            raise OSError("disk full")
        return real(item, **kw)

    monkeypatch.setattr(st, "render_shot_task", broken)
    out = tmp_path / "s"
    with pytest.raises(TaskError, match=r"^task shot_0003\.png: OSError: disk full"):
        st.render_survey_folder(scene, out, max_shots=5)
    assert not out.exists() or list(out.rglob("*")) == []  # staging removed, nothing marked complete


def test_render_survey_folder_bad_input(scene, tmp_path):
    from heteronav.sim.survey_tasks import render_survey_folder

    with pytest.raises(InputError, match="^max_shots"):
        render_survey_folder(scene, tmp_path / "a", max_shots=0)
    assert not (tmp_path / "a").exists()


def test_shot_rng_is_the_spawned_child_of_the_noise_seed():
    from heteronav.sim.survey_tasks import shot_rng

    children = np.random.SeedSequence(12345).spawn(6)
    for k in (0, 3, 5):
        assert np.array_equal(shot_rng(12345, k).random(8), np.random.default_rng(children[k]).random(8))
    assert not np.array_equal(shot_rng(12345, 0).random(8), shot_rng(12345, 1).random(8))


@pytest.mark.slow
def test_heteronav_survey_folder_equals_the_pool_rendered_one_with_noise(scene, tmp_path):
    """``write_survey`` (``heteronav survey``, serial) and the pool give the same bytes, sensor noise
    included: a rig survey and a single-camera survey with lens distortion."""
    from heteronav.sim.render import render
    from heteronav.sim.stage import write_survey
    from heteronav.sim.survey import plan_survey, scene_camera
    from heteronav.sim.survey_tasks import render_survey_folder

    noisy = dataclasses.replace(scene, config=scene.config.replace(**{"camera.noise_sigma": 3.0}))
    single = dataclasses.replace(scene, config=scene.config.replace(**{
        "camera.noise_sigma": 3.0, "survey.stereo": "none", "camera.dist": (-0.05, 0.0, 0.0, 0.0, 0.0)}))
    with PoolExecutor(2) as ex:
        for name, sc, n in (("rig", noisy, 4), ("single", single, 3)):
            write_survey(sc, tmp_path / f"{name}_serial", max_shots=n)
            render_survey_folder(sc, tmp_path / f"{name}_pool", executor=ex, max_shots=n)
            a, b = digest(tmp_path / f"{name}_serial"), digest(tmp_path / f"{name}_pool")
            assert a == b and "images/shot_0002.png" in a
    # the noise is there: the shot differs from the noise-free render of its true pose
    from heteronav.io.atomic import read_image

    cam = scene_camera(noisy)
    shots = plan_survey(noisy, cam, noisy.config.survey, rng=np.random.default_rng(noisy.config.seed))
    clean = render(noisy, cam, shots[1].world_from_camera()).image.astype(int)
    diff = read_image(tmp_path / "rig_serial" / "images" / "shot_0001.png").astype(int) - clean
    assert 1.5 < diff.std() < 4.5


def test_pair_disparity_task_equals_the_stereo_module(survey, tmp_path):
    from heteronav.io.atomic import read_image
    from heteronav.mapping.parallel_tasks import pair_disparity_task
    from heteronav.perception.stereo import disparity

    left, right = survey / "stereo" / "pair_0002_left.png", survey / "stereo" / "pair_0002_right.png"
    item = (str(left), str(right), 40, 200.0, 0.1)
    d = pair_disparity_task(item)
    ref = disparity(read_image(left), read_image(right), preset="survey", max_disp=40).disparity_px
    assert d.dtype == np.float32 and np.array_equal(d, ref.astype(np.float32), equal_nan=True)
    assert np.isfinite(d).mean() > 0.5
    # against the simulator's exact disparity: the matcher is right on most pixels
    truth = np.load(survey / "stereo" / "pair_0002_disparity.npy")
    ok = np.isfinite(d) & np.isfinite(truth)
    assert np.median(np.abs(d[ok] - truth[ok])) < 0.5
    from heteronav.mapping.motion_stereo import MATCH_POST  # what the terrain stage passes

    ref_post = disparity(read_image(left), read_image(right), preset="survey", max_disp=40, post=MATCH_POST).disparity_px
    assert np.array_equal(pair_disparity_task(item, post=MATCH_POST), ref_post.astype(np.float32), equal_nan=True)
    path = pair_disparity_task(item, out_dir=str(tmp_path))
    assert Path(path).name == "pair_0002_disparity.npy" and np.array_equal(np.load(path), d, equal_nan=True)


def test_frame_features_task_round_trips_the_detector(survey, tmp_path):
    from heteronav.io.atomic import read_image
    from heteronav.mapping.parallel_tasks import frame_features_task, load_features
    from heteronav.mapping.pair_match import detect_features
    from heteronav.mapping.register_config import RegistrationConfig

    img = survey / "images" / "shot_0001.png"
    res = frame_features_task(str(img), out_dir=str(tmp_path))
    f = load_features(res["features"])
    ref = detect_features(read_image(img), RegistrationConfig())
    assert res["n"] == len(ref.uv) > 50
    assert np.array_equal(f.uv, ref.uv) and np.array_equal(f.desc, ref.desc) and f.binary == ref.binary
    with pytest.raises(InputError, match="^features"):
        load_features(tmp_path / "missing.npz")


def _run(*args):
    res = subprocess.run([EXE, *args], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return res


@pytest.mark.slow
@pytest.mark.parametrize("command", ["stitch", "terrain"])
def test_cli_one_and_two_workers_give_identical_outputs(survey, tmp_path, command):
    outs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        _run(command, str(survey), "--workers", str(w), "--out", str(out))
        outs.append(digest(out))
    assert outs[0] == outs[1] and outs[0]
    assert ("mosaic.png" if command == "stitch" else "terrain.npz") in outs[0]


def test_cli_bad_scheduler_and_workers_are_one_line_errors(survey, tmp_path):
    for args, start in ((["--workers", "0"], "--workers"), (["--scheduler", "not-an-address"], "--scheduler")):
        res = subprocess.run([EXE, "terrain", str(survey), "--out", str(tmp_path / "x"), *args], capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 2 and "Traceback" not in res.stderr
        assert res.stderr.strip().splitlines() == [f"error: {start}" + res.stderr.strip().split(start, 1)[1]]
