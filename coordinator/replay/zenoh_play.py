"""A recording back onto Zenoh, the way ``ros2 bag play`` plays a bag.

Pace ``sim`` (the default) spaces messages by their recorded simulated time (``t_sim``) over ``rate``, so an
engine run that computed 4 s of simulated time in 0.1 s replays in 4 s / rate; pace ``recv`` by their recorded
receive times, as the recorder heard them. Messages go out in file (= receive) order on publishers with
congestion control *block*, so a subscriber that keeps up gets every one in order; a message whose simulated
time lies before its predecessor's leaves right after it (the position never runs backwards). Payloads the
recorder rejected are replayed too, verbatim, right after the message before them.

``start_paused``, and from the terminal space (pause/resume), → (one message while paused), + / − (rate):
`controls`. ``clock_hz`` publishes the position as simulated time on ``gs/<run>/coord/clock`` (``coord.clock``),
like rosbag2's ``--clock``. A progress line (position, rate, messages sent) goes to a terminal's stderr.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from gridswarm import messages
from gridswarm.config.scenario import BusConfig
from gridswarm.coordinator.record.bulk import EVERYTHING, Window
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, iter_messages
from gridswarm.coordinator.replay.controls import HELP, keyboard
from gridswarm.coordinator.replay.pacing import PlaybackClock
from gridswarm.coordinator.replay.play import selected_keys
from gridswarm.errors import GridswarmError, UsageError
from gridswarm.names import COORDINATOR, coord_key
from gridswarm.wire import encode

SLICE_S = 0.05  # the longest sleep between looks at the keyboard, the clock and the progress line
PROGRESS_S = 0.25


@dataclass(frozen=True)
class Playback:
    rate: float = 1.0
    pace: Literal["sim", "recv"] = "sim"
    loop: bool = False
    start_paused: bool = False
    clock_hz: float | None = None  # publish the position on the clock key this often (None: no clock)
    wait_s: float = 5.0  # for subscribers before the first message

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise UsageError(f"--rate must be positive, got {self.rate}")
        if self.pace not in ("sim", "recv"):
            raise UsageError(f"--pace is sim or recv, not {self.pace!r}")
        if self.clock_hz is not None and not self.clock_hz > 0:
            raise UsageError(f"--clock-hz must be positive, got {self.clock_hz}")


def _timed(path: str | Path, keys: set[str], win: Window, pace: str) -> Iterator[tuple[str, float, float, bytes]]:
    """(key, due s since the first message, its t_sim, payload) in file order; due never decreases."""
    first: float | None = None
    due = t_sim = 0.0
    for m in iter_messages(path):
        key = m.topic.removesuffix(REJECTED_SUFFIX)
        if key not in keys or not win.wants_time(m.log_time_ns):
            continue
        if m.envelope is not None:
            t_sim = m.envelope.t_sim
            t = t_sim if pace == "sim" else m.log_time_ns / 1e9
            first = t if first is None else first
            due = max(due, t - first)
        yield key, due, t_sim, m.raw


class _Progress:
    """The line on a terminal's stderr: position, rate, state, messages sent."""

    def __init__(self, pace: str) -> None:
        self.pace = pace
        self.shown = 0.0
        self.on = sys.stderr.isatty()

    def show(self, clock: PlaybackClock, sent: int, force: bool = False) -> None:
        if not self.on or (not force and time.monotonic() - self.shown < PROGRESS_S):
            return
        self.shown = time.monotonic()
        state = "paused " if clock.paused else "playing"
        print(f"\r[{state}] {clock.now():9.3f} s {self.pace} · rate {clock.rate:.2f}× · {sent} sent · {HELP}  ",
              end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.on:
            print(file=sys.stderr, flush=True)


class _Clock:
    """``coord.clock`` messages: the replay's position as simulated time, ``hz`` times per second."""

    def __init__(self, session: zenoh.Session, run: str, hz: float, pace: str) -> None:
        self.pub = session.declare_publisher(coord_key(run, "clock"))
        self.period, self.pace = 1 / hz, pace
        self.next = 0.0
        self.sent = 0

    def tick(self, clock: PlaybackClock, t_sim: float, due: float) -> None:
        """``t_sim`` and ``due`` of the message last sent (or next): with pace sim the position maps onto
        simulated time from there; with pace recv simulated time is that of the last message."""
        if time.monotonic() < self.next:
            return
        self.next = time.monotonic() + self.period
        at = t_sim + max(0.0, clock.now() - due) if self.pace == "sim" else t_sim
        body = {"rate": clock.rate, "paused": int(clock.paused)}
        self.pub.put(encode(messages.CLOCK.name, COORDINATOR, self.sent, at, body))
        self.sent += 1


def replay_to_zenoh(path: str | Path, bus: BusConfig, role: str = "rendezvous", win: Window = EVERYTHING,
                    playback: Playback | None = None, stop: Callable[[], bool] = lambda: False) -> dict[str, Any]:
    """Publish the recording on its own keys as ``playback`` says; returns counts and timing."""
    from gridswarm.bus import open_session

    playback = playback or Playback()
    keys = selected_keys(path, win)
    sent = 0
    lateness = elapsed = 0.0
    progress = _Progress(playback.pace)
    clock = PlaybackClock(rate=playback.rate, paused=playback.start_paused)
    with open_session(bus, role) as session, keyboard() as keys_in:  # type: ignore[arg-type]
        block = zenoh.CongestionControl.BLOCK
        pubs = {k: session.declare_publisher(k, congestion_control=block) for k in keys}
        ticks = _Clock(session, keys[0].split("/")[1], playback.clock_hz, playback.pace) if playback.clock_hz else None
        try:
            deadline = time.monotonic() + playback.wait_s
            while time.monotonic() < deadline and not all(p.matching_status.matching for p in pubs.values()):
                time.sleep(0.02)
            while True:
                t_first, t_last, last = None, None, None
                for i, (key, due, t_sim, payload) in enumerate(_timed(path, set(keys), win, playback.pace)):
                    if i == 0:  # the clock starts with the first message, not while the file is being opened
                        clock.restart()
                    while not stop():
                        for command in keys_in.take() if keys_in else []:
                            if command == "step":
                                clock.step(due)
                            else:
                                getattr(clock, command)()
                            progress.show(clock, sent, force=True)
                        if ticks is not None:
                            ticks.tick(clock, *(last or (t_sim, due)))
                        progress.show(clock, sent)
                        wait = clock.wait_s(due)
                        if wait <= 0:
                            break
                        time.sleep(min(wait, SLICE_S))
                    if stop():
                        break
                    if not clock.paused:
                        lateness = max(lateness, (clock.now() - due) / clock.rate)
                    pubs[key].put(payload)
                    clock.sent(due)
                    last = (t_sim, due)
                    t_last = time.monotonic()
                    t_first = t_first or t_last
                    sent += 1
                if t_first is not None and t_last is not None:
                    elapsed += t_last - t_first
                if not playback.loop or stop():
                    break
        finally:
            progress.show(clock, sent, force=True)
            progress.close()
            for p in [*pubs.values(), *([ticks.pub] if ticks is not None else [])]:
                p.undeclare()
    if sent == 0 and not stop():
        raise GridswarmError("nothing was replayed: no message of the selected keys lies in the --start/--end window")
    return {"sent": sent, "keys": len(keys), "rate": playback.rate, "final_rate": clock.rate, "pace": playback.pace,
            "elapsed_s": elapsed, "max_late_s": lateness, "clock_messages": ticks.sent if ticks else 0}
