"""The utility coordinator: discovers the agents, announces the run, drives it, ends it, writes the summary.

Lockstep: publish tick k (with the references of the step), wait until every agent's state of step k has
arrived on every channel, repeat. Real time: announce an epoch a little in the future, publish references on
the timeline's wall-clock schedule (every step when the family runs a utility), and wait for the agents'
closing reports. The coordinator keeps a *board* of every agent's newest published fields: the family's
`Utility` (if any) computes the next step's references from it, exactly as the engine does from its arrays.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from gridswarm import messages, sched
from gridswarm.batch import BATCH_SUFFIX, batch_type, unbatch
from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.utility.restarts import Restarts
from gridswarm.errors import MissingAgentsError, RunAborted, StepTimeoutError
from gridswarm.family import family
from gridswarm.impair import impairment
from gridswarm.names import COORDINATOR, RECORDER, coord_key, family_keys, split_key
from gridswarm.participants import Membership, Presence, expected_participants
from gridswarm.plan import ProcessPlan
from gridswarm.security.auth import authentic, credentials_of, mac_of, transport_login
from gridswarm.state_board import board_entry, exchange_of
from gridswarm.timeline import refs_at, step_refs
from gridswarm.wire import Drop, DropCounter, Rejected, encode

REALTIME_LEAD_S = 0.5  # the epoch is announced this far ahead so every agent starts on time
LEAVE_GRACE_S = 0.5  # an agent that left may still have its closing report in flight


class Coordinator:
    def __init__(self, session: zenoh.Session, scenario: Scenario) -> None:
        self.session = session
        self.scenario = scenario
        self.run = scenario.run.name
        self.family = family(scenario.run.family)
        self.pop = self.family.population(scenario)
        self.utility = self.family.utility(scenario, self.pop)
        self.credentials = credentials_of(scenario)
        self.agents = list(self.pop.ids)
        n = len(self.agents)
        self.board = {ch: {f: np.zeros(n) for f in mt.fields if mt.fields[f].kind == "float"}
                      for ch, mt in self.family.channels.items()}
        self._channel_of_type = {mt.name: ch for ch, mt in self.family.channels.items()}
        self._channel_of_type |= {batch_type(mt).name: ch for ch, mt in self.family.channels.items()}
        self._shards = ProcessPlan.of(scenario, self.agents).batches()  # whose batches carry which agents
        self._column = {a: j for j, a in enumerate(self.agents)}
        self.drops = DropCounter()
        self.published: Counter[str] = Counter()
        self.statuses: dict[str, dict[str, Any]] = {}
        self._latest_seq = {ch: np.full(n, -1, dtype=np.int64) for ch in self.family.channels}
        self._t_pub = {ch: np.zeros(n, dtype=np.int64) for ch in self.family.channels}
        impair = impairment(scenario, self.family, self.pop)
        self.exchange = exchange_of(scenario, impair is not None and impair.active)
        self._tick: dict[str, Any] | None = None  # the tick the barrier waits on (re-sent when the lost change)
        # lockstep: (channel, agent) states of step `_wait_k` still to come; the barrier is woken once, when the
        # last one arrives, not on each of the N (a thread switch per message is what a hub cannot afford)
        self._wait_k = -1
        self._pending = 0
        self._cond = threading.Condition()
        self._declared: list[Any] = []
        self.ticks = 0
        self.wall_s = 0.0
        self.running = False
        self.lost: dict[str, dict[str, int]] = {}  # agent → {"detected_ns", "step"}
        self.outages: list[dict[str, Any]] = []  # participants that were lost and came back
        self._last_step_s = float("inf")  # wall time from which agents may end normally
        self._abort: str | None = None
        self._t_open = time.monotonic()
        self.announcement: dict[str, Any] | None = None
        self.restarts = Restarts(self)  # faults.on_agent_lost = "restart": checkpoints, and resuming the respawned

    def __enter__(self) -> Coordinator:
        s, run = self.session, self.run
        self._declared += [s.declare_subscriber(family_keys(run, self.family.name, ch), self._on_state)
                           for ch in self.family.channels]
        self._declared.append(s.declare_subscriber(f"gs/{run}/*/*/status", self._on_status))
        block = zenoh.CongestionControl.BLOCK  # a lost tick or announcement would stall the run
        self.pubs = {ch: s.declare_publisher(coord_key(run, ch), congestion_control=block)
                     for ch in ("run", "tick", "ref", "event", "status")}
        self._declared += list(self.pubs.values())
        self._declared += self.restarts.declare(s)
        self.membership = Membership(s, run, COORDINATOR, expected_participants(self.scenario), self._on_leave,
                                     self._on_join)
        self.ready = Presence(s, run, expected_participants(self.scenario), "ready", on_join=self.restarts.on_ready)
        return self

    def __exit__(self, *exc: object) -> None:
        self.ready.close()
        self.membership.close()
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()

    # -- callbacks ----------------------------------------------------------------------------------------
    def _decoded(self, sample: zenoh.Sample) -> tuple[str, Any] | None:
        parts = split_key(str(sample.key_expr))
        source = parts[1] if parts else str(sample.key_expr)
        try:
            if source not in self._column:
                raise Rejected(Drop.UNKNOWN_SOURCE, source)
            env = authentic(sample.payload.to_bytes(), mac_of(sample), source, self.credentials)
        except Rejected as exc:
            with self._cond:
                self.drops.count(source, exc.reason, exc.detail)
            return None
        return source, env

    def _on_state(self, sample: zenoh.Sample) -> None:
        got = self._decoded(sample)
        if got is None:
            return
        source, env = got
        ch = self._channel_of_type.get(env.type)
        if ch is None:
            with self._cond:
                self.drops.count(source, Drop.UNKNOWN_TYPE, env.type)
            return
        fields = list(self.board[ch])
        try:
            if env.type.endswith(BATCH_SUFFIX):
                if source not in self._shards:
                    raise Rejected(Drop.SRC_MISMATCH, f"{source} sends batches but leads no shard")
                entries = unbatch(env.body, fields, self._shards[source])
            else:
                entries = [(source, tuple(env.body[f] for f in fields))]
        except Rejected as exc:
            with self._cond:
                self.drops.count(source, exc.reason, exc.detail)
            return
        with self._cond:
            latest, board, t_pub = self._latest_seq[ch], self.board[ch], self._t_pub[ch]
            for agent, values in entries:
                j = self._column[agent]
                if env.seq > latest[j]:
                    if latest[j] < self._wait_k <= env.seq:
                        self._pending -= 1
                    latest[j] = env.seq
                    t_pub[j] = env.t_pub
                    for f, v in zip(fields, values, strict=True):
                        board[f][j] = v
                else:  # on the board the coordinator is every state's only receiver: it is the one to tell
                    reason = Drop.DUPLICATE if env.seq == latest[j] else Drop.REPLAY
                    self.drops.count(agent, reason, f"seq {env.seq} after {latest[j]}")
            if self._pending <= 0 or self.lost:  # with agents lost, _wait_states decides who is still awaited
                self._cond.notify_all()

    def _on_status(self, sample: zenoh.Sample) -> None:
        if split_key(str(sample.key_expr)) == (self.run, RECORDER, "status"):
            self._on_recorder_status(sample)
            return
        got = self._decoded(sample)
        if got is not None and got[1].type == messages.AGENT_STATUS.name:
            with self._cond:
                if self.restarts.failed_mid_run(got[0], got[1].body):
                    return  # its process exits and is restarted: its leaving is the loss
                self.statuses[got[0]] = got[1].body
                self.lost.pop(got[0], None)  # it had only left a little ahead of its report
                self._cond.notify_all()

    def _on_join(self, who: str) -> None:
        """A lost agent's token is back (a re-plugged board, a restarted agent): it takes part again, and the end
        waits for its closing report."""
        with self._cond:
            gone = self.lost.pop(who, None)
            if gone is not None:
                back_ns = time.time_ns()
                self.outages.append({"id": who, "lost_ns": gone["detected_ns"], "back_ns": back_ns,
                                     "gap_s": round((back_ns - gone["detected_ns"]) / 1e9, 4)})
                print(f"coordinator: {who} back at step {self.ticks}", flush=True)
                self._cond.notify_all()

    def _on_recorder_status(self, sample: zenoh.Sample) -> None:
        """The recorder cannot write (a full disk): the run stops, with its reason, rather than lose data."""
        try:
            env = authentic(sample.payload.to_bytes(), mac_of(sample), RECORDER, self.credentials)
        except Rejected as exc:
            with self._cond:
                self.drops.count(RECORDER, exc.reason, exc.detail)
            return
        if env.type == messages.RECORDER_STATUS.name and env.body["state"] == "failed":
            with self._cond:
                self._abort = f"recorder failed: {env.body['reason']}"
                self._cond.notify_all()

    def _on_leave(self, who: str, detected_ns: int) -> None:
        """An expected participant's alive token went: the scenario's policy decides (faults.on_agent_lost).

        Zenoh sends declarations ahead of data, so an agent that ends normally may be seen leaving just before
        its last state and closing report arrive: a loss is revoked when the report comes, and an abort waits
        `LEAVE_GRACE_S` for it."""
        with self._cond:
            if self._abort is not None:
                return  # the run is already stopping, for a reason a later loss must not overwrite
            if not self.running or who in self.statuses or who in self.lost or time.time() >= self._last_step_s:
                return  # before the run, after its last step or its closing report: leaving is normal
            if who == COORDINATOR:
                return  # our own token seen gone: our link to the others is down (a router restart), not us
            if self.restarts.take(who, detected_ns):
                return  # on_agent_lost = "restart": the launcher respawns its process, which rejoins
            continuing = self.scenario.faults.on_agent_lost == "continue"
            if who not in self._column and not continuing:  # the recorder: without it the run would lose data
                self._abort = f"{who} lost at step {self.ticks}"
            else:
                self.lost[who] = {"detected_ns": detected_ns, "step": self.ticks}
                if self.scenario.faults.on_agent_lost == "continue":
                    print(f"coordinator: {who} lost at step {self.ticks}; continuing without it", flush=True)
                else:
                    threading.Timer(LEAVE_GRACE_S, self._abort_unless_reported, args=(who,)).start()
            self._cond.notify_all()

    def _abort_unless_reported(self, who: str) -> None:
        with self._cond:
            gone = self.lost.get(who)  # None: its report came, or its token came back (`_on_join`)
            if gone is not None and self.running:
                self._abort = f"{who} lost at step {gone['step']}"
                self._cond.notify_all()

    def _check_abort(self) -> None:
        if self._abort is not None:
            raise RunAborted(self._abort)

    def _sleep_until(self, wall_s: float) -> None:
        """Sleep, but wake at once for an abort."""
        with self._cond:
            while (left := wall_s - time.time()) > 0:
                self._check_abort()
                self.restarts.realtime()
                self._cond.wait(min(left, 0.2))
            self._check_abort()

    # -- publishing ---------------------------------------------------------------------------------------
    def _put(self, channel: str, type_: str, seq: int, t_sim: float, body: dict[str, Any]) -> None:
        self._send(self.pubs[channel], encode(type_, COORDINATOR, seq, t_sim, body))
        self.published[str(self.pubs[channel].key_expr)] += 1

    def _send(self, pub: zenoh.Publisher, payload: bytes) -> None:
        mac = self.credentials.sign(COORDINATOR, payload) if self.credentials is not None else None
        pub.put(payload, attachment=mac)

    # -- the run ------------------------------------------------------------------------------------------
    def start(self) -> dict[str, Any]:
        """Handshake, then announce the run; returns the announcement."""
        timing = self.scenario.timing
        self.membership.join(timing.join_timeout_s)
        self.ready.wait_all(timing.join_timeout_s, "coordinator waiting for ready participants")
        run = self.scenario.run
        lead = REALTIME_LEAD_S if self.scenario.mode == "realtime" else 0.0
        print(f"coordinator: {len(self.agents)} agents ready after {time.monotonic() - self._t_open:.2f} s", flush=True)
        info = {
            "run_id": self.run, "mode": self.scenario.mode, "epoch_ns": time.time_ns() + int(lead * 1e9),
            "seed": run.seed, "dt": run.dt, "steps": run.steps, "speed": run.speed,
        }
        self.running = True
        self.announcement = info
        self._put("run", messages.RUN.name, 0, 0.0, info)
        return info

    def _wait_states(self, k: int) -> None:
        timeout = self.scenario.timing.step_timeout_s
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                self._check_abort()
                # cheap test first: it runs on every wake-up, i.e. on every state message of the step
                if not self.lost and min(int(s.min()) for s in self._latest_seq.values()) >= k:
                    return
                if self.exchange == "mesh" and sorted(self.lost) != (self._tick or {}).get("lost", []):
                    self._cond.release()  # publishing can block: never under the lock the callbacks need
                    try:
                        self._retick_for_lost(k)
                    finally:
                        self._cond.acquire()
                live = np.array([a not in self.lost for a in self.agents])
                behind = np.min(np.stack(list(self._latest_seq.values())), axis=0)
                if not live.any() or behind[live].min() >= k:
                    return
                deadline = self.restarts.barrier(k, deadline)  # waits for a restarting process, resumes it
                left = deadline - time.monotonic()
                if left <= 0:
                    late = [a for a, s, ok in zip(self.agents, behind, live, strict=True) if ok and s < k]
                    raise StepTimeoutError(k, late, timeout)
                self._cond.wait(min(left, 0.5))

    def step_refs(self, k: int) -> dict[str, float]:
        """References for the step from k−1 to k: the timeline's, then the utility's on the board of step k−1."""
        refs = step_refs(self.scenario, k)
        if self.utility is None or k == 0:
            return refs
        with self._cond:
            board = {ch: {f: v.copy() for f, v in fields.items()} for ch, fields in self.board.items()}
        return self.utility.refs(k, (k - 1) * self.scenario.run.dt, board, refs)

    def drive_lockstep(self) -> None:
        dt = self.scenario.run.dt
        events = sorted(self.scenario.timeline, key=lambda e: e.t)
        previous: dict[str, float] | None = None
        for k in range(self.scenario.run.steps + 1):
            refs = self.step_refs(k)
            # record when a timeline entry takes effect
            if previous is not None and refs != previous and self.utility is None:
                names = ", ".join(e.name for e in events if (k - 2) * dt < e.t <= (k - 1) * dt + 1e-12)
                self._put("event", messages.EVENT.name, k, (k - 1) * dt, {"name": names or "set", "refs": refs})
            previous = refs
            tick: dict[str, Any] = {"k": k, "refs": refs}
            if k == self.scenario.run.steps:
                self._last_step_s = time.time()
            if self.lost:
                tick["lost"] = sorted(self.lost)
            if self.exchange == "board" and k > 0:
                tick["board"] = self._board_of_step()
            self._tick = tick
            with self._cond:
                self._wait_k = k
                self._pending = sum(int((s < k).sum()) for s in self._latest_seq.values())
                self.restarts.ticked(k)
            self._put("tick", messages.TICK.name, k, k * dt, tick)
            self._wait_states(k)
            self.ticks = k + 1

    def _board_of_step(self) -> dict[str, Any]:
        """The coupled fields of every agent as the barrier left them (step k−1), for tick k."""
        with self._cond:
            return {ch: board_entry(self._latest_seq[ch], self._t_pub[ch], {f: self.board[ch][f] for f in fields})
                    for ch, fields in self.family.coupled.items() if fields}

    def _retick_for_lost(self, k: int) -> None:
        """Re-send tick k with the lost list: on the mesh, an agent may be waiting for a step-(k−1) value the
        lost one sent the coordinator but not it; the repeated tick makes it drop that neighbour and go on."""
        with self._cond:
            self._tick = {**self._tick, "lost": sorted(self.lost)}
        self._put("tick", messages.TICK.name, k, k * self.scenario.run.dt, self.repeated_tick())

    def repeated_tick(self) -> dict[str, Any] | None:
        """The tick the barrier waits on, to send again; on the mesh with the board of step k−1, from which an
        agent takes a value the lost (or restarting) sender never delivered to it."""
        if self._tick is None or self.exchange == "board" or self._tick["k"] == 0:
            return self._tick
        return {**self._tick, "board": self._board_of_step()}

    def drive_realtime(self, info: dict[str, Any]) -> None:
        run = self.scenario.run
        epoch_s = info["epoch_ns"] / 1e9
        self._last_step_s = epoch_s + (run.steps - 1) * run.dt / run.speed
        if self.utility is not None:
            self._drive_utility_realtime(epoch_s)
            return
        for seq, entry in enumerate(sorted(self.scenario.timeline, key=lambda e: e.t), start=1):
            if entry.t > run.duration:
                break
            self._sleep_until(epoch_s + entry.t / run.speed)
            refs = refs_at(self.scenario, entry.t)
            self._put("ref", messages.REF.name, seq, entry.t, {"refs": refs})
            self._put("event", messages.EVENT.name, seq, entry.t, {"name": entry.name, "refs": refs})
        self._sleep_until(epoch_s + run.duration / run.speed)

    def _drive_utility_realtime(self, epoch_s: float) -> None:
        """Real time with a utility: new references every step, from the newest board."""
        run = self.scenario.run
        for k in range(1, run.steps + 1):
            self._sleep_until(epoch_s + (k - 1) * run.dt / run.speed)
            self._put("ref", messages.REF.name, k, (k - 1) * run.dt, {"refs": self.step_refs(k)})
        self._sleep_until(epoch_s + run.duration / run.speed)

    def gather(self) -> None:
        timeout = self.scenario.timing.end_timeout_s
        deadline = time.monotonic() + timeout
        with self._cond:
            self.restarts.ended()  # a process still restarting now missed the run: lost
            while missing := set(self.agents) - set(self.statuses) - set(self.lost):
                self._check_abort()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise MissingAgentsError("closing reports", missing, timeout)
                self._cond.wait(min(left, 0.5))
            self.running = False

    def finish(self, state: str, reason: str = "") -> None:
        """Publish the end (or abort) with this coordinator's own counts, which include this very message."""
        self.published[str(self.pubs["status"].key_expr)] += 1
        body: dict[str, Any] = {
            "state": state, "published_by_key": dict(self.published), "agents": sorted(self.statuses),
        }
        if reason:
            body["reason"] = reason[:500]
        t_end = self.scenario.run.steps * self.scenario.run.dt
        self._send(self.pubs["status"], encode(messages.STATUS.name, COORDINATOR, 0, t_end, body))

    def summary(self, state: str, reason: str = "") -> dict[str, Any]:
        agents = []
        for a in self.agents:
            st = self.statuses.get(a, {})
            agent_state = st.get("state", "lost" if a in self.lost else "missing")
            agents.append({
                "id": a, "pid": st.get("pid"), "host": st.get("host"), "state": agent_state,
                "published": st.get("published", 0), "received": st.get("received", 0),
                "dropped": st.get("dropped", {}), "overruns": st.get("overruns", 0), "steps": st.get("steps", 0),
            })
        run = self.scenario.run
        return {
            "run_id": self.run, "mode": self.scenario.mode, "exchange": self.exchange, "state": state, "reason": reason,
            "scenario": self.scenario.source, "family": run.family, "seed": run.seed, "dt": run.dt,
            "steps": run.steps, "sim_time_s": run.steps * run.dt, "duration_s": round(self.wall_s, 4),
            "agents": agents,
            "lost": [{"id": a, **v} for a, v in sorted(self.lost.items())],
            "outages": self.outages,
            "restarts": self.restarts.summary(),
            "coordinator": {"ticks": self.ticks, "published": sum(self.published.values()),
                            "dropped": self.drops.by_reason()},
        }


