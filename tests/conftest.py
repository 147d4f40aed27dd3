"""Shared fixtures: every integration test runs real Zenoh sessions in separate OS processes."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest

# A test run started in the background by a non-interactive shell inherits SIGINT *ignored*, and so would every
# process the tests start — the tests that stop a swarm with SIGINT would then wait for nothing. A handler (not
# an ignore) is reset to the default on exec, so children get the default disposition back.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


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


@pytest.fixture
def kuramoto() -> Path:
    return SCENARIOS / "kuramoto.toml"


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
