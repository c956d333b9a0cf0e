"""Shared helpers for benchmark scripts: machine description and atomic result writing."""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """What the figures were measured on."""
    import numba
    import numpy

    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count(),
            "numpy": numpy.__version__, "numba": numba.__version__, "load_avg_1m_at_start": round(load[0], 2)}


def write_results(name: str, data: dict, markdown: str) -> tuple[Path, Path]:
    """Write ``results/<name>.json`` and ``results/<name>.md`` atomically."""
    from heteronav.io.atomic import write_json, write_text

    RESULTS.mkdir(parents=True, exist_ok=True)
    return write_json(RESULTS / f"{name}.json", data), write_text(RESULTS / f"{name}.md", markdown)


def seed_list(text: str) -> tuple[int, ...]:
    """Seeds from a ``--seeds`` option: ``"0-11"``, ``"0,5,8"`` or both (``"0-3,9"``)."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return tuple(out)
