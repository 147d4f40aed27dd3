"""Scale: gridswarm's ms/step, CPU and peak memory against N, lockstep and real time, up to 10 000 agents.

The workload is the peers' (scenarios/kuramoto.toml, all-to-all, dt = 0.01 s). One process per agent while
the machine holds it (``--max-processes``, and the memory the processes are measured to take), then shard hosts:
``launch.agents_per_process`` = N / ``--shards`` with ``launch.batch`` (one message per shard and step).

Per N, each through `coordinator.launcher` with a sampler thread over the swarm's processes (`_common`):

* lockstep — wall ms/step (the coordinator's stepping time over the steps), swarm CPU ms/step over the same
  window, peak RSS summed over the swarm's processes;
* real time (``run.speed`` = 1: a step every 10 ms of wall time) — swarm CPU ms/step, overruns (agent steps
  finished after the next step was due) and peak RSS; the wall time per step is the clock's, so CPU is the cost;
* numpy floor — the same RK4 step for all N rows in this one process: the model's own O(N²) work (all-to-all),
  the least any runner can spend.

Writes a log-log PNG and a JSON, prints a table, and for every step up the ladder where a cost grows faster
than N it says why (or flags it as unexplained).
"""

from __future__ import annotations

import itertools
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import psutil
from _common import HERE, machine, run_scenario, table
from lockstep import SCENARIO
from lockstep import overrides as base_overrides

from gridswarm.agents.kuramoto import rk4_step
from gridswarm.batch import batch_body
from gridswarm.names import agent_id
from gridswarm.wire import MAX_PAYLOAD_BYTES

PER_PROCESS = [4, 8, 16, 32, 64, 128]
SHARDED = [256, 1000, 3000, 10_000]
SHARDS = 4  # shard hosts: each holds a base and its N/P rows of the N × N graph
QUICK = {"per_process": [4], "sharded": [8], "shards": 2}
RSS_PER_PROCESS_MB = 100.0  # one agent process (Python, numpy, zenoh): 99 MB measured at N = 64
MEMORY_SHARE = 0.5  # of the memory available before a run, at most, for its swarm (the machine is shared)
SAFETY = 1.5  # the sampler (every 0.1 s) misses start-up peaks: N = 3000 was OOM-killed at a predicted 10 GB
REALTIME_SPEED = 1.0


@dataclass(frozen=True)
class Point:
    """One N of the ladder and how it is launched."""

    n: int
    per_process: int  # agents per process (1: one process per agent)
    exchange: str | None = None  # launch.exchange, if not the default
    why: str = ""  # why this point is launched differently from the default

    @property
    def processes(self) -> int:
        return math.ceil(self.n / self.per_process)

    def overrides(self, steps: int, dt: float) -> list[str]:
        extra = [] if self.per_process == 1 else [f"launch.agents_per_process={self.per_process}", "launch.batch=true"]
        extra += [] if self.exchange is None else [f"launch.exchange={self.exchange}"]
        # generous end and step timeouts: at 10 000 agents one step takes seconds on 2 cores
        return [*base_overrides(self.n, steps, dt, False), *extra, "timing.step_timeout_s=300",
                "timing.end_timeout_s=120", "timing.join_timeout_s=300"]


def steps_for(n: int, quick: bool) -> tuple[int, int]:
    """(lockstep, real-time) steps: a few seconds of stepping per run from 4 to 10 000 agents."""
    if quick:  # lockstep long enough (≈ 0.5 s even on the board) to span several samples of the CPU sampler
        return 200, 50
    if n <= 64:  # real time on the mesh falls behind from N ≈ 32 (N(N − 1) messages every 10 ms): fewer steps
        return 300, 300 if n <= 16 else 100
    if n <= 256:
        return 100, 50
    if n <= 1000:
        return 40, 50
    return (20, 20) if n <= 3000 else (8, 8)


