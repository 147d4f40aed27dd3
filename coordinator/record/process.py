"""The recorder process: everything under ``gs/<run>/**`` into ``run.mcap``, nothing acknowledged lost.

Zenoh callbacks only enqueue (sample key, bytes, MAC, receive time); the main thread admits and writes, so chunk
compression never stalls the network threads. It admits like a receiver (`gridswarm.coordinator.record.admission`):
only messages of the plan's keys, of genuine sizes, authentic (signed, when the run signs) and new by seq reach
their key's channel — so a signed run's recording, and its report, hold what the agents used, and a forged
``coord.status`` ends nothing. Rejected payloads are kept apart on ``<key>#rejected`` (a channel per reason) up to
``record.rejected_bytes``; unknown keys and oversize payloads are only counted. When the coordinator announces
the end, the recorder waits until it has heard as many messages per key as every publisher says it sent (their
closing reports carry the counts), then finishes the file. SIGTERM and SIGINT finish the file too: everything
received up to then is in it. The signal handlers only set a flag, so a signal can never land inside a
half-written MCAP record.

When the disk refuses a write (full, over quota, I/O error) the recorder publishes a ``recorder.status`` "failed"
with the reason — first, since its own log may be on the same full disk — so the coordinator aborts the run with
it, says so on stderr, waits (bounded) for that abort and for the coordinator to leave, and exits non-zero. The
file keeps its complete chunks.
"""

from __future__ import annotations

import contextlib
import json
import queue
import signal
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import zenoh

from gridswarm import messages
from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.disk import DiskError, write_or_fallback
from gridswarm.coordinator.record.admission import Admission, kept
from gridswarm.coordinator.record.history import HistoryServer
from gridswarm.coordinator.record.mcap_writer import McapRecorder, RecorderWriteError
from gridswarm.coordinator.record.metadata import run_metadata, scenario_attachment
from gridswarm.messages import RECORDER_STATUS
from gridswarm.names import COORDINATOR, RECORDER, key, run_keys, split_key
from gridswarm.participants import Membership, expected_participants, join_timeout, speaks_for
from gridswarm.security.auth import credentials_of, mac_of, transport_login
from gridswarm.security.seqwindow import Seq
from gridswarm.wire import Drop, Envelope, Rejected, encode

FAIL_WAIT_S = 10.0  # at most this long for the coordinator to abort and leave once the recorder has failed


