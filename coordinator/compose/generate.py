"""`gridswarm compose SCENARIO`: the docker-compose file that runs a scenario as containers.

The file holds what `gridswarm run` starts in client mode — a router, the coordinator, the recorder and one
service per device family of the scenario, scaled to its number of agents — plus optional services behind
profiles: the Rerun web viewer (``viewer``) and the Arduino bridge (``arduino``). ``NETEM`` impairs the router's
interface with ``tc netem``, so every message through the router is delayed or lost. Every replica of a family
runs the same ``gridswarm agent --id <family>/auto`` and claims a distinct id from the coordinator
(`gridswarm.claims`). Containers are configured only through ``GRIDSWARM_*`` variables
(`gridswarm.config.environ`); compose interpolates ``${VAR:-default}`` from the caller's environment. With
``--stack``, the same services as a Docker Swarm stack (`gridswarm.coordinator.compose.stack`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from gridswarm import scenarios
from gridswarm.config.scenario import Scenario, load_scenario
from gridswarm.coordinator.compose.stack import stack_dict
from gridswarm.errors import GridswarmError
from gridswarm.family import family
from gridswarm.names import family_of

ROUTER_PORT = 7447
ROUTER_WAIT_S = 60  # Docker Swarm starts services in no order: each keeps trying the router this long
DATA = "/data"  # the runs volume inside the containers
SCENARIOS_IN_IMAGE = "/scenarios"  # where a scenario that is not shipped is mounted
# Rerun's defaults: the web viewer page, its gRPC data stream. The same number inside and outside the
# container, because the page tells the browser where the stream is.
WEB_PORT, GRPC_PORT = "${GRIDSWARM_WEB_PORT:-9090}", "${GRIDSWARM_GRPC_PORT:-9876}"
SERIAL = "/dev/ttyACM0"
LEDS = 4  # agents on one Arduino board (hardware/)
OPTIONAL = ("viewer", "arduino")  # services behind a profile of the same name
# The router probes its own port, not its service name: swarm publishes a name in its DNS only once the task is
# healthy. No start_interval (Engine 25+): the file runs on 20.10 and newer, so the interval is short throughout.
# A generous timeout: the probe is a Python start, seconds on a loaded machine, and swarm kills an unhealthy task.
HEALTHCHECK = {"test": ["CMD", "gridswarm-healthcheck", f"tcp/127.0.0.1:{ROUTER_PORT}"], "interval": "2s",
               "timeout": "10s", "retries": 5, "start_period": "60s"}
BASE_DEFAULT = "python:3.11-slim-bookworm"  # docker/Dockerfile's ARG BASE
# Compose-level variables (read by `docker compose` itself): which images to build and run, on which base.
IMAGE = "${GRIDSWARM_IMAGE:-gridswarm:latest}"
VIEWER_IMAGE = "${GRIDSWARM_VIEWER_IMAGE:-gridswarm-viewer:latest}"
BUILD_ARGS = {"BASE": f"${{GRIDSWARM_BASE:-{BASE_DEFAULT}}}"}
VIEWER_HOST = "${GRIDSWARM_VIEWER_HOST:-127.0.0.1}"  # the host address the viewer's ports are published on


class _Dumper(yaml.SafeDumper):
    """Block mappings, flow lists of scalars (commands read as one line), no anchors for repeated values."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = all(isinstance(x, str | int | float) for x in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


def _represent_dict(dumper: yaml.SafeDumper, data: dict[str, Any]) -> yaml.Node:
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items(), flow_style=bool(not data))


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(dict, _represent_dict)


def count_variable(family_name: str) -> str:
    """The compose variable that scales a family: ``GRIDSWARM_KURAMOTO_N``."""
    return f"GRIDSWARM_{family_name.upper()}_N"


def family_counts(scenario: Scenario) -> dict[str, int]:
    """Agents per family, in population order (a population may mix families: one service each)."""
    counts: dict[str, int] = {}
    for agent in family(scenario.run.family).population(scenario).ids:
        counts[family_of(agent)] = counts.get(family_of(agent), 0) + 1
    return counts


