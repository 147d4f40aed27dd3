"""Scenario TOML → validated models, with ``--set dotted.key=value`` overrides.

Errors name the file, the line and column, the field path and what was expected (`ConfigError`; positions from
`gridswarm.config.locate`), or the ``--set`` a bad value came from. A device family contributes its own parameter
model under a table of its name (``[kuramoto]``), validated here too.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from gridswarm.config.attack import Attack
from gridswarm.errors import ConfigError, UnknownFamilyError
from gridswarm.names import check_run_id

Mode = Literal["engine", "lockstep", "realtime"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RunConfig(Strict):
    name: str = Field(description="run id stem; keys are gs/<name>/…")
    family: str = Field(description="device family of the agents, e.g. 'kuramoto'")
    seed: int = Field(0, ge=0, description="seed of every random draw of the scenario")
    dt: float = Field(gt=0, description="step, s of simulated time")
    duration: float = Field(gt=0, description="simulated time, s")
    speed: float = Field(1.0, gt=0, description="simulated seconds per wall second (real-time mode)")
    mode: Mode = "lockstep"

    _check_name = field_validator("name")(lambda v: check_run_id(v))

    @property
    def steps(self) -> int:
        return round(self.duration / self.dt)


class BusConfig(Strict):
    """How sessions open. Peer mode on loopback by default: the coordinator listens on ``rendezvous``, every
    other process connects there and gossip finds the rest; multicast scouting stays off."""

    mode: Literal["peer", "client"] = "peer"
    rendezvous: str = Field("tcp/127.0.0.1:7447", description="endpoint the coordinator (or router) listens on")
    listen: list[str] | None = Field(None, description="own listen endpoints; default tcp/127.0.0.1:0 in peer mode")
    connect: list[str] | None = Field(None, description="endpoints to connect to; default [rendezvous]")
    multicast: bool = False
    lease_ms: int | None = Field(None, gt=0, description="Zenoh link lease: a frozen peer is declared gone after it")
    json5: str | None = Field(None, description="a Zenoh JSON5 config (file path or inline), applied first; "
                              "Zenoh's own defaults hold for what it leaves out (shared memory on)")
    connect_timeout_s: float | None = Field(
        None, gt=0, description="client mode: keep trying the router this long (default: once, failing at once)")


class TimingConfig(Strict):
    join_timeout_s: float = Field(30.0, gt=0, description="wait for every expected participant")
    step_timeout_s: float = Field(20.0, gt=0, description="lockstep: wait for one step's inputs")
    end_timeout_s: float = Field(20.0, gt=0, description="wait for closing reports")
    max_lag_s: float = Field(5.0, gt=0, description="real time: stop the run when an agent publishes its states this "
                             "many wall seconds after they were due (the machine cannot carry the swarm)")


class RecordConfig(Strict):
    enabled: bool = True
    chunk_bytes: int = Field(256 * 1024, gt=0)
    flush_s: float = Field(0.5, gt=0, description="force a chunk out at least this often")
    encoding: Literal["msgpack", "json", "protobuf"] = Field(
        "msgpack", description="how run.mcap stores messages: msgpack as the bus carries them; json or protobuf "
        "(schemas generated per message type) for Foxglove, Rerun's MCAP loader and other MCAP tools")
    rejected_bytes: int = Field(4 * 1024 * 1024, ge=0, description="bytes of rejected payloads kept verbatim on "
                                "<key>#rejected (the evidence of an attack); beyond that they are only counted")


class SecurityConfig(Strict):
    hmac: bool = Field(False, description="sign every message with its sender's key; reject what fails")
    credentials: str | None = Field(None, description="credentials file; the launcher writes one per run")
    transport: Literal["none", "usrpwd", "tls"] = Field(
        "none", description="usrpwd: every session logs in to the run's router, whose ACL lets each participant "
        "put only on its own keys; tls: the same over mutual TLS with a per-run CA, each session presenting its own "
        "certificate (multi-host runs; gridswarm.security.tls)")


class ScheduledFault(Strict):
    """A fault the launcher injects at a simulated time (gridswarm.coordinator.launch.faults)."""

    action: Literal["kill", "freeze", "router_restart"] = Field(
        description="kill: SIGKILL the target's process (then the loss policy applies); freeze: SIGSTOP it; "
        "router_restart: kill the run's router and start it again (client mode)")
    t: float | None = Field(None, ge=0, description="simulated time of the fault, s")
    t_window: tuple[float, float] | None = Field(
        None, description="[t0, t1] s instead of t: t drawn uniformly from run.seed (a fault anywhere in 30–60 s)")
    target: str | None = Field(None, description="agent id whose process is hit (kill, freeze); none for the router")
    for_s: float | None = Field(
        None, gt=0, description="wall s (a frozen lockstep run does not advance): freeze — thaw after it "
        "(default: stay frozen); router_restart — down for it (default 1 s)")

    @model_validator(mode="after")
    def _consistent(self) -> ScheduledFault:
        if (self.t is None) == (self.t_window is None):
            raise ValueError("give exactly one of t and t_window")
        if self.t_window is not None and not 0 <= self.t_window[0] <= self.t_window[1]:
            raise ValueError("t_window must be [t0, t1] with 0 <= t0 <= t1")
        if (self.action == "router_restart") != (self.target is None):
            raise ValueError("kill and freeze need a target agent id; router_restart takes none")
        return self


class FaultConfig(Strict):
    """What happens when an agent is lost (its liveliness token goes: process killed, frozen past its lease)."""

    on_agent_lost: Literal["abort", "continue", "restart"] = Field(
        "abort", description="abort the run; continue: the others drop it from their coupling; restart: the "
        "launcher respawns its process, which resumes from its checkpoint (gridswarm.coordinator.utility.restarts)"
    )
    stale_after_s: float | None = Field(
        None, gt=0, description="real time: a neighbour value older than this is dropped from coupling"
    )
    max_restarts: int = Field(3, ge=0, description="restart: respawns per process; one more loss fails the run")
    checkpoint_every: int = Field(
        1, ge=1, description="restart: steps between checkpoints of a process's full state; with 1 a restarted "
        "lockstep run still equals the engine, with more it resumes from a state up to that many steps old")
    schedule: list[ScheduledFault] = Field(default_factory=list, description="faults injected on the timeline")


class BridgeConfig(Strict):
    """Agents another process provides (a hardware bridge): the launcher starts that process instead of theirs."""

    ids: list[str] = Field(min_length=1, description="agent ids the bridge speaks for, e.g. ['tcl/1', 'tcl/2']")
    command: list[str] = Field(
        min_length=1, description="gridswarm subcommand and options, e.g. ['bridge', 'arduino', '--simavr']; "
        "the launcher appends --scenario FILE and one --id per agent"
    )


class LaunchConfig(Strict):
    agents_per_process: int = Field(1, ge=1, description="1: one process per agent; more: shard hosts")
    batch: bool = Field(False, description="a shard host sends one message per channel and step for all its agents")
    bridges: list[BridgeConfig] = Field(default_factory=list, description="agents that come from bridges")
    exchange: Literal["auto", "mesh", "board"] = Field(
        "auto", description="lockstep inputs: mesh (every agent subscribes to its neighbours: N(N-1) messages a "
        "step all-to-all) or board (the coordinator's tick carries every coupled value: 2N); auto: board where "
        "it applies (gridswarm.state_board.exchange_of)")
    sched: Literal["auto", "normal"] = Field(
        "auto", description="CPU scheduling of agents and coordinator: auto = SCHED_BATCH in lockstep (no wake-up "
        "preemption; gridswarm.sched), the default policy in real time; normal: the default policy always")
    over_capacity: Literal["refuse", "run"] = Field(
        "refuse", description="a swarm the launcher estimates too large for this machine (memory, start-up, real-time "
        "messages; gridswarm.coordinator.launch.capacity): refuse it up front, or run it anyway with a warning")


class Burst(Strict):
    """Gilbert–Elliott bursty loss: a good and a bad state per link."""

    p_enter: float = Field(ge=0, le=1, description="P(good → bad) per message")
    p_leave: float = Field(ge=0, le=1, description="P(bad → good) per message")
    loss_bad: float = Field(1.0, ge=0, le=1)
    loss_good: float = Field(0.0, ge=0, le=1)


class Corruption(Strict):
    """Malicious data on a link: a field's value is biased and/or noised between start and end (s)."""

    field: str
    bias: float = 0.0
    noise: float = Field(0.0, ge=0, description="standard deviation of added Gaussian noise")
    start: float = Field(0.0, ge=0)
    end: float = math.inf


