"""docker-compose.yml under a real Docker engine, as a user runs it: `docker compose up`, wait for the coordinator
and the recorder, copy the run out of the volume, and check it — every agent its own container, the recording
equal to the in-process engine's bit for bit — as shipped and scaled; the viewer reached from the host; NETEM
applied, or the run stopped before it starts."""

from __future__ import annotations

import json
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from docker_engine import Images, Project, agent_states, assert_complete, docker, engine_recording, hostnames, project

# Generous caps for a loaded 2-core machine: the first test also builds the images (minutes when not cached).
pytestmark = pytest.mark.timeout(1500)
RUN_S = 300  # one run of the demo scenario: seconds when the machine is quiet


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _finished(proj: Project) -> None:
    """Wait for the run's end; the coordinator and the recorder must both exit 0."""
    proj.compose("wait", "coordinator", "recorder", timeout=RUN_S, check=False)
    for service in ("coordinator", "recorder"):
        assert proj.exit_code(service) == 0, f"{service}:\n{proj.logs(service)[-3000:]}"


@pytest.mark.parametrize("n", [None, 3], ids=["as-shipped", "scaled"])
def test_a_compose_run_equals_the_engine_with_every_agent_in_its_own_container(images: Images, tmp_path: Path,
                                                                              n: int | None) -> None:
    run_id = f"ci-{n or 'shipped'}"
    env = {"GRIDSWARM_RUN_ID": run_id, **({"GRIDSWARM_KURAMOTO_N": str(n)} if n else {})}
    with project(f"gs-ci-compose-{n or 'shipped'}", env) as proj:
        agents = n or json.loads(proj.compose("config", "--format", "json").stdout)["services"]["kuramoto"][
            "deploy"]["replicas"]
        proj.compose("up", "-d", "--no-build", *(["--scale", f"kuramoto={n}"] if n else []))
        _finished(proj)
        proj.compose("cp", f"recorder:/data/{run_id}", str(tmp_path / "run"))
        containers = hostnames(proj.containers("kuramoto"))

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["state"] == "done" and summary["run_id"] == run_id
    hosts = [a["host"] for a in summary["agents"]]
    assert len(containers) == agents and len(set(hosts)) == agents  # every agent its own container ...
    assert set(hosts) == containers  # ... and those are the service's containers
    assert_complete(tmp_path / "run")
    ours = agent_states(tmp_path / "run" / "run.mcap")
    ref = agent_states(engine_recording(images.runtime, tmp_path / "engine.mcap", f"kuramoto.n={agents}"))
    assert set(ours) == {f"kuramoto/{i}/state" for i in range(1, agents + 1)}
    assert all(len(messages) > 100 for messages in ours.values())
    assert ours == ref  # every field of every state message but its wall-clock stamp, bit for bit


def _rerun_client(url: str, out: Path, idle_s: float = 3.0, cap_s: float = 60.0) -> None:
    """The real Rerun CLI, on this host, as a client of the viewer's gRPC server: it streams what the server
    holds into ``out``; stopped once the file has stopped growing."""
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun, "the rerun CLI (rerun-sdk, gridswarm's 'view' extra) is missing"
    client = subprocess.Popen([rerun, url, "--save", str(out), "--port", str(_free_port())],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        size, still_since, deadline = -1, time.monotonic(), time.monotonic() + cap_s
        while time.monotonic() < deadline:
            time.sleep(0.5)
            now = out.stat().st_size if out.exists() else -1
            if now != size:
                size, still_since = now, time.monotonic()
            elif size > 0 and time.monotonic() - still_since > idle_s:
                break
    finally:
        client.send_signal(signal.SIGINT)
        try:
            client.wait(timeout=10)
        except subprocess.TimeoutExpired:
            client.kill()


def _page(url: str, timeout_s: float = 90) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as reply:
                return reply.read().decode(errors="replace")
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1)


def test_the_viewer_profile_is_reached_from_the_host(images: Images, tmp_path: Path) -> None:
    web, grpc = _free_port(), _free_port()
    env = {"GRIDSWARM_RUN_ID": "ci-viewer", "GRIDSWARM_WEB_PORT": str(web), "GRIDSWARM_GRPC_PORT": str(grpc)}
    with project("gs-ci-viewer", env, ("viewer",)) as proj:
        proj.compose("up", "-d", "--no-build", "viewer")  # before the run, so it sees it from the first step
        page = _page(f"http://127.0.0.1:{web}/")
        assert "Rerun" in page and "<html" in page.lower()
        proj.compose("up", "-d", "--no-build")
        _finished(proj)
        rrd = tmp_path / "client.rrd"
        _rerun_client(f"rerun+http://127.0.0.1:{grpc}/proxy", rrd)
        assert f"http://127.0.0.1:{web}/?url=" in proj.logs("viewer")  # the URL it prints works from the host
    stats = subprocess.run([shutil.which("rerun", path=str(Path(sys.executable).parent)) or "rerun", "rrd",
                            "stats", str(rrd)], capture_output=True, text=True, timeout=60, check=True).stdout
    seen = set(re.findall(r"^/kuramoto/(\d+)/", stats, re.MULTILINE))
    assert seen == {str(i) for i in range(1, 7)}, stats[-2000:]  # the run's six agents reached the client


def test_netem_is_applied_or_the_run_never_starts(images: Images) -> None:
    env = {"GRIDSWARM_RUN_ID": "ci-netem", "NETEM": "delay 20ms", "GRIDSWARM_KURAMOTO_N": "2"}
    with project("gs-ci-netem", env) as proj:
        up = proj.compose("up", "-d", "--no-build", "--scale", "kuramoto=2", check=False)
        if up.returncode == 0:  # a kernel with sch_netem: the router's interface is impaired, the run completes
            (router,) = proj.containers("router")
            assert "delay 20ms" in docker("exec", router, "tc", "qdisc", "show", "dev", "eth0").stdout
            _finished(proj)
        else:  # no sch_netem (this machine): the router stops with the documented code and nothing runs
            assert proj.exit_code("router") == 3, up.stderr
            assert "cannot apply netem 'delay 20ms'" in proj.logs("router")
            (coordinator,) = proj.containers("coordinator")
            assert docker("inspect", "--format", "{{.State.Status}}", coordinator).stdout.strip() == "created"
