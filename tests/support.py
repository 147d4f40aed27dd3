"""Helpers shared by the test folders: paths, the CLI run as a user runs it, and watching a run's processes."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
BENCHMARKS = ROOT / "benchmarks"


def gridswarm(*args: str, timeout: float = 120, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run the CLI as a user would (a subprocess), returning its output."""
    proc = subprocess.run(
        [sys.executable, "-m", "gridswarm", *args], capture_output=True, text=True, timeout=timeout, check=False
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"gridswarm {' '.join(args)} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())


def processes_mentioning(marker: str) -> list[psutil.Process]:
    """Live processes whose command line mentions ``marker`` (e.g. a run's output folder)."""
    found = []
    for p in psutil.process_iter(["cmdline", "status"]):
        try:
            if p.info["status"] != psutil.STATUS_ZOMBIE and any(marker in part for part in p.info["cmdline"] or []):
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


def wait_port(endpoint: str, timeout_s: float = 30) -> None:
    """Until something accepts TCP connections on a Zenoh endpoint (``tcp/…`` or ``tls/…``)."""
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection((host, int(port)), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"nothing listens on {endpoint}")


def start_run(out: Path, scenario: Path, *sets: str) -> subprocess.Popen[str]:
    """`gridswarm run SCENARIO --out OUT --set …` in the background, as a user would start it."""
    args = [sys.executable, "-m", "gridswarm", "run", str(scenario), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_agents(out: Path, n: int, timeout_s: float = 40) -> list[psutil.Process]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        agents = [p for p in processes_mentioning(str(out)) if "agent" in p.cmdline()]
        if len(agents) == n and (out / "logs").exists():
            return agents
        time.sleep(0.1)
    raise AssertionError(f"{n} agent processes did not appear")


def wait_stepping(out: Path, timeout_s: float = 40) -> None:
    log = out / "logs" / "coordinator.log"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and "ready after" in log.read_text():
            return
        time.sleep(0.1)
    raise AssertionError("the run never started stepping")


def assert_recorded_equals_engine(tr: dict[str, Any], engine: Any, killed: str, last_step: int) -> None:
    """A lockstep run with ``killed`` SIGKILLed and restarted: every recorded state equals the engine's, each
    step once. Only one state may be absent, the killed process's ``last_step``: a put goes out link by link,
    and a SIGKILL between its links leaves it with the coordinator (which stepped on with it) and not the
    recorder — the resume then starts from it, with nothing to publish again."""
    ids = sorted(tr, key=lambda a: int(a.split("/")[1]))
    steps = np.arange(engine.shape[0])
    for col, a in enumerate(ids):
        seq = tr[a].seq
        absent = set(steps.tolist()) - set(seq.tolist())
        assert len(seq) == len(set(seq.tolist())) and absent <= ({last_step} if a == killed else set()), (a, absent)
        assert np.array_equal(tr[a].value, engine[seq, col]), a
