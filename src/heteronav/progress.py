"""One progress-reporting hook for long work.

Algorithms take ``progress: ProgressHook | None`` and call it as ``progress(done, total, label)``.
They never print. The CLI passes a hook that drives a rich progress bar (see ``cli/_ui.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

ProgressHook = Callable[[int, int, str], None]
T = TypeVar("T")


def track(items: Iterable[T], total: int, label: str, progress: ProgressHook | None) -> Iterator[T]:
    """Yield ``items`` and report ``(done, total, label)`` after each one.

    Examples
    --------
    >>> seen = []
    >>> list(track([1, 2], 2, "demo", lambda d, t, l: seen.append(d)))
    [1, 2]
    >>> seen
    [0, 1, 2]
    """
    if progress is not None:
        progress(0, total, label)
    for i, item in enumerate(items):
        yield item
        if progress is not None:
            progress(i + 1, total, label)