class RecorderNode:
    def __init__(self, session: zenoh.Session, scenario: Scenario, rec: McapRecorder) -> None:
        self.session = session
        self.scenario = scenario
        self.rec = rec
        self.admission = Admission(scenario)
        self.inbox: queue.SimpleQueue[tuple[str, bytes, bytes | None, int]] = queue.SimpleQueue()
        self.heard: Counter[str] = Counter()  # messages their key's participant sent, new or not
        self.rejected: Counter[str] = Counter()  # by reason, kept or only counted
        self.kept_bytes = 0  # of rejected payloads, on <key>#rejected
        # per state key, a message whose seq jumped out of the window, until the next says whether its sender's
        # stream moved (a restart: it goes on the key's channel) or not (a forgery: rejected)
        self.held: dict[str, tuple[bytes, Envelope, int]] = {}
        self.promised: Counter[str] = Counter()
        self.reported: set[str] = set()
        self.end: dict[str, Any] | None = None
        self.stop_signal: str | None = None

    def __enter__(self) -> RecorderNode:
        self.sub = self.session.declare_subscriber(
            run_keys(self.scenario.run.name),
            lambda s: self.inbox.put((str(s.key_expr), s.payload.to_bytes(), mac_of(s), time.time_ns())),
        )
        expected = expected_participants(self.scenario)
        self.membership = Membership(self.session, self.scenario.run.name, RECORDER, expected,
                                     groups=speaks_for(self.scenario))
        return self

    def __exit__(self, *exc: object) -> None:
        self.membership.close()
        self.sub.undeclare()

    def _write(self, key: str, payload: bytes, mac: bytes | None, log_time_ns: int) -> None:
        try:
            env = self.admission.admit(key, payload, mac)
            self.heard[key] += 1
            verdict = self.admission.news(key, env)
        except Rejected as exc:
            if exc.reason is Drop.SEQ_JUMP:  # a forgery, or a restarted sender's first message: the next one says
                self.settle(key)
                self.held[key] = (payload, env, log_time_ns)
            else:
                self._reject(key, payload, log_time_ns, exc.reason)
            return
        if verdict is Seq.RESTART and key in self.held:  # it was the sender's: on its channel, in order
            held, held_env, held_at = self.held.pop(key)
            self.rec.add_envelope(key, held, held_env, held_at)
        self.settle(key)
        self.rec.add_envelope(key, payload, env, log_time_ns)
        if env.type in (messages.AGENT_STATUS.name, messages.STATUS.name):
            self.promised.update({k: int(v) for k, v in env.body.get("published_by_key", {}).items()})
            self.reported.add(env.src)
            if env.type == messages.STATUS.name:
                self.end = env.body

    def settle(self, key: str | None = None) -> None:
        """The ``seq_jump`` held on ``key`` (every key: None) that no second message confirmed: rejected."""
        for k in [key] if key is not None else list(self.held):
            if (held := self.held.pop(k, None)) is not None:
                self._reject(k, held[0], held[2], Drop.SEQ_JUMP)

    def _reject(self, key: str, payload: bytes, log_time_ns: int, reason: Drop) -> None:
        self.rejected[reason.value] += 1
        if kept(reason) and self.kept_bytes + len(payload) <= self.scenario.record.rejected_bytes:
            self.kept_bytes += len(payload)
            self.rec.reject(key, payload, log_time_ns, reason.value)

    def drain(self, timeout_s: float) -> bool:
        try:
            item = self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            return False
        self._write(*item)
        while True:
            try:
                self._write(*self.inbox.get_nowait())
            except queue.Empty:
                return True

    def missing(self) -> dict[str, int]:
        keys = set(self.promised)
        return {k: self.promised[k] - self.heard[k] for k in sorted(keys) if self.heard[k] < self.promised[k]}

    def record(self) -> None:
        """Write until the run's end is acknowledged (or the end timeout passes)."""
        self.membership.join(join_timeout(self.scenario, RECORDER))
        gone_since: float | None = None  # the coordinator's token gone (a router restart hides it for seconds)
        while self.end is None and self.stop_signal is None:
            self.drain(0.2)
            self.rec.flush_if_due()
            if COORDINATOR in self.membership.alive.present:
                gone_since = None
            elif gone_since is None:
                gone_since = time.monotonic()
            elif time.monotonic() - gone_since > self.scenario.timing.end_timeout_s:
                print(f"recorder: the coordinator is gone since {time.monotonic() - gone_since:.0f} s and no end "
                      "was heard; closing the recording", file=sys.stderr, flush=True)
                break
        if self.end is None:
            self.drain(0.0)
            self.settle()
            return
        expected = set(self.end.get("agents", []))
        deadline = time.monotonic() + self.scenario.timing.end_timeout_s
        while (self.missing() or not expected <= self.reported) and time.monotonic() < deadline:
            self.drain(0.05)
        self.drain(0.0)
        self.settle()

    def _failure(self) -> dict[str, Any]:
        error = self.rec.failure
        assert error is not None
        return {"error": str(error), "kept_messages": error.kept_messages, "lost_messages": error.lost_messages,
                "kept_bytes": error.kept_bytes}

    def fail(self, error: RecorderWriteError) -> None:
        """Publish the failure, then wait (bounded) until the coordinator has aborted and left."""
        body = {"state": "failed", "reason": str(error)[:500], "kept_messages": error.kept_messages,
                "lost_messages": error.lost_messages}
        payload = encode(RECORDER_STATUS.name, RECORDER, 0, 0.0, body)
        credentials = self.admission.credentials
        mac = credentials.sign(RECORDER, payload) if credentials is not None else None
        self.session.put(key(self.scenario.run.name, RECORDER, "status"), payload, attachment=mac,
                         congestion_control=zenoh.CongestionControl.BLOCK)
        print(f"recorder: {error}; stopping the run", file=sys.stderr, flush=True)
        deadline = time.monotonic() + min(FAIL_WAIT_S, self.scenario.timing.end_timeout_s)
        while self.stop_signal is None and time.monotonic() < deadline:
            if self.end is not None and COORDINATOR not in self.membership.alive.present:
                return
            self.drain(0.05)  # the writer is closed: these are only read for the coordinator's status

    def by_source(self) -> dict[str, int]:
        """Messages admitted per sender: what a lost agent published, when no closing report says it."""
        counts: Counter[str] = Counter()
        for k, n in self.heard.items():
            if (parts := split_key(k)) is not None:
                counts[parts[1]] += n
        return dict(sorted(counts.items()))

    def report(self) -> dict[str, Any]:
        """``recorded``: messages in the file (``accepted`` on their key's channel, the rest kept rejected);
        ``rejected``: by reason, kept or not."""
        stats = self.rec.stats()
        return {
            "recorded": stats["total"] + sum(stats["rejected"].values()),
            "accepted": stats["total"],
            "keys": len(stats["messages"]),
            "missing": self.missing(),
            "end": (self.end or {}).get("state", "none"),
            "stopped_by": self.stop_signal or "",
            "rejected": dict(self.rejected),
            "rejected_kept": sum(stats["rejected"].values()),
            "rejected_kept_bytes": self.kept_bytes,
            "bytes": stats["bytes"],
            "by_source": self.by_source(),
            **(self._failure() if self.rec.failure is not None else {}),
        }


def run_recorder(scenario: Scenario, out: Path) -> dict[str, Any]:
    """Program of the recorder process: writes ``out/run.mcap`` and ``out/recorder.json``."""
    from gridswarm.bus import open_session

    out.mkdir(parents=True, exist_ok=True)
    rec_conf = scenario.record
    with (
        open_session(scenario.bus, login=transport_login(scenario, RECORDER)) as session,
        McapRecorder(
            out / "run.mcap", chunk_bytes=rec_conf.chunk_bytes, flush_s=rec_conf.flush_s,
            metadata=run_metadata(scenario), attachments=[scenario_attachment(scenario)], encoding=rec_conf.encoding,
        ) as rec,
        # late viewers catch up here; declared before our token
        HistoryServer(session, scenario.run.name, rec, credentials_of(scenario)),
        RecorderNode(session, scenario, rec) as node,
    ):
        def stop(signum: int, frame: object) -> None:
            node.stop_signal = signal.Signals(signum).name

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        try:
            node.record()
        except RecorderWriteError as exc:
            node.fail(exc)
            raise
        finally:
            report = node.report()
            with contextlib.suppress(DiskError):  # no place took it: the report still goes to stdout
                write_or_fallback(out / "recorder.json", json.dumps(report, indent=2), scenario.run.name)
    return report
