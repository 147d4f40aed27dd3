"""faults.on_agent_lost = "restart": a SIGKILLed agent's process is respawned, rejoins and resumes from its
checkpoint — in lockstep exactly where it was (the run still equals the engine, bit for bit), in real time at the
wall step it comes back at (the steps in between are lost, and the summary says how many)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from support import assert_recorded_equals_engine, processes_mentioning, summary
from support import start_run as _start
from support import wait_for_agents as _wait_for_agents
from support import wait_stepping as _stepping

from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.launch.launcher import resolve
from gridswarm.coordinator.record.reader import trajectories

pytestmark = pytest.mark.timeout(150)

RESTART = ["kuramoto.n=4", "faults.on_agent_lost=restart"]


def _kill_mid_run(out: Path, kuramoto: Path, victim: str, after_s: float, *sets: str) -> tuple[int, int]:
    """Run, SIGKILL ``victim``'s process ``after_s`` into stepping; returns (its pid, the launcher's exit code)."""
    proc = _start(out, kuramoto, *RESTART, *sets)
    process = next(p for p in _wait_for_agents(out, 4) if victim in p.cmdline())
    _stepping(out)
    time.sleep(after_s)
    process.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert processes_mentioning(str(out)) == []
    return process.pid, proc.returncode


def _seqs(out: Path) -> dict[str, np.ndarray]:
    return {a: tr.seq for a, tr in trajectories(out / "run.mcap", "kuramoto.state", "phase").items()}


def test_a_lockstep_restart_still_equals_the_engine(tmp_path: Path, kuramoto: Path) -> None:
    """On the mesh, where the resume itself must carry the neighbours' values of steps k−1 and k (on the board,
    the default, the ticks carry them: test_scheduled_faults kills an agent there)."""
    out = tmp_path / "run"
    pid, _ = _kill_mid_run(out, kuramoto, "kuramoto/3", 0.5, "run.duration=8", "launch.exchange=mesh",
                           "faults.checkpoint_every=1")
    s = summary(out)
    assert s["state"] == "done" and s["exchange"] == "mesh" and s["lost"] == []
    (restart,) = s["restarts"]
    assert restart["id"] == "kuramoto/3" and 0 < restart["resumed_at_step"] < 800
    # the checkpoint was of the step before the barrier's, or of that very step (lost between the two puts)
    assert restart["resumed_at_step"] - restart["checkpoint_step"] in (0, 1) and restart["stale_steps"] == 0
    assert 0 < restart["gap_s"] < 30
    (respawn,) = s["faults"]["respawns"]
    assert respawn["process"] == "kuramoto/3" and respawn["exit_code"] == -signal.SIGKILL
    agents = {a["id"]: a for a in s["agents"]}
    assert agents["kuramoto/3"]["pid"] == respawn["pid"] != pid
    assert all(a["state"] == "done" and a["steps"] == 800 for a in agents.values())

    tr = trajectories(out / "run.mcap", "kuramoto.state", "phase")
    _, engine = simulate(resolve(out / "scenario.toml", "engine", []))
    # every step of every agent, the restarted one's too
    assert_recorded_equals_engine(tr, engine, killed="kuramoto/3", last_step=restart["last_step"])


def test_a_realtime_restart_rejoins_at_the_wall_step(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    # long enough for the restart (seconds, on a loaded machine) to land before the end
    _kill_mid_run(out, kuramoto, "kuramoto/2", 1.0, "run.mode=realtime", "run.duration=10", "faults.stale_after_s=0.2")
    s = summary(out)
    assert s["state"] == "done" and s["lost"] == []
    (restart,) = s["restarts"]
    assert restart["id"] == "kuramoto/2"
    last, first = restart["last_step"], restart["resumed_at_step"]
    # the process was away for gap_s of wall time: at least that many steps' worth were never computed
    assert 0.3 < restart["gap_s"] < 30 and first - 1 - last == restart["missed_steps"] > 0
    assert restart["missed_steps"] * 0.01 > restart["gap_s"] - 0.3
    agents = {a["id"]: a for a in s["agents"]}
    assert agents["kuramoto/2"]["state"] == "done" and agents["kuramoto/2"]["steps"] == 1000
    assert agents["kuramoto/2"]["published"] > 2 * (1000 - first)  # its states and checkpoints since the resume
    seqs = _seqs(out)
    missing = set(range(1001)) - set(seqs["kuramoto/2"].tolist())
    # exactly the gap is missing, give or take the state the kill cut off: a put goes out link by link, so the
    # last state before SIGKILL may have reached the recorder and not the coordinator (last + 1 recorded), or the
    # coordinator and not the recorder (last missing too)
    assert missing in (set(range(last + 1, first)), set(range(last + 2, first)), set(range(last, first))), missing
    assert all(np.array_equal(seqs[a], np.arange(1001)) for a in ("kuramoto/1", "kuramoto/3", "kuramoto/4"))