def _scalable(path: Path, scenario: Scenario, family_name: str, n: int) -> bool:
    """Whether ``<family>.n`` sets the family's number of agents: tried, n + 1 must give n + 1 agents (a network
    with a fixed size, e.g. Kundur's four machines, refuses or ignores it)."""
    if family_name != scenario.run.family or "n" not in family(family_name).Params.model_fields:
        return False
    try:
        return family_counts(load_scenario(path, [f"{family_name}.n={n + 1}"])).get(family_name) == n + 1
    except (GridswarmError, ValueError):
        return False


def _scenario_ref(path: Path, compose_dir: Path) -> tuple[str, list[str]]:
    """GRIDSWARM_SCENARIO for the containers, and the bind mount that brings a scenario that is not shipped."""
    shipped = scenarios.HERE / path.name
    if shipped.is_file() and shipped.read_bytes() == path.read_bytes():  # the image has it: name it
        return path.stem, []
    target = f"{SCENARIOS_IN_IMAGE}/{path.name}"
    source = os.path.relpath(path.resolve(), compose_dir.resolve())
    return target, [f"{source if source.startswith('..') else './' + source}:{target}:ro"]


def _environment(scenario: Scenario, ref: str, sets: Iterable[str]) -> dict[str, str]:
    """What every process of the run reads (`gridswarm.config.environ`); ``${VAR:-x}`` is compose interpolation."""
    return {
        "GRIDSWARM_SCENARIO": ref,
        "GRIDSWARM_RUN_ID": f"${{GRIDSWARM_RUN_ID:-{scenario.run.name}}}",
        "GRIDSWARM_ROUTER": f"tcp/router:{ROUTER_PORT}",
        "GRIDSWARM_SET": ";".join([*sets, "${GRIDSWARM_SET:-}"]),
    }


def _service(command: list[str], environment: dict[str, str], context: str, image: str = IMAGE,
             build_args: dict[str, str] | None = None, builds: bool = False, **extra: Any) -> dict[str, Any]:
    """One service. Only one service per image ``builds`` it: compose builds once per service, not per image,
    so the others name the image and never pull it (there is no registry to pull it from)."""
    made = ({"build": {"context": context, "dockerfile": "docker/Dockerfile",
                       "args": {**BUILD_ARGS, **(build_args or {})}}} if builds else {"pull_policy": "never"})
    return {
        "image": image,
        **made,
        "command": command,
        "environment": environment,
        "init": True,  # tini as PID 1 forwards the stop signal and reaps
        "stop_signal": "SIGINT",  # the CLI's clean shutdown: the recorder finishes its file
        **{k: v for k, v in extra.items() if v},
    }


