"""Helpers shared by the sampling and graph planners (not by the validator)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from heteronav.errors import InputError


def as_rng(rng) -> np.random.Generator:
    """A Generator from ``None``, an int seed or a Generator (never the global state)."""
    if rng is None or isinstance(rng, (int, np.integer)) or isinstance(rng, np.random.Generator):
        if isinstance(rng, (int, np.integer)) and rng < 0:
            raise InputError(f"rng: expected a seed >= 0, got {rng}")
        return np.random.default_rng(rng)
    raise InputError(f"rng: expected None, an int seed or a numpy Generator, got {type(rng).__name__}")


def graph_shortest_path(n_nodes: int, edges: np.ndarray, weights: np.ndarray, source: int, target: int):
    """Dijkstra on an undirected graph.

    Parameters
    ----------
    n_nodes : int
    edges : (M, 2) int ndarray
        Node pairs.
    weights : (M,) float ndarray
        Edge weights > 0.
    source, target : int

    Returns
    -------
    list of int or None
        Node sequence from source to target, or None if disconnected.
    float
        Path weight (inf if disconnected).
    """
    if len(edges) == 0:
        return (None, np.inf) if source != target else ([source], 0.0)
    w = np.maximum(np.asarray(weights, np.float64), 1e-12)
    m = coo_matrix((np.concatenate([w, w]), (np.concatenate([edges[:, 0], edges[:, 1]]),
                                             np.concatenate([edges[:, 1], edges[:, 0]]))),
                   shape=(n_nodes, n_nodes)).tocsr()
    dist, pred = dijkstra(m, directed=True, indices=source, return_predecessors=True)
    if not np.isfinite(dist[target]):
        return None, np.inf
    seq = [target]
    while seq[-1] != source:
        seq.append(int(pred[seq[-1]]))
    return seq[::-1], float(dist[target])
