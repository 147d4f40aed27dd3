"""Agents lost mid-run: detected by the coordinator through liveliness, and handled by the scenario's policy."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import psutil
import pytest
from mcap.reader import make_reader
from support import processes_mentioning, summary
from support import start_run as _run
from support import wait_for_agents as _wait_for_agents
from support import wait_stepping as _stepping

pytestmark = pytest.mark.timeout(120)


def _victim(agents: list[psutil.Process], agent: str) -> psutil.Process:
    return next(p for p in agents if agent in p.cmdline())


@pytest.mark.parametrize(("mode", "exchange"), [("lockstep", "board"), ("lockstep", "mesh"), ("realtime", "auto")])
def test_sigkill_with_continue_finishes_without_the_lost_agent(
    tmp_path: Path, kuramoto: Path, mode: str, exchange: str
) -> None:
    """On the mesh the victim may die having sent its last state to some receivers only: the coordinator then
    re-sends the tick with the lost list, and the ones waiting for that state go on without it."""
    out = tmp_path / "run"
    duration = 20 if mode == "lockstep" else 8  # lockstep runs faster than real time: give the kill time to land
    proc = _run(out, kuramoto, f"run.mode={mode}", f"run.duration={duration}", "kuramoto.n=4",
                "faults.on_agent_lost=continue", "faults.stale_after_s=0.2", f"launch.exchange={exchange}")
    victim = _victim(_wait_for_agents(out, 4), "kuramoto/3")
    _stepping(out)
    time.sleep(0.5)
    killed_ns = time.time_ns()
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 0, err
    s = summary(out)
    (lost,) = s["lost"]
    assert lost["id"] == "kuramoto/3"
    latency_ms = (lost["detected_ns"] - killed_ns) / 1e6
    assert 0 <= latency_ms < 50, latency_ms  # a killed process's token is withdrawn at once
    assert lost["step"] > 0  # dated by the step the run was at, in real time too
    states = {a["id"]: (a["state"], a["steps"]) for a in s["agents"]}
    assert states["kuramoto/3"] == ("lost", 0)
    steps = duration * 100
    assert all(states[a] == ("done", steps) for a in ("kuramoto/1", "kuramoto/2", "kuramoto/4"))
    row = next(a for a in s["agents"] if a["id"] == "kuramoto/3")
    with (out / "run.mcap").open("rb") as f:  # the official reader: what the recording holds from the victim
        on_record = sum(1 for _, channel, _ in make_reader(f).iter_messages()
                        if "/kuramoto/3/" in channel.topic and "#" not in channel.topic)
    assert row["pid"] == victim.pid and row["published_from"] == "recording"
    assert row["published"] == on_record > 0, (row, on_record)
    assert processes_mentioning(str(out)) == []


def test_a_frozen_agent_is_detected_within_its_lease(tmp_path: Path, kuramoto: Path) -> None:
    """SIGSTOP: no token is withdrawn, so only the 1 s Zenoh lease can tell — detected within 1.5 s."""
    out = tmp_path / "run"
    proc = _run(out, kuramoto, "run.mode=realtime", "run.duration=6", "kuramoto.n=3", "bus.lease_ms=1000",
                "faults.on_agent_lost=continue", "faults.stale_after_s=0.2")
    victim = _victim(_wait_for_agents(out, 3), "kuramoto/2")
    _stepping(out)
    time.sleep(1.0)
    stopped_ns = time.time_ns()
    victim.send_signal(signal.SIGSTOP)
    try:
        _, err = proc.communicate(timeout=90)
    finally:
        if victim.is_running():
            victim.send_signal(signal.SIGCONT)
    assert proc.returncode == 0, err
    (lost,) = summary(out)["lost"]
    assert lost["id"] == "kuramoto/2"
    assert 0 < (lost["detected_ns"] - stopped_ns) / 1e9 < 1.5
    assert processes_mentioning(str(out)) == []


def test_abort_policy_names_the_lost_agent(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    proc = _run(out, kuramoto, "run.mode=realtime", "run.duration=30", "kuramoto.n=3")
    victim = _victim(_wait_for_agents(out, 3), "kuramoto/1")
    _stepping(out)
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "kuramoto/1 exited with code -9" in err
    assert processes_mentioning(str(out)) == []
