"""Checked reading of ``.npz`` archives and ``.npy`` files: declared sizes before allocation.

A ``.npy`` member declares its dtype and shape in a short header. ``read_npz`` and ``read_npy`` read
that header first and refuse, before anything is allocated or decompressed, an array larger than
``max_bytes``, an object dtype (pickle), a missing or unexpected member, or a wrong number of axes.
Any damage (truncation, a bad zip, a bad header, random bytes) is an ``InputError`` naming the
argument and the file, never a traceback, an ``EOFError`` or a ``MemoryError``.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from heteronav.errors import InputError

#: Largest array (declared bytes) read by default: 1 GiB.
DEFAULT_MAX_BYTES = 1 << 30

_DAMAGE = (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile, zipfile.LargeZipFile,
           zlib.error, NotImplementedError, RuntimeError, OverflowError, IndexError, SyntaxError, AttributeError)


def _header(fh, where: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    fmt = np.lib.format
    version = fmt.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = fmt.read_array_header_1_0(fh, max_header_size=10000)
    elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = fmt.read_array_header_2_0(fh, max_header_size=10000)
    else:
        raise ValueError(f"unsupported .npy version {version}")
    if dtype.hasobject:
        raise InputError(f"{where} holds Python objects (pickle), which are never loaded")
    return tuple(int(s) for s in shape), bool(fortran), dtype


def _declared(shape: tuple[int, ...], dtype: np.dtype) -> int:
    n = 1
    for s in shape:
        if s < 0:
            raise ValueError("negative dimension")
        n *= s
    return n * dtype.itemsize


def _check(name: str, where: str, key: str, shape, dtype, nbytes: int, max_bytes: int, ndims: Mapping | None) -> None:
    if nbytes > max_bytes:
        raise InputError(f"{name}: {where}: array {key!r} declares {nbytes} bytes (shape {shape}, {dtype}), "
                         f"over the limit of {max_bytes}")
    if ndims is not None and key in ndims and ndims[key] is not None and len(shape) != ndims[key]:
        raise InputError(f"{name}: {where}: array {key!r} has {len(shape)} axes, expected {ndims[key]}")


def read_npz(path: str | os.PathLike, name: str = "file", required: Mapping[str, int | None] | None = None,
             max_bytes: int = DEFAULT_MAX_BYTES, max_total_bytes: int | None = None) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` archive, checking each header before reading its data.

    Parameters
    ----------
    path : path-like
    name : str
        The argument named in error messages.
    required : mapping of str to int or None, optional
        Member names that must be present, each with its number of axes (None: any).
    max_bytes : int
        Largest declared size of one array [bytes].
    max_total_bytes : int, optional
        Largest declared size of all arrays together [bytes]; default ``max_bytes``.

    Returns
    -------
    dict of str to ndarray

    Raises
    ------
    InputError
        Naming ``name`` and the file: missing, empty, damaged, too large, a missing member or a
        wrong number of axes.
    """
    p = Path(path)
    where = repr(str(p))
    if not p.is_file():
        raise InputError(f"{name}: no such file {where}")
    if p.stat().st_size == 0:
        raise InputError(f"{name}: {where} is empty")
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            members = [i for i in zf.infolist() if i.filename.endswith(".npy")]
            total = 0
            plan = []
            for info in members:
                key = info.filename[:-4]
                with zf.open(info) as fh:
                    shape, fortran, dtype = _header(fh, f"{name}: {where}: array {key!r}")
                nbytes = _declared(shape, dtype)
                _check(name, where, key, shape, dtype, nbytes, max_bytes, required)
                total += nbytes
                if total > (max_bytes if max_total_bytes is None else max_total_bytes):
                    raise InputError(f"{name}: {where}: the arrays declare {total} bytes together, over the "
                                     f"limit of {max_bytes if max_total_bytes is None else max_total_bytes}")
                plan.append((info, key, shape, fortran, dtype, nbytes))
            for key in required or {}:
                if key not in {k for _, k, *_ in plan}:
                    raise InputError(f"{name}: {where} has no array {key!r}")
            for info, key, shape, fortran, dtype, nbytes in plan:
                with zf.open(info) as fh:
                    _header(fh, key)
                    data = fh.read(nbytes + 1)
                if len(data) != nbytes:
                    raise InputError(f"{name}: {where}: array {key!r} holds {len(data)} bytes, its header "
                                     f"declares {nbytes}")
                arr = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
                out[key] = arr.copy() if not arr.flags.writeable else arr
    except InputError:
        raise
    except MemoryError:
        raise InputError(f"{name}: {where} is too large to read") from None
    except _DAMAGE as exc:
        raise InputError(f"{name}: cannot read {where} as an .npz archive ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split()) or 'damaged'})") from None
    return out


