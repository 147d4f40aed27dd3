"""A scenario's ``[[net.links]]`` rules as a real network: which namespaces, which relay per agent, what loss,
delay and rate on each uplink (`plan`, pure), and that network while a run uses it (`real_network`: built by
`gridswarm.coordinator.net.netns`, the relay process in the hub, the launcher's hooks, torn down on exit).

Topology — a star around a Zenoh router, so every process has exactly one TCP link:

    agent process (namespace gs-<tag>-<i>, eth0 10.77.x.y) ──veth── hub namespace gs-<tag>-hub:
        its own relay listener (10.77.x.y−1:7000) ──loopback── router, coordinator, recorder

A shard host (``launch.agents_per_process`` > 1) is one process, so its agents share one namespace and uplink
(and reach each other inside their Zenoh session, unimpaired). Each uplink has two sides:

- ``up`` (what the agent sends): delay/jitter by the relay's upstream direction, loss by nft dropping packets
  as they arrive in the hub from the agent's veth, rate by ``tbf`` on the agent's eth0;
- ``down`` (what the agent receives): the relay's downstream direction, nft dropping packets as they arrive
  on the agent's eth0, ``tbf`` on the hub end of the veth.

Loss hits packets of both kinds on its wire (data, and the ACKs of the opposite flow) after they have left
the sender — network loss, which TCP must detect and retransmit. The relay ends one TCP connection and opens
the next, so retransmission happens on the lossy hop only, with that hop's round-trip time (sub-millisecond
here): its timers (tail-loss probe, RTO ≥ 200 ms) do not grow with the configured delay as they would over
one long TCP path.

A message a → b crosses a's up side and b's down side. So a rule about every destination (``dst`` matching
all agents) goes on the up side of the agents its ``src`` matches, a rule about every source on the down side
of its ``dst`` agents, a rule about every link on the side the others use; a rule naming both a source and a
destination subset (one src → dst pair) cannot be expressed per uplink: the plan refuses it, as it refuses
any set of rules under which some link would not be governed by exactly the rule the emulated semantics
(first match wins, `gridswarm.impair`) give it.
Emulated-only features (burst loss, duplication, corruption, down windows) are refused too; a real link carries
every channel, physics included (noted in the plan when a rule would spare a channel in emulated mode).
"""

from __future__ import annotations

import contextlib
import fnmatch
import hashlib
import ipaddress
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.config.scenario import LinkRule, NetConfig, Scenario
from gridswarm.coordinator.net import netns
from gridswarm.coordinator.net.netns import PREFIX
from gridswarm.coordinator.net.relay import Hold, Jitter, RelayLink
from gridswarm.errors import GridswarmError
from gridswarm.family import family
from gridswarm.impair import Impairment
from gridswarm.lifeline import launched_environ
from gridswarm.plan import ProcessPlan

SUBNET = ipaddress.ip_network("10.77.0.0/16")  # inside the run's namespaces only; one /30 per uplink
RELAY_PORT = 7000
_EMULATED_ONLY = ("burst", "duplicate", "corrupt", "down")
READY_TIMEOUT_S = 30.0  # for the relay to listen


class NetPlanError(GridswarmError):
    def __init__(self, problems: Sequence[str]) -> None:
        super().__init__("the scenario's [[net.links]] cannot run on a real network:\n"
                         + "\n".join(f"  - {p}" for p in problems))


@dataclass(frozen=True)
class Side:
    """One direction of an uplink; ``rule`` is the index of the governing `LinkRule` (None: unimpaired)."""

    rule: int | None = None
    delay_s: float = 0.0
    jitter: Jitter = "none"
    jitter_s: float = 0.0
    loss: float = 0.0
    rate_bps: float | None = None

    @staticmethod
    def of(index: int, rule: LinkRule) -> Side:
        rate = rule.rate_bps  # LinkRule.rate_bps: requested from config.py's owner
        return Side(index, rule.delay_s, rule.jitter, rule.jitter_s, rule.loss, rate)

    def describe(self) -> str:
        parts = [f"{1e3 * self.delay_s:g} ms"] if self.delay_s else []
        parts += [f"{self.jitter} jitter {1e3 * self.jitter_s:g} ms"] if self.jitter != "none" and self.jitter_s else []
        parts += [f"loss {100 * self.loss:g} %"] if self.loss else []
        parts += [f"rate {self.rate_bps:g} bit/s"] if self.rate_bps else []
        return ", ".join(parts) or "unimpaired"

    def hold(self) -> Hold:
        return Hold(self.delay_s, self.jitter, self.jitter_s)


