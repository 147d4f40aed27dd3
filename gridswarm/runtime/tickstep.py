"""Lockstep on the state board without a hand-over: step k runs inside the callback that received tick k.

On the board, tick k carries every input of step k, so nothing is left to wait for once it is decoded. Handing
the tick to the main thread (a queue, a wake-up, the GIL passed between two threads) then costs more than the
step itself: on 2 cores with 64 agent processes, each context switch is paid 64 times a step. Zenoh's own
ping-pong example answers from inside its callback in the same way.

The main thread arms the stepper once the run is announced, steps the ticks that came before that itself, then
only watches: the end of the run, an abort, a step that raised, or no progress within ``step_timeout_s``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from gridswarm.errors import CoordinatorAborted, StepTimeoutError
from gridswarm.runtime.clock import LockstepClock, Tick


class TickStepper:
    """``advance(tick)`` computes and publishes one step and returns False when the tick lacked its inputs (a
    malformed board, counted): the step then stays due, and a repeated tick may still bring them."""

    def __init__(self, clock: LockstepClock, advance: Callable[[Tick], bool], source: str) -> None:
        self.clock = clock
        self.advance = advance
        self.source = source  # who sends the ticks, for a timeout's message
        self.expected = 0
        self._armed = False
        self._starved = False  # the due tick came, without its inputs
        self._error: BaseException | None = None  # an abort, a tick ahead, or what a step raised
        self._progress_s = time.monotonic()
        self._cond = threading.Condition()

    @property
    def armed(self) -> bool:
        """Whether the main thread has handed stepping over to the tick callback (`run` was called)."""
        return self._armed

    def offer(self, tick: Tick) -> bool:
        """From the tick callback: True if the stepper took the tick (armed), False if the clock should queue it."""
        with self._cond:
            if not self._armed:
                return False
            self._take(tick)
            return True

    def abort(self) -> None:
        with self._cond:
            self._error = self._error or CoordinatorAborted()
            self._cond.notify_all()

    def _take(self, tick: Tick) -> None:
        if self._error is not None or self.expected > self.clock.steps:
            return  # the run is already over for this process
        try:
            if not self.clock.due(tick, self.expected):
                return  # a repeated tick
            stepped = self.advance(tick)
        except BaseException as exc:  # an abort, a tick ahead, a failed step: raised again in the main thread
            self._error = exc
        else:
            self._starved = not stepped
            if stepped:
                self.expected += 1
                self._progress_s = time.monotonic()
                if self.expected <= self.clock.steps:
                    return  # the watcher wakes for the end, an error or an abort, not every step
        self._cond.notify_all()

    def run(self) -> None:
        """Main thread: arm, step what was queued, and wait until the last step; raises what stopped the run."""
        timeout_s = self.clock.timeout_s
        with self._cond:
            self._armed = True
            self._progress_s = time.monotonic()
            while (tick := self.clock.try_get()) is not None:
                self._take(tick)
            while True:
                if self._error is not None:
                    raise self._error
                if self.expected > self.clock.steps:
                    return
                left = self._progress_s + timeout_s - time.monotonic()
                if left <= 0:
                    if self._starved:
                        raise StepTimeoutError(self.expected - 1, [f"{self.source} (board)"], timeout_s)
                    raise StepTimeoutError(self.expected, [f"{self.source} (tick)"], timeout_s)
                self._cond.wait(left)
