"""Who takes part in a run, and the liveliness handshake that makes the start safe.

Zenoh delivers a put only to subscribers the publisher already knows. So before step 0 every participant must
know every other's subscribers. Each participant declares its subscribers, then its *alive* token; declarations
travel in order on a link, so seeing a peer's alive token means knowing its subscribers. Once a participant has
seen every expected alive token it declares its *ready* token; the coordinator starts the run when all are ready.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable

import zenoh

from gridswarm.config.scenario import Scenario
from gridswarm.errors import MissingAgentsError
from gridswarm.family import family
from gridswarm.names import COORDINATOR, RECORDER, alive_key, alive_keys, ready_key, ready_keys, token_agent

JOIN_MARGIN_S = 5.0  # every participant but the coordinator waits this much longer to join


def join_timeout(scenario: Scenario, who: str) -> float:
    """How long ``who`` waits for the others to join: the coordinator ``timing.join_timeout_s``, the others longer,
    since its wait began before they started — so a join that fails ends with the coordinator's abort and its
    summary naming who is missing, not with an agent or the recorder blamed for it."""
    return scenario.timing.join_timeout_s + (0.0 if who == COORDINATOR else JOIN_MARGIN_S)


def expected_participants(scenario: Scenario, with_recorder: bool | None = None) -> list[str]:
    """Every agent of the scenario, the coordinator, and the recorder when recording."""
    ids = list(family(scenario.run.family).population(scenario).ids)
    record = scenario.record.enabled if with_recorder is None else with_recorder
    return ids + [COORDINATOR] + ([RECORDER] if record else [])


class Presence:
    """Tracks liveliness tokens under one prefix (alive or ready) for a set of expected participants."""

    def __init__(
        self, session: zenoh.Session, run: str, expected: Iterable[str], which: str = "alive",
        on_leave: Callable[[str, int], None] | None = None, on_join: Callable[[str], None] | None = None,
    ) -> None:
        """``on_leave(who, wall ns)`` runs (on a Zenoh thread) when an expected participant's token goes,
        ``on_join(who)`` when one's token comes (first, or back)."""
        self.expected = set(expected)
        self.present: set[str] = set()
        self.on_leave = on_leave
        self.on_join = on_join
        self._cond = threading.Condition()
        keys = alive_keys(run) if which == "alive" else ready_keys(run)
        self._sub = session.liveliness().declare_subscriber(keys, self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        who = token_agent(str(sample.key_expr))
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.present.add(who)
            else:
                self.present.discard(who)
            self._cond.notify_all()
        if sample.kind == zenoh.SampleKind.DELETE and who in self.expected and self.on_leave is not None:
            self.on_leave(who, time.time_ns())
        if sample.kind == zenoh.SampleKind.PUT and who in self.expected and self.on_join is not None:
            self.on_join(who)

    def wait_all(self, timeout_s: float, what: str, said_s: float | None = None) -> None:
        """Until every expected participant is present; ``said_s``: the timeout the error names, when the wait
        is the rest of a longer one."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self.expected <= self.present:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise MissingAgentsError(what, self.expected - self.present, said_s or timeout_s)
                self._cond.wait(left)

    def close(self) -> None:
        self._sub.undeclare()


class Membership:
    """Holds the alive and ready tokens of the participants of one process (one, or a shard's several);
    `join` runs the handshake of the module docstring."""

    def __init__(
        self, session: zenoh.Session, run: str, me: str | Iterable[str], expected: Iterable[str],
        on_leave: Callable[[str, int], None] | None = None, on_join: Callable[[str], None] | None = None,
    ) -> None:
        self.session = session
        self.run = run
        self.mine = [me] if isinstance(me, str) else list(me)
        self.alive = Presence(session, run, expected, "alive", on_leave, on_join)
        self._tokens: list[zenoh.LivelinessToken] = []

    def join(self, timeout_s: float) -> None:
        """Call after declaring every subscriber this process needs."""
        liveliness = self.session.liveliness()
        self._tokens += [liveliness.declare_token(alive_key(self.run, a)) for a in self.mine]
        self.alive.wait_all(timeout_s, f"{', '.join(self.mine)} waiting for participants")
        self._tokens += [liveliness.declare_token(ready_key(self.run, a)) for a in self.mine]

    def withdraw(self) -> None:
        """Undeclare this process's alive and ready tokens (its device is gone for now); see `restore`."""
        for token in reversed(self._tokens):
            token.undeclare()
        self._tokens.clear()

    def restore(self) -> None:
        """Declare the alive and ready tokens again after `withdraw` (only after `join`)."""
        liveliness = self.session.liveliness()
        self._tokens += [liveliness.declare_token(k(self.run, a)) for k in (alive_key, ready_key) for a in self.mine]

    def close(self) -> None:
        self.alive.close()
        self.withdraw()
