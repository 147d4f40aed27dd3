"""What the coordinator publishes: one publisher per channel of its own, every message signed when the run
signs, and counted per key — the counts its closing ``coord.status`` carries, that message included.

In real time, references are published at t = 0 and when they change, so a viewer that attaches later without a
recorder to catch up from would not know the ones in force: a queryable on the ``ref`` key answers with them, as
a ``coord.ref`` message. Likewise the run announcement is put once: a queryable on the ``run`` key answers with it
once made, for an observer that was not yet connected then (the launcher's clock for scheduled faults, which in
real time has only the announcement's epoch to go by).

Threads: the driver's (the lockstep and real-time drives, resumes, the end) puts; Zenoh's answers the query,
reading only the one tuple the driver replaces whole. Congestion control is BLOCK: a lost tick or announcement
would stall the run — which is why no part publishes while it holds a lock.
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
                 credentials: Credentials | None, refs: dict[str, float]) -> None:
        """``refs``: the references in force before the first message that carries any (the timeline's at 0)."""
        block = zenoh.CongestionControl.BLOCK
        self._pubs = {ch: session.declare_publisher(coord_key(run, ch), congestion_control=block) for ch in channels}
        self._credentials = credentials
        self.published: Counter[str] = Counter()
        self._refs_now: tuple[int, float, dict[str, float]] = (0, 0.0, dict(refs))  # seq, t_sim, refs
        self._run_now: bytes | None = None  # the announcement, once put
        self._queryables = [session.declare_queryable(coord_key(run, "ref"), self._on_refs_query),
                            session.declare_queryable(coord_key(run, "run"), self._on_run_query)]

    def put(self, channel: str, type_: str, seq: int, t_sim: float, body: dict[str, Any]) -> None:
        payload = encode(type_, COORDINATOR, seq, t_sim, body)
        if channel == "run":
            self._run_now = payload  # kept before it goes out: whoever asks after hearing it gets it too
        self._send(channel, payload)
        self.published[str(self._pubs[channel].key_expr)] += 1
        if "refs" in body:  # ticks, references and events all carry the ones in force
            self._refs_now = (seq, t_sim, dict(body["refs"]))

    def _on_refs_query(self, query: zenoh.Query) -> None:
        seq, t_sim, refs = self._refs_now
        payload = encode(messages.REF.name, COORDINATOR, seq, t_sim, {"refs": refs})
        query.reply(query.key_expr, payload, attachment=self._mac(payload))

    def _on_run_query(self, query: zenoh.Query) -> None:
        payload = self._run_now
        if payload is not None:  # before the announcement there is nothing to say: the asker asks again
            query.reply(query.key_expr, payload, attachment=self._mac(payload))

    def status(self, state: str, agents: Iterable[str], reason: str, t_end: float) -> None:
        """The end (or abort) of the run, with this coordinator's own counts, which include this very message."""
        self.published[str(self._pubs["status"].key_expr)] += 1
        body: dict[str, Any] = {"state": state, "published_by_key": dict(self.published), "agents": sorted(agents)}
        if reason:
            body["reason"] = reason[:500]
        self._send("status", encode(messages.STATUS.name, COORDINATOR, 0, t_end, body))

    def _mac(self, payload: bytes) -> bytes | None:
        return self._credentials.sign(COORDINATOR, payload) if self._credentials is not None else None

    def _send(self, channel: str, payload: bytes) -> None:
        self._pubs[channel].put(payload, attachment=self._mac(payload))

    def undeclare(self) -> None:
        for queryable in self._queryables:
            queryable.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
