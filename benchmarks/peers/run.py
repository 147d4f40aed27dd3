"""Lockstep ms/step: gridswarm against HELICS and mosaik on the same workload, side by side, in one run.

The workload (issue #11): N agents, each its own OS process; all-to-all first-order Kuramoto (scenarios/
kuramoto.toml: ω, initial phases, a_ij and the coupling K of each step, dt = 0.01 s); lockstep, i.e. every
agent sees every other agent's phase of step k before it takes step k + 1.

* gridswarm — the scenario itself through `coordinator.launcher`, per ``launch.exchange`` value when the key
  exists (``--exchange``; the scenario default is what the ratio uses);
* HELICS 3.6.1 — value federates on the zmq core, a broker in the driver process; once with HELICS's default
  (distributed) timing and once with the broker's ``--globaltime`` coordinator (``--helics-cores`` adds others);
* mosaik 3.7.1 — one simulator process per agent, all-to-all ``time_shifted`` connections.

Every peer's final phases must equal a vectorised reference run of gridswarm's own model to ≤ 1e-9 rad. The
peers run in their own venvs (benchmarks/peers/.venv-*), created on first use. Figures: ms/step of the
stepping phase only (setup, joining and teardown excluded), median of the repetitions; the runs of all tools
are interleaved per N so drifting machine load hits them alike. Steps: 2000, or fewer where a run would step
longer than ``--budget`` s (estimated from the tool's figure at the previous N, assuming cost ∝ N²).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, lockstep

from _common import busy, machine
from _tools import PeerRun, check_model_copy, exchanges, run_gridswarm, run_peer
from _venvs import PEERS, ensure
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

SIZES = [4, 16, 64]
STEPS, QUICK_STEPS, MIN_STEPS = 2000, 100, 50
REPEAT, BUDGET_S = 3, 60.0
GOALS = {4: 2.0, 16: 3.0, 64: 5.0}  # best peer / gridswarm, at least (issue #11)


@dataclass(frozen=True)
class Tool:
    key: str
    label: str
    peer: bool
    run: Callable[[int, int, float], dict[str, Any]]  # (n, steps, timeout_s) → figures


def tools(exchange: list[str], helics_cores: list[str], peers: list[str], python_312: str | None,
          log: Callable[[str], None]) -> list[Tool]:
    values, _ = exchanges()
    out: list[Tool] = []
    for x in exchange:
        if x != "default" and x not in values:
            raise SystemExit(f"--exchange {x}: launch.exchange takes {values or 'no value yet (no such key)'}")
        label = "gridswarm, default exchange" if x == "default" else f"gridswarm, launch.exchange={x}"
        out.append(Tool("gridswarm" if x == "default" else f"gridswarm-{x}", label, False,
                        lambda n, s, t, x=x: run_gridswarm(n, s, None if x == "default" else x, t)))
    if "helics" in peers:
        python = ensure(PEERS["helics"], log)
        for core in helics_cores:
            for timing, extra in (("default timing", ()), ("--globaltime", ("--broker-args=--globaltime",))):
                how = PeerRun("helics", "helics_run.py", ("--core", core, *extra), network=core != "ipc")
                key = f"helics-{core}" + ("-globaltime" if extra else "")
                out.append(Tool(key, f"HELICS {core}, {timing}", True,
                                lambda n, s, t, how=how, py=python: run_peer(py, how, n, s, t)))
    if "mosaik" in peers:
        python = ensure(PEERS["mosaik"], log, python_312)
        how = PeerRun("mosaik", "mosaik_run.py")
        out.append(Tool("mosaik", "mosaik", True, lambda n, s, t, py=python: run_peer(py, how, n, s, t)))
    return out


def plan_steps(steps: int, budget_s: float, previous: tuple[int, float] | None, n: int) -> int:
    """Steps for one tool at N: ``steps``, unless the estimate (previous N's ms/step × (N/N')²) exceeds budget."""
    if previous is None:
        return steps
    n0, ms0 = previous
    estimate_ms = ms0 * (n / n0) ** 2
    fitting = int(1e3 * budget_s / estimate_ms) // 10 * 10
    return max(MIN_STEPS, min(steps, fitting))


def benchmark(contenders: list[Tool], sizes: list[int], steps: int, repeat: int, budget_s: float,
              progress: Progress) -> dict[str, Any]:
    check_model_copy(max(sizes))
    task = progress.add_task("runs", total=len(sizes) * repeat * len(contenders))
    previous: dict[str, tuple[int, float]] = {}
    results = []
    for n in sizes:
        plan = {t.key: plan_steps(steps, budget_s, previous.get(t.key), n) for t in contenders}
        runs: dict[str, list[dict[str, Any]]] = {t.key: [] for t in contenders}
        failures: dict[str, list[str]] = {t.key: [] for t in contenders}
        load, cpu_busy = os.getloadavg()[0], busy()
        for r in range(repeat):
            for t in contenders:
                progress.update(task, description=f"N={n} run {r + 1}/{repeat}: {t.label} ({plan[t.key]} steps)")
                timeout = 120 + 2 * n + 3 * budget_s
                for _attempt in range(2):  # one retry: a failed run is shown, not a figure
                    try:
                        runs[t.key].append(t.run(n, plan[t.key], timeout))
                        break
                    except RuntimeError as exc:
                        failures[t.key].append(" | ".join(str(exc).strip().splitlines())[-600:])
                        progress.console.print(f"[yellow]N={n} {t.label}: run failed: {failures[t.key][-1]}")
                progress.advance(task)
        row: dict[str, Any] = {"n": n, "load_1min": round(load, 2), "cpu_busy_before_pct": cpu_busy, "tools": {}}
        for t in contenders:
            ms = [x["ms_per_step"] for x in runs[t.key]]
            cell: dict[str, Any] = {"label": t.label, "peer": t.peer, "steps": plan[t.key],
                                    "runs_ms": [round(v, 3) for v in ms], "failed_runs": failures[t.key],
                                    "median_ms": round(statistics.median(ms), 3) if ms else None}
            if t.peer and ms:
                cell["max_phase_error_rad"] = max(x["max_phase_error_rad"] for x in runs[t.key])
            elif ms:  # what the coordinator ran ("auto" resolves to board or mesh)
                cell["exchange"] = runs[t.key][0]["exchange"]
            row["tools"][t.key] = cell
            if ms:
                previous[t.key] = (n, statistics.median(ms))
        peer_ms = {k: c["median_ms"] for k, c in row["tools"].items() if c["peer"] and c["median_ms"] is not None}
        ours = row["tools"].get("gridswarm", {}).get("median_ms")
        if peer_ms and ours:
            best = min(peer_ms, key=peer_ms.__getitem__)
            ratio = peer_ms[best] / ours
            row |= {"best_peer": best, "best_peer_ms": peer_ms[best], "gridswarm_ms": ours,
                    "ratio_best_peer_over_gridswarm": round(ratio, 2), "goal": GOALS.get(n),
                    "meets_goal": None if n not in GOALS else ratio >= GOALS[n]}
        results.append(row)
    return {"benchmark": "peers", "unit": "ms/step", "statistic": f"median of {repeat} interleaved runs, "
            "stepping phase only", "steps": steps, "budget_s": budget_s, "machine": machine(), "results": results,
            "ratios": {str(r["n"]): r.get("ratio_best_peer_over_gridswarm") for r in results},
            "finished": time.strftime("%Y-%m-%d %H:%M %Z"), "load_at_end": [round(v, 2) for v in os.getloadavg()]}


def print_report(rep: dict[str, Any], console: Console) -> None:
    """One row per tool, one column per N; steps shown where a run was cut by the budget."""
    rows = rep["results"]
    table = Table(title="lockstep Kuramoto, all-to-all, one process per agent: ms/step (median), setup excluded")
    table.add_column("tool")
    for r in rows:
        table.add_column(f"N = {r['n']}", justify="right")
    for key, first in rows[0]["tools"].items():
        cells = []
        for r in rows:
            c = r["tools"][key]
            cut = f" ({c['steps']} steps)" if c["steps"] < rep["steps"] else ""
            cells.append("failed" if c["median_ms"] is None else f"{c['median_ms']:.2f}{cut}")
        label = first["label"] + (f" ({first['exchange']})" if "default" in first["label"] and first.get("exchange")
                                  else "")
        table.add_row(label, *cells)
    table.add_section()
    table.add_row("best peer", *(r["tools"][r["best_peer"]]["label"] if "best_peer" in r else "" for r in rows))
    table.add_row("best peer / gridswarm", *(f"{r['ratio_best_peer_over_gridswarm']:.2f}×" if "best_peer" in r
                                             else "" for r in rows))
    table.add_row("goal", *("" if r.get("goal") is None else f"≥ {r['goal']:g}×: " + ("yes" if r["meets_goal"]
                                                                                        else "NO") for r in rows))
    console.print(table)
    errors = [c.get("max_phase_error_rad", 0.0) for r in rows for c in r["tools"].values() if c["peer"]]
    console.print(f"{rep['steps']} steps per run unless marked (--budget {rep['budget_s']:g} s); every peer run "
                  f"matched the reference run (max phase error {max(errors, default=0.0):.2g} rad)")
    console.print("load average (1 min) before each N: " + ", ".join(f"N={r['n']}: {r['load_1min']}" for r in rows)
                  + f"; at the end {rep['load_at_end']} on {rep['machine']['cpus']} CPUs")
    for r in rows:
        for c in r["tools"].values():
            for f in c["failed_runs"]:
                console.print(f"[yellow]warning: N={r['n']} {c['label']}: a run failed (retried): {f}")


if __name__ == "__main__":
    import argparse
    import json

    values, _ = exchanges()
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--n", type=int, nargs="+", default=SIZES, help="agent counts N (default 4 16 64)")
    ap.add_argument("--steps", type=int, help=f"steps per run (default {STEPS}; {QUICK_STEPS} with --quick)")
    ap.add_argument("--repeat", type=int, help=f"runs per tool and N, median reported (default {REPEAT})")
    ap.add_argument("--budget", type=float, default=BUDGET_S,
                    help=f"s of stepping a run may take before its steps are cut (default {BUDGET_S:g})")
    ap.add_argument("--exchange", nargs="*", choices=["default", *values],
                    default=["default", *[v for v in values if v == "mesh"]],
                    help="gridswarm launch.exchange values to run ('default': the scenario's own; none: peers "
                         "only; default: default and mesh where the key exists)")
    ap.add_argument("--peers", nargs="*", choices=["helics", "mosaik"], default=["helics", "mosaik"])
    ap.add_argument("--helics-cores", nargs="+", default=["zmq"], choices=["zmq", "tcp", "ipc"],
                    help="HELICS cores, each with default and --globaltime timing (default zmq)")
    ap.add_argument("--python-312", help="interpreter (>= 3.12) for the mosaik venv (default: found)")
    ap.add_argument("--quick", action="store_true", help=f"N = 4, {QUICK_STEPS} steps, one run (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()
    console = Console(stderr=True)
    sizes = [4] if a.quick else a.n
    steps = a.steps or (QUICK_STEPS if a.quick else STEPS)
    repeat = a.repeat or (1 if a.quick else REPEAT)
    contenders = tools(a.exchange, a.helics_cores, a.peers, a.python_312, console.print)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        report = benchmark(contenders, sizes, steps, repeat, a.budget, bar)
    if a.json:
        print(json.dumps(report))
    else:
        print_report(report, Console())
