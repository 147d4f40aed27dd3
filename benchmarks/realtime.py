"""Real-time late steps: gridswarm against a bare-Zenoh floor at the same N and dt, side by side in one run.

All-to-all Kuramoto (scenarios/kuramoto.toml), one OS process per agent, step k due at epoch + k·dt on the wall
clock. A step is *late* when its work ends after the next step is due — `RealtimeClock.done`'s overrun: after
step k's work (inputs, model, publish), ``time.time() > epoch + (k+1)·dt``. Every agent counts its late steps out
of its steps+1 ticks (k = 0…steps); a run's late fraction is the mean over its agents, with the worst agent.

* drained floor — `_rt_floor_agent.py --variant drained`: plain zenoh-python peer sessions (loopback TCP,
  scouting off, one listening hub: this process), a subscriber on every agent's key into a Zenoh ring channel
  drained once per step (newest wins), a publisher (reliable, CongestionControl.DROP, express), one msgpack
  tuple per step, the model's own `rk4_step`;
* callback floor — the same with a Python callback per message writing into the array the step reads;
* gridswarm — `coordinator.launcher.resolve` + `launch` run the scenario in real time
  (``run.mode=realtime``, ``kuramoto.n=N``, ``run.dt``, ``run.duration``, ``record.enabled=false``); the late
  counts are the agents' ``overruns`` from their closing reports in ``summary.json``. A run that does not end
  with every agent's report is shown as failed.

Both floors start on a barrier (alive, then ready liveliness tokens; then a start token carrying an epoch
0.5 s ahead, as gridswarm's coordinator announces its own), so every agent starts stepping at the same wall time
after every session is connected. Runs are interleaved per (dt, N): drained, callback, gridswarm. Keep-up N: the
largest N whose mean late fraction is ≤ 1 %. Where a side falls behind, its CPU per agent-step says whether it
does more work or the same work later: both sides report each process's CPU seconds from its first step on.
"""

from __future__ import annotations

import json
import os
import secrets
import statistics
import subprocess
import time
from typing import Any

import zenoh
from _common import (
    HERE,
    Roll,
    bare_config,
    busy,
    children,
    free_endpoint,
    launch_run,
    machine,
    read_json_line,
    spawn,
    table,
)
from lockstep import Workload

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.report.summary_table import cpu_share

SCENARIO = HERE.parent / "scenarios" / "kuramoto.toml"
SIZES = [4, 8, 16, 32]
DTS_MS = [10.0, 50.0]
DURATION_S = 6.0
QUICK = {"sizes": [4, 8], "dts_ms": [50.0], "duration_s": 3.0}
KEEP_UP = 0.01  # late fraction, at most
LEAD_S = 0.5  # the start epoch is this far ahead of the barrier, as gridswarm's coordinator announces its own
TIMEOUT_S = 120.0
SIDES = ("drained", "callback", "gridswarm")


def overrides(n: int, dt: float, duration: float) -> list[str]:
    return [f"kuramoto.n={n}", "kuramoto.graph=all", f"run.dt={dt!r}", f"run.duration={duration!r}",
            "record.enabled=false"]


def workload(n: int, dt: float, duration: float) -> Workload:
    ov = overrides(n, dt, duration)
    w, _ = Workload.of(n, load_scenario(SCENARIO, ov).run.steps, ov)
    return w


def change_points(coupling: list[float]) -> list[list[float]]:
    """``[[k, K], …]`` where K of step k changes (the timeline's steps), the agents' compact schedule."""
    return [[k, c] for k, c in enumerate(coupling) if k == 0 or c != coupling[k - 1]]


def fractions(late: list[float], received: int, ticks: int, cpu_s: list[float], cores_busy: float,
              **extra: Any) -> dict[str, Any]:
    """A run's figures from its agents' late fractions; ``delivered``: of the N(N−1)·ticks states sent, the
    share the agents took in while they stepped (the congestion control drops rather than blocks). ``cpu_s``:
    each agent process's CPU seconds while it stepped, giving the CPU of one agent-step; ``cores_busy``: the share
    of the cores the side kept busy while it stepped."""
    n = len(late)
    return {"late_mean": statistics.fmean(late), "late_worst": max(late), "late_per_agent": late,
            "received": received, "delivered": received / (n * (n - 1) * ticks),
            "cpu_us_per_agent_step": 1e6 * statistics.fmean(cpu_s) / ticks, "cores_busy": cores_busy, **extra}


