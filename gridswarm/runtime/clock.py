"""The two distributed clocks.

*Lockstep*: the coordinator's tick is a barrier. Tick k carries the references for the step from k−1 to k;
an agent computes step k from its neighbours' values of step k−1 and publishes it; the coordinator sends tick
k+1 only when every agent's step k has arrived. Deterministic, and equal to the in-process engine.

*Real time*: step k is due at ``epoch + k·dt/speed`` on the wall clock; an agent uses the newest neighbour values
it has. A step whose work ends after the next step is due is an overrun, counted.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field

from gridswarm.errors import CoordinatorAborted, RunAborted, StepTimeoutError


@dataclass(frozen=True, slots=True)
class Tick:
    k: int
    refs: dict[str, float] = field(default_factory=dict)


ABORT = Tick(-1)


class LockstepClock:
    """Ticks as the coordinator sends them (fed by a subscriber callback through `push`)."""

    def __init__(self, steps: int, timeout_s: float) -> None:
        self.steps = steps
        self.timeout_s = timeout_s
        self.overruns = 0  # a lockstep run has no deadlines
        self._ticks: queue.SimpleQueue[Tick] = queue.SimpleQueue()

    def push(self, tick: Tick) -> None:
        self._ticks.put(tick)

    def try_get(self) -> Tick | None:
        """The next queued tick, or None at once (`gridswarm.runtime.tickstep` drains what came before it was armed)."""
        try:
            return self._ticks.get_nowait()
        except queue.Empty:
            return None

    @staticmethod
    def due(tick: Tick, expected: int) -> bool:
        """Whether ``tick`` is the one to step now: False for a repeated one; raises `RunAborted` for an abort or
        a tick ahead of ``expected`` (shared by this iterator and `gridswarm.runtime.tickstep`)."""
        if tick is ABORT:
            raise CoordinatorAborted()
        if tick.k > expected:
            raise RunAborted(f"tick {tick.k} arrived while waiting for tick {expected}")
        return tick.k == expected

    def __iter__(self):
        expected = 0
        while expected <= self.steps:
            try:
                tick = self._ticks.get(timeout=self.timeout_s)
            except queue.Empty:
                raise StepTimeoutError(expected, ["coord/0 (tick)"], self.timeout_s) from None
            if self.due(tick, expected):
                yield tick
                expected += 1

    def done(self) -> None:
        """Lockstep needs no bookkeeping after a step; kept so both clocks share one loop."""


class RealtimeClock:
    """Paces steps 0…steps on the wall clock from ``epoch_ns``; references come from `set_refs`."""

    def __init__(self, steps: int, dt: float, speed: float, epoch_ns: int) -> None:
        self.steps = steps
        self.period_s = dt / speed
        self.epoch_s = epoch_ns / 1e9
        self.overruns = 0
        self.aborted = False
        self._refs: dict[str, float] = {}
        self._k = 0

    def set_refs(self, refs: dict[str, float]) -> None:
        self._refs = dict(refs)

    def abort(self) -> None:
        self.aborted = True

    def due(self, k: int) -> float:
        return self.epoch_s + k * self.period_s

    def __iter__(self):
        for k in range(self.steps + 1):
            if self.aborted:
                raise CoordinatorAborted()
            wait = self.due(k) - time.time()
            if wait > 0:
                time.sleep(wait)
            self._k = k
            yield Tick(k, self._refs)

    def done(self) -> None:
        """Call when step work is finished: late past the next due time counts an overrun."""
        if time.time() > self.due(self._k + 1):
            self.overruns += 1
