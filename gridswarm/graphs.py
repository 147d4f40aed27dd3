"""Communication graphs, built apart from dynamics (docs/style.md §3)."""

from __future__ import annotations

from collections.abc import Iterable

import networkx as nx
import numpy as np


def adjacency(n: int, kind: str, edges: Iterable[tuple[int, int]] = ()) -> np.ndarray:
    """(n, n) bool adjacency without self-loops; ``edges`` are 1-based undirected pairs for kind 'edges'."""
    if kind == "all":  # directly: networkx would build n(n−1)/2 edge objects (930 MB at n = 3 000)
        return ~np.eye(n, dtype=bool)
    if kind == "ring":
        graph = nx.cycle_graph(n)
    elif kind == "edges":
        graph = nx.Graph()
        graph.add_nodes_from(range(n))
        for a, b in edges:
            if not (1 <= a <= n and 1 <= b <= n) or a == b:
                raise ValueError(f"edge ({a}, {b}) must join two distinct agents in 1…{n}")
            graph.add_edge(a - 1, b - 1)
    else:
        raise ValueError(f"unknown graph kind {kind!r}; expected all, ring or edges")
    return nx.to_numpy_array(graph, nodelist=range(n), dtype=bool)
