"""What the coordinator publishes: one publisher per channel of its own, every message signed when the run
signs, and counted per key — the counts its closing ``coord.status`` carries, that message included.

Threads: the driver's only (the lockstep and real-time drives, resumes, the end). Congestion control is BLOCK:
a lost tick or announcement would stall the run — which is why no part publishes while it holds a lock.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import zenoh

from gridswarm import messages
from gridswarm.names import COORDINATOR, coord_key
from gridswarm.wire import encode

if TYPE_CHECKING:
    from gridswarm.security.auth import Credentials


class Outbox:
    def __init__(self, session: zenoh.Session, run: str, channels: Iterable[str],
                 credentials: Credentials | None) -> None:
        block = zenoh.CongestionControl.BLOCK
        self._pubs = {ch: session.declare_publisher(coord_key(run, ch), congestion_control=block) for ch in channels}
        self._credentials = credentials
        self.published: Counter[str] = Counter()

    def put(self, channel: str, type_: str, seq: int, t_sim: float, body: dict[str, Any]) -> None:
        self._send(channel, encode(type_, COORDINATOR, seq, t_sim, body))
        self.published[str(self._pubs[channel].key_expr)] += 1

    def status(self, state: str, agents: Iterable[str], reason: str, t_end: float) -> None:
        """The end (or abort) of the run, with this coordinator's own counts, which include this very message."""
        self.published[str(self._pubs["status"].key_expr)] += 1
        body: dict[str, Any] = {"state": state, "published_by_key": dict(self.published), "agents": sorted(agents)}
        if reason:
            body["reason"] = reason[:500]
        self._send("status", encode(messages.STATUS.name, COORDINATOR, 0, t_end, body))

    def _send(self, channel: str, payload: bytes) -> None:
        mac = self._credentials.sign(COORDINATOR, payload) if self._credentials is not None else None
        self._pubs[channel].put(payload, attachment=mac)

    def undeclare(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
