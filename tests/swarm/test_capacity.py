"""A swarm too large for the machine is refused up front, or — run anyway — ends within a minute with one line
and a summary: the CLI as a user runs it, read through its stderr and summary.json only."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from support import SCENARIOS, gridswarm, processes_mentioning, summary

pytestmark = pytest.mark.timeout(120)
KURAMOTO = str(SCENARIOS / "kuramoto.toml")


def _error_line(stderr: str) -> str:
    (line,) = [ln for ln in stderr.splitlines() if ln.strip()]  # one line, no traceback
    return line


@pytest.mark.parametrize(("mode", "n", "why"), [
    ("lockstep", 200, "to join on"),  # one process each: the join alone would outlast timing.join_timeout_s
    ("realtime", 64, "deliveries/s"),  # the mesh's messages are more than the cores deliver on time
])
def test_a_swarm_too_large_is_refused_up_front_with_the_shard_host_hint(
    tmp_path: Path, mode: str, n: int, why: str
) -> None:
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = gridswarm("run", KURAMOTO, "--mode", mode, "--set", f"kuramoto.n={n}", "--out", str(out), check=False)
    assert time.monotonic() - t0 < 60
    assert proc.returncode == 2, proc.stderr
    line = _error_line(proc.stderr)
    assert line.startswith("error: this machine cannot carry the swarm:") and why in line, line
    assert "launch.agents_per_process=" in line and "launch.over_capacity=run" in line, line
    refused = summary(out)
    assert refused["state"] == "refused" and refused["reason"] in line
    assert refused["capacity"]["agents"] == n and refused["capacity"]["processes"] == n
    assert not (out / "logs").exists() and processes_mentioning(str(out)) == []  # nothing was started
    # the refused folder takes the next run without --force, and the hint's shard hosts carry the same N
    hint = line.split("(--set ")[1].split(" --set ")[0]
    ok = gridswarm("run", KURAMOTO, "--mode", mode, "--set", f"kuramoto.n={n}", "--set", "run.duration=0.5",
                   "--set", hint, "--set", "launch.batch=true", "--out", str(out), timeout=90)
    assert summary(out)["state"] == "done", ok.stderr


def test_a_realtime_swarm_run_anyway_is_stopped_when_it_falls_behind(tmp_path: Path) -> None:
    """32 one-process agents every 10 ms are far more than two cores deliver: the coordinator stops the run once
    an agent is `timing.max_lag_s` behind its schedule, and the summary says why and what each agent did."""
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = gridswarm("run", KURAMOTO, "--mode", "realtime", "--set", "kuramoto.n=32", "--set", "run.duration=60",
                     "--set", "launch.over_capacity=run", "--set", "timing.max_lag_s=2", "--out", str(out),
                     check=False, timeout=90)
    took = time.monotonic() - t0
    assert proc.returncode == 1, proc.stderr
    assert took < 60, f"took {took:.0f} s"
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith(("warning:", "error:"))]
    assert lines[0].startswith("warning: this machine cannot carry the swarm") and len(lines) == 2, proc.stderr
    assert lines[1].startswith("error: run aborted: real time fell behind:") and "shard hosts" in lines[1], lines
    # said live, before the stop: the coordinator's coord.pace, once a second, printed by the launcher
    said = proc.stderr.splitlines()
    slipping = [i for i, ln in enumerate(said) if ln.startswith("real time is slipping: ")]
    assert slipping and slipping[0] < said.index(lines[1]), proc.stderr
    assert " of 32 agents publish more than a step late" in said[slipping[0]], said[slipping[0]]
    with (out / "run.mcap").open("rb") as f:  # and recorded, for whoever replays the run
        topics = [c.topic for _, c, _ in make_reader(f).iter_messages()]
    assert sum(t.endswith("/coord/pace") for t in topics) >= 1
    result = summary(out)
    assert result["state"] == "failed" and result["reason"].startswith("real time fell behind")
    assert len(result["agents"]) == 32 and sum(a["steps"] > 0 for a in result["agents"]) > 0
    assert 1 < result["duration_s"] < took  # the wall time it ran, not 0
    # and the terminal shows the table a finished run ends with: what each agent did before the stop
    assert "kuramoto/1 " in proc.stdout and "real time did not keep up" in proc.stdout, proc.stdout
    assert processes_mentioning(str(out)) == []


def test_a_join_that_fails_ends_with_a_summary_naming_who_is_missing(tmp_path: Path) -> None:
    """kuramoto/4 comes from a bridge configured for another run, so it never joins this one: the coordinator gives
    up after timing.join_timeout_s, aborts the waiting agents and writes the summary; the launcher reports the
    coordinator's reason, not an agent."""
    out = tmp_path / "run"
    astray = '[{ids = ["kuramoto/4"], command = ["agent", "--set", "run.name=another-run"]}]'
    proc = gridswarm("run", KURAMOTO, "--set", "kuramoto.n=4", "--set", "timing.join_timeout_s=3",
                     "--set", f"launch.bridges={astray}", "--out", str(out), check=False, timeout=90)
    assert proc.returncode == 1, proc.stderr
    line = _error_line(proc.stderr)
    assert line.startswith("error: run aborted: coord/0 waiting for participants:") and "missing" in line, line
    result = summary(out)
    assert result["state"] == "failed" and "missing after 3 s" in result["reason"]
    missing = result["reason"].split(": ")[-1].split(", ")
    assert missing == ["kuramoto/4"], result["reason"]  # the others joined within the 3 s
    assert processes_mentioning(str(out)) == []