@dataclass(frozen=True)
class Uplink:
    """The one link of one agent process: its namespace, veth ends, relay listener and both sides."""

    index: int
    agents: tuple[str, ...]
    ns: str
    hub_if: str
    hub_addr: str
    addr: str
    up: Side
    down: Side

    @property
    def endpoint(self) -> str:
        """Where the agents of this uplink connect (their relay listener, in the hub)."""
        return f"tcp/{self.hub_addr}:{RELAY_PORT}"


@dataclass(frozen=True)
class NetPlan:
    run: str
    tag: str
    hub: str
    router: tuple[str, int]  # the router's TCP endpoint inside the hub
    seed: int
    uplinks: tuple[Uplink, ...]
    notes: tuple[str, ...] = ()

    def uplink_of(self, agent_id: str) -> Uplink:
        for u in self.uplinks:
            if agent_id in u.agents:
                return u
        raise KeyError(f"{agent_id} is in no uplink of run {self.run}")

    @property
    def namespaces(self) -> list[str]:
        return [self.hub, *(u.ns for u in self.uplinks)]

    def relay_links(self) -> list[RelayLink]:
        return [RelayLink(u.ns, (u.hub_addr, RELAY_PORT), self.router, u.up.hold(), u.down.hold(), self.seed + u.index)
                for u in self.uplinks]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_tag(run: str) -> str:
    """Short, stable tag of a run id for namespace names (interface names stay well under 15 characters)."""
    return hashlib.blake2s(run.encode(), digest_size=4).hexdigest()


def _router(scenario: Scenario) -> tuple[str, int]:
    bus = scenario.bus
    if bus.mode != "client":
        raise NetPlanError(["a real network is a star around `gridswarm router`: set bus.mode = \"client\""])
    endpoint = (bus.listen or [bus.rendezvous])[0]
    proto, _, hostport = endpoint.partition("/")
    host, _, port = hostport.rpartition(":")
    if proto != "tcp" or not port.isdigit():
        raise NetPlanError([f"the router endpoint must be tcp/HOST:PORT (links are TCP), got {endpoint!r}"])
    return host.strip("[]"), int(port)


def _sides(rules: Sequence[LinkRule], ids: Sequence[str]) -> tuple[list[str], list[str]]:
    """Which side each rule goes on: 'up' (about every destination), 'down' (about every source). A rule about
    every link goes on the side of the others, so that it completes them (up when there are none)."""
    side, problems = [], []
    for r, rule in enumerate(rules):
        problems += [f"rule {r}: {name} is emulated-only (use --net emulated)"
                     for name in _EMULATED_ONLY if getattr(rule, name)]
        every_dst = all(fnmatch.fnmatchcase(a, rule.dst) for a in ids)
        every_src = all(fnmatch.fnmatchcase(a, rule.src) for a in ids)
        side.append("any" if every_dst and every_src else "up" if every_dst else "down" if every_src else "")
        if not side[-1]:
            problems.append(f"rule {r} (src={rule.src!r}, dst={rule.dst!r}) is about a src → dst subset; a real "
                            "network sets delay and loss per agent uplink, so a rule must name all sources or all "
                            "destinations")
    catch_all = "down" if "down" in side else "up"
    return [catch_all if s == "any" else s for s in side], problems


def _first_rule(rules: Sequence[LinkRule], side: Sequence[str], which: str, agents: Sequence[str]) -> list[int]:
    """Per agent, the first rule on side ``which`` matching it (−1: none)."""
    out = []
    for a in agents:
        hit = [r for r, rule in enumerate(rules)
               if side[r] == which and fnmatch.fnmatchcase(a, rule.src if which == "up" else rule.dst)]
        out.append(hit[0] if hit else -1)
    return out


