"""docker-compose.yml and docker-stack.yml, checked without a Docker engine: in sync with `gridswarm compose`,
accepted by Docker Compose v2 itself (`docker compose config`, from the compose-go wheel) and refused when broken,
the stack holding what `docker stack deploy` reads, and the compose services run as local processes — same
commands, same environment, a loopback router — to a complete recording in which every scaled replica is a
distinct agent, equal to the in-process engine — and the stack's in any order, the router last. test_engine_*.py
run both files under a real engine."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from docker_engine import clean_environ, compose_binary
from support import ROOT, SCENARIOS, gridswarm

from gridswarm.bus import free_tcp_endpoint
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.compose.generate import OPTIONAL, compose_text, count_variable
from gridswarm.coordinator.record.reader import iter_messages, trajectories
from gridswarm.family import family

pytestmark = pytest.mark.timeout(150)  # a cap for a loaded machine; the run test takes ~6 s when quiet

COMPOSE_FILE = ROOT / "docker-compose.yml"
STACK_FILE = ROOT / "docker-stack.yml"
# What docker/Dockerfile installs on the image's PATH, mapped onto this checkout.
IMAGE_BIN = {"gridswarm-entrypoint": ROOT / "docker" / "entrypoint.sh",
             "gridswarm-healthcheck": ROOT / "docker" / "healthcheck.py"}


def docker_compose(*args: str, file: Path = COMPOSE_FILE, env: dict[str, str] | None = None,
                   ) -> subprocess.CompletedProcess[str]:
    # Only the variables a test sets: interpolation must not pick up a developer's own GRIDSWARM_* exports.
    return subprocess.run([str(compose_binary()), "-f", str(file), "--project-directory", str(ROOT), *args],
                          capture_output=True, text=True, timeout=30, env={**clean_environ(), **(env or {})},
                          check=False)


def compose_model(env: dict[str, str] | None = None, *profiles: str, file: Path = COMPOSE_FILE) -> dict[str, Any]:
    """The file as Compose resolves it (interpolation, profiles, defaults), read back with PyYAML."""
    flags = [arg for p in profiles for arg in ("--profile", p)]
    proc = docker_compose(*flags, "config", file=file, env=env)
    assert proc.returncode == 0, proc.stderr
    return yaml.safe_load(proc.stdout)


def test_the_checked_in_files_are_the_generators_output_for_the_default_scenario() -> None:
    assert COMPOSE_FILE.read_text() == compose_text(SCENARIOS / "demo.toml", COMPOSE_FILE)
    assert STACK_FILE.read_text() == compose_text(SCENARIOS / "demo.toml", STACK_FILE, stack=True)


def test_the_stack_is_the_compose_run_in_the_format_docker_stack_deploy_reads() -> None:
    compose, stack = (yaml.safe_load(f.read_text()) for f in (COMPOSE_FILE, STACK_FILE))
    assert stack["version"] == "3.8"  # Engine 20.10's `docker stack deploy` refuses a file without it
    run = {name: s for name, s in compose["services"].items() if "profiles" not in s}
    assert set(stack["services"]) == set(run)
    for name, service in stack["services"].items():
        assert not {"build", "pull_policy", "depends_on", "profiles"} & set(service), name  # compose-only keys
        for key in ("image", "command", "environment", "volumes"):
            assert service.get(key) == run[name].get(key), (name, key)
        assert service["deploy"]["restart_policy"] == {"condition": "none"}  # a run is a job: never rerun it
        assert service["deploy"]["endpoint_mode"] == "dnsrr"  # no virtual IP (IPVS) between services
        assert ("healthcheck" in run[name]) == ("disable" not in service["healthcheck"])
    assert stack["services"]["kuramoto"]["deploy"]["replicas"] == "${GRIDSWARM_KURAMOTO_N:-6}"
    for name in ("coordinator", "recorder"):  # they share the runs volume: one node
        assert stack["services"][name]["deploy"]["placement"]["constraints"] == ["node.role == manager"]


def test_docker_compose_v2_accepts_the_file_with_every_profile() -> None:
    version = subprocess.run([str(compose_binary()), "version"], capture_output=True, text=True, check=True)
    assert "v2." in version.stdout
    for profiles in [[], *(["--profile", p] for p in OPTIONAL)]:
        proc = docker_compose(*profiles, "config", "-q")
        assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    ("edit", "env", "complaint"),
    [
        (lambda t: t.replace("    command: [gridswarm, coordinator]", "    comand: [gridswarm, coordinator]"), {},
         "comand"),
        (lambda t: t, {"GRIDSWARM_KURAMOTO_N": "many"}, "replicas"),
        (lambda t: t.replace("        condition: service_healthy", "        condition: service_happy", 1), {},
         "depends_on.router.condition"),
        (lambda t: t.replace("  recorder:\n", "  recorder:\n    network_mode: service:nowhere\n"), {}, "nowhere"),
    ],
    ids=["misspelt-key", "replicas-not-a-number", "bad-depends-condition", "unknown-network-service"],
)
def test_docker_compose_v2_refuses_a_broken_file(tmp_path: Path, edit: Any, env: dict[str, str],
                                                  complaint: str) -> None:
    broken = tmp_path / "docker-compose.yml"
    broken.write_text(edit(COMPOSE_FILE.read_text()))
    proc = docker_compose("config", "-q", file=broken, env=env)
    assert proc.returncode != 0
    assert complaint in proc.stderr, proc.stderr


def test_default_services_are_the_launchers_processes_and_extras_sit_behind_profiles() -> None:
    model = compose_model()
    assert set(model["services"]) == {"router", "coordinator", "recorder", "kuramoto"}
    assert model["services"]["kuramoto"]["deploy"]["replicas"] == 6  # demo.toml: kuramoto.n = 6
    assert model["services"]["kuramoto"]["command"] == ["gridswarm", "agent", "--id", "kuramoto/auto"]
    full = compose_model(None, *OPTIONAL)
    assert set(full["services"]) - set(model["services"]) == set(OPTIONAL)
    ports = full["services"]["viewer"]["ports"]
    assert [(p["host_ip"], p["published"], p["target"]) for p in ports] == [("127.0.0.1", "9090", 9090),
                                                                            ("127.0.0.1", "9876", 9876)]
    moved = compose_model({"GRIDSWARM_VIEWER_HOST": "0.0.0.0", "GRIDSWARM_WEB_PORT": "8080",
                           "GRIDSWARM_GRPC_PORT": "8081"}, "viewer")["services"]["viewer"]
    assert [(p["host_ip"], p["published"], p["target"]) for p in moved["ports"]] == [("0.0.0.0", "8080", 8080),
                                                                                     ("0.0.0.0", "8081", 8081)]
    served = moved["command"]  # the viewer serves where the ports are published, on the container's interfaces
    assert [served[served.index(flag) + 1] for flag in ("--bind", "--web-port", "--grpc-port")] == [
        "0.0.0.0", "8080", "8081"]
    assert full["services"]["arduino"]["devices"][0]["source"] == "/dev/ttyACM0"
    router = model["services"]["router"]
    assert router["cap_add"] == ["NET_ADMIN"] and router["user"] == "root"  # the entrypoint drops both
    assert router["environment"]["NETEM"] == ""  # no impairment unless asked for
    assert compose_model({"NETEM": "delay 9ms"})["services"]["router"]["environment"]["NETEM"] == "delay 9ms"
    built = {name for name, s in full["services"].items() if "build" in s}
    assert built == {"router", "viewer"}  # one build per image: compose builds per service
    scaled = compose_model({count_variable("kuramoto"): "40", "GRIDSWARM_SET": "run.mode=realtime"})
    agents = scaled["services"]["kuramoto"]
    assert agents["deploy"]["replicas"] == 40
    assert agents["environment"]["GRIDSWARM_SET"] == "kuramoto.n=40;bus.connect_timeout_s=60;run.mode=realtime"


def test_the_generator_follows_any_scenario_file(tmp_path: Path) -> None:
    scenario = tmp_path / "scenarios" / "three.toml"
    scenario.parent.mkdir()
    scenario.write_text((SCENARIOS / "demo.toml").read_text().replace('name = "demo"', 'name = "three"')
                        .replace("n = 6", "n = 3"))
    out = tmp_path / "docker-compose.yml"
    gridswarm("compose", str(scenario), "--out", str(out))
    proc = subprocess.run([str(compose_binary()), "-f", str(out), "config", "--format", "json"],
                          capture_output=True, text=True, timeout=30, check=True)
    agents = json.loads(proc.stdout)["services"]["kuramoto"]
    assert agents["deploy"]["replicas"] == 3
    assert agents["environment"]["GRIDSWARM_SCENARIO"] == "/scenarios/three.toml"
    assert agents["environment"]["GRIDSWARM_RUN_ID"] == "three"
    mount = agents["volumes"][0]
    assert (mount["source"], mount["target"], mount["read_only"]) == (str(scenario), "/scenarios/three.toml", True)


@pytest.mark.parametrize("scenario", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_gets_one_service_per_family_scaled_to_its_agents(scenario: Path,
                                                                               tmp_path: Path) -> None:
    out = tmp_path / "docker-compose.yml"
    out.write_text(compose_text(scenario, out))
    proc = subprocess.run([str(compose_binary()), "-f", str(out), "--project-directory", str(ROOT), "config",
                           "--format", "json"], capture_output=True, text=True, timeout=30, check=False)
    assert proc.returncode == 0, proc.stderr
    services = json.loads(proc.stdout)["services"]
    sc = load_scenario(scenario)
    ids = family(sc.run.family).population(sc).ids
    agents = {name: s for name, s in services.items() if "agent" in s["command"]}
    assert {name: s["deploy"]["replicas"] for name, s in agents.items()} == dict(Counter(a.split("/")[0] for a in ids))
    assert {s["environment"]["GRIDSWARM_SCENARIO"] for s in agents.values()} == {scenario.stem}  # the image has it


@pytest.mark.parametrize("service", ["viewer", "arduino"])
def test_optional_services_use_options_their_command_has(service: str) -> None:
    import typer

    from gridswarm.coordinator import cli

    command = compose_model(None, service)["services"][service]["command"]
    assert command[0] == "gridswarm"
    node = typer.main.get_command(cli.app)
    words = command[1:]
    while hasattr(node, "commands"):  # a group (typer may bring its own click: no isinstance)
        if not words or words[0] not in node.commands:
            pytest.fail(f"`{' '.join(command[:2])}` is not a gridswarm command")
        node, words = node.commands[words[0]], words[1:]
    known = {opt for p in node.params for opt in p.opts}
    assert {w for w in words if w.startswith("--")} <= known


# -- the services as local processes --------------------------------------------------------------------------------


def _option_help(command: str) -> str:
    import typer

    from gridswarm.coordinator import cli

    return " ".join(str(getattr(p, "help", "") or "") for p in typer.main.get_command(cli.app).commands[command].params)


class LocalSwarm:
    """Compose services as processes on this machine: the image's entrypoint and command, the service's
    environment, container hostnames and volumes mapped to loopback and folders."""

    def __init__(self, model: dict[str, Any], tmp: Path) -> None:
        self.services = model["services"]
        self.endpoint = free_tcp_endpoint()
        self.volumes = tmp / "volumes"
        self.bin = tmp / "bin"
        self.bin.mkdir()
        for name, target in IMAGE_BIN.items():
            (self.bin / name).symlink_to(target)
        self.logs = tmp / "logs"
        self.logs.mkdir()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def _local(self, value: str, service: dict[str, Any]) -> str:
        for container_side in ("tcp/router:7447", "tcp/0.0.0.0:7447", "tcp/127.0.0.1:7447"):
            value = value.replace(container_side, self.endpoint)
        for mount in service.get("volumes", []):
            if mount["type"] == "volume" and value.startswith(mount["target"]):
                value = str(self.volumes / mount["source"]) + value[len(mount["target"]):]
        return value

    def env(self, name: str) -> dict[str, str]:
        service = self.services[name]
        base = {k: v for k, v in os.environ.items() if not k.startswith("GRIDSWARM_")}
        path = os.pathsep.join([str(self.bin), str(Path(sys.executable).parent), base.get("PATH", "")])
        own = {k: self._local(str(v), service) for k, v in (service.get("environment") or {}).items()}
        return {**base, "PATH": path, "PYTHONUNBUFFERED": "1", **own}

    def start(self, name: str, replica: int = 1) -> subprocess.Popen[bytes]:
        service = self.services[name]
        command = ["gridswarm-entrypoint", *(self._local(a, service) for a in service["command"])]
        log = (self.logs / f"{name}-{replica}.log").open("wb")
        proc = subprocess.Popen(command, env=self.env(name), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        self.procs[f"{name}-{replica}"] = proc
        return proc

    def wait_healthy(self, name: str, timeout_s: float = 45) -> None:
        test = self.services[name]["healthcheck"]["test"]
        assert test[0] == "CMD"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            probe = [self._local(a, self.services[name]) for a in test[1:]]
            if subprocess.run(probe, env=self.env(name), capture_output=True, check=False).returncode == 0:
                return
            time.sleep(0.2)
        raise AssertionError(f"{name} not healthy within {timeout_s} s")

    def wait(self, names: list[str], timeout_s: float) -> dict[str, int]:
        deadline = time.monotonic() + timeout_s
        for key in names:
            try:
                self.procs[key].wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                raise AssertionError(f"{key} still running; log:\n{self.log(key)}") from None
        return {key: self.procs[key].returncode for key in names}

    def log(self, key: str) -> str:
        return (self.logs / f"{key}.log").read_text(errors="replace")

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_compose_services_run_as_processes_and_every_replica_is_a_distinct_agent(tmp_path: Path) -> None:
    if "auto" not in _option_help("agent"):
        pytest.fail("`gridswarm agent --id <family>/auto` is gone from the CLI")
    n, run_id = 4, f"compose-{os.getpid()}"
    sets = "run.duration=0.5"
    model = compose_model({count_variable("kuramoto"): str(n), "GRIDSWARM_RUN_ID": run_id, "GRIDSWARM_SET": sets})
    replicas = model["services"]["kuramoto"]["deploy"]["replicas"]
    assert replicas == n
    swarm = LocalSwarm(model, tmp_path)
    try:
        swarm.start("router")
        swarm.wait_healthy("router")  # depends_on: service_healthy, with the service's own healthcheck
        swarm.start("coordinator")
        swarm.start("recorder")
        for replica in range(1, replicas + 1):
            swarm.start("kuramoto", replica)  # identical command and environment for every replica
        names = ["coordinator-1", "recorder-1", *(f"kuramoto-{r}" for r in range(1, replicas + 1))]
        codes = swarm.wait(names, timeout_s=60)
        assert codes == dict.fromkeys(names, 0), {k: swarm.log(k)[-2000:] for k, c in codes.items() if c}
    finally:
        swarm.stop()

    out = tmp_path / "volumes" / "runs" / run_id
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "done" and summary["run_id"] == run_id
    claimed = [json.loads(swarm.log(f"kuramoto-{r}").strip().splitlines()[-1])["id"] for r in range(1, n + 1)]
    expected = {f"kuramoto/{i}" for i in range(1, n + 1)}
    assert sorted(claimed) == sorted(expected)  # every replica claimed its own id
    assert len({a["pid"] for a in summary["agents"]}) == n
    state_topics = {m.topic for m in iter_messages(out / "run.mcap") if m.topic.endswith("/state")}
    assert state_topics == {f"gs/{run_id}/{a}/state" for a in expected}

    # The same scenario run in-process by the launcher's engine: the compose run equals it to the last bit.
    engine = tmp_path / "engine"
    gridswarm("run", str(SCENARIOS / "demo.toml"), "--mode", "engine", "--out", str(engine),
              "--set", f"kuramoto.n={n}", "--set", sets)
    ours, ref = (trajectories(d / "run.mcap", "kuramoto.state", "phase") for d in (out, engine))
    assert set(ours) == set(ref) == expected
    for agent in expected:
        assert np.array_equal(ours[agent].value, ref[agent].value), agent


def test_the_stacks_services_start_in_any_order_even_the_router_last(tmp_path: Path) -> None:
    """Docker Swarm starts a stack's services in no order: the coordinator, the recorder and the agents, up before
    the router, keep trying it (`gridswarm.bus`) and the run completes once it is there."""
    n, run_id = 3, f"stack-{os.getpid()}"
    model = compose_model({count_variable("kuramoto"): str(n), "GRIDSWARM_RUN_ID": run_id,
                           "GRIDSWARM_SET": "run.duration=0.5"}, file=STACK_FILE)
    swarm = LocalSwarm(model, tmp_path)
    names = ["coordinator-1", "recorder-1", *(f"kuramoto-{r}" for r in range(1, n + 1))]
    try:
        swarm.start("coordinator")
        swarm.start("recorder")
        for replica in range(1, n + 1):
            swarm.start("kuramoto", replica)
        time.sleep(10)  # long enough to start and find no router, even on a loaded machine
        gone = {k: swarm.log(k)[-1000:] for k in names if swarm.procs[k].poll() is not None}
        assert not gone, gone  # none gave up on the router
        swarm.start("router")
        codes = swarm.wait(names, timeout_s=90)
        assert codes == dict.fromkeys(names, 0), {k: swarm.log(k)[-2000:] for k, c in codes.items() if c}
    finally:
        swarm.stop()
    summary = json.loads((tmp_path / "volumes" / "runs" / run_id / "summary.json").read_text())
    assert summary["state"] == "done" and len(summary["agents"]) == n
