"""heteronav: vision-based navigation of a heterogeneous UAV + UGV team.

Subpackages follow the data flow (see ``docs/architecture.md``):
``geometry`` <- ``sim``, ``perception``, ``mapping``, ``planning``, ``vehicles`` <- ``mission`` <- ``cli``.
"""

from heteronav.errors import HeteronavError, InputError

__version__ = "0.1.0"
__all__ = ["HeteronavError", "InputError", "__version__"]
