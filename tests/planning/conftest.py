"""Shared fixtures for the planning tests: small synthetic maps and the shared MovingAI data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from heteronav.planning import GridMap

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
MOVINGAI = DATA / "movingai"


def _find_movingai() -> Path | None:
    for cand in (MOVINGAI, Path("/work/shared/data/movingai")):
        if cand.is_dir() and any(cand.glob("*.map")):
            return cand.resolve()
    return None


@pytest.fixture(scope="session")
def movingai_dir() -> Path:
    d = _find_movingai()
    if d is None:
        pytest.skip("MovingAI data not found at ../shared/data/movingai (shared data folder absent)")
    return d


@pytest.fixture()
def wall_map() -> GridMap:
    """60 x 80 map at 0.1 m/cell with a vertical wall (gap at the bottom) and a horizontal bar."""
    b = np.zeros((60, 80), bool)
    b[0:50, 30:35] = True
    b[20:25, 50:75] = True
    return GridMap.from_blocked(b, 0.1, (0.0, 6.0))
