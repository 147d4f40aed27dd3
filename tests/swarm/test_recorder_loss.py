"""The recorder killed mid-run (SIGKILL): under ``continue`` the run goes on to its end without recording, under
``abort`` the coordinator stops it naming the recorder and the step — and either way ``summary.json`` is whole,
with every agent's closing counts and the recorder marked lost.

Black-box: `gridswarm run` as a user starts it, the recorder found and killed by its command line, the summary
read as plain JSON.
"""

from __future__ import annotations

import json
import re
import signal
import time
from pathlib import Path

import pytest
from support import processes_mentioning, start_run, wait_for_agents, wait_stepping

pytestmark = pytest.mark.timeout(150)
N = 4


def _kill_recorder(out: Path) -> None:
    (recorder,) = [p for p in processes_mentioning(str(out)) if "record" in p.cmdline()]
    recorder.send_signal(signal.SIGKILL)


@pytest.mark.parametrize("policy", ["continue", "abort"])
def test_a_killed_recorder_leaves_a_complete_summary(tmp_path: Path, kuramoto: Path, policy: str) -> None:
    out = tmp_path / "run"
    duration = 8 if policy == "continue" else 60
    proc = start_run(out, kuramoto, "run.mode=realtime", f"run.duration={duration}", f"kuramoto.n={N}",
                     f"faults.on_agent_lost={policy}")
    wait_for_agents(out, N)
    wait_stepping(out)
    time.sleep(1.5)  # well into the run
    _kill_recorder(out)
    _, err = proc.communicate(timeout=90)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recorder"]["state"] == "lost" and summary["recorder"]["exit_code"] == -signal.SIGKILL
    if policy == "continue":
        assert proc.returncode == 0, err
        assert "recorder exited with code -9; the run continues without recording" in err, err
        assert summary["state"] == "done", summary["reason"]
        assert all(a["state"] == "done" and a["steps"] == summary["steps"] for a in summary["agents"])
    else:
        assert proc.returncode == 1 and "recorder exited with code -9" in err, err
        assert summary["state"] == "failed", summary
        found = re.fullmatch(r"run aborted: recorder/0 lost at step (\d+)", summary["reason"])
        assert found is not None and 50 < int(found.group(1)) < summary["steps"], summary["reason"]
        assert all(a["state"] == "failed" for a in summary["agents"]), summary["agents"]
    for a in summary["agents"]:  # every agent's own counts, from its closing report
        assert a["pid"] is not None and a["published"] > 50 and a["received"] > 0, a
        assert "published_from" not in a
    assert processes_mentioning(str(out)) == []
