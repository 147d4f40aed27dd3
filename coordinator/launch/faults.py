"""The launcher's part of faults: it owns the processes, so it respawns the lost and injects the scheduled.

* ``faults.on_agent_lost = "restart"``: an agent (or bridge) process that exits badly — SIGKILLed, or with a
  non-zero code — is started again with the same command, up to ``faults.max_restarts`` times per process; its log
  goes on in the same file. The coordinator resumes it (`gridswarm.coordinator.utility.restarts`).
* ``faults.schedule``: kill or freeze an agent's process, or restart the router, at a simulated time (``t``, or
  drawn from ``run.seed`` in ``t_window``). The launcher learns simulated time from a small observer session of
  its own that hears the coordinator — the ticks in lockstep, the run announcement's epoch in real time (asked
  for, until it has it, in case it connected after the announcement went out) — and acts from its supervision
  loop (every 50 ms). A scheduled fault that never fired (the run ended first, or its time was never heard) is
  listed in the summary with why. What follows a kill is the loss policy; a freeze ends after
  ``for_s`` wall seconds (SIGCONT); the router is down for ``for_s`` (default 1 s), then listens again on the same
  endpoint. Wall seconds, because a lockstep run does not advance while a process is frozen.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gridswarm.config.environ import EnvConfig
from gridswarm.config.scenario import Scenario
from gridswarm.errors import ConfigError
from gridswarm.family import family

if TYPE_CHECKING:
    import zenoh

    from gridswarm.coordinator.launch.children import Child
    from gridswarm.coordinator.launch.launcher import Swarm

ROUTER_DOWN_S = 1.0  # a router_restart without for_s
ASK_EVERY_S = 0.25  # real time: how often an observer without the run's epoch asks the coordinator for it
_NOT_RESPAWNED = ("coordinator", "recorder")  # their loss ends the run whatever the policy


@dataclass(frozen=True)
class Planned:
    """One entry of ``faults.schedule`` with its time settled."""

    t: float  # simulated s
    action: str
    target: str | None
    for_s: float | None


def planned(scenario: Scenario) -> list[Planned]:
    """The schedule in time order, each ``t_window`` drawn from ``run.seed`` (entry i from the stream
    (seed, i), so adding an entry does not move the others). Raises `ConfigError` for what cannot happen."""
    entries = scenario.faults.schedule
    if not entries:
        return []
    ids = set(family(scenario.run.family).population(scenario).ids)
    problems = []
    out = []
    for i, e in enumerate(entries):
        where = f"faults.schedule.{i}"
        if e.t_window is not None:
            t = float(np.random.default_rng([scenario.run.seed, i]).uniform(*e.t_window))
        else:
            t = float(e.t)
        if t > scenario.run.duration:
            problems.append((where, f"t = {t:g} s is after the run's end ({scenario.run.duration:g} s)"))
        if e.target is not None and e.target not in ids:
            problems.append((f"{where}.target", f"no agent {e.target!r} in this scenario"))
        if e.action == "router_restart" and (scenario.bus.mode != "client" or EnvConfig.from_environ().router):
            problems.append((where, "router_restart needs bus.mode = 'client' and the launcher's own router"))
        out.append(Planned(t, e.action, e.target, e.for_s))
    if scenario.net.mode == "real":
        problems.append(("faults.schedule", "not with net.mode = 'real': the launcher cannot hear the run there"))
    if problems:
        raise ConfigError(scenario.source, problems)
    return sorted(out, key=lambda p: p.t)


class SimTime:
    """Simulated time as the coordinator says it: an observer session (no participant: nobody waits for it)."""

    def __init__(self, scenario: Scenario) -> None:
        import zenoh

        from gridswarm.bus import zenoh_config
        from gridswarm.names import VIEWER, coord_key
        from gridswarm.security.auth import credentials_of, transport_login

        self.credentials = credentials_of(scenario)
        self._t_tick: float | None = None
        self._epoch: tuple[float, float] | None = None  # (epoch s, speed) of a real-time run
        conf = zenoh_config(scenario.bus, "member", login=transport_login(scenario, VIEWER))
        # started before the coordinator (peer mode: its rendezvous), it must not sit out Zenoh's 1 s back-off
        conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 50, "period_max_ms": 250}))
        self.session = zenoh.open(conf)
        self._pace: dict[str, Any] | None = None  # the newest coord.pace not yet taken by `pace`
        self._subs = [self.session.declare_subscriber(coord_key(scenario.run.name, ch), self._on_coord)
                      for ch in ("run", "tick", "pace")]
        # the announcement is put once, when the coordinator has its participants — not this observer, which it
        # does not wait for: one that connected later asks the coordinator's queryable for it
        self._run_key = coord_key(scenario.run.name, "run") if scenario.mode == "realtime" else None
        self._asked_at = -ASK_EVERY_S

    def _on_coord(self, sample: zenoh.Sample) -> None:
        from gridswarm import messages
        from gridswarm.names import COORDINATOR
        from gridswarm.security.auth import authentic, mac_of
        from gridswarm.wire import Rejected

        try:
            env = authentic(sample.payload.to_bytes(), mac_of(sample), COORDINATOR, self.credentials, 1 << 30)
        except Rejected:
            return  # not the coordinator's: no time from it
        if env.type == messages.TICK.name:
            self._t_tick = max(self._t_tick or 0.0, env.t_sim)
        elif env.type == messages.RUN.name and env.body.get("mode") == "realtime" and self._epoch is None:
            self._epoch = (env.body["epoch_ns"] / 1e9, float(env.body["speed"]))
        elif env.type == messages.PACE.name:
            self._pace = env.body

    def _on_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self._on_coord(reply.ok)

    def _ask_for_epoch(self) -> None:
        """Ask again for the announcement (non-blocking: the answer comes to `_on_reply` on Zenoh's thread)."""
        now = time.monotonic()
        if self._run_key is not None and now - self._asked_at >= ASK_EVERY_S:
            self._asked_at = now
            self.session.get(self._run_key, self._on_reply)

    def pace(self) -> dict[str, Any] | None:
        """The newest ``coord.pace`` body since the last call (real time falling behind, or back on schedule)."""
        pace, self._pace = self._pace, None
        return pace

    def now(self) -> float | None:
        """Simulated s, or None before the run has started (or, in real time, before its epoch is known)."""
        if self._epoch is not None:
            epoch_s, speed = self._epoch
            return (time.time() - epoch_s) * speed if time.time() >= epoch_s else None
        self._ask_for_epoch()
        return self._t_tick

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


class Faults:
    """Respawns and scheduled faults of one `Swarm`; `poll` runs in its supervision loop."""

    def __init__(self, swarm: Swarm) -> None:
        self.swarm = swarm
        faults = swarm.scenario.faults
        self.restart = faults.on_agent_lost == "restart"
        self.max_restarts = faults.max_restarts
        self.plan = planned(swarm.scenario)
        self.respawns: list[dict[str, Any]] = []
        self.fired: list[dict[str, Any]] = []
        self._last_t: float | None = None  # the newest simulated time heard: why a fault never fired
        self.time: SimTime | None = None
        self._restarts: Counter[str] = Counter()
        self._later: list[tuple[float, Callable[[], None]]] = []  # (monotonic s, undo: thaw, router back)
        self._frozen: list[Child] = []

    def start(self, watch: bool = False) -> None:
        """Before the coordinator starts: the observer must hear its announcement. ``watch``: open it even without
        a schedule, for whoever shows the run's progress (not on a real network, where it cannot hear)."""
        scenario = self.swarm.scenario
        if self.plan or ((watch or scenario.mode == "realtime") and scenario.net.mode != "real"):
            self.time = SimTime(scenario)  # real time: also to say live when the swarm falls behind

    def pace(self) -> dict[str, Any] | None:
        """The coordinator's newest word on the real-time pace, once (see `SimTime.pace`)."""
        return self.time.pace() if self.time is not None else None

    def now(self) -> float | None:
        """Simulated s as the observer last heard it; None before the run started or without an observer."""
        return self.time.now() if self.time is not None else None

    def respawn(self, child: Child, code: int) -> Child | None:
        """Start a badly exited agent process again; None when the policy is not restart or it has used up its
        restarts (the run then fails as with abort)."""
        if not self.restart or child.name in _NOT_RESPAWNED or "--id" not in child.args:
            return None
        n = self._restarts[child.name]
        if n >= self.max_restarts:
            print(f"{child.name} exited with code {code} after {n} restart(s): no restart left", file=sys.stderr)
            return None
        self._restarts[child.name] = n + 1
        child.log.write(f"--- exited with code {code}; restart {n + 1} of {self.max_restarts} ---\n".encode())
        child.log.flush()
        again = self.swarm.spawn(child.name, *child.args, again=True)
        self.respawns.append({"process": child.name, "exit_code": code, "restart": n + 1, "at_ns": time.time_ns(),
                              "pid": again.proc.pid})
        print(f"{child.name} exited with code {code}; restarted ({n + 1} of {self.max_restarts})", file=sys.stderr)
        return again

    def poll(self) -> None:
        now = time.monotonic()
        for item in [i for i in self._later if i[0] <= now]:
            self._later.remove(item)
            item[1]()
        t = self.now()
        if t is not None:
            self._last_t = t
        while t is not None and len(self.fired) < len(self.plan) and self.plan[len(self.fired)].t <= t:
            self._fire(self.plan[len(self.fired)], t)

    def _fire(self, p: Planned, t: float) -> None:
        from gridswarm.coordinator.launch.children import signal_group

        rec: dict[str, Any] = {"action": p.action, "target": p.target, "t": round(p.t, 6), "at_t": round(t, 4),
                               "at_ns": time.time_ns()}
        self.fired.append(rec)
        print(f"scheduled fault at t = {t:.3f} s: {p.action} {p.target or 'router'}", file=sys.stderr)
        if p.action == "router_restart":
            router = self._live("router")
            signal_group(router.proc, signal.SIGKILL)
            router.proc.wait()
            self._later.append((time.monotonic() + (p.for_s or ROUTER_DOWN_S), lambda: self._router_back(router, rec)))
            return
        child = self._process_of(p.target)
        if child is None:
            rec["skipped"] = "no live process carries it"
            return
        if p.action == "kill":
            signal_group(child.proc, signal.SIGKILL)
            return
        signal_group(child.proc, signal.SIGSTOP)
        self._frozen.append(child)
        if p.for_s is not None:
            self._later.append((time.monotonic() + p.for_s, lambda: self._thaw(child, rec)))

    def _thaw(self, child: Child, rec: dict[str, Any]) -> None:
        from gridswarm.coordinator.launch.children import signal_group

        if child in self._frozen:
            self._frozen.remove(child)
            rec["thawed_ns"] = time.time_ns()  # stamped first, like every fault: nothing follows before it
            signal_group(child.proc, signal.SIGCONT)

    def _router_back(self, old: Child, rec: dict[str, Any]) -> None:
        from gridswarm.coordinator.launch.children import wait_listening

        sc = self.swarm.scenario
        router = self.swarm.spawn("router", *old.args, again=True)
        probe = self.swarm.net.probe if self.swarm.net is not None else None
        wait_listening(router, sc.bus.rendezvous, sc.timing.join_timeout_s, probe)
        rec["back_ns"] = time.time_ns()
        rec["down_s"] = round((rec["back_ns"] - rec["at_ns"]) / 1e9, 4)

    def _live(self, name: str) -> Child:
        return next(c for c in reversed(self.swarm.children) if c.name == name and c.proc.poll() is None)

    def _process_of(self, agent: str | None) -> Child | None:
        """The live process carrying ``agent`` (the newest, if it was respawned)."""
        for c in reversed(self.swarm.children):
            ids = [b for a, b in zip(c.args, c.args[1:], strict=False) if a == "--id"]
            if c.proc.poll() is None and agent in ids:
                return c
        return None

    def close(self) -> None:
        """Thaw what is still frozen (a stopped process cannot take SIGINT) and close the observer."""
        for child in list(self._frozen):
            self._thaw(child, {})
        if self.time is not None:
            self.time.close()
            self.time = None

    def report(self) -> dict[str, Any]:
        """Respawns, the scheduled faults as they fired, and those that never did, with why."""
        if self._last_t is None:
            why = "the launcher never heard the run's simulated time"
        else:
            why = f"the run ended first (last heard at t = {self._last_t:.3f} s)"
        never = [{"action": p.action, "target": p.target, "t": round(p.t, 6), "why": why}
                 for p in self.plan[len(self.fired):]]
        return {"respawns": self.respawns, "scheduled": self.fired, "never_fired": never}