def numpy_floor(n: int, steps: int) -> float:
    """ms/step of the model alone: all N rows stepped at once in this process (best of the repetitions). The
    numbers are drawn here rather than taken from the population, whose adjacency takes minutes at 10 000."""
    rng = np.random.default_rng(7)
    x, omega, weight = rng.uniform(0, 2 * math.pi, n), rng.normal(1.0, 0.3, n), 1.0 - np.eye(n)
    best = math.inf
    for _ in range(max(1, min(steps, 20))):
        t0 = time.perf_counter()
        x = rk4_step(x, np.broadcast_to(x, (n, n)), weight, omega, 4.0 / n, 0.01)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def _fits(size: int) -> bool:
    return size <= MAX_PAYLOAD_BYTES - 1024  # room for the envelope around the body


def sharded_point(n: int, shards: int) -> Point:
    """N in at least ``shards`` shard hosts, with as many more as a shard's batch message needs to stay under the
    wire's size limit."""
    asked = shards
    while True:
        size = math.ceil(n / shards)
        ids = [agent_id("kuramoto", n - i) for i in range(size)]  # the longest ids: the largest batch
        body = batch_body(ids, {"phase": np.full(size, math.pi), "omega": np.full(size, 1.0)})
        if _fits(len(msgpack.packb(body))):
            break
        shards += 1
    why = [f"{shards} shard hosts of {size} agents, batched"]
    if shards > asked:
        why.append(f"more than {asked}: a batch must stay under the wire's {MAX_PAYLOAD_BYTES // 1024} KiB")
    return Point(n, size, None, "; ".join(why))  # the board's tick is not held to the wire's limit (tick_max_bytes)


def ladder(per_process: list[int], sharded: list[int], shards: int, max_processes: int) -> list[Point]:
    """One process per agent while it fits (count and memory), shard hosts beyond."""
    room_mb = MEMORY_SHARE * psutil.virtual_memory().available / 2**20
    fits = [n for n in per_process if n <= max_processes and (n + 1) * RSS_PER_PROCESS_MB <= room_mb]
    return [Point(n, 1) for n in fits] + [sharded_point(n, shards) for n in sharded]


def predicted_mb(last: dict[str, Any] | None, p: Point) -> float:
    """Peak RSS of the swarm at ``p``, extrapolated from the last measured row: every process holds a base
    (interpreter, libraries) plus its own rows of the all-to-all graph, all of them together N × N, so
    RSS ≈ P·base + (RSS' − P'·base)·(N/N')²."""
    base = RSS_PER_PROCESS_MB * (p.processes + 1)
    if last is None:
        return base
    last_base = RSS_PER_PROCESS_MB * last["processes"]
    grown = max(0.0, last["lockstep"]["peak_rss_mb"] - last_base)
    return SAFETY * (base + grown * (p.n / last["n"]) ** 2)


def _run(mode: str, overrides: list[str], timeout_s: float, failures: list[str], log) -> dict[str, Any] | None:
    """One run, retried once: a failure (e.g. an agent that cannot join on an overloaded machine) is kept and
    shown, never turned into a figure."""
    for _ in range(2):
        try:
            return run_scenario(SCENARIO, mode, overrides, timeout_s, sample=True)
        except RuntimeError as exc:
            failures.append(f"{mode}: " + " | ".join(str(exc).strip().splitlines()[:3])[:400])
            log(f"[yellow]{failures[-1]}")
    return None


