"""A swarm never outlives its launcher: SIGTERM and SIGHUP stop it as Ctrl-C does; after SIGKILL of the launcher
every child notices and leaves, and with ``--net real`` the run's namespaces (and their nft tables) go too.

Black-box: the run is `gridswarm run` started as a user starts it, and what is left is read from the system
(processes, the router's port, ``ip netns``) and from the run's own scenario.toml.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import time
import tomllib
from pathlib import Path

import psutil
import pytest
from support import processes_mentioning, start_run, wait_for_agents, wait_stepping

pytestmark = pytest.mark.timeout(150)
LEAVE_S = 5.0  # what the issue allows for the whole swarm to be gone


def _listening(endpoint: str) -> bool:
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=0.5).close()
    except OSError:
        return False
    return True


def _namespaces(word: str) -> list[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=False).stdout
    return [line.split()[0] for line in listed.splitlines() if word in line]


def _described(p: psutil.Process) -> str | None:
    """A process still there, by pid and command line; None if it ended (or became a zombie) meanwhile."""
    try:
        return None if p.status() == psutil.STATUS_ZOMBIE else f"pid {p.pid}: {' '.join(p.cmdline())[:120]}"
    except psutil.Error:
        return None


def _left_after(out: Path, probe: object, timeout_s: float = LEAVE_S) -> list[str]:
    """What of the run is still there ``timeout_s`` after the signal (polled, so a quick exit ends it early)."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = [_described(p) for p in processes_mentioning(str(out))]
        left = [p for p in left if p is not None]
        left += probe()  # type: ignore[operator]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.1)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_the_swarm_leaves_with_its_launcher(tmp_path: Path, kuramoto: Path, sig: signal.Signals) -> None:
    out = tmp_path / "run"
    proc = start_run(out, kuramoto, "run.mode=realtime", "run.duration=60", "kuramoto.n=4", "bus.mode=client")
    wait_for_agents(out, 4)
    wait_stepping(out)
    endpoint = tomllib.loads((out / "scenario.toml").read_text())["bus"]["rendezvous"]
    assert _listening(endpoint)  # the router is up: its port is one of the things that must go
    assert len(processes_mentioning(str(out))) >= 7  # launcher, router, coordinator, recorder, 4 agents
    proc.send_signal(sig)
    left = _left_after(out, lambda: [f"port {endpoint}"] if _listening(endpoint) else [])
    _, err = proc.communicate(timeout=30)
    assert left == [], left
    if sig != signal.SIGKILL:  # a stop the launcher could see: stopped like Ctrl-C, and says by what
        assert proc.returncode == 130 and f"interrupted by {sig.name}; every process stopped" in err, err
    else:
        assert proc.returncode == -signal.SIGKILL


def test_a_killed_launcher_takes_its_real_network_along(tmp_path: Path, kuramoto: Path) -> None:
    from gridswarm.coordinator.net.netns import NetUnavailable, require

    try:
        require()
    except NetUnavailable as exc:
        pytest.skip(str(exc))
    out = tmp_path / "run"
    proc = start_run(out, kuramoto, "run.mode=realtime", "run.duration=60", "kuramoto.n=3", "net.mode=real")
    wait_for_agents(out, 3, timeout_s=90)
    wait_stepping(out, timeout_s=90)
    tag = (out / "net" / "plan.json").read_text().split('"tag": "', 1)[1].split('"', 1)[0]
    assert len(_namespaces(tag)) == 4  # the hub and one per agent
    proc.send_signal(signal.SIGKILL)
    left = _left_after(out, lambda: _namespaces(tag))
    proc.communicate(timeout=30)
    assert left == [], left
    assert not Path(f"/run/gridswarm-net/{tag}.json").exists()
