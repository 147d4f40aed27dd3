"""The utility coordinator: discovers the agents, announces the run, drives it, ends it, writes the summary.

Lockstep: publish tick k (with the references of the step), wait until every agent's state of step k has
arrived on every channel, repeat. Real time: announce an epoch a little in the future, publish references on
the timeline's wall-clock schedule (every step when the family runs a utility), and wait for the agents'
closing reports. The family's `Utility` (if any) computes the next step's references from every agent's latest
published fields, exactly as the engine does from its arrays.

`Coordinator` composes the parts, each owning its state and lock: `Intake` (the states as they arrive, and the
barrier), `Losses` (the loss policy, closing reports, why the run aborts), `Restarts` (checkpoints and resumes),
`Outbox` (what it publishes) and `run_summary`. The driver's thread — the one that calls `start`, the drives
and `gather` — holds no lock while it reads them: it takes a `Wakeup` mark, reads, and waits on that mark.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from gridswarm import messages, sched
from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.disk import DiskError
from gridswarm.coordinator.utility.intake import Intake
from gridswarm.coordinator.utility.losses import Losses
from gridswarm.coordinator.utility.outbox import Outbox
from gridswarm.coordinator.utility.restarts import Restarts, ResumeOrder
from gridswarm.coordinator.utility.summary import run_summary, save_summary
from gridswarm.coordinator.utility.wakeup import Wakeup
from gridswarm.errors import FellBehindError, MissingAgentsError, StepTimeoutError
from gridswarm.family import family
from gridswarm.impair import impairment
from gridswarm.names import COORDINATOR, RECORDER, family_keys, split_key
from gridswarm.participants import Membership, Presence, expected_participants, join_timeout
from gridswarm.plan import ProcessPlan
from gridswarm.security.auth import credentials_of, mac_of, transport_login
from gridswarm.state_board import exchange_of
from gridswarm.timeline import refs_at, step_refs

REALTIME_LEAD_S = 0.5  # the epoch is announced this far ahead so every agent starts on time
ABORT_REPORTS_S = 2.0  # after an abort, this long at most for the agents' last ("failed") closing reports
CHANNELS = ("run", "tick", "ref", "event", "status", "pace")  # the coordinator's own, and "resume" with restarts


def _sample_args(sample: zenoh.Sample) -> tuple[str, bytes, bytes | None]:
    return str(sample.key_expr), sample.payload.to_bytes(), mac_of(sample)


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
        impair = impairment(scenario, self.family, self.pop)
        self.exchange = exchange_of(scenario, impair is not None and impair.active)
        plan = ProcessPlan.of(scenario, self.agents)
        self.speaks_for = plan.login_groups()  # whose liveliness token stands for whom
        self.wake = Wakeup()
        self.intake = Intake(self.agents, self.family.channels, plan.batches(), self.credentials, self.wake.notify)
        self.restarts = Restarts(scenario, self.family, self.pop, plan, self.intake, self.exchange, self.wake.notify)
        self.losses = Losses(scenario.faults.on_agent_lost, self.agents, self.restarts, self.wake.notify)
        self._tick: dict[str, Any] = {}  # the tick the barrier waits on (re-sent when the lost change)
        self._declared: list[Any] = []
        self.ticks = 0
        self.wall_s = 0.0  # from the start to the end of the run, and this process's CPU seconds in that time
        self.cpu_s = 0.0
        self._t_open = time.monotonic()
        self._epoch_s: float | None = None  # real time: the announced epoch, from which the lag is watched
        self._pace_said: tuple[float, bool] = (0.0, False)  # when the last coord.pace went out, and if it said late

    def __enter__(self) -> Coordinator:
        s, run = self.session, self.run
        self._declared += [s.declare_subscriber(family_keys(run, self.family.name, ch),
                                                lambda smp: self.intake.on_state(*_sample_args(smp)))
                           for ch in self.family.channels]
        self._declared.append(s.declare_subscriber(f"gs/{run}/*/*/status", self._on_status))
        if self.restarts.active:
            self._declared.append(s.declare_subscriber(family_keys(run, self.family.name, "checkpoint"),
                                                       lambda smp: self.restarts.on_checkpoint(*_sample_args(smp))))
        channels = [*CHANNELS, *(["resume"] if self.restarts.active else [])]
        self.outbox = Outbox(s, run, channels, self.credentials, refs_at(self.scenario, 0.0))
        expected = expected_participants(self.scenario)
        self.membership = Membership(s, run, COORDINATOR, expected, self.losses.on_leave, self.losses.on_join,
                                     self.speaks_for)
        self.ready = Presence(s, run, expected, "ready", on_join=self.restarts.on_ready, groups=self.speaks_for)
        return self

    def __exit__(self, *exc: object) -> None:
        self.ready.close()
        self.membership.close()
        self.outbox.undeclare()
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()

    def _on_status(self, sample: zenoh.Sample) -> None:
        """Closing reports of agents, and the recorder's failure."""
        key, payload, mac = _sample_args(sample)
        if split_key(key) == (self.run, RECORDER, "status"):
            got = self.intake.decoded(key, payload, mac, source=RECORDER)
            if got is not None and got[1].type == messages.RECORDER_STATUS.name and got[1].body["state"] == "failed":
                self.losses.recorder_failed(got[1].body["reason"])
            return
        got = self.intake.decoded(key, payload, mac)
        if got is not None and got[1].type == messages.AGENT_STATUS.name:
            self.losses.reported(got[0], got[1].body)

    # -- the run ------------------------------------------------------------------------------------------
    def start(self) -> dict[str, Any]:
        """Handshake, then announce the run; returns the announcement."""
        timeout = join_timeout(self.scenario, COORDINATOR)
        deadline = time.monotonic() + timeout  # alive and ready together, within the agents' own join timeout
        self.membership.join(timeout)
        self.ready.wait_all(max(0.0, deadline - time.monotonic()), "coordinator waiting for ready participants",
                            timeout)
        run = self.scenario.run
        lead = REALTIME_LEAD_S if self.scenario.mode == "realtime" else 0.0
        print(f"coordinator: {len(self.agents)} agents ready after {time.monotonic() - self._t_open:.2f} s", flush=True)
        info = {
            "run_id": self.run, "mode": self.scenario.mode, "epoch_ns": time.time_ns() + int(lead * 1e9),
            "seed": run.seed, "dt": run.dt, "steps": run.steps, "speed": run.speed,
        }
        self.losses.start()
        self.restarts.started(info)
        self.outbox.put("run", messages.RUN.name, 0, 0.0, info)
        return info

    def step_refs(self, k: int) -> dict[str, float]:
        """References for the step from k−1 to k: the timeline's, then the utility's on the latest of step k−1."""
        refs = step_refs(self.scenario, k)
        if self.utility is None or k == 0:
            return refs
        return self.utility.refs(k, (k - 1) * self.scenario.run.dt, self.intake.latest(), refs)

    def drive_lockstep(self) -> None:
        dt = self.scenario.run.dt
        events = sorted(self.scenario.timeline, key=lambda e: e.t)
        previous: dict[str, float] | None = None
        for k in range(self.scenario.run.steps + 1):
            refs = self.step_refs(k)
            # record when a timeline entry takes effect
            if previous is not None and refs != previous and self.utility is None:
                names = ", ".join(e.name for e in events if (k - 2) * dt < e.t <= (k - 1) * dt + 1e-12)
                self.outbox.put("event", messages.EVENT.name, k, (k - 1) * dt, {"name": names or "set", "refs": refs})
            previous = refs
            tick: dict[str, Any] = {"k": k, "refs": refs}
            if k == self.scenario.run.steps:
                self.losses.last_step_at(time.time())
            if lost := self.losses.lost_ids():
                tick["lost"] = lost
            if self.exchange == "board" and k > 0:
                tick["board"] = self.intake.board(self.family.coupled)
            self._tick = tick
            self.intake.expect(k)
            self.restarts.ticked()
            self.outbox.put("tick", messages.TICK.name, k, k * dt, tick)
            self._wait_states(k)
            self.ticks = k + 1
            self.losses.stepped(self.ticks)

    def _wait_states(self, k: int) -> None:
        """The barrier: until every agent not lost has published step k on every channel."""
        timeout = self.scenario.timing.step_timeout_s
        deadline = time.monotonic() + timeout
        while True:
            mark = self.wake.mark()
            self.losses.check()
            lost = self.losses.lost_ids()
            self.intake.excuse(lost)
            if self.intake.complete():
                return
            if self.exchange == "mesh" and lost != self._tick.get("lost", []):
                self._retick_for_lost(k, lost)
            deadline = max(deadline, self._restart_at(k))
            left = deadline - time.monotonic()
            if left <= 0:
                raise StepTimeoutError(k, self.intake.late(), timeout)
            self.wake.wait(mark, min(left, 0.5))

    def _restart_at(self, k: int) -> float:
        """Inside the barrier's wait for step k: resume the restarted processes that are ready, and repeat tick k
        while one is still coming; returns until when (monotonic) the barrier waits for them at least."""
        for order in self.restarts.due_lockstep(k, self._tick["refs"]):
            self._resume(order)
            self._send_tick(self.repeated_tick())
        if self.restarts.retick_due():
            self._send_tick(self.repeated_tick())
        return self.restarts.waits_until()

    def _resume(self, order: ResumeOrder) -> None:
        self.outbox.put("resume", messages.RESUME.name, order.k, order.t_sim, order.body)

    def _send_tick(self, tick: dict[str, Any]) -> None:
        self.outbox.put("tick", messages.TICK.name, tick["k"], tick["k"] * self.scenario.run.dt, tick)

    def _retick_for_lost(self, k: int, lost: list[str]) -> None:
        """Re-send tick k with the lost list: on the mesh, an agent may be waiting for a step-(k−1) value the
        lost one sent the coordinator but not it; the repeated tick makes it drop that neighbour and go on."""
        self._tick = {**self._tick, "lost": lost}
        self._send_tick(self.repeated_tick())

    def repeated_tick(self) -> dict[str, Any]:
        """The tick the barrier waits on, to send again; on the mesh with the state board of step k−1, from which
        an agent takes a value the lost (or restarting) sender never delivered to it."""
        if self.exchange == "board" or self._tick["k"] == 0:
            return self._tick
        return {**self._tick, "board": self.intake.board(self.family.coupled)}

    def drive_realtime(self, info: dict[str, Any]) -> None:
        run = self.scenario.run
        epoch_s = info["epoch_ns"] / 1e9
        self.losses.last_step_at(epoch_s + (run.steps - 1) * run.dt / run.speed)
        self.losses.paced(epoch_s, run.speed / run.dt)
        self._epoch_s = epoch_s
        if self.utility is not None:
            self._drive_utility_realtime(epoch_s)
            return
        self._sleep_until(epoch_s)  # the references in force from t = 0, so a plot of them starts where the run does
        self.outbox.put("ref", messages.REF.name, 0, 0.0, {"refs": refs_at(self.scenario, 0.0)})
        for seq, entry in enumerate(sorted(self.scenario.timeline, key=lambda e: e.t), start=1):
            if entry.t > run.duration:
                break
            self._sleep_until(epoch_s + entry.t / run.speed)
            refs = refs_at(self.scenario, entry.t)
            self.outbox.put("ref", messages.REF.name, seq, entry.t, {"refs": refs})
            self.outbox.put("event", messages.EVENT.name, seq, entry.t, {"name": entry.name, "refs": refs})
        self._sleep_until(epoch_s + run.duration / run.speed)

    def _drive_utility_realtime(self, epoch_s: float) -> None:
        """Real time with a utility: new references every step, from the latest values."""
        run = self.scenario.run
        for k in range(1, run.steps + 1):
            self._sleep_until(epoch_s + (k - 1) * run.dt / run.speed)
            self.outbox.put("ref", messages.REF.name, k, (k - 1) * run.dt, {"refs": self.step_refs(k)})
        self._sleep_until(epoch_s + run.duration / run.speed)

    def _sleep_until(self, wall_s: float) -> None:
        """Sleep, resuming restarted processes as they become ready; wake at once for an abort."""
        while True:
            mark = self.wake.mark()
            self.losses.check()
            self._check_pace()
            left = wall_s - time.time()
            if left <= 0:
                return
            for order in self.restarts.due_realtime():
                self._resume(order)
            self.wake.wait(mark, min(left, 0.2))

    def _check_pace(self) -> None:
        """Real time: raises `FellBehindError` once an agent publishes its states ``timing.max_lag_s`` of wall time
        after they were due — so far behind, it only falls further, and the run would end without its report.
        The lost and the restarting are not held to the schedule."""
        if self._epoch_s is None:
            return
        run, lag_s = self.scenario.run, self.scenario.timing.max_lag_s
        lag = self.intake.published_lag(self._epoch_s, run.dt / run.speed)
        excused = {*self.losses.lost_ids(), *self.restarts.restarting()}
        held = np.array([a not in excused for a in self.agents], dtype=bool)
        self._say_pace(lag, held, run.dt / run.speed, lag_s)
        late = held & (lag > lag_s)
        if late.any():  # the worst lag named is of those held to the schedule, never of an excused agent
            raise FellBehindError([a for a, x in zip(self.agents, late, strict=True) if x], len(self.agents),
                                  float(lag[late].max()), lag_s)

    def _say_pace(self, lag: np.ndarray, held: np.ndarray, period_s: float, lag_s: float) -> None:
        """Real time: a ``coord.pace`` once a second while agents publish more than a step late, and once when they
        are all back on time — so a launcher, a viewer or a recording shows the slip as it happens, long before
        ``timing.max_lag_s`` stops the run."""
        now = time.monotonic()
        late = held & (lag > period_s)
        said_at, said_late = self._pace_said
        if not (late.any() and now - said_at >= 1.0) and not (said_late and not late.any()):
            return
        self._pace_said = (now, bool(late.any()))
        worst = float(lag[late].max()) if late.any() else 0.0
        k = max(0, int((time.time() - (self._epoch_s or 0.0)) / period_s))
        self.outbox.put("pace", messages.PACE.name, k, k * self.scenario.run.dt,
                        {"late": int(late.sum()), "agents": int(held.sum()), "worst_lag_s": worst, "max_lag_s": lag_s})

    def gather(self) -> None:
        """Until every agent's closing report is in (or it is lost)."""
        timeout = self.scenario.timing.end_timeout_s
        deadline = time.monotonic() + timeout
        for agents, lost_ns, step in self.restarts.ended():  # a process still restarting now missed the run
            self.losses.lost_for_good(agents, lost_ns, step)
        while True:
            mark = self.wake.mark()
            self.losses.check()
            if not (missing := self.losses.missing(self.agents)):
                break
            left = deadline - time.monotonic()
            if left <= 0:
                raise MissingAgentsError("closing reports", missing, timeout)
            self.wake.wait(mark, min(left, 0.5))
        self.losses.stop()

    def last_reports(self, timeout_s: float) -> None:
        """After an abort: the closing reports the agents still send ("failed", with their counts), for at most
        ``timeout_s`` — a summary of an aborted run still says what every agent published."""
        deadline = time.monotonic() + timeout_s
        with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C: the summary goes out with what it has
            while self.losses.missing(self.agents) and (left := deadline - time.monotonic()) > 0:
                mark = self.wake.mark()
                if self.losses.missing(self.agents):
                    self.wake.wait(mark, min(left, 0.1))

    def finish(self, state: str, reason: str = "") -> None:
        """Publish the end (or abort) of the run."""
        t_end = self.scenario.run.steps * self.scenario.run.dt
        self.outbox.status(state, self.losses.reports(), reason, t_end)

    def summary(self, state: str, reason: str = "") -> dict[str, Any]:
        return run_summary(
            self.scenario, self.exchange, state, reason, agents=self.agents, reports=self.losses.reports(),
            lost=self.losses.lost(), outages=[*self.losses.outages(), *self.restarts.outages()],
            restarts=self.restarts.summary(), ticks=self.ticks, published=sum(self.outbox.published.values()),
            dropped=self.intake.dropped(), wall_s=self.wall_s, cpu_s=self.cpu_s,
        )

    def ran_since(self, t0: float, cpu0: float) -> None:
        """The run's wall and CPU time so far, from `time.perf_counter` and `time.process_time` at its start."""
        self.wall_s, self.cpu_s = time.perf_counter() - t0, time.process_time() - cpu0


def keep_summary(out: Path, summary: dict[str, Any]) -> None:
    """`save_summary`; when no disk takes it, it goes to stderr — the run's end is not lost to a traceback."""
    try:
        save_summary(out, summary)
    except DiskError as exc:
        with contextlib.suppress(OSError):
            print(f"coordinator: {exc}; the summary:\n{json.dumps(summary, indent=2)}", file=sys.stderr, flush=True)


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
        t0: float | None = None
        try:
            info = coord.start()
            t0, cpu0 = time.perf_counter(), time.process_time()
            if scenario.mode == "lockstep":
                coord.drive_lockstep()
            else:
                coord.drive_realtime(info)
            coord.gather()
            coord.ran_since(t0, cpu0)
        except BaseException as exc:
            if t0 is not None:  # stopped mid-run: the time it ran
                coord.ran_since(t0, cpu0)
            state, reason = ("interrupted", "SIGINT") if isinstance(exc, KeyboardInterrupt) else ("failed", str(exc))
            coord.finish("abort", reason)
            coord.last_reports(ABORT_REPORTS_S)
            raise
        finally:
            summary = coord.summary(state, reason)
            if out is not None:
                keep_summary(out, summary)
        coord.finish("end")
        return summary