# -- the floors ----------------------------------------------------------------------------------------------
def run_floor(w: Workload, variant: str) -> dict[str, Any]:
    hub, run = free_endpoint(), f"rt{w.n}-{secrets.token_hex(3)}"
    schedule = json.dumps(change_points(w.coupling))
    t_start = time.perf_counter()
    with children() as procs, zenoh.open(bare_config(hub, listening=True)) as session:
        ready = Roll(session, f"bench/{run}/ready")
        alive = session.liveliness().declare_token(f"bench/{run}/alive/bench")
        for i in range(w.n):
            args = [*w.agent_args(hub, run, i), "--coupling", schedule, "--variant", variant,
                    "--timeout", str(TIMEOUT_S)]
            procs.append(spawn("_rt_floor_agent.py", args))
        ready.wait({str(i) for i in range(w.n)}, TIMEOUT_S)
        start = session.liveliness().declare_token(f"bench/{run}/start/{time.time_ns() + int(LEAD_S * 1e9)}")
        reports = [read_json_line(p.stdout, f"{variant} floor agent {i}") for i, p in enumerate(procs)]
        start.undeclare()  # every agent has stepped: let them go
        codes = [p.wait(TIMEOUT_S) for p in procs]
        ready.close()
        alive.undeclare()
    if any(codes):
        raise RuntimeError(f"{variant} floor agents exited with {sorted(set(codes))}")
    late = [r["late"] / r["steps"] for r in sorted(reports, key=lambda r: r["index"])]
    cpu_s = [r["cpu_s"] for r in reports]
    # over the wall time the agents stepped: longer than the schedule where they fell behind
    busy = sum(cpu_s) / (max(r["wall_s"] for r in reports) * (os.cpu_count() or 1))
    return fractions(late, sum(r["received"] for r in reports), w.steps + 1, cpu_s, busy,
                     total_s=round(time.perf_counter() - t_start, 2))


# -- gridswarm -----------------------------------------------------------------------------------------------
def run_gridswarm(n: int, dt: float, duration: float) -> dict[str, Any]:
    t_start = time.perf_counter()
    scenario, summary, _ = launch_run(SCENARIO, "realtime", overrides(n, dt, duration),
                                      timeout_s=TIMEOUT_S + 20 * duration)
    ticks = scenario.run.steps + 1  # RealtimeClock steps k = 0…steps
    agents = summary["agents"]
    processes = len({a["pid"] for a in agents})
    if processes != n:  # each agent reports its process's late steps: only one agent a process is comparable
        raise RuntimeError(f"gridswarm ran {n} agents in {processes} processes, not one each")
    # the share the run's own printout gives: agents and coordinator, over the coordinator's wall time
    return fractions([a["overruns"] / ticks for a in agents], sum(a["received"] for a in agents), ticks,
                     [a["cpu_s"] for a in agents], cpu_share(summary), processes=processes,
                     total_s=round(time.perf_counter() - t_start, 2))


def measure(side: str, w: Workload, duration: float) -> dict[str, Any]:
    """One run of one side; a failure is kept as the cell's result, with its reason, never as a figure."""
    try:
        if side == "gridswarm":
            return run_gridswarm(w.n, w.dt, duration)
        return run_floor(w, side)
    except (RuntimeError, TimeoutError, subprocess.TimeoutExpired) as exc:
        return {"failed": str(exc).strip().splitlines()[0][:400]}  # the reason (and where the logs are)


# -- the benchmark -------------------------------------------------------------------------------------------
def keep_up(cells: list[dict[str, Any]], side: str) -> int | None:
    """Largest N whose mean late fraction is at most KEEP_UP (None: not even the smallest)."""
    ok = [c["n"] for c in cells if "failed" not in c[side] and c[side]["late_mean"] <= KEEP_UP]
    return max(ok, default=None)


def ratio(a: float | None, b: float | None) -> float | None:
    """a / b, or None where it has no value (a side failed or kept up nowhere, or the floor is 0)."""
    return None if a is None or not b else a / b


def benchmark(sizes: list[int], dts_ms: list[float], duration: float) -> dict[str, Any]:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    cells: list[dict[str, Any]] = []
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("real time", total=len(dts_ms) * len(sizes) * len(SIDES))
        for dt_ms in dts_ms:
            for n in sizes:
                w = workload(n, dt_ms / 1e3, duration)
                cell: dict[str, Any] = {"dt_ms": dt_ms, "n": n, "steps": w.steps,
                                        "cpu_busy_before_pct": busy(), "load_before": os.getloadavg()[0]}
                for side in SIDES:  # interleaved so drift in machine load hits every side alike
                    bar.update(task, description=f"dt = {dt_ms:g} ms, N = {n}: {side}")
                    cell[side] = got = measure(side, w, duration)
                    bar.console.print(f"dt = {dt_ms:g} ms, N = {n}: {side} " + (
                        f"[red]failed: {got['failed']}" if "failed" in got else
                        f"{100 * got['late_mean']:.1f} % late (worst agent {100 * got['late_worst']:.1f} %)"))
                    bar.advance(task)
                gs, fl = cell["gridswarm"], cell["drained"]
                cell["ratio_late"] = ratio(gs.get("late_mean"), fl.get("late_mean"))
                cells.append(cell)
    per_dt = []
    for dt_ms in dts_ms:
        mine = [c for c in cells if c["dt_ms"] == dt_ms]
        n_up = {side: keep_up(mine, side) for side in SIDES}
        per_dt.append({"dt_ms": dt_ms, "keep_up_n": n_up, "ratio_keep_up_n": ratio(n_up["gridswarm"],
                                                                                  n_up["drained"])})
    return {"benchmark": "realtime", "unit": "late fraction", "keep_up": f"mean late <= {KEEP_UP:.0%}",
            "duration_s": duration, "machine": machine(), "cells": cells, "per_dt": per_dt,
            "load_at_end": [round(v, 2) for v in os.getloadavg()]}


