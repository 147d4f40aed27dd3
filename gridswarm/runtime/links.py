"""Link statistics, measured at the receiver: received, lost (seq gaps), duplicated, reordered, delay."""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

# np.percentile imports numpy.ma on its first call: 8 ms alone, 25–60 ms when every agent of a swarm makes its first
# link report in the same real-time step — late, all of them. Imported with the agent, before the run, instead.
import numpy.ma

_DELAY_WINDOW = 2048  # delays kept per link for the percentiles
ENTRY_FLOOR_BYTES = 32  # the least one sender's entry of a report takes besides its name's bytes: msgpack's str
# header (1), four ints (≥ 1 each), three float64 (9 each)


@dataclass(slots=True)
class LinkStats:
    """One incoming link (delay = when the value became usable − sender's t_pub)."""

    received: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    max_seq: int = -1
    # a ring of the last delays; a stdlib array, since storing one Python float in it costs a fraction of numpy's
    delays_ms: array = field(default_factory=lambda: array("d", bytes(8 * _DELAY_WINDOW)))
    n_delays: int = 0
    computed: tuple[int, tuple[float, float, float]] = (-1, (0.0, 0.0, 0.0))  # `percentiles` last: (n_delays, them)

    def observe(self, seq: int, delay_ms: float) -> None:
        self.received += 1
        if seq > self.max_seq:
            if self.max_seq >= 0:
                self.lost += seq - self.max_seq - 1
            self.max_seq = seq
        else:
            self.reordered += 1
            self.lost = max(0, self.lost - 1)  # a late arrival fills a gap counted as lost
        self.delays_ms[self.n_delays % _DELAY_WINDOW] = delay_ms
        self.n_delays += 1

    def percentiles(self) -> tuple[float, float, float]:
        """p50, p99 and max of the kept delays, ms; computed once per new delay (co-hosted agents share a link's
        statistics, and each reports them)."""
        return percentiles([self])[0]

    def kept(self) -> np.ndarray:
        """The delays the percentiles are of (a view of the ring), ms."""
        return np.frombuffer(self.delays_ms, dtype=float)[: min(self.n_delays, _DELAY_WINDOW)]


def percentiles(links: Sequence[LinkStats]) -> list[tuple[float, float, float]]:
    """p50, p99 and max of each link's kept delays, ms. Links with as many kept delays take one numpy call between
    them, and a link is computed again only once it has new delays: one call per link cost ≈ 0.15 ms, 5 ms of a
    10 ms real-time step for an agent with 31 neighbours."""
    by_size: dict[int, list[LinkStats]] = {}
    for link in links:
        if link.computed[0] != link.n_delays:
            by_size.setdefault(min(link.n_delays, _DELAY_WINDOW), []).append(link)
    for size, same in by_size.items():
        if size == 0:
            for link in same:
                link.computed = (link.n_delays, (0.0, 0.0, 0.0))
            continue
        d = np.stack([link.kept() for link in same])
        p50, p99 = np.percentile(d, [50, 99], axis=1)
        for link, a, b, m in zip(same, p50.tolist(), p99.tolist(), d.max(axis=1).tolist(), strict=True):
            link.computed = (link.n_delays, (a, b, m))
    return [link.computed[1] for link in links]


def report_floor_bytes(listens: np.ndarray, ids: Sequence[str]) -> np.ndarray:
    """(n,) int: the least the senders' entries of each row's link report take encoded, whatever its numbers."""
    weight = np.array([ENTRY_FLOOR_BYTES + len(a.encode()) for a in ids])
    return np.array([int(weight[row].sum()) for row in listens], dtype=np.int64)


def cannot_fit(listens: np.ndarray, ids: Sequence[str], limit: int) -> np.ndarray:
    """(n,) bool: rows whose link report is longer than ``limit`` bytes whatever its numbers. All-to-all beyond
    ≈ 1 400 agents every report is: receivers would drop it as oversize, so it is not even built (at N = 10 000
    that is 600 KB and ≈ 10 ms a report, 2 000 of them a host)."""
    return report_floor_bytes(listens, ids) > limit


def report(links: dict[str, LinkStats]) -> dict[str, list]:
    """Body of an ``agent.links`` message."""
    names = sorted(links)
    stats = [links[n] for n in names]
    pct = percentiles(stats)
    return {
        "src": names,
        "received": [s.received for s in stats],
        "lost": [s.lost for s in stats],
        "duplicated": [s.duplicated for s in stats],
        "reordered": [s.reordered for s in stats],
        "delay_p50_ms": [p[0] for p in pct],
        "delay_p99_ms": [p[1] for p in pct],
        "delay_max_ms": [p[2] for p in pct],
    }