def _figures(mode: str, p: Point, steps: int, quick: bool, failures: list[str], log) -> dict[str, Any] | None:
    """Per-step figures of one mode at ``p``. A shard host closes with link reports costing a percentile per
    listened link (O(N²/P): seconds at N = 1 000), which would swamp a few steps; there the figures are the
    difference between a run of 2·steps and one of steps, so fixed costs cancel (not with ``quick``)."""
    extra = [f"run.speed={REALTIME_SPEED}"] if mode == "realtime" else []
    counts = [steps] if p.per_process == 1 or quick else [steps, 2 * steps]
    got = []
    for s in counts:
        timeout = 600 + 5 * p.processes + s * 0.01 / REALTIME_SPEED
        r = _run(mode, [*p.overrides(s, 0.01), *extra], timeout, failures, log)
        if r is None or r["cpu_ms_per_step"] is None:
            return None
        got.append(r)
    first, last = got[0], got[-1]
    if len(got) == 1:
        wall, cpu, overruns = first["ms_per_step"], first["cpu_ms_per_step"], first["overruns"] / (steps + 1)
    else:
        wall = 1e3 * (last["stepping_s"] - first["stepping_s"]) / steps
        cpu = (last["cpu_ms_per_step"] * 2 * steps - first["cpu_ms_per_step"] * steps) / steps
        overruns = (last["overruns"] - first["overruns"]) / steps
    if wall <= 0 or cpu <= 0:
        why = ("the 2·steps run was not slower than the steps run (noise)" if len(got) > 1 else
               "the stepping window was shorter than the CPU sampler's period")
        failures.append(f"{mode}: {why}: no figure")
        return None
    return {"steps": counts, "method": "one run" if len(got) == 1 else "difference of two runs",
            "exchange": first["exchange"], "ms_per_step": round(wall, 3), "cpu_ms_per_step": round(cpu, 3),
            "peak_rss_mb": max(r["peak_rss_mb"] for r in got),
            "overrun_pct": round(100 * overruns / p.n, 2),  # each agent reports its process's late steps
            "total_s": round(sum(r["total_s"] for r in got), 1)}


def measure(p: Point, quick: bool, realtime: bool, log) -> dict[str, Any]:
    lock_steps, rt_steps = steps_for(p.n, quick)
    row: dict[str, Any] = {"n": p.n, "processes": p.processes + 1, "agents_per_process": p.per_process,
                           "launch": p.why, "load_1min": round(os.getloadavg()[0], 2),
                           "failures": []}  # processes + 1: the coordinator
    if (ls := _figures("lockstep", p, lock_steps, quick, row["failures"], log)) is not None:
        row["lockstep"] = ls
        log(f"N={p.n}: lockstep {ls['ms_per_step']:.2f} ms/step, {ls['peak_rss_mb']:.0f} MB")
    if realtime and (rt := _figures("realtime", p, rt_steps, quick, row["failures"], log)) is not None:
        row["realtime"] = rt
        log(f"N={p.n}: real time {rt['cpu_ms_per_step']} CPU ms/step, {rt['overrun_pct']} % late steps")
    row["numpy_floor_ms"] = round(numpy_floor(p.n, lock_steps), 4)
    return row


# -- why a cost jumps ----------------------------------------------------------------------------------------
def _alpha(a: dict[str, Any], b: dict[str, Any], figure: str) -> float | None:
    """Exponent α of cost ∝ N^α between two rows' lockstep ``figure``."""
    va, vb = a["lockstep"][figure], b["lockstep"][figure]
    return None if not va or not vb else round(math.log(vb / va) / math.log(b["n"] / a["n"]), 2)


def growth(rows: list[dict[str, Any]], cpus: int) -> list[dict[str, Any]]:
    """Per step up the ladder: how each cost grew against N (exponent α: cost ∝ N^α) and the reasons."""
    out = []
    for a, b in itertools.pairwise(rows):
        wall = _alpha(a, b, "ms_per_step")
        mem = _alpha(a, b, "peak_rss_mb")
        floor_b = b["numpy_floor_ms"] / b["lockstep"]["ms_per_step"]
        why = []
        if a["agents_per_process"] == 1 and b["agents_per_process"] > 1:
            why.append(f"switch to shard hosts: {a['processes']} → {b['processes']} processes, one batched "
                       "message per shard and step; cost per agent falls, memory stops growing with N")
        if b["processes"] > 4 * cpus and b["agents_per_process"] == 1:
            why.append(f"{b['processes'] - 1} agent processes on {cpus} cores: every step wakes every process, so "
                       "each step pays N context switches and cold caches")
        if floor_b > 0.3:
            why.append(f"the model's own O(N²) work is {100 * floor_b:.0f} % of a lockstep step "
                       f"(numpy floor {b['numpy_floor_ms']:.1f} ms)")
        if a["lockstep"]["exchange"] != b["lockstep"]["exchange"]:
            why.append(f"exchange {a['lockstep']['exchange']} → {b['lockstep']['exchange']} ({b['launch']})")
        if b["agents_per_process"] > 1 and mem is not None and mem > 1.2:
            why.append(f"memory ∝ N^{mem}: the {b['processes']} processes' rows of the all-to-all graph (and "
                       "the masks of a step) are N × N together")
        jump = any(v is not None and v > 1.5 for v in (wall, mem))
        out.append({"from": a["n"], "to": b["n"], "alpha_lockstep_wall": wall, "alpha_memory": mem,
                    "jump": jump, "why": why or (["unexplained"] if jump else [])})
    return out


