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
from its newest checkpoint and the newest board; the steps in between are lost and reported.

The barrier waits for a restarting process up to ``timing.join_timeout_s`` from the loss (it joins like any
participant at the start) and then ``timing.step_timeout_s`` from its resume. Meanwhile tick k is repeated every
half step timeout: the other agents, waiting at most a step timeout for their next tick, skip the repeat and
wait on.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from gridswarm import messages
from gridswarm.names import COORDINATOR, coord_key, family_keys
from gridswarm.plan import ProcessPlan
from gridswarm.timeline import refs_at
from gridswarm.wire import MAX_PAYLOAD_BYTES, Drop, Rejected, encode

if TYPE_CHECKING:
    from gridswarm.coordinator.utility.driver import Coordinator


class Restarts:
    """Restart bookkeeping of one coordinator; inert unless the scenario's loss policy is restart. Every method
    that takes the coordinator's condition says so; the others are called with it held."""

    def __init__(self, coord: Coordinator) -> None:
        self.coord = coord
        self.active = coord.scenario.faults.on_agent_lost == "restart"
        self.pending: dict[str, dict[str, Any]] = {}  # process (its first agent) → the loss, until resumed
        self.resumed: list[dict[str, Any]] = []
        self._prev: dict[str, dict[str, np.ndarray]] | None = None  # mesh: the board as tick k found it (k−1)
        self._extend_to = 0.0  # monotonic: the barrier waits at least until then
        self._reticked = 0.0
        if not self.active:
            return
        column = coord._column
        groups = ProcessPlan.of(coord.scenario, coord.agents).login_groups()
        self.groups = {g: ids for g, ids in groups.items() if ids[0] in column}
        self.group_of = {a: g for g, ids in self.groups.items() for a in ids}
        self.rows = {g: np.array([column[a] for a in ids]) for g, ids in self.groups.items()}
        pop = coord.pop
        self.checkpoints = {g: (0, pop.x0[rows].ravel()) for g, rows in self.rows.items()}
        coupled = {ch: f for ch, f in coord.family.coupled.items() if f}
        self.fields = [(ch, f) for ch, fs in coupled.items() for f in fs]
        heard = {g: np.zeros(len(column), dtype=bool) for g in self.groups}
        for g, rows in self.rows.items():
            for ch in coupled:
                heard[g] |= pop.listens[ch][rows].any(axis=0)
        self.cols = {g: np.flatnonzero(h) for g, h in heard.items()}

    def declare(self, session: zenoh.Session) -> list[Any]:
        """The checkpoint subscriber and the resume publisher (registered as the coordinator's ``resume``)."""
        if not self.active:
            return []
        c = self.coord
        pub = session.declare_publisher(coord_key(c.run, "resume"), congestion_control=zenoh.CongestionControl.BLOCK)
        c.pubs["resume"] = pub
        return [session.declare_subscriber(family_keys(c.run, c.family.name, "checkpoint"), self._on_checkpoint), pub]

    # -- callbacks (they take the condition) ---------------------------------------------------------------
    def _on_checkpoint(self, sample: zenoh.Sample) -> None:
        c = self.coord
        got = c._decoded(sample)
        if got is None:
            return
        source, env = got
        try:
            if env.type != messages.CHECKPOINT.name:
                raise Rejected(Drop.UNKNOWN_TYPE, env.type)
            if env.body["ids"] != self.groups.get(source):
                raise Rejected(Drop.SRC_MISMATCH, "a checkpoint carries exactly its sender's process")
            x = np.asarray(env.body["x"], dtype=np.float64)
            size = self.checkpoints[source][1].size
            if x.size != size:
                raise Rejected(Drop.BODY, f"checkpoint of {x.size} values, the process's state has {size}")
        except Rejected as exc:
            with c._cond:
                c.drops.count(source, exc.reason, exc.detail)
            return
        with c._cond:
            if env.seq > self.checkpoints[source][0]:
                self.checkpoints[source] = (env.seq, x)

    def on_ready(self, who: str) -> None:
        """A ready token came (the Presence callback): a restarting process may be resumable now. Only a token
        declared after the loss counts: the lost process's own may be seen gone only after its alive token."""
        if self.active and self.group_of.get(who) in self.pending:
            with self.coord._cond:
                rec = self.pending.get(self.group_of[who])
                if rec is not None:
                    rec.setdefault("ready_ns", time.time_ns())
                    rec["ready"].add(who)
                    rec["seq_at_ready"] = self._newest(self.group_of[who])
                    self.coord._cond.notify_all()

    # -- with the condition held -----------------------------------------------------------------------------
    def take(self, who: str, detected_ns: int) -> bool:
        """An agent's alive token went mid-run: True when the policy is restart (its process will come back)."""
        if not self.active or who not in self.group_of:
            return False
        g = self.group_of[who]
        if g not in self.pending:
            c = self.coord
            last = int(min(s[self.rows[g]].min() for s in c._latest_seq.values()))
            step = c.ticks if c.scenario.mode == "lockstep" else self._wall_step() - 1
            self.pending[g] = {"id": g, "lost_ns": detected_ns, "lost_mono": time.monotonic(),
                               "lost_at_step": step, "last_step": last, "ready": set()}
            print(f"coordinator: {g} lost at step {step}; waiting for its restart", flush=True)
        self.coord._cond.notify_all()
        return True

    def failed_mid_run(self, who: str, body: dict[str, Any]) -> bool:
        """A "failed" closing report while the run goes on: not a report but a loss — its process exits non-zero,
        and is restarted."""
        c = self.coord
        return (self.active and who in self.group_of and body.get("state") == "failed" and c.running
                and time.time() < c._last_step_s)

    def ticked(self, k: int) -> None:
        """Before tick k goes out: on the mesh, keep the board of step k−1 for a process resuming at step k."""
        if self.active and self.coord.exchange == "mesh":
            self._prev = {ch: {f: v.copy() for f, v in fields.items()} for ch, fields in self.coord.board.items()}

    def barrier(self, k: int, deadline: float) -> float:
        """Lockstep, inside the barrier's wait for step k: resume whom it can; returns the deadline, extended while
        a process restarts."""
        if not self.pending:
            return deadline
        c, timing = self.coord, self.coord.scenario.timing
        waiting = np.zeros(len(c.agents), dtype=bool)
        for g in self.pending:
            waiting[self.rows[g]] = True
        behind = np.min(np.stack(list(c._latest_seq.values())), axis=0)
        if bool((behind[~waiting] >= k).all()):
            for g in [g for g in list(self.pending) if self._ready(g)]:
                self._resume(g, k, c.scenario.run.dt * k, retick=True)
        now = time.monotonic()
        for rec in self.pending.values():
            self._extend_to = max(self._extend_to, rec["lost_mono"] + timing.join_timeout_s + timing.step_timeout_s)
        if self.pending and now - self._reticked > timing.step_timeout_s / 2:
            self._reticked = now
            self._unlocked_put("tick", messages.TICK.name, k, k * c.scenario.run.dt, c.repeated_tick())
        return max(deadline, self._extend_to)

    def realtime(self) -> None:
        """Real time, while the coordinator sleeps: resume every ready process at the next wall step."""
        if not self.pending or self.coord.scenario.mode != "realtime":
            return
        for g in [g for g in list(self.pending) if self._ready(g)]:
            k = self._wall_step()
            self._resume(g, k, k * self.coord.scenario.run.dt, retick=False)

    def ended(self) -> None:
        """The last step is done (real time: it was due): a process not resumed by now is lost."""
        for g, rec in self.pending.items():
            print(f"coordinator: {g} was not back before the end of the run", flush=True)
            for a in self.groups[g]:
                self.coord.lost.setdefault(a, {"detected_ns": rec["lost_ns"], "step": rec["lost_at_step"]})

    def summary(self) -> list[dict[str, Any]]:
        out = [*self.resumed, *({**r, "resumed": False} for r in self.pending.values())]
        return [{k: v for k, v in r.items() if not k.endswith("_mono") and k not in ("ready", "seq_at_ready")}
                for r in out]

    # -- helpers --------------------------------------------------------------------------------------------
    def _wall_step(self) -> int:
        """Real time: the next step due on the wall clock (0 before the epoch, steps + 1 after the last)."""
        run = self.coord.scenario.run
        epoch_s = self.coord.announcement["epoch_ns"] / 1e9
        return min(run.steps + 1, max(0, int((time.time() - epoch_s) // (run.dt / run.speed)) + 1))

    def _ready(self, g: str) -> bool:
        """Every agent of the process has its ready token back — and it is a new process, which publishes nothing
        before its resume: one whose states come again (frozen, or cut off by a router restart) was only away, an
        outage. (Its states may also come only after this test: it is then resumed, ignores that, and is listed
        as restarted.)"""
        c, rec = self.coord, self.pending[g]
        if not rec["ready"] >= set(self.groups[g]):
            return False
        if self._newest(g) > rec["seq_at_ready"]:
            self.pending.pop(g)
            back_ns = time.time_ns()
            c.outages.append({"id": g, "lost_ns": rec["lost_ns"], "back_ns": back_ns,
                              "gap_s": round((back_ns - rec["lost_ns"]) / 1e9, 4)})
            return False
        return True

    def _newest(self, g: str) -> int:
        return int(max(s[self.rows[g]].max() for s in self.coord._latest_seq.values()))

    def _resume(self, g: str, k: int, t_sim: float, retick: bool) -> None:
        c = self.coord
        since, x = self.checkpoints[g]
        cols = self.cols[g]
        lockstep = c.scenario.mode == "lockstep"
        refs = c._tick["refs"] if lockstep and c._tick is not None else refs_at(c.scenario, t_sim)
        body: dict[str, Any] = {
            "ids": self.groups[g], "k": k, "since": since, "x": x.tolist(), "refs": refs, "cols": cols.tolist(),
            "fields": [f"{ch}.{f}" for ch, f in self.fields], "run": c.announcement,
        }
        if c.exchange == "mesh" or c.scenario.mode == "realtime":  # on the board, the ticks carry them
            if lockstep and self._prev is not None:
                body["prev"] = np.concatenate([self._prev[ch][f][cols] for ch, f in self.fields] or [[]]).tolist()
            body["now"] = np.concatenate([c.board[ch][f][cols] for ch, f in self.fields] or [[]]).tolist()
        size = len(encode(messages.RESUME.name, COORDINATOR, k, t_sim, body))
        if size > MAX_PAYLOAD_BYTES:  # the process would drop it: say so rather than wait for it
            c._abort = f"cannot resume {g}: its resume is {size} bytes, over the {MAX_PAYLOAD_BYTES} a receiver takes"
            return
        rec = self.pending.pop(g)
        self._unlocked_put("resume", messages.RESUME.name, k, t_sim, body)
        if retick:
            self._unlocked_put("tick", messages.TICK.name, k, t_sim, c.repeated_tick())
        now = time.time_ns()
        self._extend_to = max(self._extend_to, time.monotonic() + c.scenario.timing.step_timeout_s)
        rec |= {"resumed_ns": now, "resumed_at_step": k, "checkpoint_step": since,
                "gap_s": round((now - rec["lost_ns"]) / 1e9, 4),
                "stale_steps": max(0, k - 1 - since),  # steps of its own state lost: 0 is an exact resume
                "missed_steps": max(0, k - 1 - rec["last_step"])}  # steps it published no state for
        self.resumed.append(rec)
        print(f"coordinator: {g} resumed at step {k} from its checkpoint of step {since}, "
              f"{rec['gap_s']:.2f} s after its loss", flush=True)

    def _unlocked_put(self, channel: str, type_: str, seq: int, t_sim: float, body: dict[str, Any] | None) -> None:
        """Publish without the condition: a blocking put must not hold up the callbacks that need it."""
        if body is None:
            return
        cond = self.coord._cond
        cond.release()
        try:
            self.coord._put(channel, type_, seq, t_sim, body)
        finally:
            cond.acquire()
