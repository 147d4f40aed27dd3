"""A router restarted mid-run (client mode, real time): clients reconnect, the run completes, and the outage is
measured — per participant in summary.json, and as the messages the recorder never got."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import processes_mentioning, summary
from support import start_run as _start
from support import wait_stepping as _stepping

pytestmark = pytest.mark.timeout(120)


def test_the_run_survives_a_router_restart(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    proc = _start(out, kuramoto, "run.mode=realtime", "bus.mode=client", "kuramoto.n=3", "run.duration=8",
                  "faults.on_agent_lost=continue", "timing.end_timeout_s=3")
    _stepping(out)
    time.sleep(1.0)
    (router,) = [p for p in processes_mentioning(str(out)) if "router" in p.cmdline()]
    router.send_signal(signal.SIGKILL)
    time.sleep(1.0)
    command = [sys.executable, "-m", "gridswarm", "router", "--scenario", str(out / "scenario.toml")]
    again = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _, err = proc.communicate(timeout=90)
    finally:
        again.send_signal(signal.SIGINT)
        again.wait(timeout=20)
    assert proc.returncode == 0, err
    s = summary(out)
    assert s["state"] == "done" and s["lost"] == []
    assert all(a["state"] == "done" and a["steps"] == 800 for a in s["agents"])
    back = {o["id"]: o["gap_s"] for o in s["outages"]}
    assert {"kuramoto/1", "kuramoto/2", "kuramoto/3", "recorder/0"} <= set(back), s["outages"]
    assert all(0.5 < gap < 30 for gap in back.values()), back  # at least the second the router was down
    assert sum(s["recorder"]["missing"].values()) > 0  # what was published into the outage is gone, and said so
