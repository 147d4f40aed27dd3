"""Who takes part in a run, and the liveliness handshake that makes the start safe.

Zenoh delivers a put only to subscribers the publisher already knows. So before step 0 every participant must
know every other's subscribers. Each participant declares its subscribers, then its *alive* token; declarations
travel in order on a link, so seeing a peer's alive token means knowing its subscribers. Once a participant has
seen every expected alive token it declares its *ready* token; the coordinator starts the run when all are ready.

Tokens are per process, not per agent: a process of the plan (`gridswarm.plan.ProcessPlan`) declares one alive
and one ready token named for its first agent, its transport identity — so a shard host of 1 000 agents is two
tokens, not 2 000, and the join of 10 000 agents spreads a few dozen tokens. Every watcher reads a token as all
the agents of that process (``speaks_for``, the plan's `login_groups`): a process's token going *is* all its
agents going, as the process dying takes them all. A process that is no process of the plan (a bridge not in
``launch.bridges``, ids claimed at start) declares one token per agent, which every watcher reads as that agent.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence

import zenoh

from gridswarm.config.scenario import Scenario
from gridswarm.errors import GridswarmError, MissingAgentsError
from gridswarm.family import family
from gridswarm.names import COORDINATOR, RECORDER, alive_key, alive_keys, ready_key, ready_keys, token_agent
from gridswarm.plan import ProcessPlan

SpeaksFor = Mapping[str, Sequence[str]]  # token holder (a process's first agent) → the participants it carries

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


def speaks_for(scenario: Scenario, ids: Sequence[str] | None = None) -> dict[str, list[str]]:
    """Whose token speaks for whom in this run: each process of the plan's first agent → its agents (and the
    coordinator and the recorder for themselves); ``ids``: the population's, when the caller has them."""
    return ProcessPlan.of(scenario, ids).login_groups()


def token_holders(mine: Sequence[str], groups: SpeaksFor) -> list[str]:
    """The tokens a process carrying ``mine`` declares: one for its first agent when it is a process of the plan,
    else one per agent. A process that carries part of a shard host of the plan would be misread (that host's
    token stands for agents it does not carry): refused."""
    if list(groups.get(mine[0], ())) == list(mine):
        return [mine[0]]
    carried = set(mine)
    for holder, group in groups.items():
        if carried == set(group):  # the plan's process, its ids given in another order
            return [holder]
        if len(group) > 1 and carried & set(group):
            raise GridswarmError(f"{', '.join(mine)}: the process plan puts {holder} and {len(group) - 1} more in "
                                 f"one process ({', '.join(group[:4])}{' …' if len(group) > 4 else ''}); start "
                                 "that process with exactly those ids (launch.agents_per_process, launch.bridges)")
    return list(mine)


class Presence:
    """Tracks liveliness tokens under one prefix (alive or ready) for a set of expected participants; a token
    stands for the participants ``groups`` gives its holder (a process's agents), else for its holder alone."""

    def __init__(
        self, session: zenoh.Session, run: str, expected: Iterable[str], which: str = "alive",
        on_leave: Callable[[str, int], None] | None = None, on_join: Callable[[str], None] | None = None,
        groups: SpeaksFor | None = None,
    ) -> None:
        """``on_leave(who, wall ns)`` runs (on a Zenoh thread) for each expected participant whose token goes,
        ``on_join(who)`` for each whose token comes (first, or back)."""
        self.expected = set(expected)
        self.present: set[str] = set()
        self.on_leave = on_leave
        self.on_join = on_join
        self.groups = groups or {}
        self._cond = threading.Condition()
        keys = alive_keys(run) if which == "alive" else ready_keys(run)
        self._sub = session.liveliness().declare_subscriber(keys, self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        holder = token_agent(str(sample.key_expr))
        carried = self.groups.get(holder, (holder,))
        came = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            if came:
                self.present.update(carried)
            else:
                self.present.difference_update(carried)
            self._cond.notify_all()
        ours = [who for who in carried if who in self.expected]
        if came and self.on_join is not None:
            for who in ours:
                self.on_join(who)
        elif not came and self.on_leave is not None:
            now_ns = time.time_ns()
            for who in ours:
                self.on_leave(who, now_ns)

    def wait_all(self, timeout_s: float, what: str, said_s: float | None = None) -> None:
        """Until every expected participant is present; ``said_s``: the timeout the error names, when the wait
        is the rest of a longer one."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self.expected <= self.present:
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = self.expected - self.present
                    raise MissingAgentsError(what, missing, said_s or timeout_s, self._processes(missing))
                self._cond.wait(left)

    def _processes(self, missing: set[str]) -> list[str]:
        """The processes of several participants whose token is missing, by name (``tcl/0+499``)."""
        return sorted(f"{holder}+{len(group) - 1}" for holder, group in self.groups.items()
                      if len(group) > 1 and missing.intersection(group))

    def close(self) -> None:
        self._sub.undeclare()


class Membership:
    """Holds the alive and ready tokens of one process (one participant, or a shard's several: see the module
    docstring); `join` runs the handshake."""

    def __init__(
        self, session: zenoh.Session, run: str, me: str | Iterable[str], expected: Iterable[str],
        on_leave: Callable[[str, int], None] | None = None, on_join: Callable[[str], None] | None = None,
        groups: SpeaksFor | None = None,
    ) -> None:
        """``groups``: whose token speaks for whom (`speaks_for`); without it every token is one participant's."""
        self.session = session
        self.run = run
        self.mine = [me] if isinstance(me, str) else list(me)
        self.holders = token_holders(self.mine, groups or {})
        self.alive = Presence(session, run, expected, "alive", on_leave, on_join, groups)
        self._tokens: list[zenoh.LivelinessToken] = []

    def join(self, timeout_s: float) -> None:
        """Call after declaring every subscriber this process needs."""
        self._declare(alive_key)
        self.alive.wait_all(timeout_s, f"{self._who()} waiting for participants")
        self._declare(ready_key)

    def _who(self) -> str:
        return self.mine[0] if len(self.mine) == 1 else f"{self.mine[0]} and {len(self.mine) - 1} more"

    def _declare(self, key_of: Callable[[str, str], str]) -> None:
        liveliness = self.session.liveliness()
        self._tokens += [liveliness.declare_token(key_of(self.run, h)) for h in self.holders]

    def withdraw(self) -> None:
        """Undeclare this process's alive and ready tokens (its device is gone for now); see `restore`."""
        for token in reversed(self._tokens):
            token.undeclare()
        self._tokens.clear()

    def restore(self) -> None:
        """Declare the alive and ready tokens again after `withdraw` (only after `join`)."""
        self._declare(alive_key)
        self._declare(ready_key)

    def close(self) -> None:
        self.alive.close()
        self.withdraw()
