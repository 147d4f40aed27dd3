"""Communication graphs, built apart from dynamics: who listens to whom, without self-loops.

A `Listens` is an (n, n) bool matrix that need not exist whole: a process of a shard host asks for its own rows
only (`Listens.rows`), so an all-to-all graph of 10 000 agents costs each process its rows (2 000 × 10 000 bool:
20 MB), not 100 MB, and a sparse one its edges. `Complete` writes rows on demand, `Sparse` keeps the edges
(compressed rows, as scipy's CSR does: two numpy arrays), `Dense` wraps a matrix a family computed (an admittance
pattern, a small network). Every agent process imports this module, so it imports neither scipy.sparse nor
networkx up front: 21 and 18 MB of every process's memory, for a few index operations.

Regular structures are written straight into index arrays; networkx is used only where it adds something (a
seeded random regular graph), never to enumerate the n(n−1)/2 edges of a complete graph (930 MB at n = 3 000).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable
from typing import Any

import numpy as np

KINDS = ("all", "ring", "lattice", "random_regular", "edges")


class Listens(ABC):
    """``L[i, j]`` True when agent i uses agent j's messages. Indexed by rows as numpy indexes the first axis, it
    gives them as dense bool: ``L[rows]`` and ``L[i:i + 1]`` (rows, n), ``L[i]`` (n,)."""

    def __init__(self, n: int) -> None:
        self.n = n

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n, self.n)

    @abstractmethod
    def rows(self, idx: np.ndarray) -> np.ndarray:
        """(len(idx), n) bool: the rows ``idx`` (an int index array), written anew on each call."""

    @abstractmethod
    def degree(self) -> np.ndarray:
        """(n,) int: how many agents each one listens to."""

    def dense(self) -> np.ndarray:
        """The whole (n, n) matrix: for runners that hold every row anyway (the engine, a network plan)."""
        return self.rows(np.arange(self.n))

    def __getitem__(self, rows: Any) -> np.ndarray:
        if isinstance(rows, tuple):
            raise TypeError("Listens is indexed by rows only: L[rows], then index the columns of the result")
        idx = np.arange(self.n)[rows]
        return self.rows(idx) if idx.ndim else self.rows(idx[None])[0]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n={self.n})"


class Complete(Listens):
    """Everyone listens to everyone else."""

    def rows(self, idx: np.ndarray) -> np.ndarray:
        out = np.ones((idx.size, self.n), dtype=bool)
        out[np.arange(idx.size), idx] = False
        return out

    def degree(self) -> np.ndarray:
        return np.full(self.n, self.n - 1)


class Sparse(Listens):
    """A graph held as its edges, by compressed rows: row i listens to ``indices[indptr[i]:indptr[i + 1]]``."""

    def __init__(self, n: int, indptr: np.ndarray, indices: np.ndarray) -> None:
        super().__init__(n)
        self.indptr, self.indices = indptr, indices

    @classmethod
    def of_pairs(cls, n: int, dst: np.ndarray, src: np.ndarray) -> Sparse:
        """dst listens to src for each pair (duplicates merge)."""
        flat = np.unique(np.asarray(dst, dtype=np.int64) * n + np.asarray(src, dtype=np.int64))  # sorted by row
        indptr = np.searchsorted(flat // n, np.arange(n + 1)) if n else np.zeros(1, dtype=np.int64)
        return cls(n, indptr, flat % n)

    def rows(self, idx: np.ndarray) -> np.ndarray:
        out = np.zeros((idx.size, self.n), dtype=bool)
        starts, counts = self.indptr[idx], np.diff(self.indptr)[idx]
        which = np.repeat(np.arange(idx.size), counts)  # output row of each edge taken
        offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)  # its place in its row
        out[which, self.indices[np.repeat(starts, counts) + offset]] = True
        return out

    def degree(self) -> np.ndarray:
        return np.diff(self.indptr)


class Dense(Listens):
    """A matrix computed whole by the family."""

    def __init__(self, matrix: np.ndarray) -> None:
        if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
            raise ValueError(f"a listens matrix must be square, not of shape {matrix.shape}")
        super().__init__(matrix.shape[0])
        self.matrix = np.asarray(matrix, dtype=bool)

    def rows(self, idx: np.ndarray) -> np.ndarray:
        return self.matrix[idx]

    def degree(self) -> np.ndarray:
        return self.matrix.sum(axis=1)


def nobody(n: int) -> Listens:
    """No agent listens to another."""
    return Sparse(n, np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64))


def listens(n: int, kind: str, edges: Iterable[tuple[int, int]] = (), degree: int = 2, seed: int = 0) -> Listens:
    """The graph on agents 1…n: ``all`` complete; ``ring`` a cycle; ``lattice`` each agent linked to its
    ``degree``/2 nearest on either side of a ring; ``random_regular`` a random ``degree``-regular graph drawn with
    ``seed``; ``edges`` the given 1-based undirected pairs."""
    if kind == "all":
        return Complete(n)
    if kind == "ring":
        return ring_lattice(n, 1) if n > 2 else Complete(n)
    if kind == "lattice":
        return ring_lattice(n, degree // 2)
    if kind == "random_regular":
        import networkx as nx  # here only: see the module's docstring

        pairs = np.array(nx.random_regular_graph(degree, n, seed=seed).edges(), dtype=np.int64).reshape(-1, 2)
        return _undirected(n, pairs[:, 0], pairs[:, 1])
    if kind == "edges":
        pairs = np.array(list(edges), dtype=np.int64).reshape(-1, 2)
        for a, b in pairs.tolist():
            if not (1 <= a <= n and 1 <= b <= n) or a == b:
                raise ValueError(f"edge ({a}, {b}) must join two distinct agents in 1…{n}")
        return _undirected(n, pairs[:, 0] - 1, pairs[:, 1] - 1)
    raise ValueError(f"unknown graph kind {kind!r}; expected one of {', '.join(KINDS)}")


def adjacency(n: int, kind: str, edges: Iterable[tuple[int, int]] = (), degree: int = 2, seed: int = 0) -> np.ndarray:
    """`listens` as a dense (n, n) bool matrix, for models that need the whole graph (small networks)."""
    return listens(n, kind, edges, degree, seed).dense()


def ring_lattice(n: int, reach: int) -> Listens:
    """Each agent linked to the ``reach`` nearest on either side of a ring (networkx's Watts–Strogatz graph
    without rewiring)."""
    i = np.arange(n)
    ahead = np.concatenate([(i + j) % n for j in range(1, reach + 1)]) if reach > 0 else i[:0]
    behind = np.tile(i, reach)
    return _undirected(n, behind, ahead)


def _undirected(n: int, a: np.ndarray, b: np.ndarray) -> Sparse:
    return Sparse.of_pairs(n, np.concatenate([a, b]), np.concatenate([b, a]))
