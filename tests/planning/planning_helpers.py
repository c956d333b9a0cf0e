"""Independent reference computations for the planning tests."""

from __future__ import annotations

import numpy as np


def brute_force_inflate(blocked: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells whose centre is within radius of an obstacle centre, by exhaustive distances."""
    obs = np.argwhere(blocked)
    rr, cc = np.indices(blocked.shape)
    out = np.zeros_like(blocked)
    for r, c in obs:
        out |= (rr - r) ** 2 + (cc - c) ** 2 <= radius_cells ** 2 + 1e-9
    return out
