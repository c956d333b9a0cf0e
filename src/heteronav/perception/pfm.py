"""Portable Float Map (PFM) files: float32 disparity maps, as Middlebury 2014 ships them.

A PFM file is a text header (``Pf`` grey or ``PF`` colour, ``width height``, a scale whose sign
gives the byte order: negative = little-endian) followed by float32 rows stored **bottom to top**.
Middlebury marks unknown disparities with ``inf``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_path


def read_pfm(path, name: str = "path") -> np.ndarray:
    """Read a grey PFM file.

    Parameters
    ----------
    path : str or Path
        The file.
    name : str
        Argument name for error messages.

    Returns
    -------
    (H, W) float32 ndarray
        Values with row 0 at the top (the file's last row).

    Raises
    ------
    InputError
        If the file is missing, not a PFM, colour, or truncated.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{name}: no such file {str(p)!r}")
    data = p.read_bytes()
    parts: list[bytes] = []
    pos = 0
    while len(parts) < 4 and pos < len(data):
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        parts.append(data[start:pos])
    pos += 1  # exactly one whitespace byte after the scale
    if len(parts) < 4 or parts[0] not in (b"Pf", b"PF"):
        raise InputError(f"{name}: {str(p)!r} is not a PFM file")
    if parts[0] == b"PF":
        raise InputError(f"{name}: {str(p)!r} is a colour PFM; expected grey (Pf)")
    try:
        w, h, scale = int(parts[1]), int(parts[2]), float(parts[3])
    except ValueError:
        raise InputError(f"{name}: {str(p)!r} has a malformed PFM header") from None
    dtype = "<f4" if scale < 0 else ">f4"
    n = w * h
    if w <= 0 or h <= 0 or len(data) - pos < 4 * n:
        raise InputError(f"{name}: {str(p)!r} is truncated (expected {w}x{h} floats)")
    arr = np.frombuffer(data, dtype=dtype, count=n, offset=pos).reshape(h, w)
    return np.ascontiguousarray(arr[::-1]).astype(np.float32)


def write_pfm(path, values: np.ndarray) -> Path:
    """Write a (H, W) float array as a little-endian grey PFM file, atomically.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp(); f = os.path.join(d, "x.pfm")
    >>> _ = write_pfm(f, np.array([[1.0, np.inf], [2.5, 3.0]]))
    >>> read_pfm(f).tolist()
    [[1.0, inf], [2.5, 3.0]]
    """
    v = np.asarray(values, dtype=np.float32)
    if v.ndim != 2:
        raise InputError(f"values: expected shape (H, W), got {v.shape}")
    header = f"Pf\n{v.shape[1]} {v.shape[0]}\n-1\n".encode("ascii")
    with atomic_path(path) as tmp:
        tmp.write_bytes(header + np.ascontiguousarray(v[::-1]).astype("<f4").tobytes())
    return Path(path)
