"""The neighbour table: what an agent knows of its in-neighbours, filled from Zenoh callbacks.

Per neighbour it keeps the last few values by seq (lockstep asks for exactly step k−1, which a fast neighbour
may already have overtaken with step k), the latest value with its age, and link statistics. Every sample
passes `gridswarm.wire.decode`; a bad one is counted per source and reason and never raised.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from gridswarm.errors import StepTimeoutError
from gridswarm.names import split_key
from gridswarm.shards import BATCH_SUFFIX, unbatch
from gridswarm.wire import MAX_PAYLOAD_BYTES, Drop, DropCounter, Rejected, decode

_DELAY_WINDOW = 2048  # delays kept per link for the percentiles


@dataclass
class LinkStats:
    """One incoming link, measured at the receiver (delay = receive wall time − sender's t_pub)."""

    received: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    max_seq: int = -1
    delays_ms: np.ndarray = field(default_factory=lambda: np.zeros(_DELAY_WINDOW))
    n_delays: int = 0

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
        d = self.delays_ms[: min(self.n_delays, _DELAY_WINDOW)]
        if d.size == 0:
            return (0.0, 0.0, 0.0)
        p50, p99 = np.percentile(d, [50, 99])
        return (float(p50), float(p99), float(d.max()))


class NeighbourTable:
    """Inputs of one agent. ``on_sample`` runs on Zenoh's threads; the agent loop reads under the same lock."""

    def __init__(
        self,
        ids: Sequence[str],
        neighbours: Sequence[int],
        fields: Sequence[str],
        expected_type: str,
        channel: str,
        history: int = 4,
        max_bytes: int = MAX_PAYLOAD_BYTES,
        drops: DropCounter | None = None,
        batches: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        """``batches``: first agent of each shard → its agents, when shards send batches (see gridswarm.shards)."""
        self.ids = list(ids)
        self.column = {a: j for j, a in enumerate(self.ids)}
        self.neighbours = list(neighbours)
        self.neighbour_ids = {self.ids[j] for j in self.neighbours}
        self.fields = list(fields)
        self.expected_type = expected_type
        self.channel = channel
        self.history = history
        self.max_bytes = max_bytes
        self.drops = drops if drops is not None else DropCounter()
        self.batches = dict(batches or {})
        self.batch_type = expected_type + BATCH_SUFFIX
        self.links: dict[str, LinkStats] = {self.ids[j]: LinkStats() for j in self.neighbours}
        self.received = 0
        self._by_seq: dict[int, dict[int, tuple[float, ...]]] = {j: {} for j in self.neighbours}
        self._latest: dict[int, tuple[int, tuple[float, ...]]] = {}
        self._heard_ns: dict[int, int] = {}
        self._cond = threading.Condition()
        n = len(self.ids)
        self._u = {f: np.zeros((1, n)) for f in self.fields}
        self._heard = np.zeros(n, dtype=bool)

    # -- the callback side -------------------------------------------------------------------------------
    def on_sample(self, key_expr: str, payload: bytes) -> None:
        recv_ns = time.time_ns()
        parts = split_key(key_expr)
        source = parts[1] if parts else key_expr
        with self._cond:
            if source not in self.column:
                self.drops.count(source, Drop.UNKNOWN_SOURCE, key_expr)
                return
            try:
                env = decode(payload, self.max_bytes)
                if env.src != source:
                    raise Rejected(Drop.SRC_MISMATCH, f"src {env.src!r} on {source}'s key")
                if env.type == self.expected_type:
                    entries = [(source, tuple(float(env.body[f]) for f in self.fields))]
                elif env.type == self.batch_type and source in self.batches:
                    entries = unbatch(env.body, self.fields, self.batches[source])
                else:
                    raise Rejected(Drop.UNKNOWN_TYPE, f"{env.type} on a {self.expected_type} channel")
            except Rejected as exc:
                self.drops.count(source, exc.reason, exc.detail)
                return
            delay_ms = (recv_ns - env.t_pub) / 1e6
            for agent, values in entries:
                if agent in self.neighbour_ids:  # others are legitimate, just not listened to
                    self._store(agent, env.seq, values, delay_ms, recv_ns)
            self._cond.notify_all()

    def _store(self, agent: str, seq: int, values: tuple[float, ...], delay_ms: float, recv_ns: int) -> None:
        j = self.column[agent]
        past = self._by_seq[j]
        if seq in past:
            self.links[agent].duplicated += 1
            self.drops.count(agent, Drop.DUPLICATE, f"seq {seq}")
            return
        past[seq] = values
        if len(past) > self.history:
            del past[min(past)]
        latest = self._latest.get(j)
        if latest is None or seq > latest[0]:
            self._latest[j] = (seq, values)
            self._heard_ns[j] = recv_ns
        self.links[agent].observe(seq, delay_ms)
        self.received += 1

    # -- the agent-loop side -----------------------------------------------------------------------------
    def _fill(self, chosen: Mapping[int, tuple[float, ...]]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Inputs as the model takes them: field → (1, N) values, and (N,) whether each column was heard."""
        self._heard[:] = False
        for j, values in chosen.items():
            self._heard[j] = True
            for f, v in zip(self.fields, values, strict=True):
                self._u[f][0, j] = v
        return {f: a.copy() for f, a in self._u.items()}, self._heard.copy()

    def inputs_at(self, seq: int, timeout_s: float) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Lockstep: every in-neighbour's value of exactly ``seq``, waiting up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                missing = [j for j in self.neighbours if seq not in self._by_seq[j]]
                if not missing:
                    return self._fill({j: self._by_seq[j][seq] for j in self.neighbours})
                left = deadline - time.monotonic()
                if left <= 0:
                    raise StepTimeoutError(seq, [self.ids[j] for j in missing], timeout_s)
                self._cond.wait(left)

    def latest(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Real time: the newest value heard from each in-neighbour; unheard ones are masked out."""
        with self._cond:
            return self._fill({j: v for j, (_, v) in self._latest.items()})

    def ages_s(self) -> dict[str, tuple[int, float]]:
        """Per heard neighbour: (seq of its newest value, seconds since that value arrived)."""
        now = time.time_ns()
        with self._cond:
            return {self.ids[j]: (seq, (now - self._heard_ns[j]) / 1e9) for j, (seq, _) in self._latest.items()}

    def link_report(self) -> dict[str, list]:
        with self._cond:
            names = sorted(self.links)
            stats = [self.links[n] for n in names]
            pct = [s.percentiles() for s in stats]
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
