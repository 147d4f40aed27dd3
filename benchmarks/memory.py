"""Memory per process: peak RSS of every process of a large swarm, against a bare zenoh-python process.

All-to-all Kuramoto (scenarios/kuramoto.toml), N = ``--n`` agents in ``--hosts`` batching shard hosts, lockstep
on the board, a few steps, run through `coordinator.launcher` with a sampler over the swarm's processes
(`_common.SwarmSampler`, every 0.1 s: a peak shorter than that can be missed). The figure per role is the
largest peak RSS of its processes (agent hosts: also the smallest).

The baseline, measured in the same invocation: a bare process that imports numpy and zenoh, opens a peer
session with the benchmarks' bare config to a hub in this process, declares a subscriber and holds it for
``BASELINE_S`` — the least any agent process here can take. The ratio is each role's peak / the baseline's.

    python benchmarks/memory.py                     # N = 10 000 in 5 hosts of 2 000, ~1 min
    python benchmarks/memory.py --n 2000 --hosts 2  # smaller
    python benchmarks/memory.py --record            # with the recorder (20 steps)
    python benchmarks/memory.py --quick             # N = 400 in 2 hosts: a smoke run
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

import psutil
import zenoh
from _common import HERE, SwarmSampler, bare_config, free_endpoint, launch_run, machine, table
from rich.console import Console

from gridswarm.config.scenario import load_scenario

SCENARIO = HERE.parent / "scenarios" / "kuramoto.toml"
GOAL_MB = 200.0
BASELINE_S = 2.0
BARE = """
import sys, time, json
import numpy, zenoh
conf = zenoh.Config()
for path, value in json.loads(sys.argv[1]).items():
    conf.insert_json5(path, json.dumps(value))
session = zenoh.open(conf)
sub = session.declare_subscriber("bench/**", lambda s: None)
time.sleep(float(sys.argv[2]))
sub.undeclare()
session.close()
"""


def baseline_mb() -> float:
    """Peak RSS of the bare zenoh-python peer, sampled every 20 ms while it holds its session."""
    hub = free_endpoint()
    conf = bare_config(hub, listening=False)
    settings = {k: json.loads(conf.get_json(k)) for k in (
        "mode", "listen/endpoints", "connect/endpoints", "scouting/multicast/enabled",
        "transport/shared_memory/enabled", "connect/exit_on_failure")}
    with zenoh.open(bare_config(hub, listening=True)):
        proc = subprocess.Popen([sys.executable, "-c", BARE, json.dumps(settings), str(BASELINE_S)])
        peak, ps = 0, psutil.Process(proc.pid)
        while proc.poll() is None:
            try:
                peak = max(peak, ps.memory_info().rss)
            except psutil.Error:
                break  # it is exiting: its code is waited for below
            time.sleep(0.02)
        proc.wait(30)
    if proc.returncode != 0:
        raise RuntimeError(f"the bare zenoh-python process exited with {proc.returncode}")
    return peak / 2**20


def swarm(n: int, hosts: int, record: bool) -> dict[str, Any]:
    """Peak RSS per process of one run, by role."""
    steps = 20 if record else 2
    dt = load_scenario(SCENARIO).run.dt
    overrides = [f"kuramoto.n={n}", f"launch.agents_per_process={-(-n // hosts)}", "launch.batch=true",
                 f"run.duration={steps * dt}", f"record.enabled={str(record).lower()}",
                 "timing.join_timeout_s=300", "timing.step_timeout_s=300", "timing.end_timeout_s=120"]
    sampler = SwarmSampler()
    _, summary, total = launch_run(SCENARIO, "lockstep", overrides, 1800, sampler)
    by_role: dict[str, list[float]] = {}
    for pid, peak in sampler.peak_by_pid.items():
        by_role.setdefault(sampler.role.get(pid, "other"), []).append(peak / 2**20)
    return {"n": n, "hosts": hosts, "steps": steps, "record": record, "total_s": round(total, 1),
            "exchange": summary.get("exchange"),
            "links_unsent": sum(a.get("links_unsent", 0) for a in summary["agents"]),
            "peak_mb": {role: {"max": round(max(v), 1), "min": round(min(v), 1), "processes": len(v)}
                        for role, v in sorted(by_role.items())}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="agents (default 10 000)")
    ap.add_argument("--hosts", type=int, default=5, help="batching shard hosts (default 5)")
    ap.add_argument("--record", action="store_true", help="with the recorder, 20 steps (default: without, 2)")
    ap.add_argument("--quick", action="store_true", help="N = 400 in 2 hosts (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args()
    if args.quick:
        args.n, args.hosts = 400, 2
    if args.n < 2 or not 1 <= args.hosts <= args.n:
        ap.error("--n must be ≥ 2 and --hosts between 1 and --n")
    base = baseline_mb()
    with Console(stderr=True).status(f"bare zenoh-python peer {base:.0f} MB; N = {args.n} in {args.hosts} hosts …"):
        result = swarm(args.n, args.hosts, args.record)
    result["baseline_mb"] = round(base, 1)
    for figures in result["peak_mb"].values():
        figures["ratio"] = round(figures["max"] / base, 2)
    worst = max(f["max"] for role, f in result["peak_mb"].items() if role != "other")
    result |= {"goal_mb": GOAL_MB, "meets_goal": worst <= GOAL_MB, "machine": machine()}
    if args.json:
        print(json.dumps(result, indent=1))
        return
    rows = [(role, f["processes"], f["min"], f["max"], f"{f['ratio']:.2f}×", "yes" if f["max"] <= GOAL_MB else "no")
            for role, f in result["peak_mb"].items()]
    print(table(["process", "count", "least peak MB", "largest peak MB", "/ bare", f"≤ {GOAL_MB:.0f} MB"], rows))
    print(f"N = {result['n']} all-to-all in {result['hosts']} hosts ({result['exchange']}), {result['steps']} steps, "
          f"record {'on' if result['record'] else 'off'}, {result['total_s']} s; bare zenoh-python peer "
          f"{base:.0f} MB; link reports not sent (too long for the wire): {result['links_unsent']}")


if __name__ == "__main__":
    main()
