"""Terminal helpers shared by every command: one-line errors and a rich progress hook.

User data (paths, messages, values) never passes through Rich's markup parser: both consoles have
markup off, so a ``[`` in a path prints literally and ``pip install 'heteronav[geo]'`` keeps its
``[geo]``. Colour is given with ``styled()`` (Rich ``Text`` objects), never with markup tags.
"""

from __future__ import annotations

import functools
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.text import Text

from heteronav.errors import HeteronavError
from heteronav.progress import ProgressHook

console = Console(markup=False, highlight=False, emoji=False)
err_console = Console(stderr=True, markup=False, highlight=False, emoji=False)


def styled(*parts: str | tuple[str, str]) -> Text:
    """A line from plain strings and ``(text, style)`` pairs, e.g. ``styled("  ", ("ok", "green"))``.

    Nothing in ``parts`` is parsed as markup.
    """
    return Text.assemble(*parts)


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on one line to stderr and exit with ``code``.

    ``message`` is printed literally (no markup) with its line breaks folded, so it stays one line.
    """
    one_line = " ".join(str(message).split())
    err_console.print(styled(("error:", "bold red"), " ", one_line), soft_wrap=True)
    raise typer.Exit(code)


def _interrupted_message(terminated: bool) -> str:
    from heteronav.io.atomic import published

    what = "terminated" if terminated else "interrupted"
    done = published()
    if not done:
        return f"{what}; no output was written (every output folder and file was left as it was)"
    return f"{what}; completed before the interrupt: {', '.join(done)}; nothing else was written"


@contextmanager
def _interrupts_in_finalizers(caught: list) -> Iterator[None]:
    """An interrupt (SIGINT, or SIGTERM as ``Terminated``) whose handler runs inside a finalizer
    (``__del__``, a weakref callback) cannot propagate: Python prints it as "Exception ignored" with a
    traceback and goes on. For the block, such an interrupt is recorded in ``caught`` instead of
    printed, and delivered again a few milliseconds later (``_thread.interrupt_main`` from a timer
    thread, so that its handler runs in ordinary code and the block stops there, before it publishes
    anything); other unraisable errors print as usual. The timers are cancelled when the block ends.
    """
    import _thread

    from heteronav.io.atomic import Terminated

    previous = sys.unraisablehook
    timers: list[threading.Timer] = []
    lock = threading.Lock()
    closed = False

    def again(signum: int) -> None:
        with lock:
            if not closed:
                _thread.interrupt_main(signum)  # runs the Python handler; nothing if SIG_DFL/SIG_IGN

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            caught.append(unraisable.exc_value)
            signum = signal.SIGTERM if isinstance(unraisable.exc_value, Terminated) else signal.SIGINT
            timer = threading.Timer(0.005, again, (signum,))
            timer.daemon = True
            with lock:
                if not closed:
                    timers.append(timer)
                    timer.start()
        else:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        with lock:
            closed = True
        for timer in timers:
            timer.cancel()
        sys.unraisablehook = previous


def cli_errors(func: Callable) -> Callable:
    """Decorator: turn heteronav's own errors (and any OSError) into one-line exits with code 2.

    Also: SIGTERM becomes an interrupt for the command's duration (exit 143, Ctrl-C exits 130), and
    the message says which outputs were completed; a ``force=True`` keyword (the command's
    ``--force``) sets ``heteronav.io.atomic.overwrite`` for the call.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from heteronav.io.atomic import Terminated, overwrite, reset_journal, sigterm_as_interrupt

        reset_journal()
        swallowed: list[BaseException] = []
        try:  # a command's --force (its ``force`` parameter) lets its output folders replace foreign ones
            with sigterm_as_interrupt(), overwrite(kwargs.get("force") is True), _interrupts_in_finalizers(swallowed):
                result = func(*args, **kwargs)
            if swallowed:  # the signal landed in a finalizer, which cannot raise: act on it now
                raise swallowed[0]
            return result
        except HeteronavError as exc:
            fail(str(exc))
        except OSError as exc:  # any file-system or device error: one line, no traceback
            reason = exc.strerror or str(exc) or type(exc).__name__
            fail(f"{reason}: {exc.filename}" if exc.filename is not None else reason)
        except Terminated:
            fail(_interrupted_message(True), 143)
        except KeyboardInterrupt:
            fail(_interrupted_message(False), 130)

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
