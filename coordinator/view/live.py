"""The live viewer process: everything under ``gs/<run>/**`` into Rerun while the run goes on.

Shaped like the recorder (`record_node`): the Zenoh callback only enqueues (key, bytes, receive time); the main
thread decodes — per key, a batch at a time, with the replay's column decoder (`replay_decode`) — converts with
`rerun_convert` (the code replay uses) and sends a batch every ``flush_s``. It is
not a participant: it declares no liveliness token, so the lockstep barrier never waits for it. A viewer that
starts late first asks the recorder for the run so far and the coordinator for the references in force
(`catch_up`), then goes live; a run that never shows up is an error after ``wait_start_s``, not a silent wait.
Given the run's scenario it shows only what the run's receivers would take: keys of the plan, genuine sizes and,
when the run signs, valid MACs (`gridswarm.coordinator.record.admission`) — so a forged ``coord.status`` does not
end it — and it logs in to the run's router as the read-only ``viewer`` when the run authenticates its transport.

Lag is measured per message as (time its batch was handed to Rerun − sender's ``t_pub``); the backlog is the
queue length at each drain. Both go into the closing report, so "keeps up" is a number, not an impression.
"""

from __future__ import annotations

import contextlib
import json
import queue
import signal
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from gridswarm import messages
from gridswarm.coordinator.record.admission import Admission
from gridswarm.coordinator.record.bulk import joined
from gridswarm.coordinator.record.columns import state_columns
from gridswarm.coordinator.view.catch_up import Heard, NoAnswer, Overlap, current_refs, history
from gridswarm.coordinator.view.convert import Converter
from gridswarm.coordinator.view.rerun_sink import Sink
from gridswarm.errors import GridswarmError
from gridswarm.names import COORDINATOR, RECORDER, VIEWER, alive_keys, coord_key, run_keys, token_agent
from gridswarm.security.auth import mac_of, transport_login
from gridswarm.wire import DropCounter, Rejected, decode, source_of

if TYPE_CHECKING:
    from gridswarm.bus import Login
    from gridswarm.config.scenario import Scenario

END_GRACE_S = 0.5  # after the coordinator's end, stragglers (last link reports) still get this long
BUSY_FACTOR = 4.0  # the next flush waits at least this many times the CPU time the last one took…
MAX_WAIT_S = 1.0  # …but never longer than this
SETTLE_S = 0.3  # a new session learns the tokens on the bus in a burst: no new one for this long ends it…
PRESENCE_WAIT_S = 2.0  # …and so does this
CONNECT_RETRY = {"period_init_ms": 50, "period_max_ms": 250, "period_increase_factor": 1.5}


def _spread(ms: list[np.ndarray]) -> dict[str, Any]:
    lags = np.concatenate(ms) if ms else np.zeros(1)
    return {"p50": float(np.percentile(lags, 50)), "p99": float(np.percentile(lags, 99)), "max": float(lags.max()),
            "p50_by_quarter": [float(np.median(q)) for q in np.array_split(lags, 4) if len(q)]}


