"""The host's view of one LED board: its newest report, the parameters it should hold, and the command traffic.

`Board` owns a `SerialLink`. What the host wants the board to hold is kept in ``desired``; a SET goes out when a
value changes, and every desired value is sent again after the port (re)opens — on the firmware's first report
or HELLO, since a real Uno resets when its port opens — and whenever the board says HELLO, so a re-plugged board
comes back configured. ACKs are counted; a refused value is not asked for again (``desired`` falls back to the
last accepted one) and is logged once per parameter.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from gridswarm.hardware.protocol import Ack, AckStatus, Frame, Hello, Param, Report, encode_query, encode_set
from gridswarm.hardware.serial_link import SerialLink


def _log(text: str) -> None:
    print(f"[board] {text}", file=sys.stderr, flush=True)


class Board:
    def __init__(self, port: str, retry_s: float = 0.5) -> None:
        self.link = SerialLink(port, self._on_frame, self._on_link, retry_s=retry_s)
        self.desired: dict[Param, float] = {}  # what the host wants the board to hold
        self.accepted: dict[Param, float] = {}  # what the board acknowledged (float32)
        self.refused: dict[Param, float] = {}  # the last value the board refused, per parameter
        self.hello: Hello | None = None
        self.reports = 0
        self.acks: Counter[str] = Counter()  # by AckStatus name
        self.sets_sent = 0
        self.link_listeners: list[Callable[[bool], None]] = []
        self._latest: tuple[Report, float] | None = None  # report, monotonic receive time
        self._lock = threading.Lock()
        self._seq = 0
        self._fresh = False  # port (re)opened, the board not configured since
        self._rejected_logged: set[int] = set()

    def __enter__(self) -> Board:
        self.link.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.link.close()

    # -- commands -----------------------------------------------------------------------------------------
    def set(self, values: dict[Param, float]) -> None:
        """Make the board hold these values; only changed ones are sent."""
        changed = {}
        with self._lock:
            for param, value in values.items():
                old = self.desired.get(param)
                if math.isclose(self.refused.get(param, math.nan), value, rel_tol=1e-6):
                    continue  # asked for and refused already
                if old is None or not math.isclose(old, value, rel_tol=1e-6, abs_tol=1e-9):
                    self.desired[param] = value
                    changed[param] = value
        self._send(changed)

    def _send(self, values: dict[Param, float]) -> None:
        for param, value in values.items():
            with self._lock:
                self._seq = (self._seq + 1) & 0xFF
                seq = self._seq
            if self.link.send(encode_set(seq, param, value)):
                self.sets_sent += 1

    def _push_all(self) -> None:
        with self._lock:
            values = dict(self.desired)
        self._send(values)

    # -- what the board says ------------------------------------------------------------------------------
    def _on_link(self, up: bool) -> None:
        if up:
            # Configure on the firmware's first word: a real Uno resets when its port opens and spends a second
            # in its bootloader, so what is sent right away may be lost; simavr and a non-resetting board answer
            # the QUERY (or are already reporting).
            self._fresh = True
            self.link.send(encode_query())
        elif not self.link.closing:
            _log(f"port {self.link.port} lost ({self.link.last_error}); retrying")
        for listener in self.link_listeners:
            listener(up)

    def _on_frame(self, frame: Frame) -> None:
        if isinstance(frame, Hello | Report) and (self._fresh or isinstance(frame, Hello)):
            self._fresh = False  # a HELLO always: it may be a board that restarted and lost its settings
            self._push_all()
        if isinstance(frame, Report):
            with self._lock:
                self._latest = (frame, time.monotonic())
                self.reports += 1
        elif isinstance(frame, Hello):
            self.hello = frame
        elif isinstance(frame, Ack):
            self.acks[frame.status.name] += 1
            self._acked(frame)

    def _acked(self, ack: Ack) -> None:
        """An accepted value is what the board holds; a refused one is dropped from ``desired`` for the last
        accepted value, so it is not sent again on reconnection."""
        try:
            param = Param(ack.param)
        except ValueError:
            param = None
        with self._lock:
            if param is not None and ack.status == AckStatus.OK:
                self.accepted[param] = ack.value
            elif param is not None and math.isclose(self.desired.get(param, math.nan), ack.value, rel_tol=1e-6):
                self.refused[param] = ack.value
                if param in self.accepted:
                    self.desired[param] = self.accepted[param]
                else:
                    del self.desired[param]
        if ack.status != AckStatus.OK and ack.param not in self._rejected_logged:
            self._rejected_logged.add(ack.param)
            _log(f"the board refused parameter {ack.param} = {ack.value!r} ({ack.status.name}); "
                 "further refusals counted silently")

    def latest(self, max_age_s: float = math.inf) -> Report | None:
        """The newest report if it is at most ``max_age_s`` old (wall time) and the port is up."""
        with self._lock:
            latest = self._latest
        if latest is None or not self.link.connected or time.monotonic() - latest[1] > max_age_s:
            return None
        return latest[0]

    def wait_report(self, timeout_s: float) -> Report | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            report = self.latest(max_age_s=1.0)
            if report is not None:
                return report
            time.sleep(0.02)
        return None

    def stats(self) -> dict[str, Any]:
        dec = self.link.decoder
        return {
            "port": self.link.port, "connected": self.link.connected, "connects": self.link.connects,
            "losses": self.link.losses, "frames": dec.frames, "reports": self.reports,
            "skipped": dict(dec.skipped), "skipped_frames": sum(dec.skipped.values()),
            "skipped_bytes": dec.skipped_bytes, "sets_sent": self.sets_sent, "acks": dict(self.acks),
            "firmware": self.hello.firmware if self.hello else None,
        }