def _pct(side: dict[str, Any]) -> str:
    if "failed" in side:
        return "failed"
    return f"{100 * side['late_mean']:.1f} % ({100 * side['late_worst']:.1f} %)"


def _times(value: float | None, why: str) -> str:
    return why if value is None else f"{value:.2f}×"


def _late_ratio(cell: dict[str, Any]) -> str:
    gs, fl = cell["gridswarm"].get("late_mean"), cell["drained"].get("late_mean")
    if gs is None or fl is None:
        return "-"
    return _times(cell["ratio_late"], "both 0 %" if gs == 0 else "∞ (floor 0 %)")


def _cpu(side: dict[str, Any]) -> str:
    if "failed" in side:
        return "failed"
    return f"{side['cpu_us_per_agent_step']:.0f} ({side['cores_busy']:.0%})"


def _cpu_ratio(cell: dict[str, Any]) -> str:
    per_step = "cpu_us_per_agent_step"
    return _times(ratio(cell["gridswarm"].get(per_step), cell["drained"].get(per_step)), "-")


def print_report(rep: dict[str, Any]) -> None:
    print(f"real time, all-to-all Kuramoto, one process per agent, {rep['duration_s']:g} s a run on "
          f"{rep['machine']['cpus']} CPUs; late fraction of steps, mean over agents (worst agent); a step is late "
          "when its work ends after the next step is due")
    rows = [(f"{c['dt_ms']:g} ms", c["n"], f"{c['load_before']:.1f}", f"{c['cpu_busy_before_pct']:.0f} %",
             *(_pct(c[s]) for s in SIDES), _late_ratio(c)) for c in rep["cells"]]
    print(table(["dt", "N", "load before", "CPU busy before", "drained floor", "callback floor", "gridswarm",
                 "gridswarm / drained"], rows))
    print()
    rows = [(f"{d['dt_ms']:g} ms", *(d["keep_up_n"][s] or "none" for s in SIDES),
             _times(d["ratio_keep_up_n"], "-")) for d in rep["per_dt"]]
    print(table(["dt", "drained keep-up N", "callback keep-up N", "gridswarm keep-up N", "gridswarm / drained"],
                rows))
    print(f"keep-up N: the largest N with {rep['keep_up']}; load average at the end: {rep['load_at_end']}")
    print()
    rows = [(f"{c['dt_ms']:g} ms", c["n"], *(_cpu(c[s]) for s in SIDES), _cpu_ratio(c)) for c in rep["cells"]]
    print(table(["dt", "N", "drained floor", "callback floor", "gridswarm", "gridswarm / drained"], rows))
    print("CPU µs per agent-step: each agent process's CPU (all threads) while it stepped, mean; in brackets the "
          f"share of the {rep['machine']['cpus']} cores the side kept busy (gridswarm's with its coordinator)")
    for c in rep["cells"]:
        for s in SIDES:
            if "failed" in c[s]:
                print(f"failed: dt = {c['dt_ms']:g} ms, N = {c['n']}, {s}: {c[s]['failed']}")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--n", type=int, nargs="+", default=SIZES, help=f"agent counts N (default {SIZES})")
    ap.add_argument("--dt", type=float, nargs="+", default=DTS_MS, help=f"step periods in ms (default {DTS_MS})")
    ap.add_argument("--duration", type=float, default=DURATION_S, help=f"simulated = wall s a run (default "
                    f"{DURATION_S:g})")
    ap.add_argument("--quick", action="store_true", help="N = 4 and 8 at dt = 50 ms, 3 s a run (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    a = ap.parse_args()
    sizes, dts, dur = (QUICK["sizes"], QUICK["dts_ms"], QUICK["duration_s"]) if a.quick else (a.n, a.dt, a.duration)
    if min(sizes) < 2:
        ap.error("--n: every N must be at least 2 (all-to-all needs two agents)")
    if min(dts) < 1.0:
        ap.error(f"--dt is in milliseconds: {min(dts):g} ms is below 1 ms (10 ms is --dt 10)")
    if dur < 10 * max(dts) / 1e3:
        ap.error(f"--duration {dur:g} s is fewer than 10 steps of {max(dts):g} ms")
    report = benchmark(sizes, dts, dur)
    if a.json:
        print(json.dumps(report))
    else:
        print_report(report)
