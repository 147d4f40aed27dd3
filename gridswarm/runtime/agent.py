"""The agent runtime: device agents in one process, shaped like a zenoh example — open, declare, loop, close.

A process carries one agent by default, or a few (a shard host); each keeps its own id, keys and neighbours,
and the family's model steps all of them as rows of one array.

Evaluation order of one step (written down once):
  1. take the tick (lockstep: the coordinator's barrier; real time: the wall-clock deadline);
  2. read inputs per channel (lockstep: every in-neighbour's value of step k−1; real time: the newest heard);
  3. ``x ← family.step(x, inputs, refs, params, settings, t_{k−1}, dt)`` — step 0 publishes the initial state;
  4. publish every channel of every agent with ``seq = k`` and ``t_sim = k·dt``.

On the state board the tick brings every input with it, so the step runs in the tick's callback
(`gridswarm.runtime.tickstep`); on the mesh, in real time and in a resumed process, the main thread runs it.
"""

from __future__ import annotations

import gc
import itertools
import os
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import zenoh
from msgspec import UNSET

from gridswarm import messages, sched
from gridswarm.batch import batch_body, batch_type
from gridswarm.config.scenario import Scenario
from gridswarm.errors import CoordinatorAborted, GridswarmError, RunAborted, StepTimeoutError
from gridswarm.family import bodies, family
from gridswarm.impair import impairment
from gridswarm.names import COORDINATOR, coord_key, family_keys, key
from gridswarm.participants import Membership, expected_participants, join_timeout
from gridswarm.plan import ProcessPlan
from gridswarm.runtime.clock import ABORT, LockstepClock, RealtimeClock, Tick
from gridswarm.runtime.intake import ARRIVAL, Intake
from gridswarm.runtime.links import cannot_fit
from gridswarm.runtime.neighbours import NeighbourTable
from gridswarm.runtime.resume import Inputs, Resume, parse_resume
from gridswarm.runtime.tickstep import TickStepper
from gridswarm.security.auth import authentic, credentials_of, mac_of, transport_login
from gridswarm.state_board import BoardInbox, exchange_of, tick_decoder, tick_max_bytes
from gridswarm.timeline import refs_at
from gridswarm.wire import MAX_PAYLOAD_BYTES, REFUSED, Drop, DropCounter, Rejected, encode

