"""Graphs of views: connected groups (union-find) and a maximum spanning tree (Prim).

The one union-find and the one spanning tree of the package; registration, the telemetry check and
anything else that joins views by pairwise evidence use these.
"""

from __future__ import annotations

from collections.abc import Iterable


class UnionFind:
    """Disjoint sets over ``0 .. n-1`` with path halving.

    Examples
    --------
    >>> u = UnionFind(4)
    >>> u.union(0, 1); u.union(2, 3); u.union(1, 3)
    >>> u.find(0) == u.find(2)
    True
    """

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        """Representative of ``a``'s set."""
        p = self.parent
        while p[a] != a:
            p[a] = p[p[a]]
            a = p[a]
        return a

    def union(self, a: int, b: int) -> None:
        """Join the sets of ``a`` and ``b``."""
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[ra] = rb


def components(n: int, edges: Iterable[tuple[int, int]]) -> list[list[int]]:
    """Connected groups of ``0 .. n-1`` under ``edges`` (singletons included), largest first.

    Ties keep the order of the smallest member, so the result is deterministic.
    """
    uf = UnionFind(n)
    for a, b in edges:
        uf.union(a, b)
    groups: dict[int, list[int]] = {}
    for k in range(n):
        groups.setdefault(uf.find(k), []).append(k)
    return sorted(groups.values(), key=lambda g: (-len(g), g[0]))


def spanning_order(nodes: Iterable[int], edges: Iterable[tuple[float, int, int, object]], root: int | None = None):
    """Prim's maximum spanning forest, in the order the nodes join it.

    Parameters
    ----------
    nodes : iterable of int
    edges : iterable of (weight, a, b, data)
        Undirected; ``data`` travels with the edge as given for ``a -> b``.
    root : int, optional
        First node; default: the node with the largest summed edge weight.

    Yields
    ------
    (root, parent, child, data, reversed) : tuple
        The root of each tree first, with ``parent = None``, ``data = None``; then every node that
        joins it, along the strongest edge out of the tree, with that edge's ``data`` and whether
        the edge was given the other way round (``(w, child, parent, data)``).
    """
    nodes = list(nodes)
    adj: dict[int, list] = {k: [] for k in nodes}
    strength = {k: 0.0 for k in nodes}
    for w, a, b, d in edges:
        if a in adj and b in adj:
            adj[a].append((w, b, d, False))
            adj[b].append((w, a, d, True))
            strength[a] += w
            strength[b] += w
    placed: set[int] = set()
    order = sorted(nodes, key=lambda k: -strength[k])
    if root is not None and root in adj:
        order.remove(root)
        order.insert(0, root)
    for r in order:
        if r in placed:
            continue
        placed.add(r)
        yield r, None, r, None, False
        while True:
            best = None
            for a in placed:
                for w, b, d, rev in adj[a]:
                    if b not in placed and (best is None or w > best[0]):
                        best = (w, a, b, d, rev)
            if best is None:
                break
            w, a, b, d, rev = best
            placed.add(b)
            yield r, a, b, d, rev


__all__ = ["UnionFind", "components", "spanning_order"]
