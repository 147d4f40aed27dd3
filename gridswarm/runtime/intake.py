"""Real time's intake: a channel's samples queued by Zenoh and read by the agent loop once per step.

A subscriber callback wakes Python once per message, on a Zenoh thread that must take the GIL from the loop —
about 1 000 wake-ups per step at N = 32 all-to-all. Real time only ever uses the newest value heard, so the loop
can just as well read everything queued since the last step, in its own thread, right before it needs the values
(`Intake.drain`).

What a late read would spoil is the link delay, taken when a message arrives. Zenoh keeps it: senders put their
states with ``ARRIVAL``, which asks the receiving session to stamp each sample at its receive interception point
(a Zenoh network thread, as it takes the message off the link), and `arrival_ns` reads that stamp back. A sample
without one (a publisher that did not ask for it, such as a test's bare put) is stamped when drained.

The queue is a Zenoh ring of ``STEPS_QUEUED`` steps of every sender's messages, so only a loop that many steps
behind loses any to it; a drain that finds the ring full is counted (`Intake.full`), since the losses it
caused then show up in the link statistics as the network's.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import zenoh

from gridswarm.runtime.neighbours import NeighbourTable, Received
from gridswarm.security.auth import mac_of

ARRIVAL = zenoh.TimestampInstrumentationBuilder().set_receive(True).build()
STEPS_QUEUED = 16
_RECEIVE = zenoh.InterceptionPoint.RECEIVE


def arrival_ns(sample: zenoh.Sample) -> int | None:
    """When Zenoh took ``sample`` off the link in this session (UNIX ns), or None if its sender asked for no stamp."""
    stack = sample.timestamp_stack
    if stack is None:
        return None
    record = stack.records[-1]  # the receiving session appends its own record last
    if record.point != _RECEIVE or record.is_custom:  # pyo3 enums: equal, not the same object
        return None
    return record.timestamp().get_time_as_ntp64().as_nanos()


class Intake:
    """One channel's subscription, queued in a Zenoh ring and drained into its `NeighbourTable` once per step."""

    def __init__(self, session: zenoh.Session, key_expr: str, table: NeighbourTable, senders: int,
                 allowed_origin: zenoh.Locality, log: Callable[[str], None] | None = None) -> None:
        self.table = table
        self._log = log
        self.capacity = STEPS_QUEUED * max(senders, 1)
        self.subscriber = session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(self.capacity),
                                                     allowed_origin=allowed_origin)
        self.full = 0  # drains that found the ring full: it may have dropped its oldest samples

    def drain(self) -> int:
        """Every sample queued since the last drain into the table, each at its arrival; returns how many."""
        table, take = self.table, self.subscriber.try_recv
        signed = table.credentials is not None
        bound = time.time_ns()  # no arrival is later than now: a forged stamp cannot keep a value fresh
        samples: list[Received] = []
        while (sample := take()) is not None:
            at = arrival_ns(sample)
            if at is None or at > bound:
                bound = time.time_ns()
                at = bound if at is None else min(at, bound)
            samples.append((str(sample.key_expr), sample.payload.to_bytes(), mac_of(sample) if signed else None, at))
        table.on_samples(samples)  # validated and stored in one call, in arrival order
        n = len(samples)
        if n >= self.capacity:
            self.full += 1
            if self.full == 1 and self._log is not None:
                self._log(f"the queue of {table.channel} states was full ({self.capacity}: {STEPS_QUEUED} steps of "
                          "every sender's) when read: this process is that late, and what the queue dropped will "
                          "count as lost in its link statistics; further ones counted as intake_full")
        return n

    def undeclare(self) -> None:
        self.subscriber.undeclare()
