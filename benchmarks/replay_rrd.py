"""Replay into .rrd: scalars per second of `gridswarm replay --save`, against Rerun's own ``send_columns``.

    python benchmarks/replay_rrd.py [--agents 100] [--steps 2000] [--repeat 3]

An engine run writes the recording (N Kuramoto agents × steps; two scalar fields per state message). Then, in
the same process and on the same data:

  * ours   — `replay_to_rerun`: read the MCAP chunks, decode msgpack, convert (including the phase circle and the
             order parameter), ``send_columns`` per entity, flush the .rrd;
  * rerun  — the floor: the very same scalar columns, already in numpy, handed to ``send_columns`` and flushed.

Rates count the per-agent field scalars only (N × steps × 2), so both sides are measured on the same work;
ours also writes the swarm series and frames on top. Best of ``repeat`` wall times (the machine is shared), CPU
time of the process beside it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import machine, table  # noqa: E402


def record(out: Path, agents: int, steps: int) -> Path:
    from gridswarm.coordinator.launch.launcher import launch, resolve

    dt = 0.01
    launch(resolve(HERE.parent / "scenarios" / "kuramoto.toml", "engine",
                   [f"kuramoto.n={agents}", f"run.dt={dt}", f"run.duration={steps * dt}"]), out)
    return out / "run.mcap"


def ours(mcap: Path, rrd: Path) -> tuple[float, float, int]:
    from gridswarm.coordinator.replay.play import replay_to_rerun
    from gridswarm.coordinator.view.rerun_sink import Target

    wall, cpu = time.perf_counter(), time.process_time()
    stats = replay_to_rerun(mcap, Target(save=rrd))
    return time.perf_counter() - wall, time.process_time() - cpu, stats["scalars"]


def rerun_floor(columns: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], rrd: Path) -> tuple[float, float]:
    """Rerun alone: pre-built numpy columns → send_columns → .rrd (the upper bound of any replay)."""
    from gridswarm.coordinator.view.rerun_sink import write_columns

    wall, cpu = time.perf_counter(), time.process_time()
    write_columns(rrd, columns)
    return time.perf_counter() - wall, time.process_time() - cpu


def main(agents: int, steps: int, repeat: int) -> dict:
    from gridswarm.coordinator.record.reader import iter_messages

    work = Path(tempfile.mkdtemp(prefix="gs-replay-bench-"))
    mcap = record(work, agents, steps)
    raw: dict[str, tuple[list, list, list]] = {}
    for m in iter_messages(mcap):  # the floor's input, prepared outside any timing
        assert m.envelope is not None
        for f, v in m.envelope.body.items():
            t, w, vals = raw.setdefault(f"/{m.envelope.src}/state/{f}", ([], [], []))
            t.append(m.envelope.t_sim)
            w.append(m.log_time_ns)
            vals.append(v)
    columns = {p: (np.asarray(t), np.asarray(w), np.asarray(v)) for p, (t, w, v) in raw.items()}
    n_scalars = sum(len(c[2]) for c in columns.values())
    runs = []
    for i in range(repeat):
        o_wall, o_cpu, written = ours(mcap, work / f"ours{i}.rrd")
        f_wall, f_cpu = rerun_floor(columns, work / f"floor{i}.rrd")
        runs.append({"ours_s": o_wall, "ours_cpu_s": o_cpu, "floor_s": f_wall, "floor_cpu_s": f_cpu,
                     "written": written})
    best_o = min(runs, key=lambda r: r["ours_s"])
    best_f = min(runs, key=lambda r: r["floor_s"])
    result = {
        "agents": agents, "steps": steps, "messages": agents * (steps + 1), "field_scalars": n_scalars,
        "ours_scalars_per_s": n_scalars / best_o["ours_s"], "ours_scalars_per_cpu_s": n_scalars / best_o["ours_cpu_s"],
        "rerun_scalars_per_s": n_scalars / best_f["floor_s"],
        "rerun_scalars_per_cpu_s": n_scalars / best_f["floor_cpu_s"],
        "ratio_ours_to_rerun": best_f["floor_s"] / best_o["ours_s"], "runs": runs, "machine": machine(),
    }
    print(table(["", "wall s (best)", "scalars/s", "CPU s", "scalars/CPU s"], [
        ["gridswarm replay", f"{best_o['ours_s']:.3f}", f"{result['ours_scalars_per_s']:,.0f}",
         f"{best_o['ours_cpu_s']:.3f}", f"{result['ours_scalars_per_cpu_s']:,.0f}"],
        ["rerun send_columns", f"{best_f['floor_s']:.3f}", f"{result['rerun_scalars_per_s']:,.0f}",
         f"{best_f['floor_cpu_s']:.3f}", f"{result['rerun_scalars_per_cpu_s']:,.0f}"],
    ]))
    print(f"ratio (ours / rerun alone): {result['ratio_ours_to_rerun']:.2f}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the result here")
    args = parser.parse_args()
    out = main(args.agents, args.steps, args.repeat)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
