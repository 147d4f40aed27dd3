"""The recorder process: everything under ``gs/<run>/**`` into ``run.mcap``, nothing acknowledged lost.

Zenoh callbacks only enqueue (sample key, bytes, receive time); the main thread writes, so chunk compression
never stalls the network threads. When the coordinator announces the end, the recorder waits until it holds as
many messages per key as every publisher says it sent (their closing reports carry the counts), then finishes
the file. SIGTERM and SIGINT finish the file too: everything received up to then is in it. The signal handlers
only set a flag, so a signal can never land inside a half-written MCAP record.

When the disk refuses a write (full, over quota, I/O error) the recorder says so on stderr and publishes a
``recorder.status`` "failed" with the reason, so the coordinator aborts the run with it; it then waits (bounded) for
that abort and for the coordinator to leave, and exits non-zero. The file keeps its complete chunks.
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
from gridswarm.coordinator.record.history import HistoryServer
from gridswarm.coordinator.record.mcap_writer import McapRecorder, RecorderWriteError
from gridswarm.coordinator.record.metadata import run_metadata, scenario_attachment
from gridswarm.messages import RECORDER_STATUS
from gridswarm.names import COORDINATOR, RECORDER, key, run_keys
from gridswarm.participants import Membership, expected_participants
from gridswarm.security.auth import credentials_of, transport_login
from gridswarm.wire import Rejected, decode, encode

FAIL_WAIT_S = 10.0  # at most this long for the coordinator to abort and leave once the recorder has failed


class RecorderNode:
    def __init__(self, session: zenoh.Session, scenario: Scenario, rec: McapRecorder) -> None:
        self.session = session
        self.scenario = scenario
        self.rec = rec
        self.inbox: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
        self.received: Counter[str] = Counter()
        self.promised: Counter[str] = Counter()
        self.reported: set[str] = set()
        self.end: dict[str, Any] | None = None
        self.stop_signal: str | None = None

    def __enter__(self) -> RecorderNode:
        self.sub = self.session.declare_subscriber(
            run_keys(self.scenario.run.name),
            lambda s: self.inbox.put((str(s.key_expr), s.payload.to_bytes(), time.time_ns())),
        )
        expected = expected_participants(self.scenario)
        self.membership = Membership(self.session, self.scenario.run.name, RECORDER, expected)
        return self

    def __exit__(self, *exc: object) -> None:
        self.membership.close()
        self.sub.undeclare()

    def _write(self, key: str, payload: bytes, log_time_ns: int) -> None:
        self.rec.add(key, payload, log_time_ns)
        self.received[key] += 1
        if not key.endswith("/status"):
            return
        try:
            env = decode(payload)
        except Rejected:
            return
        if env.type in (messages.AGENT_STATUS.name, messages.STATUS.name):
            self.promised.update({k: int(v) for k, v in env.body.get("published_by_key", {}).items()})
            self.reported.add(env.src)
            if env.type == messages.STATUS.name:
                self.end = env.body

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
        return {k: self.promised[k] - self.received[k] for k in sorted(keys) if self.received[k] < self.promised[k]}

    def record(self) -> None:
        """Write until the run's end is acknowledged (or the end timeout passes)."""
        self.membership.join(self.scenario.timing.join_timeout_s)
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
            return
        expected = set(self.end.get("agents", []))
        deadline = time.monotonic() + self.scenario.timing.end_timeout_s
        while (self.missing() or not expected <= self.reported) and time.monotonic() < deadline:
            self.drain(0.05)
        self.drain(0.0)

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
        credentials = credentials_of(self.scenario)
        mac = credentials.sign(RECORDER, payload) if credentials is not None else None
        self.session.put(key(self.scenario.run.name, RECORDER, "status"), payload, attachment=mac,
                         congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + min(FAIL_WAIT_S, self.scenario.timing.end_timeout_s)
        while self.stop_signal is None and time.monotonic() < deadline:
            if self.end is not None and COORDINATOR not in self.membership.alive.present:
                return
            self.drain(0.05)  # the writer is closed: these are only read for the coordinator's status

    def report(self) -> dict[str, Any]:
        return {
            "recorded": sum(self.received.values()),
            "keys": len(self.received),
            "missing": self.missing(),
            "end": (self.end or {}).get("state", "none"),
            "stopped_by": self.stop_signal or "",
            **{k: v for k, v in self.rec.stats().items() if k in ("rejected", "bytes")},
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
        HistoryServer(session, scenario.run.name, rec),  # late viewers catch up here; declared before our token
        RecorderNode(session, scenario, rec) as node,
    ):
        def stop(signum: int, frame: object) -> None:
            node.stop_signal = signal.Signals(signum).name

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        try:
            node.record()
        except RecorderWriteError as exc:
            print(f"recorder: {exc}; stopping the run", file=sys.stderr, flush=True)
            node.fail(exc)
            raise
        finally:
            report = node.report()
            try:
                (out / "recorder.json").write_text(json.dumps(report, indent=2))
            except OSError as exc:  # the same full disk, perhaps: the report still goes to stdout/stderr
                with contextlib.suppress(OSError):
                    (out / "recorder.json").unlink()  # no half-written report
                print(f"recorder: cannot write {out / 'recorder.json'}: {exc.strerror}", file=sys.stderr)
    return report
