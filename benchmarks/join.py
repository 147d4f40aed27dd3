"""Join time: how long a swarm of shard hosts takes from the coordinator's start to every participant ready.

Scenario scenarios/ch3_scale.toml (10 000 TCLs, all-to-all in mean-field form, so no process holds an N × N
matrix) in ``--hosts`` shard hosts with ``launch.batch``, lockstep, a few steps, recorder on: the figure is the
coordinator log's "agents ready after" (its session open → every ready token seen), the whole launch's wall time
beside it, and the swarm's peak RSS.

The baseline is the same command under another checkout's interpreter (``--baseline-python``, e.g. one whose
editable install is main, where every agent declares its own alive and ready tokens); both run in this one
invocation, one after the other, and the ratio is baseline / this tree. Without it only this tree is measured.

    python benchmarks/join.py                                       # 10 000 agents in 20 shard hosts
    python benchmarks/join.py --baseline-python /path/to/other/venv/bin/python
    python benchmarks/join.py --agents 2000 --hosts 4 --quick       # a smoke run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import HERE, READY_LINE, SwarmSampler, machine, table

SCENARIO = HERE.parent / "scenarios" / "ch3_scale.toml"
STEPS = 3
READY = re.compile(rf"(\d+) {READY_LINE} ([0-9.]+) s")


def one_join(agents: int, hosts: int) -> dict[str, Any]:
    """One launch in this interpreter's gridswarm; the figures of the coordinator's ready line."""
    from gridswarm.coordinator.launch.launcher import launch, resolve

    per = math.ceil(agents / hosts)
    overrides = [f"tcl.n={agents}", f"launch.agents_per_process={per}", "launch.batch=true",
                 f"run.duration={STEPS * 36.0}", "timing.join_timeout_s=600", "launch.over_capacity=run"]
    scenario = resolve(SCENARIO, "lockstep", overrides)
    with tempfile.TemporaryDirectory(prefix="gs-join-") as tmp:
        out = Path(tmp)
        sampler = SwarmSampler().watch(out / "logs" / "coordinator.log")
        t0 = time.perf_counter()
        try:
            summary = launch(scenario, out, timeout_s=900)
        finally:
            sampler.stop()
        total_s = time.perf_counter() - t0
        found = READY.search((out / "logs" / "coordinator.log").read_text(errors="replace"))
    if found is None or summary["state"] != "done":
        raise RuntimeError(f"the run did not end done ({summary['state']}: {summary.get('reason', '')})")
    import gridswarm

    return {"gridswarm": str(Path(gridswarm.__file__).parent.parent), "agents": int(found[1]),
            "hosts": math.ceil(agents / per), "ready_s": float(found[2]),
            "total_s": round(total_s, 2), "peak_rss_mb": round(sampler.peak_rss / 2**20),
            "peak_processes": sampler.peak_processes}


def measured(python: str, agents: int, hosts: int) -> dict[str, Any]:
    """`one_join` in a child interpreter (its own checkout's gridswarm), as a JSON line."""
    with tempfile.TemporaryDirectory(prefix="gs-join-cwd-") as cwd:  # no checkout on the children's sys.path
        done = subprocess.run([python, str(Path(__file__).resolve()), "--one", "--agents", str(agents),
                               "--hosts", str(hosts)], capture_output=True, text=True, timeout=1200, check=False,
                              cwd=cwd)
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
    if done.returncode != 0 or not lines:
        return {"error": (done.stderr.strip().splitlines() or ["no output"])[-1][:300]}
    return json.loads(lines[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, default=10_000)
    ap.add_argument("--hosts", type=int, default=20, help="shard hosts (launch.agents_per_process = agents / hosts)")
    ap.add_argument("--baseline-python", help="interpreter of the checkout to compare with (e.g. main's venv)")
    ap.add_argument("--quick", action="store_true", help="2 000 agents in 4 hosts (overrides --agents, --hosts)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # a child of `measured`
    args = ap.parse_args()
    agents, hosts = (2000, 4) if args.quick else (args.agents, args.hosts)
    if args.one:
        print(json.dumps(one_join(agents, hosts)), flush=True)
        return
    sides = {"this tree": sys.executable} | ({"baseline": args.baseline_python} if args.baseline_python else {})
    report: dict[str, Any] = {"benchmark": "join", "machine": {**machine(), "load_1min": os.getloadavg()[0]}}
    for side, python in sides.items():
        print(f"{side}: {agents} agents in {hosts} shard hosts …", file=sys.stderr, flush=True)
        report[side] = measured(python, agents, hosts)
        print(f"{side}: {json.dumps(report[side])}", file=sys.stderr, flush=True)  # kept should a later side hang
    rows = [(side, r.get("gridswarm", "—"), r.get("agents", agents), r.get("hosts", hosts), r.get("ready_s", "—"),
             r.get("total_s", "—"), r.get("peak_rss_mb", "—"), r.get("error", "")[:90])
            for side, r in report.items() if side in sides]
    print(table(["side", "checkout", "agents", "hosts", "ready after s", "launch s", "peak RSS MB (swarm)", "error"],
                rows))
    this, base = report["this tree"], report.get("baseline")
    if base and "ready_s" in base and "ready_s" in this:
        report["ratio"] = round(base["ready_s"] / this["ready_s"], 1)
        print(f"join: baseline / this tree = {report['ratio']}×")
    if args.out:
        args.out.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
