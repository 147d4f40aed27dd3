"""The agent runtime: one device agent in one process, shaped like a zenoh example — open, declare, loop, close.

Evaluation order of one step (written down once):
  1. take the tick (lockstep: the coordinator's barrier; real time: the wall-clock deadline);
  2. read inputs (lockstep: every in-neighbour's value of step k−1; real time: the newest heard);
  3. ``x ← family.step(x, inputs, refs, params, t_{k−1}, dt)`` — step 0 publishes the initial state;
  4. publish the state with ``seq = k`` and ``t_sim = k·dt``.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
from collections import Counter
from typing import Any

import numpy as np
import zenoh

from gridswarm import messages
from gridswarm.clock import ABORT, LockstepClock, RealtimeClock, Tick
from gridswarm.config import Scenario
from gridswarm.errors import GridswarmError, RunAborted
from gridswarm.family import body_of, family
from gridswarm.names import coord_key, family_keys, key
from gridswarm.neighbours import NeighbourTable
from gridswarm.participants import Membership, expected_participants
from gridswarm.wire import Drop, Rejected, decode, encode

LINKS_EVERY = 200  # steps between link reports (and one at the end)


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Agent:
    """One device agent. Use as a context manager: entering declares, leaving undeclares everything."""

    def __init__(self, session: zenoh.Session, scenario: Scenario, agent_id: str) -> None:
        self.session = session
        self.scenario = scenario
        self.run = scenario.run.name
        self.family = family(scenario.run.family)
        self.pop = self.family.population(scenario)
        self.me = agent_id
        self.i = self.pop.index(agent_id)
        self.p = self.pop.row(self.i)
        self.x = self.pop.x0[self.i : self.i + 1].copy()
        self.table = NeighbourTable(
            self.pop.ids, self.pop.in_neighbours(self.i), self.family.coupled,
            self.family.state_type.name, self.family.channel, log=lambda s: _log(f"[{agent_id}] {s}"),
        )
        self.published: Counter[str] = Counter()
        self.coord_drops = 0
        self.steps_done = 0
        self._run_info: dict[str, Any] | None = None
        self._run_event = threading.Event()
        self._declared: list[Any] = []
        self.clock: LockstepClock | RealtimeClock | None = None
        if scenario.mode == "lockstep":
            self.clock = LockstepClock(scenario.run.steps, scenario.timing.step_timeout_s)

    # -- declare / undeclare -----------------------------------------------------------------------------
    def __enter__(self) -> Agent:
        s, run = self.session, self.run
        state_keys = family_keys(run, self.family.name, self.family.channel)
        self._declared += [
            s.declare_subscriber(state_keys, self._on_state),
            s.declare_subscriber(coord_key(run, "tick"), self._on_tick),
            s.declare_subscriber(coord_key(run, "run"), self._on_run),
            s.declare_subscriber(coord_key(run, "ref"), self._on_ref),
            s.declare_subscriber(coord_key(run, "status"), self._on_status),
        ]
        self.state_pub = s.declare_publisher(key(run, self.me, self.family.channel))
        self.links_pub = s.declare_publisher(key(run, self.me, "links"))
        self.status_pub = s.declare_publisher(key(run, self.me, "status"))
        self._declared += [self.state_pub, self.links_pub, self.status_pub]
        self.membership = Membership(s, run, self.me, expected_participants(self.scenario))
        return self

    def __exit__(self, *exc: object) -> None:
        self.membership.close()
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()

    # -- coordinator callbacks (bad input counted, never raised) -----------------------------------------
    def _coord(self, sample: zenoh.Sample, expected: str) -> dict[str, Any] | None:
        try:
            env = decode(sample.payload.to_bytes())
            if env.type != expected or env.src != "coord/0":
                raise Rejected(Drop.SRC_MISMATCH, env.src)
        except Rejected as exc:
            self.table.drops.count("coord/0", exc.reason, exc.detail)
            return None
        return env.body

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.table.on_sample(str(sample.key_expr), sample.payload.to_bytes())

    def _on_tick(self, sample: zenoh.Sample) -> None:
        body = self._coord(sample, messages.TICK.name)
        if body is not None and isinstance(self.clock, LockstepClock):
            self.clock.push(Tick(body["k"], body["refs"]))

    def _on_run(self, sample: zenoh.Sample) -> None:
        body = self._coord(sample, messages.RUN.name)
        if body is not None and self._run_info is None:
            self._run_info = body
            self._run_event.set()

    def _on_ref(self, sample: zenoh.Sample) -> None:
        body = self._coord(sample, messages.REF.name)
        if body is not None and isinstance(self.clock, RealtimeClock):
            self.clock.set_refs(body["refs"])

    def _on_status(self, sample: zenoh.Sample) -> None:
        body = self._coord(sample, messages.STATUS.name)
        if body is not None and body["state"] == "abort":
            if isinstance(self.clock, LockstepClock):
                self.clock.push(ABORT)
            elif isinstance(self.clock, RealtimeClock):
                self.clock.abort()
            self._run_event.set()

    # -- the loop ----------------------------------------------------------------------------------------
    def _publish(self, pub: zenoh.Publisher, type_: str, seq: int, t_sim: float, body: dict[str, Any]) -> None:
        pub.put(encode(type_, self.me, seq, t_sim, body))
        self.published[str(pub.key_expr)] += 1

    def join(self) -> None:
        self.membership.join(self.scenario.timing.join_timeout_s)

    def wait_for_run(self) -> dict[str, Any]:
        if not self._run_event.wait(self.scenario.timing.join_timeout_s) or self._run_info is None:
            raise RunAborted("no run announcement from the coordinator")
        if self.scenario.mode == "realtime":
            info = self._run_info
            self.clock = RealtimeClock(info["steps"], info["dt"], info["speed"], info["epoch_ns"])
            from gridswarm.timeline import refs_at

            self.clock.set_refs(refs_at(self.scenario, 0.0))
        return self._run_info

    def loop(self) -> None:
        dt = self.scenario.run.dt
        fam, table, clock = self.family, self.table, self.clock
        assert clock is not None
        timeout = self.scenario.timing.step_timeout_s
        for tick in clock:
            k = tick.k
            if k > 0:
                if isinstance(clock, LockstepClock):
                    u, mask = table.inputs_at(k - 1, timeout)
                else:
                    u, mask = table.latest()
                self.x = fam.step(self.x, u, mask, tick.refs, self.p, (k - 1) * dt, dt)
                if not np.all(np.isfinite(self.x)):
                    raise GridswarmError(f"{self.me}: state became non-finite at step {k}")
            body = body_of(fam, self.x, self.p)[0]
            self._publish(self.state_pub, fam.state_type.name, k, k * dt, body)
            if k and k % LINKS_EVERY == 0:
                self._publish(self.links_pub, messages.LINKS.name, k, k * dt, table.link_report())
            self.steps_done = k
            clock.done()

    def report(self, state: str) -> dict[str, Any]:
        """Publish the last link report and the closing status; returns the status body."""
        t_end = self.steps_done * self.scenario.run.dt
        self._publish(self.links_pub, messages.LINKS.name, self.steps_done + 1, t_end, self.table.link_report())
        body = {
            "state": state,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "published": sum(self.published.values()),
            "received": self.table.received,
            "dropped": self.table.drops.by_reason(),
            "overruns": self.clock.overruns if self.clock else 0,
            "steps": self.steps_done,
            "published_by_key": dict(self.published),
        }
        self.status_pub.put(encode(messages.AGENT_STATUS.name, self.me, 0, t_end, body))
        return body


def run_agent(scenario: Scenario, agent_id: str) -> dict[str, Any]:
    """Program of one agent process: open, declare, join, loop, report, close. Raises on failure."""
    from gridswarm.bus import open_session

    with open_session(scenario.bus) as session, Agent(session, scenario, agent_id) as agent:
        agent.join()
        agent.wait_for_run()
        try:
            agent.loop()
        except BaseException:
            agent.report("failed")
            raise
        return agent.report("done")
