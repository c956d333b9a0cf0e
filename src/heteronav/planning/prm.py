"""Probabilistic roadmap (PRM): random free nodes, k-nearest or radius connections, Dijkstra.

The connection radius follows the thesis's eqs. 2.1-2.2 (Karaman & Frazzoli's PRM*), written
correctly: ``r = gamma * (log(n) / n) ** (1 / d)`` with
``gamma = 2 * (1 + 1/d) ** (1/d) * (mu_free / zeta_d) ** (1/d)`` (d = 2, zeta_2 = pi, mu_free the
free area in cells). The thesis prints ``log(n) ** (1/d) / n``, which shrinks far too fast.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from heteronav.checks import positive, whole_number
from heteronav.errors import InputError
from heteronav.planning._los import segments_free, sight_eps
from heteronav.planning._raw import Raw
from heteronav.planning._sampling import as_rng, graph_shortest_path
from heteronav.planning.gridmap import GridMap

#: Most samples a run may ask for (memory is allocated up front).
MAX_SAMPLES = 10_000_000


def prm_radius_cells(n: int, free_cells: float, d: int = 2) -> float:
    """PRM* connection radius [cells] for ``n`` nodes in ``free_cells`` of free area (eqs. 2.1-2.2).

    Examples
    --------
    >>> round(prm_radius_cells(100, 10000.0), 2)
    29.66
    """
    zeta = math.pi if d == 2 else math.pi ** (d / 2) / math.gamma(d / 2 + 1)
    gamma = 2.0 * (1.0 + 1.0 / d) ** (1.0 / d) * (free_cells / zeta) ** (1.0 / d)
    return gamma * (math.log(n) / n) ** (1.0 / d)


def plan_prm(gmap: GridMap, start, goal, *, n_samples: int = 500, connection: str = "k", k: int = 10,
             radius_cells: float | None = None, rng=None, cut_corners: bool = False) -> Raw:
    """PRM on the free cells.

    Parameters
    ----------
    gmap : GridMap
    start, goal : (int, int)
        Passable cells; both join the roadmap like samples.
    n_samples : int
        Random nodes, drawn without replacement among the passable cell centres.
    connection : {"k", "radius"}
        Connect each node to its ``k`` nearest neighbours, or to every node within the radius.
    k : int
        Neighbours per node for ``connection="k"``.
    radius_cells : float, optional
        Radius [cells] for ``connection="radius"``; default eqs. 2.1-2.2 (:func:`prm_radius_cells`).
    rng : None, int or numpy.random.Generator
        Randomness; never the global state.
    cut_corners : bool
        Lenient edge check (see :mod:`heteronav.planning._los`).

    Returns
    -------
    Raw
        Shortest roadmap path; ``cells=None`` when the roadmap does not connect start and goal.
    """
    gen = as_rng(rng)
    n_samples = whole_number("n_samples", n_samples, 1, MAX_SAMPLES)
    if connection not in ("k", "radius"):
        raise InputError(f"connection: expected 'k' or 'radius', got {connection!r}")
    k = whole_number("k", k)
    free = np.flatnonzero(gmap.passable.ravel())
    n = min(n_samples, free.size)
    pick = gen.choice(free.size, size=n, replace=False)
    cols = gmap.shape[1]
    idx = free[pick]
    nodes = np.concatenate([np.array([start, goal], np.float64),
                            np.stack([idx // cols, idx % cols], axis=1).astype(np.float64)])
    tree = cKDTree(nodes)
    if connection == "k":
        kk = min(k + 1, len(nodes))
        _, nb = tree.query(nodes, k=kk)
        pairs = np.stack([np.repeat(np.arange(len(nodes)), kk - 1), nb[:, 1:].ravel()], axis=1)
        radius = None
    else:
        radius = prm_radius_cells(len(nodes), float(free.size)) if radius_cells is None else positive("radius_cells", radius_cells)
        pairs = tree.query_pairs(radius, output_type="ndarray")
    pairs = np.unique(np.sort(pairs, axis=1), axis=0) if len(pairs) else np.zeros((0, 2), np.int64)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    eps = sight_eps(cut_corners)
    ok = segments_free(gmap.passable, nodes[pairs[:, 0]], nodes[pairs[:, 1]], eps) if len(pairs) else np.zeros(0, bool)
    edges = pairs[ok]
    w = np.hypot(*(nodes[edges[:, 0]] - nodes[edges[:, 1]]).T) if len(edges) else np.zeros(0)
    params = {"n_samples": n_samples, "connection": connection, "k": k, "radius_cells": radius,
              "cut_corners": bool(cut_corners), "edges": int(len(edges))}
    seq, _ = graph_shortest_path(len(nodes), edges, w, 0, 1)
    if seq is None:
        return Raw(None, None, len(nodes), params,
                   detail=f"the roadmap of {n} samples does not connect start and goal (try more samples)")
    return Raw(nodes[seq], None, len(nodes), params)
