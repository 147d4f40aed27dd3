"""A viewer that attaches mid-run first gets the run so far, then goes live.

Two questions, both answered by whoever holds the answer on the bus: the recorder's history queryable (every
message it has written, `gridswarm.coordinator.record.history`) and the coordinator's references queryable (the
references in force now, which real time publishes only at t = 0 and when they change). They are asked once a
token of the run is on the bus: no recorder (recording off) means no history, and the viewer goes live with
what comes; a participant that is there but does not answer raises `NoAnswer`.

Live messages that arrived while the history was read are in both; `Overlap` recognises them by key and payload
(a message's bytes are unique: they carry its source and sequence number) and lets only one copy through.

When the run signs, a history reply counts only with the recorder's MAC and the references only with the
coordinator's (the viewer admits them like live messages): anyone on the bus can answer a query.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import msgpack
import zenoh

from gridswarm.errors import GridswarmError
from gridswarm.names import RECORDER, coord_key, history_key
from gridswarm.security.auth import Credentials, mac_of

HISTORY_TIMEOUT_S = 30.0  # a long run's history takes a while to read and send
REFS_TIMEOUT_S = 2.0
ANSWER_WAIT_S = 3.0  # a participant's queryable may reach this session a little after its token: ask until then
OVERLAP_MARGIN_NS = 2_000_000_000  # receive clocks of recorder and viewer differ by less than this (one host)
OVERLAP_KEEP_S = 10.0  # live messages older than the catch-up by more than this cannot be in its history

Heard = tuple[str, int, bytes]  # key, receive time ns, payload
Answer = tuple[bytes, bytes | None]  # a reply's payload and its MAC (attachment)


class NoAnswer(GridswarmError):
    def __init__(self, who: str, key: str, why: str = "") -> None:
        why = why or f"nothing within {ANSWER_WAIT_S:g} s"
        super().__init__(f"{who} is on the bus but did not answer {key}: {why}")


def _answers(session: zenoh.Session, who: str, key: str, timeout_s: float) -> list[Answer]:
    """Replies of the queryable of ``who``, a participant whose token this session has seen. Both answerers reply
    at least once, so no reply means the queryable's declaration has not reached us yet: ask again."""
    deadline = time.monotonic() + ANSWER_WAIT_S
    while True:
        replies = list(session.get(key, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s))
        errors = [r.err.payload.to_string() for r in replies if r.err is not None]
        if errors:
            raise NoAnswer(who, key, "; ".join(errors))
        got = [(r.ok.payload.to_bytes(), mac_of(r.ok)) for r in replies if r.ok is not None]
        if got:
            return got
        if time.monotonic() >= deadline:
            raise NoAnswer(who, key)
        time.sleep(0.1)


def history(session: zenoh.Session, run: str, credentials: Credentials | None = None) -> list[Heard]:
    """Everything the run's recorder (on the bus) has written of ``run``, in recorded order; with the run's
    ``credentials``, only replies the recorder signed."""
    answers = _answers(session, "the recorder", history_key(run), HISTORY_TIMEOUT_S)
    if credentials is not None:
        genuine = [(batch, mac) for batch, mac in answers if credentials.verify(RECORDER, batch, mac)]
        if not genuine:
            raise NoAnswer("the recorder", history_key(run), f"{len(answers)} replies, none with the recorder's MAC")
        answers = genuine
    out: list[Heard] = []
    for batch, _mac in answers:
        out += [(topic, int(log_ns), bytes(payload)) for topic, log_ns, payload in msgpack.unpackb(batch)]
    return out


def current_refs(session: zenoh.Session, run: str) -> list[tuple[Heard, bytes | None]]:
    """The references in force from the run's coordinator (on the bus), as ``coord.ref`` messages with their MACs
    (for the viewer to admit like live ones)."""
    now = time.time_ns()
    return [((coord_key(run, "ref"), now, payload), mac)
            for payload, mac in _answers(session, "the coordinator", coord_key(run, "ref"), REFS_TIMEOUT_S)]


@dataclass
class Overlap:
    """Which live messages the history already held."""

    since_ns: int  # when the live subscriber was declared
    seen: set[tuple[str, bytes]] = field(default_factory=set)
    until: float = 0.0  # monotonic s after which no live message can be a repeat
    skipped: int = 0

    def remember(self, heard: list[Heard]) -> None:
        self.seen = {(k, p) for k, t, p in heard if t >= self.since_ns - OVERLAP_MARGIN_NS}
        self.until = time.monotonic() + OVERLAP_KEEP_S

    def repeated(self, key: str, payload: bytes) -> bool:
        if not self.seen:
            return False
        if time.monotonic() > self.until:
            self.seen = set()
            return False
        if (key, payload) in self.seen:
            self.skipped += 1
            return True
        return False
