"""Terminal helpers shared by every command: one-line errors and a rich progress hook."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from heteronav.errors import HeteronavError
from heteronav.progress import ProgressHook

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on one line to stderr and exit with ``code``."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def cli_errors(func: Callable) -> Callable:
    """Decorator: turn heteronav's own errors (and any OSError) into one-line exits with code 2."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except HeteronavError as exc:
            fail(str(exc))
        except OSError as exc:  # any file-system or device error: one line, no traceback
            reason = exc.strerror or str(exc) or type(exc).__name__
            fail(f"{reason}: {exc.filename}" if exc.filename is not None else reason)
        except KeyboardInterrupt:
            fail("interrupted; no partial outputs were kept", 130)

    return wrapper


@contextmanager
def progress_bar(enabled: bool = True) -> Iterator[ProgressHook | None]:
    """Yield a progress hook ``(done, total, label)`` that drives a rich progress bar on stderr."""
    if not enabled or not sys.stderr.isatty() and not _force_progress():
        yield None
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=err_console, transient=False) as bar:
        tasks: dict[str, int] = {}

        def hook(done: int, total: int, label: str) -> None:
            if label not in tasks:
                tasks[label] = bar.add_task(label, total=total)
            bar.update(tasks[label], completed=done, total=total)

        yield hook


def _force_progress() -> bool:
    import os

    return os.environ.get("HETERONAV_PROGRESS", "") == "1"