class LinkRule(Strict):
    """Impairment of the links it matches; the first matching rule governs a link. Globs over agent ids."""

    channel: str | None = Field(None, description="channel glob; default: every communication channel")
    src: str = "*"
    dst: str = "*"
    delay_s: float = Field(0.0, ge=0, description="constant delay, s")
    jitter: Literal["none", "uniform", "exponential", "normal"] = "none"
    jitter_s: float = Field(0.0, ge=0, description="jitter scale, s (uniform: width; exponential: mean; normal: σ)")
    loss: float = Field(0.0, ge=0, le=1, description="Bernoulli loss probability")
    burst: Burst | None = None
    duplicate: float = Field(0.0, ge=0, le=1)
    down: list[tuple[float, float]] = Field(default_factory=list, description="link-down windows [t0, t1), s")
    corrupt: Corruption | None = None
    rate_bps: float | None = Field(None, gt=0, description="bandwidth cap, bit/s (real network only: tbf)")

    def jitter_bound(self) -> float:
        return {"none": 0.0, "uniform": 1.0, "exponential": 5.0, "normal": 4.0}[self.jitter] * self.jitter_s


class NetConfig(Strict):
    mode: Literal["none", "emulated", "real"] = Field(
        "none", description="emulated: in the bus layer, seeded; real: Linux namespaces, nftables loss, a delaying "
        "relay (gridswarm.coordinator.net.plan)")
    seed: int | None = Field(None, ge=0, description="default: run.seed")
    links: list[LinkRule] = Field(default_factory=list)


