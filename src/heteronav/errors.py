"""Exception types shared by every stage.

``InputError`` is raised at a public boundary for bad input. It is a ``ValueError``, and its message
is one line that names the offending argument; the CLI prints it and exits non-zero.
"""


class HeteronavError(Exception):
    """Base class of every error heteronav raises on purpose."""


class InputError(HeteronavError, ValueError):
    """Bad input at a public boundary: wrong shape, range, file or value.

    The message names the argument, e.g. ``"overlap: expected a value in (0, 1), got 1.2"``.
    """


class MissingExtraError(HeteronavError, ImportError):
    """An optional dependency is missing; the message names the extra to install."""

    def __init__(self, package: str, extra: str) -> None:
        super().__init__(
            f"{package} is not installed: install the optional extra with "
            f"`pip install 'heteronav[{extra}]'`"
        )
        self.package = package
        self.extra = extra
