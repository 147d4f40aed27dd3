"""Communication graphs, built apart from dynamics: dense (n, n) bool adjacency matrices without self-loops.

Regular structures are written straight into the matrix; networkx is used only where it adds something (a
seeded random regular graph), never to enumerate the n(n−1)/2 edges of a complete graph (930 MB at n = 3 000).
"""

from __future__ import annotations

from collections.abc import Iterable

import networkx as nx
import numpy as np

KINDS = ("all", "ring", "lattice", "random_regular", "edges")


def adjacency(n: int, kind: str, edges: Iterable[tuple[int, int]] = (), degree: int = 2, seed: int = 0) -> np.ndarray:
    """(n, n) bool adjacency of a graph on agents 1…n: ``all`` complete; ``ring`` a cycle; ``lattice`` each agent
    linked to its ``degree``/2 nearest on either side of a ring; ``random_regular`` a random ``degree``-regular
    graph drawn with ``seed``; ``edges`` the given 1-based undirected pairs."""
    if kind == "all":
        return ~np.eye(n, dtype=bool)
    if kind == "ring":
        return ring_lattice(n, 1) if n > 2 else adjacency(n, "all")
    if kind == "lattice":
        return ring_lattice(n, degree // 2)
    if kind == "random_regular":
        return nx.to_numpy_array(nx.random_regular_graph(degree, n, seed=seed), nodelist=range(n), dtype=bool)
    if kind == "edges":
        out = np.zeros((n, n), dtype=bool)
        for a, b in edges:
            if not (1 <= a <= n and 1 <= b <= n) or a == b:
                raise ValueError(f"edge ({a}, {b}) must join two distinct agents in 1…{n}")
            out[a - 1, b - 1] = out[b - 1, a - 1] = True
        return out
    raise ValueError(f"unknown graph kind {kind!r}; expected one of {', '.join(KINDS)}")


def ring_lattice(n: int, reach: int) -> np.ndarray:
    """Each agent linked to the ``reach`` nearest on either side of a ring (networkx's Watts–Strogatz graph
    without rewiring)."""
    out = np.zeros((n, n), dtype=bool)
    i = np.arange(n)
    for j in range(1, reach + 1):
        out[i, (i + j) % n] = out[(i + j) % n, i] = True
    return out
