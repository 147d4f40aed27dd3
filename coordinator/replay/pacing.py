"""The playback clock of a replay: where in the recording it is, how fast it moves, whether it is paused.

``position`` is seconds of recorded time since the first replayed message — simulated time (``t_sim``) with
pace ``sim``, receive time (MCAP ``log_time``) with pace ``recv``. It moves at ``rate`` × the wall clock and
stands still while paused; a step jumps it to the next message. A message is due once the position has reached
its time, so a rate change or a pause takes effect at once, without rescheduling anything.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

RATE_STEP = 1.1  # + / − multiply or divide the rate by this (rosbag2 play: 10 %)
MIN_RATE, MAX_RATE = 0.01, 1000.0


@dataclass
class PlaybackClock:
    rate: float = 1.0
    paused: bool = False
    position: float = 0.0  # s of recorded time since the first message
    _wall: float = field(default_factory=time.monotonic)
    _step_to: float | None = None  # a step asked for while paused: the position to jump to

    def now(self) -> float:
        """Advance by the wall time since the last call, and return the position."""
        wall = time.monotonic()
        if not self.paused:
            self.position += (wall - self._wall) * self.rate
        self._wall = wall
        return self.position

    def restart(self) -> None:
        """Back to the first message, from now (a replay's start, or a loop's)."""
        self.position, self._wall, self._step_to = 0.0, time.monotonic(), None

    def wait_s(self, due: float) -> float:
        """Wall seconds until the position reaches ``due`` (inf while paused and no step is pending)."""
        if self._step_to is not None and due <= self._step_to:
            return 0.0
        if self.paused:
            return float("inf")
        return max(0.0, (due - self.now()) / self.rate)

    def toggle(self) -> None:
        self.now()
        self.paused = not self.paused

    def step(self, next_due: float) -> None:
        """Paused: let the next message out, moving the position to it."""
        if self.paused:
            self._step_to = next_due

    def sent(self, due: float) -> None:
        """A message with this time left: a pending step is used up (and the position follows it)."""
        if self._step_to is not None and due >= self._step_to:
            self.position = max(self.position, due)
            self._step_to = None

    def faster(self) -> None:
        self.now()
        self.rate = min(self.rate * RATE_STEP, MAX_RATE)

    def slower(self) -> None:
        self.now()
        self.rate = max(self.rate / RATE_STEP, MIN_RATE)
