"""Validation helpers for public boundaries.

Each raises :class:`heteronav.errors.InputError` with a one-line message that names the argument and
shows what was expected and what was given. Internal code trusts its inputs and does not re-check.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from heteronav.errors import InputError


def as_array(name: str, value, shape: Sequence[int | None], dtype=np.float64) -> np.ndarray:
    """Convert ``value`` to an array and check its shape.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array_like
        The value to check.
    shape : sequence of int or None
        Expected shape; ``None`` matches any length on that axis.
    dtype : numpy dtype, optional
        Target dtype (default float64).

    Returns
    -------
    numpy.ndarray
        The converted array.

    Raises
    ------
    InputError
        If the value cannot be converted, has the wrong number of axes or a wrong length.

    Examples
    --------
    >>> as_array("points", [[1, 2, 3]], (None, 3)).shape
    (1, 3)
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot convert to a {np.dtype(dtype).name} array ({exc})") from None
    parts = ["N" if s is None else str(s) for s in shape]
    expected = "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise InputError(f"{name}: expected shape {expected}, got {arr.shape}")
    return arr


def finite(name: str, arr: np.ndarray) -> np.ndarray:
    """Raise if ``arr`` holds NaN or infinity; return it unchanged otherwise."""
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(np.atleast_1d(arr)))
        raise InputError(f"{name}: expected finite values, got NaN or inf at index {tuple(bad[0])}")
    return arr


def in_range(name: str, value: float, low: float | None = None, high: float | None = None,
             *, low_open: bool = False, high_open: bool = False) -> float:
    """Check that a scalar lies in a range and return it as a float.

    Examples
    --------
    >>> in_range("overlap", 0.6, 0.0, 1.0, low_open=True, high_open=True)
    0.6
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    ok = np.isfinite(v)
    if low is not None:
        ok = ok and (v > low if low_open else v >= low)
    if high is not None:
        ok = ok and (v < high if high_open else v <= high)
    if not ok:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        interval = f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"
        raise InputError(f"{name}: expected a value in {interval}, got {value!r}")
    return v


def positive(name: str, value: float) -> float:
    """Check that a scalar is finite and > 0."""
    return in_range(name, value, 0.0, None, low_open=True)


def whole_number(name: str, value, low: int = 1, high: int | None = None) -> int:
    """Check that a scalar is a whole number in ``[low, high]`` and return it as an int.

    Examples
    --------
    >>> whole_number("k", 8.0)
    8
    """
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name}: expected a whole number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a whole number, got {value!r}") from None
    if not np.isfinite(v) or v != int(v):
        raise InputError(f"{name}: expected a whole number, got {value!r}")
    if v < low or (high is not None and v > high):
        span = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise InputError(f"{name}: expected a whole number {span}, got {value!r}")
    return int(v)


def image(name: str, value, channels: int | None = None) -> np.ndarray:
    """Check an image array: 2-D (H, W) or 3-D (H, W, C) with optional fixed C."""
    arr = np.asarray(value)
    if arr.ndim not in (2, 3) or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(f"{name}: expected an image of shape (H, W) or (H, W, C), got {arr.shape}")
    if channels is not None:
        c = 1 if arr.ndim == 2 else arr.shape[2]
        if c != channels:
            raise InputError(f"{name}: expected {channels} channel(s), got {c}")
    return arr


def as_rng(name: str, rng) -> np.random.Generator:
    """A ``numpy.random.Generator`` from a Generator, a seed (a whole number >= 0) or None.

    Examples
    --------
    >>> bool(as_rng("rng", 3).integers(10) == np.random.default_rng(3).integers(10))
    True
    """
    if rng is None or isinstance(rng, np.random.Generator):
        return np.random.default_rng(rng)
    if isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng)
    return np.random.default_rng(whole_number(name, rng, 0))
