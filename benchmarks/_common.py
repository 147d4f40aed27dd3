"""Shared plumbing of the benchmarks: bare Zenoh sessions, child processes, tables.

Nothing here is on a measured path. The bare session config is written out key by key (not taken from
`gridswarm.bus`) so the floor owes nothing to the framework, yet it holds exactly the settings `gridswarm.bus`
uses: peer mode, loopback TCP, multicast scouting and shared memory off, one listening hub that every other
process connects to.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import zenoh

try:
    import psutil
except ModuleNotFoundError:  # not a dependency of gridswarm itself: the test extra brings it
    raise SystemExit("the benchmarks need psutil (CPU and memory sampling): pip install -e '.[test]'") from None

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
        "transport/shared_memory/enabled": False,
        "open/return_conditions/connect_scouted": False,
        "open/return_conditions/declares": False,
        "connect/exit_on_failure": False,  # keep retrying while the hub comes up
    }
    for path, value in settings.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def agent_parser(description: str) -> argparse.ArgumentParser:
    """Options every floor agent takes: its bus, its run, its row of the workload (`Workload.agent_args`)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--hub", required=True)
    ap.add_argument("--run", required=True)
    ap.add_argument("--index", type=int, required=True)
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--dt", type=float, required=True)
    ap.add_argument("--omega", type=float, required=True)
    ap.add_argument("--phase0", type=float, required=True)
    return ap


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


# -- gridswarm runs from a benchmark (shared by benchmarks/peers/run.py and scale.py) ----------------------------------
ROLES = ("agent", "coordinator", "record", "router")  # the `gridswarm` subcommands a launched swarm runs
READY_LINE = "agents ready after"  # the coordinator's log line just before tick 0: stepping starts


class SwarmSampler:
    """Samples every descendant of this process (a launched swarm) from a thread: RSS summed over the live
    processes (peak kept), and CPU summed over all of them, exited ones at their last sample. ``window_cpu_s``
    is the CPU spent between the coordinator's *ready* line and its ``summary.json`` (stepping, then closing
    reports; start-up and process exit excluded), each mark to within one sampling period."""

    def __init__(self, period_s: float = 0.1) -> None:
        self.period_s = period_s
        self.peak_rss = 0
        self.peak_by_pid: dict[int, int] = {}  # each process's own peak RSS
        self.role: dict[int, str] = {}  # pid → what it runs (`gridswarm` subcommand: agent, coordinator, record)
        self.peak_processes = 0
        self._cpu: dict[int, float] = {}
        self._procs: dict[int, psutil.Process] = {}
        self._marks: dict[str, float] = {}
        self._log: Path | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def watch(self, coordinator_log: Path) -> SwarmSampler:
        self._log = coordinator_log
        self._thread.start()
        return self

    def _sample(self) -> None:
        rss = 0
        for child in psutil.Process().children(recursive=True):
            proc = self._procs.setdefault(child.pid, child)  # one Process object per pid keeps cpu_times cheap
            with contextlib.suppress(psutil.Error):
                with proc.oneshot():
                    t = proc.cpu_times()
                    mine = proc.memory_info().rss
                    if child.pid not in self.role:
                        self.role[child.pid] = next((w for w in proc.cmdline() if w in ROLES), "other")
                rss += mine
                self.peak_by_pid[child.pid] = max(self.peak_by_pid.get(child.pid, 0), mine)
                self._cpu[child.pid] = t.user + t.system
        self.peak_rss = max(self.peak_rss, rss)
        self.peak_processes = max(self.peak_processes, len(self._procs))
        log, cpu = self._log, sum(self._cpu.values())
        if log is None:
            return
        if "ready" not in self._marks and log.exists() and READY_LINE in log.read_text(errors="replace"):
            self._marks["ready"] = cpu
        if "ready" in self._marks and "end" not in self._marks and (log.parent.parent / "summary.json").exists():
            self._marks["end"] = cpu

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._sample()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    @property
    def window_cpu_s(self) -> float | None:
        """Swarm CPU (s) of the stepping window; None if the ready line was never seen."""
        if "ready" not in self._marks or "end" not in self._marks:
            return None
        return self._marks["end"] - self._marks["ready"]


def launch_run(path: Path, mode: str, overrides: list[str], timeout_s: float,
               sampler: SwarmSampler | None = None) -> tuple[Any, dict[str, Any], float]:
    """One gridswarm run through `coordinator.launcher` (resolve + launch), as `gridswarm run` does it; returns
    the resolved scenario, its summary and the wall time of the whole launch. Raises `RuntimeError` with the
    coordinator's log tail if the run did not end with every agent done; a passing run leaves no files behind.
    ``sampler`` watches the run's coordinator log while it lasts."""
    from gridswarm.coordinator.launch.launcher import launch, resolve

    # benchmarks measure beyond the machine's budget on purpose (docs/scale.md): no refusal, no stop for lag
    scenario = resolve(path, mode, [*overrides, "launch.over_capacity=run", "timing.max_lag_s=3600"])
    out = Path(tempfile.mkdtemp(prefix="gs-bench-"))
    if sampler is not None:
        sampler.watch(out / "logs" / "coordinator.log")
    t0 = time.perf_counter()
    try:
        summary = launch(scenario, out, timeout_s=timeout_s)
    except Exception as exc:
        log = out / "logs" / "coordinator.log"
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:]) if log.exists() else ""
        raise RuntimeError(f"gridswarm run failed ({exc}); logs kept in {out}\ncoordinator:\n{tail}") from exc
    finally:
        if sampler is not None:
            sampler.stop()
    total = time.perf_counter() - t0
    steps = scenario.run.steps
    bad = [a["id"] for a in summary["agents"] if a["state"] != "done" or a["steps"] != steps]
    if summary["state"] != "done" or bad:
        raise RuntimeError(f"gridswarm run failed: {summary['state']} {summary.get('reason', '')} "
                           f"{bad[:5]}; see {out}")
    shutil.rmtree(out, ignore_errors=True)
    return scenario, summary, total


def run_scenario(path: Path, mode: str, overrides: list[str], timeout_s: float,
                 sample: bool = False) -> dict[str, Any]:
    """`launch_run`'s figures: the coordinator's stepping wall time (``stepping_s``: first tick to the last
    closing report) and, with ``sample``, the swarm's peak RSS and CPU over the stepping window."""
    sampler = SwarmSampler() if sample else None
    scenario, summary, total = launch_run(path, mode, overrides, timeout_s, sampler)
    steps = scenario.run.steps
    report: dict[str, Any] = {
        "steps": steps, "exchange": summary.get("exchange"), "stepping_s": summary["duration_s"],
        "ms_per_step": 1e3 * summary["duration_s"] / steps,
        "total_s": round(total, 2), "processes": len(summary.get("processes", {})),
        "dropped": sum(sum(a["dropped"].values()) for a in summary["agents"]),
        "overruns": sum(a.get("overruns", 0) for a in summary["agents"]),
    }
    if sampler is not None:
        cpu = sampler.window_cpu_s
        report |= {"peak_rss_mb": round(sampler.peak_rss / 2**20, 1),
                   "cpu_ms_per_step": None if cpu is None else round(1e3 * cpu / steps, 3)}
    return report
