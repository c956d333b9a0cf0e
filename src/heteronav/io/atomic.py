"""Atomic writes: every output goes to a temporary name in the same folder, then is renamed.

A failed or interrupted run therefore never leaves a half-written file under the final name.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from heteronav.errors import InputError


def ensure_writable_dir(path: str | os.PathLike, name: str = "out") -> Path:
    """Create ``path`` if needed and check that files can be written in it.

    Raises
    ------
    InputError
        If the folder cannot be created or is not writable.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{name}: cannot create directory {str(p)!r} ({exc.strerror})") from None
    if not p.is_dir() or not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{name}: directory {str(p)!r} is not writable")
    try:  # os.access says yes to root everywhere, and to read-only or special file systems: really try
        fd, probe = tempfile.mkstemp(prefix=".probe.", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{name}: cannot write in directory {str(p)!r} ({exc.strerror})") from None
    return p


def ensure_writable_file(path: str | os.PathLike, name: str = "out") -> Path:
    """Check, before any long work, that a file can later be written at ``path``.

    Creates the parent folder if needed; nothing is written at ``path`` itself.

    Raises
    ------
    InputError
        If the parent folder cannot be created or written, or ``path`` is a folder.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{name}: {str(p)!r} is a directory, expected a file name")
    ensure_writable_dir(p.parent if str(p.parent) else ".", name)
    return p


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    The temporary name keeps the suffix, so writers that pick a format by extension still work.
    """
    final = Path(path)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{final.stem}.", suffix=f".tmp{final.suffix}", dir=final.parent)
    except OSError as exc:
        raise InputError(f"{final}: cannot write there ({exc.strerror})") from None
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
    try:
        yield tmp_path
        os.replace(tmp_path, final)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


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
    NaN or infinite numbers become ``null``."""
    return write_text(path, json.dumps(_finite_json(obj), indent=2, default=_json_default, allow_nan=False) + "\n")


def write_npy(path, array: np.ndarray) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, np.asarray(array))
    return Path(path)


def write_image(path, image: np.ndarray) -> Path:
    """Write an image with OpenCV. ``image`` is (H, W) grey or (H, W, 3) **RGB** (converted to BGR)."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise InputError(f"path: OpenCV could not write an image to {str(path)!r}")
    return Path(path)


@contextmanager
def atomic_dir(path: str | os.PathLike, name: str = "out") -> Iterator[Path]:
    """Build a folder's new contents in a hidden staging folder inside ``path``; move them into place
    on success.

    Staging inside ``path`` keeps every move on one filesystem (a rename). Before anything is moved,
    every target name is checked: if one is an existing folder (or a folder's place is taken by a
    file) nothing is moved. Files already in ``path`` that the block does not produce are kept; the
    staging folder is always removed.

    Raises
    ------
    InputError
        Naming ``name``, if ``path`` cannot be written, a target name is taken by a folder, or any
        OS error occurs while staging or moving (the message names the final file, never the staging
        folder).
    """
    final = ensure_writable_dir(path, name)
    try:
        staging = Path(tempfile.mkdtemp(prefix=".staging.", dir=final))
    except OSError as exc:
        raise InputError(f"{name}: cannot write in {str(final)!r} ({exc.strerror})") from None

    def public(p) -> str:
        """``p`` with the staging folder replaced by ``final``: what the user asked for."""
        if p is None:
            return str(final)
        try:
            return str(final / Path(p).relative_to(staging))
        except ValueError:
            return str(p)

    try:
        try:
            yield staging
        except OSError as exc:
            raise InputError(f"{name}: cannot write {public(exc.filename)!r} ({exc.strerror or exc})") from None
        moves = [(src, final / src.relative_to(staging)) for src in sorted(staging.rglob("*")) if src.is_file()]
        for src, dst in moves:  # check every target before moving any
            rel = dst.relative_to(final)
            if dst.is_dir():
                raise InputError(f"{name}: cannot write {str(rel)!r}: {str(dst)!r} is a directory")
            for parent in list(rel.parents)[:-1]:
                if (final / parent).exists() and not (final / parent).is_dir():
                    raise InputError(f"{name}: cannot write {str(rel)!r}: "
                                     f"{str(final / parent)!r} is not a directory")
        try:
            for src, dst in moves:
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
        except OSError as exc:
            raise InputError(f"{name}: cannot move {public(exc.filename)!r} into place ({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def read_image(path, name: str = "image", grey: bool = False) -> np.ndarray:
    """Read an image file as RGB (H, W, 3) uint8 or grey (H, W); raise InputError if unreadable."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{name}: no such file {str(p)!r}")
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{name}: cannot read {str(p)!r} as an image")
    return img if grey else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