def compose_dict(scenario: Scenario, path: Path, compose_dir: Path, context: str = ".") -> dict[str, Any]:
    """The compose model of a scenario (``path`` is its file; ``compose_dir`` where the compose file goes)."""
    ref, mounts = _scenario_ref(path, compose_dir)
    counts = family_counts(scenario)
    scaled = {f: f"${{{count_variable(f)}:-{n}}}" for f, n in counts.items() if _scalable(path, scenario, f, n)}
    env = _environment(scenario, ref, [f"{f}.n={v}" for f, v in scaled.items()]
                       + [f"bus.connect_timeout_s={ROUTER_WAIT_S:g}"])
    out_env = {**env, "GRIDSWARM_OUT": f"{DATA}/${{GRIDSWARM_RUN_ID:-{scenario.run.name}}}"}
    router_up = {"router": {"condition": "service_healthy"}}
    after_coordinator = {**router_up, "coordinator": {"condition": "service_started"}}

    def member(command: list[str], environment: dict[str, str] = env, **extra: Any) -> dict[str, Any]:
        """A service that takes part in the run: it reads the scenario."""
        volumes = [*mounts, *extra.pop("volumes", [])]
        return _service(command, environment, context, volumes=volumes, **extra)

    services: dict[str, Any] = {
        # The others wait for it (depends_on: service_healthy); in the others the image's own healthcheck says
        # whether the router is reachable from there. With NETEM set, the entrypoint impairs the router's
        # interface — every message of the run passes the router — before the router starts: it needs root and
        # NET_ADMIN, and drops both before it runs the router. An impairment that cannot be applied stops the
        # router (exit 3), so the run never starts unimpaired: a sidecar behind a profile could not promise that
        # (compose only warns when an optional dependency fails).
        "router": _service(["gridswarm", "router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}"],
                           {"NETEM": "${NETEM:-}", "NETEM_DEV": "eth0"}, context, builds=True,
                           healthcheck=HEALTHCHECK, user="root", cap_add=["NET_ADMIN"]),
        "coordinator": member(["gridswarm", "coordinator"], out_env, volumes=[f"runs:{DATA}"], depends_on=router_up),
        "recorder": member(["gridswarm", "record"], out_env, volumes=[f"runs:{DATA}"], depends_on=router_up),
    }
    for fam, n in counts.items():  # identical replicas: each claims its own id (gridswarm.claims)
        services[fam] = member(["gridswarm", "agent", "--id", f"{fam}/auto"], depends_on=after_coordinator,
                               deploy={"replicas": scaled.get(fam, n)})
    # `gridswarm view` takes the run and family as options (it reads no GRIDSWARM_* variables). It serves on
    # the container's interfaces (--bind 0.0.0.0): a published port reaches the container's address, never its
    # loopback. The host publishes them on VIEWER_HOST only (its loopback unless told otherwise).
    view = ["gridswarm", "view", "--web", "--run", env["GRIDSWARM_RUN_ID"], "--family", scenario.run.family,
            "--endpoint", env["GRIDSWARM_ROUTER"], "--bind", "0.0.0.0", "--web-port", WEB_PORT,
            "--grpc-port", GRPC_PORT]
    services["viewer"] = member(view, image=VIEWER_IMAGE, build_args={"EXTRAS": "view"}, builds=True,
                                profiles=["viewer"],
                                depends_on=router_up,
                                ports=[f"{VIEWER_HOST}:{p}:{p}" for p in (WEB_PORT, GRPC_PORT)])
    # The board's four LEDs are four agents of the family (TCL scenarios): they claim their ids like replicas do.
    leds = [arg for _ in range(LEDS) for arg in ("--id", f"{scenario.run.family}/auto")]
    services["arduino"] = member(["gridswarm", "bridge", "arduino", "--port", SERIAL, *leds], profiles=["arduino"],
                                 devices=[f"{SERIAL}:{SERIAL}"], group_add=["dialout"], depends_on=after_coordinator)
    return {"name": "gridswarm", "services": services, "volumes": {"runs": {}}}


def compose_text(scenario_path: Path, out: Path | None = None, context: str = ".", stack: bool = False) -> str:
    """The compose file for a scenario file, as text (``out``: where it will be written, for relative paths);
    with ``stack``, the Docker Swarm stack file of the same services (`gridswarm.coordinator.compose.stack`)."""
    scenario = load_scenario(scenario_path)
    compose_dir = (out.parent if out is not None else Path.cwd()).resolve()
    shown = os.path.relpath(scenario_path.resolve(), compose_dir)
    model = compose_dict(scenario, scenario_path, compose_dir, context)
    scales = [v for v in (count_variable(f) for f in family_counts(scenario)) if v in str(model)]
    file = out.name if out is not None else "FILE"
    run = f"docker stack deploy -c {file} gridswarm" if stack else "docker compose up -d"
    notes = "Docker Swarm mode" if stack else "profiles: viewer, arduino; NETEM='delay 50ms' impairs the router"
    header = [
        f"# Generated by `gridswarm compose {shown}{' --stack' if stack else ''}` — edit the scenario and "
        "regenerate, not this file.",
        f"# Run: {run}   ({notes}; see docs/docker.md)",
        f"# Scale: {' '.join(f'{v}=N' for v in scales)} {run}" if scales
        else "# The number of agents is fixed by the scenario.",
    ]
    body = yaml.dump(stack_dict(model) if stack else model, Dumper=_Dumper, sort_keys=False, width=120,
                     allow_unicode=True)
    return "\n".join(header) + "\n" + body