LINKS_EVERY = 200  # steps between link reports (and one at the end), each process at its own phase of them


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Agent:
    """The agents of one process. Use as a context manager: entering declares, leaving undeclares everything."""

    def __init__(self, session: zenoh.Session, scenario: Scenario, agent_ids: Sequence[str]) -> None:
        self.session = session
        self.scenario = scenario
        self.run = scenario.run.name
        self.family = family(scenario.run.family)
        self.pop = self.family.population(scenario)
        self.ids = list(agent_ids)
        self.rows = [self.pop.index(a) for a in self.ids]
        # the processes' link reports spread over the period: all in one step would make it late for all of them
        self._links_phase = self.rows[0] * LINKS_EVERY // self.pop.n
        self.p = self.pop.rows(self.rows)
        self.x = self.pop.x0[np.asarray(self.rows)].copy()
        self.drops = DropCounter(log=lambda s: _log(f"[{', '.join(self.ids)}] {s}"))
        plan = ProcessPlan.of(scenario, self.pop.ids)
        batches = plan.batches()
        self.speaks_for = plan.login_groups()  # whose liveliness token stands for whom
        self.batch = plan.batches_of(self.ids)
        impair = impairment(scenario, self.family, self.pop)
        self.credentials = credentials_of(scenario)
        self.exchange = exchange_of(scenario, impair is not None and impair.active)
        self._tick_max_bytes = tick_max_bytes(self.pop.n, self.family.coupled) if self.exchange == "board" else \
            MAX_PAYLOAD_BYTES
        self._tick_decoder = tick_decoder() if self.credentials is None else None  # a signed tick: MAC first
        listens = {ch: self.pop.listens[ch].rows(np.asarray(self.rows)) for ch in self.family.coupled}
        self.tables: dict[str, NeighbourTable | BoardInbox] = {
            ch: BoardInbox(self.pop.ids, listens[ch], fields, ch, self.drops, COORDINATOR)
            if self.exchange == "board" else
            NeighbourTable(self.pop.ids, listens[ch], fields, mt.name, ch, drops=self.drops, batches=batches,
                           impair=impair, rows=self.rows, credentials=self.credentials)
            for ch, mt in self.family.channels.items()
            if (fields := self.family.coupled.get(ch))
        }
        self.published: Counter[str] = Counter()  # messages per own key
        self.carried: Counter[str] = Counter()  # messages carrying each agent's data (batches count for all)
        self.steps_done = 0
        self._cpu_from: float | None = None  # the process's CPU time when its first step began
        self.links_unsent: Counter[str] = Counter()  # per agent: its link reports too long for the wire
        self._unfit: dict[str, np.ndarray] = {}  # per channel: the rows whose link report cannot fit (`cannot_fit`)
        self._run_info: dict[str, Any] | None = None
        self._run_event = threading.Event()
        self._run_over = threading.Event()  # the coordinator's end or abort: it holds every report it will get
        self._aborted = False  # the coordinator aborted the run (before announcing it: a failed join)
        self._declared: list[Any] = []
        self.realtime = scenario.mode == "realtime"
        self.intakes: dict[str, Intake] = {}  # real time: per channel, the states queued since the last step
        # real time: receivers read their queues once per step, so each state asks Zenoh to stamp its arrival
        self._stamp = ARRIVAL if self.realtime else None
        self.clock: LockstepClock | RealtimeClock | None = None
        self.stepper: TickStepper | None = None  # the board: steps run in the tick callback
        if scenario.mode == "lockstep":
            self.clock = LockstepClock(scenario.run.steps, scenario.timing.step_timeout_s)
            if self.exchange == "board":
                self.stepper = TickStepper(self.clock, self._advance_now, COORDINATOR)
        # faults.on_agent_lost = "restart": checkpoints out; a respawned process is resumed (gridswarm.runtime.resume)
        self.restartable = scenario.faults.on_agent_lost == "restart"
        self.resumed: Resume | None = None

    # -- declare / undeclare -----------------------------------------------------------------------------
    def __enter__(self) -> Agent:
        s, run = self.session, self.run
        for ch, table in self.tables.items():
            if isinstance(table, NeighbourTable):  # on the board, the coordinator's tick brings the neighbours
                # this process's own states come back through its own subscriber, inside each put, unless told not
                # to: only worth it where one of its agents listens to another of them (a shard host's neighbours)
                own = zenoh.Locality.ANY if table.listens[:, self.rows].any() else zenoh.Locality.REMOTE
                keys = family_keys(run, self.family.name, ch)
                if self.realtime:  # read once per step by the loop (gridswarm.runtime.intake)
                    self.intakes[ch] = Intake(s, keys, table, self.pop.n, own,
                                               log=lambda text: _log(f"[{', '.join(self.ids)}] {text}"))
                    self._declared.append(self.intakes[ch])
                else:  # lockstep waits for step k−1's values: a callback per message wakes the loop when they are in
                    self._declared.append(s.declare_subscriber(keys, table.on_zenoh, allowed_origin=own))
        self._declared += [
            s.declare_subscriber(coord_key(run, "tick"), self._on_tick),
            s.declare_subscriber(coord_key(run, "run"), self._on_run),
            s.declare_subscriber(coord_key(run, "ref"), self._on_ref),
            s.declare_subscriber(coord_key(run, "status"), self._on_status),
        ]
        channels = [*self.family.channels, "links", "status"]
        # lockstep cannot lose a state (the barrier would stall), so publishers wait rather than drop; a closing
        # report is never dropped either: on a congested link (loss turned into TCP retransmission) real time
        # may shed states, but the coordinator waits for every report
        block = zenoh.CongestionControl.BLOCK
        congestion = block if self.scenario.mode == "lockstep" else None
        # not express (sent at once, past Zenoh's batching): tried, it took 1.5–2.5 ms off a lockstep step at N = 16
        # but made every real-time agent past the machine's edge late on every step, and in lockstep it let the
        # genuine states outrun an attacker's forgeries (benchmarks/README.md, "Express states, tried")
        self.pubs = {(a, ch): s.declare_publisher(key(run, a, ch), congestion_control=block if ch == "status"
                                                  else congestion)
                     for a in self.ids for ch in channels}
        if self.restartable:  # the process's checkpoints go out on its first agent's key
            checkpoint = key(run, self.ids[0], "checkpoint")
            self.pubs[(self.ids[0], "checkpoint")] = s.declare_publisher(checkpoint, congestion_control=congestion)
            self._declared.append(s.declare_subscriber(coord_key(run, "resume"), self._on_resume))
        self._declared += list(self.pubs.values())
        self._pub_keys = {ac: str(pub.key_expr) for ac, pub in self.pubs.items()}  # once, not per message
        self.membership = Membership(s, run, self.ids, expected_participants(self.scenario), on_leave=self._on_leave,
                                     groups=self.speaks_for)
        return self

    def __exit__(self, *exc: object) -> None:
        self.membership.close()
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()

    # -- coordinator callbacks (bad input counted, never raised) -----------------------------------------
    def _coord(self, sample: zenoh.Sample, expected: str, max_bytes: int = MAX_PAYLOAD_BYTES) -> dict[str, Any] | None:
        try:
            env = authentic(sample.payload.to_bytes(), mac_of(sample), COORDINATOR, self.credentials, max_bytes)
            if env.type != expected:
                raise Rejected(Drop.UNKNOWN_TYPE, env.type)
        except Rejected as exc:
            self.drops.count(COORDINATOR, exc.reason, exc.detail)
            return None
        return env.body

    def _on_tick(self, sample: zenoh.Sample) -> None:
        recv_ns = time.time_ns()
        tick = self._tick_of(sample)
        if tick is None or not isinstance(self.clock, LockstepClock):
            return
        k, refs, board, lost = tick
        for ch, table in self.tables.items():
            if isinstance(table, BoardInbox) and k > 0:
                table.on_board(k, board.get(ch) if isinstance(board, dict) else None, recv_ns)
            elif board and k > 0:  # the mesh: a repeated tick brings what a lost sender never sent
                table.fill_from_board(k, board.get(ch) if isinstance(board, dict) else None, self.scenario.run.dt)
        if lost:
            for table in self.tables.values():
                table.forget(lost)
        step = Tick(k, refs)
        if self.stepper is None or not self.stepper.offer(step):
            self.clock.push(step)

    def _tick_of(self, sample: zenoh.Sample) -> tuple[int, dict[str, float], Any, tuple[str, ...]] | None:
        """(k, refs, board, lost) of a tick, None if refused (counted). An unsigned run's genuine tick takes the
        compiled decoder; a signed one, or whatever that refuses, takes `_coord`, which names the reason."""
        if self._tick_decoder is not None:
            payload = sample.payload.to_bytes()
            try:
                env = self._tick_decoder.decode(payload) if len(payload) <= self._tick_max_bytes else None
            except REFUSED:
                env = None
            if env is not None and env.src == COORDINATOR:
                b = env.body
                return b.k, b.refs, {} if b.board is UNSET else b.board, () if b.lost is UNSET else tuple(b.lost)
        body = self._coord(sample, messages.TICK.name, self._tick_max_bytes)
        if body is None:
            return None
        return body["k"], body["refs"], body.get("board", {}), tuple(body.get("lost", ()))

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
        if body is not None and body["state"] in ("end", "abort"):
            self._run_over.set()
        if body is not None and body["state"] == "abort":
            self._aborted = True
            if isinstance(self.clock, LockstepClock):
                self.clock.push(ABORT)
                if self.stepper is not None:
                    self.stepper.abort()
            elif isinstance(self.clock, RealtimeClock):
                self.clock.abort()
            self._run_event.set()

    def _on_leave(self, who: str, _detected_ns: int) -> None:
        if who == COORDINATOR:  # nobody is left to acknowledge a report
            self._run_over.set()

    def _on_resume(self, sample: zenoh.Sample) -> None:
        body = self._coord(sample, messages.RESUME.name)
        if body is None or body["ids"] != self.ids or self._run_info is not None:
            return  # another process's, or this one runs already (a frozen one that came back)
        fields = [f"{ch}.{f}" for ch, table in self.tables.items() for f in table.fields]
        try:
            resume = parse_resume(body, state_shape=self.x.shape, n_agents=self.pop.n, fields=fields,
                                  steps=self.scenario.run.steps, lockstep=self.scenario.mode == "lockstep")
        except Rejected as exc:
            self.drops.count(COORDINATOR, exc.reason, exc.detail)
            return
        self.resume(resume)

    def resume(self, resume: Resume) -> None:
        """Take the run up where a lost predecessor process left it, instead of from its announcement."""
        self.x = resume.x.copy()
        self.resumed = resume
        for table in self.tables.values():
            if isinstance(table, NeighbourTable):
                table.joined_at(resume.k)
        if self.scenario.mode == "lockstep":
            self.clock = resume.lockstep_clock(self.scenario.run.steps, self.scenario.timing.step_timeout_s)
        self._run_info = resume.run
        self._run_event.set()

    # -- the loop ----------------------------------------------------------------------------------------
    def _put(self, agent: str, channel: str, type_: str, seq: int, t_sim: float, body: dict[str, Any],
             stamp: zenoh.TimestampInstrumentation | None = None) -> None:
        self._put_payload(agent, channel, encode(type_, agent, seq, t_sim, body), stamp)

    def _put_payload(self, agent: str, channel: str, payload: bytes,
                     stamp: zenoh.TimestampInstrumentation | None = None) -> None:
        pub = self.pubs[(agent, channel)]
        if self.credentials is None and stamp is None:  # lockstep unsigned, every state of every step: no keywords
            pub.put(payload)
        else:
            pub.put(payload, attachment=self._mac(agent, payload), timestamp_instrumentation=stamp)
        self.published[self._pub_keys[(agent, channel)]] += 1
        self.carried[agent] += 1

    def _mac(self, agent: str, payload: bytes) -> bytes | None:
        return self.credentials.sign(agent, payload) if self.credentials is not None else None

    def join(self) -> None:
        self.membership.join(join_timeout(self.scenario, self.ids[0]))

    def wait_for_run(self) -> dict[str, Any]:
        if not self._run_event.wait(self.scenario.timing.join_timeout_s) or self._run_info is None:
            raise CoordinatorAborted() if self._aborted else RunAborted("no run announcement from the coordinator")
        if self.realtime:
            info = self._run_info
            self.clock = RealtimeClock(info["steps"], info["dt"], info["speed"], info["epoch_ns"])
            self.clock.set_refs(refs_at(self.scenario, 0.0))
        return self._run_info

    def _inputs(self, k: int, wait_s: float) -> Inputs:
        for intake in self.intakes.values():
            intake.drain()
        if self.resumed is not None:  # a respawned process's first steps take the values its resume brought
            carried = self.resumed.inputs(k, self.tables, self.rows, lambda: self.family.fields(self.x, self.p))
            if carried is not None:
                return carried
        u, mask = {}, {}
        lockstep = isinstance(self.clock, LockstepClock)
        for ch, table in self.tables.items():
            u[ch], mask[ch] = (
                table.inputs_at(k - 1, wait_s) if lockstep else table.latest(self.scenario.faults.stale_after_s)
            )
        return u, mask

    def _publish_state(self, k: int, t_sim: float) -> None:
        for ch, fields in self.family.fields(self.x, self.p).items():
            if self.batch:
                type_ = batch_type(self.family.channels[ch]).name
                self._put(self.ids[0], ch, type_, k, t_sim, batch_body(self.ids, fields), self._stamp)
                self.carried.update(self.ids[1:])
                continue
            type_ = self.family.channels[ch].name
            for a, body in zip(self.ids, bodies(fields), strict=True):
                self._put(a, ch, type_, k, t_sim, body, self._stamp)

    def _publish_links(self, seq: int, t_sim: float) -> None:
        """Each agent's link report per channel; one no receiver could accept (longer than the wire carries) is
        counted in the closing report and said once, not built or sent."""
        unsent: Counter[str] = Counter()
        for ch, table in self.tables.items():
            too_long = self._unfit.get(ch)
            if too_long is None:  # the listens never change: an O(rows × N) sum, once, not every report
                too_long = self._unfit[ch] = cannot_fit(table.listens, table.ids, MAX_PAYLOAD_BYTES)
            unsent.update(self.ids[row] for row in np.flatnonzero(too_long))
            rows = np.flatnonzero(~too_long).tolist()
            for row, links in zip(rows, table.link_reports(rows), strict=True):
                a = self.ids[row]
                payload = encode(messages.LINKS.name, a, seq, t_sim, {**links, "channel": ch})
                if len(payload) > MAX_PAYLOAD_BYTES:
                    unsent[a] += 1
                    continue
                self._put_payload(a, "links", payload)
        if unsent and not self.links_unsent:
            _log(f"[{self.ids[0]} …] link reports of {len(unsent)} agents not sent: each lists more senders than "
                 f"one message of {MAX_PAYLOAD_BYTES // 1024} KiB carries; counted as links_unsent in their closing "
                 "reports")
        self.links_unsent.update(unsent)

    def _advance(self, tick: Tick, wait_s: float) -> None:
        """One step: inputs of step k−1 (waiting up to ``wait_s`` for them), the model, the states of step k."""
        k, dt = tick.k, self.scenario.run.dt
        if k > 0:
            u, mask = self._inputs(k, wait_s)
            self.x = self.family.step(self.x, u, mask, tick.refs, self.p, self.pop.settings, (k - 1) * dt, dt)
            if not np.isfinite(self.x).all():
                raise GridswarmError(f"{', '.join(self.ids)}: state became non-finite at step {k}")
        if self.restartable and k % self.scenario.faults.checkpoint_every == 0:  # before the states of step k
            self._put(self.ids[0], "checkpoint", messages.CHECKPOINT.name, k, k * dt,
                      {"ids": self.ids, "x": self.x.ravel().tolist()})
        self._publish_state(k, k * dt)
        if k and k % LINKS_EVERY == self._links_phase:
            self._publish_links(k, k * dt)
        self.steps_done = k

    def _advance_now(self, tick: Tick) -> bool:
        """The tick callback's step (`TickStepper`): False, not a wait, when its board was malformed."""
        try:
            self._advance(tick, 0.0)
        except StepTimeoutError:
            return False
        return True

    def loop(self) -> None:
        clock = self.clock
        assert clock is not None, "wait_for_run() first"
        if self.stepper is not None and self.resumed is None and clock is self.stepper.clock:
            self.stepper.run()
            return
        for tick in self._ticks(clock):  # the mesh, real time, a resumed process
            self._advance(tick, self.scenario.timing.step_timeout_s)
            clock.done()

    def _ticks(self, clock: LockstepClock | RealtimeClock) -> Iterable[Tick]:
        """The clock's ticks from this process's first step on (all of them unless it resumed)."""
        resumed = self.resumed
        if resumed is None:
            return clock
        if isinstance(clock, RealtimeClock):
            clock.set_refs(resumed.refs)  # not the run's initial ones: the timeline may have moved on
        if resumed.first > resumed.k:  # the checkpoint holds step k itself
            self._publish_state(resumed.k, resumed.k * self.scenario.run.dt)
            self.steps_done = resumed.k
        return itertools.dropwhile(lambda t: t.k < resumed.first, clock)

    def run_to_end(self) -> list[dict[str, Any]]:
        """Join, wait for the run, step it, and report — "failed" too, before re-raising what stopped it."""
        self.join()
        self.wait_for_run()
        if self.realtime:
            # what setup allocated (the population, the decoders, Zenoh's objects) goes to a generation the
            # collector never walks again: otherwise every process, doing the same work, reaches a full
            # collection at the same step, and each shard host of 32 was late 3–4 steps in a row at once
            gc.collect()
            gc.freeze()
        self._cpu_from = time.process_time()
        try:
            self.loop()
        except BaseException:
            self.report("failed")
            raise
        reports = self.report("done")
        # closing the session at once could discard a report still queued on a slow link (Zenoh does not flush
        # on close): stay until the coordinator ends the run, which it does only once it holds every report
        self._run_over.wait(self.scenario.timing.end_timeout_s)
        return reports

    def report(self, state: str) -> list[dict[str, Any]]:
        """Publish the last link report and each agent's closing status; returns the status bodies."""
        t_end = self.steps_done * self.scenario.run.dt
        for intake in self.intakes.values():  # what came after the last step counts as received too
            intake.drain()
        self._publish_links(self.steps_done + 1, t_end)
        received = sum(t.received for t in self.tables.values())
        cpu_s = 0.0 if self._cpu_from is None else time.process_time() - self._cpu_from
        out = []
        for a in self.ids:
            mine = {k: v for k, v in self.published.items() if k.startswith(key(self.run, a, ""))}
            body = {
                "state": state, "pid": os.getpid(), "host": socket.gethostname(),
                "published": self.carried[a], "received": received, "dropped": self.drops.by_reason(),
                "overruns": self.clock.overruns if self.clock else 0, "steps": self.steps_done,
                "published_by_key": mine, "links_unsent": self.links_unsent[a],
                "intake_full": sum(intake.full for intake in self.intakes.values()), "cpu_s": round(cpu_s, 4),
            }
            payload = encode(messages.AGENT_STATUS.name, a, 0, t_end, body)
            self.pubs[(a, "status")].put(payload, attachment=self._mac(a, payload))
            out.append(body)
        return out


def run_agent(scenario: Scenario, agent_ids: Sequence[str]) -> list[dict[str, Any]]:
    """Program of one agent process: open, declare, join, loop, report, close. Raises on failure."""
    from gridswarm.bus import open_session

    sched.apply(scenario)
    login = transport_login(scenario, agent_ids[0])
    with open_session(scenario.bus, login=login) as session, Agent(session, scenario, agent_ids) as agent:
        return agent.run_to_end()
