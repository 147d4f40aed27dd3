"""The launcher's children: how one is started, signalled, waited for and described when it fails.

Shared by the launcher, the fault injector and the attack hook, which all own processes of a run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from gridswarm.errors import ProcessFailedError, RunAborted

TAIL_LINES = 25


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]
    args: tuple[str, ...] = ()  # its gridswarm command line: a respawn runs it again

    def tail(self) -> str:
        self.log.flush()
        lines = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(lines[-TAIL_LINES:])


def gridswarm_command(*args: str) -> list[str]:
    """A ``gridswarm`` command line run by this Python (the children find the same install)."""
    return [sys.executable, "-m", "gridswarm", *args]


def wait_file(child: Child, path: Path, timeout_s: float) -> None:
    """Until ``child`` has written ``path`` (it is ready)."""
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if child.proc.poll() is not None:
            raise ProcessFailedError(child.name, child.proc.returncode, child.tail())
        if time.monotonic() > deadline:
            raise RunAborted(f"{child.name} was not ready within {timeout_s:g} s")
        time.sleep(0.05)


def wait_listening(
    child: Child, endpoint: str, timeout_s: float, probe: Callable[[str], None] | None = None
) -> None:
    """Until ``tcp/host:port`` accepts connections (the router is up); ``probe`` connects elsewhere (a netns)."""
    host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if child.proc.poll() is not None:
            raise ProcessFailedError(child.name, child.proc.returncode, child.tail())
        try:
            if probe is not None:
                probe(endpoint)
            else:
                socket.create_connection((host.strip("[]"), int(port)), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RunAborted(f"{child.name} did not listen on {endpoint} within {timeout_s:g} s")


def signal_group(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)


def wait_all(children: list[Child], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
