"""Outputs that are complete or absent.

Two kinds of output, two guarantees:

- **A folder** (``atomic_dir``): the whole output is staged in a hidden sibling folder on the same
  file system, ``.<name>.heteronav-staging.<pid>.<random>/out``, and published with **one** rename:
  ``rename(2)`` when the target does not exist, otherwise Linux's ``renameat2(RENAME_EXCHANGE)``,
  which swaps the new folder and the previous one in one step (elsewhere: two renames, and a killed
  run's previous folder is put back by the next run). A previous output is replaced as a whole, so
  reruns never mix files of two runs. Every output folder holds a marker file (``MARKER``); a
  non-empty target without it is refused unless ``force``.
- **A single file** (``atomic_path`` and the ``write_*`` helpers): a temporary file beside the
  target, written and closed, then renamed onto it.

Both are atomic against interrupts, kills and crashes of the process. Durability against a power
cut (``fsync`` of every file and folder before it is published) is opt-in: ``fsync=True`` or the
environment variable ``HETERONAV_FSYNC=1`` (``fsync_enabled``).

Every write is checked: bytes go through ``os.write`` in a loop (a short or failed write raises), the
size on disk is compared with what was written, and an OS error (a full disk: ENOSPC) becomes one
``InputError`` line naming the *target*, never the staging file. SIGTERM is turned into
``Terminated`` (a ``KeyboardInterrupt``) while staging, so an interrupt and a kill clean up the same
way; SIGINT and SIGTERM are held back during the publishing rename. Staging folders and temporary
files left by a killed run (their names carry the owner's pid) are removed by the next run that
writes there. A FIFO, device or socket is never replaced by a file. ``published()`` lists what this
process has completed, so an interrupted command can say exactly what was kept.
"""

from __future__ import annotations

import contextvars
import errno
import json
import os
import signal
import socket
import stat
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from heteronav.errors import InputError

#: Name of the marker file written into every output folder; a folder holding it may be replaced.
MARKER = ".heteronav-output"
#: Part of the name of every staging folder and temporary file, followed by the owner's pid.
STAGING_TAG = ".heteronav-staging."
TEMP_TAG = ".heteronav-tmp."
#: Largest image ``read_image`` decodes by default [pixels]; checked from the file's header.
DEFAULT_MAX_PIXELS = 100_000_000
#: Environment variable that turns on ``fsync`` of every output before it is published (``fsync_enabled``).
FSYNC_ENV = "HETERONAV_FSYNC"

_force: contextvars.ContextVar[bool] = contextvars.ContextVar("heteronav_force", default=False)
_published: list[str] = []
_stagings: dict[str, tuple[Path, str]] = {}  # staging folder -> (final folder, argument name)
_cleaned: set[str] = set()  # folders whose leftovers this process already removed
_os_write = os.write  # the one low-level write; tests replace it to simulate a full disk
_marker_text = "heteronav output folder: replaced as a whole by the next run that writes here\n"


class Terminated(KeyboardInterrupt):
    """Raised in place of the default SIGTERM action while heteronav stages an output."""


# -------------------------------------------------------------------------------------------------
# policy and journal


@contextmanager
def overwrite(force: bool = True) -> Iterator[None]:
    """Within the block, ``atomic_dir`` and ``ensure_output_dir`` replace non-heteronav folders too.

    The CLI's ``--force``; ``atomic_dir(..., force=...)`` overrides it per call.
    """
    token = _force.set(bool(force))
    try:
        yield
    finally:
        _force.reset(token)


def published() -> list[str]:
    """The outputs (folders and files) this process completed since ``reset_journal()``, in order."""
    return list(_published)


def reset_journal() -> None:
    """Forget the outputs listed by ``published()`` (the CLI calls it when a command starts)."""
    _published.clear()


# -------------------------------------------------------------------------------------------------
# checks


def _kind(mode: int) -> str | None:
    """A human name for a file that is neither a regular file nor a folder (None for those)."""
    for test, what in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return None


def _lstat(p: Path, name: str) -> os.stat_result | None:
    try:
        return os.stat(p)
    except (FileNotFoundError, NotADirectoryError):
        return None  # absent (a file in the way of a parent is reported when it is created)
    except OSError as exc:
        raise InputError(f"{name}: cannot inspect {str(p)!r} ({exc.strerror})") from None


def _not_special(p: Path, name: str) -> os.stat_result | None:
    st = _lstat(p, name)
    if st is not None and _kind(st.st_mode):
        raise InputError(f"{name}: {str(p)!r} is {_kind(st.st_mode)}; heteronav never replaces it")
    return st


