"""The coordinator's part of ``faults.on_agent_lost = "restart"``: checkpoints in, resumes out.

Every process publishes a checkpoint of its full state rows (`agent.checkpoint`) before its states of a step; the
coordinator keeps the newest per process (step 0 is the scenario's x0). When a process is lost, the launcher
respawns it; the new process joins with fresh alive and ready tokens but has missed the run announcement. Once
it is ready — and, in lockstep, once every other agent has done step k, the step the barrier waits for — the
coordinator sends it a `coord.resume`: the announcement, its checkpoint and, on the mesh, its in-neighbours'
values of steps k−1 and k (on the board, ticks k and k+1 carry them); then it re-sends tick k, which agents that
did step k skip. A checkpoint is of step k−1 or k when ``checkpoint_every = 1`` (the process was lost before or
after its step-k checkpoint went out), so the process computes exactly what it would have computed, and a
lockstep run with a restart still equals the engine. In real time the process resumes at the next wall step
from its newest checkpoint and the newest values; the steps in between are lost and reported.

The barrier waits for a restarting process up to ``timing.join_timeout_s`` from the loss (it joins like any
participant at the start) and then ``timing.step_timeout_s`` from its resume. Meanwhile tick k is repeated every
half step timeout: the other agents, waiting at most a step timeout for their next tick, skip the repeat and
wait on.

`Restarts` decides; the driver publishes what it decides (`ResumeOrder`) — so nothing here blocks on the bus.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gridswarm import messages
from gridswarm.errors import RunAborted
from gridswarm.names import COORDINATOR
from gridswarm.timeline import refs_at
from gridswarm.wire import MAX_PAYLOAD_BYTES, Drop, Rejected, encode

if TYPE_CHECKING:
    from gridswarm.config.scenario import Scenario
    from gridswarm.coordinator.utility.intake import Intake, Latest
    from gridswarm.family import Family, Population
    from gridswarm.plan import ProcessPlan
    from gridswarm.state_board import Exchange


@dataclass(frozen=True)
class ResumeOrder:
    """A `coord.resume` for the driver to publish: the process (its first agent) resumes at step ``k``."""

    process: str
    k: int
    t_sim: float
    body: dict[str, Any]


class Restarts:
    """Restart bookkeeping of one coordinator; inert unless the scenario's loss policy is restart.

    Threads: `on_checkpoint` (Zenoh's checkpoint subscriber) and `on_ready` (the ready tokens' callback) run on
    Zenoh threads; `take` runs on the alive tokens' callback thread with the loss policy's lock held (lock order:
    `Losses`, then this one, then `Intake`'s); the rest on the driver's. One lock guards the bookkeeping; only
    `Intake`'s readers are called while it is held, and ``notify`` after it is released.
    """

    def __init__(self, scenario: Scenario, family: Family, pop: Population, plan: ProcessPlan, intake: Intake,
                 exchange: Exchange, notify: Callable[[], None] = lambda: None) -> None:
        self.active = scenario.faults.on_agent_lost == "restart"
        self._scenario = scenario
        self._exchange = exchange
        self._intake = intake
        self._notify = notify
        self._lock = threading.Lock()
        self._pending: dict[str, dict[str, Any]] = {}  # process (its first agent) → the loss, until resumed
        self._resumed: list[dict[str, Any]] = []
        self._back: list[dict[str, Any]] = []  # processes lost for restart that came back by themselves
        self._prev: Latest | None = None  # mesh: the latest as tick k found it
        self._extend_to = 0.0  # monotonic: the barrier waits at least until then
        self._reticked = 0.0
        self._announcement: dict[str, Any] | None = None
        columns = intake.columns
        groups = plan.login_groups()
        self._groups = {g: ids for g, ids in groups.items() if ids[0] in columns} if self.active else {}
        self._group_of = {a: g for g, ids in self._groups.items() for a in ids}
        self._rows = {g: np.array([columns[a] for a in ids]) for g, ids in self._groups.items()}
        self._checkpoints = {g: (0, pop.x0[rows].ravel()) for g, rows in self._rows.items()}
        coupled = {ch: f for ch, f in family.coupled.items() if f}
        self._fields = [(ch, f) for ch, fs in coupled.items() for f in fs]
        heard = {g: np.zeros(len(columns), dtype=bool) for g in self._groups}
        for g, rows in self._rows.items():
            for ch in coupled:
                heard[g] |= pop.listens[ch][rows].any(axis=0)
        self._cols = {g: np.flatnonzero(h) for g, h in heard.items()}  # the columns a resume carries

    # -- Zenoh callback threads ---------------------------------------------------------------------------------
    def on_checkpoint(self, key: str, payload: bytes, mac: bytes | None) -> None:
        got = self._intake.decoded(key, payload, mac)
        if got is None:
            return
        source, env = got
        try:
            if env.type != messages.CHECKPOINT.name:
                raise Rejected(Drop.UNKNOWN_TYPE, env.type)
            if env.body["ids"] != self._groups.get(source):
                raise Rejected(Drop.SRC_MISMATCH, "a checkpoint carries exactly its sender's process")
            x = np.asarray(env.body["x"], dtype=np.float64)
            size = self._checkpoints[source][1].size
            if x.size != size:
                raise Rejected(Drop.BODY, f"checkpoint of {x.size} values, the process's state has {size}")
        except Rejected as exc:
            self._intake.count(source, exc)
            return
        with self._lock:
            if env.seq > self._checkpoints[source][0]:
                self._checkpoints[source] = (env.seq, x)

    def on_ready(self, who: str) -> None:
        """A ready token came: a restarting process may be resumable now. Only a token declared after the loss
        counts: the lost process's own may be seen gone only after its alive token."""
        g = self._group_of.get(who)
        if g is None:
            return
        newest = self._intake.seq_range(self._rows[g])[1]
        with self._lock:
            rec = self._pending.get(g)
            if rec is None:
                return
            rec.setdefault("ready_ns", time.time_ns())
            rec["ready"].add(who)
            rec["seq_at_ready"] = newest
        self._notify()

    def covers(self, who: str) -> bool:
        """Whether ``who``'s loss is a restart (the policy is restart and it is an agent of a process)."""
        return who in self._group_of

    def take(self, who: str, detected_ns: int, steps_done: int) -> bool:
        """An agent's alive token went mid-run: True when the policy is restart (its process will come back).
        ``steps_done``: the lockstep steps the barrier has passed."""
        g = self._group_of.get(who)
        if g is None:
            return False
        last = self._intake.seq_range(self._rows[g])[0]
        with self._lock:
            if g not in self._pending:
                step = steps_done if self._scenario.mode == "lockstep" else self._wall_step() - 1
                self._pending[g] = {"id": g, "lost_ns": detected_ns, "lost_mono": time.monotonic(),
                                    "lost_at_step": step, "last_step": last, "ready": set()}
                print(f"coordinator: {g} lost at step {step}; waiting for its restart", flush=True)
        return True

    # -- the driver's thread ------------------------------------------------------------------------------------
    def started(self, announcement: dict[str, Any]) -> None:
        """The run is announced: a resume carries the announcement; real time counts wall steps from its epoch."""
        with self._lock:
            self._announcement = announcement

    def ticked(self) -> None:
        """Before tick k goes out: on the mesh, keep the latest values (of step k−1) for a resume at step k."""
        if self.active and self._exchange == "mesh":
            latest = self._intake.latest()
            with self._lock:
                self._prev = latest

    def due_lockstep(self, k: int, refs: Mapping[str, float]) -> list[ResumeOrder]:
        """Inside the barrier's wait for step k: the processes ready to resume at k, once every other agent has
        done step k (the driver then sends tick k again after each)."""
        with self._lock:
            if not self._pending:
                return []
            waiting = np.zeros(len(self._intake.ids), dtype=bool)
            for g in self._pending:
                waiting[self._rows[g]] = True
            if self._intake.behind(k)[~waiting].any():
                return []
            return [self._order(g, k, self._scenario.run.dt * k, refs) for g in self._ready()]

    def due_realtime(self) -> list[ResumeOrder]:
        """Real time, while the driver sleeps: every ready process resumes at the next wall step."""
        with self._lock:
            if not self._pending:
                return []
            orders = []
            for g in self._ready():
                k = self._wall_step()
                t_sim = k * self._scenario.run.dt
                orders.append(self._order(g, k, t_sim, refs_at(self._scenario, t_sim)))
            return orders

    def retick_due(self) -> bool:
        """A process is still restarting and half a step timeout has passed since tick k last went out again."""
        now = time.monotonic()
        with self._lock:
            if not self._pending or now - self._reticked <= self._scenario.timing.step_timeout_s / 2:
                return False
            self._reticked = now
            return True

    def waits_until(self) -> float:
        """Monotonic time until which the barrier waits at least: a restarting process's join and first step."""
        timing = self._scenario.timing
        with self._lock:
            for rec in self._pending.values():
                self._extend_to = max(self._extend_to, rec["lost_mono"] + timing.join_timeout_s + timing.step_timeout_s)
            return self._extend_to

    def ended(self) -> list[tuple[list[str], int, int]]:
        """The last step is done (real time: it was due): the processes not resumed by now, as (agents, lost ns,
        step lost at) — lost for good."""
        with self._lock:
            for g in self._pending:
                print(f"coordinator: {g} was not back before the end of the run", flush=True)
            return [(self._groups[g], rec["lost_ns"], rec["lost_at_step"]) for g, rec in self._pending.items()]

    def restarting(self) -> list[str]:
        """The agents of the processes lost for restart and not resumed yet (they publish nothing meanwhile)."""
        with self._lock:
            return [a for g in self._pending for a in self._groups[g]]

    def outages(self) -> list[dict[str, Any]]:
        """Processes lost for restart that were only away (their states came again): outages, not restarts."""
        with self._lock:
            return list(self._back)

    def summary(self) -> list[dict[str, Any]]:
        with self._lock:
            out = [*self._resumed, *({**r, "resumed": False} for r in self._pending.values())]
        return [{k: v for k, v in r.items() if not k.endswith("_mono") and k not in ("ready", "seq_at_ready")}
                for r in out]

    # -- with the lock held ---------------------------------------------------------------------------------------
    def _wall_step(self) -> int:
        """Real time: the next step due on the wall clock (0 before the epoch, steps + 1 after the last)."""
        run = self._scenario.run
        if self._announcement is None:
            return 0
        epoch_s = self._announcement["epoch_ns"] / 1e9
        return min(run.steps + 1, max(0, int((time.time() - epoch_s) // (run.dt / run.speed)) + 1))

    def _ready(self) -> list[str]:
        """The pending processes whose every agent has its ready token back — and that are new processes, which
        publish nothing before their resume: one whose states come again (frozen, or cut off by a router restart)
        was only away, an outage. (Its states may also come only after this test: it is then resumed, ignores
        that, and is listed as restarted.)"""
        ready = []
        for g, rec in list(self._pending.items()):
            if not rec["ready"] >= set(self._groups[g]):
                continue
            if self._intake.seq_range(self._rows[g])[1] > rec["seq_at_ready"]:
                self._pending.pop(g)
                back_ns = time.time_ns()
                self._back.append({"id": g, "lost_ns": rec["lost_ns"], "back_ns": back_ns,
                                   "gap_s": round((back_ns - rec["lost_ns"]) / 1e9, 4)})
                continue
            ready.append(g)
        return ready

    def _order(self, g: str, k: int, t_sim: float, refs: Mapping[str, float]) -> ResumeOrder:
        since, x = self._checkpoints[g]
        cols = self._cols[g]
        lockstep = self._scenario.mode == "lockstep"
        body: dict[str, Any] = {
            "ids": self._groups[g], "k": k, "since": since, "x": x.tolist(), "refs": dict(refs),
            "cols": cols.tolist(), "fields": [f"{ch}.{f}" for ch, f in self._fields], "run": self._announcement,
        }
        if self._exchange == "mesh" or not lockstep:  # on the board, the ticks carry them
            if lockstep and self._prev is not None:
                body["prev"] = self._values(self._prev, cols)
            body["now"] = self._values(self._intake.latest(), cols)
        size = len(encode(messages.RESUME.name, COORDINATOR, k, t_sim, body))
        if size > MAX_PAYLOAD_BYTES:  # the process would drop it: say so rather than wait for it
            raise RunAborted(f"cannot resume {g}: its resume is {size} bytes, over the {MAX_PAYLOAD_BYTES} a "
                             "receiver takes")
        rec = self._pending.pop(g)
        now = time.time_ns()
        self._extend_to = max(self._extend_to, time.monotonic() + self._scenario.timing.step_timeout_s)
        rec |= {"resumed_ns": now, "resumed_at_step": k, "checkpoint_step": since,
                "gap_s": round((now - rec["lost_ns"]) / 1e9, 4),
                "stale_steps": max(0, k - 1 - since),  # steps of its own state lost: 0 is an exact resume
                "missed_steps": max(0, k - 1 - rec["last_step"])}  # steps it published no state for
        self._resumed.append(rec)
        print(f"coordinator: {g} resumed at step {k} from its checkpoint of step {since}, "
              f"{rec['gap_s']:.2f} s after its loss", flush=True)
        return ResumeOrder(g, k, t_sim, body)

    def _values(self, latest: Latest, cols: np.ndarray) -> list[float]:
        return np.concatenate([latest[ch][f][cols] for ch, f in self._fields] or [[]]).tolist()
