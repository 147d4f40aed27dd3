"""The loss policy (``faults.on_agent_lost``): what it does to the run when a participant's alive token goes.

* ``abort``: the run stops — after `LEAVE_GRACE_S`, since Zenoh sends declarations ahead of data, so an agent
  that ends normally may be seen leaving just before its last state and closing report arrive: a loss is revoked
  when the report comes (or the token comes back) within the grace;
* ``continue``: the agent is lost, the run goes on without it (the barrier excuses it) and ends without its
  report; the recorder's loss always stops the run otherwise, since without it the run would lose data;
* ``restart``: `Restarts` takes the loss; the launcher respawns the process, which is resumed.

A lost participant whose token comes back takes part again: an *outage* (lost, back, the gap). `Losses` also
holds the agents' closing reports, the run's phase (running; the wall time from which leaving is normal) and why
the run aborts — the recorder's failure (a full disk) too.

Threads: `on_leave` and `on_join` run on the alive tokens' callback thread, `reported` and `recorder_failed` on
the status subscriber's, the grace timer on its own; the rest on the driver's. One lock guards it all;
`Restarts.covers` / `Restarts.take` are called with it held (lock order: this one, then `Restarts`', then
`Intake`'s), ``notify`` after it is released.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

from gridswarm.errors import RunAborted
from gridswarm.names import COORDINATOR

if TYPE_CHECKING:
    from gridswarm.coordinator.utility.restarts import Restarts

LEAVE_GRACE_S = 0.5  # an agent that left may still have its closing report in flight


class Losses:
    def __init__(self, policy: str, agents: Sequence[str], restarts: Restarts,
                 notify: Callable[[], None] = lambda: None, grace_s: float = LEAVE_GRACE_S) -> None:
        """``policy``: ``faults.on_agent_lost``; ``agents``: the population's ids (other participants — the
        recorder — are not agents); ``notify``: something the driver waits for changed."""
        self.policy = policy
        self._agents = frozenset(agents)
        self._restarts = restarts
        self._notify = notify
        self._grace_s = grace_s
        self._lock = threading.Lock()
        self._lost: dict[str, dict[str, int]] = {}  # participant → {"detected_ns", "step"}
        self._outages: list[dict[str, Any]] = []  # participants that were lost and came back
        self._reports: dict[str, dict[str, Any]] = {}  # agent → its closing report
        self._abort: str | None = None
        self._running = False
        self._last_step_s = float("inf")  # wall time from which agents may end normally
        self._steps_done = 0
        self._pace: tuple[float, float] | None = None  # real time: (epoch s, simulated s per wall s / dt)

    # -- callbacks --------------------------------------------------------------------------------------------
    def on_leave(self, who: str, detected_ns: int) -> None:
        """An expected participant's alive token went (the `Membership` callback)."""
        with self._lock:
            changed = self._leave(who, detected_ns)
        if changed:
            self._notify()

    def _leave(self, who: str, detected_ns: int) -> bool:
        if self._abort is not None:
            return False  # the run is already stopping, for a reason a later loss must not overwrite
        if not self._in_run() or who in self._reports or who in self._lost:
            return False  # before the run, after its last step or its closing report: leaving is normal
        if who == COORDINATOR:
            return False  # our own token seen gone: our link to the others is down (a router restart), not us
        step = self._step()
        if self._restarts.take(who, detected_ns, step):
            return True  # on_agent_lost = "restart": the launcher respawns its process, which rejoins
        continuing = self.policy == "continue"
        if who not in self._agents and not continuing:  # the recorder: without it the run would lose data
            self._abort = f"{who} lost at step {step}"
            return True
        self._lost[who] = {"detected_ns": detected_ns, "step": step}
        if continuing:
            print(f"coordinator: {who} lost at step {step}; continuing without it", flush=True)
        else:
            threading.Timer(self._grace_s, self._abort_unless_back, args=(who,)).start()
        return True

    def _abort_unless_back(self, who: str) -> None:
        with self._lock:
            gone = self._lost.get(who)  # None: its report came, or its token came back
            if gone is None or not self._running:
                return
            self._abort = f"{who} lost at step {gone['step']}"
        self._notify()

    def on_join(self, who: str) -> None:
        """A lost participant's token is back (a re-plugged board, a restarted agent): it takes part again, and
        the end waits for its closing report."""
        with self._lock:
            gone = self._lost.pop(who, None)
            if gone is None:
                return
            back_ns = time.time_ns()
            self._outages.append({"id": who, "lost_ns": gone["detected_ns"], "back_ns": back_ns,
                                  "gap_s": round((back_ns - gone["detected_ns"]) / 1e9, 4)})
            print(f"coordinator: {who} back at step {self._step()}", flush=True)
        self._notify()

    def reported(self, who: str, body: dict[str, Any]) -> None:
        """An agent's closing report. A "failed" one while the run goes on, from a process the policy restarts,
        is no report but a loss: its process exits non-zero and is restarted, and its leaving is the loss."""
        with self._lock:
            if body.get("state") == "failed" and self._in_run() and self._restarts.covers(who):
                return
            self._reports[who] = body
            self._lost.pop(who, None)  # it had only left a little ahead of its report
        self._notify()

    def recorder_failed(self, reason: str) -> None:
        """The recorder cannot write (a full disk): the run stops, with its reason, rather than lose data. The
        reason replaces that of its loss, which may have been seen first (declarations travel ahead of data)."""
        with self._lock:
            self._abort = f"recorder failed: {reason}"
        self._notify()

    # -- the driver's thread ----------------------------------------------------------------------------------
    def start(self) -> None:
        with self._lock:
            self._running = True

    def last_step_at(self, wall_s: float) -> None:
        """From ``wall_s`` on, an agent that leaves has ended normally."""
        with self._lock:
            self._last_step_s = wall_s

    def paced(self, epoch_s: float, steps_per_s: float) -> None:
        """Real time: step k is due at ``epoch_s + k / steps_per_s`` (what a loss is dated by)."""
        with self._lock:
            self._pace = (epoch_s, steps_per_s)

    def stepped(self, steps_done: int) -> None:
        """Lockstep: the barrier has passed ``steps_done`` steps (what a loss is dated by)."""
        with self._lock:
            self._steps_done = steps_done

    def lost_for_good(self, agents: Iterable[str], detected_ns: int, step: int) -> None:
        """Agents whose process was not back by the end of the run."""
        with self._lock:
            for a in agents:
                self._lost.setdefault(a, {"detected_ns": detected_ns, "step": step})

    def stop(self) -> None:
        with self._lock:
            self._running = False

    def check(self) -> None:
        """Raises `RunAborted` once the run must stop."""
        with self._lock:
            reason = self._abort
        if reason is not None:
            raise RunAborted(reason)

    def lost_ids(self) -> list[str]:
        with self._lock:
            return sorted(self._lost)

    def missing(self, agents: Iterable[str]) -> set[str]:
        """Those of ``agents`` neither reported nor lost."""
        with self._lock:
            return set(agents) - set(self._reports) - set(self._lost)

    def reports(self) -> dict[str, dict[str, Any]]:
        with self._lock:
            return dict(self._reports)

    def lost(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {a: dict(v) for a, v in self._lost.items()}

    def outages(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self._outages)

    def _step(self) -> int:
        """The step the run is at: the barrier's count in lockstep, the wall clock's in real time."""
        if self._pace is None:
            return self._steps_done
        epoch_s, steps_per_s = self._pace
        return max(0, int((time.time() - epoch_s) * steps_per_s))

    def _in_run(self) -> bool:
        return self._running and time.time() < self._last_step_s