def _nearest_existing(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _probe(folder: Path, name: str, what: str) -> None:
    if not folder.is_dir():
        raise InputError(f"{name}: {str(folder)!r} is not a directory")
    try:  # os.access says yes to root everywhere, and to read-only file systems: really try
        fd, probe = tempfile.mkstemp(prefix=f".probe{TEMP_TAG}{os.getpid()}.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{name}: cannot write in directory {str(what)!r} ({exc.strerror})") from None


def ensure_writable_dir(path: str | os.PathLike, name: str = "out") -> Path:
    """Create the folder ``path`` if needed and check that files can be written in it.

    For a folder that *receives files* (e.g. the folder of a single-file output). A folder that *is*
    an output, replaced as a whole, is checked with ``ensure_output_dir`` instead.

    Raises
    ------
    InputError
        If ``path`` is a file, FIFO or device, or cannot be created or written.
    """
    p = Path(path)
    _not_special(p, name)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{name}: cannot create directory {str(p)!r} ({exc.strerror})") from None
    if not p.is_dir() or not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{name}: directory {str(p)!r} is not writable")
    _probe(p, name, str(p))
    return p


def ensure_writable_file(path: str | os.PathLike, name: str = "out") -> Path:
    """Check, before any long work, that a file can later be written at ``path``.

    Creates the parent folder if needed; nothing is written at ``path`` itself.

    Raises
    ------
    InputError
        If the parent folder cannot be created or written, or ``path`` is a folder, FIFO or device.
    """
    p = Path(path)
    _not_special(p, name)
    if p.is_dir():
        raise InputError(f"{name}: {str(p)!r} is a directory, expected a file name")
    ensure_writable_dir(p.parent if str(p.parent) else ".", name)
    return p


def _is_output_dir(p: Path) -> bool:
    return (p / MARKER).is_file()


def _guarded(p: Path) -> bool:
    """Folders never replaced, even with ``force``: the root, the home folder, the working folder and
    its ancestors."""
    real = Path(os.path.realpath(p))
    cwd = Path(os.path.realpath(os.getcwd()))
    home = Path(os.path.realpath(os.path.expanduser("~")))
    return real == real.parent or real == home or real == cwd or real in cwd.parents


def _force_hint(name: str) -> str:
    return "--force" if name.startswith("--") else "force=True"


def _check_replaceable(final: Path, name: str, force: bool) -> None:
    st = _not_special(final, name)
    if st is None:
        return
    if not stat.S_ISDIR(st.st_mode):
        raise InputError(f"{name}: {str(final)!r} is a file, expected a directory")
    if _guarded(final):
        raise InputError(f"{name}: {str(final)!r} is the working, home or root directory (or contains the "
                         f"working directory); give a folder of its own")
    if _is_output_dir(final) or force:
        return
    try:
        empty = next(os.scandir(final), None) is None
    except OSError as exc:
        raise InputError(f"{name}: cannot read directory {str(final)!r} ({exc.strerror})") from None
    if not empty:
        raise InputError(f"{name}: {str(final)!r} is not empty and is not an earlier heteronav output; "
                         f"nothing was written (give an empty or new folder, or {_force_hint(name)} to replace it)")


def _resolve_out(path: str | os.PathLike) -> Path:
    """The output folder's real place: a symlink to a folder is followed, so the link survives."""
    p = Path(path)
    return Path(os.path.realpath(p)) if p.is_symlink() else p.absolute()


def ensure_output_dir(path: str | os.PathLike, name: str = "out", force: bool | None = None) -> Path:
    """Check, before any long work, that ``atomic_dir(path, name, force=force)`` will be able to
    publish there. Nothing is created.

    Raises
    ------
    InputError
        Naming ``name``: ``path`` is a file, FIFO or device; a non-empty folder that is not an
        earlier heteronav output (unless ``force``); or its parent cannot be written.
    """
    final = _resolve_out(path)
    _check_replaceable(final, name, _force.get() if force is None else force)
    parent = _nearest_existing(final.parent)
    _probe(parent, name, str(final.parent))
    return Path(path)


# -------------------------------------------------------------------------------------------------
# leftovers of killed runs


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner_dead(owner: dict) -> bool:
    return owner.get("host") == socket.gethostname() and not _pid_alive(int(owner.get("pid", -1)))


def clean_leftovers(folder: str | os.PathLike) -> list[str]:
    """Remove the staging folders and temporary files of killed heteronav runs in ``folder``.

    A staging folder is recognised by its name (``STAGING_TAG``) and its ``owner.json`` (pid, host);
    it is removed only when that process is gone. If a killed run had already moved the previous
    output aside (the two-rename fallback) and its target is missing, the previous output is put back.
    Temporary files (``TEMP_TAG``) are recognised by the pid in their name. Returns the removed names.
    """
    removed: list[str] = []
    try:
        entries = [e for e in os.scandir(folder) if STAGING_TAG in e.name or TEMP_TAG in e.name]
    except OSError:
        return removed
    for e in entries:
        p = Path(e.path)
        try:
            if STAGING_TAG in e.name and e.is_dir(follow_symlinks=False):
                owner = json.loads((p / "owner.json").read_text(encoding="utf-8"))
                if not _owner_dead(owner):
                    continue
                target = Path(owner["target"])
                if (p / "old").is_dir() and not target.exists():
                    os.rename(p / "old", target)
                _rmtree(p)
                removed.append(e.name)
            elif TEMP_TAG in e.name and e.is_file(follow_symlinks=False):
                pid = int(e.name.split(TEMP_TAG, 1)[1].split(".", 1)[0])
                if not _pid_alive(pid):
                    p.unlink()
                    removed.append(e.name)
        except (OSError, ValueError, KeyError, TypeError):
            continue  # not ours after all, or a concurrent cleaner: leave it
    return removed


def _rmtree(p: Path) -> None:
    import shutil

    shutil.rmtree(p, ignore_errors=True)


# -------------------------------------------------------------------------------------------------
# signals


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into ``Terminated`` for the block (main thread only, default handler only)."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        yield
        return

    def handler(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Public form of the SIGTERM conversion, for a whole command (the CLI wraps each command)."""
    with _sigterm_raises():
        yield


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back during a publishing rename; they are delivered right after."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# -------------------------------------------------------------------------------------------------
# checked low-level writes


def _public(p: str | os.PathLike | None) -> str | None:
    """``p`` with a staging folder replaced by the final folder: what the user asked for."""
    if p is None:
        return None
    s = str(p)
    for _ in range(len(_stagings)):  # a staging folder may sit inside another (a survey inside a mission)
        for staging, (final, _name) in sorted(_stagings.items(), key=lambda kv: -len(kv[0])):  # innermost first
            if s == staging or s.startswith(staging + os.sep):
                s = str(final) + s[len(staging):]
                break
        else:
            break
    if TEMP_TAG in Path(s).name:  # our own temporary file: name its target
        head = Path(s).name.split(TEMP_TAG, 1)[0]
        return str(Path(s).with_name(head[1:] if head.startswith(".") else head))
    return s


def _write_error(target: Path | str, exc: OSError) -> InputError:
    reason = exc.strerror or str(exc) or type(exc).__name__
    return InputError(f"{_public(target)}: cannot write ({reason})")


def _in_staging(p: Path) -> bool:
    s = str(p.absolute())
    return any(s.startswith(k + os.sep) for k in _stagings)


def _write_all(fd: int, data) -> int:
    """Write every byte of ``data`` to ``fd``; a write that makes no progress is a full disk."""
    view = memoryview(data).cast("B")
    total = len(view)
    while len(view):
        n = _os_write(fd, view)
        if n <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        view = view[n:]
    return total


class _Sink:
    """A minimal binary file object over a descriptor whose every write is checked."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.written = 0

    def write(self, data) -> int:
        n = _write_all(self.fd, data)
        self.written += n
        return n

    def flush(self) -> None:
        pass


def fsync_enabled(fsync: bool | None = None) -> bool:
    """Whether outputs are ``fsync``-ed before they are published.

    ``fsync`` given: that; otherwise the environment variable ``HETERONAV_FSYNC`` (``1``, ``true``,
    ``yes`` or ``on``: yes; default: no). The rename of a flushed file or staged folder is already
    atomic against an interrupt, a kill or a crash of the process; ``fsync`` adds durability against
    a power cut or a kernel crash, at the price of a wait for the disk on every output
    (docs/reliability.md).
    """
    if fsync is not None:
        return bool(fsync)
    return os.environ.get(FSYNC_ENV, "").strip().lower() in ("1", "true", "yes", "on")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_tree(root: Path, final: Path) -> None:
    """``fsync`` every file and folder below ``root`` (a staging folder about to be published)."""
    for folder, _dirs, files in os.walk(root):
        for f in files:
            _fsync_file(Path(folder) / f, final)
        _fsync_dir(Path(folder))


def _temp_name(final: Path) -> Path:
    """A fresh temporary name beside ``final``: hidden, with the pid (for leftover cleaning) and the
    suffix (writers that pick a format by extension still work)."""
    return final.with_name(f".{final.name}{TEMP_TAG}{os.getpid()}.{os.urandom(6).hex()}.tmp{final.suffix}")


def _create_temp(final: Path) -> tuple[int, Path]:
    """Create and open (write-only) a new temporary file beside ``final``; mode 0666 less the umask."""
    for _ in range(100):
        tmp = _temp_name(final)
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise InputError(f"{_public(final)}: cannot write there ({exc.strerror})") from None
    raise InputError(f"{_public(final)}: cannot write there (no free temporary name)")  # pragma: no cover


def _prepare_single(final: Path) -> None:
    """Before a single file is written outside a staging folder: its folder exists, the target is no
    FIFO or device, and the leftovers of killed runs there are gone (once per folder and process)."""
    parent = final.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{_public(final)}: cannot write there ({exc.strerror})") from None
    _not_special(final, str(final))
    key = str(parent.absolute())
    if key not in _cleaned:
        _cleaned.add(key)
        clean_leftovers(parent)


def _publish_file(tmp: Path, final: Path, sync: bool) -> None:
    _not_special(final, str(final))  # again: a FIFO may have appeared meanwhile
    try:
        os.replace(tmp, final)
    except OSError as exc:
        raise _write_error(final, exc) from None
    _published.append(str(final))
    if sync:
        _fsync_dir(final.parent)


@contextmanager
def atomic_path(path: str | os.PathLike, *, allow_empty: bool = False, fsync: bool | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    The temporary name keeps the suffix, so writers that pick a format by extension still work; it
    carries the pid, so a killed run's file is removed by the next run. After the block the file must
    exist and (unless ``allow_empty``) hold at least one byte. Inside an ``atomic_dir`` staging
    folder the block writes straight to ``path`` (the folder is published as a whole).

    Parameters
    ----------
    path : path-like
        The target file.
    allow_empty : bool
        Accept a file of 0 bytes.
    fsync : bool, optional
        ``fsync`` the file and its folder around the rename (durability against a power cut).
        Default: ``fsync_enabled()`` (the ``HETERONAV_FSYNC`` environment variable, off).

    Raises
    ------
    InputError
        Naming the target (never the temporary file) for any OS error, an empty result, or a FIFO or
        device at ``path``.
    """
    final = Path(path)
    if _in_staging(final):
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{_public(final)}: cannot write there ({exc.strerror})") from None
        try:
            yield final
        except OSError as exc:
            raise _write_error(final, exc) from None
        _verify(final, final, allow_empty)
        return
    _prepare_single(final)
    fd, tmp_path = _create_temp(final)
    os.close(fd)
    try:
        # No signal handling here: the rename is atomic, and a temporary file left by a kill carries
        # its pid, so the next run that writes in this folder removes it.
        try:
            yield tmp_path
        except OSError as exc:
            raise _write_error(final, exc) from None
        _verify(tmp_path, final, allow_empty)
        sync = fsync_enabled(fsync)
        if sync:
            _fsync_file(tmp_path, final)
        _publish_file(tmp_path, final, sync)
    finally:
        if os.path.lexists(tmp_path):
            tmp_path.unlink()


def _verify(written: Path, final: Path, allow_empty: bool, expected: int | None = None) -> None:
    try:
        size = os.stat(written).st_size
    except OSError as exc:
        raise _write_error(final, exc) from None
    _check_size(size, final, allow_empty, expected)


def _check_size(size: int, final: Path, allow_empty: bool, expected: int | None) -> None:
    if expected is not None and size != expected:
        raise InputError(f"{_public(final)}: cannot write ({size} of {expected} bytes reached the disk)")
    if size == 0 and not allow_empty:
        raise InputError(f"{_public(final)}: cannot write (the file is empty after writing; is the disk full?)")


def _fsync_file(p: Path, final: Path) -> None:
    try:
        fd = os.open(p, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise _write_error(final, exc) from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fill(fd: int, final: Path, data, fill) -> None:
    """Write ``data`` or what ``fill(sink)`` writes to ``fd``; check the size with ``fstat``."""
    sink = _Sink(fd)
    try:
        if fill is not None:
            fill(sink)
        else:
            sink.write(data)
        size = os.fstat(fd).st_size
    except OSError as exc:
        raise _write_error(final, exc) from None
    _check_size(size, final, True, sink.written)


def _write_checked(path, data=None, fill=None, fsync: bool | None = None) -> Path:
    """Write ``data`` (bytes-like), or what ``fill(sink)`` writes into a file object, to ``path``
    atomically; every write is checked and the size on disk compared with the bytes written.

    One descriptor from creation to the size check: a temporary file beside ``path`` renamed onto
    it (``fsync``-ed first if ``fsync_enabled(fsync)``), or, inside a staging folder, ``path``
    itself."""
    final = Path(path)
    if _in_staging(final):
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(final, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as exc:
            raise _write_error(final, exc) from None
        try:
            _fill(fd, final, data, fill)
        finally:
            os.close(fd)
        return final
    _prepare_single(final)
    fd, tmp = _create_temp(final)
    try:
        try:
            _fill(fd, final, data, fill)
            sync = fsync_enabled(fsync)
            if sync:
                try:
                    os.fsync(fd)
                except OSError as exc:
                    raise _write_error(final, exc) from None
        finally:
            os.close(fd)
        _publish_file(tmp, final, sync)
    finally:
        if os.path.lexists(tmp):
            tmp.unlink()
    return final


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` atomically; every byte is checked to reach the file."""
    return _write_checked(path, data)


def write_text(path, text: str) -> Path:
    """Write ``text`` as UTF-8, atomically and checked."""
    return _write_checked(path, text.encode("utf-8"))


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _finite_json(obj):
    """``obj`` with NumPy values converted and NaN / infinity replaced by None (JSON has neither)."""
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite_json(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path, obj) -> Path:
    """Write ``obj`` as indented, strictly valid JSON: NumPy scalars and arrays are converted, and
    NaN or infinite numbers become ``null``.

    >>> import tempfile, json, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> json.loads(write_json(d / "m.json", {"a": float("nan"), "b": np.int64(2)}).read_text())
    {'a': None, 'b': 2}
    """
    return write_text(path, json.dumps(_finite_json(obj), indent=2, default=_json_default, allow_nan=False) + "\n")


def _npy_parts(arr: np.ndarray) -> tuple[bytes, np.ndarray] | None:
    """The ``.npy`` (version 1.0) header of ``arr`` and its data as a flat uint8 view (no copy for a
    C- or Fortran-contiguous array), exactly the bytes ``np.save`` writes; None where only
    ``np.save`` itself knows how (a header over 64 KiB, a dtype of size 0, a new-style dtype)."""
    import io

    fmt = np.lib.format
    if arr.dtype.itemsize == 0 or not getattr(type(arr.dtype), "_legacy", True):
        return None
    if not (arr.flags.c_contiguous or arr.flags.f_contiguous):
        arr = np.ascontiguousarray(arr)
    buf = io.BytesIO()
    try:
        fmt.write_array_header_1_0(buf, fmt.header_data_from_array_1_0(arr))
    except ValueError:
        return None
    flat = arr.T if (arr.flags.f_contiguous and not arr.flags.c_contiguous) else arr
    return buf.getvalue(), flat.reshape(-1).view(np.uint8)


def write_npy(path, array: np.ndarray) -> Path:
    """Write ``array`` as a ``.npy`` file, atomically; the bytes written are checked.

    The header and the array's own memory are written straight to the file (no copy of the data);
    the bytes are those of ``np.save``.
    """
    arr = np.asarray(array)
    if arr.dtype.hasobject:
        raise InputError("array: object arrays are not written (they need pickle)")
    parts = _npy_parts(arr)
    if parts is None:
        return _write_checked(path, fill=lambda sink: np.save(sink, arr, allow_pickle=False))
    header, data = parts

    def fill(sink: _Sink) -> None:
        sink.write(header)
        sink.write(data)

    return _write_checked(path, fill=fill)


def write_image(path, image: np.ndarray) -> Path:
    """Write an image. ``image`` is (H, W) grey or (H, W, 3) **RGB** (converted to BGR); the format
    follows the suffix. It is encoded in memory and written with checked writes, so a full disk is an
    error, never an empty or truncated file."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ext = Path(path).suffix.lower() or ".png"
    try:
        ok, buf = cv2.imencode(ext, img)
    except cv2.error:
        ok, buf = False, None
    if not ok or buf is None or buf.size == 0:
        raise InputError(f"path: OpenCV could not encode an image for {_public(path)!r}")
    return _write_checked(path, buf)


# -------------------------------------------------------------------------------------------------
# folders


def _renameat2_exchange():
    """libc's ``renameat2`` with RENAME_EXCHANGE, or None where it does not exist."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int

    def exchange(a: Path, b: Path) -> None:
        AT_FDCWD, RENAME_EXCHANGE = -100, 2
        if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) != 0:
            e = ctypes.get_errno()
            raise OSError(e, os.strerror(e), str(b))

    return exchange


_exchange = _renameat2_exchange()


def _publish(stage: Path, final: Path, wrapper: Path) -> None:
    """Move the staged folder onto ``final`` in one step (the previous folder ends in ``wrapper``)."""
    if not os.path.lexists(final):
        try:
            os.rename(stage, final)
            return
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
    if _exchange is not None:
        try:
            _exchange(stage, final)  # stage now holds the previous output; removed with the wrapper
            return
        except OSError as exc:
            if exc.errno not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
                raise
    old = wrapper / "old"  # fallback: two renames; a killed run's previous folder is restored later
    os.rename(final, old)
    try:
        os.rename(stage, final)
    except OSError:
        os.rename(old, final)
        raise


def _make_staging(parent: Path, stem: str, target: Path | None, name: str, *,
                  marker: bool) -> tuple[Path, Path]:
    """A private staging wrapper in ``parent``: ``(wrapper, wrapper / "out")``.

    ``owner.json`` in the wrapper names this process and the ``target`` (a name that never exists
    when None), so that :func:`clean_leftovers` can remove the wrapper once the process is gone;
    with ``marker`` the stage is marked as a heteronav output folder.
    """
    try:
        wrapper = Path(tempfile.mkdtemp(prefix=f".{stem}{STAGING_TAG}{os.getpid()}.", dir=parent))
    except OSError as exc:
        raise InputError(f"{name}: cannot write in {str(parent)!r} ({exc.strerror})") from None
    stage = wrapper / "out"
    try:
        owner = {"pid": os.getpid(), "host": socket.gethostname(),
                 "target": str(target if target is not None else wrapper / "none")}
        (wrapper / "owner.json").write_text(json.dumps(owner), encoding="utf-8")
        if marker:
            stage.mkdir(mode=0o777)
            (stage / MARKER).write_text(_marker_text, encoding="utf-8")
        else:
            stage.mkdir()
    except OSError as exc:
        _rmtree(wrapper)
        raise InputError(f"{name}: cannot write in {str(parent)!r} ({exc.strerror})") from None
    return wrapper, stage


@contextmanager
def atomic_dir(path: str | os.PathLike, name: str = "out", *, force: bool | None = None,
               fsync: bool | None = None) -> Iterator[Path]:
    """Stage a whole output folder and publish it at ``path`` with one rename if the block succeeds.

    The block writes into the yielded staging folder (a sibling of ``path``, same file system),
    which already holds the marker file. On success the staging folder replaces ``path`` as a whole:
    a previous heteronav output there is gone, files of two runs never mix. On any error, interrupt
    or SIGTERM, ``path`` is left exactly as it was and the staging folder is removed.

    Parameters
    ----------
    path : path-like
        The output folder. A symlink to a folder is followed (the link stays).
    name : str
        The argument (or CLI option) named in error messages.
    force : bool, optional
        Replace a non-empty folder that is not an earlier heteronav output. Default: the
        ``overwrite()`` context (False).
    fsync : bool, optional
        ``fsync`` every staged file and folder before the publishing rename, and the parent after it
        (durability against a power cut). Default: ``fsync_enabled()`` (``HETERONAV_FSYNC``, off).

    Raises
    ------
    InputError
        Naming ``name``: ``path`` is a file, FIFO or device, a foreign non-empty folder (without
        ``force``), the working or home folder; or any OS error while staging or publishing (the
        message names the final file, never the staging folder).
    """
    final = _resolve_out(path)
    force = _force.get() if force is None else force
    _check_replaceable(final, name, force)
    parent = final.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{name}: cannot create directory {str(parent)!r} ({exc.strerror})") from None
    _probe(parent, name, str(parent))
    clean_leftovers(parent)
    wrapper, stage = _make_staging(parent, final.name, final, name, marker=True)
    key = str(stage)
    _stagings[key] = (final, name)
    try:
        with _sigterm_raises():
            try:
                yield stage
            except OSError as exc:
                raise InputError(f"{name}: cannot write {_public(exc.filename) or str(final)!r} "
                                 f"({exc.strerror or exc})") from None
            sync = fsync_enabled(fsync)
            if sync:
                _fsync_tree(stage, final)
            with _signals_held():
                _check_replaceable(final, name, force)  # again: the folder may have changed meanwhile
                try:
                    _publish(stage, final, wrapper)
                except OSError as exc:
                    raise InputError(f"{name}: cannot publish {str(final)!r} ({exc.strerror or exc}); "
                                     f"it was left as it was") from None
                _published.append(str(final))
            if sync:
                _fsync_dir(parent)
    finally:
        _stagings.pop(key, None)
        _rmtree(wrapper)


@contextmanager
def atomic_files(folder: str | os.PathLike, name: str = "out") -> Iterator[Path]:
    """Stage a few files that go *into* an existing folder (which is not itself an output), and move
    them in together: all of them or none.

    The moves are renames on one file system with SIGINT / SIGTERM held back; if one fails, the
    files already moved are taken out again and the previous versions put back.

    Raises
    ------
    InputError
        Naming ``name``, as ``atomic_dir``; also when a target name is a folder, FIFO or device.
    """
    dest = Path(folder).absolute()
    ensure_writable_dir(dest, name)
    clean_leftovers(dest)
    wrapper, stage = _make_staging(dest, "files", None, name, marker=False)
    key = str(stage)
    _stagings[key] = (dest, name)
    try:
        with _sigterm_raises():
            try:
                yield stage
            except OSError as exc:
                raise InputError(f"{name}: cannot write {_public(exc.filename) or str(dest)!r} "
                                 f"({exc.strerror or exc})") from None
            srcs = sorted(p for p in stage.rglob("*") if p.is_file())
            sync = fsync_enabled()
            if sync:
                _fsync_tree(stage, dest)
            moves = [(s, dest / s.relative_to(stage)) for s in srcs]
            for _, dst in moves:  # check every target before moving any
                st = _not_special(dst, name)
                if st is not None and stat.S_ISDIR(st.st_mode):
                    raise InputError(f"{name}: cannot write {str(dst.relative_to(dest))!r}: {str(dst)!r} is a directory")
                for par in list(dst.relative_to(dest).parents)[:-1]:
                    if (dest / par).exists() and not (dest / par).is_dir():
                        raise InputError(f"{name}: cannot write {str(dst.relative_to(dest))!r}: "
                                         f"{str(dest / par)!r} is not a directory")
            with _signals_held():
                done: list[tuple[Path, Path | None]] = []
                try:
                    for i, (src, dst) in enumerate(moves):
                        dst.parent.mkdir(parents=True, exist_ok=True)
                        backup = None
                        if dst.exists():
                            backup = wrapper / f"prev{i}"
                            os.link(dst, backup)
                        os.replace(src, dst)
                        done.append((dst, backup))
                except OSError as exc:
                    for dst, backup in reversed(done):
                        if backup is not None:
                            os.replace(backup, dst)
                        else:
                            dst.unlink(missing_ok=True)
                    raise InputError(f"{name}: cannot move {_public(exc.filename) or str(dest)!r} into place "
                                     f"({exc.strerror or exc}); nothing was changed") from None
                _published.extend(str(dst) for _, dst in moves)
            if sync:
                for folder in sorted({dst.parent for _, dst in moves}):
                    _fsync_dir(folder)
    finally:
        _stagings.pop(key, None)
        _rmtree(wrapper)


# -------------------------------------------------------------------------------------------------
# reading


#: Largest text file (JSON, CSV, YAML, TOML) ``read_text_file`` reads by default [bytes].
DEFAULT_MAX_TEXT_BYTES = 256 * 1024 * 1024


def _open_for_reading(p: str, name: str) -> int:
    """A read-only descriptor of ``p``, opened without blocking (a FIFO does not hang the open);
    a missing or unreadable file is an :class:`InputError` naming ``name``."""
    try:
        return os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        raise InputError(f"{name}: no such file {p!r}") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot read {p!r} ({exc.strerror})") from None


def read_text_file(path, name: str = "file", max_bytes: int = DEFAULT_MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of a small regular file.

    A FIFO, device or folder is refused without being opened for a blocking read, and a file over
    ``max_bytes`` before it is read.

    Raises
    ------
    InputError
        Naming ``name`` and the file: missing, not a regular file, too large, unreadable or not UTF-8.
    """
    p = os.fspath(path)
    fd = _open_for_reading(p, name)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{name}: {p!r} is {_kind(st.st_mode) or 'not a regular file'}, expected a file")
        if st.st_size > max_bytes:
            raise InputError(f"{name}: {p!r} holds {st.st_size} bytes, over the limit of {max_bytes}")
        chunks, left = [], st.st_size + 1
        while left > 0:
            b = os.read(fd, min(left, 1 << 24))
            if not b:
                break
            chunks.append(b)
            left -= len(b)
        data = b"".join(chunks)
    except OSError as exc:
        raise InputError(f"{name}: cannot read {p!r} ({exc.strerror})") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise InputError(f"{name}: {p!r} is over the limit of {max_bytes} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{name}: {p!r} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def _png_size(head: bytes) -> tuple[int, int] | None:
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 24:
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a JPEG's first start-of-frame segment (markers C0-CF but C4, C8, CC),
    walking the segment lengths of the bytes ``data`` (the whole file or its start)."""
    i, n = 2, len(data)
    for _ in range(10000):  # bounded: a damaged file cannot loop forever
        while i < n and data[i] == 0xFF:
            i += 1
        if i >= n:
            return None
        marker = data[i]
        i += 1
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            continue
        if i + 2 > n:
            return None
        length = int.from_bytes(data[i:i + 2], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 7 > n:
                return None
            return int.from_bytes(data[i + 5:i + 7], "big"), int.from_bytes(data[i + 3:i + 5], "big")
        if marker == 0xD9 or length < 2:
            return None
        i += length
        if i >= n or data[i] != 0xFF:  # the next marker must start with 0xFF; anything else is damage
            return None
    return None


class _TooBig(Exception):
    pass


def _header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the first bytes of an image file: PNG and JPEG parsed here, other
    formats through Pillow's lazy open (Pillow comes with matplotlib); None if unknown."""
    size = _png_size(data[:32])
    if size is None and data[:2] == b"\xff\xd8":
        size = _jpeg_size(data)
    if size is not None or data[:2] == b"\xff\xd8" or data[:4] == b"\x89PNG":
        return size
    try:
        import io

        from PIL import Image
    except ImportError:  # pragma: no cover
        return None
    try:
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
    except Image.DecompressionBombError as exc:
        raise _TooBig(str(exc)) from None
    except Exception:  # noqa: BLE001 - any failure to parse a header means "unknown", decided below
        return None
    return int(w), int(h)


def _head_size(fd: int) -> tuple[int, int] | None:
    """(width, height) from the header of the open image file ``fd`` (first 64 KiB; a JPEG whose
    frame header lies behind more metadata than that: up to 16 MiB)."""
    head = os.pread(fd, 1 << 16, 0)
    size = _header_size(head)
    if size is None and head[:2] == b"\xff\xd8" and len(head) == 1 << 16:
        size = _header_size(os.pread(fd, 1 << 24, 0))
    return size


def _is_png_truncated(fd: int, size: int) -> bool:
    """A PNG whose last 4 KiB hold no IEND chunk (type and its fixed CRC) was cut short: refused
    before the decoder prints its own complaint."""
    if os.pread(fd, 8, 0) != b"\x89PNG\r\n\x1a\n":
        return False
    tail = os.pread(fd, min(size, 4096), max(size - 4096, 0))
    return b"IEND\xaeB`\x82" not in tail


def image_size(path: str | os.PathLike) -> tuple[int, int] | None:
    """(width, height) [px] of an image file from its header alone, or None if no header is known.

    PNG and JPEG headers are parsed here from the first bytes; other formats through Pillow's lazy
    open. The pixels are never decoded.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    try:
        return _head_size(fd)
    finally:
        os.close(fd)


def read_image(path, name: str = "image", grey: bool = False, max_pixels: int | None = None) -> np.ndarray:
    """Read an image file as RGB (H, W, 3) uint8 or grey (H, W).

    The width and height are taken from the header in the file's first bytes (PNG IHDR, JPEG SOF
    parsed here, other formats through Pillow's lazy open) and checked before OpenCV decodes it
    (``cv2.imread``, which streams the file: no second copy of it in memory).

    Parameters
    ----------
    path : path-like
    name : str
        The argument named in error messages.
    grey : bool
    max_pixels : int, optional
        Largest width x height decoded (default ``DEFAULT_MAX_PIXELS``, 100 megapixels). Checked from
        the header before any pixel is decoded; a file whose header is not understood is decoded only
        if it is smaller than ``max_pixels`` bytes.

    Raises
    ------
    InputError
        Naming ``name``: no such file (or not a regular file: a FIFO is never opened for a blocking
        read), too many pixels, or not readable as an image.
    """
    limit = DEFAULT_MAX_PIXELS if max_pixels is None else int(max_pixels)
    p = os.fspath(path)
    fd = _open_for_reading(p, name)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{name}: no such file {p!r}")
        size = _head_size(fd)
        if size is not None and st.st_size > 12 and _is_png_truncated(fd, st.st_size):
            raise InputError(f"{name}: cannot read {p!r} as an image (a truncated PNG: no IEND chunk)")
    except _TooBig:
        raise InputError(f"{name}: {p!r} declares more than {limit} pixels") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot read {p!r} ({exc.strerror})") from None
    finally:
        os.close(fd)
    if size is not None:
        w, h = size
        if w <= 0 or h <= 0:
            raise InputError(f"{name}: {p!r} declares an empty image ({w} x {h} px)")
        if w * h > limit:
            raise InputError(f"{name}: {p!r} is {w} x {h} px, over the limit of {limit} pixels")
    elif st.st_size > limit:
        raise InputError(f"{name}: cannot read {p!r} as an image (unknown header)")
    try:
        img = cv2.imread(p, cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise InputError(f"{name}: cannot read {p!r} as an image")
    return img if grey else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
