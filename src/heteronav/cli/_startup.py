"""Interrupts while the ``heteronav`` program is still starting (importing its modules).

Before a command runs, a Ctrl-C would end the interpreter with a ``KeyboardInterrupt`` traceback.
When (and only when) the process is the ``heteronav`` console script, :func:`install` makes SIGINT
end it at once with one line and exit code 130; nothing has been written at that point.
:func:`restore` gives SIGINT back to Python (``KeyboardInterrupt``) just before the command runs,
where ``cli_errors`` handles it. :func:`finishing` ignores SIGINT and SIGTERM once the command has
returned (its outputs are published or it has failed with its message): a signal during the
interpreter's last fraction of a second (worker pools and modules torn down) would otherwise end it
by the signal (exit -2) or print a traceback from an exit handler. Importing :mod:`heteronav.cli` as a
library changes nothing.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

_MESSAGE = b"error: interrupted while starting; nothing was written\n"


def _quiet_exit(signum, frame) -> None:  # pragma: no cover - runs in a child process
    os.write(2, _MESSAGE)
    os._exit(130)


def _is_console_script() -> bool:
    main = sys.modules.get("__main__")
    return os.path.basename(getattr(main, "__file__", "") or "") in ("heteronav", "heteronav-script.py")


def install() -> None:
    """In the console script only: SIGINT exits quietly (130) until :func:`restore`."""
    if (_is_console_script() and threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
        signal.signal(signal.SIGINT, _quiet_exit)


def restore() -> None:
    """SIGINT raises ``KeyboardInterrupt`` again (if :func:`install` had changed it)."""
    if signal.getsignal(signal.SIGINT) is _quiet_exit:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def finishing() -> None:
    """In the console script only: the command has returned; SIGINT and SIGTERM no longer interrupt
    the interpreter's exit (SIGKILL still does)."""
    if _is_console_script() and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