def npy_header(path: str | os.PathLike, name: str = "file") -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) of a ``.npy`` file from its header alone (its data is not read).

    Raises
    ------
    InputError
        Naming ``name`` and the file: missing, damaged header, object dtype.
    """
    p = Path(path)
    where = repr(str(p))
    if not p.is_file():
        raise InputError(f"{name}: no such file {where}")
    try:
        with open(p, "rb") as fh:
            shape, _fortran, dtype = _header(fh, f"{name}: {where}")
            _declared(shape, dtype)
    except InputError:
        raise
    except _DAMAGE as exc:
        raise InputError(f"{name}: cannot read {where} as a .npy file ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split()) or 'damaged'})") from None
    return shape, dtype


def read_npy(path: str | os.PathLike, name: str = "file", ndim: int | None = None,
             max_bytes: int = DEFAULT_MAX_BYTES) -> np.ndarray:
    """Read one ``.npy`` array, checking its header (dtype, declared size, axes) before its data.

    Raises
    ------
    InputError
        Naming ``name`` and the file, as ``read_npz``.
    """
    p = Path(path)
    where = repr(str(p))
    if not p.is_file():
        raise InputError(f"{name}: no such file {where}")
    try:
        with open(p, "rb") as fh:
            shape, fortran, dtype = _header(fh, f"{name}: {where}")
            nbytes = _declared(shape, dtype)
            _check(name, where, "array", shape, dtype, nbytes, max_bytes, None if ndim is None else {"array": ndim})
            data = fh.read(nbytes + 1)
    except InputError:
        raise
    except _DAMAGE as exc:
        raise InputError(f"{name}: cannot read {where} as a .npy file ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split()) or 'damaged'})") from None
    if len(data) != nbytes:
        raise InputError(f"{name}: {where} holds {len(data)} bytes of data, its header declares {nbytes}")
    arr = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    return arr.copy()


def map_npy(path: str | os.PathLike, name: str = "file", ndim: int | None = None,
            max_bytes: int = DEFAULT_MAX_BYTES) -> np.ndarray:
    """Map one ``.npy`` file into memory (copy on write), checked as :func:`read_npy` checks it.

    Nothing is read but the header: the pages come in from the file as they are touched, and the
    kernel may drop them again, so a large array costs resident memory only where it is used.
    Writing into the array changes this process's copy, never the file.

    Returns
    -------
    ndarray
        A plain ``ndarray`` view of the mapping (C or Fortran order as the file declares).

    Raises
    ------
    InputError
        Naming ``name`` and the file: missing, damaged, too large, the wrong number of axes, or a
        file shorter or longer than its header declares.
    """
    p = Path(path)
    where = repr(str(p))
    if not p.is_file():
        raise InputError(f"{name}: no such file {where}")
    try:
        with open(p, "rb") as fh:
            shape, _, dtype = _header(fh, f"{name}: {where}")
            nbytes = _declared(shape, dtype)
            _check(name, where, "array", shape, dtype, nbytes, max_bytes, None if ndim is None else {"array": ndim})
            offset = fh.tell()
        size = p.stat().st_size
        if size - offset != nbytes:
            raise InputError(f"{name}: {where} holds {size - offset} bytes of data, its header declares {nbytes}")
        return np.asarray(np.load(p, mmap_mode="c", allow_pickle=False))
    except InputError:
        raise
    except _DAMAGE as exc:
        raise InputError(f"{name}: cannot map {where} as a .npy file ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split()) or 'damaged'})") from None
