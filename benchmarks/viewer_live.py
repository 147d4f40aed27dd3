"""The live viewer against 100 agents at 50 Hz: does it keep up (no growing backlog), and with what lag?

    python benchmarks/viewer_live.py [--duration 20] [--agents 100] [--per-process 25]

1. live: a real-time Kuramoto run (dt = 20 ms at speed 1: 50 steps/s, 5 000 state messages/s), the agents as
   shard hosts of ``--per-process`` agents each, recorded as usual, with `gridswarm view --save` attached (started
   first and waited for; not a participant). Lag = when a message's batch reached Rerun − its sender's ``t_pub``.
2. replayed: the same recording put back onto Zenoh at 1× by `gridswarm replay --zenoh` (one process instead of
   the swarm's six), a fresh viewer attached. Its publish times are the recorded ones, so here the lag is the
   viewer's own: batch sent − message received.

On a 2-core machine the swarm itself saturates the CPU (see the agents' overruns), so phase 1 measures the
viewer *starved*; phase 2 shows what it does with the CPU the swarm leaves. Both include the viewer's batching
period (``--flush-s``, 0.2 s): half of it is the floor of the median. "Keeps up": lag p99 under 1 s and the
last quarter's median within two flush periods of the first quarter's (no growing backlog). The viewer's CPU
seconds give its cost independent of the load: messages per CPU second.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import free_endpoint, machine, table  # noqa: E402


def _viewer(work: Path, name: str, args: list[str], flush_s: float, duration: float) -> subprocess.Popen[bytes]:
    ready = work / f"{name}.ready"
    proc = subprocess.Popen([sys.executable, "-m", "gridswarm", "view", *args, "--save", str(work / f"{name}.rrd"),
                             "--report", str(work / f"{name}.json"), "--ready-file", str(ready),
                             "--flush-s", str(flush_s), "--duration", str(duration + 120)],
                            stdout=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc


def _keeps_up(lag: dict, flush_s: float) -> bool:
    quarters = lag["p50_by_quarter"]
    return lag["p99"] < 1000 and quarters[-1] <= quarters[0] + 2 * flush_s * 1e3


def main(duration: float, agents: int, per_process: int, flush_s: float) -> dict:
    from gridswarm.coordinator.launch.launcher import launch, resolve

    work = Path(tempfile.mkdtemp(prefix="gs-viewer-bench-"))
    scenario = resolve(HERE.parent / "scenarios" / "kuramoto.toml", "realtime", [
        f"launch.agents_per_process={per_process}", f"kuramoto.n={agents}", "run.dt=0.02",
        f"run.duration={duration}", "timeline=[{t=%g, name='raise coupling', set={K=4.0}}]" % (duration / 2)])
    (work / "view.toml").write_text(scenario.text)
    viewer = _viewer(work, "live", ["--scenario", str(work / "view.toml")], flush_s, duration)
    summary = launch(scenario, work / "run", timeout_s=duration + 300)
    viewer.wait(timeout=120)
    live = json.loads((work / "live.json").read_text())

    endpoint = free_endpoint()
    viewer = _viewer(work, "replayed", ["--run", scenario.run.name, "--family", "kuramoto", "--endpoint", endpoint],
                     flush_s, duration)
    subprocess.run([sys.executable, "-m", "gridswarm", "replay", str(work / "run" / "run.mcap"), "--zenoh",
                    "--listen", endpoint, "--wait", "30"], check=True, stdout=subprocess.DEVNULL)
    viewer.wait(timeout=120)
    replayed = json.loads((work / "replayed.json").read_text())

    recorded = summary["recorder"]["recorded"]
    overruns = sum(a["overruns"] for a in summary["agents"])
    result = {"agents": agents, "per_process": per_process, "rate_hz": 50, "duration_s": duration,
              "recorded": recorded, "agent_overruns": overruns, "agent_steps": agents * scenario.run.steps,
              "live": live, "replayed": replayed, "live_keeps_up": _keeps_up(live["lag_ms"], flush_s),
              "replayed_keeps_up": _keeps_up(replayed["viewer_lag_ms"], flush_s), "work": str(work),
              "machine": machine()}
    rows = []
    for name, rep, lag in (("live (swarm)", live, live["lag_ms"]), ("live, viewer only", live, live["viewer_lag_ms"]),
                           ("replayed 1x", replayed, replayed["viewer_lag_ms"])):
        rows.append([name, rep["received"], f"{lag['p50']:.0f}", f"{lag['p99']:.0f}", f"{lag['max']:.0f}",
                     "/".join(f"{q:.0f}" for q in lag["p50_by_quarter"]), rep["backlog"]["max"],
                     f"{rep['cpu_s']:.1f}", f"{rep['messages_per_cpu_s']:,.0f}"])
    print(table(["", "received", "lag p50 ms", "p99 ms", "max ms", "p50 by quarter", "backlog max", "CPU s",
                 "msgs/CPU s"], rows))
    print(f"recorded {recorded}; agent overruns {overruns} of {result['agent_steps']} steps; "
          f"keeps up: live {result['live_keeps_up']}, replayed {result['replayed_keeps_up']}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated (= wall) seconds")
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--per-process", type=int, default=25)
    parser.add_argument("--flush-s", type=float, default=0.2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    out = main(args.duration, args.agents, args.per_process, args.flush_s)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
