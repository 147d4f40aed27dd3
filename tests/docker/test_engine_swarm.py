"""docker-stack.yml — the compose file's services as a Docker Swarm stack — on a single-node swarm: replicas claim
their ids as under compose, the router is reached by its service name, the run completes, and its recording is
complete and equal to the in-process engine's bit for bit, every agent in its own container."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from docker_engine import (
    IMAGE,
    Images,
    agent_states,
    assert_complete,
    clean_environ,
    docker,
    engine_recording,
    hostnames,
)
from support import ROOT

pytestmark = pytest.mark.timeout(1500)
STACK = "gs-ci-swarm"
AGENTS = 4  # not the file's default, to show the scale variable reaches the stack
RUN_S = 300


@pytest.fixture(scope="module")
def single_node_swarm(images: Images) -> Iterator[None]:
    """This engine as a one-node swarm on loopback; left again afterwards if it was not one before."""
    state = docker("info", "--format", "{{.Swarm.LocalNodeState}}").stdout.strip()
    if state == "inactive":
        docker("swarm", "init", "--advertise-addr", "127.0.0.1")
    try:
        yield
    finally:
        if state == "inactive":
            docker("swarm", "leave", "--force", check=False)


def _tasks(service: str) -> list[str]:
    return docker("ps", "-a", "-q", "--filter", f"label=com.docker.swarm.service.name={STACK}_{service}").stdout.split()


def _states(service: str) -> list[str]:
    out = docker("service", "ps", "--format", "{{.CurrentState}}", f"{STACK}_{service}", check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line]


@contextlib.contextmanager
def _stack(env: dict[str, str]) -> Iterator[None]:
    """The stack deployed from docker-stack.yml; removed with its volume however the block ends."""
    import subprocess

    deploy = subprocess.run(["docker", "stack", "deploy", "-c", str(ROOT / "docker-stack.yml"), STACK],
                            capture_output=True, text=True, timeout=120, env={**clean_environ(), **env}, check=False)
    assert deploy.returncode == 0, deploy.stderr
    try:
        yield
    finally:
        docker("stack", "rm", STACK, check=False)
        deadline = time.monotonic() + 60  # the engine removes a stack's containers after `stack rm` returns
        while any(_tasks(s) for s in ("router", "coordinator", "recorder", "kuramoto")) and time.monotonic() < deadline:
            time.sleep(1)
        docker("volume", "rm", f"{STACK}_runs", check=False)


def test_a_swarm_run_equals_the_engine_with_every_agent_in_its_own_container(images: Images, single_node_swarm: None,
                                                                            tmp_path: Path) -> None:
    run_id = "ci-swarm"
    with _stack({"GRIDSWARM_IMAGE": IMAGE, "GRIDSWARM_RUN_ID": run_id, "GRIDSWARM_KURAMOTO_N": str(AGENTS)}):
        deadline = time.monotonic() + RUN_S
        while not (_states("coordinator") == ["Complete"] and _states("recorder") == ["Complete"]):
            failed = [s for s in ("router", "coordinator", "recorder", "kuramoto") if "Failed" in _states(s)]
            assert not failed and time.monotonic() < deadline, {
                s: docker("service", "logs", f"{STACK}_{s}", check=False).stdout[-2000:] for s in failed}
            time.sleep(1)
        (recorder,) = _tasks("recorder")
        docker("cp", f"{recorder}:/data/{run_id}", str(tmp_path / "run"))
        containers = hostnames(_tasks("kuramoto"))
        # an agent leaves once the coordinator has ended the run, so its task may still be closing its session
        # when the coordinator's and the recorder's are complete: wait for it, within the run's deadline
        while _states("kuramoto") != ["Complete"] * AGENTS and time.monotonic() < deadline:
            time.sleep(1)
        assert _states("kuramoto") == ["Complete"] * AGENTS, docker("service", "logs", f"{STACK}_kuramoto",
                                                                     check=False).stdout[-2000:]

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["state"] == "done" and summary["run_id"] == run_id
    hosts = [a["host"] for a in summary["agents"]]
    assert len(set(hosts)) == AGENTS and set(hosts) == containers  # each agent its own task's container
    assert_complete(tmp_path / "run")
    ours = agent_states(tmp_path / "run" / "run.mcap")
    ref = agent_states(engine_recording(images.runtime, tmp_path / "engine.mcap", f"kuramoto.n={AGENTS}"))
    assert set(ours) == {f"kuramoto/{i}/state" for i in range(1, AGENTS + 1)}
    assert all(len(messages) > 100 for messages in ours.values())
    assert ours == ref
