"""Shared plumbing of the benchmarks: bare Zenoh sessions, child processes, tables.

Nothing here is on a measured path. The bare session config is written out key by key (not taken from
`gridswarm.bus`) so the floor owes nothing to the framework, yet it holds exactly the settings `gridswarm.bus`
uses: peer mode, loopback TCP, multicast scouting off, one listening hub that every other process connects to.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import psutil
import zenoh

HERE = Path(__file__).resolve().parent


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A loopback TCP endpoint whose port is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"


def bare_config(hub: str, listening: bool) -> zenoh.Config:
    """Peer-mode config: the hub listens on ``hub``; everyone else listens on an ephemeral port and connects."""
    conf = zenoh.Config()
    settings: dict[str, Any] = {
        "mode": "peer",
        "listen/endpoints": [hub] if listening else ["tcp/127.0.0.1:0"],
        "connect/endpoints": [] if listening else [hub],
        "scouting/multicast/enabled": False,
        "open/return_conditions/connect_scouted": False,
        "open/return_conditions/declares": False,
        "connect/exit_on_failure": False,  # keep retrying while the hub comes up
    }
    for path, value in settings.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def machine() -> dict[str, Any]:
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "eclipse-zenoh": importlib.metadata.version("eclipse-zenoh"),
        "platform": platform.platform(),
    }


def busy() -> float:
    """System-wide CPU use in % over the next second. Taken before a measurement it is other people's load,
    which on a shared machine skews every figure, so the reports carry it (load averages lag by minutes)."""
    return psutil.cpu_percent(interval=1.0)


def spawn(script: str, args: Sequence[str], stdin: bool = False) -> subprocess.Popen[str]:
    """Start ``python benchmarks/<script> args…`` in its own process group; stdout is a pipe of JSON lines."""
    return subprocess.Popen(
        [sys.executable, str(HERE / script), *args],
        stdout=subprocess.PIPE,
        stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )


def read_json_line(stream: IO[str] | None, what: str) -> dict[str, Any]:
    """The next JSON line a child writes (its report); fails with a clear message if it died instead."""
    assert stream is not None
    line = stream.readline()
    if not line:
        raise RuntimeError(f"{what} exited without a report (see its stderr above)")
    return json.loads(line)


@contextlib.contextmanager
def children() -> Iterator[list[subprocess.Popen[str]]]:
    """Processes started into the yielded list are stopped (SIGINT, then SIGKILL) however the block ends."""
    procs: list[subprocess.Popen[str]] = []
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 5.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain right-aligned text table."""
    cells = [[str(h) for h in headers], *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


class Roll:
    """Who has declared a liveliness token under ``prefix`` (the bare floor's join handshake, outside timing)."""

    def __init__(self, session: zenoh.Session, prefix: str) -> None:
        self.present: set[str] = set()
        self._cond = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(f"{prefix}/*", self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        who = str(sample.key_expr).rsplit("/", 1)[1]
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.present.add(who)
            else:
                self.present.discard(who)
            self._cond.notify_all()

    def wait(self, expected: set[str], timeout_s: float) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: expected <= self.present, timeout_s):
                raise TimeoutError(f"missing after {timeout_s:g} s: {sorted(expected - self.present)}")

    def close(self) -> None:
        self._sub.undeclare()
