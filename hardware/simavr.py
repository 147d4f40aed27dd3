"""The firmware in simavr: start the harness, find its pseudo-terminal, stop it, read its LED pin trace.

    with SimBoard(trace=path) as board:   # builds firmware and harness if needed
        serial.Serial(board.pty, 115200)  # the board's UART0

The harness (``hardware/sim/tcl_leds_sim.c``) prints ``pty <path>`` when the UART is on a pseudo-terminal and
``end <cycles> <sim_s>`` on exit; its trace holds ``<t_ns> <led> <level>`` per pin change, in simulated time
since reset. Each board has its own pty, so several may run at once.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridswarm.errors import GridswarmError
from gridswarm.hardware.build import Artifacts, build

START_TIMEOUT_S = 20.0


class SimavrError(GridswarmError):
    pass


class SimBoard:
    """One simulated Uno. ``duration`` (s of simulated time) ends it by itself; ``fast`` lets simulated time run
    ahead of the wall clock (no serial partner can keep up then; use it for pin traces)."""

    def __init__(
        self, trace: Path | None = None, duration: float | None = None, fast: bool = False,
        artifacts: Artifacts | None = None,
    ) -> None:
        self.trace = trace
        self.duration = duration
        self.fast = fast
        self.artifacts = artifacts
        self.pty = ""
        self.sim_s: float | None = None  # simulated seconds, once it has ended
        self.proc: subprocess.Popen[str] | None = None
        self._lines: list[str] = []
        self._pty_seen = threading.Event()

    def __enter__(self) -> SimBoard:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        art = self.artifacts or build()
        cmd = [str(art.harness), str(art.elf)]
        if self.trace is not None:
            cmd += ["-t", str(self.trace)]
        if self.duration is not None:
            cmd += ["-d", repr(float(self.duration))]
        if self.fast:
            cmd.append("-f")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        threading.Thread(target=self._pump, daemon=True).start()
        if not self._pty_seen.wait(START_TIMEOUT_S):
            self.stop()
            raise SimavrError(f"simavr printed no pty within {START_TIMEOUT_S:g} s:\n" + "\n".join(self._lines[-10:]))

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.append(line.rstrip())
            if line.startswith("pty "):
                self.pty = line.split(maxsplit=1)[1].strip()
                self._pty_seen.set()
            elif line.startswith("end "):
                self.sim_s = float(line.split()[2])
        self._pty_seen.set()  # ended without a pty: start() reports the output

    def wait(self, timeout_s: float) -> float:
        """Until a ``duration`` run ends; returns its simulated seconds."""
        assert self.proc is not None
        code = self.proc.wait(timeout_s)
        if code != 0:
            raise SimavrError(f"simavr exited with {code}:\n" + "\n".join(self._lines[-10:]))
        self._done_reading()
        return self.sim_s or 0.0

    def _done_reading(self, timeout_s: float = 2.0) -> None:
        """The pump thread has seen the harness's last line (its ``end``) once stdout closes."""
        deadline = time.monotonic() + timeout_s
        while self.sim_s is None and time.monotonic() < deadline:
            time.sleep(0.01)

    def stop(self) -> None:
        """SIGTERM (the harness flushes its trace), SIGKILL if it lingers."""
        if self.proc is None or self.proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5.0)


@dataclass(frozen=True)
class PinTrace:
    """Level changes of one LED pin: ``t`` (s of simulated time since reset) and ``level`` (0/1) after it."""

    t: np.ndarray
    level: np.ndarray

    def rising(self, t0: float = 0.0, t1: float = np.inf) -> np.ndarray:
        """Times of 0 → 1 edges inside [t0, t1)."""
        prev = np.concatenate([[0], self.level[:-1]])
        edges = self.t[(self.level == 1) & (prev == 0)]
        return edges[(edges >= t0) & (edges < t1)]

    def frequency(self, t0: float = 0.0, t1: float = np.inf) -> float:
        """Hz: rising edges per second inside [t0, t1) (NaN with fewer than two)."""
        edges = self.rising(t0, t1)
        return float((len(edges) - 1) / (edges[-1] - edges[0])) if len(edges) > 1 else float("nan")

    def duty(self, t0: float, t1: float, samples: int = 20_001) -> float:
        """Fraction of [t0, t1) the pin is high."""
        return float(self.level_at(np.linspace(t0, t1, samples)).mean())

    def level_at(self, t: np.ndarray) -> np.ndarray:
        """The pin's level at each time (0 before the first change)."""
        i = np.searchsorted(self.t, t, side="right") - 1
        return np.where(i >= 0, self.level[np.maximum(i, 0)], 0)


def read_trace(path: Path, n_led: int = 4) -> list[PinTrace]:
    """The harness's trace file, one `PinTrace` per LED."""
    rows = np.loadtxt(path, dtype=np.int64, ndmin=2)
    if rows.size == 0:
        rows = np.zeros((0, 3), dtype=np.int64)
    out = []
    for i in range(n_led):
        mine = rows[rows[:, 1] == i]
        out.append(PinTrace(t=mine[:, 0] / 1e9, level=mine[:, 2].astype(np.int8)))
    return out


def phase_lead(ref: PinTrace, other: PinTrace, t0: float, t1: float) -> float:
    """How far ``other`` runs ahead of ``ref`` in [t0, t1), rad in [0, 2π): each rising edge of ``other`` against
    the nearest one of ``ref``, as 2π f Δt at their common frequency, averaged on the circle."""
    a, b = ref.rising(t0, t1), other.rising(t0, t1)
    if len(a) < 2 or len(b) < 1:
        return float("nan")
    f = (len(a) - 1) / (a[-1] - a[0])
    idx = np.searchsorted(a, b)
    before, after = a[np.clip(idx - 1, 0, len(a) - 1)], a[np.clip(idx, 0, len(a) - 1)]
    nearest = np.where(np.abs(after - b) < np.abs(before - b), after, before)
    lead = 2 * np.pi * f * (nearest - b)
    return float(np.mod(np.angle(np.exp(1j * lead).mean()), 2 * np.pi))
