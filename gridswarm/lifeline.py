"""A launched process never outlives its launcher, however the launcher ends — SIGKILL included.

The launcher starts each child in its own session (so a terminal's Ctrl-C reaches the launcher alone, which then
stops the children in order) and names itself in `LAUNCHER_PID`. A child calls `follow_launcher` first thing: the
kernel then sends it SIGTERM when the launcher dies (``PR_SET_PDEATHSIG``), and SIGTERM stops it like SIGINT — the
coordinator still writes its summary, the recorder finishes its file. A launcher that died before the child got
that far is caught by comparing the parent's pid.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import time
from collections.abc import Iterator, Mapping
from typing import Any, TextIO

__all__ = [
    "LAUNCHER_PID", "STOP_SIGNALS", "follow_launcher", "launched_environ", "outlived", "record_stops", "stopped_by",
    "until_stopped",
]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # Ctrl-C, `kill`, a closed terminal or SSH

# not GRIDSWARM_*: those are scenario settings (gridswarm.config.environ), and this one is no setting
LAUNCHER_PID = "GS_LAUNCHER_PID"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def launched_environ(environ: Mapping[str, str]) -> dict[str, str]:
    """``environ`` for a child of this process that must leave when this process dies."""
    return {**environ, LAUNCHER_PID: str(os.getpid())}


def follow_launcher(environ: Mapping[str, str] | None = None) -> int | None:
    """When started by a launcher (`LAUNCHER_PID` set): SIGTERM on its death, and SIGTERM handled like SIGINT
    unless the program installs its own handler later; stdout and stderr (logs in the run's folder) lose what a
    full disk refuses instead of raising. Returns the launcher's pid (None: no launcher)."""
    environ = os.environ if environ is None else environ
    launcher = environ.get(LAUNCHER_PID, "")
    if environ is os.environ:  # this process's own children follow it, not its launcher
        os.environ.pop(LAUNCHER_PID, None)
    if not launcher.isdigit():
        return None
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, signal.default_int_handler)  # KeyboardInterrupt: the programs' one way out
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != int(launcher):  # it died before the line above: the kernel will not tell us
        os.kill(os.getpid(), signal.SIGTERM)
    sys.stdout, sys.stderr = _LossyLog(sys.stdout), _LossyLog(sys.stderr)  # type: ignore[assignment]
    return int(launcher)


class _LossyLog:
    """A launched child's stdout or stderr (a log file in the run's folder): a line the disk refuses is lost
    and counted — never an exception in the middle of a run because its log's disk is full."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.lost = 0

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError:
            self.lost += 1
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError:
            self.lost += 1

    def __getattr__(self, name: str) -> Any:  # encoding, fileno, isatty …: the stream's own
        return getattr(self._stream, name)


def outlived(launcher: int | None, grace_s: float = 0.0) -> bool:
    """Whether the launcher this process followed is gone (this process was re-parented), waiting up to
    ``grace_s`` for it to go. Why wait: the kernel's SIGTERM comes when the launcher's *thread* that started this
    process ends, and of a killed launcher that can be a moment before its last thread — the parent is then
    still there when the signal is handled."""
    if launcher is None:
        return False
    deadline = time.monotonic() + grace_s
    while os.getppid() == launcher:
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    return True


def record_stops() -> list[int]:
    """From now on SIGINT and SIGTERM only append their number to the returned list (main thread; wait on it with
    `until_stopped`). Why no Event: an ``Event.set()`` in a handler deadlocks when the signal lands while this
    same thread holds that Event's lock inside its own ``wait`` — a router once outlived its launcher so."""
    stops: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stops.append(signum))
    return stops


def until_stopped(stops: list[int], poll_s: float = 0.2) -> None:
    """Sleep until `record_stops`' list has a signal."""
    while not stops:
        time.sleep(poll_s)


@contextlib.contextmanager
def stopped_by() -> Iterator[list[str]]:
    """The launcher's side (main thread): each of `STOP_SIGNALS` ends the block as Ctrl-C does, by raising
    KeyboardInterrupt — once: a second signal, while the children are being stopped, is only noted, so it cannot
    cut that short and orphan them. Yields the names of the signals that came, in order."""
    got: list[str] = []

    def interrupt(signum: int, _frame: object) -> None:
        got.append(signal.Signals(signum).name)
        if len(got) == 1:
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, interrupt) for sig in STOP_SIGNALS}
    try:
        yield got
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
