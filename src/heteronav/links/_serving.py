"""The serving loop the robot emulators share: a background thread that polls until stopped."""

from __future__ import annotations

import threading


class ServingLoop:
    """Mixin: ``start``/``stop``/context manager/``serve_forever`` around the subclass's ``poll()``.

    The subclass sets ``self._stop = threading.Event()``, ``self._thread = None``,
    ``self._wall0 = None`` and ``self.clock`` (a wall clock [s]) in its ``__init__``, implements
    ``poll()`` (one loop iteration) and ``_close()`` (release its sockets).
    """

    _thread_name = "emulator"
    _stop: threading.Event
    _thread: threading.Thread | None
    _wall0: float | None

    def poll(self) -> None:  # pragma: no cover - the subclass's
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover - the subclass's
        raise NotImplementedError

    def start(self):
        """Serve in a background (daemon) thread; returns self."""
        self._thread = threading.Thread(target=self.serve_forever, name=self._thread_name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving (waits up to 5 s for the thread) and close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve_forever(self, duration_s: float | None = None) -> None:
        """Run :meth:`poll` until :meth:`stop` (or for ``duration_s`` of wall time)."""
        self._wall0 = self.clock()
        end = None if duration_s is None else self._wall0 + duration_s
        while not self._stop.is_set() and (end is None or self.clock() < end):
            self.poll()