def _governing(net: NetConfig, ids: Sequence[str], seed: int, dt: float) -> np.ndarray:
    """(dst, src) → rule index under the emulated semantics, blind to channels (a real link carries them all)."""
    blind = net.model_copy(update={"mode": "emulated",
                                   "links": [r.model_copy(update={"channel": "*"}) for r in net.links]})
    return Impairment(blind, seed, ids, ["link"], [], dt).rule_of["link"]


def plan(scenario: Scenario) -> NetPlan:
    """The real network of a resolved scenario; raises `NetPlanError` with every problem at once."""
    if scenario.mode == "engine":
        raise NetPlanError(["the in-process engine has no network: use --mode lockstep or realtime"])
    router = _router(scenario)
    fam = family(scenario.run.family)
    pop = fam.population(scenario)
    ids = list(pop.ids)
    rules = scenario.net.links
    side, problems = _sides(rules, ids)
    groups = [list(p.ids) for p in ProcessPlan.of(scenario, ids).processes]
    if len(groups) > SUBNET.num_addresses // 4:
        problems.append(f"{len(groups)} agent processes exceed the {SUBNET} plan: raise launch.agents_per_process")
    up_of = _first_rule(rules, side, "up", ids)
    down_of = _first_rule(rules, side, "down", ids)
    group_of = {a: g for g, members in enumerate(groups) for a in members}
    for members in groups:
        rows = [ids.index(a) for a in members]
        if len({up_of[i] for i in rows}) > 1 or len({down_of[i] for i in rows}) > 1:
            problems.append(f"the agents {', '.join(members)} share one process and uplink but not one rule")
    if not problems and rules:
        governing = _governing(scenario.net, ids, scenario.run.seed, scenario.run.dt)
        listens = np.logical_or.reduce([m.dense() for m in pop.listens.values()])
        wrong = []
        for d, s in zip(*np.nonzero(listens), strict=True):
            if group_of[ids[d]] == group_of[ids[s]]:
                continue  # inside one session: never on the network
            given = {up_of[s], down_of[d]} - {-1}
            wanted = {int(governing[d, s])} - {-1}
            if given != wanted:
                wrong.append(f"{ids[s]} → {ids[d]} (rule {sorted(wanted) or 'none'}, uplinks give {sorted(given)})")
        if wrong:
            problems.append("first-match rules do not split into per-uplink sides; links: "
                            + "; ".join(wrong[:6]) + (" …" if len(wrong) > 6 else ""))
    if problems:
        raise NetPlanError(problems)
    notes = []
    if rules and (any(r.channel is not None for r in rules) or fam.physical):
        notes.append("a real link carries every channel: its rule also impairs channels it would spare emulated")
    tag = run_tag(scenario.run.name)
    uplinks = []
    for g, members in enumerate(groups):
        first = ids.index(members[0])
        hub_ip, ns_ip = ipaddress.ip_network((int(SUBNET.network_address) + 4 * g, 30)).hosts()
        uplinks.append(Uplink(
            g, tuple(members), f"{PREFIX}{tag}-{g}", f"up{g}", str(hub_ip), str(ns_ip),
            Side.of(up_of[first], rules[up_of[first]]) if up_of[first] >= 0 else Side(),
            Side.of(down_of[first], rules[down_of[first]]) if down_of[first] >= 0 else Side(),
        ))
    seed = scenario.net.seed if scenario.net.seed is not None else scenario.run.seed
    return NetPlan(scenario.run.name, tag, f"{PREFIX}{tag}-hub", router, seed, tuple(uplinks), tuple(notes))


