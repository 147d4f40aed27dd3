"""An agent process's part of ``faults.on_agent_lost = "restart"`` (see `gridswarm.coordinator.utility.restarts`).

Every process checkpoints its full state rows every ``faults.checkpoint_every`` steps, before its states of the
step, so a checkpoint that reached the coordinator is never older than the states that did. A respawned process
does not know it is one: it joins like any other, and the coordinator's `coord.resume` — instead of the run
announcement, which went out long ago — tells it where it is. It then takes its state from the checkpoint and
its first inputs from the board values the resume carries, and steps on from the resumed step:

* checkpoint of step k−1: it computes step k as it would have;
* checkpoint of step k (it was lost between its checkpoint and its states): it publishes that state as step k;
* older (``checkpoint_every`` > 1, or real time): it takes the checkpoint for the state of step k−1 — the steps in
  between are lost, and the coordinator's summary counts them.

Both clocks count from step 0, so a resumed process skips the steps before its first one: a lockstep clock gets
a placeholder tick for each (pushed at once, never computed), a real-time clock yields them without waiting. The
lockstep resume also carries tick k's references and is itself that tick: Zenoh runs the callbacks of different
subscribers on different threads, so the coordinator's repeated tick k may well be handled before the resume.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from gridswarm import messages
from gridswarm.names import COORDINATOR, coord_key, key
from gridswarm.runtime.clock import LockstepClock, RealtimeClock, Tick
from gridswarm.wire import Drop, Rejected

if TYPE_CHECKING:
    from gridswarm.runtime.agent import Agent

Inputs = tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray]]


class AgentRestart:
    """Checkpoints out and the resume in, for the agents of one process; inert unless the policy is restart."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        faults = agent.scenario.faults
        self.active = faults.on_agent_lost == "restart"
        self.every = faults.checkpoint_every
        self.k: int | None = None  # the step this process resumed at (None: it started with the run)
        self.since = 0
        self.first = 0  # the first step it computes
        self.refs: dict[str, float] = {}  # the references in force at the resumed step
        self._boards: dict[int, tuple[dict[str, np.ndarray], bool]] = {}  # step → ("ch.f" → (N,) values, own?)
        self._heard = np.zeros(len(agent.pop.ids), dtype=bool)

    def declare(self, session: zenoh.Session) -> list[Any]:
        """The checkpoint publisher (on the process's first agent's key) and the resume subscriber."""
        if not self.active:
            return []
        a = self.agent
        block = zenoh.CongestionControl.BLOCK if a.scenario.mode == "lockstep" else None
        pub = session.declare_publisher(key(a.run, a.ids[0], "checkpoint"), congestion_control=block)
        a.pubs[(a.ids[0], "checkpoint")] = pub
        return [pub, session.declare_subscriber(coord_key(a.run, "resume"), self._on_resume)]

    def checkpoint(self, k: int) -> None:
        """Call before publishing the states of step k."""
        if self.active and k % self.every == 0:
            a = self.agent
            body = {"ids": a.ids, "x": a.x.ravel().tolist()}
            a._put(a.ids[0], "checkpoint", messages.CHECKPOINT.name, k, k * a.scenario.run.dt, body)

    def _on_resume(self, sample: zenoh.Sample) -> None:
        a = self.agent
        body = a._coord(sample, messages.RESUME.name)
        if body is None or body["ids"] != a.ids or a._run_info is not None:
            return  # another process's, or this one runs already (a frozen one that came back)
        try:
            messages.RUN.check(body["run"])
            boards = self._unpack(body)
        except Rejected as exc:
            a.drops.count(COORDINATOR, exc.reason, exc.detail)
            return
        a.x = np.asarray(body["x"], dtype=np.float64).reshape(a.x.shape)
        self.k, self.since, self.refs = body["k"], body["since"], body["refs"]
        self._boards = boards
        self.first = self.k + 1 if self.since >= self.k else self.k
        if a.scenario.mode == "lockstep":
            clock = LockstepClock(a.scenario.run.steps, a.scenario.timing.step_timeout_s)
            for j in range(self.first):
                clock.push(Tick(j))
            if self.first == self.k:
                clock.push(Tick(self.k, self.refs))  # the repeated tick k is then a duplicate, wherever it lands
            a.clock = clock
        a._run_info = body["run"]
        a._run_event.set()

    def _unpack(self, body: dict[str, Any]) -> dict[int, tuple[dict[str, np.ndarray], bool]]:
        """Board blocks → per step the (N,) values of each coupled field, zero outside ``cols``."""
        a = self.agent
        if len(body["x"]) != a.x.size:
            raise Rejected(Drop.BODY, f"resume x has {len(body['x'])} values, the process's state {a.x.size}")
        n_all, cols, names, k = len(a.pop.ids), body["cols"], body["fields"], body["k"]
        if any(j >= n_all for j in cols):
            raise Rejected(Drop.RANGE, "resume column outside the population")
        if names != [f"{ch}.{f}" for ch, table in a.tables.items() for f in table.fields]:
            raise Rejected(Drop.BODY, f"resume fields {names} are not this family's coupled fields")
        out = {}
        for name, step, own in (("prev", k - 1, False), ("now", k if a.scenario.mode == "lockstep" else k - 1, True)):
            flat = body.get(name)
            if flat is None:
                continue
            if len(flat) != len(names) * len(cols):
                raise Rejected(Drop.BODY, f"resume {name}: {len(flat)} values for {len(names)} × {len(cols)}")
            values = {}
            for i, f in enumerate(names):
                values[f] = np.zeros(n_all)
                values[f][cols] = flat[i * len(cols) : (i + 1) * len(cols)]
            out[step] = (values, own)
        self._heard[cols] = True
        return out

    def ticks(self, clock: Iterable[Tick]) -> Iterable[Tick]:
        """The clock's ticks from this process's first step on (all of them unless it resumed)."""
        if self.k is None:
            return clock
        a = self.agent
        if isinstance(clock, RealtimeClock):
            clock.set_refs(self.refs)  # not the run's initial ones: the timeline may have moved on
        if self.first > self.k:  # the checkpoint holds step k itself
            a._publish_state(self.k, self.k * a.scenario.run.dt)
            a.steps_done = self.k
        return itertools.dropwhile(lambda t: t.k < self.first, clock)

    def inputs(self, k: int) -> Inputs | None:
        """The resume's board values as the inputs of step k, when it carries those of step k−1 (else None).
        ``own``: the process's own columns come from its state now (the board has its lost predecessor's)."""
        entry = self._boards.pop(k - 1, None)
        if entry is None:
            return None
        values, own = entry
        a = self.agent
        heard = self._heard.copy()
        mine = a.family.fields(a.x, a.p) if own else {}
        u, mask = {}, {}
        for ch, table in a.tables.items():
            u[ch] = {}
            for f in table.fields:
                row = values[f"{ch}.{f}"].copy()
                if own:
                    row[a.rows] = mine[ch][f]
                u[ch][f] = row[None, :]
            if own:
                heard[a.rows] = True
            mask[ch] = table.listens & heard[None, :]
        return u, mask
