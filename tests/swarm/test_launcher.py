"""The launcher: SIGINT stops every process gracefully, none is left behind; a dying agent fails the run and
shows its stderr; client mode through `gridswarm router` runs the same scenario."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from support import gridswarm, processes_mentioning, start_run, summary, wait_for_agents, wait_stepping

from gridswarm.coordinator.record.reader import is_complete, iter_messages

pytestmark = pytest.mark.timeout(120)


def test_sigint_stops_everything_and_leaves_a_complete_recording(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    proc = start_run(out, kuramoto, "run.mode=realtime", "run.duration=60", "kuramoto.n=4")
    wait_for_agents(out, 4)
    wait_stepping(out)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert processes_mentioning(str(out)) == []
    s = summary(out)
    assert s["state"] == "interrupted"
    assert is_complete(out / "run.mcap")
    assert sum(1 for m in iter_messages(out / "run.mcap") if m.topic.endswith("/state")) > 4 * 20


def test_an_agent_that_dies_fails_the_run_with_its_stderr(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    proc = start_run(out, kuramoto, "run.mode=realtime", "run.duration=60", "kuramoto.n=4")
    agents = wait_for_agents(out, 4)
    wait_stepping(out)
    victim = next(p for p in agents if "kuramoto/3" in p.cmdline())
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "kuramoto/3 exited with code -9" in err
    assert processes_mentioning(str(out)) == []


def test_a_crashing_agent_shows_its_traceback(tmp_path: Path, kuramoto: Path) -> None:
    """An agent whose state turns non-finite raises; the launcher prints the tail of its stderr."""
    out = tmp_path / "run"
    proc = gridswarm("run", str(kuramoto), "--out", str(out), "--set", "refs.K=1e308", "--set", "kuramoto.n=3",
                     check=False)
    assert proc.returncode == 1
    assert "exited with code 1" in proc.stderr and "non-finite" in proc.stderr
    assert processes_mentioning(str(out)) == []


def test_client_mode_through_the_router(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    gridswarm("run", str(kuramoto), "--out", str(out), "--set", "bus.mode=client", "--set", "run.duration=0.5")
    s = summary(out)
    assert s["state"] == "done" and "router" in s["processes"]
    assert all(a["steps"] == 50 for a in s["agents"])
    assert "listening on" in (out / "logs" / "router.log").read_text()


def test_coordinator_names_the_agents_that_never_came(tmp_path: Path, kuramoto: Path) -> None:
    proc = gridswarm("coordinator", "--scenario", str(kuramoto), "--set", "timing.join_timeout_s=1",
                     "--set", "record.enabled=false", "--set", "bus.rendezvous='tcp/127.0.0.1:0'", check=False)
    assert proc.returncode == 1
    assert "8 missing after 1 s" in proc.stderr and "kuramoto/1" in proc.stderr and "kuramoto/8" in proc.stderr
