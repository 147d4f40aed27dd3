"""Real time in shard hosts: how many agents keep up when a process carries many, against one process per agent.

Each case runs gridswarm in real time through `coordinator.launcher` (as `gridswarm run` does), with shard hosts
of ``launch.agents_per_process`` agents that batch (``launch.batch``: one message per channel and step for the
whole host; every agent keeps its own id, key space and link statistics, the network between the processes is
still Zenoh's). A step is late as `RealtimeClock` counts it (its work ends after the next step is due); the agents
of one process share its clock, so the late fraction is per process: the mean over the processes, and the worst.

* Kuramoto, all-to-all, dt = 50 ms, N = 256 in 8 shard hosts of 32;
* TCLs (scenarios/ch3_scale.toml: the Boolean-Kuramoto desynchronisation, all-to-all), N = 1 000 in 4 shard hosts,
  at that scenario's pace: dt = 36 s of simulated time at ``run.speed`` = 3 600, a step every 10 ms of wall time;
* the baseline, measured in the same run: Kuramoto one process per agent at dt = 50 ms, N = 16 and 32.

Keeps up: mean late fraction ≤ 1 %. The ratio printed is the agents kept up in shard hosts over the largest N the
one-process-per-agent baseline kept up. Peak RSS is summed over the swarm's processes (sampled every 0.1 s).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from _common import HERE, SwarmSampler, busy, launch_run, machine, table

KEEP_UP = 0.01
TIMEOUT_S = 300.0


@dataclass(frozen=True)
class Case:
    name: str
    scenario: Path
    family: str  # the scenario's run.family: its size is ``<family>.n``
    n: int
    per_process: int
    overrides: tuple[str, ...]
    baseline: bool = False

    def all_overrides(self) -> list[str]:
        batch = ["launch.batch=true"] if self.per_process > 1 else ["launch.batch=false"]
        return [f"{self.family}.n={self.n}", f"launch.agents_per_process={self.per_process}", *batch,
                "record.enabled=false", *self.overrides]


KURAMOTO = HERE.parent / "scenarios" / "kuramoto.toml"
TCL = HERE.parent / "scenarios" / "ch3_scale.toml"
CASES = [
    Case("kuramoto, 1 process each", KURAMOTO, "kuramoto", 16, 1, ("run.dt=0.05", "run.duration=10.0"), baseline=True),
    Case("kuramoto, 1 process each", KURAMOTO, "kuramoto", 32, 1, ("run.dt=0.05", "run.duration=10.0"), baseline=True),
    Case("kuramoto, 8 shard hosts", KURAMOTO, "kuramoto", 256, 32, ("run.dt=0.05", "run.duration=10.0")),
    Case("tcl (ch3_scale), 4 shard hosts", TCL, "tcl", 1000, 250, ("run.duration=36000.0",)),
]
QUICK = [Case("kuramoto, 1 process each", KURAMOTO, "kuramoto", 4, 1, ("run.dt=0.05", "run.duration=2.0"),
              baseline=True),
         Case("kuramoto, 2 shard hosts", KURAMOTO, "kuramoto", 16, 8, ("run.dt=0.05", "run.duration=2.0"))]


def run_case(case: Case) -> dict[str, Any]:
    sampler = SwarmSampler()
    try:
        scenario, summary, total = launch_run(case.scenario, "realtime", case.all_overrides(), TIMEOUT_S, sampler)
    except RuntimeError as exc:
        return {"failed": str(exc).strip().splitlines()[0][:400]}
    ticks = scenario.run.steps + 1  # RealtimeClock steps k = 0…steps
    per_process: dict[int, float] = {}
    for agent in summary["agents"]:  # every agent of a process reports that process's clock
        per_process[agent["pid"]] = agent["overruns"] / ticks
    late = list(per_process.values())
    return {"processes": len(late), "late_mean": statistics.fmean(late), "late_worst": max(late),
            "wall_step_ms": round(1e3 * scenario.run.dt / scenario.run.speed, 3), "steps": scenario.run.steps,
            "peak_rss_mb": round(sampler.peak_rss / 2**20), "total_s": round(total, 1)}


def benchmark(cases: list[Case], log) -> dict[str, Any]:
    env = {**machine(), "cpu_busy_before_pct": busy()}
    rows = []
    for case in cases:
        log(f"{case.name}: N = {case.n} …")
        result = run_case(case)
        rows.append({"case": case.name, "n": case.n, "per_process": case.per_process, "baseline": case.baseline,
                     **result})
        log(f"  {_late(result)}")
    kept = [r for r in rows if "failed" not in r and r["late_mean"] <= KEEP_UP]
    base = max((r["n"] for r in kept if r["baseline"]), default=None)
    sharded = max((r["n"] for r in kept if not r["baseline"]), default=None)
    return {"benchmark": "realtime_shards", "keep_up": f"mean late <= {KEEP_UP:.0%}", "machine": env, "rows": rows,
            "baseline_keep_up_n": base, "shards_keep_up_n": sharded,
            "ratio": round(sharded / base, 1) if base and sharded else None}


def _late(r: dict[str, Any]) -> str:
    if "failed" in r:
        return f"failed: {r['failed']}"
    return f"{100 * r['late_mean']:.2f} % late (worst process {100 * r['late_worst']:.2f} %)"


def print_report(rep: dict[str, Any]) -> None:
    m = rep["machine"]
    print(f"real time in shard hosts; {m['cpus']} CPUs, {m['cpu_busy_before_pct']:.0f} % busy before; keeps up: "
          f"{rep['keep_up']}")
    body = [(r["case"], r["n"], r.get("processes", "–"), r.get("wall_step_ms", "–"), _late(r),
             "yes" if "failed" not in r and r["late_mean"] <= KEEP_UP else "no", r.get("peak_rss_mb", "–"))
            for r in rep["rows"]]
    print(table(["case", "N", "processes", "wall ms/step", "late", "keeps up", "peak RSS MB (all)"], body))
    if rep["ratio"] is not None:
        print(f"shard hosts keep up {rep['shards_keep_up_n']} agents, one process each {rep['baseline_keep_up_n']}: "
              f"{rep['ratio']}×")
    else:
        print(f"no ratio: shard hosts kept up {rep['shards_keep_up_n']}, one process each {rep['baseline_keep_up_n']}")


if __name__ == "__main__":
    import argparse
    import json
    import sys

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--quick", action="store_true", help="N = 4 one process each and N = 16 in 2 shard hosts, 2 s")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()

    def log(text: str) -> None:
        if not a.json:
            print(text, file=sys.stderr, flush=True)

    report = benchmark(QUICK if a.quick else CASES, log)
    print(json.dumps(report, indent=1) if a.json else "", end="\n" if a.json else "")
    if not a.json:
        print_report(report)