def benchmark(points: list[Point], quick: bool, realtime: bool, save=None) -> dict[str, Any]:
    """The ladder; ``save(report)`` after every point, so an interrupted run keeps what it measured."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    env = {**machine(), "memory_gb": round(psutil.virtual_memory().total / 2**30, 1)}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("scale", total=len(points))
        rows: list[dict[str, Any]] = []
        skipped = []
        for p in points:
            last = next((r for r in reversed(rows) if "lockstep" in r), None)
            need, room = predicted_mb(last, p), MEMORY_SHARE * psutil.virtual_memory().available / 2**20
            if need > room:  # a swarm that would swap or be OOM-killed measures nothing (and hurts others)
                skipped.append({"n": p.n, "processes": p.processes + 1, "predicted_mb": round(need),
                                "room_mb": round(room)})
                bar.console.print(f"[yellow]N={p.n}: skipped, predicted {need / 1024:.1f} GB > {room / 1024:.1f} GB")
            else:
                bar.update(task, description=f"N = {p.n} in {p.processes} agent processes")
                rows.append(measure(p, quick, realtime, bar.console.print))
            bar.advance(task)
            if save is not None:
                save(_report(env, rows, skipped))
    return _report(env, rows, skipped)


def _report(env: dict[str, Any], rows: list[dict[str, Any]], skipped: list[dict[str, Any]]) -> dict[str, Any]:
    measured = [r for r in rows if "lockstep" in r]
    return {"benchmark": "scale", "unit": "ms/step", "machine": env, "realtime_speed": REALTIME_SPEED,
            "rows": measured, "failed": [r for r in rows if "lockstep" not in r], "skipped": skipped,
            "memory_share": MEMORY_SHARE,
            "growth": growth(measured, env["cpus"] or 1), "finished": time.strftime("%Y-%m-%d %H:%M %Z"),
            "load_at_end": [round(v, 2) for v in os.getloadavg()]}


def plot(rep: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullLocator

    rows = rep["rows"]
    n = [r["n"] for r in rows]
    fig, (ax, mx) = plt.subplots(1, 2, figsize=(12, 4.8))
    ax.loglog(n, [r["lockstep"]["ms_per_step"] for r in rows], "o-", label="lockstep, wall ms/step")
    ax.loglog(n, [r["lockstep"]["cpu_ms_per_step"] for r in rows], "s--", label="lockstep, swarm CPU ms/step")
    rt = [r for r in rows if "realtime" in r]
    if rt:
        ax.loglog([r["n"] for r in rt], [r["realtime"]["cpu_ms_per_step"] for r in rt], "^--",
                  label="real time, swarm CPU ms/step")
        ax.axhline(1e3 * 0.01 / rep["realtime_speed"], color="grey", lw=0.8, ls=":", label="real-time period")
    ax.loglog(n, [r["numpy_floor_ms"] for r in rows], "k:", label="numpy floor (model alone, 1 process)")
    mx.loglog(n, [r["lockstep"]["peak_rss_mb"] for r in rows], "o-", label="lockstep")
    if rt:
        mx.loglog([r["n"] for r in rt], [r["realtime"]["peak_rss_mb"] for r in rt], "^--", label="real time")
    first = next((i for i, r in enumerate(rows) if r["agents_per_process"] > 1), None)
    for axis in (ax, mx):
        if first:  # between the last one-process-per-agent N and the first sharded one
            switch = math.sqrt(rows[first - 1]["n"] * rows[first]["n"])
            axis.axvline(switch, color="grey", lw=0.8, ls="--")
            axis.text(switch, axis.get_ylim()[1], " shard hosts →", va="top", fontsize=8, color="grey")
        axis.set_xticks(n, [f"{v:,}".replace(",", " ") for v in n], fontsize=8)
        axis.xaxis.set_minor_locator(NullLocator())
        axis.set_xlabel("agents N")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    ax.set_ylabel("ms per step")
    mx.set_ylabel("peak RSS of the swarm, MB")
    m = rep["machine"]
    fig.suptitle(f"gridswarm, all-to-all Kuramoto: cost against N ({m['cpus']} CPUs, {rep['finished']})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_report(rep: dict[str, Any]) -> None:
    headers = ["N", "processes", "lockstep ms/step", "lockstep CPU ms/step", "lockstep MB", "real-time CPU ms/step",
               "real-time overruns", "real-time MB", "numpy floor ms", "load"]
    rows = []
    for r in rep["rows"]:
        ls, rt = r["lockstep"], r.get("realtime", {})
        rows.append((r["n"], r["processes"], f"{ls['ms_per_step']:.2f}", ls["cpu_ms_per_step"], ls["peak_rss_mb"],
                     rt.get("cpu_ms_per_step", "-"), f"{rt['overrun_pct']} %" if rt else "-",
                     rt.get("peak_rss_mb", "-"), r["numpy_floor_ms"], r["load_1min"]))
    print(table(headers, rows))
    for r in rep["rows"]:
        if r["launch"]:
            print(f"N={r['n']}: {r['launch']}")
    print("growth (cost ∝ N^α between neighbouring N):")
    for g in rep["growth"]:
        print(f"  {g['from']} → {g['to']}: α(lockstep wall) = {g['alpha_lockstep_wall']}, "
              f"α(memory) = {g['alpha_memory']}" + (" — JUMP" if g["jump"] else ""))
        for why in g["why"]:
            print(f"      {why}")
    for r in [*rep["rows"], *rep["failed"]]:
        for f in r["failures"]:
            print(f"warning: N={r['n']}: a run failed (each is retried once): {f}")
    for sk in rep["skipped"]:
        print(f"skipped: N={sk['n']} in {sk['processes']} processes: predicted peak {sk['predicted_mb'] / 1024:.1f} GB "
              f"> {100 * rep['memory_share']:.0f} % of the available memory ({sk['room_mb'] / 1024:.1f} GB); every "
              "the processes' rows of the all-to-all graph are N × N together")
    print(f"load average at the end: {rep['load_at_end']} on {rep['machine']['cpus']} CPUs; "
          f"plot {rep.get('png', '-')}, JSON {rep.get('json', '-')}")


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--per-process", type=int, nargs="*", default=PER_PROCESS,
                    help=f"N run one process per agent, while they fit (default {PER_PROCESS})")
    ap.add_argument("--sharded", type=int, nargs="*", default=SHARDED, help=f"N run in shard hosts ({SHARDED})")
    ap.add_argument("--shards", type=int, default=SHARDS, help=f"shard host processes (default {SHARDS})")
    ap.add_argument("--max-processes", type=int, default=max(PER_PROCESS), help="agent processes, at most")
    ap.add_argument("--no-realtime", action="store_true", help="lockstep only")
    ap.add_argument("--out-dir", type=Path, help="where scale.png and scale.json go (default benchmarks/; "
                    "with --quick a temporary folder)")
    ap.add_argument("--quick", action="store_true", help="N = 4 (one process each) and 8 in 2 shards, few steps")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()
    if a.quick:
        a.per_process, a.sharded, a.shards = QUICK["per_process"], QUICK["sharded"], QUICK["shards"]
    out_dir = a.out_dir or (Path(tempfile.mkdtemp(prefix="gs-scale-")) if a.quick else HERE)

    out_dir.mkdir(parents=True, exist_ok=True)
    png, json_path = out_dir / "scale.png", out_dir / "scale.json"

    def save(rep: dict[str, Any]) -> None:
        rep |= {"png": str(png), "json": str(json_path)}
        json_path.write_text(json.dumps(rep, indent=1))
        if rep["rows"]:
            plot(rep, png)

    report = benchmark(ladder(a.per_process, a.sharded, a.shards, a.max_processes), a.quick, not a.no_realtime, save)
    save(report)
    if a.json:
        print(json.dumps(report))
    else:
        print_report(report)
