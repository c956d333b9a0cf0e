"""Readers for planning maps: MovingAI ``.map`` and ``.scen`` files, occupancy images, terrain maps.

MovingAI format (Sturtevant 2012): four header lines ``type octile``, ``height H``, ``width W``,
``map``, then H rows of W characters; ``.``, ``G`` and ``S`` are passable, every other character
(``@``, ``O``, ``T``, ``W``) is not. Row 0 is the top. Scenario lines are tab-separated: bucket,
map, width, height, start x (column), start y (row), goal x, goal y, optimal octile length.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from heteronav.errors import InputError
from heteronav.planning.gridmap import DEFAULT_OCCUPANCY_THRESHOLD, GridMap

#: Characters that MovingAI marks passable.
MOVINGAI_PASSABLE = frozenset(".GS")


@dataclass(frozen=True)
class Scenario:
    """One MovingAI query.

    Attributes
    ----------
    bucket : int
    start : (int, int)
        Start cell (row, col).
    goal : (int, int)
        Goal cell (row, col).
    optimal_length : float
        Optimal 8-connected, no-corner-cutting length [cells].
    """

    bucket: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float


def parse_movingai_map(text: str, name: str = "map") -> np.ndarray:
    """Parse the text of a ``.map`` file into an (H, W) bool passable mask.

    Examples
    --------
    >>> parse_movingai_map("type octile\\nheight 2\\nwidth 3\\nmap\\n.@.\\n..T\\n").astype(int).tolist()
    [[1, 0, 1], [1, 1, 0]]
    """
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        i += 1
    try:
        h, w = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise InputError(f"{name}: not a MovingAI map (missing 'height'/'width'/'map' header)") from None
    if h < 1 or w < 1:
        raise InputError(f"{name}: expected height and width >= 1, got {h} x {w}")
    rows = lines[i + 1:i + 1 + h]
    if len(rows) != h or any(len(r) < w for r in rows):
        raise InputError(f"{name}: expected {h} rows of {w} characters after the header")
    chars = np.array([list(r[:w]) for r in rows])
    return np.isin(chars, list(MOVINGAI_PASSABLE))


def read_movingai_map(path) -> GridMap:
    """Read a MovingAI ``.map`` file as a :class:`GridMap` (1 m cells, origin at cell (0, 0))."""
    p = FsPath(path)
    if not p.is_file():
        raise InputError(f"map: no such file {str(p)!r}")
    passable = parse_movingai_map(p.read_text(encoding="ascii", errors="replace"), f"map {p.name}")
    return GridMap.from_blocked(~passable, 1.0, (0.0, 0.0))


def read_scenarios(path) -> list[Scenario]:
    """Read a MovingAI ``.scen`` file (version 1) into scenarios."""
    p = FsPath(path)
    if not p.is_file():
        raise InputError(f"scen: no such file {str(p)!r}")
    out = []
    for k, line in enumerate(p.read_text(encoding="ascii", errors="replace").splitlines()):
        if not line.strip() or line.lower().startswith("version"):
            continue
        f = line.split("\t")
        if len(f) < 9:
            f = line.split()
        try:
            out.append(Scenario(int(f[0]), (int(f[5]), int(f[4])), (int(f[7]), int(f[6])), float(f[8])))
        except (IndexError, ValueError):
            raise InputError(f"scen: line {k + 1} of {p.name} is not a MovingAI scenario line") from None
    return out


def read_occupancy_image(path, resolution_m: float = 1.0, threshold: float = DEFAULT_OCCUPANCY_THRESHOLD) -> GridMap:
    """Read a PNG (or any OpenCV image) as an occupancy map: dark pixels are obstacles."""
    from heteronav.io.atomic import read_image

    return GridMap.from_occupancy_image(read_image(path, "map", grey=True), resolution_m, threshold=threshold)


def read_terrain_map(path, use_cost: bool = True) -> GridMap:
    """Read a terrain map written by :meth:`TerrainMap.save_npz` as a :class:`GridMap`."""
    from heteronav.mapping.terrain import TerrainMap

    p = FsPath(path)
    if not p.is_file():
        raise InputError(f"map: no such file {str(p)!r}")
    return GridMap.from_terrain(TerrainMap.load_npz(p), use_cost=use_cost)