class RealNetwork:
    """A run's real network while it is up: the plan's namespaces and links, and the relay process in the hub.

    The launcher's hooks: `wrap` puts a child's command line into its namespace (agents into their own, with
    their connect endpoint set to their relay; router, coordinator and recorder into the hub), `probe` checks a
    TCP endpoint from inside the hub. Leaving the block tears everything down, however it is left."""

    def __init__(self, plan: NetPlan, out: Path, owner: int | None = None) -> None:
        self.plan, self.dir, self.owner = plan, out / "net", owner
        self.relay: subprocess.Popen[bytes] | None = None
        self.report: dict[str, Any] | None = None  # set by `down`

    def __enter__(self) -> RealNetwork:
        self.up()
        return self

    def __exit__(self, *exc: object) -> None:
        self.down()

    def up(self) -> None:
        self._stop_relay()  # up again: one relay, not two
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "plan.json").write_text(json.dumps(self.plan.to_dict(), indent=2))
        netns.bring_up(self.plan, self.owner)
        try:
            self._start_relay()
        except BaseException:
            self.down()
            raise

    def _start_relay(self) -> None:
        spec, log_path = self.dir / "relay-spec.json", self.dir / "relay.log"
        spec.write_text(json.dumps({"links": [link.to_dict() for link in self.plan.relay_links()]}, indent=2))
        command = netns.in_ns(self.plan.hub, sys.executable, "-m", "gridswarm.coordinator.net.relay", str(spec),
                              str(self.dir / "relay.json"))
        # a launcher's relay dies with it; a manual network's (`net up`, no owner) must outlive the command
        env = launched_environ(os.environ) if self.owner is not None else None
        with log_path.open("wb") as log:  # the child keeps its own descriptor
            self.relay = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                          start_new_session=True, env=env)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not log_path.read_text(errors="replace").startswith("ready"):
            if self.relay.poll() is not None or time.monotonic() > deadline:
                raise netns.NetCommandError(command, log_path.read_text(errors="replace")[-2000:])
            time.sleep(0.05)

    def down(self) -> dict[str, Any]:
        """Stop the relay (it writes ``net/relay.json``), read the kernel's counters, delete the namespaces. The
        report — plan, per namespace the IP-level drops (nft) and TCP retransmissions, the relay's measured
        holds — goes to ``net/report.json``. A SIGINT meanwhile waits until everything is gone."""
        with _sigint_deferred():
            self._stop_relay()
            live = set(netns.namespaces(f"{PREFIX}{self.plan.tag}-"))
            counters = {ns: {"ip": netns.loss_counters(ns), "tcp": netns.tcp_counters(ns)}
                        for ns in self.plan.namespaces if ns in live}
            netns.tear_down(self.plan.tag)
            relay_path = self.dir / "relay.json"
            report = {"plan": self.plan.to_dict(), "counters": counters,
                      "relay": json.loads(relay_path.read_text()) if relay_path.exists() else None}
            if self.dir.exists():
                (self.dir / "report.json").write_text(json.dumps(report, indent=2))
        self.report = report
        return report

    def _stop_relay(self) -> None:
        """SIGINT (it writes its statistics), SIGKILL after 5 s; reaped either way."""
        if self.relay is None:
            return
        if self.relay.poll() is None:
            self.relay.send_signal(signal.SIGINT)
            try:
                self.relay.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.relay.kill()
                self.relay.wait()
        self.relay = None

    def wrap(self, command: list[str]) -> list[str]:
        """``command`` (a ``python -m gridswarm`` child) as it runs on this network."""
        ids = [command[i + 1] for i, arg in enumerate(command[:-1]) if arg == "--id"]
        if "agent" not in command or not ids:
            return netns.in_ns(self.plan.hub, *command)
        uplinks = {self.plan.uplink_of(a).ns: self.plan.uplink_of(a) for a in ids}
        if len(uplinks) != 1:
            raise GridswarmError(f"agents {', '.join(ids)} span several namespaces; one process needs one")
        (u,) = uplinks.values()
        return netns.in_ns(u.ns, *command, "--set", f'bus.connect=["{u.endpoint}"]')

    def probe(self, endpoint: str) -> None:
        """Raise OSError unless ``tcp/HOST:PORT`` accepts connections inside the hub."""
        host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
        netns.connect_in(self.plan.hub, host.strip("[]"), int(port))


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold a SIGINT that arrives inside the block and raise it after (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda sig, _frame: got.append(sig))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if got:
        raise KeyboardInterrupt


def real_network(scenario: Scenario, out: Path) -> RealNetwork:
    """``with real_network(scenario, out) as net:`` — the scenario's real network for this process's lifetime.
    What runs whose launcher was killed left behind goes first, saying so."""
    if removed := netns.clean_stale():
        print(f"removed {len(removed)} namespaces left by runs that are gone: {', '.join(removed)}", file=sys.stderr)
    return RealNetwork(plan(scenario), out, owner=os.getpid())
