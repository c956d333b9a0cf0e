import json

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_path, write_json


def test_json_is_strict_nan_and_inf_become_null(tmp_path):
    p = write_json(tmp_path / "m.json", {"a": float("nan"), "b": [np.float32(1.5), np.inf], "c": np.arange(2)})
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.5, None], "c": [0, 1]}


def test_a_failed_write_leaves_nothing_and_an_unwritable_place_is_an_input_error(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "out.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot write there"):
        with atomic_path(tmp_path / "file" / "out.txt"):
            pass


def test_atomic_dir_stages_inside_the_target_and_leaves_no_staging_folder(tmp_path):
    from heteronav.io.atomic import atomic_dir

    out = tmp_path / "out"
    with atomic_dir(out, "--out") as stage:
        assert stage.parent == out  # same folder, so same file system: every move is a rename
        (stage / "a.txt").write_text("a")
        (stage / "sub").mkdir()
        (stage / "sub" / "b.txt").write_text("b")
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == ["a.txt", "sub", "sub/b.txt"]


def test_atomic_dir_a_folder_in_the_way_writes_nothing_and_names_the_argument_and_file(tmp_path):
    from heteronav.io.atomic import atomic_dir

    out = tmp_path / "d2"
    (out / "v_depth.npy").mkdir(parents=True)
    with pytest.raises(InputError) as info:
        with atomic_dir(out, "--out") as stage:
            (stage / "v.png").write_bytes(b"png")
            (stage / "v_depth.npy").write_bytes(b"npy")
            (stage / "v_depth.png").write_bytes(b"png")
    msg = str(info.value)
    assert msg.startswith("--out:") and "v_depth.npy" in msg and ".staging" not in msg
    assert sorted(p.name for p in out.iterdir()) == ["v_depth.npy"]  # no partial output, no staging folder


def test_atomic_dir_an_os_error_while_staging_is_an_input_error_naming_the_final_file(tmp_path):
    import errno

    from heteronav.io.atomic import atomic_dir

    out = tmp_path / "o"
    with pytest.raises(InputError) as info:
        with atomic_dir(out, "--out") as stage:
            (stage / "first.txt").write_text("x")
            raise OSError(errno.EXDEV, "Invalid cross-device link", str(stage / "v.npy"))
    msg = str(info.value)
    assert msg.startswith("--out:") and str(out / "v.npy") in msg and ".staging" not in msg
    assert list(out.iterdir()) == []


def test_atomic_dir_an_unwritable_target_is_an_input_error(tmp_path):
    from heteronav.io.atomic import atomic_dir

    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="^--out:"):
        with atomic_dir(tmp_path / "file" / "sub", "--out"):
            pass


def test_telemetry_that_is_not_utf8_is_an_input_error(tmp_path):
    from heteronav.io.telemetry import read_telemetry_csv

    p = tmp_path / "telemetry.csv"
    p.write_bytes(b"image,t_s,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg\ncaf\xe9.png,0,0,0,1,0,0,0\n")
    with pytest.raises(InputError, match="telemetry: telemetry.csv is not UTF-8"):
        read_telemetry_csv(p)
