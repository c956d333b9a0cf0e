import errno
import json
import os
import subprocess
import sys
import textwrap
import zlib

import cv2
import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.io import atomic
from heteronav.io.atomic import (MARKER, STAGING_TAG, atomic_dir, atomic_files, atomic_path, clean_leftovers,
                                 ensure_output_dir, ensure_writable_file, overwrite, published, read_image,
                                 reset_journal, write_image, write_json, write_npy, write_text)


def _tree(p):
    return sorted(q.relative_to(p).as_posix() for q in p.rglob("*"))


def _leftovers(folder):
    return [q.name for q in folder.iterdir() if STAGING_TAG in q.name or ".heteronav-tmp." in q.name]


def _dead_pid():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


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


def test_writers_round_trip_and_leave_no_temporary_file(tmp_path):
    img = (np.arange(48, dtype=np.uint8).reshape(4, 4, 3) * 5)
    write_image(tmp_path / "a.png", img)
    assert np.array_equal(read_image(tmp_path / "a.png"), img)
    arr = np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4)
    write_npy(tmp_path / "a.npy", arr)
    assert np.array_equal(np.load(tmp_path / "a.npy"), arr)
    write_text(tmp_path / "a.txt", "")  # an empty text is a legitimate output
    assert (tmp_path / "a.txt").read_text() == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy", "a.png", "a.txt"]


def test_atomic_dir_stages_in_a_sibling_on_the_same_file_system_and_publishes_with_a_marker(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out, "--out") as stage:
        assert stage.parent.parent == tmp_path and STAGING_TAG in stage.parent.name
        assert os.stat(stage).st_dev == os.stat(tmp_path).st_dev  # so publishing is a rename
        assert not out.exists()  # nothing appears before the end
        (stage / "a.txt").write_text("a")
        (stage / "sub").mkdir()
        write_text(stage / "sub" / "b.txt", "b")
    assert _tree(out) == [MARKER, "a.txt", "sub", "sub/b.txt"]
    assert _leftovers(tmp_path) == []
    assert oct(os.stat(out).st_mode & 0o777) == oct(0o777 & ~atomic._umask())  # not mkdtemp's 0700