def run_coordinator(scenario: Scenario, out: Path | None) -> dict[str, Any]:
    """Program of the coordinator process; writes ``out/summary.json`` however the run ends."""
    from gridswarm.bus import open_session
    from gridswarm.claims import ClaimServer

    print(f"coordinator: {sched.apply(scenario)} CPU scheduling", flush=True)
    role = "rendezvous" if scenario.bus.mode == "peer" else "member"
    with (
        open_session(scenario.bus, role, login=transport_login(scenario, COORDINATOR)) as session,
        ClaimServer.for_scenario(session, scenario),  # replicas started as <family>/auto get their ids here
        Coordinator(session, scenario) as coord,
    ):
        state, reason = "done", ""
        try:
            info = coord.start()
            t0 = time.perf_counter()
            if scenario.mode == "lockstep":
                coord.drive_lockstep()
            else:
                coord.drive_realtime(info)
            coord.gather()
            coord.wall_s = time.perf_counter() - t0
        except BaseException as exc:
            state, reason = ("interrupted", "SIGINT") if isinstance(exc, KeyboardInterrupt) else ("failed", str(exc))
            coord.finish("abort", reason)
            raise
        finally:
            summary = coord.summary(state, reason)
            if out is not None:
                out.mkdir(parents=True, exist_ok=True)
                (out / "summary.json").write_text(json.dumps(summary, indent=2))
        coord.finish("end")
        return summary