@dataclass
class LagStats:
    """Lag per message, in ms, at the moment its batch went to Rerun: end to end (− sender's ``t_pub``) and in
    the viewer alone (− its own receive time; the one that means something for a replay, whose ``t_pub`` are
    the recorded ones)."""

    lags_ms: list[np.ndarray] = field(default_factory=list)
    inside_ms: list[np.ndarray] = field(default_factory=list)
    backlog: list[int] = field(default_factory=list)
    flush_ms: list[float] = field(default_factory=list)
    slowest: tuple[float, ...] = (0.0,)  # the slowest flush: total, convert, take, send (s), received so far

    def report(self) -> dict[str, Any]:
        backlog = np.asarray(self.backlog or [0])
        quarter = max(1, len(backlog) // 4)
        return {
            "lag_ms": _spread(self.lags_ms),
            "viewer_lag_ms": _spread(self.inside_ms),
            "backlog": {"max": int(backlog.max()), "first_quarter_mean": float(backlog[:quarter].mean()),
                        "last_quarter_mean": float(backlog[-quarter:].mean())},
            "flush_ms": {"p50": float(np.median(self.flush_ms or [0])), "max": float(max(self.flush_ms or [0])),
                         "slowest_s": dict(zip(("total", "convert", "take", "send", "at_message"), self.slowest,
                                               strict=False))},
            "flushes": len(self.flush_ms),
        }


class RunNotFoundError(GridswarmError):
    def __init__(self, run: str, waited_s: float, recording: Path | None) -> None:
        where = recording if recording is not None and recording.exists() else "OUT/run.mcap"
        super().__init__(f"run {run} did not show up within {waited_s:g} s (no coordinator, no recorder, no "
                         f"message); if it has ended, replay its recording: gridswarm replay {where}")


class ViewerNode:
    """Use as a context manager: entering declares the subscriber, leaving undeclares it."""

    def __init__(self, session: zenoh.Session, run: str, sink: Sink, flush_s: float = 0.2,
                 admission: Admission | None = None, recording: Path | None = None) -> None:
        """``recording``: where the run's recording would be (beside its scenario), named when the run is gone."""
        self.session = session
        self.recording = recording
        self.run = run
        self.sink = sink
        self.flush_s = flush_s
        self.admission = admission
        self.inbox: queue.SimpleQueue[tuple[str, bytes, bytes | None, int]] = queue.SimpleQueue()
        self.conv = Converter()
        self.drops = DropCounter()
        self.stats = LagStats()
        self.received = 0
        self.scalars = 0
        self.ended_at: float | None = None
        self.stop_signal: str | None = None
        self._end_key = coord_key(run, "status")
        self._t_pub: list[np.ndarray] = []  # senders' publish times (ns) of what the next flush sends
        self._t_recv: list[np.ndarray] = []  # and when they arrived here
        self._raw: defaultdict[str, tuple[list[bytes], list[int]]] = defaultdict(lambda: ([], []))
        self._cpu0 = time.process_time()
        self.overlap = Overlap(time.time_ns())
        self.caught_up = 0  # messages of the run so far, from the recorder and the coordinator
        self.present: set[str] = set()  # of the coordinator and the recorder, those whose tokens are on the bus
        self.no_history = ""  # why the run so far could not be had, if it could not

    def __enter__(self) -> ViewerNode:
        self.overlap.since_ns = time.time_ns()
        self.sub = self.session.declare_subscriber(
            run_keys(self.run),
            lambda s: self.inbox.put((str(s.key_expr), s.payload.to_bytes(), mac_of(s), time.time_ns())),
        )
        # The end of the run is the coordinator's status message, or its alive token going away (a put can be
        # dropped on a congested link; a liveliness DELETE is not). Watching tokens makes nobody wait for us.
        self._last_token = time.monotonic()
        self.alive = self.session.liveliness().declare_subscriber(alive_keys(self.run), self._on_token, history=True)
        return self

    def catch_up(self) -> None:
        """The run so far (recorder) and the references in force (coordinator), before anything live; their
        lag is not the viewer's, so it stays out of the lag statistics."""
        self._settle()
        heard: list[Heard] = []
        if self.present:  # the recorder's token may still be on its way: its queryable is asked all the same
            try:
                heard = history(self.session, self.run, self.admission.credentials if self.admission else None)
            except NoAnswer as exc:
                self.no_history = str(exc) if RECORDER in self.present else "the run has no recorder on the bus"
        self.overlap.remember(heard)
        if COORDINATOR in self.present:
            with contextlib.suppress(NoAnswer):  # no references then: the panel fills at their next change
                heard += [item for item, mac in current_refs(self.session, self.run)
                          if self._admitted(item[0], item[2], mac)]
        for key, log_ns, payload in heard:
            payloads, walls = self._raw[key]
            payloads.append(payload)
            walls.append(log_ns)
        self.caught_up = len(heard)
        self._convert()
        self._t_pub, self._t_recv = [], []

    def _settle(self) -> None:
        """Until the tokens already on the bus have reached this new session: a new one came in ``SETTLE_S``
        after the last (they come in a burst after subscribing), or ``PRESENCE_WAIT_S`` passed."""
        give_up = time.monotonic() + PRESENCE_WAIT_S
        while (now := time.monotonic()) < give_up and now - self._last_token < SETTLE_S:
            time.sleep(0.02)

    def __exit__(self, *exc: object) -> None:
        self.alive.undeclare()
        self.sub.undeclare()

    def _on_token(self, sample: zenoh.Sample) -> None:
        self._last_token = time.monotonic()
        who = token_agent(str(sample.key_expr))
        if who not in (COORDINATOR, RECORDER):
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self.present.add(who)
        elif who == COORDINATOR and self.ended_at is None:
            self.ended_at = time.monotonic()

    def _take_inbox(self, timeout_s: float) -> None:
        """Move what has arrived to the per-key lists; decoding waits for the flush (one batch per key)."""
        try:
            item: tuple[str, bytes, bytes | None, int] | None = self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            return
        self.stats.backlog.append(self.inbox.qsize())
        raw = self._raw
        while item is not None:
            if not self.overlap.repeated(item[0], item[1]):
                self.received += 1
                if self._admitted(*item[:3]):
                    payloads, walls = raw[item[0]]
                    payloads.append(item[1])
                    walls.append(item[3])
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None

    def _admitted(self, key: str, payload: bytes, mac: bytes | None) -> bool:
        if self.admission is None:
            return True
        try:
            self.admission.signed(key, payload, mac)
        except Rejected as exc:
            self.drops.count(source_of(payload), exc.reason, exc.detail)
            return False
        return True

    def _convert(self) -> None:
        """Per key: a batch of uniform, valid state messages is decoded whole (the replay's column decoder, with
        decode's checks applied column-wise); anything else message by message."""
        raw, self._raw = self._raw, defaultdict(lambda: ([], []))
        for key, (payloads, walls) in raw.items():
            batch = joined(key, payloads, walls)
            cols = state_columns(batch, validate=True)
            if cols is not None:
                self.conv.add_columns(key, cols.t_sim, cols.fields, batch.log_ns)
                self._t_pub.append(cols.envelope["t_pub"])
                self._t_recv.append(batch.log_ns)
            else:
                self._one_by_one(key, payloads, walls)

    def _one_by_one(self, key: str, payloads: list[bytes], walls: list[int]) -> None:
        """Decode and validate each message (bad input counted, never raised)."""
        msgs, kept, t_pub = [], [], []
        for payload, wall in zip(payloads, walls, strict=True):
            try:
                env = decode(payload)
            except Rejected as exc:
                self.drops.count(source_of(payload), exc.reason, exc.detail)
                continue
            msgs.append({"type": env.type, "src": env.src, "seq": env.seq, "t_sim": env.t_sim, "body": env.body})
            kept.append(wall)
            t_pub.append(env.t_pub)
            if key == self._end_key and env.type == messages.STATUS.name and self.ended_at is None:
                self.ended_at = time.monotonic()
        if msgs:
            self.conv.add(key, msgs, kept)
            self._t_pub.append(np.asarray(t_pub, dtype=np.int64))
            self._t_recv.append(np.asarray(kept, dtype=np.int64))

    def flush(self, final: bool = False) -> None:
        t0 = time.perf_counter()
        self._convert()
        t1 = time.perf_counter()
        batch = self.conv.take(final)
        t2 = time.perf_counter()
        self.sink.send(batch)
        t3 = time.perf_counter()
        self.stats.slowest = max(self.stats.slowest, (t3 - t0, t1 - t0, t2 - t1, t3 - t2, self.received))
        self.scalars += batch.n_scalars()
        if self._t_pub:
            now = time.time_ns()
            self.stats.lags_ms.append((now - np.concatenate(self._t_pub)) / 1e6)
            self.stats.inside_ms.append((now - np.concatenate(self._t_recv)) / 1e6)
            self._t_pub, self._t_recv = [], []
        self.stats.flush_ms.append((time.perf_counter() - t0) * 1e3)

    def watch(self, until_end: bool = True, duration_s: float | None = None,
              wait_start_s: float | None = None) -> None:
        """Until the run ends (plus a grace), ``duration_s`` passes, or a signal arrives; a run that shows no
        sign of life within ``wait_start_s`` raises `RunNotFoundError`."""
        deadline = None if duration_s is None else time.monotonic() + duration_s
        give_up = None if wait_start_s is None else time.monotonic() + wait_start_s
        next_flush = time.monotonic() + self.flush_s
        while self.stop_signal is None:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            if give_up is not None and now >= give_up:
                if not (self.present or self.received or self.caught_up):
                    raise RunNotFoundError(self.run, wait_start_s or 0.0, self.recording)
                give_up = None
            if until_end and self.ended_at is not None and now - self.ended_at >= END_GRACE_S:
                break
            self._take_inbox(max(0.0, min(next_flush - now, 0.05)))
            if time.monotonic() >= next_flush or (self.ended_at is None and self._raw.get(self._end_key)):
                cpu0 = time.thread_time()
                self.flush()
                # Behind? Batch more: a flush costs mostly per key, so fewer, larger ones catch up. Its CPU time
                # is the measure (wall time also counts the waits of a starved process, and batching cures none).
                busy = min(BUSY_FACTOR * (time.thread_time() - cpu0), MAX_WAIT_S)
                next_flush = time.monotonic() + max(self.flush_s, busy)
        self._take_inbox(0.0)
        self.flush(final=True)

    def report(self) -> dict[str, Any]:
        cpu = time.process_time() - self._cpu0
        return {"received": self.received, "caught_up": self.caught_up, "repeats_skipped": self.overlap.skipped,
                "converted": self.conv.converted, "scalars": self.scalars,
                "cpu_s": cpu, "messages_per_cpu_s": self.received / cpu if cpu > 0 else 0.0,
                "dropped": self.drops.by_reason(), "ended": self.ended_at is not None,
                "stopped_by": self.stop_signal or "", **self.stats.report()}


@contextlib.contextmanager
def _session(bus: Any, login: Login | None) -> Iterator[zenoh.Session]:
    """`gridswarm.bus.open_session`'s session, but retrying the rendezvous every ≤ 250 ms: a viewer usually starts
    before the run and must not sit out its first seconds in Zenoh's default back-off (1 s, doubling)."""
    from gridswarm.bus import BusError, zenoh_config

    conf = zenoh_config(bus, "member", login=login)
    conf.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise BusError(f"cannot open a Zenoh session for the viewer: {exc}") from None
    try:
        yield session
    finally:
        session.close()


def run_viewer(bus: Any, run: str, sink: Sink, *, until_end: bool = True, duration_s: float | None = None,
               flush_s: float = 0.2, ready_file: Path | None = None,
               scenario: Scenario | None = None, wait_start_s: float | None = None,
               recording: Path | None = None) -> dict[str, Any]:
    """Program of the viewer process. SIGINT/SIGTERM end the watch; what was received is still sent.
    A run that shows no sign of life (no coordinator, nothing heard, no history) within ``wait_start_s`` is an
    error that says what to do instead.

    ``ready_file`` is written once the subscriber is declared, so whoever starts the run can wait for the viewer
    without the viewer becoming a participant the run waits for. ``scenario``: the run's, to admit only what its
    receivers would (and to log in, when the run authenticates its transport).
    """
    admission = Admission(scenario) if scenario is not None and scenario.run.name == run else None
    login = transport_login(scenario, VIEWER) if scenario is not None else None
    with _session(bus, login) as session, ViewerNode(session, run, sink, flush_s, admission, recording) as node:
        def stop(signum: int, frame: object) -> None:
            node.stop_signal = signal.Signals(signum).name

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        if ready_file is not None:
            ready_file.write_text(json.dumps({"run": run, "web_url": sink.web_url}))
        node.catch_up()
        node.flush()  # the run so far goes out now; its end, if it is in there, is seen now
        _say_where(node, run, wait_start_s, recording)
        node.watch(until_end, duration_s, wait_start_s)
        return node.report()


def _say(text: str) -> None:
    print(f"viewer: {text}", file=sys.stderr, flush=True)


def _say_where(node: ViewerNode, run: str, wait_start_s: float | None, recording: Path | None) -> None:
    """A line on what the viewer found, so it never waits, or shows less than the run, without a word."""
    if node.caught_up:
        _say(f"caught up on {node.caught_up} messages of run {run} (the run so far), now live")
    if node.no_history:
        _say(f"{node.no_history}: run {run} is shown from now on")
    if node.ended_at is not None:
        _say(f"run {run} has ended; shown up to its end")
    elif COORDINATOR not in node.present:
        waiting = "waiting for it" if wait_start_s is None else f"waiting up to {wait_start_s:g} s for it"
        where = f"; its recording: gridswarm replay {recording}" if recording and recording.exists() else ""
        _say(f"run {run} has no coordinator on the bus (not started yet, or ended): {waiting}{where}")
