"""Configuration by environment variables: how a container is told what to run, and the same for the launcher.

A container gets the same command and environment for every replica, so everything that differs between runs
comes in as ``GRIDSWARM_*`` variables. Each maps to a scenario override (``--set`` syntax) or a CLI default:

    GRIDSWARM_SCENARIO   scenario file, or the name of a shipped one ("demo")     → --scenario
    GRIDSWARM_RUN_ID     run id shared by every process of the run               → run.name=…
    GRIDSWARM_ROUTER     Zenoh router endpoint, e.g. tcp/router:7447             → bus.mode=client, bus.rendezvous=…
    GRIDSWARM_MODE       engine | lockstep | realtime                            → run.mode=…
    GRIDSWARM_OUT        output folder (run.mcap, summary.json)                  → --out
    GRIDSWARM_SET        "a.b=1;c.d=2": more overrides, ';'-separated            → --set a.b=1 --set c.d=2

Precedence: the scenario file, then these variables in the order above, then ``--set`` on the command line (the
command line wins). An empty variable counts as unset, so compose files can write ``${VAR:-}``.
The launcher applies them once to the scenario it resolves and strips them from its children's environment
(`child_environ`): the children read the resolved file, and a run id from the environment must not replace the
unique one the launcher made.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from gridswarm.config.scenario import Mode, Scenario, load_scenario
from gridswarm.errors import ConfigError
from gridswarm.names import check_run_id

PREFIX = "GRIDSWARM_"
_ENDPOINT = re.compile(r"^(tcp|tls|quic|udp|ws)/[^\s:]+:\d{1,5}$")


class EnvConfig(BaseModel):
    """The ``GRIDSWARM_*`` variables; field ``x`` is variable ``GRIDSWARM_X``. ``None`` means unset."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scenario: str | None = Field(None, description="scenario file, or the name of a shipped scenario (e.g. demo)",
                                 json_schema_extra={"unset": "the command line's (the image sets demo)"})
    run_id: str | None = Field(None, description="run id shared by every process of the run (run.name); "
                                                 "the launcher appends a timestamp to keep it unique",
                               json_schema_extra={"unset": "the scenario's run.name"})
    router: str | None = Field(None, description="Zenoh router endpoint (tcp/host:port): client mode through it "
                                                 "(bus.mode=client, bus.rendezvous)",
                               json_schema_extra={"unset": "the scenario's bus (peer mode on loopback)"})
    mode: Mode | None = Field(None, description="engine, lockstep or realtime (run.mode)",
                              json_schema_extra={"unset": "the scenario's run.mode"})
    out: Path | None = Field(None, description="output folder for run.mcap and summary.json (--out)",
                             json_schema_extra={"unset": "the command's (gridswarm-run)"})
    set: list[str] = Field(default_factory=list, description="more overrides, ';'-separated dotted.key=value",
                           json_schema_extra={"unset": "none"})

    _run_id = field_validator("run_id")(lambda v: v if v is None else check_run_id(v))

    @field_validator("router")
    @classmethod
    def _endpoint(cls, v: str | None) -> str | None:
        if v is not None and not _ENDPOINT.match(v):
            raise ValueError(f"expected a Zenoh endpoint like tcp/router:7447, got {v!r}")
        return v

    @field_validator("set", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str):
            v = [part.strip() for part in v.split(";") if part.strip()]
        if isinstance(v, list) and (bad := [a for a in v if "=" not in a]):
            raise ValueError(f"expected dotted.key=value, got {bad[0]!r}")
        return v

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None) -> EnvConfig:
        """Read the variables (``os.environ`` by default); a bad value raises `ConfigError` naming it."""
        environ = os.environ if environ is None else environ
        values = {name: environ[var] for name in cls.model_fields if (var := env_name(name)) in environ}
        values = {k: v for k, v in values.items() if v.strip()}
        try:
            return cls.model_validate(values)
        except ValidationError as exc:
            problems = [(env_name(str(e["loc"][0])), e["msg"]) for e in exc.errors()]
            raise ConfigError("environment", problems) from None

    def overrides(self) -> list[str]:
        """The scenario overrides these variables stand for, in precedence order (later wins)."""
        out = []
        if self.router is not None:
            out += ["bus.mode=client", f"bus.rendezvous={json.dumps(self.router)}"]
        if self.run_id is not None:
            out.append(f"run.name={json.dumps(self.run_id)}")
        if self.mode is not None:
            out.append(f"run.mode={self.mode}")
        return out + list(self.set)

    def scenario_path(self, given: Path | None = None) -> Path:
        """The scenario to run: ``given`` (the command line) or GRIDSWARM_SCENARIO, a file or a shipped name."""
        if given is not None:
            return given
        if self.scenario is None:
            raise ConfigError("environment", [(env_name("scenario"), "no scenario: pass one or set this variable")])
        try:
            return scenario_file(self.scenario)
        except FileNotFoundError as exc:
            raise ConfigError("environment", [(env_name("scenario"), str(exc))]) from None


def scenario_file(name: str | Path) -> Path:
    """A scenario named as a file (``runs/k1/scenario.toml``, anything ending ``.toml`` or existing) or as a shipped
    one (``"kuramoto"``); FileNotFoundError naming the shipped ones when it is neither."""
    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        return path
    from gridswarm import scenarios

    return scenarios.path(str(name))


def env_name(field: str) -> str:
    """``run_id`` → ``GRIDSWARM_RUN_ID``."""
    return PREFIX + field.upper()


def scenario_args(
    scenario: Path | None, sets: list[str] | None, environ: Mapping[str, str] | None = None
) -> tuple[Path, list[str]]:
    """The scenario path and overrides a command runs with: the environment's first, the command line's last."""
    env = EnvConfig.from_environ(environ)
    return env.scenario_path(scenario), env.overrides() + list(sets or [])


def load(scenario: Path | None, sets: list[str] | None, environ: Mapping[str, str] | None = None) -> Scenario:
    """`load_scenario` with the environment applied: what `gridswarm agent|coordinator|record` run."""
    path, overrides = scenario_args(scenario, sets, environ)
    return load_scenario(path, overrides)


def out_dir(given: Path | None, default: Path | None, environ: Mapping[str, str] | None = None) -> Path | None:
    """The output folder: the command line's, else GRIDSWARM_OUT, else ``default``."""
    return given if given is not None else EnvConfig.from_environ(environ).out or default


def child_environ(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment without ``GRIDSWARM_*``: for processes that read an already resolved scenario file."""
    environ = os.environ if environ is None else environ
    return {k: v for k, v in environ.items() if not k.startswith(PREFIX)}


def markdown_table() -> str:
    """The variables as a Markdown table (docs/docker.md holds this text; a test keeps them in sync)."""
    rows = ["| variable | meaning | when unset |", "| --- | --- | --- |"]
    for name, info in EnvConfig.model_fields.items():
        unset = info.json_schema_extra["unset"] if isinstance(info.json_schema_extra, dict) else ""
        rows.append(f"| `{env_name(name)}` | {info.description} | {unset} |")
    return "\n".join(rows)