def test_a_rerun_replaces_the_previous_output_as_a_whole(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as stage:
        write_text(stage / "path.plan", "old plan")
        write_text(stage / "metrics.json", "{}")
    with atomic_dir(out) as stage:
        write_text(stage / "metrics.json", '{"path": null}')
    assert _tree(out) == [MARKER, "metrics.json"]  # no stale path.plan beside the new metrics
    assert (out / "metrics.json").read_text() == '{"path": null}'


def test_the_two_rename_fallback_replaces_too(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_exchange", None)
    out = tmp_path / "out"
    for text in ("one", "two"):
        with atomic_dir(out) as stage:
            write_text(stage / f"{text}.txt", text)
    assert _tree(out) == [MARKER, "two.txt"] and _leftovers(tmp_path) == []


def test_a_foreign_folder_is_refused_unless_forced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    for check in (lambda: ensure_output_dir(out, "--out"), lambda: atomic_dir(out, "--out").__enter__()):
        with pytest.raises(InputError) as info:
            check()
        msg = str(info.value)
        assert msg.startswith("--out:") and "not an earlier heteronav output" in msg and "--force" in msg
    assert _tree(out) == ["thesis.tex"] and _leftovers(tmp_path) == []
    with pytest.raises(InputError, match="force=True"):  # a library caller is told of the argument
        ensure_output_dir(out, "out_dir")
    with overwrite(True):
        ensure_output_dir(out, "--out")
        with atomic_dir(out, "--out") as stage:
            write_text(stage / "a.txt", "a")
    assert _tree(out) == [MARKER, "a.txt"]


def test_an_empty_folder_is_used_and_the_working_folder_never_replaced(tmp_path, monkeypatch):
    (tmp_path / "empty").mkdir()
    with atomic_dir(tmp_path / "empty") as stage:
        write_text(stage / "a.txt", "a")
    assert _tree(tmp_path / "empty") == [MARKER, "a.txt"]
    monkeypatch.chdir(tmp_path / "empty")
    with pytest.raises(InputError, match="working, home or root"):
        with atomic_dir(".", "--out", force=True):
            pass
    assert _tree(tmp_path / "empty") == [MARKER, "a.txt"]


def test_an_error_while_staging_leaves_the_previous_output_untouched(tmp_path):
    out = tmp_path / "o"
    with atomic_dir(out) as stage:
        write_text(stage / "keep.txt", "previous")
    with pytest.raises(InputError) as info:
        with atomic_dir(out, "--out") as stage:
            write_text(stage / "first.txt", "x")
            raise OSError(errno.EXDEV, "Invalid cross-device link", str(stage / "v.npy"))
    msg = str(info.value)
    assert msg.startswith("--out:") and str(out.absolute() / "v.npy") in msg and STAGING_TAG not in msg
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(out) as stage:
            write_text(stage / "x.txt", "x")
            raise KeyboardInterrupt
    assert _tree(out) == [MARKER, "keep.txt"] and _leftovers(tmp_path) == []


@pytest.mark.parametrize("special", ["fifo", "device"])
def test_a_fifo_or_device_is_a_named_error_and_never_replaced(tmp_path, special):
    if special == "fifo":
        target = tmp_path / "pipe"
        os.mkfifo(target)
    else:
        target = atomic.Path("/dev/null")
    for call in (lambda: ensure_writable_file(target, "--out"), lambda: write_text(target, "x"),
                 lambda: ensure_output_dir(target, "--out"), lambda: atomic_dir(target, "--out").__enter__()):
        with pytest.raises(InputError) as info:
            call()
        assert ("FIFO" in str(info.value)) if special == "fifo" else ("device" in str(info.value))
    assert os.stat(target).st_mode == os.stat(target).st_mode  # still there
    if special == "fifo":
        import stat
        assert stat.S_ISFIFO(os.stat(target).st_mode) and _leftovers(tmp_path) == []


def _full_disk(monkeypatch, after=0):
    calls = {"n": 0}
    real = atomic._os_write

    def write(fd, data):
        calls["n"] += 1
        if calls["n"] > after:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(atomic, "_os_write", write)


@pytest.mark.parametrize("writer", ["image", "npy", "json"])
def test_a_full_disk_is_a_one_line_error_naming_the_target_not_the_staging_file(tmp_path, monkeypatch, writer):
    write = {"image": lambda p: write_image(p, np.zeros((8, 8, 3), np.uint8)),
             "npy": lambda p: write_npy(p, np.zeros((64, 64))), "json": lambda p: write_json(p, {"a": 1})}[writer]
    _full_disk(monkeypatch)
    target = tmp_path / f"overlay.{ {'image': 'png', 'npy': 'npy', 'json': 'json'}[writer]}"
    with pytest.raises(InputError) as info:
        write(target)
    msg = str(info.value)
    assert msg.startswith(str(target)) and "No space left" in msg and "\n" not in msg and "heteronav-tmp" not in msg
    assert list(tmp_path.iterdir()) == []  # no file, no empty file, no temporary file
    out = tmp_path / "out"
    with pytest.raises(InputError) as info:
        with atomic_dir(out, "--out") as stage:
            write(stage / target.name)
    msg = str(info.value)
    assert str(out.absolute() / target.name) in msg and STAGING_TAG not in msg
    assert list(tmp_path.iterdir()) == []


def test_a_write_that_reports_success_without_reaching_the_disk_is_caught(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_os_write", lambda fd, data: len(data))  # "success", nothing written
    with pytest.raises(InputError, match="0 of .* bytes reached the disk"):
        write_image(tmp_path / "overlay.png", np.zeros((8, 8), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_a_short_write_is_retried_until_complete(tmp_path, monkeypatch):
    real = atomic._os_write
    monkeypatch.setattr(atomic, "_os_write", lambda fd, data: real(fd, bytes(data[:7])))
    arr = np.arange(1000.0)
    write_npy(tmp_path / "a.npy", arr)
    assert np.array_equal(np.load(tmp_path / "a.npy"), arr)


def test_a_killed_runs_leftovers_are_removed_by_the_next_run_and_a_live_ones_kept(tmp_path):
    dead, alive = _dead_pid(), os.getppid()
    host = atomic.socket.gethostname()
    for pid in (dead, alive):
        w = tmp_path / f".out{STAGING_TAG}{pid}.abc"
        (w / "out").mkdir(parents=True)
        (w / "owner.json").write_text(json.dumps({"pid": pid, "host": host, "target": str(tmp_path / "out")}))
    (tmp_path / f".a.png.heteronav-tmp.{dead}.xyz.tmp.png").write_bytes(b"half")
    # a two-rename run killed between its renames: the previous output is put back
    w = tmp_path / f".prev{STAGING_TAG}{dead}.def"
    (w / "old").mkdir(parents=True)
    (w / "old" / "keep.txt").write_text("previous")
    (w / "owner.json").write_text(json.dumps({"pid": dead, "host": host, "target": str(tmp_path / "prev")}))
    (tmp_path / "unrelated.heteronav-staging.txt").write_text("not ours: no owner file")
    removed = clean_leftovers(tmp_path)
    assert len(removed) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [f".out{STAGING_TAG}{alive}.abc", "prev", "unrelated.heteronav-staging.txt"])
    assert (tmp_path / "prev" / "keep.txt").read_text() == "previous"


_CHILD = textwrap.dedent("""
    import signal, sys, time
    # a shell's background job inherits SIGINT ignored (POSIX): Python's own handler, as in a terminal
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from heteronav.io.atomic import atomic_dir, write_text
    with atomic_dir(sys.argv[1], "--out") as stage:
        write_text(stage / "a.txt", "new")
        print("ready", flush=True)
        time.sleep(30)
""")


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_a_signal_during_staging_leaves_the_previous_output_and_no_leftover_after_the_next_run(tmp_path, how):
    import signal

    out = tmp_path / "out"
    with atomic_dir(out) as stage:
        write_text(stage / "old.txt", "previous")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(out)], stdout=subprocess.PIPE, env=env)
    assert proc.stdout.readline().strip() == b"ready"
    proc.send_signal(getattr(signal, how))
    proc.wait(timeout=20)
    assert _tree(out) == [MARKER, "old.txt"]
    if how != "SIGKILL":
        assert _leftovers(tmp_path) == []  # cleaned up by the run itself
    else:
        assert len(_leftovers(tmp_path)) == 1  # nothing can run on SIGKILL ...
        with atomic_dir(out) as stage:  # ... the next run removes it
            write_text(stage / "new.txt", "n")
        assert _leftovers(tmp_path) == [] and _tree(out) == [MARKER, "new.txt"]


def test_atomic_files_moves_all_or_nothing_and_journals(tmp_path):
    out = tmp_path / "d2"
    (out / "v_depth.npy").mkdir(parents=True)
    (out / "user.txt").write_text("mine")
    with pytest.raises(InputError) as info:
        with atomic_files(out, "--out") as stage:
            write_image(stage / "v.png", np.zeros((2, 2), np.uint8))
            write_npy(stage / "v_depth.npy", np.zeros(2))
    msg = str(info.value)
    assert msg.startswith("--out:") and "v_depth.npy" in msg and STAGING_TAG not in msg
    assert sorted(p.name for p in out.iterdir()) == ["user.txt", "v_depth.npy"]
    reset_journal()
    with atomic_files(out, "--out") as stage:
        write_text(stage / "a.txt", "a")
        write_text(stage / "b.txt", "b")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt", "user.txt", "v_depth.npy"]
    assert published() == [str(out / "a.txt"), str(out / "b.txt")]


def _png_header(width, height):
    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    chunk = b"IHDR" + ihdr
    return (b"\x89PNG\r\n\x1a\n" + len(ihdr).to_bytes(4, "big") + chunk
            + zlib.crc32(chunk).to_bytes(4, "big") + b"\0\0\0\0IEND" + zlib.crc32(b"IEND").to_bytes(4, "big"))


def test_read_image_checks_the_pixel_count_from_the_header_before_decoding(tmp_path, monkeypatch):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png_header(30000, 30000))
    monkeypatch.setattr(cv2, "imread", lambda *a: pytest.fail("decoded despite the header"))
    with pytest.raises(InputError, match=r"^map: .*30000 x 30000 px, over the limit of 100000000 pixels"):
        read_image(bomb, "map")
    monkeypatch.undo()
    small = write_image(tmp_path / "s.png", np.zeros((5, 4), np.uint8))
    with pytest.raises(InputError, match="5 px, over the limit of 19"):
        read_image(small, "map", max_pixels=19)
    assert read_image(small, "map", grey=True, max_pixels=20).shape == (5, 4)


def test_a_symlinked_out_replaces_the_folder_it_points_to_and_keeps_the_link(tmp_path):
    real = tmp_path / "real"
    with atomic_dir(real) as stage:
        write_text(stage / "one.txt", "1")
    link = tmp_path / "link"
    link.symlink_to(real)
    with atomic_dir(link) as stage:
        write_text(stage / "two.txt", "2")
    assert link.is_symlink() and _tree(real) == [MARKER, "two.txt"] and _tree(link) == [MARKER, "two.txt"]


def test_an_interrupt_message_lists_what_was_completed(tmp_path):
    import typer
    from typer.testing import CliRunner

    from heteronav.cli._ui import cli_errors

    app = typer.Typer()

    @app.command()
    @cli_errors
    def cmd() -> None:
        write_text(tmp_path / "a.json", "{}")
        raise KeyboardInterrupt

    res = CliRunner().invoke(app, [])
    assert res.exit_code == 130
    assert res.output.strip() == f"error: interrupted; completed before the interrupt: {tmp_path / 'a.json'}; nothing else was written"


def test_an_error_in_a_nested_output_names_the_public_path(tmp_path, monkeypatch):
    _full_disk(monkeypatch)
    out = tmp_path / "mission"
    with pytest.raises(InputError) as info:
        with atomic_dir(out, "--out") as stage:
            with atomic_dir(stage / "survey", "--out") as inner:
                write_text(inner / "telemetry.csv", "x")
    msg = str(info.value)
    assert str(out.absolute() / "survey" / "telemetry.csv") in msg and STAGING_TAG not in msg
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- fsync is opt-in (issue 16: speed)

def _count_fsyncs(monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    return calls


@pytest.mark.parametrize("env, expected", [(None, False), ("0", False), ("1", True), ("yes", True)])
def test_fsync_is_off_by_default_and_on_with_heteronav_fsync(tmp_path, monkeypatch, env, expected):
    if env is None:
        monkeypatch.delenv("HETERONAV_FSYNC", raising=False)
    else:
        monkeypatch.setenv("HETERONAV_FSYNC", env)
    calls = _count_fsyncs(monkeypatch)
    write_json(tmp_path / "a.json", {"a": 1})
    assert bool(calls) is expected
    with atomic_path(tmp_path / "b.bin") as tmp:
        tmp.write_bytes(b"b")
    with atomic_dir(tmp_path / "d", "--out") as stage:
        write_text(stage / "sub" / "c.txt", "c")
    # on: a.json and its folder, b.bin and its folder, d's 2 files (c.txt, the marker), 2 folders, its parent
    assert len(calls) >= 9 if expected else calls == []
    assert json.loads((tmp_path / "a.json").read_text()) == {"a": 1} and (tmp_path / "b.bin").read_bytes() == b"b"
    assert (tmp_path / "d" / "sub" / "c.txt").read_text() == "c"
    assert _leftovers(tmp_path) == []


def test_fsync_argument_overrides_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("HETERONAV_FSYNC", "1")
    calls = _count_fsyncs(monkeypatch)
    with atomic_path(tmp_path / "b.bin", fsync=False) as tmp:
        tmp.write_bytes(b"b")
    with atomic_dir(tmp_path / "d", "--out", fsync=False) as stage:
        (stage / "x").write_text("x")
    assert calls == []
    monkeypatch.delenv("HETERONAV_FSYNC")
    with atomic_dir(tmp_path / "d", "--out", fsync=True) as stage:
        (stage / "x").write_text("y")
    assert len(calls) >= 3 and (tmp_path / "d" / "x").read_text() == "y"


# ---------------------------------------------------------------- read_image: header from the first bytes, then imread

@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".tif"])
@pytest.mark.parametrize("grey", [False, True])
def test_read_image_equals_opencvs_imread(tmp_path, ext, grey):
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (37, 53, 3), dtype=np.uint8)
    p = tmp_path / f"i{ext}"
    assert cv2.imwrite(str(p), img)
    ref = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)  # independent decoder path
    got = read_image(p, "image", grey=grey)
    assert np.array_equal(got, ref if grey else cv2.cvtColor(ref, cv2.COLOR_BGR2RGB))
    assert atomic.image_size(p) == (53, 37)


