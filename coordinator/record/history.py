"""The recorder answers for the run so far: a viewer that attaches late asks ``gs/<run>/recorder/0/history`` and
gets every valid message the recording holds, then goes live.

A query is answered on a thread of its own, so recording never waits: it makes the recorder cut a chunk (under
the writer's lock), reads the file up to there, and replies in batches of about ``BATCH_BYTES`` — each reply a
msgpack list of ``[key, receive time ns, msgpack payload]``, in recorded order, the last one possibly empty; a
failure is an error reply with its reason. When the run signs, every reply carries the recorder's MAC, so a
viewer takes no history from anyone else on the bus. A recording kept as json or protobuf is answered in msgpack all the
same (the reader re-encodes it), as the bus carried it.
"""

from __future__ import annotations

import sys
import threading

import msgpack
import zenoh

from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.coordinator.record.reader import iter_messages
from gridswarm.names import RECORDER, history_key
from gridswarm.security.auth import Credentials

BATCH_BYTES = 256 * 1024


class HistoryServer:
    """Use as a context manager beside the recorder node: entering declares the queryable."""

    def __init__(self, session: zenoh.Session, run: str, rec: McapRecorder, credentials: Credentials | None) -> None:
        self.session, self.key, self.rec, self.credentials = session, history_key(run), rec, credentials
        self.answered = 0

    def __enter__(self) -> HistoryServer:
        self.queryable = self.session.declare_queryable(self.key, self._on_query)
        return self

    def __exit__(self, *exc: object) -> None:
        self.queryable.undeclare()

    def _on_query(self, query: zenoh.Query) -> None:
        threading.Thread(target=self._answer, args=(query,), name="history", daemon=True).start()

    def _answer(self, query: zenoh.Query) -> None:
        try:
            self.rec.flush()  # what is still in the open chunk goes to the file first
            batch: list[list] = []
            size = 0
            for m in iter_messages(self.rec.path):
                if m.envelope is None:
                    continue  # rejected payloads are the recorder's to keep, not a viewer's to show
                batch.append([m.topic, m.log_time_ns, m.raw])
                size += len(m.raw) + len(m.topic) + 16
                if size >= BATCH_BYTES:
                    self._reply(query, batch)
                    batch, size = [], 0
            # the last batch goes even if empty: every answer has a reply, so silence means "not declared yet"
            self._reply(query, batch)
            self.answered += 1
        except Exception as exc:  # a viewer's question never stops the recording
            print(f"recorder: could not answer a history query: {exc}", file=sys.stderr, flush=True)
            query.reply_err(f"{type(exc).__name__}: {exc}".encode())
        finally:
            query.drop()  # the end of the replies

    def _reply(self, query: zenoh.Query, batch: list[list]) -> None:
        payload = msgpack.packb(batch, use_bin_type=True)
        mac = self.credentials.sign(RECORDER, payload) if self.credentials is not None else None
        query.reply(self.key, payload, attachment=mac)