class TimelineEntry(Strict):
    t: float = Field(ge=0, description="simulated time, s")
    name: str = "set"
    set: dict[str, float] = Field(default_factory=dict, description="references changed at t")

    @field_validator("set")
    @classmethod
    def _finite(cls, v: dict[str, float]) -> dict[str, float]:
        bad = [k for k, x in v.items() if not math.isfinite(x)]
        if bad:
            raise ValueError(f"references must be finite: {', '.join(bad)}")
        return v


class Scenario(Strict):
    model_config = ConfigDict(extra="allow", frozen=True)  # extra tables are device-family parameters

    run: RunConfig
    bus: BusConfig = BusConfig()
    timing: TimingConfig = TimingConfig()
    record: RecordConfig = RecordConfig()
    launch: LaunchConfig = LaunchConfig()
    net: NetConfig = NetConfig()
    faults: FaultConfig = FaultConfig()
    security: SecurityConfig = SecurityConfig()
    refs: dict[str, float] = Field(default_factory=dict, description="initial references")
    timeline: list[TimelineEntry] = Field(default_factory=list)
    attack: list[Attack] = Field(default_factory=list, description="false data injected by an attacker "
                                 "process (gridswarm.config.attack)")

    source: str = Field("<memory>", exclude=True)
    text: str = Field("", exclude=True, description="the scenario as read, for the recording")

    def family_params(self) -> dict[str, Any]:
        return dict((self.model_extra or {}).get(self.run.family, {}))

    @property
    def mode(self) -> Mode:
        return self.run.mode


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string: --set run.mode=engine


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply ``dotted.key=value`` (value in TOML syntax, or a bare string) to nested dicts."""
    if "=" not in assignment:
        raise ConfigError("--set", [(assignment, "expected dotted.key=value", f"--set {assignment}")])
    path, _, raw = assignment.partition("=")
    keys = path.strip().split(".")
    node = data
    for k in keys[:-1]:
        child = node.setdefault(k, {})
        if not isinstance(child, dict):
            raise ConfigError("--set", [(path, f"{k!r} is not a table", f"--set {assignment}")])
        node = child
    node[keys[-1]] = _parse_value(raw.strip())


def _problems(exc: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    out = []
    for err in exc.errors():
        path = ".".join(str(p) for p in err["loc"])
        expected = err["msg"]
        if err["type"] == "extra_forbidden":
            expected = "unknown field"
        elif err["type"] == "missing":
            expected = "missing required field"
            err.pop("input", None)  # the input is the enclosing table: noise
        out.append((prefix + path, f"{expected} (got {err.get('input')!r})" if "input" in err else expected))
    return out


def scenario_from_dict(data: dict[str, Any], source: str = "<memory>", text: str = "") -> Scenario:
    try:
        scenario = Scenario.model_validate({**data, "source": source, "text": text})
    except ValidationError as exc:
        raise ConfigError(source, _problems(exc)) from None
    from gridswarm.family import families, family  # families validate their own table

    try:
        fam = family(scenario.run.family)
    except UnknownFamilyError as exc:
        raise ConfigError(source, [("run.family", str(exc))]) from None
    if unread := unknown_sections(scenario, families()):
        raise ConfigError(source, unread)
    table = (scenario.model_extra or {}).get(scenario.run.family, {})
    if not isinstance(table, dict):
        raise ConfigError(source, [(scenario.run.family, f"must be a table of parameters (got {table!r})")])
    try:
        fam.Params.model_validate(scenario.family_params())
    except ValidationError as exc:
        raise ConfigError(source, _problems(exc, prefix=f"{scenario.run.family}.")) from None
    return scenario


def unknown_sections(scenario: Scenario, family_names: list[str]) -> list[tuple[str, str]]:
    """(section, why) for every top-level table no part of the run reads — a misspelt one would otherwise leave its
    values unused and the run on defaults — with the nearest known name when one is close (difflib)."""
    own = scenario.run.family
    known = [*(f for f in Scenario.model_fields if f not in ("source", "text")), own]
    problems = []
    for name in (scenario.model_extra or {}):
        if name == own:
            continue
        if name in family_names:
            problems.append((name, f"the {name!r} family's table, but run.family is {own!r}"))
            continue
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        hint = f"did you mean [{close[0]}]?" if close else f"known sections: {', '.join(known)}"
        problems.append((name, f"unknown section; {hint}"))
    return problems


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), [("", f"cannot read: {exc.strerror}")]) from None
    return parse_scenario(text, str(path), overrides)


def parse_scenario(text: str, source: str, overrides: list[str] | None = None) -> Scenario:
    """A scenario from its TOML ``text`` (``source`` names it in errors: a file, or a recording's attachment)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        at = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))  # tomllib says where only in its message
        where = f"{source}:{at[1]}:{at[2]}" if at else ""
        raise ConfigError(source, [("", f"not valid TOML: {exc}", where)]) from None
    for assignment in overrides or []:
        apply_override(data, assignment)
    try:
        return scenario_from_dict(data, source=source, text=text)
    except ConfigError as exc:
        from gridswarm.config.locate import placed

        raise placed(exc, text, overrides or []) from None


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Everything a child process needs to rebuild the same scenario (JSON-safe)."""
    return scenario.model_dump(mode="json")