@pytest.mark.parametrize("exif_bytes", [0, 70000])
def test_jpeg_size_is_read_past_large_metadata(tmp_path, exif_bytes):
    """The SOF segment after a long APP segment (EXIF / XMP of real cameras) is still found."""
    ok, buf = cv2.imencode(".jpg", np.zeros((21, 34, 3), np.uint8))
    raw = buf.tobytes()
    app = b""
    while exif_bytes > 0:  # APP segments of at most 65533 bytes of payload each
        k = min(exif_bytes, 65000)
        app += b"\xff\xe1" + (k + 2).to_bytes(2, "big") + bytes(k)
        exif_bytes -= k
    p = tmp_path / "big_meta.jpg"
    p.write_bytes(raw[:2] + app + raw[2:])
    assert atomic.image_size(p) == (34, 21)
    assert read_image(p, "image").shape == (21, 34, 3)


def test_read_image_of_a_fifo_or_folder_is_a_named_error_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.png"
    os.mkfifo(fifo)
    for p in (fifo, tmp_path, tmp_path / "missing.png"):
        with pytest.raises(InputError, match=r"^image: no such file"):
            read_image(p, "image")


@pytest.mark.parametrize("make", [
    lambda: np.arange(12, dtype=np.float32).reshape(3, 4),
    lambda: np.asfortranarray(np.arange(12, dtype=np.int16).reshape(3, 4)),
    lambda: np.arange(24.0).reshape(4, 6)[:, ::2],  # neither C- nor F-contiguous
    lambda: np.array(3.5),
    lambda: np.zeros((0, 5), np.uint8),
    lambda: np.array([True, False]),
    lambda: np.arange(5, dtype=">i4"),
    lambda: np.zeros(3, dtype=[("x", "<f8"), ("n", "u1")]),
    lambda: np.array(["ab", "c"]),
])
def test_write_npy_writes_exactly_the_bytes_of_np_save(tmp_path, make):
    import io

    arr = make()
    ref = io.BytesIO()
    np.save(ref, arr, allow_pickle=False)  # numpy's own writer: the independent reference
    p = write_npy(tmp_path / "a.npy", arr)
    assert p.read_bytes() == ref.getvalue()
    back = np.load(p)
    assert back.dtype == arr.dtype and np.array_equal(back, arr)


def test_a_truncated_png_is_refused_before_decoding_and_a_whole_one_reads(tmp_path, monkeypatch):
    img = np.random.default_rng(5).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    p = write_image(tmp_path / "a.png", img)
    raw = p.read_bytes()
    assert np.array_equal(read_image(p, "image"), img)
    (tmp_path / "trailing.png").write_bytes(raw + b"\0" * 100)  # data after IEND: still a whole PNG
    assert np.array_equal(read_image(tmp_path / "trailing.png", "image"), img)
    monkeypatch.setattr(cv2, "imread", lambda *a: pytest.fail("decoded a truncated PNG"))
    for cut in (len(raw) - 1, len(raw) // 2, 40):
        (tmp_path / "cut.png").write_bytes(raw[:cut])
        with pytest.raises(InputError, match=r"^image: .* \(a truncated PNG: no IEND chunk\)"):
            read_image(tmp_path / "cut.png", "image")
